"""BoomThermalQuasiSteady FMU: the thermal interface without heat capacity. Physics: alternatives.QuasiSteadyHeat.

At every communication point T0 and T1 jump to the steady solution of Eqs. (37) and (41), for the inputs and
length at the end of the step. T2 = 0. The initial outputs (before the first step) are the initial
temperatures. The Wilson-theta settings of BoomThermal are not used and so not registered.
"""
try:  # inside the FMU: the recorded Python's stdlib and packages go on sys.path before numpy (fmu_boot.py)
    import boom_thermal_quasisteady_fmu_boot  # noqa: F401
except ModuleNotFoundError as err:
    if err.name != "boom_thermal_quasisteady_fmu_boot":
        raise
try:  # inside the FMU, build_fmus.py ships fmus/fmu_support.py under this per-FMU module name
    import boom_thermal_quasisteady_fmu_support as support
except ModuleNotFoundError as err:
    if err.name != "boom_thermal_quasisteady_fmu_support":
        raise
    from fmus import fmu_support as support
from pythonfmu import DefaultExperiment

from fmus.thermal import alternatives, tube_heat


class BoomThermalQuasiSteadyFmu(support.ThermalFmuBase):
    """Steady T0 (damped Newton) and T1 of the tube for the current load, length and deployment speed."""

    MODEL_NAME = "BoomThermalQuasiSteady"
    description = "boomsim: quasi-steady tube temperatures (steady Eqs. 37 and 41 at every communication point)"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=1.0, step_size=0.01)
    # In value-reference order (keep it stable; append new entries at the end).
    PARAMETERS = support.parameters_for(
        "BoomThermalQuasiSteady",
        "boom.elements", "boom.initial_length", "boom.radius", "boom.thickness", "boom.density",
        "boom.specific_heat", "boom.conductivity_axial", "boom.conductivity_circumferential",
        "boom.absorptivity", "boom.emissivity", "heating.solar_flux", "heating.incidence_deg",
        "heating.sun_on_time", "heating.initial_temperature", "heating.root_temperature")
    #: ThermalConfig fields QuasiSteadyHeat does not use (time integration), or not in the FMU interface.
    NOT_EXPOSED = frozenset({"theta", "max_time_step", "temperature_tolerance", "initial_T1", "initial_T2"})
    CONFIG_TYPE = tube_heat.ThermalConfig
    INPUTS_TYPE = tube_heat.ThermalInputs
    SOLVER_ERRORS = (tube_heat.ThermalSolverError,)

    def _make_model(self, par):
        return alternatives.QuasiSteadyHeat(tube_heat.ThermalConfig(**self.config_kwargs(par)))
