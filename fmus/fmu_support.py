"""FMI 2.0 co-simulation plumbing shared by the boomsim FMU wrappers (pythonfmu 0.7.0). No physics.

A wrapper declares three tables and two hooks. The tables are its parameters (scene keys; their defaults, units,
ranges and kernel fields are rows of ``parameters.toml``, the one parameter table, see ``parameters_for``), its
inputs and its outputs. The hooks are ``_make_model(par)``, which builds the kernel from the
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
(``_work_budget``, WORK_FLOOR), which the kernel's ``advance`` takes as ``max_attempts`` and enforces itself
(raising one of the wrapper's ``BUDGET_ERRORS``); past it, fmi2Discard with a log line saying why.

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

# The parameter table (parameters.toml) and its rules. In the repository: fmus.parameter_table; inside an FMU,
# build_fmus.py ships it as <script>_table.py next to this module (<script>_support.py), a name of its own.
if "." in __name__:
    from fmus import parameter_table as table
else:
    table = importlib.import_module(__name__.removesuffix("_support") + "_table")

BUILD_INFO_FILE = "boomsim_build.json"   # written into resources/ by build_fmus.py
DEFAULT_ELEMENTS = table.ROWS["boom.elements"].default     # paper: 10 elements for Figs. 3, 4 and section 4
MAX_ELEMENTS = table.ROWS["boom.elements"].maximum         # why 200: the row's description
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
    number where values outside are physically meaningless (the description says why). All of it comes from the
    row of ``parameters.toml`` (``row``), which the scene SCHEMA reads too: one rule, one message.
    """

    name: str
    default: Any
    unit: str
    description: str
    field: str | None = None
    to_kernel: Callable[[Any], Any] | None = None
    choices: tuple[str, ...] = ()
    finite: bool = True
    minimum: float | None = None      # physical range, refused by the setter naming the key (bounds inclusive
    maximum: float | None = None      # unless row.min_open / row.max_open)
    row: Any = None                   # the parameters.toml row (parameter_table.Row) with the rules and messages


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

#: Named conversions from a scene value to kernel units (the ``convert`` entry of a parameters.toml row).
CONVERSIONS: dict[str, Callable[[Any], Any]] = {
    "rpm_to_rad_per_s": lambda rpm: rpm * RPM,
    "deg_to_rad": math.radians,
    "heating_on": lambda mode: mode != "off",      # effects.heating -> StructuralConfig.thermal_loads
}


def _catalogue_entry(row) -> Parameter:
    return Parameter(row.key, row.python_type(row.default), row.unit, row.description, choices=row.choices,
                     finite=row.finite, minimum=row.minimum, maximum=row.maximum, row=row)


#: Every FMU parameter, keyed by its scene key, built from the one table ``parameters.toml`` (its rows: defaults
#: from Table 1 and sections 3-4 of the paper, units, ranges, the kernel field each FMU feeds). Each wrapper
#: picks the keys its kernel uses with ``parameters_for(model, *keys)``, so two FMUs that share a key share its
#: default, unit and range.
CATALOGUE: dict[str, Parameter] = {key: _catalogue_entry(row) for key, row in table.ROWS.items()}


def parameter(name: str, field: str | None = None, to_kernel: Callable[[Any], Any] | None = None,
              **overrides) -> Parameter:
    """The catalogue entry for ``name``, routed to kernel config ``field`` (optionally converted)."""
    return replace(CATALOGUE[name], field=field, to_kernel=to_kernel, **overrides)


def parameters_for(model: str, *names: str) -> tuple[Parameter, ...]:
    """The catalogue entries of ``names`` (in this order: the value-reference order), each routed to the kernel
    field that its table row gives for FMU ``model`` and converted by the row's ``convert``."""
    out = []
    for name in names:
        row = table.ROWS[name]
        if model not in row.fields:
            raise KeyError(f"{table.TABLE_FILE}: {name} names no kernel field for {model} (fields = {row.fields})")
        out.append(parameter(name, row.fields[model], CONVERSIONS[row.convert] if row.convert else None))
    return tuple(out)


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


class BoomFmuBase(Fmi2Slave):
    """Co-simulation slave around one boomsim kernel. Subclasses fill in the tables and the two hooks."""

    MODEL_NAME = "BoomFmu"
    KERNEL_PACKAGE = ""                      # e.g. "fmus.thermal", checked against the files shipped in the FMU
    PARAMETERS: tuple[Parameter, ...] = ()
    INPUTS: tuple[Input, ...] = ()
    OUTPUTS: tuple[Output, ...] = ()
    SOLVER_ERRORS: tuple[type[BaseException], ...] = ()
    BUDGET_ERRORS: tuple[type[BaseException], ...] = ()    # of those, the kernel's "work budget used" errors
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
        # the value-reference list of the last batch call per kind and its plan: a host repeats the same list
        # every step, and comparing two lists is cheaper than hashing a new tuple (see _batch_plan)
        self._last_plan: dict[str, tuple[list, Any]] = {}
        self._budgets: dict[float, Any] = {}     # step size -> _work_budget (cleared when a parameter changes)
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
        last = self._last_plan.get(kind)
        if last is not None and type(vrs) is list and last[0] == vrs:     # pythonfmu passes a list
            return last[1]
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
        self._last_plan[kind] = (list(key[1]), plan)
        return plan

    def _batched_get(self, kind, flat, call, vr_type, fallback, vrs):
        """Outputs only: one gather from the flat array ``flat`` (kind "real_out" or "int_out"); anything else:
        pythonfmu's per-variable path (``fallback``) after the checks of `_check_vrs`."""
        plan = self._batch_plan(kind, vrs)
        if plan is None:
            return self._checked_call(call, vr_type, fallback, vrs)
        if not self._initialized:           # before initialization the model is built on demand
            self._ensure_model()
        return flat[plan].tolist()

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
        return self._batched_get("real_out", self._real_out, "fmi2GetReal", Real, Fmi2Slave.get_real, vrs)

    @_fmi_entry
    def get_integer(self, vrs):
        """fmi2GetInteger, batched like get_real."""
        return self._batched_get("int_out", self._int_out, "fmi2GetInteger", Integer, Fmi2Slave.get_integer, vrs)

    @_fmi_entry
    def set_real(self, vrs, values):
        """fmi2SetReal. Inputs only, all finite: one scatter into the flat array; anything else (parameters, a
        non-finite value that must be reported by name): pythonfmu's per-variable path through the setters.

        Finite is tested on the sum: a NaN or an infinity makes it non-finite, and so does an overflow of
        finite values (then the per-variable path accepts them one by one)."""
        plan = self._batch_plan("in", vrs)
        if plan is not None and self._fmi_state != TERMINATED:
            try:
                if len(values) == len(plan) and math.isfinite(sum(values)):
                    self._in_flat[plan] = values     # all or nothing: numpy converts before it writes
                    self._touched_flat[plan] = True
                    return
            except (TypeError, ValueError):      # not numbers, or not one per value reference
                pass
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
            """(flat array, name -> its entries there)."""
            out, where = np.zeros(sum(a.size for a in arrays.values()), dtype), {}
            offset = 0
            for name, a in arrays.items():
                view = out[offset:offset + a.size].reshape(a.shape)
                view[...] = a
                arrays[name] = view
                where[name] = slice(offset, offset + a.size)
                offset += a.size
            return out, where
        self._in_flat, in_where = flat(self._inputs, float)
        self._touched_flat, _ = flat(self._touched, bool)
        reals = {o.name: self._outputs[o.name] for o in self.OUTPUTS if not o.integer}
        ints = {o.name: self._outputs[o.name] for o in self.OUTPUTS if o.integer}
        self._real_out, where = flat(reals, float)
        self._int_out, int_where = flat(ints, int)
        where.update(int_where)
        self._outputs.update(reals)
        self._outputs.update(ints)
        # what _input_arrays and _refresh_outputs walk every step, worked out once
        self._in_layout = [(name, in_where[name], None if a.ndim == 1 else a.shape) for name, a in self._inputs.items()]
        self._all_touched: set[str] = set()  # inputs whose every entry the host has set (see _input_arrays)
        self._in_follows = [(spec.name, spec.follows) for spec in self.INPUTS if spec.follows is not None]
        self._out_arrays = [(spec.key, self._outputs[spec.name], spec.scale) for spec in self.OUTPUTS
                            if self._outputs[spec.name].ndim]
        self._out_scalars = []              # (flat array, positions, kernel keys, scales or None) per type
        for integer, target in ((False, self._real_out), (True, self._int_out)):
            specs = [spec for spec in self.OUTPUTS if spec.integer == integer and not self._outputs[spec.name].ndim]
            if specs:
                positions = np.array([where[spec.name].start for spec in specs], dtype=np.intp)
                scales = np.array([spec.scale for spec in specs])
                self._out_scalars.append((target, positions, [spec.key for spec in specs],
                                          None if (scales == 1.0).all() else scales))

    # ------------------------------------------------------------------ setters and getters
    def _set_parameter(self, p: Parameter, value):
        if self._initialized:
            raise ValueError(f"{p.name} is a fixed parameter and cannot change after initialization "
                             f"(got {value!r}, keeps {self._par[p.name]!r})")
        if isinstance(p.default, bool):
            value = bool(value)
        elif isinstance(p.default, int):
            value = int(value)
        elif isinstance(p.default, float):
            value = float(value)
        else:
            value = str(value)
        problem = p.row.problem(value) if p.row is not None else None
        if problem:                  # the table's rule, in the words the scene uses too (parameter_table.Row)
            raise ValueError(problem)
        if p.name == "boom.elements" and value != self.elements:
            raise ValueError(f"boom.elements is fixed at build time: this FMU was built for "
                             f"{self.elements} elements, got {value!r} (rebuild with build_fmus.py --elements)")
        self._par[p.name] = value
        self._budgets.clear()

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
            model = self._make_model(dict(self._par))
            state = model.initial_state()
        except ValueError as err:
            raise ValueError(f"{self.MODEL_NAME} '{self.instance_name}': {err}") from err
        self.model, self.state, self._built_par = model, state, dict(self._par)
        self._refresh_outputs()

    def _kernel_outputs(self) -> dict:
        """The kernel outputs that OUTPUTS publish (hook: a kernel may compute fewer than ``outputs``)."""
        return self.model.outputs(self.state)

    def _refresh_outputs(self):
        """Copy the kernel's outputs into the flat output arrays: the node arrays one by one, the scalars of each
        type in one assignment. Anything unexpected (a wrong shape, a value that is not a number) goes through
        `_refresh_outputs_checked`, which names the output."""
        out = self._kernel_outputs()
        try:
            for key, target, scale in self._out_arrays:
                value = out[key]
                if value.shape != target.shape:
                    raise ValueError(key)
                target[...] = value if scale == 1.0 else value * scale
            for target, positions, keys, scales in self._out_scalars:
                values = np.array([out[k] for k in keys])
                if values.shape != positions.shape:
                    raise ValueError(keys)
                target[positions] = values if scales is None else values * scales
        except (AttributeError, TypeError, ValueError):
            self._refresh_outputs_checked(out)

    def _refresh_outputs_checked(self, out: dict):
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
        # say now what fmi2ExitInitializationMode will wait for: pythonfmu hands the host a message only when the
        # call that logged it returns, so a compile announced by the call that compiles arrives after it
        try:
            lines = self._pending_compiles()
        except Exception:                   # an announcement never fails the call
            lines = []
        for line in lines:
            self._announce(line)

    def _pending_compiles(self) -> list[str]:
        """Hook: the lines announcing the kernel compiles that building the model will run (empty: none)."""
        return []

    def _announce(self, line: str) -> None:
        """Log ``line`` (status ok) once per instance: a compile announced in fmi2EnterInitializationMode is not
        announced again when it starts."""
        announced = self.__dict__.setdefault("_announced", set())
        if line not in announced:
            announced.add(line)
            self.log(line)

    def _warn_if_numpy(self, loaded) -> None:
        """One warning per instance when a kernel loader fell back to numpy (``loaded.module`` None), with its
        reason (``loaded.message``)."""
        if loaded.module is None and not getattr(self, "_kernel_warned", False):
            self._kernel_warned = True
            self.log(f"{self.MODEL_NAME}: {loaded.message}", Fmi2Status.warning)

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
        """The kernel's advance within ``budget`` step attempts (None: a kernel without a step length, whose
        advance is a fixed amount of work and takes no budget)."""
        if budget is None:
            return self.model.advance(self.state, t_end, inputs)
        return self.model.advance(self.state, t_end, inputs, max_attempts=budget)

    @staticmethod
    def _step_call(current_time, step_size) -> str:
        """The fmi2DoStep call as the refusal messages name it."""
        return f"fmi2DoStep(currentCommunicationPoint = {current_time!r} s, communicationStepSize = {step_size!r} s)"

    def _step_budget(self, step_size: float):
        """`_work_budget` of ``step_size``, computed once per step size (the parameters are fixed after
        initialization; a parameter change or a restored FMU state clears the memo)."""
        try:
            return self._budgets[step_size]
        except KeyError:
            if len(self._budgets) >= 64:        # a host with ever new step sizes: do not grow without bound
                self._budgets.clear()
            budget = self._budgets[step_size] = self._work_budget(step_size)
            return budget

    def _input_arrays(self) -> dict[str, np.ndarray]:
        """The effective inputs for one advance, as arrays the kernel may keep: one copy of the flat input
        array (a later fmi2SetReal does not reach them), with each ``follows`` input's untouched entries
        replaced by its parameter value."""
        flat = self._in_flat.copy()
        arrays = {name: flat[where] if shape is None else flat[where].reshape(shape)
                  for name, where, shape in self._in_layout}
        for name, follows in self._in_follows:
            if name not in self._all_touched:
                touched = self._touched[name]
                if touched.all():           # stays so until a restored FMU state (which clears the set)
                    self._all_touched.add(name)
                else:
                    arrays[name] = np.where(touched, arrays[name], float(self._par[follows]))
        return arrays

    @_fmi_entry
    def do_step(self, current_time: float, step_size: float) -> bool:
        if self._fmi_state != SLAVE_INITIALIZED:
            return self._refuse(f"{self._step_call(current_time, step_size)} is not allowed in state "
                                f"{self._fmi_state} (allowed in: {SLAVE_INITIALIZED}, after "
                                f"fmi2ExitInitializationMode)")
        if not (math.isfinite(step_size) and step_size > 0.0):
            return self._refuse(f"{self._step_call(current_time, step_size)}: communicationStepSize must be a finite "
                                f"number > 0 s")
        if not math.isfinite(current_time):
            return self._refuse(f"{self._step_call(current_time, step_size)}: currentCommunicationPoint must be a "
                                f"finite number")
        t_kernel = current_time - self._start_time        # the kernel starts at t = 0 at the experiment's start
        t_end = t_kernel + step_size
        if self.kernel_time is not None:
            t_state = float(self.kernel_time(self.state))
            if abs(t_state - t_kernel) > TIME_TOL * max(1.0, abs(current_time)):
                return self._refuse(f"{self._step_call(current_time, step_size)}: the FMU state is at t = "
                                    f"{t_state + self._start_time!r} s (restore the matching FMU state first); the "
                                    f"state is unchanged")
        budget = self._step_budget(step_size)
        if budget is not None and budget[2] > MAX_WORK_PER_DO_STEP:
            key, h, needed, _ = budget
            return self._refuse(f"{self._step_call(current_time, step_size)} would need at least {needed} steps of "
                                f"{key} = {h!r} s, more than the {MAX_WORK_PER_DO_STEP} one fmi2DoStep may take: use "
                                f"a shorter communication step; the state stays at t = {current_time:.9g} s")
        kernel_inputs = self._kernel_inputs(self._input_arrays())
        try:
            state = self._advance(t_end, kernel_inputs, budget[3] if budget is not None else None)
        except self.SOLVER_ERRORS as err:
            why = ""
            if isinstance(err, self.BUDGET_ERRORS):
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
        self._budgets.clear()
        self._start_time = float(state.get("start_time", 0.0))
        self._fmi_state = state.get("fmi_state", SLAVE_INITIALIZED if state["initialized"] else INSTANTIATED)
        self._all_touched.clear()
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


class ThermalFmuBase(BoomFmuBase):
    """The thermal interface; a subclass names its kernel, its input type and its parameters."""

    KERNEL_PACKAGE = "fmus.thermal"
    INPUTS = THERMAL_INPUTS
    OUTPUTS = THERMAL_OUTPUTS
    INPUTS_TYPE: type = object    # the kernel's ThermalInputs

    @staticmethod
    def kernel_time(state):
        return state.t

    def _kernel_outputs(self):
        # The published fields only: the powers and energy of TubeHeat.outputs are not FMU outputs.
        return self.model.field_outputs(self.state)

    def _kernel_inputs(self, inputs):
        return self.INPUTS_TYPE(rz=inputs["rz"], boom_length=float(inputs["boom_length"]),
                                boom_length_rate=float(inputs["boom_length_rate"]))
