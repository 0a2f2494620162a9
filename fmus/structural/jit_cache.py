"""Load a numba-compiled kernel module from a content-hashed copy in the user cache.

numba's on-disk cache (``@njit(cache=True)``) is keyed by the source file's path and time stamp. An FMU is
unpacked to a new folder at every instantiation, so a kernel imported from the FMU's resources would be
compiled again each time (seconds). ``load(name)`` therefore copies ``fmus/structural/<name>.py`` (or
``<folder>/<name>.py``) to
``$BOOMSIM_CACHE/jit/<name>-<sha256[:16]>/`` (default ``~/.cache/boomsim``; ``$BOOMSIM_JIT_CACHE`` overrides) and imports it from there under the
module name ``boomsim_jit_<name>_<hash>``: one compile per machine and source version, then a warm import.
The thermal kernel package uses the same file through the symlink ``fmus/thermal/jit_cache.py`` (shipped as a
copy in the thermal FMUs): a module name of its own in each FMU, ``folder=`` its own package folder.

This is infrastructure beside the kernels, not a kernel: it does the file I/O so that they need none. A compiled
module must be self-contained (it imports only numpy, numba and the standard library) and define
``warm_up()``, which calls every kernel once on small inputs, so that compiling happens at load, not inside the
first time step.

``load`` never raises for a missing or broken numba: it returns a ``Loaded`` with ``module=None`` and a
``message`` saying why, and the caller runs the numpy reference kernel instead. ``BOOMSIM_NUMBA=0`` in the
environment forces that fallback (tests compare the two paths).
"""
from __future__ import annotations

import hashlib
import importlib.util
import os
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType

HERE = Path(__file__).resolve().parent
DISABLE_VARIABLE = "BOOMSIM_NUMBA"    # "0": use the numpy kernels


@dataclass(frozen=True)
class Loaded:
    """What ``load`` found: the module (None: use numpy), whether it compiled now, and a line for the log."""

    module: ModuleType | None
    compiled_now: bool = False
    seconds: float = 0.0
    message: str = ""


_LOADED: dict[str, Loaded] = {}


def cache_root() -> Path:
    """Where ``jit/`` lives: ``$BOOMSIM_JIT_CACHE`` if set, else ``$BOOMSIM_CACHE`` or ``~/.cache/boomsim`` (the
    orchestrator's FMU cache rule). The override lets many FMU caches (the test suite's, one per module) share
    one compiled kernel instead of compiling it again for each."""
    env = os.environ.get("BOOMSIM_JIT_CACHE") or os.environ.get("BOOMSIM_CACHE")
    return Path(env).expanduser() if env else Path.home() / ".cache" / "boomsim"


def _stable_copy(source: Path, digest: str) -> Path | None:
    """The cache copy of ``source`` (written atomically if missing); None if the cache cannot be written."""
    folder = cache_root() / "jit" / f"{source.stem}-{digest}"
    target = folder / f"boomsim_jit_{source.stem}_{digest}.py"
    if target.is_file() and hashlib.sha256(target.read_bytes()).hexdigest()[:16] == digest:
        return target
    try:
        folder.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=folder, suffix=".tmp")
        with os.fdopen(fd, "wb") as f:
            f.write(source.read_bytes())
        os.replace(tmp, target)
    except OSError:
        return None
    return target


def _has_index(target: Path) -> bool:
    """True if numba has cached anything for this copy (its ``__pycache__`` holds ``.nbi`` index files)."""
    cache = target.parent / "__pycache__"
    return cache.is_dir() and any(cache.glob(f"{target.stem}.*.nbi"))


def load(name: str, announce=None, expected_seconds: float | None = None, label: str | None = None,
         folder: str | os.PathLike | None = None) -> Loaded:
    """Import the compiled kernel module ``<folder>/<name>.py`` (default folder: fmus/structural; once per process)
    and warm it up.

    ``announce(line)``, if given, is called before a first-ever compile with "compiling the <label>, once per
    machine: ~N s" (label default "<name> kernel", N = ``expected_seconds``), so that a user sees why the first
    run waits.  The result is kept per process: later calls return it without announcing again.
    """
    if name in _LOADED:
        return _LOADED[name]
    if os.environ.get(DISABLE_VARIABLE, "1").strip() == "0":
        result = Loaded(None, message=f"{DISABLE_VARIABLE}=0: the numpy kernels are used")
    else:
        result = _import(name, announce, expected_seconds, label or f"{name} kernel", Path(folder or HERE))
    _LOADED[name] = result
    return result


def _import(name, announce, expected_seconds, label, folder) -> Loaded:
    try:
        import numba  # noqa: F401
    except Exception as exc:   # ImportError, or a numba/llvmlite that fails to load
        return Loaded(None, message=f"numba is not importable ({exc}); the numpy kernels are used, at "
                                    f"their (several times lower) speed")
    source = folder / f"{name}.py"
    code = source.read_bytes()
    digest = hashlib.sha256(code).hexdigest()[:16]
    target = _stable_copy(source, digest)
    note = ""
    if target is None:
        target = source
        note = (f" (the cache folder {cache_root()} is not writable: the kernel is compiled in every process; "
                f"set BOOMSIM_CACHE to a writable folder)")
    module_name = f"boomsim_jit_{name}_{digest}"
    compiled_now = not _has_index(target)
    if compiled_now and announce is not None:
        about = f": ~{expected_seconds:.0f} s" if expected_seconds else ""
        announce(f"compiling the {label}, once per machine{about}")
    start = time.perf_counter()
    try:
        spec = importlib.util.spec_from_file_location(module_name, target)
        module = importlib.util.module_from_spec(spec)
        sys.modules[module_name] = module
        spec.loader.exec_module(module)
        module.warm_up()
    except Exception as exc:
        sys.modules.pop(module_name, None)
        return Loaded(None, message=f"the compiled {label} ({name}) failed to load ({type(exc).__name__}: {exc}); "
                                    f"the numpy kernels are used")
    seconds = time.perf_counter() - start
    if compiled_now:
        message = f"compiled the {label}, once per machine: {seconds:.1f} s{note}"
    else:
        message = f"loaded the compiled {label} from {target.parent} in {seconds:.2f} s{note}"
    return Loaded(module, compiled_now=compiled_now, seconds=seconds, message=message)
