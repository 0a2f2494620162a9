"""FMI host plumbing: one loaded FMU (`Participant`), vectorised get/set buffers, the shared logger
dispatch, and the exit-time workaround for pythonfmu 0.7.0's static interpreter state.

Nothing here knows about scenes or coupling: the master (orchestrator.master) and the exchange
(orchestrator.coupling) use it.  Names are re-exported from orchestrator.master for existing callers.
"""
from __future__ import annotations

import atexit
import ctypes
import itertools
import re
import time
from collections import deque
from pathlib import Path

import numpy as np

from . import fmu_cache
from .errors import InputError, InterfaceError

LOG_KEEP = 200             # FMU log messages kept per FMU (the most recent ones)
STATUS_NAMES = ("ok", "warning", "discard", "error", "fatal", "pending")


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
        self.blocks = [b for b in blocks if b.n]
        self.views = tuple(b.view for b in self.blocks)

    def get(self) -> np.ndarray:
        """A new float array (the callers keep it while the buffers are refilled)."""
        for b in self.blocks:
            b.fetch()
        if len(self.views) == 1:
            return self.views[0].astype(float)
        return np.concatenate(self.views, dtype=float) if self.views else np.empty(0)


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


#: Called with the text of every FMU log message that announces a wait the user should know about (a kernel
#: compile, "compiling the structural kernel, once per machine: ~45 s"), as it arrives; None: nobody is told.
#: The CLI sets it for the length of a command (``cli._notices``); the messages are kept in the FMU's log as any.
NOTICE = None
NOTICE_PATTERN = re.compile(r"^compiling the [\w -]+, once per machine\b")


def _dispatch_log(_env, name, status, category, message):
    sink = _LOG_SINKS.get(name.decode("utf-8", "replace") if name else "")
    if sink is not None:
        text = message.decode("utf-8", "replace") if message else ""
        sink.append((int(status), category.decode("utf-8", "replace") if category else "", text))
        if NOTICE is not None and NOTICE_PATTERN.match(text):
            try:
                NOTICE(text)
            except Exception:               # a C callback must not raise; a notice is never worth a failed run
                pass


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


def _close(parts: dict[str, Participant]) -> None:
    for p in parts.values():
        p.close()
