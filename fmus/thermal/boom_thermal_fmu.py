"""BoomThermal FMU: heat conduction in the boom tube, Eqs. (32)-(43). The physics is in tube_heat.py.

Inputs come from the structural FMU: the slope vectors r_z (the sunlit direction, Eq. 33), the boom length
and its rate. Outputs are T0, T1 and T2 at the n + 1 nodes. Conversion (fmus/parameters.toml,
convert = "deg_to_rad"): heating.incidence_deg [deg] becomes ThermalConfig.incidence [rad].
"""
try:  # inside the FMU: the recorded Python's stdlib and packages go on sys.path before numpy (fmu_boot.py)
    import boom_thermal_fmu_boot  # noqa: F401
except ModuleNotFoundError as err:
    if err.name != "boom_thermal_fmu_boot":
        raise
try:  # inside the FMU, build_fmus.py ships fmus/fmu_support.py under this per-FMU module name
    import boom_thermal_fmu_support as support
except ModuleNotFoundError as err:
    if err.name != "boom_thermal_fmu_support":
        raise
    from fmus import fmu_support as support
from pathlib import Path

from pythonfmu import DefaultExperiment

from fmus.thermal import tube_heat


class BoomThermalFmu(support.ThermalFmuBase):
    """Transient T0 (Wilson-theta + Newton, Eq. 37) and T1, T2 (Eqs. 41-42) of the deploying tube."""

    MODEL_NAME = "BoomThermal"
    description = "boomsim: heat conduction in the deploying boom tube (Shen, Li, Liu, Hu; Eqs. 32-43)"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=1.0, step_size=0.01)
    # In value-reference order (keep it stable; append new entries at the end).
    PARAMETERS = support.parameters_for(
        "BoomThermal",
        "boom.elements", "boom.initial_length", "boom.radius", "boom.thickness", "boom.density",
        "boom.specific_heat", "boom.conductivity_axial", "boom.conductivity_circumferential",
        "boom.absorptivity", "boom.emissivity", "heating.solar_flux", "heating.incidence_deg",
        "heating.sun_on_time", "heating.initial_temperature", "heating.root_temperature",
        "solver.thermal_theta", "solver.thermal_max_step", "solver.thermal_tolerance")
    #: ThermalConfig fields left at their kernel default (not in the FMU interface): uniform initial T1, T2.
    NOT_EXPOSED = frozenset({"initial_T1", "initial_T2"})
    CONFIG_TYPE = tube_heat.ThermalConfig
    INPUTS_TYPE = tube_heat.ThermalInputs
    SOLVER_ERRORS = (tube_heat.ThermalSolverError,)
    BUDGET_ERRORS = (tube_heat.ThermalWorkBudgetError,)

    def _make_model(self, par):
        config = tube_heat.ThermalConfig(**self.config_kwargs(par))   # bad values raise before anything is logged
        kernel = tube_heat.load_kernel(announce=self._announce)   # compiled once per machine, logged before
        self._warn_if_numpy(kernel)
        return tube_heat.TubeHeat(config)

    def _pending_compiles(self):
        jit = tube_heat.jit_cache
        if jit is None:
            return []
        line = jit.pending(tube_heat.KERNEL_MODULE, tube_heat.KERNEL_COMPILE_SECONDS, tube_heat.KERNEL_LABEL,
                           folder=Path(tube_heat.__file__).resolve().parent)
        return [line] if line else []
