"""BoomStructure FMU: rigid hub + deploying ANCF boom + tip mass, Eq. (31). The physics is in assembly.py.

Inputs come from the thermal FMU (T0, T1, T2 at the n + 1 nodes), plus external loads. Outputs are the slope
vectors r_z for the solar load (Eq. 33), the boom length and rate, the tip deflections in the hub frame
(Eq. 44), the hub attitude angle (Fig. 9) and solver diagnostics.

Conversions done here:
- hub.spin_rate_rpm [rpm] -> StructuralConfig.spin_rate [rad/s];
- effects.heating: "off" -> thermal_loads=False (Q_T not assembled), any other mode -> True;
- heating.initial_temperature -> StructuralConfig.reference_temperature. The paper's T_0 in Eqs. (24), (28) is
  the stress-free reference temperature. THEORY_NOTES takes it equal to the initial temperature (290 K) [I],
  and the brief names no separate key;
- hub_attitude_angle: kernel [rad] -> FMI [deg], as plotted in Fig. 9.
"""
try:  # inside the FMU: the recorded Python's stdlib and packages go on sys.path before numpy (fmu_boot.py)
    import boom_structure_fmu_boot  # noqa: F401
except ModuleNotFoundError as err:
    if err.name != "boom_structure_fmu_boot":
        raise
import math

try:  # inside the FMU, build_fmus.py ships fmus/fmu_support.py under this per-FMU module name
    import boom_structure_fmu_support as support
except ModuleNotFoundError as err:
    if err.name != "boom_structure_fmu_support":
        raise
    from fmus import fmu_support as support
from pythonfmu import DefaultExperiment

from fmus.structural import assembly, saddle_solvers

Input, Output = support.Input, support.Output

#: In value-reference order (keep it stable; append new entries at the end). Kernel field, unit, range and
#: conversion of each key: its row in fmus/parameters.toml.
STRUCTURAL_PARAMETERS = support.parameters_for(
    "BoomStructure",
    "boom.elements",
    "boom.initial_length",
    "boom.tip_mass",
    "boom.initial_tip_deflection",
    "boom.section",
    "boom.radius",
    "boom.thickness",
    "boom.width",
    "boom.height",
    "boom.youngs_modulus",
    "boom.poisson_ratio",
    "boom.density",
    "boom.expansion_coefficient",
    "effects.deployment",
    "effects.hub",
    "effects.heating",
    "deployment.acceleration",
    "deployment.speed",
    "deployment.final_length",
    "hub.mass",
    "hub.radius",
    "hub.height",
    "hub.spin_rate_rpm",
    "hub.spin_start",
    "heating.initial_temperature",
    "solver.time_step",
    "solver.spectral_radius",
    "solver.newton_tolerance",
    "solver.force_tolerance",
    "solver.step_tolerance",
    "solver.max_newton_iterations",
    "boom.root_joint",
    "boom.bending_strain",
)

STRUCTURAL_INPUTS = (
    Input("T0", "nodes", 290.0, "K", "Average temperature T^(0) at node k; until the host sets it, it equals "
          "heating.initial_temperature", follows="heating.initial_temperature"),
    Input("T1", "nodes", 0.0, "K", "Perturbation temperature T^(1) (sin phi, +z side) at node k"),
    Input("T2", "nodes", 0.0, "K", "Perturbation temperature T^(2) (cos phi, +y side) at node k"),
    Input("tip_force", "vec3", 0.0, "N", "External force on the tip mass, global frame, component i"),
    Input("hub_torque", "vec3", 0.0, "N m", "External torque on the hub, global frame, component i"),
)

STRUCTURAL_OUTPUTS = (
    Output("rz", "rz", "nodes3", "1", "Slope vector r_z of the cross-section at node k, global frame (Eq. 33)"),
    Output("boom_length", "boom_length", "scalar", "m", "Boom length L(t)"),
    Output("boom_length_rate", "boom_length_rate", "scalar", "m/s", "Deployment speed dL/dt"),
    Output("tip_deflection_y", "tip_deflection_y", "scalar", "m", "Tip deflection along the hub y axis (Eq. 44)"),
    Output("tip_deflection_z", "tip_deflection_z", "scalar", "m", "Tip deflection along the hub z axis (Eq. 44)"),
    Output("hub_attitude_angle", "hub_attitude_angle", "scalar", "deg",
           "Angle between the hub axis and global Z; signed in the X-Z plane when the hub does not spin (Fig. 9)",
           scale=180.0 / math.pi),
    Output("kinetic_energy", "kinetic_energy", "scalar", "J", "Kinetic energy of boom, tip mass and (free) hub"),
    Output("strain_energy", "strain_energy", "scalar", "J", "Elastic strain energy of the boom"),
    Output("constraint_residual", "constraint_residual", "scalar", "1", "Largest |Phi| of the constraints"),
    Output("newton_iterations", "newton_iterations", "scalar", "-",
           "Newton iterations in the last communication step (all sub-steps and attempts)", integer=True),
    Output("hub_spin_rate_rpm", "hub_spin_rate", "scalar", "rpm",
           "Rate of turn of the hub about its own axis (u_dot . v)", scale=60.0 / (2.0 * math.pi)),
    Output("structural_steps", "structural_steps", "scalar", "-",
           "Accepted generalized-alpha steps in the last communication step", integer=True),
    Output("rejected_steps", "rejected_steps", "scalar", "-",
           "Structural steps rejected (Newton failure or local error) in the last communication step",
           integer=True),
    Output("newton_failures", "newton_failures", "scalar", "-",
           "Of the rejected steps, those whose Newton iteration failed (the others: local error above "
           "solver.step_tolerance)", integer=True),
    Output("step_size", "step_size", "scalar", "s", "Size of the last accepted structural step"),
)


class BoomStructureFmu(support.BoomFmuBase):
    """Structural dynamics of the spacecraft (generalized-alpha, index-3 DAE of Eq. 31)."""

    MODEL_NAME = "BoomStructure"
    description = "boomsim: spacecraft with a deploying ANCF boom (Shen, Li, Liu, Hu; Eq. 31)"
    default_experiment = DefaultExperiment(start_time=0.0, stop_time=1.0, step_size=0.01)
    KERNEL_PACKAGE = "fmus.structural"
    PARAMETERS = STRUCTURAL_PARAMETERS
    INPUTS = STRUCTURAL_INPUTS
    OUTPUTS = STRUCTURAL_OUTPUTS
    SOLVER_ERRORS = (assembly.StructuralSolverError,)
    BUDGET_ERRORS = (assembly.StructuralWorkBudgetError,)
    CONFIG_TYPE = assembly.StructuralConfig
    NOT_EXPOSED = frozenset()

    def _make_model(self, par):
        # bad values raise here, before anything is logged: with a log line from the same call, the host saw
        # "unknown error" instead of the ValueError's text (pythonfmu 0.7.0; test_fmus' bad-values cases)
        config = assembly.StructuralConfig(**self.config_kwargs(par))
        # the compiled kernel (jit_cache: one compile per machine, logged while it runs); numpy where it cannot
        # be had, with one warning per instance saying why
        kernels = assembly.load_kernels(announce=self._announce)
        saddle_solvers.kernels(announce=self._announce)     # the integrator's banded LU, announced the same way
        self._warn_if_numpy(kernels)
        return assembly.BoomStructure(config)

    def _pending_compiles(self):
        jit = assembly.jit_cache
        line = jit.pending(assembly.KERNEL_MODULE, jit.STRUCTURAL_COMPILE_SECONDS, jit.STRUCTURAL_LABEL,
                           group=jit.STRUCTURAL_GROUP)
        return [line] if line else []

    def _kernel_inputs(self, inputs):
        return assembly.StructuralInputs(T0=inputs["T0"], T1=inputs["T1"], T2=inputs["T2"],
                                         tip_force=inputs["tip_force"], hub_torque=inputs["hub_torque"])

    @staticmethod
    def kernel_time(state):
        return state.alpha.t

    def _reset_solver_caches(self):
        # The modified-Newton factorisation is kept by the solver, not in StructuralState. Saving a state
        # therefore restarts Newton with a fresh matrix, which moves the continuing trajectory by no more than
        # the Newton tolerance. Without this reset a rollback would not be exact.
        if self.model is not None:
            self.model.reset_solver_cache()
