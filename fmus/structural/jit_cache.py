"""Load a numba-compiled kernel module from a content-hashed copy in the user cache.

numba's on-disk cache (``@njit(cache=True)``) is keyed by the source file's path and time stamp. An FMU is
unpacked to a new folder at every instantiation, so a kernel imported from the FMU's resources would be
compiled again each time (seconds). ``load(name)`` therefore copies ``<folder>/<name>.py`` (default folder
fmus/structural) to ``$BOOMSIM_CACHE/jit/<name>-<sha256[:16]>/boomsim_jit_<name>_<sha256[:16]>/`` (default
``~/.cache/boomsim``; ``$BOOMSIM_JIT_CACHE`` overrides) and imports it from there as a module of that package:
one compile per machine and source version, then a warm import.  The thermal kernel package uses this file
too, with ``folder=`` its own package folder; the thermal FMUs ship it as ``fmus/thermal/jit_cache.py``
(``build_fmus.SHARED_SOURCES``), a module name of its own in each FMU.

Modules that call each other's kernels are loaded as one *group*: ``load(name, group=(...))`` copies every member
into one package folder ``boomsim_jit_<first>_<hash>/`` (the hash over all members, so that a change in a callee,
which numba's per-file cache index does not see, gives a new folder), and the members import each other
relatively (``from . import saddle_lu_nb``; the same line works in the repository's ``fmus.structural``). A group
is loaded, warmed up and announced once per process, whichever member is asked for first.

This is infrastructure beside the kernels, not a kernel: it does the file I/O so that they need none. A compiled
module must be self-contained (it imports only numpy, numba, the standard library and members of its group) and
define ``warm_up()``, which calls the kernels that production calls from Python once on small inputs, so that
compiling (first-ever load) or loading them from numba's cache happens at load, not inside the first time step.

``load`` never raises for a missing or broken numba: it returns a ``Loaded`` with ``module=None`` and a
``message`` saying why, and the caller runs the numpy reference kernel instead. ``BOOMSIM_NUMBA=0`` in the
environment forces that fallback (tests compare the two paths).
"""
from __future__ import annotations

import hashlib
import importlib
import os
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType

HERE = Path(__file__).resolve().parent
DISABLE_VARIABLE = "BOOMSIM_NUMBA"    # "0": use the numpy kernels
# the structural kernels, compiled and loaded together (step_nb calls the other two)
STRUCTURAL_GROUP = ("beam_kernels_nb", "saddle_lu_nb", "step_nb")
STRUCTURAL_LABEL = "structural kernel"
STRUCTURAL_COMPILE_SECONDS = 45.0     # first-ever compile of the group: 38-47 s measured on 2 shared cores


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


def _sources(group, folder: Path) -> tuple[list[Path], str]:
    """The source files of a group and the hash over all of them (16 hex digits), which names its cache copy."""
    sources = [folder / f"{m}.py" for m in group]
    h = hashlib.sha256()
    for f in sources:
        h.update(f.name.encode() + b"\0" + f.read_bytes() + b"\0")
    return sources, h.hexdigest()[:16]


def _package_name(sources: list[Path], digest: str) -> str:
    """The import name of a group's package: ``boomsim_jit_<first>_<digest>``."""
    return f"boomsim_jit_{sources[0].stem}_{digest}"


def _package_path(sources: list[Path], digest: str) -> Path:
    """Where the cache copy of a group lives: ``jit/<first>-<digest>/boomsim_jit_<first>_<digest>/``."""
    return cache_root() / "jit" / f"{sources[0].stem}-{digest}" / _package_name(sources, digest)


def _disabled() -> bool:
    """True if ``BOOMSIM_NUMBA=0`` asks for the numpy kernels."""
    return os.environ.get(DISABLE_VARIABLE, "1").strip() == "0"


def _stable_copy(sources: list[Path], digest: str) -> Path | None:
    """The cache package holding copies of ``sources`` (written atomically where missing or different); None if
    the cache cannot be written."""
    package = _package_path(sources, digest)
    files = [(package / "__init__.py", b"")] + [(package / f.name, f.read_bytes()) for f in sources]
    try:
        package.mkdir(parents=True, exist_ok=True)
        for target, code in files:
            if target.is_file() and target.read_bytes() == code:
                continue
            fd, tmp = tempfile.mkstemp(dir=package, suffix=".tmp")
            with os.fdopen(fd, "wb") as f:
                f.write(code)
            os.replace(tmp, target)
    except OSError:
        return None
    _write_bytecode([target for target, _ in files])
    return package


def _write_bytecode(files: list[Path]) -> None:
    """Bytecode beside each copy where it is missing, validated by the source's hash (PEP 552): so that a process
    that writes none (``PYTHONDONTWRITEBYTECODE=1``) does not compile the ~1700 lines of the kernels from source
    at every start. Best effort: a failure leaves Python to compile as it would anyway."""
    import importlib.util
    for path in files:
        try:
            pyc = importlib.util.cache_from_source(str(path))
            if os.path.isfile(pyc):
                continue
            import py_compile
            py_compile.compile(str(path), cfile=pyc, doraise=True,
                               invalidation_mode=py_compile.PycInvalidationMode.CHECKED_HASH)
        except Exception:               # py_compile.PyCompileError, OSError, NotImplementedError (no cache tag)
            return


def _has_index(package: Path, members) -> bool:
    """True if numba has cached anything of this copy (its ``__pycache__`` holds ``.nbi`` index files): a copy is
    new with its source version, and its first load compiles what the members' ``warm_up`` calls."""
    cache = package / "__pycache__"
    return cache.is_dir() and any(any(cache.glob(f"{m}.*.nbi")) for m in members)


def load(name: str, announce=None, expected_seconds: float | None = None, label: str | None = None,
         group: tuple[str, ...] | None = None, folder: str | os.PathLike | None = None) -> Loaded:
    """Import the compiled kernel module ``<folder>/<name>.py`` (default folder: fmus/structural; once per process)
    and warm it up.

    ``group``: the modules compiled together with ``name`` (``name`` among them; default ``(name,)``), loaded as
    one package on the first call for any member.  ``announce(line)``, if given, is called before a first-ever
    compile with "compiling the <label>, once per machine: ~N s" (label default "<name> kernel", N =
    ``expected_seconds``), so that a user sees why the first run waits.  The result is kept per process: later
    calls return it without announcing again.
    """
    group = tuple(group) if group else (name,)
    if name not in group:
        raise ValueError(f"{name!r} is not in its group {group!r}")
    if name in _LOADED:
        return _LOADED[name]
    if _disabled():
        results = {m: Loaded(None, message=f"{DISABLE_VARIABLE}=0: the numpy kernels are used") for m in group}
    else:
        results = _import(group, announce, expected_seconds, label or f"{name} kernel", Path(folder or HERE))
    _LOADED.update(results)
    return results[name]


def _announcement(label: str, expected_seconds: float | None) -> str:
    about = f": ~{expected_seconds:.0f} s" if expected_seconds else ""
    return f"compiling the {label}, once per machine{about}"


def pending(name: str, expected_seconds: float | None = None, label: str | None = None,
            group: tuple[str, ...] | None = None, folder: str | os.PathLike | None = None) -> str | None:
    """The line ``load`` (same arguments) would announce, if it would compile now; None if it would not (loaded in
    this process already, ``BOOMSIM_NUMBA=0``, numba not installed, or the cache copy compiled before).

    Cheap (no numba import: the sources are hashed and the cache folder looked at), so that an FMU can say what
    is coming in an FMI call *before* the one that compiles: pythonfmu 0.7.0 hands an FMU's log messages to the
    host only when the call that logged them returns, so a line logged by ``load`` itself arrives after the
    compile."""
    group = tuple(group) if group else (name,)
    if name in _LOADED or _disabled():
        return None
    try:
        import importlib.util
        if importlib.util.find_spec("numba") is None:
            return None
        sources, digest = _sources(group, Path(folder or HERE))
    except (ImportError, ValueError, OSError):
        return None
    if _has_index(_package_path(sources, digest), group):
        return None
    return _announcement(label or f"{name} kernel", expected_seconds)


def _import(group, announce, expected_seconds, label, folder) -> dict[str, Loaded]:
    def failed(message):
        return {m: Loaded(None, message=message) for m in group}
    try:
        import numba  # noqa: F401
    except Exception as exc:   # ImportError, or a numba/llvmlite that fails to load
        return failed(f"numba is not importable ({exc}); the numpy kernels are used, at their (several times "
                      f"lower) speed")
    sources, digest = _sources(group, folder)
    package = _stable_copy(sources, digest)
    note = ""
    if package is None:
        note = (f" (the cache folder {cache_root()} is not writable: the kernel is compiled in every process; "
                f"set BOOMSIM_CACHE to a writable folder)")
    compiled_now = package is None or not _has_index(package, group)
    if compiled_now and announce is not None:
        announce(_announcement(label, expected_seconds))
    start = time.perf_counter()
    pkg_name = _package_name(sources, digest)
    try:
        if pkg_name not in sys.modules:
            # a package whose modules are the copies (or, the cache not writable, the sources themselves)
            pkg = ModuleType(pkg_name)
            pkg.__path__ = [str(package or folder)]
            sys.modules[pkg_name] = pkg
        modules = {m: importlib.import_module(f"{pkg_name}.{m}") for m in group}
        for m in group:
            modules[m].warm_up()
    except Exception as exc:
        return failed(f"the compiled {label} ({', '.join(group)}) failed to load ({type(exc).__name__}: {exc}); "
                      f"the numpy kernels are used")
    seconds = time.perf_counter() - start
    if compiled_now:
        message = f"compiled the {label}, once per machine: {seconds:.1f} s{note}"
    else:
        message = f"loaded the compiled {label} from {package.parent} in {seconds:.2f} s{note}"
    return {m: Loaded(modules[m], compiled_now=compiled_now, seconds=seconds, message=message) for m in group}
