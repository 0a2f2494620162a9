"""FMI 2.0 co-simulation plumbing shared by the boomsim FMU wrappers (pythonfmu 0.7.0). No physics.

A wrapper declares three tables and two hooks. The tables are its parameters (scene keys with defaults and
units), its inputs and its outputs. The hooks are ``_make_model(par)``, which builds the kernel from the
parameter values, and ``_kernel_inputs(inputs)``, which turns FMI input arrays into the kernel's input object.
This base class does the rest: it registers the variables in a stable order (parameters, then inputs, then
outputs), publishes node arrays as ``name[k]`` / ``name[k,i]`` (indices from 1) through getters and setters into
numpy arrays, validates values as they arrive, advances the kernel in ``do_step``, and saves, restores and
serialises the whole solver state.

Batch access. The node arrays are views of one flat input array and one flat output array per type, so an
fmi2GetReal/GetInteger of outputs or an fmi2SetReal of finite inputs (what a co-simulation master does every
step) is one numpy gather or scatter instead of one Python getter or setter per variable. Any other call
(parameters, a mix of causalities, a non-finite value) takes pythonfmu's per-variable path, with the same checks
and messages.

Module name. ``build_fmus.py`` ships this file inside every FMU as ``<script>_support.py``, so that each FMU has
its own name. With pythonfmu 0.7.0 and fmpy 0.3.32, two FMUs in one process that bundle a module of the same name
end up sharing whichever copy was imported first. In the repository (tests, build time) it is ``fmus.fmu_support``.

Error reporting, as measured with pythonfmu 0.7.0 through fmpy 0.3.32:

- A Python exception raised in any callback (setter, getter, ``exit_initialization_mode``, ``do_step``, state
  hooks) reaches the host as **fmi2Fatal (4)**, never fmi2Error (3). The log message is "Fatal py exception
  encountered: [<call>] <repr(exception)>". The pythonfmu C layer has no path from Python to fmi2Error.
- On such an exception the C layer also runs ``cleanPyObject()``. That drops one reference each to the slave
  class, the instance and its log queue, and the layer then keeps using all three. Measured: the refcounts fall
  by one per exception, and after two or three the process segfaults in the garbage collector, so the host
  crashes. ``_fmi_entry`` wraps every entry point and gives those three objects one reference back before
  the exception leaves. The instance then stays usable, and the host survives. The static state
  (de)serialisers cannot know their instance, so they never raise. Exceptions in ``__init__`` need no such
  care (measured: no reference is lost).
- ``do_step`` returning False reaches the host as **fmi2Discard (2)**, with fmi2LastSuccessfulTime = start of the step.

FMI 2.0 life cycle. The base class keeps the co-simulation states (instantiated, initializationMode,
slaveInitialized, terminated): ``do_step`` outside slaveInitialized logs an error naming the call and the state
and returns False (fmi2Discard; the instance stays usable); the other life-cycle calls in a wrong state, an
unknown value reference, a type mismatch and a write to an output or after fmi2Terminate raise with a message
naming them (fmi2Fatal: pythonfmu has no other way). The kernel's t = 0 is the ``startTime`` of
fmi2SetupExperiment (``_start_time``, saved with the FMU state). Each ``do_step`` has a work budget
(``_work_budget``, WORK_FLOOR): the structural kernel takes it as ``max_attempts``, the thermal kernel's
sub-steps are counted (``ThermalFmuBase._guard_model``); past it, fmi2Discard with a log line saying why.

So bad values raise ``ValueError`` whose message names the FMI variable (the scene key) and the value. This is
reported at the call that brought the value in (the setter) or at ``exit_initialization_mode`` (cross-checks by
the kernel). A solver failure (the kernel's ``RuntimeError`` subclass) is logged at error level and returns
False, so fmi2Discard. The state is left at the start of the step, and the host may restore a saved state and
retry with a smaller step.
"""
from __future__ import annotations

import copy
import ctypes
import functools
import hashlib
import importlib
import json
import math
import pickle
import sys
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Callable

import numpy as np
from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real, String
from pythonfmu.enums import Fmi2Status

BUILD_INFO_FILE = "boomsim_build.json"   # written into resources/ by build_fmus.py
DEFAULT_ELEMENTS = 10                    # paper: 10 elements for Figs. 3, 4 and section 4
MAX_ELEMENTS = 200                       # 5x the 40-element convergence studies; one 0.04 s step of the default
                                         # scene costs ~1 s at 200 elements, 41 s at 1000 (build 4 s, first step)
STATE_FORMAT = 1                         # bump when the layout of the saved FMU state changes
TIME_TOL = 1e-9                          # relative mismatch allowed between the host's time and the state's time

# Work budget of one fmi2DoStep (see BoomFmuBase._work_budget). A kernel whose parameter table has a step length
# (solver.time_step: structural steps; solver.thermal_max_step: thermal sub-steps) needs at least
# ceil(H / step) steps for a communication step H, known before it starts: past MAX_WORK_PER_DO_STEP the call is
# refused at once. Otherwise the kernel may use WORK_FLOOR + WORK_PER_STEP * ceil(H / step) step attempts
# (accepted and rejected, adaptive steps included), at most MAX_WORK_PER_DO_STEP, and then returns fmi2Discard.
# Measured (scenes/default.toml, 10 elements, H = solver.time_step = 0.01 s, the first 2 s, every 4th step
# recorded): at most 92 structural step attempts in one fmi2DoStep during the 0.1 m start. A floor of 1000 was
# too tight: solver.step_tolerance = 1e-9 m (2 elements, H = 0.04 s) used it up in the first step; with 10000 it
# runs (0.08 s in 12.9 s), and 1e-12 m stops after 10100 attempts in 12.5 s (~1.2 ms each at such tiny steps).
# So a collapsing step costs at most ~10 s per fmi2DoStep, and the largest budget, 1e5 attempts, ~2 minutes.
WORK_FLOOR = 10_000
WORK_PER_STEP = 100                      # average sub-step down to 1/100 of the step parameter
MAX_WORK_PER_DO_STEP = 100_000

#: FMI 2.0 co-simulation states of an instance (FMI 2.0.4, section 4.2.4), as named in the log messages.
INSTANTIATED, INITIALIZATION_MODE, SLAVE_INITIALIZED, TERMINATED = (
    "instantiated", "initializationMode", "slaveInitialized", "terminated")


class WorkBudgetError(RuntimeError):
    """A kernel used the work budget of one fmi2DoStep (raised by the thermal sub-step counter)."""

#: Node-array shapes, as functions of the element count n.
SHAPES: dict[str, Callable[[int], tuple[int, ...]]] = {
    "scalar": lambda n: (),
    "vec3": lambda n: (3,),
    "nodes": lambda n: (n + 1,),
    "nodes3": lambda n: (n + 1, 3),
}


@dataclass(frozen=True)
class Parameter:
    """One FMU parameter: a scene key with its section, the paper's default, the unit and where it goes.

    ``field`` names the kernel config field that receives ``to_kernel(value)``. ``field=None`` means the wrapper
    uses the value itself. The FMI type follows the default (bool, int, float or str). ``choices`` restricts strings.
    Reals must be finite unless ``finite=False``, which admits +-inf but never NaN. ``minimum``/``maximum`` bound a
    number where values outside are physically meaningless (the description says why); the scene SCHEMA holds
    the same bounds (tests/test_misuse.py checks that they agree).
    """

    name: str
    default: Any
    unit: str
    description: str
    field: str | None = None
    to_kernel: Callable[[Any], Any] | None = None
    choices: tuple[str, ...] = ()
    finite: bool = True
    minimum: float | None = None      # physical range (inclusive), refused by the setter naming the key
    maximum: float | None = None


@dataclass(frozen=True)
class Input:
    """A coupling input: a scalar or a node array. ``follows`` names a parameter whose value the input takes until
    the host sets it (``boom_length`` follows ``boom.initial_length``)."""

    name: str
    shape: str
    start: Any
    unit: str
    description: str
    follows: str | None = None


@dataclass(frozen=True)
class Output:
    """A coupling output, read from ``model.outputs(state)[key]`` and multiplied by ``scale``."""

    name: str
    key: str
    shape: str
    unit: str
    description: str
    integer: bool = False
    scale: float = 1.0


RPM = 2.0 * math.pi / 60.0   # rad/s per rpm

#: Every FMU parameter, keyed by its scene key. Defaults: Table 1 and sections 3-4 of the paper (Shen, Li, Liu, Hu);
#: solver settings from THEORY_NOTES (c), (e) where the kernels do not set them. Each wrapper picks the ones its
#: kernel uses with ``parameter(name, field=...)``, so two FMUs that share a key share its default and unit.
CATALOGUE: dict[str, Parameter] = {p.name: p for p in (
    Parameter("boom.elements", DEFAULT_ELEMENTS, "-", f"Number of boom elements n, 1 to {MAX_ELEMENTS}; fixed when the "
              f"FMU is built (the convergence studies use up to 40; cost grows faster than n)",
              minimum=1, maximum=MAX_ELEMENTS),
    Parameter("boom.initial_length", 0.1, "m", "Boom length L(0) (section 4)"),
    Parameter("boom.tip_mass", 1.5, "kg", "Tip mass (section 4)"),
    Parameter("boom.initial_tip_deflection", 1.0e-3, "m", "Initial tip z-deflection in the hub frame (section 4)"),
    Parameter("boom.section", "tube", "-", "Cross-section: 'tube' (Table 1) or 'rectangle' (section 3)",
              choices=("tube", "rectangle")),
    Parameter("boom.radius", 9.53e-3, "m", "Tube mid-wall radius R (Table 1)"),
    Parameter("boom.thickness", 2.03e-4, "m", "Tube wall thickness h (Table 1)"),
    Parameter("boom.width", 0.154, "m", "Rectangle width, y direction (section 3 beam, A = 1.4661e-3 m2)"),
    Parameter("boom.height", 9.52e-3, "m", "Rectangle height, z direction (section 3 beam, I = 1.1073e-8 m4)"),
    Parameter("boom.youngs_modulus", 152.18e9, "Pa", "Young's modulus E (Table 1)"),
    Parameter("boom.poisson_ratio", 0.3, "-", "Poisson's ratio nu (Table 1)"),
    Parameter("boom.density", 8026.0, "kg/m3", "Mass density rho (Table 1)"),
    Parameter("boom.specific_heat", 502.0, "J/(kg K)", "Specific heat c (Table 1)"),
    Parameter("boom.conductivity_axial", 16.6, "W/(m K)", "Axial thermal conductivity k_x (Table 1)"),
    Parameter("boom.conductivity_circumferential", 16.6, "W/(m K)",
              "Circumferential thermal conductivity k_phi (Table 1)"),
    Parameter("boom.absorptivity", 0.5, "-", "Solar absorptivity alpha_s (Table 1)"),
    Parameter("boom.emissivity", 0.13, "-", "Emissivity epsilon_T (Table 1)"),
    Parameter("boom.expansion_coefficient", 1.69e-5, "1/K", "Thermal expansion coefficient alpha_T (Table 1)"),
    Parameter("effects.deployment", True, "-", "Deploy the boom along the length programme of Fig. 5"),
    Parameter("effects.hub", "free", "-", "Hub model: 'clamped', 'free' or 'spin-driven'",
              choices=("clamped", "free", "spin-driven")),
    Parameter("effects.heating", "coupled", "-",
              "Heating: 'off' assembles no thermal force; 'coupled', 'one-way', 'prescribed' take T0, T1, T2 inputs",
              choices=("off", "coupled", "one-way", "prescribed")),
    Parameter("deployment.acceleration", 0.1, "m/s2", "Ramp acceleration of the deployment (Fig. 5)"),
    Parameter("deployment.speed", 0.2, "m/s", "Cruise deployment speed (Fig. 5)"),
    Parameter("deployment.final_length", 7.5, "m", "Boom length after deployment (section 4)"),
    Parameter("hub.mass", 500.0, "kg", "Hub mass (section 4), at least 1 kg: the hub carries the boom (0.7 kg "
              "deployed) and the 1.5 kg tip mass; a free hub much lighter than them has rigid modes so fast that the "
              "structural steps collapse (0.01 kg exhausts the work budget of the first step)", minimum=1.0),
    Parameter("hub.radius", 1.5, "m", "Hub radius (section 4)"),
    Parameter("hub.height", 2.0, "m", "Hub height (section 4)"),
    Parameter("hub.spin_rate_rpm", 0.0, "rpm", "Initial spin rate of the hub about its axis (Figs. 6-9: 0 or 3)"),
    Parameter("hub.spin_start", "rigid", "-", "Spinning start: rigid (the unstretched boom released at the spin, the "
              "paper's) or steady (the centrifugally stretched equilibrium; needs boom.initial_tip_deflection = 0)",
              choices=("rigid", "steady")),
    Parameter("heating.solar_flux", 1350.0, "W/m2", "Solar heat flux S0 (Table 1), 0 to 1e5 W/m2: 73 times the flux "
              "at 1 au, above Mercury's perihelion (14.5 kW/m2); at 1e5 the Table 1 tube's radiative equilibrium, "
              "(alpha_s S0 / (pi eps sigma))^(1/4), is 1212 K (413 K at 1350), past which the constant-property "
              "model means nothing",
              minimum=0.0, maximum=1.0e5),
    Parameter("heating.incidence_deg", 0.0, "deg",
              "Signed solar incidence angle beta from the -z axis (Figs. 7, 10: 0 or 80)"),
    Parameter("heating.sun_on_time", 0.0, "s", "Time at which the sunlight switches on"),
    Parameter("heating.initial_temperature", 290.0, "K", "Initial boom temperature (section 4)"),
    Parameter("heating.root_temperature", 290.0, "K", "Temperature held at the hub joint, node 1 (section 2.2)"),
    Parameter("heating.prescribed_T0", 290.0, "K", "Prescribed average temperature T0 of the prescribed FMU"),
    Parameter("heating.prescribed_T1", 0.0, "K", "Prescribed perturbation temperature T1 of the prescribed FMU"),
    Parameter("solver.time_step", 0.01, "s", "Generalized-alpha time step h"),
    Parameter("solver.spectral_radius", 0.8, "-", "Generalized-alpha spectral radius at infinity rho_inf"),
    Parameter("solver.newton_tolerance", 1.0e-10, "-", "Newton tolerance on the scaled increment"),
    Parameter("solver.force_tolerance", 1.0e-6, "-",
              "Newton tolerance on the residual, relative to the force level (largest inertia, elastic and "
              "constraint force)"),
    Parameter("solver.step_tolerance", 1.0e-6, "m",
              "Local error per structural step (material-point displacement); the step adapts up to "
              "solver.time_step. 0: fixed steps of solver.time_step"),
    Parameter("solver.max_newton_iterations", 15, "-", "Newton iterations per step before the step is cut"),
    Parameter("solver.thermal_theta", 1.4, "-", "Wilson-theta parameter of the thermal integrator"),
    Parameter("solver.thermal_max_step", 1.0, "s", "Longest thermal sub-step"),
    Parameter("boom.root_joint", "clamped-section", "-",
              "Beam-hub joint: 'paper' (Eq. 30 only; the root section may shear) or 'clamped-section' (Eq. 30 plus "
              "r_y1.u = r_z1.u = 0: an Euler-Bernoulli clamp)", choices=("paper", "clamped-section")),
    Parameter("boom.bending_strain", "continuum", "-",
              "Bending terms of eps_xx: 'continuum' (the paper's Eq. 21, through the linear r_y, r_z: "
              "frequencies converge at 2nd order) or 'centreline' (curvature of the cubic centreline, transverse "
              "shear at the nodes: shear-rigid, 4th order)", choices=("continuum", "centreline")),
    Parameter("solver.thermal_tolerance", 0.05, "K",
              "Largest change of T0, T1, T2 (and departure from linear extrapolation) per thermal sub-step; "
              "inf disables the step control", finite=False),
)}


def parameter(name: str, field: str | None = None, to_kernel: Callable[[Any], Any] | None = None,
              **overrides) -> Parameter:
    """The catalogue entry for ``name``, routed to kernel config ``field`` (optionally converted)."""
    return replace(CATALOGUE[name], field=field, to_kernel=to_kernel, **overrides)


def _labels(shape: tuple[int, ...]):
    """Yield (numpy index, FMI subscript such as '[3,2]') for every entry of an array of this shape."""
    for idx in np.ndindex(*shape):
        yield idx, ("[" + ",".join(str(i + 1) for i in idx) + "]") if idx else ""


def read_build_info(resources: str | None) -> dict:
    """The build record that ``build_fmus.py`` writes into the FMU's resources (empty outside an FMU)."""
    if not resources:
        return {}
    path = Path(resources) / BUILD_INFO_FILE
    if not path.is_file():
        return {}
    return json.loads(path.read_text(encoding="utf-8"))


def file_sha256(path: Path) -> str:
    """SHA-256 of a file's bytes (hex)."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _fmi_entry(method):
    """Wrap a method the pythonfmu C layer calls, so that an exception leaving it does not corrupt the process."""
    @functools.wraps(method)
    def entry(self, *args):
        try:
            return method(self, *args)
        except BaseException:
            self._balance_pythonfmu_cleanup()
            raise
    return entry


@functools.lru_cache(maxsize=None)
def _keywords_of(func) -> frozenset:
    import inspect
    try:
        return frozenset(inspect.signature(func).parameters)
    except (TypeError, ValueError):
        return frozenset()


def _keywords(bound_method) -> frozenset:
    """Parameter names of a (bound) method, cached per function."""
    return _keywords_of(getattr(bound_method, "__func__", bound_method))


class BoomFmuBase(Fmi2Slave):
    """Co-simulation slave around one boomsim kernel. Subclasses fill in the tables and the two hooks."""

    MODEL_NAME = "BoomFmu"
    KERNEL_PACKAGE = ""                      # e.g. "fmus.thermal", checked against the files shipped in the FMU
    PARAMETERS: tuple[Parameter, ...] = ()
    INPUTS: tuple[Input, ...] = ()
    OUTPUTS: tuple[Output, ...] = ()
    SOLVER_ERRORS: tuple[type[BaseException], ...] = ()
    kernel_time: Callable[[Any], float] | None = None   # time of a kernel state [s], checked in do_step

    def __init__(self, **kwargs):
        elements = kwargs.pop("elements", None)   # direct use from Python; inside an FMU the build record decides
        self._in_pythonfmu = "logger" in kwargs     # only the pythonfmu C layer passes logger=
        super().__init__(**kwargs)
        self.modelName = self.MODEL_NAME
        self.build_info = read_build_info(self.resources)
        n = elements if elements is not None else self.build_info.get("elements", DEFAULT_ELEMENTS)
        if isinstance(n, bool) or int(n) != n or n < 1 or n > MAX_ELEMENTS:
            raise ValueError(f"boom.elements must be an integer from 1 to {MAX_ELEMENTS}, got {n!r}")
        self.elements = int(n)
        self.model = None
        self.state = None
        self._initialized = False
        self._fmi_state = INSTANTIATED
        self._start_time = 0.0                  # fmi2SetupExperiment's startTime: the kernel's t = 0
        self._work_used = 0                     # step attempts of the running fmi2DoStep (thermal counter)
        self._work_budget_now = None            # their limit while a do_step runs
        self._built_par: dict | None = None
        self._par = {p.name: (self.elements if p.name == "boom.elements" else p.default) for p in self.PARAMETERS}
        self._inputs: dict[str, np.ndarray] = {}
        self._touched: dict[str, np.ndarray] = {}
        self._outputs: dict[str, np.ndarray] = {}
        # Flat storage behind the node arrays, so that a batch fmi2Get/SetReal is one numpy gather/scatter
        # (see get_real): value reference -> position in the flat input, real-output or integer-output array.
        self._in_pos: dict[int, int] = {}
        self._real_out_pos: dict[int, int] = {}
        self._int_out_pos: dict[int, int] = {}
        self._follows = {spec.name: spec.follows for spec in self.INPUTS}
        self._batch_plans: dict[tuple, Any] = {}
        for p in self.PARAMETERS:
            self._register_parameter(p)
        for spec in self.INPUTS:
            self._register_input(spec)
        for spec in self.OUTPUTS:
            self._register_output(spec)
        self._flatten_arrays()
        self._check_kernel_files()

    # ------------------------------------------------------------------ hooks for subclasses
    def _make_model(self, par: dict):
        """Build the kernel model from the parameter values (FMI units); raise ValueError on bad data."""
        raise NotImplementedError

    def _kernel_inputs(self, inputs: dict[str, np.ndarray]):
        """Turn the FMI input arrays (SI) into the kernel's input object."""
        raise NotImplementedError

    def config_kwargs(self, par: dict) -> dict:
        """Kernel config fields from the parameter table (``field`` and ``to_kernel`` of each parameter)."""
        out = {}
        for p in self.PARAMETERS:
            if p.field is not None:
                value = par[p.name]
                out[p.field] = p.to_kernel(value) if p.to_kernel is not None else value
        return out

    # ------------------------------------------------------------------ FMI entry points (see _fmi_entry)
    def _balance_pythonfmu_cleanup(self):
        """Give the class, the instance and the log queue the reference that pythonfmu's cleanPyObject() drops."""
        if self._in_pythonfmu:
            for obj in (type(self), self, self.log_queue):
                ctypes.pythonapi.Py_IncRef(ctypes.py_object(obj))

    def _batch_plan(self, kind: str, vrs) -> np.ndarray | None:
        """Flat positions of ``vrs`` if every one is of ``kind`` ("in", "real_out", "int_out"), else None."""
        key = (kind, tuple(vrs))
        plan = self._batch_plans.get(key, False)
        if plan is False:
            table = {"in": self._in_pos, "real_out": self._real_out_pos, "int_out": self._int_out_pos}[kind]
            try:
                plan = np.array([table[vr] for vr in key[1]], dtype=np.intp)
            except (KeyError, TypeError):
                plan = None
            if len(self._batch_plans) < 64:   # a host uses a few fixed lists; do not grow without bound
                self._batch_plans[key] = plan
        return plan

    def _batched_get(self, kind, flat_name, fallback, vrs):
        """Outputs only: one gather from the flat array ``flat_name``; anything else: pythonfmu's path."""
        plan = self._batch_plan(kind, vrs)
        if plan is None:
            return fallback(self, vrs)
        self._ensure_model()
        return getattr(self, flat_name)[plan].tolist()

    def _check_vrs(self, call: str, kind: type, vrs, writing: bool) -> None:
        """Refuse (fmi2Fatal with this message: pythonfmu has no other way) a value reference that does not
        exist, is of another type, or (``writing``) is an output or a write after fmi2Terminate."""
        if writing and self._fmi_state == TERMINATED:
            raise RuntimeError(f"{self.MODEL_NAME} '{self.instance_name}': {call} is not allowed in state "
                               f"{TERMINATED}")
        for vr in vrs:
            var = self.vars.get(vr)
            if var is None:
                raise ValueError(f"{self.MODEL_NAME} '{self.instance_name}': {call}: value reference {vr} does "
                                 f"not exist (this FMU has value references 0 to {len(self.vars) - 1})")
            if not isinstance(var, kind):
                raise TypeError(f"{self.MODEL_NAME} '{self.instance_name}': {call}: {var.name} (value reference "
                                f"{vr}) is a {type(var).__name__} variable, not {kind.__name__}")
            if writing and (var.causality == Fmi2Causality.output or var.setter is None):
                raise ValueError(f"{self.MODEL_NAME} '{self.instance_name}': {call}: {var.name} (value reference "
                                 f"{vr}) is an output and cannot be set")

    def _checked_call(self, call: str, kind: type, method, vrs, *values):
        self._check_vrs(call, kind, vrs, writing=bool(values))
        return method(self, vrs, *values)

    @_fmi_entry
    def get_real(self, vrs):
        """fmi2GetReal, batched (_batched_get)."""
        return self._batched_get("real_out", "_real_out",
                                 lambda slf, v: slf._checked_call("fmi2GetReal", Real, Fmi2Slave.get_real, v), vrs)

    @_fmi_entry
    def get_integer(self, vrs):
        """fmi2GetInteger, batched like get_real."""
        return self._batched_get("int_out", "_int_out",
                                 lambda slf, v: slf._checked_call("fmi2GetInteger", Integer, Fmi2Slave.get_integer,
                                                                  v), vrs)

    @_fmi_entry
    def set_real(self, vrs, values):
        """fmi2SetReal. Inputs only, all finite: one scatter into the flat array; anything else (parameters, a
        non-finite value that must be reported by name): pythonfmu's per-variable path through the setters."""
        plan = self._batch_plan("in", vrs)
        if plan is not None and self._fmi_state != TERMINATED:
            vals = np.array(values, dtype=float)
            if vals.shape == plan.shape and np.isfinite(vals).all():
                self._in_flat[plan] = vals
                self._touched_flat[plan] = True
                return
        self._checked_call("fmi2SetReal", Real, Fmi2Slave.set_real, vrs, values)

    @_fmi_entry
    def set_integer(self, vrs, values):
        self._checked_call("fmi2SetInteger", Integer, Fmi2Slave.set_integer, vrs, values)

    @_fmi_entry
    def set_boolean(self, vrs, values):
        self._checked_call("fmi2SetBoolean", Boolean, Fmi2Slave.set_boolean, vrs, values)

    @_fmi_entry
    def set_string(self, vrs, values):
        self._checked_call("fmi2SetString", String, Fmi2Slave.set_string, vrs, values)

    @_fmi_entry
    def get_boolean(self, vrs):
        return self._checked_call("fmi2GetBoolean", Boolean, Fmi2Slave.get_boolean, vrs)

    @_fmi_entry
    def get_string(self, vrs):
        return self._checked_call("fmi2GetString", String, Fmi2Slave.get_string, vrs)

    # ------------------------------------------------------------------ registration
    def _register_parameter(self, p: Parameter):
        name = p.name
        desc = f"{p.description} [{p.unit}]"
        common = dict(causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed, description=desc,
                      getter=lambda: self._par[name], setter=lambda v: self._set_parameter(p, v))
        if isinstance(p.default, bool):
            var = Boolean(name, **common)
        elif isinstance(p.default, int):
            var = Integer(name, **common)
        elif isinstance(p.default, float):
            var = Real(name, **common)
        elif isinstance(p.default, str):
            var = String(name, **common)
        else:
            raise TypeError(f"parameter {name}: unsupported default {p.default!r}")
        self.register_variable(var, nested=False)

    def _register_input(self, spec: Input):
        shape = SHAPES[spec.shape](self.elements)
        self._inputs[spec.name] = np.array(np.broadcast_to(np.asarray(spec.start if spec.start is not None
                                                                        else np.nan, float), shape))
        self._touched[spec.name] = np.zeros(shape, bool)
        offset = sum(a.size for a in self._inputs.values()) - self._inputs[spec.name].size
        for k, (idx, sub) in enumerate(_labels(shape)):
            vname = f"{spec.name}{sub}"
            self._in_pos[len(self.vars)] = offset + k
            self.register_variable(Real(
                vname, causality=Fmi2Causality.input, variability=Fmi2Variability.continuous,
                description=f"{spec.description} [{spec.unit}]",
                getter=lambda n=spec.name, i=idx: self._effective_input(n)[i],
                setter=lambda v, n=spec.name, i=idx, vn=vname: self._set_input(n, i, vn, v)), nested=False)

    def _register_output(self, spec: Output):
        shape = SHAPES[spec.shape](self.elements)
        self._outputs[spec.name] = np.zeros(shape, int if spec.integer else float)
        positions = self._int_out_pos if spec.integer else self._real_out_pos
        offset = sum(self._outputs[o.name].size for o in self.OUTPUTS[:self.OUTPUTS.index(spec)]
                     if o.integer == spec.integer)
        for k, (idx, sub) in enumerate(_labels(shape)):
            positions[len(self.vars)] = offset + k
            desc = f"{spec.description} [{spec.unit}]"
            getter = lambda n=spec.name, i=idx: self._output_value(n, i)
            if spec.integer:
                var = Integer(f"{spec.name}{sub}", causality=Fmi2Causality.output,
                              variability=Fmi2Variability.discrete, description=desc, getter=getter)
            else:
                var = Real(f"{spec.name}{sub}", causality=Fmi2Causality.output,
                           variability=Fmi2Variability.continuous, description=desc, getter=getter)
            self.register_variable(var, nested=False)

    def _flatten_arrays(self):
        """Re-seat the input, touched and output arrays as views of flat arrays (registration order)."""
        def flat(arrays, dtype):
            out = np.zeros(sum(a.size for a in arrays.values()), dtype)
            offset = 0
            for name, a in arrays.items():
                view = out[offset:offset + a.size].reshape(a.shape)
                view[...] = a
                arrays[name] = view
                offset += a.size
            return out
        self._in_flat = flat(self._inputs, float)
        self._touched_flat = flat(self._touched, bool)
        reals = {o.name: self._outputs[o.name] for o in self.OUTPUTS if not o.integer}
        ints = {o.name: self._outputs[o.name] for o in self.OUTPUTS if o.integer}
        self._real_out = flat(reals, float)
        self._int_out = flat(ints, int)
        self._outputs.update(reals)
        self._outputs.update(ints)

    # ------------------------------------------------------------------ setters and getters
    def _set_parameter(self, p: Parameter, value):
        if self._initialized:
            raise ValueError(f"{p.name} is a fixed parameter and cannot change after initialization "
                             f"(got {value!r}, keeps {self._par[p.name]!r})")
        if isinstance(p.default, bool):
            value = bool(value)
        elif isinstance(p.default, int):
            value = int(value)
            if p.name == "boom.elements" and value != self.elements:
                raise ValueError(f"boom.elements is fixed at build time: this FMU was built for "
                                 f"{self.elements} elements, got {value!r} (rebuild with build_fmus.py --elements)")
        elif isinstance(p.default, float):
            value = float(value)
            if math.isnan(value) or (p.finite and not math.isfinite(value)):
                raise ValueError(f"{p.name} must be a {'finite ' if p.finite else ''}number, got {value!r}")
        else:
            value = str(value)
            if p.choices and value not in p.choices:
                raise ValueError(f"{p.name} must be one of {', '.join(map(repr, p.choices))}, got {value!r}")
        if isinstance(value, (int, float)) and not isinstance(value, bool):
            if (p.minimum is not None and value < p.minimum) or (p.maximum is not None and value > p.maximum):
                unit = f" {p.unit}" if p.unit not in ("", "-") else ""
                rule = " and ".join(x for x in ("" if p.minimum is None else f">= {p.minimum:g}{unit}",
                                                "" if p.maximum is None else f"<= {p.maximum:g}{unit}") if x)
                raise ValueError(f"{p.name} must be {rule}, got {value!r} (outside that range it is physically "
                                 f"meaningless or too costly; see its description)")
        self._par[p.name] = value

    def _set_input(self, name: str, idx: tuple, vname: str, value):
        value = float(value)
        if not math.isfinite(value):
            raise ValueError(f"input {vname} must be a finite number, got {value!r}")
        self._inputs[name][idx] = value
        self._touched[name][idx] = True

    def _effective_input(self, name: str) -> np.ndarray:
        follows = self._follows[name]
        if follows is None or self._touched[name].all():
            return self._inputs[name]
        return np.where(self._touched[name], self._inputs[name], float(self._par[follows]))

    def _output_value(self, name: str, idx: tuple):
        self._ensure_model()
        return self._outputs[name][idx]

    # ------------------------------------------------------------------ model life cycle
    def _ensure_model(self):
        """Build the kernel if there is none yet, or (before exit_initialization_mode) if parameters changed."""
        if self.model is not None and (self._initialized or self._built_par == self._par):
            return
        try:
            model = self._guard_model(self._make_model(dict(self._par)))
            state = model.initial_state()
        except ValueError as err:
            raise ValueError(f"{self.MODEL_NAME} '{self.instance_name}': {err}") from err
        self.model, self.state, self._built_par = model, state, dict(self._par)
        self._refresh_outputs()

    def _kernel_outputs(self) -> dict:
        """The kernel outputs that OUTPUTS publish (hook: a kernel may compute fewer than ``outputs``)."""
        return self.model.outputs(self.state)

    def _refresh_outputs(self):
        out = self._kernel_outputs()
        for spec in self.OUTPUTS:
            value = out[spec.key]
            if spec.scale != 1.0:
                value = np.asarray(value) * spec.scale
            target = self._outputs[spec.name]
            if np.shape(value) != target.shape:
                raise ValueError(f"kernel output {spec.key!r} has shape {np.shape(value)}, "
                                 f"expected {target.shape}")
            target[...] = value     # in place (a view of the flat array); integer outputs truncate like astype(int)

    def _require_state(self, call: str, *allowed: str):
        """Raise (pythonfmu: fmi2Fatal, with this message) unless the instance is in one of ``allowed``."""
        if self._fmi_state not in allowed:
            raise RuntimeError(f"{self.MODEL_NAME} '{self.instance_name}': {call} is not allowed in state "
                               f"{self._fmi_state} (allowed in: {', '.join(allowed)})")

    @_fmi_entry
    def setup_experiment(self, start_time, stop_time=None, tolerance=None):
        self._require_state("fmi2SetupExperiment", INSTANTIATED)
        start = float(start_time)
        if not math.isfinite(start):
            raise ValueError(f"fmi2SetupExperiment: startTime must be a finite number, got {start_time!r}")
        self._start_time = start

    @_fmi_entry
    def enter_initialization_mode(self):
        self._require_state("fmi2EnterInitializationMode", INSTANTIATED)
        self._fmi_state = INITIALIZATION_MODE

    @_fmi_entry
    def exit_initialization_mode(self):
        self._require_state("fmi2ExitInitializationMode", INITIALIZATION_MODE)
        self._ensure_model()
        self._initialized = True
        self._fmi_state = SLAVE_INITIALIZED

    @_fmi_entry
    def terminate(self):
        self._require_state("fmi2Terminate", SLAVE_INITIALIZED)
        self._fmi_state = TERMINATED

    def _refuse(self, message: str) -> bool:
        """Log ``message`` at error level and return False: fmi2Discard, the state unchanged."""
        self.log(f"{self.MODEL_NAME} '{self.instance_name}': {message}", Fmi2Status.error)
        return False

    def _work_budget(self, step_size: float) -> tuple[str, float, int, int] | None:
        """(step parameter, its value h, steps needed at least = ceil(H / h), step attempts allowed) for one
        fmi2DoStep of H = ``step_size``; None if the parameter table names no step length (the kernel's advance
        is then a fixed amount of work: the quasi-steady and prescribed thermal models)."""
        for key in ("solver.time_step", "solver.thermal_max_step"):
            if key in self._par:
                h = float(self._par[key])
                needed = math.ceil(step_size / h) if math.isfinite(h) and h > 0 else 1
                return key, h, needed, min(MAX_WORK_PER_DO_STEP, WORK_FLOOR + WORK_PER_STEP * needed)
        return None

    def _advance(self, t_end: float, inputs, budget: int | None):
        """The kernel's advance within ``budget`` step attempts (hook; the structural kernel takes
        max_attempts, the thermal kernel is counted through ``_guard_model``)."""
        if budget is not None and "max_attempts" in _keywords(self.model.advance):
            return self.model.advance(self.state, t_end, inputs, max_attempts=budget)
        self._work_used, self._work_budget_now = 0, budget
        try:
            return self.model.advance(self.state, t_end, inputs)
        finally:
            self._work_budget_now = None

    def _guard_model(self, model):
        """Hook: wrap a kernel whose advance takes no budget so that it counts its work (see ThermalFmuBase)."""
        return model

    def _count_work(self):
        """One step attempt of the running fmi2DoStep; raises WorkBudgetError past its budget."""
        self._work_used += 1
        if self._work_budget_now is not None and self._work_used > self._work_budget_now:
            raise WorkBudgetError(f"stopped after {self._work_budget_now} sub-step attempts, the work budget of "
                                  f"one fmi2DoStep")

    @_fmi_entry
    def do_step(self, current_time: float, step_size: float) -> bool:
        call = f"fmi2DoStep(currentCommunicationPoint = {current_time!r} s, communicationStepSize = {step_size!r} s)"
        if self._fmi_state != SLAVE_INITIALIZED:
            return self._refuse(f"{call} is not allowed in state {self._fmi_state} (allowed in: "
                                f"{SLAVE_INITIALIZED}, after fmi2ExitInitializationMode)")
        if not (math.isfinite(step_size) and step_size > 0.0):
            return self._refuse(f"{call}: communicationStepSize must be a finite number > 0 s")
        if not math.isfinite(current_time):
            return self._refuse(f"{call}: currentCommunicationPoint must be a finite number")
        t_kernel = current_time - self._start_time        # the kernel starts at t = 0 at the experiment's start
        t_end = t_kernel + step_size
        if self.kernel_time is not None:
            t_state = float(self.kernel_time(self.state))
            if abs(t_state - t_kernel) > TIME_TOL * max(1.0, abs(current_time)):
                return self._refuse(f"{call}: the FMU state is at t = {t_state + self._start_time!r} s (restore "
                                    f"the matching FMU state first); the state is unchanged")
        budget = self._work_budget(step_size)
        if budget is not None and budget[2] > MAX_WORK_PER_DO_STEP:
            key, h, needed, _ = budget
            return self._refuse(f"{call} would need at least {needed} steps of {key} = {h!r} s, more than the "
                                f"{MAX_WORK_PER_DO_STEP} one fmi2DoStep may take: use a shorter communication "
                                f"step; the state stays at t = {current_time:.9g} s")
        kernel_inputs = self._kernel_inputs({name: np.array(self._effective_input(name)) for name in self._inputs})
        try:
            state = self._advance(t_end, kernel_inputs, budget[3] if budget is not None else None)
        except self.SOLVER_ERRORS + (WorkBudgetError,) as err:
            why = ""
            if isinstance(err, WorkBudgetError) or "budget" in type(err).__name__.lower():
                why = (f" Work budget: {budget[3]} step attempts for this step ({WORK_FLOOR} + {WORK_PER_STEP} "
                       f"per {budget[0]} = {budget[1]!r} s); a value that makes the steps collapse (a tiny hub "
                       f"mass, a huge heat flux) or a communication step too long for it.") if budget else ""
            text = str(err).rstrip()
            return self._refuse(f"the step from t = {current_time:.9g} s to {current_time + step_size:.9g} s "
                                f"failed; the state stays at t = {current_time:.9g} s. {text}"
                                f"{'' if text.endswith('.') else '.'}{why}")
        self.state = state
        self._refresh_outputs()
        return True

    # ------------------------------------------------------------------ FMU state (whole solver state)
    def _reset_solver_caches(self):
        """Drop solver caches that live outside the kernel state (hook; called when a state is saved or restored).

        A cache that carries over between steps (e.g. a modified-Newton factorisation) steers the iterates. If it
        survived a save but not a restore, stepping from a restored state would differ from stepping on from the
        saved one at the solver-tolerance level. Resetting it at both points makes a rollback exact.
        """

    @_fmi_entry
    def _get_fmu_state(self) -> dict:
        self._reset_solver_caches()
        return {
            "format": STATE_FORMAT,
            "model": self.MODEL_NAME,
            "elements": self.elements,
            "parameters": dict(self._par),
            "inputs": {k: v.copy() for k, v in self._inputs.items()},
            "touched": {k: v.copy() for k, v in self._touched.items()},
            "initialized": self._initialized,
            "kernel": copy.deepcopy(self.state) if self._initialized else None,
            "start_time": self._start_time,
            "fmi_state": self._fmi_state,
        }

    @_fmi_entry
    def _set_fmu_state(self, state: dict):
        if isinstance(state, dict) and "error" in state:
            raise ValueError(state["error"])
        if not isinstance(state, dict) or state.get("format") != STATE_FORMAT:
            raise ValueError(f"FMU state: unknown format {state.get('format') if isinstance(state, dict) else state!r}")
        if state["model"] != self.MODEL_NAME or state["elements"] != self.elements:
            raise ValueError(f"FMU state belongs to {state['model']} with {state['elements']} elements, "
                             f"not to {self.MODEL_NAME} with {self.elements}")
        self._reset_solver_caches()
        self._par = dict(state["parameters"])
        self._start_time = float(state.get("start_time", 0.0))
        self._fmi_state = state.get("fmi_state", SLAVE_INITIALIZED if state["initialized"] else INSTANTIATED)
        for k in self._inputs:     # in place: the arrays are views of the flat storage
            self._inputs[k][...] = state["inputs"][k]
            self._touched[k][...] = state["touched"][k]
        if state["initialized"]:
            self._initialized = False        # lets _ensure_model rebuild if the parameters differ
            self._ensure_model()
            self.state = copy.deepcopy(state["kernel"])
            self._reset_solver_caches()
            self._refresh_outputs()
            self._initialized = True
        else:
            self._initialized = False
            self.model = self.state = self._built_par = None

    @staticmethod
    def _fmu_state_to_bytes(state: dict) -> bytes:
        try:
            return pickle.dumps(state, protocol=pickle.HIGHEST_PROTOCOL)
        except Exception as err:   # never raise here (see the module docstring); setting it back reports this
            return pickle.dumps({"error": f"FMU state: could not be serialized: {err!r}"})

    @staticmethod
    def _fmu_state_from_bytes(state: bytes) -> dict:
        try:
            return pickle.loads(state)
        except Exception as err:   # never raise here; _set_fmu_state raises with this message
            return {"error": f"FMU state: {len(state)} bytes could not be deserialized: {err!r}"}

    # ------------------------------------------------------------------ shipped-kernel check
    def _check_kernel_files(self):
        """Log a warning if the code in use is not the code this FMU shipped (see adopt_kernel).

        Python modules are shared per name across a process. So a second build of the same FMU runs the wrapper
        of the build loaded first, and FMUs that ship the same kernel package run the copy imported first.
        """
        if not self.build_info:
            return
        own = self.build_info.get("source_hash", "?")
        if MODULE_BUILD and MODULE_BUILD.get("source_hash") != own:
            self.log(f"{self.MODEL_NAME}: the wrapper modules in use come from another build of this FMU "
                     f"(source hash {MODULE_BUILD.get('source_hash', '?')[:12]}, this one {own[:12]}); "
                     f"that code is used", Fmi2Status.warning)
        mismatch = adopt_kernel(Path(self.resources))
        if mismatch:
            self.log(f"{self.MODEL_NAME}: {mismatch}", Fmi2Status.warning)


def adopt_kernel(resources: Path) -> str:
    """Inside an FMU (at import of the support module and for every instance): share the kernel package safely.

    Two FMUs that ship the same package (BoomThermal and BoomThermalQuasiSteady both ship fmus.thermal) share
    the copy imported first. The folder of that copy may be gone (fmpy's simulate_fmu deletes its extraction
    when it finishes), so this FMU's own copy is appended to the package's ``__path__``, and submodules that
    nobody has imported yet are found there. The SHA-256 of the files of the copy in use is recorded on the
    package. Returns a warning if this FMU shipped different files, else "".
    """
    info = read_build_info(str(resources))
    name, shipped = info.get("kernel_package"), info.get("kernel_files", {})
    if not name:
        return ""
    already = name in sys.modules
    package = importlib.import_module(name)
    record = getattr(package, "__boomsim_kernel_files__", None)
    if record is None:
        if already:   # imported from outside any boomsim FMU (e.g. the repository): hash the files on disk
            folder = Path(package.__file__).parent
            record = {f: file_sha256(folder / f) for f in shipped if (folder / f).is_file()}
        else:
            record = dict(shipped)
        package.__boomsim_kernel_files__ = record
    own = str(Path(resources, *name.split(".")))
    if own not in package.__path__:
        package.__path__.append(own)
    differing = sorted(f for f, digest in shipped.items() if record.get(f) != digest)
    if not differing:
        return ""
    return (f"{name} in this process is not the copy shipped in this FMU ({', '.join(differing)} differ; this "
            f"FMU's source hash {info.get('source_hash', '?')[:12]}); the copy imported first is used")


#: The build record next to this file: set when this module is the per-FMU copy inside an FMU. The copy then
#: adopts the kernel package before the wrapper imports it; every instance checks again (_check_kernel_files).
MODULE_BUILD = read_build_info(str(Path(__file__).parent))
if MODULE_BUILD:
    adopt_kernel(Path(__file__).parent)


# ---------------------------------------------------------------------- the thermal interface
#: Inputs and outputs of every thermal FMU (BoomThermal and its alternatives): the contract with the structural FMU.
THERMAL_INPUTS = (
    Input("rz", "nodes3", (0.0, 0.0, 1.0), "1",
          "Slope vector r_z of the cross-section at node k, global frame, from the structural FMU (Eq. 33)"),
    Input("boom_length", "scalar", None, "m",
          "Current boom length L(t); until the host sets it, it equals boom.initial_length",
          follows="boom.initial_length"),
    Input("boom_length_rate", "scalar", 0.0, "m/s", "Deployment speed dL/dt"),
)
THERMAL_OUTPUTS = (
    Output("T0", "T0", "nodes", "K", "Average temperature T^(0) at node k (Eq. 36)"),
    Output("T1", "T1", "nodes", "K", "Perturbation temperature T^(1) (sin phi, sun side +z) at node k (Eq. 36)"),
    Output("T2", "T2", "nodes", "K", "Perturbation temperature T^(2) (cos phi) at node k (Eq. 36)"),
    Output("shadowed_nodes", "shadowed_nodes", "scalar", "-",
           "Number of nodes whose sunlit face turned away from the sun (S clamped to 0)", integer=True),
)


#: Scene key -> (field of tube_heat.ThermalConfig or alternatives.PrescribedConfig, conversion to kernel units).
THERMAL_ROUTES: dict[str, tuple[str, Callable[[Any], Any] | None]] = {
    "boom.elements": ("elements", None),
    "boom.initial_length": ("initial_length", None),
    "boom.radius": ("radius", None),
    "boom.thickness": ("thickness", None),
    "boom.density": ("density", None),
    "boom.specific_heat": ("specific_heat", None),
    "boom.conductivity_axial": ("conductivity_axial", None),
    "boom.conductivity_circumferential": ("conductivity_circumferential", None),
    "boom.absorptivity": ("absorptivity", None),
    "boom.emissivity": ("emissivity", None),
    "heating.solar_flux": ("solar_flux", None),
    "heating.incidence_deg": ("incidence", math.radians),
    "heating.sun_on_time": ("sun_on_time", None),
    "heating.initial_temperature": ("initial_temperature", None),
    "heating.root_temperature": ("root_temperature", None),
    "heating.prescribed_T0": ("prescribed_T0", None),
    "heating.prescribed_T1": ("prescribed_T1", None),
    "solver.thermal_theta": ("theta", None),
    "solver.thermal_max_step": ("max_time_step", None),
    "solver.thermal_tolerance": ("temperature_tolerance", None),
}


def thermal_parameters(*names: str) -> tuple[Parameter, ...]:
    """Catalogue entries for these scene keys, routed to the thermal kernel's config (THERMAL_ROUTES)."""
    return tuple(parameter(name, *THERMAL_ROUTES[name]) for name in names)


class ThermalFmuBase(BoomFmuBase):
    """The thermal interface; a subclass names its kernel, its input type and its parameters."""

    KERNEL_PACKAGE = "fmus.thermal"
    INPUTS = THERMAL_INPUTS
    OUTPUTS = THERMAL_OUTPUTS
    INPUTS_TYPE: type = object    # the kernel's ThermalInputs

    @staticmethod
    def kernel_time(state):
        return state.t

    def _guard_model(self, model):
        # TubeHeat.advance takes no budget: count its sub-step attempts (accepted and rejected, each one call of
        # _substep) for this instance, so that do_step can stop it (WorkBudgetError, the state not advanced).
        substep = getattr(model, "_substep", None)
        if substep is not None:
            def counted(*args, **kwargs):
                self._count_work()
                return substep(*args, **kwargs)
            model._substep = counted
        return model

    def _kernel_outputs(self):
        # The published fields only: the powers and energy of TubeHeat.outputs are not FMU outputs.
        return self.model.field_outputs(self.state)

    def _kernel_inputs(self, inputs):
        return self.INPUTS_TYPE(rz=inputs["rz"], boom_length=float(inputs["boom_length"]),
                                boom_length_rate=float(inputs["boom_length_rate"]))
