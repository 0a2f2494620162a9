"""The co-simulation master: loads the FMUs of a scene, couples them, records the run.

The master knows the FMUs only through their modelDescription.  The coupling interface (FMU contract):

    structural  inputs  T0[k], T1[k], T2[k]                 <- thermal outputs          (heating != off)
    thermal     inputs  rz[k,i]                             <- structural outputs       (heating = coupled)
                        boom_length, boom_length_rate       <- structural outputs       (heating != off)

with k = 1..n+1 nodes (n = boom.elements) and i = 1..3.  Every connection is checked before the run
(the variable exists, has the right causality, is Real), so a replaced FMU (``heating.fmu``, ``boom.fmu``)
that does not fit is an `InterfaceError` naming the variable.  For ``heating = "prescribed"`` the
thermal inputs are optional (connected if declared); ``"one-way"`` leaves ``rz`` unconnected, so the
thermal FMU keeps its start (undeformed) values.

Coupling schemes over one communication step [t_n, t_n + H], inputs held constant over the step:

- ``jacobi``: both FMUs step from the outputs at t_n (each sees the other one step late).
- ``gauss-seidel``: the thermal FMU steps with rz(t_n), then the structure with T(t_n+1).  This is
  the order of the paper's per-step loop (solar load from the current r_z, then Eq. 31 with the new T).
- ``iterative``: the Gauss-Seidel pass is repeated from saved FMU states: the thermal FMU is re-stepped
  with the newest rz(t_n+1) and, while the temperatures it returns changed by ``run.coupling_tolerance``
  [K] or more, the structure is re-stepped with them, up to ``run.coupling_max_iterations`` structural
  passes.  The converged step solves the implicit (fixed-point) coupling.  Steps that hit the limit are
  counted in run.json and warned about; the last iterate is kept.

Input hold (``run.input_hold``).  ``constant`` (default): each FMU holds the latest value it was given over
the step, as above; every scheme is then first order in H.  ``midpoint``: the value held is the one at the
middle of the step, so the exchanged load is integrated to second order (the trapezoidal rule for a
linear dependence): where the step-end value is already known it is interpolated, (u_n + u_{n+1})/2
(Gauss-Seidel's temperatures, every iterate of ``iterative``), otherwise extrapolated from the last two
communication points, u_n + (u_n - u_{n-1})/2 (Jacobi both ways, the first thermal pass).  The first step
has no history and holds u_0.  Measured on the toy FMUs (tests/test_master.py): second order for all three
schemes.

Recorded coupling columns (heating on): ``coupling_residual`` [K] = max over exchanged temperatures of
|T at the step end - T the structure held over the step| (Jacobi: the lag; Gauss-Seidel: 0;
iterative: the last iterate change, i.e. the convergence measure); ``coupling_residual_rz`` [1] =
max |rz at the step end - rz the thermal FMU held| (0 for iterative); ``coupling_iterations``.
"""
from __future__ import annotations

import atexit
import ctypes
import datetime as _dt
import itertools
import math
import os
import platform
import re
import time
import traceback
import warnings
import zipfile
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import fmu_cache
from .errors import InputError, InterfaceError, SimulationError
from .results import OutputError, Recorder, Results, RunFolder, write_json
from .scene import Scene

STRUCTURAL, THERMAL = "structural", "thermal"
RUN_JSON_INTERVAL = 30.0   # s of wall time between run.json progress updates
LOG_KEEP = 200             # FMU log messages kept per FMU (the most recent ones)
STATUS_NAMES = ("ok", "warning", "discard", "error", "fatal", "pending")
_RZ = re.compile(r"^rz\[(\d+),(\d+)\]$")
_NODE = re.compile(r"^(T[012])\[(\d+)\]$")


# --------------------------------------------------------------------------------------------------
# One FMU
# --------------------------------------------------------------------------------------------------
def _fmi_function(fmu, name: str):
    """``fmu.<name>`` as a plain callable(*args) that raises fmpy's FMICallException above fmi2Warning.

    Without an fmpy call logger this is the ctypes function itself plus the status check (fmpy's own
    wrapper adds two Python calls and a logger test to every call); with a logger it is fmpy's wrapper.
    """
    from fmpy.fmi1 import FMICallException
    wrapped = getattr(fmu, name)
    c_fun = getattr(fmu, "_functions", {}).get(name)
    if c_fun is None or getattr(fmu, "fmiCallLogger", None) is not None:
        return wrapped

    def call(*args):
        status = c_fun(*args)
        if status > 1:                      # fmi2Warning: fmpy does not raise either
            raise FMICallException(function=name, status=status)
        return status
    return call


class _Block:
    """Preallocated value-reference and value buffers for one vectorised fmi2Get/SetReal call."""

    def __init__(self, fmu, vrs, kind="Real", timer=None, current=None, role=""):
        from fmpy.fmi2 import fmi2Boolean, fmi2Integer, fmi2Real, fmi2ValueReference
        ctype = {"Real": fmi2Real, "Integer": fmi2Integer, "Boolean": fmi2Boolean}[kind]
        self.n = len(vrs)
        self.vr = (fmi2ValueReference * self.n)(*vrs)
        self.buf = (ctype * self.n)()
        self.view = np.ctypeslib.as_array(self.buf) if self.n else np.empty(0)
        self._get = _fmi_function(fmu, f"fmi2Get{kind}")
        self._set = _fmi_function(fmu, f"fmi2Set{kind}")
        self.fmu = fmu
        self.timer = timer if timer is not None else [0.0]   # accumulated time inside the FMI call [s]
        self.current, self.role = (current if current is not None else {}), role   # who is being called

    def fetch(self) -> None:
        """fmi2Get<kind> into ``view`` (no copy)."""
        self.current["role"] = self.role
        c0 = time.perf_counter()
        self._get(self.fmu.component, self.vr, self.n, self.buf)
        self.timer[0] += time.perf_counter() - c0

    def get(self) -> np.ndarray:
        if self.n:
            self.fetch()
        return self.view.astype(float)

    def set(self, values) -> None:
        if self.n:
            self.view[:] = values
            self.current["role"] = self.role
            c0 = time.perf_counter()
            self._set(self.fmu.component, self.vr, self.n, self.buf)
            self.timer[0] += time.perf_counter() - c0


class _Gather:
    """All recordable outputs of one FMU as one float array: its Real, Integer and Boolean blocks in order."""

    def __init__(self, blocks):
        self.n = sum(b.n for b in blocks)
        self.parts, offset = [], 0
        for b in blocks:
            if b.n:
                self.parts.append((b, slice(offset, offset + b.n)))
            offset += b.n

    def get(self) -> np.ndarray:
        y = np.empty(self.n)
        for b, where in self.parts:
            b.fetch()
            y[where] = b.view
        return y


class Participant:
    """One loaded FMU: its modelDescription, its fmpy instance and what it logged.

    Parameters
    ----------
    role : str
        ``"structural"`` or ``"thermal"``.
    path : Path
        The ``.fmu`` file.
    key : str
        Scene key that chose this FMU (``boom.fmu`` or ``heating.fmu``), named in error messages.
    """

    def __init__(self, role: str, path: Path, key: str):
        from fmpy import read_model_description
        self.role, self.path, self.key = role, Path(path), key
        if not self.path.is_file():
            raise InputError(f"{key}: no such FMU file '{self.path}'")
        self.problems: list[str] = []       # modelDescription validation findings (reported, not fatal)
        try:
            try:
                self.md = read_model_description(str(self.path))
            except Exception as exc:
                problems = getattr(exc, "problems", None)
                if not problems:
                    raise
                # fmpy's schema/consistency check failed (e.g. an Integer output left "continuous"):
                # the FMU may still run; read it unvalidated and report the findings in run.json.
                self.md = read_model_description(str(self.path), validate=False)
                self.problems = [str(p) for p in problems]
        except Exception as exc:                       # not a zip, no/invalid modelDescription.xml
            text = str(exc).splitlines()[0] if str(exc) else ""
            raise InputError(f"{key}: '{self.path}' is not a valid FMU ({type(exc).__name__}: {text})") from None
        if self.md.fmiVersion != "2.0" or self.md.coSimulation is None:
            raise InputError(f"{key}: '{self.path.name}' is not an FMI 2.0 co-simulation FMU "
                             f"(fmiVersion {self.md.fmiVersion})")
        self.vars = {v.name: v for v in self.md.modelVariables}
        self.label = f"{role} FMU {self.path.name}"
        self._check_python_slave()
        self.log: deque = deque(maxlen=LOG_KEEP)
        self.fmu = None
        self.initialized = False             # fmi2ExitInitializationMode returned OK (fmi2Terminate allowed)
        self.last_status = 0                 # worst fmi2Status returned by a failed call (3 error, 4 fatal)
        self.digest = fmu_cache.file_digest(self.path)

    def _check_python_slave(self) -> None:
        """A pythonfmu FMU (``resources/slavemodule.txt``) must ship the slave module it names.

        Without it, pythonfmu 0.7.0's fmi2Instantiate crashes the process (segmentation fault, measured) instead
        of returning NULL, so this is checked on the file before any FMI call.
        """
        import zipfile
        try:
            with zipfile.ZipFile(self.path) as z:
                names = set(z.namelist())
                if "resources/slavemodule.txt" not in names:
                    return
                module = z.read("resources/slavemodule.txt").decode("utf-8", "replace").strip()
        except (OSError, zipfile.BadZipFile, KeyError):
            return
        if not module or not ({f"resources/{module}.py", f"resources/{module}/__init__.py"} & names):
            raise InputError(f"{self.key}: '{self.path}' is damaged: its Python slave module '{module}' "
                             f"(resources/{module}.py) is missing; rebuild the FMU")

    # -- interface checks -----------------------------------------------------------------------
    def require(self, name: str, causality: str, purpose: str):
        """The variable ``name``, checked to exist with ``causality`` and type Real."""
        v = self.vars.get(name)
        if v is None:
            raise InterfaceError(f"{self.label} has no variable '{name}' ({purpose})")
        if v.causality != causality:
            raise InterfaceError(f"{self.label}: variable '{name}' has causality '{v.causality}', "
                                 f"expected '{causality}' ({purpose})")
        if v.type != "Real":
            raise InterfaceError(f"{self.label}: variable '{name}' is {v.type}, expected Real ({purpose})")
        return v

    def has(self, name: str, causality: str) -> bool:
        v = self.vars.get(name)
        return v is not None and v.causality == causality

    def outputs(self):
        """Recordable outputs (Real, Integer, Boolean) in modelDescription order."""
        return [v for v in self.md.modelVariables
                if v.causality == "output" and v.type in ("Real", "Integer", "Boolean")]

    # -- life cycle -----------------------------------------------------------------------------
    def instantiate(self, cache: Path | None) -> None:
        from fmpy.fmi2 import FMU2Slave
        unzipdir = fmu_cache.unpacked(self.path, cache)
        self.instance_name = f"{self.role}-{next(_INSTANCE_IDS)}"
        _LOG_SINKS[self.instance_name] = self.log
        fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=str(unzipdir),
                        modelIdentifier=self.md.coSimulation.modelIdentifier,
                        instanceName=self.instance_name)
        _LIBRARIES.setdefault(fmu.dll._handle, fmu.dll)
        fmu.instantiate(callbacks=_callbacks(), loggingOn=True)   # raises if fmi2Instantiate returned NULL
        self.fmu = fmu                      # only a real instance: no FMI call ever gets a NULL component

    def apply(self, values: dict) -> None:
        """Set start values (already converted to the declared types), grouped by type."""
        groups: dict[str, tuple[list, list]] = {}
        for name, value in values.items():
            v = self.vars[name]
            vrs, vals = groups.setdefault(v.type, ([], []))
            vrs.append(v.valueReference)
            vals.append(value)
        for kind, (vrs, vals) in groups.items():
            getattr(self.fmu, f"set{kind}")(vrs, vals)

    def messages(self, min_status: int = 0) -> list[str]:
        """Logged messages at or above a status (1 = warning), formatted ``status: text``."""
        return [f"{STATUS_NAMES[s] if s < len(STATUS_NAMES) else s}: {m}" for s, _, m in self.log
                if s >= min_status]

    def reason(self) -> str:
        """One line: the FMU's last error message (the exception text for a pythonfmu FMU)."""
        for status, _, text in reversed(self.log):
            if status >= 2 and text.strip():
                return _exception_text(text)
        return "no message logged by the FMU"

    def info(self) -> dict:
        md = self.md
        return {"path": str(self.path.resolve()), "sha256": self.digest, "model_name": md.modelName,
                "guid": md.guid, "version": md.version, "generation_tool": md.generationTool,
                "generation_date": md.generationDateAndTime, "description": md.description,
                "fmi_version": md.fmiVersion, "scene_key": self.key,
                "model_description_problems": self.problems}

    def close(self) -> None:
        """End the instance as FMI 2.0 allows after its last status.

        - fmi2Fatal: no further call at all (FMI 2.0, 2.1.3); the instance is leaked.  This also avoids
          a pythonfmu 0.7.0 bug: after a Python exception in a callback, its handler has already
          DECREF'd the slave object, and fmi2FreeInstance DECREFs it again (heap corruption that
          segfaults at a later garbage collection).
        - fmi2Error, or never initialised: fmi2FreeInstance only (fmi2Terminate is not allowed there).
        - otherwise: fmi2Terminate, then fmi2FreeInstance.
        The shared library is never unloaded (fmpy's freeInstance() would dlclose it and run the
        library's destructors, see `_release_pythonfmu_state`).
        """
        if self.fmu is None:
            return
        fmu, self.fmu = self.fmu, None
        if self.last_status >= 4:
            _LEAKED.append(fmu)
            return
        calls = [lambda: fmu.fmi2FreeInstance(fmu.component)]
        if self.last_status < 3 and self.initialized:
            calls.insert(0, fmu.terminate)
        for call in calls:
            try:
                call()
            except Exception:
                pass
        _LOG_SINKS.pop(getattr(self, "instance_name", ""), None)


# fmpy's addLoggerProxy (which formats the variadic C arguments) keeps ONE Python logger per process:
# a second registration redirects every FMU's messages to it.  So all instances share one logger that
# dispatches on the instance name, and it is re-registered at each instantiation (in case other code
# in the process registered its own meanwhile).
_LOG_SINKS: dict[str, deque] = {}
_LIBRARIES: dict = {}        # dlopen handle -> ctypes library of every FMU loaded (never unloaded)
_LEAKED: list = []           # instances that returned fmi2Fatal: no FMI call is allowed on them any more


def keep_library(dll) -> None:
    """Put a ctypes library loaded elsewhere (e.g. by code using fmpy directly) under the exit-time
    pythonfmu fix of `_release_pythonfmu_state`; such code must not dlclose it (fmpy's freeInstance)."""
    _LIBRARIES.setdefault(dll._handle, dll)


@atexit.register
def _release_pythonfmu_state() -> None:
    """Reset pythonfmu's process state while the interpreter and the libraries are still alive.

    pythonfmu 0.7.0 (libpythonfmu-export, one copy per FMU binary) keeps a static
    ``std::shared_ptr<PyState> pyState``.  At process exit its C++ static destructor frees the state,
    and then the library destructor ``onLibraryUnload`` calls ``finalizePythonInterpreter()``
    (``pyState = nullptr``) on the destroyed pointer, decrementing a count inside freed heap memory.
    glibc then often aborts the exit ("corrupted double-linked list", status 134) after a run that
    succeeded.  Calling the exported ``finalizePythonInterpreter`` first releases the state normally,
    so both exit-time calls find an empty pointer.  Libraries without that symbol are left alone.
    """
    for dll in _LIBRARIES.values():
        try:
            finalize = dll.finalizePythonInterpreter
        except AttributeError:
            continue
        finalize.restype = None
        finalize.argtypes = []
        finalize()
_INSTANCE_IDS = itertools.count(1)
_CALLBACKS = []


def _dispatch_log(_env, name, status, category, message):
    sink = _LOG_SINKS.get(name.decode("utf-8", "replace") if name else "")
    if sink is not None:
        sink.append((int(status), category.decode("utf-8", "replace") if category else "",
                     message.decode("utf-8", "replace") if message else ""))


def _callbacks():
    from fmpy.fmi1 import calloc, free
    from fmpy.fmi2 import (fmi2CallbackAllocateMemoryTYPE, fmi2CallbackFreeMemoryTYPE,
                           fmi2CallbackFunctions, fmi2CallbackLoggerTYPE)
    if not _CALLBACKS:
        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(_dispatch_log)
        cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        _CALLBACKS.append(cb)                       # module lifetime: the C side keeps pointers to it
    cb = _CALLBACKS[0]
    try:
        from fmpy.logging import addLoggerProxy
        cb.logger = fmi2CallbackLoggerTYPE(_dispatch_log)
        addLoggerProxy(ctypes.byref(cb))
    except Exception:                               # no proxy library: messages arrive unformatted
        pass
    return cb


def _exception_text(text: str) -> str:
    """Reduce a logged pythonfmu traceback ("...\\nValueError('boom.radius must be > 0')") to its message."""
    last = [ln for ln in text.strip().splitlines() if ln.strip()][-1].strip()
    m = re.match(r"^(\w+(?:Error|Exception|Warning))\((['\"])(.*)\2\)$", last, re.S)
    if m:
        return f"{m.group(1)}: {m.group(3)}"
    return last


# --------------------------------------------------------------------------------------------------
# Planning: which FMUs, which connections
# --------------------------------------------------------------------------------------------------
@dataclass
class Plan:
    """What `run` will do: the FMU files per role and the variable names exchanged."""

    fmus: dict[str, tuple[Path, str]]                      # role -> (path, scene key)
    s_to_t: list[str] = field(default_factory=list)        # structural outputs -> thermal inputs
    t_to_s: list[str] = field(default_factory=list)        # thermal outputs -> structural inputs


def resolve_fmus(scene: Scene, cache: Path | None = None) -> dict[str, tuple[Path, str]]:
    """The FMU file per role for a scene, building project FMUs into the cache when needed."""
    heating = scene["effects.heating"]
    wanted: dict[str, tuple[str, str]] = {}
    if scene["boom.fmu"]:
        wanted[STRUCTURAL] = (scene["boom.fmu"], "boom.fmu")
    else:
        wanted[STRUCTURAL] = ("BoomStructure", "boom.fmu")
    if heating != "off":
        choice = scene["heating.fmu"] or ("BoomThermalPrescribed" if heating == "prescribed" else "BoomThermal")
        wanted[THERMAL] = (choice, "heating.fmu")
    names = [v for v, _ in wanted.values() if v in fmu_cache.BUILT_FMUS]
    for v, key in wanted.values():
        if v not in fmu_cache.BUILT_FMUS and not (v.endswith(".fmu") or os.sep in v or "/" in v):
            raise InputError(f"{key}: '{v}' is neither an FMU path nor one of {', '.join(fmu_cache.BUILT_FMUS)}")
    built = fmu_cache.built_fmus(names, scene["boom.elements"], cache) if names else {}
    damaged = [n for n, path in built.items() if not zipfile.is_zipfile(path)]
    if damaged:                              # a cached build cut short or overwritten: remove it, build it again
        for n in damaged:
            built[n].unlink(missing_ok=True)
        built.update(fmu_cache.built_fmus(damaged, scene["boom.elements"], cache))
    return {role: (built.get(v, Path(v)), key) for role, (v, key) in wanted.items()}


def plan_connections(scene: Scene, parts: dict[str, Participant]) -> Plan:
    """Check the coupling interface of the loaded FMUs and list the exchanged variables.

    Raises
    ------
    InterfaceError
        A variable the scene's coupling needs is missing, has the wrong causality or is not Real; or
        the FMUs are built for another node count than ``boom.elements + 1``.
    """
    nodes = scene["boom.elements"] + 1
    s = parts[STRUCTURAL]
    plan = Plan({r: (p.path, p.key) for r, p in parts.items()})
    rz_nodes = sorted({int(m.group(1)) for name in s.vars if (m := _RZ.match(name))})
    if rz_nodes and rz_nodes[-1] != nodes:
        raise InterfaceError(f"boom.elements = {scene['boom.elements']} but the {s.label} has "
                             f"{rz_nodes[-1]} nodes (rz[k,i], k = 1..{rz_nodes[-1]}): choose boom.elements = "
                             f"{rz_nodes[-1] - 1} or another FMU")
    if THERMAL not in parts:
        return plan
    th = parts[THERMAL]
    heating = scene["effects.heating"]
    extra = sorted((int(m.group(2)), n) for n in th.vars if (m := _NODE.match(n)) and int(m.group(2)) > nodes)
    if extra:
        raise InterfaceError(f"{th.label} has '{extra[0][1]}': it is built for more nodes than "
                             f"boom.elements + 1 = {nodes}")
    temps = [f"T{j}[{k}]" for j in range(3) for k in range(1, nodes + 1)]
    for name in temps:
        th.require(name, "output", f"temperatures for the structure, heating = '{heating}'")
        s.require(name, "input", f"temperatures from the thermal FMU, heating = '{heating}'")
        plan.t_to_s.append(name)
    geometry = ["boom_length", "boom_length_rate"]
    rz = [f"rz[{k},{i}]" for k in range(1, nodes + 1) for i in range(1, 4)]
    if heating == "coupled":
        inputs, optional = geometry + rz, []
    elif heating == "one-way":
        inputs, optional = geometry, []
    else:                                   # prescribed: whatever the FMU takes
        inputs, optional = [], geometry + rz
    for name in inputs:
        th.require(name, "input", f"heating = '{heating}'")
        s.require(name, "output", f"input of the thermal FMU, heating = '{heating}'")
        plan.s_to_t.append(name)
    for name in optional:
        if th.has(name, "input"):
            s.require(name, "output", f"input of the thermal FMU, heating = '{heating}'")
            plan.s_to_t.append(name)
    return plan


def _columns(parts: dict[str, Participant]) -> tuple[list[str], dict[str, list]]:
    """CSV column names (role prefix only on a clash) and the recorded outputs per role."""
    outs = {r: p.outputs() for r, p in parts.items()}
    count: dict[str, int] = {}
    for vs in outs.values():
        for v in vs:
            count[v.name] = count.get(v.name, 0) + 1
    cols = ["time"]
    for r, vs in outs.items():
        cols += [f"{r}.{v.name}" if count[v.name] > 1 else v.name for v in vs]
    return cols, outs


# --------------------------------------------------------------------------------------------------
# The run
# --------------------------------------------------------------------------------------------------
def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


def _schedule(end_time: float, h: float):
    """(n whole steps, t(i), whether a clipped last step follows): the arithmetic of `_steps`, without a list."""
    n = int(math.floor(end_time / h + 1e-9))
    h_ns = round(h * 1e9)
    if h_ns > 0 and h_ns / 1e9 == h:
        def time_of(i):
            return (i * h_ns) / 1e9
    else:
        def time_of(i):
            return i * h
    return n, time_of, end_time - time_of(n) > 1e-9 * end_time


def _step_count(end_time: float, h: float) -> int:
    """Number of communication steps of `_steps` (without building it)."""
    n, _, tail = _schedule(end_time, h)
    return n + int(tail)


def _iter_steps(end_time: float, h: float):
    """Yield (t_n, H_n, t_{n+1}) of `_steps` one at a time (the last t_{n+1} is end_time): the run streams its
    schedule, so its memory does not grow with the number of steps."""
    n, time_of, tail = _schedule(end_time, h)
    t = time_of(0)
    for i in range(n):
        t1 = time_of(i + 1)
        yield t, t1 - t, (end_time if i == n - 1 and not tail else t1)
        t = t1
    if tail:
        yield t, end_time - t, end_time


def _steps(end_time: float, h: float) -> list[tuple[float, float]]:
    """Communication intervals (t_n, H_n), the last one clipped; no accumulated round-off.

    When H is a whole number of nanoseconds (any step typed in decimal up to 9 places), t_n = (n H_ns) / 1e9:
    the correctly rounded time, which is what a master with integer time (libcosim: nanoseconds) passes to
    fmi2DoStep, so both hosts give the FMUs bit-identical times (n H in floating point differs from it in the
    last bit for some n, e.g. 3 x 0.01 = 0.030000000000000002); otherwise t_n = n H.

    H_n = t_{n+1} - t_n in floating point (exact by Sterbenz's lemma), not H: then t_n + H_n == t_{n+1}, so an
    FMU's own end time t + H lands on the next communication point, and it is what libcosim passes
    (``to_double_duration(d, t)`` is defined so that t + d is preserved): e.g. H_3 = 0.009999999999999998 for
    H = 0.01.  Passing H itself made the two hosts' results differ by ~1e-13 K from step 3 on.
    """
    return [(t, dt) for t, dt, _ in _iter_steps(end_time, h)]


def run(scene: Scene, out_dir: str | os.PathLike | None = None, *, progress=None,
        cache: str | os.PathLike | None = None) -> Results:
    """Run a scene: build/load the FMUs, couple them, record every communication point.

    Parameters
    ----------
    scene : Scene
        From `orchestrator.scene.load_scene`.
    out_dir : path, optional
        Folder for ``results.csv`` and ``run.json``; None keeps the results in memory only.
    progress : callable(t, end_time), optional
        Called after every communication step with the time reached [s] (progress bars, or tests
        that look at the files mid-run).
    cache : path, optional
        Cache root for built and unpacked FMUs (default ``$BOOMSIM_CACHE`` or ``~/.cache/boomsim``).

    Returns
    -------
    Results
        The recorded columns; ``results.info`` is the run.json content.

    Raises
    ------
    InputError
        Bad scene or FMU (nothing is run).
    SimulationError
        An FMU failed mid-run; ``exc.results`` holds what was computed, and the files are kept.
    """
    from fmpy.fmi1 import FMICallException

    wall0 = time.perf_counter()
    out = Path(out_dir) if out_dir is not None else None
    cache = Path(cache) if cache is not None else None
    scheme = scene["run.coupling"]
    H, end_time = scene["run.communication_step"], scene["run.end_time"]

    # Plan: locate (build) the FMUs, read their modelDescriptions, check the coupling interface.
    fmus = resolve_fmus(scene, cache)
    parts = {role: Participant(role, path, key) for role, (path, key) in fmus.items()}
    plan = plan_connections(scene, parts)
    if scheme == "iterative":
        for p in parts.values():
            if not p.md.coSimulation.canGetAndSetFMUstate:
                raise InputError(f"run.coupling = 'iterative' needs FMU state save/restore, which the "
                                 f"{p.label} does not support")
    start = scene.start_values({r: p.md for r, p in parts.items()})
    columns, outs = _columns(parts)
    heated = THERMAL in parts
    if heated:
        columns += ["coupling_residual", "coupling_residual_rz", "coupling_iterations"]
    n_steps = _step_count(end_time, H)
    stride = max(1, round(scene["run.output_step"] / H)) if scene["run.output_step"] > 0 else 1
    folder = RunFolder(out) if out is not None else None
    if folder is not None:
        folder.check()                      # a file or an impossible place: refused before any FMU starts

    info = {
        "status": "running", "error": None, "started": _now(), "finished": None,
        "scene": {"name": scene.name, "source": scene.source, "values": scene.sections(),
                  "explicit": sorted(scene.explicit),
                  "ignored": scene.ignored_keys({r: p.md for r, p in parts.items()})},
        "fmus": {r: dict(p.info(), start_values=start[r]) for r, p in parts.items()},
        "connections": {"structural->thermal": plan.s_to_t, "thermal->structural": plan.t_to_s},
        "coupling": {"scheme": scheme if heated else None, "tolerance": scene["run.coupling_tolerance"],
                     "max_iterations": scene["run.coupling_max_iterations"], "iterations_total": 0,
                     "iterations_max": 0, "nonconverged_steps": 0, "residual_max": 0.0,
                     "residual_rz_max": 0.0},
        "steps": {"planned": n_steps, "done": 0, "communication_step": H, "time_reached": 0.0,
                  "output_stride": stride},
        "newton": None, "constraint_residual_max": None,
        "wall_time": {}, "warnings": [], "fmu_log": {},
        "host": {"python": platform.python_version(), "platform": platform.platform()},
    }
    recorder = None                        # created once the FMUs are initialised (`open_output`)
    json_path = None

    # Timers [s]: per-FMU do_step and state save/restore; the rest of the loop is master overhead.
    t_step = {r: 0.0 for r in parts}
    t_state = {r: 0.0 for r in parts}
    t_getset = [0.0]
    current = {"role": STRUCTURAL, "phase": "instantiate", "time": 0.0}
    coupling = info["coupling"]
    newton = {"sum": 0, "max": 0, "steps": 0}
    cres_max = [0.0]
    clock = {"setup": None, "loop0": None, "loop": 0.0}   # perf_counter marks of the phases

    def finish(status: str, error=None):
        now = time.perf_counter()
        total = now - wall0
        if clock["loop0"] is not None and not clock["loop"]:
            clock["loop"] = now - clock["loop0"]
        loop = clock["loop"]
        fmu_time = sum(t_step.values()) + sum(t_state.values()) + t_getset[0]
        info["status"], info["error"], info["finished"] = status, error, _now()
        info["wall_time"] = {
            "total": total, "setup": clock["setup"], "loop": loop,
            "do_step": dict(t_step), "fmu_state": dict(t_state), "fmi_get_set": t_getset[0],
            "master_overhead": max(0.0, loop - fmu_time),
            "master_overhead_fraction": (max(0.0, loop - fmu_time) / loop) if loop > 0 else None,
        }
        if newton["steps"]:
            info["newton"] = {"total": newton["sum"], "max": newton["max"],
                              "mean": newton["sum"] / newton["steps"]}
        if cres_idx is not None:
            info["constraint_residual_max"] = cres_max[0]
        info["fmu_log"] = {r: p.messages(1)[-20:] for r, p in parts.items()}
        if recorder is None:               # failed before the output was opened: nothing was written
            return Results(columns, np.empty((0, len(columns))), info, None)
        recorder.close()
        try:
            if json_path is not None:
                write_json(json_path, info)
        except OSError as exc:
            raise OutputError(f"{json_path}: cannot write ({exc.strerror or exc})") from None
        finally:
            if folder is not None:
                folder.close()
        return recorder.results(info, out)

    def end(status: str, error):
        """`finish` on a failure path: never masks the error being handled; closes the FMUs and the folder."""
        try:
            return finish(status, error)
        except OutputError:
            return None
        finally:
            _close(parts)
            if folder is not None:
                folder.close()

    def open_output():
        """After both FMUs are initialised: lock the folder, keep earlier results, start the files."""
        nonlocal recorder, json_path
        if folder is None:
            recorder = Recorder(columns)
            return
        folder.open()
        try:
            recorder = Recorder(columns, out)
            json_path = out / "run.json"
            info["previous_results_kept"] = folder.kept_previous
            write_json(json_path, info)
        except OSError as exc:
            folder.close()
            raise OutputError(f"{out / 'run.json'}: cannot write ({exc.strerror or exc})") from None
        except BaseException:
            folder.close()
            raise

    cres_idx = None
    try:
        # Instantiate, set parameters, initialise: the structure first, so the thermal FMU can be
        # given the actual rz(0) before it leaves initialization.
        for role, p in parts.items():
            current["role"] = role
            try:
                p.instantiate(cache)
            except InputError:
                raise
            except Exception as exc:
                raise InputError(f"{p.label} cannot be instantiated ({exc}): {p.reason()}") from None
            p.fmu.setupExperiment(startTime=0.0, stopTime=end_time)
            p.apply(start[role])
            p.fmu.enterInitializationMode()
        s = parts[STRUCTURAL]
        current["role"], current["phase"] = STRUCTURAL, "exitInitializationMode"
        s.fmu.exitInitializationMode()
        s.initialized = True

        def block(p, names, kind="Real"):
            return _Block(p.fmu, [p.vars[n].valueReference for n in names], kind, t_getset, current, p.role)

        def out_blocks(role):
            vs = outs[role]
            groups = {k: [v for v in vs if v.type == k] for k in ("Real", "Integer", "Boolean")}
            order = [v.name for k in ("Real", "Integer", "Boolean") for v in groups[k]]
            perm = np.array([order.index(v.name) for v in vs], dtype=int)   # back to md order
            return _Gather([block(parts[role], [v.name for v in groups[k]], k) for k in groups]), perm, order

        s_gather, s_perm, s_order = out_blocks(STRUCTURAL)
        newton_idx = s_order.index("newton_iterations") if "newton_iterations" in s_order else None
        cres_idx = s_order.index("constraint_residual") if "constraint_residual" in s_order else None
        get_s = s_gather.get

        y_s = get_s()
        if heated:
            th = parts[THERMAL]
            idx_s2t = np.array([s_order.index(n) for n in plan.s_to_t], dtype=int)
            rz_sel = np.flatnonzero([n.startswith("rz[") for n in plan.s_to_t])   # rz among the s->t inputs
            idx_rz = idx_s2t[rz_sel]
            t_in = block(th, plan.s_to_t)
            s_in = block(s, plan.t_to_s)
            t_gather, t_perm, t_order = out_blocks(THERMAL)
            idx_t2s = np.array([t_order.index(n) for n in plan.t_to_s], dtype=int)
            get_t = t_gather.get

            t_in.set(y_s[idx_s2t])
            current["role"] = THERMAL
            th.fmu.exitInitializationMode()
            th.initialized = True
            y_t = get_t()
            s_in.set(y_t[idx_t2s])
        open_output()                      # the scene and both FMUs are good: only now is --out touched
        clock["setup"] = time.perf_counter() - wall0

        row = np.empty(len(columns))       # one CSV row, filled in place: time, structural, thermal, coupling
        s_cols = slice(1, 1 + len(s_perm))
        t_cols = slice(s_cols.stop, s_cols.stop + len(t_perm)) if heated else None

        def record(t, extra=()):
            row[0] = t
            row[s_cols] = y_s[s_perm]
            if heated:
                row[t_cols] = y_t[t_perm]
                row[t_cols.stop:] = extra
            recorder.append(row)

        def res_max(a, b):
            """max |a - b| (0 for no entries), as np.max(np.abs(a - b), initial=0.0)."""
            return float(np.abs(a - b).max()) if len(a) else 0.0

        record(0.0, (0.0, 0.0, 0.0))
        fs = s.fmu
        ft = parts[THERMAL].fmu if heated else None
        s_step = _fmi_function(fs, "fmi2DoStep")
        t_step_call = _fmi_function(ft, "fmi2DoStep") if heated else None
        cs, ct = fs.component, (ft.component if heated else None)
        tol, kmax = scene["run.coupling_tolerance"], scene["run.coupling_max_iterations"]
        no_rollback = scheme != "iterative"
        midpoint = scene["run.input_hold"] == "midpoint"
        u_t_prev = u_s_prev = T_old = None

        def to_midpoint(u, u_prev):
            """u_n + (u_n - u_{n-1})/2, the value at the step's middle; u_n on the first step (no history)."""
            return u if u_prev is None else 1.5 * u - 0.5 * u_prev
        last_json = time.perf_counter()
        perf = time.perf_counter
        t_getset[0] = 0.0                  # count the loop's get/set only
        clock["loop0"] = loop0 = perf()
        for n, (t, h, t_next) in enumerate(_iter_steps(end_time, H)):
            current["time"] = t
            # One communication step: set inputs -> do_step -> get outputs, in the scheme's order.
            if not heated:
                current["role"] = STRUCTURAL
                c0 = perf(); s_step(cs, t, h, no_rollback); t_step[STRUCTURAL] += perf() - c0
                y_s = get_s()
                extra = ()
            elif scheme == "jacobi":
                u_t, u_s = y_s[idx_s2t], y_t[idx_t2s]
                if midpoint:
                    u_t, u_t_prev = to_midpoint(u_t, u_t_prev), u_t
                    u_s, u_s_prev = to_midpoint(u_s, u_s_prev), u_s
                t_in.set(u_t)
                s_in.set(u_s)
                current["role"] = THERMAL
                c0 = perf(); t_step_call(ct, t, h, True); t_step[THERMAL] += perf() - c0
                current["role"] = STRUCTURAL
                c0 = perf(); s_step(cs, t, h, True); t_step[STRUCTURAL] += perf() - c0
                y_t, y_s = get_t(), get_s()
                res = res_max(y_t[idx_t2s], u_s)
                res_rz = res_max(y_s[idx_rz], u_t[rz_sel])
                extra = (res, res_rz, 1)
            elif scheme == "gauss-seidel":
                u_t = y_s[idx_s2t]
                if midpoint:
                    u_t, u_t_prev = to_midpoint(u_t, u_t_prev), u_t
                    T_old = y_t[idx_t2s]
                t_in.set(u_t)
                current["role"] = THERMAL
                c0 = perf(); t_step_call(ct, t, h, True); t_step[THERMAL] += perf() - c0
                y_t = get_t()
                s_in.set(0.5 * (T_old + y_t[idx_t2s]) if midpoint else y_t[idx_t2s])
                current["role"] = STRUCTURAL
                c0 = perf(); s_step(cs, t, h, True); t_step[STRUCTURAL] += perf() - c0
                y_s = get_s()
                res_rz = res_max(y_s[idx_rz], u_t[rz_sel])
                extra = (0.0, res_rz, 1)
            else:                                         # iterative
                current["role"] = STRUCTURAL
                c0 = perf(); st_s = fs.getFMUstate(); t_state[STRUCTURAL] += perf() - c0
                current["role"] = THERMAL
                c0 = perf(); st_t = ft.getFMUstate(); t_state[THERMAL] += perf() - c0
                # pass 1 = Gauss-Seidel
                rz_old, T_old = y_s[idx_s2t], y_t[idx_t2s]
                u_t = rz_old
                if midpoint:
                    u_t, u_t_prev = to_midpoint(u_t, u_t_prev), u_t
                t_in.set(u_t)
                c0 = perf(); t_step_call(ct, t, h, False); t_step[THERMAL] += perf() - c0
                y_t = get_t()
                T_held = y_t[idx_t2s]
                s_in.set(0.5 * (T_old + T_held) if midpoint else T_held)
                current["role"] = STRUCTURAL
                c0 = perf(); s_step(cs, t, h, False); t_step[STRUCTURAL] += perf() - c0
                y_s = get_s()
                k = 1
                while True:
                    # re-step the thermal FMU with the newest rz; stop when its temperatures settle
                    current["role"] = THERMAL
                    c0 = perf(); ft.setFMUstate(st_t); t_state[THERMAL] += perf() - c0
                    t_in.set(0.5 * (rz_old + y_s[idx_s2t]) if midpoint else y_s[idx_s2t])
                    c0 = perf(); t_step_call(ct, t, h, False); t_step[THERMAL] += perf() - c0
                    y_t = get_t()
                    T_new = y_t[idx_t2s]
                    res = res_max(T_new, T_held)
                    if res < tol:
                        break
                    if k >= kmax:
                        coupling["nonconverged_steps"] += 1
                        break
                    current["role"] = STRUCTURAL
                    c0 = perf(); fs.setFMUstate(st_s); t_state[STRUCTURAL] += perf() - c0
                    s_in.set(0.5 * (T_old + T_new) if midpoint else T_new)
                    c0 = perf(); s_step(cs, t, h, False); t_step[STRUCTURAL] += perf() - c0
                    y_s = get_s()
                    T_held = T_new
                    k += 1
                c0 = perf()
                current["role"] = STRUCTURAL
                fs.freeFMUstate(st_s)
                current["role"] = THERMAL
                ft.freeFMUstate(st_t)
                t_state[STRUCTURAL] += perf() - c0
                extra = (res, 0.0, k)
            if heated:
                coupling["iterations_total"] += extra[2]
                coupling["iterations_max"] = max(coupling["iterations_max"], extra[2])
                coupling["residual_max"] = max(coupling["residual_max"], extra[0])
                coupling["residual_rz_max"] = max(coupling["residual_rz_max"], extra[1])
            if newton_idx is not None:
                it = int(y_s[newton_idx])
                newton["sum"] += it
                newton["max"] = max(newton["max"], it)
                newton["steps"] += 1
            if cres_idx is not None:
                cres_max[0] = max(cres_max[0], float(abs(y_s[cres_idx])))
            info["steps"]["done"] = n + 1
            info["steps"]["time_reached"] = t_next
            if (n + 1) % stride == 0 or n == n_steps - 1:
                record(t_next, extra)
            if progress is not None:
                progress(t_next, end_time)
            if json_path is not None and perf() - last_json > RUN_JSON_INTERVAL:
                write_json(json_path, dict(info, wall_time={"loop": perf() - loop0}))
                last_json = perf()
        clock["loop"] = perf() - loop0
    except FMICallException as exc:
        p = parts[current["role"]]
        p.last_status = max(p.last_status, int(exc.status))
        reason = p.reason()
        if clock["setup"] is None:
            # Failure while initialising: the FMU rejected its parameters (kernels raise ValueError
            # naming the scene key).  That is bad input, not a mid-run failure; --out was not touched.
            end("failed", {"time": 0.0, "role": p.role, "function": exc.function, "message": reason,
                           "fmu_log": p.messages(1)[-20:]})
            if reason.startswith("ValueError"):
                raise InputError(f"{p.label} rejected the scene: {reason.split(': ', 1)[-1]}") from None
            raise SimulationError(f"{p.label} failed to initialise ({exc.function}): {reason}",
                                  time=0.0, role=p.role, fmu_log=p.messages(1)) from None
        if reason.startswith("KeyboardInterrupt"):      # Ctrl-C landed inside the FMU's Python code
            end("interrupted", {"time": current["time"], "role": p.role, "message": "interrupted"})
            raise KeyboardInterrupt from None
        msg = f"{p.label} failed at t = {current['time']:.6g} s ({exc.function}): {reason}"
        res = end("failed", {"time": current["time"], "role": p.role, "function": exc.function,
                             "message": reason, "fmu_log": p.messages(1)[-20:]})
        raise SimulationError(msg, time=current["time"], role=p.role, fmu_log=p.messages(1),
                              results=res) from None
    except KeyboardInterrupt:
        end("interrupted", {"time": current["time"], "role": None, "message": "interrupted"})
        raise
    except BaseException as exc:
        end("failed", {"time": current["time"], "role": current["role"],
                       "message": f"{type(exc).__name__}: {exc}",
                       "traceback": traceback.format_exc()})
        raise
    _close(parts)
    if coupling["nonconverged_steps"]:
        msg = (f"iterative coupling did not converge to run.coupling_tolerance = {tol} K within "
               f"run.coupling_max_iterations = {kmax} in {coupling['nonconverged_steps']} of {n_steps} "
               f"steps (largest residual {coupling['residual_max']:.3g} K)")
        info["warnings"].append(msg)
        warnings.warn(msg, RuntimeWarning, stacklevel=2)
    return finish("completed")


def _close(parts: dict[str, Participant]) -> None:
    for p in parts.values():
        p.close()
