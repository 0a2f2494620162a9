"""FMI 2.0 co-simulation plumbing shared by the boomsim FMU wrappers (pythonfmu 0.7.0). No physics.

A wrapper declares three tables and two hooks. The tables are its parameters (scene keys with defaults and
units), its inputs and its outputs. The hooks are ``_make_model(par)``, which builds the kernel from the
parameter values, and ``_kernel_inputs(inputs)``, which turns FMI input arrays into the kernel's input object.
This base class does the rest: it registers the variables in a stable order (parameters, then inputs, then
outputs), publishes node arrays as ``name[k]`` / ``name[k,i]`` (indices from 1) through getters and setters into
numpy arrays, validates values as they arrive, advances the kernel in ``do_step``, and saves, restores and
serialises the whole solver state.

Module name. ``build_fmus.py`` ships this file inside every FMU as ``<script>_support.py``, so that each FMU has
its own name. With pythonfmu 0.7.0 and fmpy 0.3.32, two FMUs in one process that bundle a module of the same name
end up sharing whichever copy was imported first. In the repository (tests, build time) it is ``fmus.fmu_support``.

Error reporting, as measured with pythonfmu 0.7.0 through fmpy 0.3.32:

- A Python exception raised in any callback (setter, ``exit_initialization_mode``, ``do_step``, state hooks)
  reaches the host as **fmi2Fatal (4)**, never fmi2Error (3). The log message is "Fatal py exception encountered:
  [<call>] <repr(exception)>". The pythonfmu C layer has no path from Python to fmi2Error. After such a call the
  instance keeps working, and the process survives.
- ``do_step`` returning False reaches the host as **fmi2Discard (2)**, with fmi2LastSuccessfulTime = start of the step.

So bad values raise ``ValueError`` whose message names the FMI variable (the scene key) and the value. This is
reported at the call that brought the value in (the setter) or at ``exit_initialization_mode`` (cross-checks by
the kernel). A solver failure (the kernel's ``RuntimeError`` subclass) is logged at error level and returns
False, so fmi2Discard. The state is left at the start of the step, and the host may restore a saved state and
retry with a smaller step.
"""
from __future__ import annotations

import copy
import hashlib
import json
import math
import pickle
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np
from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real, String
from pythonfmu.enums import Fmi2Status

BUILD_INFO_FILE = "boomsim_build.json"   # written into resources/ by build_fmus.py
DEFAULT_ELEMENTS = 10                    # paper: 10 elements for Figs. 3, 4 and section 4
STATE_FORMAT = 1                         # bump when the layout of the saved FMU state changes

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
    """

    name: str
    default: Any
    unit: str
    description: str
    field: str | None = None
    to_kernel: Callable[[Any], Any] | None = None
    choices: tuple[str, ...] = ()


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


class BoomFmuBase(Fmi2Slave):
    """Co-simulation slave around one boomsim kernel. Subclasses fill in the tables and the two hooks."""

    MODEL_NAME = "BoomFmu"
    KERNEL_PACKAGE = ""                      # e.g. "fmus.thermal", checked against the files shipped in the FMU
    PARAMETERS: tuple[Parameter, ...] = ()
    INPUTS: tuple[Input, ...] = ()
    OUTPUTS: tuple[Output, ...] = ()
    SOLVER_ERRORS: tuple[type[BaseException], ...] = ()

    def __init__(self, **kwargs):
        elements = kwargs.pop("elements", None)   # direct use from Python; inside an FMU the build record decides
        super().__init__(**kwargs)
        self.modelName = self.MODEL_NAME
        self.build_info = read_build_info(self.resources)
        n = elements if elements is not None else self.build_info.get("elements", DEFAULT_ELEMENTS)
        if isinstance(n, bool) or int(n) != n or n < 1:
            raise ValueError(f"boom.elements must be an integer >= 1, got {n!r}")
        self.elements = int(n)
        self.model = None
        self.state = None
        self._initialized = False
        self._built_par: dict | None = None
        self._par = {p.name: (self.elements if p.name == "boom.elements" else p.default) for p in self.PARAMETERS}
        self._inputs: dict[str, np.ndarray] = {}
        self._touched: dict[str, np.ndarray] = {}
        self._outputs: dict[str, np.ndarray] = {}
        for p in self.PARAMETERS:
            self._register_parameter(p)
        for spec in self.INPUTS:
            self._register_input(spec)
        for spec in self.OUTPUTS:
            self._register_output(spec)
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
        for idx, sub in _labels(shape):
            vname = f"{spec.name}{sub}"
            self.register_variable(Real(
                vname, causality=Fmi2Causality.input, variability=Fmi2Variability.continuous,
                description=f"{spec.description} [{spec.unit}]",
                getter=lambda n=spec.name, i=idx: self._effective_input(n)[i],
                setter=lambda v, n=spec.name, i=idx, vn=vname: self._set_input(n, i, vn, v)), nested=False)

    def _register_output(self, spec: Output):
        shape = SHAPES[spec.shape](self.elements)
        self._outputs[spec.name] = np.zeros(shape, int if spec.integer else float)
        for idx, sub in _labels(shape):
            desc = f"{spec.description} [{spec.unit}]"
            getter = lambda n=spec.name, i=idx: self._output_value(n, i)
            if spec.integer:
                var = Integer(f"{spec.name}{sub}", causality=Fmi2Causality.output,
                              variability=Fmi2Variability.discrete, description=desc, getter=getter)
            else:
                var = Real(f"{spec.name}{sub}", causality=Fmi2Causality.output,
                           variability=Fmi2Variability.continuous, description=desc, getter=getter)
            self.register_variable(var, nested=False)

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
            if not math.isfinite(value):
                raise ValueError(f"{p.name} must be a finite number, got {value!r}")
        else:
            value = str(value)
            if p.choices and value not in p.choices:
                raise ValueError(f"{p.name} must be one of {', '.join(map(repr, p.choices))}, got {value!r}")
        self._par[p.name] = value

    def _set_input(self, name: str, idx: tuple, vname: str, value):
        value = float(value)
        if not math.isfinite(value):
            raise ValueError(f"input {vname} must be a finite number, got {value!r}")
        self._inputs[name][idx] = value
        self._touched[name][idx] = True

    def _effective_input(self, name: str) -> np.ndarray:
        spec = next(s for s in self.INPUTS if s.name == name)
        if spec.follows is None:
            return self._inputs[name]
        return np.where(self._touched[name], self._inputs[name], float(self._par[spec.follows]))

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

    def _refresh_outputs(self):
        out = self.model.outputs(self.state)
        for spec in self.OUTPUTS:
            value = np.asarray(out[spec.key]) * spec.scale
            if value.shape != self._outputs[spec.name].shape:
                raise ValueError(f"kernel output {spec.key!r} has shape {value.shape}, "
                                 f"expected {self._outputs[spec.name].shape}")
            self._outputs[spec.name] = value.astype(int) if spec.integer else value.astype(float)

    def exit_initialization_mode(self):
        self._ensure_model()
        self._initialized = True

    def do_step(self, current_time: float, step_size: float) -> bool:
        if not (math.isfinite(step_size) and step_size > 0.0):
            raise ValueError(f"communicationStepSize must be a finite number > 0 s, got {step_size!r}")
        self._ensure_model()
        self._initialized = True
        t_end = current_time + step_size
        kernel_inputs = self._kernel_inputs({name: self._effective_input(name).copy() for name in self._inputs})
        try:
            state = self.model.advance(self.state, t_end, kernel_inputs)
        except self.SOLVER_ERRORS as err:
            self.log(f"{self.MODEL_NAME} '{self.instance_name}': the step from t = {current_time:.9g} s to "
                     f"{t_end:.9g} s failed; the state stays at t = {current_time:.9g} s. {err}", Fmi2Status.error)
            return False
        self.state = state
        self._refresh_outputs()
        return True

    # ------------------------------------------------------------------ FMU state (whole solver state)
    def _get_fmu_state(self) -> dict:
        return {
            "format": STATE_FORMAT,
            "model": self.MODEL_NAME,
            "elements": self.elements,
            "parameters": dict(self._par),
            "inputs": {k: v.copy() for k, v in self._inputs.items()},
            "touched": {k: v.copy() for k, v in self._touched.items()},
            "initialized": self._initialized,
            "kernel": copy.deepcopy(self.state) if self._initialized else None,
        }

    def _set_fmu_state(self, state: dict):
        if not isinstance(state, dict) or state.get("format") != STATE_FORMAT:
            raise ValueError(f"FMU state: unknown format {state.get('format') if isinstance(state, dict) else state!r}")
        if state["model"] != self.MODEL_NAME or state["elements"] != self.elements:
            raise ValueError(f"FMU state belongs to {state['model']} with {state['elements']} elements, "
                             f"not to {self.MODEL_NAME} with {self.elements}")
        self._par = dict(state["parameters"])
        for k in self._inputs:
            self._inputs[k] = state["inputs"][k].copy()
            self._touched[k] = state["touched"][k].copy()
        if state["initialized"]:
            self._initialized = False        # lets _ensure_model rebuild if the parameters differ
            self._ensure_model()
            self.state = copy.deepcopy(state["kernel"])
            self._refresh_outputs()
            self._initialized = True
        else:
            self._initialized = False
            self.model = self.state = self._built_par = None

    @staticmethod
    def _fmu_state_to_bytes(state: dict) -> bytes:
        return pickle.dumps(state, protocol=pickle.HIGHEST_PROTOCOL)

    @staticmethod
    def _fmu_state_from_bytes(state: bytes) -> dict:
        return pickle.loads(state)

    # ------------------------------------------------------------------ shipped-kernel check
    def _check_kernel_files(self):
        """Warn when the kernel package already imported in this process is not the one shipped in this FMU.

        Two FMUs that ship the same package (BoomThermal and BoomThermalQuasiSteady both ship fmus.thermal)
        share the copy imported first. That is harmless only if both were built from the same sources.
        """
        shipped = self.build_info.get("kernel_files", {})
        package = sys.modules.get(self.KERNEL_PACKAGE)
        if not shipped or package is None or getattr(package, "__file__", None) is None:
            return
        loaded_dir = Path(package.__file__).parent
        differing = [name for name, digest in shipped.items()
                     if not (loaded_dir / name).is_file() or file_sha256(loaded_dir / name) != digest]
        if differing:
            self.log(f"{self.MODEL_NAME}: {self.KERNEL_PACKAGE} was imported from {loaded_dir}, whose "
                     f"{', '.join(differing)} differ from the files shipped in this FMU (source hash "
                     f"{self.build_info.get('source_hash', '?')[:12]}); the loaded copy is used.",
                     Fmi2Status.warning)
