"""BoomThermalPrescribed FMU: the thermal interface with given temperatures. Physics: alternatives.PrescribedHeat.

T0 = heating.prescribed_T0 and T1 = heating.prescribed_T1 at every node but the root (T0 = root temperature,
T1 = 0 there); T2 = 0. The inputs still give shadowed_nodes (the sunlight direction is evaluated). Material and
geometry parameters do not affect the outputs and are not registered; neither is the kernel's time table
``prescribed_table``, which no FMI scalar can carry.
"""
try:  # inside the FMU: the recorded Python's stdlib and packages go on sys.path before numpy (fmu_boot.py)
    import boom_thermal_prescribed_fmu_boot  # noqa: F401
except ModuleNotFoundError as err:
    if err.name != "boom_thermal_prescribed_fmu_boot":
        raise
try:  # inside the FMU, build_fmus.py ships fmus/fmu_support.py under this per-FMU module name
    import boom_thermal_prescribed_fmu_support as support
except ModuleNotFoundError as err:
    if err.name != "boom_thermal_prescribed_fmu_support":
        raise
    from fmus import fmu_support as support
from pythonfmu import DefaultExperiment

from fmus.thermal import alternatives, tube_heat


class BoomThermalPrescribedFmu(support.ThermalFmuBase):
    """Uniform prescribed T0, T1 (one-way or decoupled studies)."""

    MODEL_NAME = "BoomThermalPrescribed"
    description = "boomsim: prescribed tube temperatures T0, T1 (uniform; root held at the root temperature)"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=1.0, step_size=0.01)
    # In value-reference order (keep it stable; append new entries at the end).
    PARAMETERS = support.parameters_for(
        "BoomThermalPrescribed",
        "boom.elements", "boom.initial_length", "heating.solar_flux", "heating.incidence_deg",
        "heating.sun_on_time", "heating.root_temperature", "heating.prescribed_T0", "heating.prescribed_T1")
    #: PrescribedConfig fields that do not affect the published outputs, or cannot be FMI scalars.
    NOT_EXPOSED = frozenset({
        "radius", "thickness", "density", "specific_heat", "conductivity_axial", "conductivity_circumferential",
        "absorptivity", "emissivity", "initial_temperature", "initial_T1", "initial_T2", "theta",
        "max_time_step", "temperature_tolerance", "prescribed_table"})
    CONFIG_TYPE = alternatives.PrescribedConfig
    INPUTS_TYPE = tube_heat.ThermalInputs
    SOLVER_ERRORS = (tube_heat.ThermalSolverError,)

    def _make_model(self, par):
        return alternatives.PrescribedHeat(alternatives.PrescribedConfig(**self.config_kwargs(par)))
