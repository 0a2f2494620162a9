"""Build-on-demand cache of the project's FMUs, and a cache of unpacked FMUs.

Layout under the cache root (``$BOOMSIM_CACHE``, else ``~/.cache/boomsim``)::

    fmus/<source hash>/<python tag>/n<elements>/BoomStructure.fmu ...   built by build_fmus.build_all
    unpacked/<sha256 of the .fmu>/                         what fmpy loads (binaries/, resources/)

A user never builds by hand: `built_fmus` builds what is missing for the scene's element count, the
current kernel sources and the running Python (`python_tag`: a built FMU ships that interpreter's bytecode,
its binary names that libpython, and its ``boomsim_python.json`` that prefix's site-packages, so another
Python sharing the cache gets its own build).  Concurrent runs cannot corrupt either cache: every build or unpack happens in a
private temporary folder inside the cache root and is published by one atomic ``os.replace``/``os.rename``
(same file system), so a reader sees either nothing or a complete file.

Unpacked folders are content-addressed and never deleted by a run: the FMUs are Python modules
imported into this process (pythonfmu), and a module must not lose its folder while it is loaded.

Shared libraries are deduplicated: a binary whose bytes equal one already in ``unpacked/.lib/`` is
replaced by a hard link to it, so the dynamic loader (which identifies a library by device and inode)
maps it once however many FMUs ship it.  Every pythonfmu FMU ships the same ``libpythonfmu-export``
under its own name; one mapped copy means one copy of its process state (see
``orchestrator.master._release_pythonfmu_state`` for the exit-time bug that state carries).
"""
from __future__ import annotations

import hashlib
import importlib
import importlib.util
import os
import shutil
import sys
import sysconfig
import tempfile
import zipfile
from pathlib import Path

from .errors import BuildError, InputError

BUILT_FMUS = ("BoomStructure", "BoomThermal", "BoomThermalQuasiSteady", "BoomThermalPrescribed")
HASH_CHUNK = 1 << 20  # bytes read at a time when hashing an FMU
HASH_PREFIX = 16      # hex digits of the source hash in folder names (64 bits: no practical collisions)


def cache_root() -> Path:
    """The cache folder: ``$BOOMSIM_CACHE`` or ``~/.cache/boomsim``."""
    env = os.environ.get("BOOMSIM_CACHE")
    return Path(env).expanduser() if env else Path.home() / ".cache" / "boomsim"


def python_identity() -> dict:
    """What an FMU built by this interpreter depends on (``build_all`` builds for ``sys.executable``): the
    implementation and its bytecode tag, the ABI, the platform, the libpython the binary is linked to
    (``build_fmus.link_libpython``) and the prefix whose site-packages ``boomsim_python.json`` records."""
    cv = sysconfig.get_config_var
    return {"implementation": sys.implementation.name, "cache_tag": sys.implementation.cache_tag,
            "version": "%d.%d" % sys.version_info[:2], "abiflags": getattr(sys, "abiflags", ""),
            "soabi": cv("SOABI"), "platform": sysconfig.get_platform(), "soname": cv("INSTSONAME"),
            "libdir": cv("LIBDIR"), "prefix": sys.prefix}


def python_tag(identity: dict | None = None) -> str:
    """Folder name for the builds of one interpreter: ``<cache tag>-<platform>-<hash of python_identity()>``,
    e.g. ``cpython-311-linux-x86_64-3f2a9c01d4e5``."""
    identity = python_identity() if identity is None else identity
    digest = hashlib.sha256(repr(sorted(identity.items())).encode()).hexdigest()[:12]
    readable = f"{identity.get('cache_tag') or identity.get('implementation')}-{identity.get('platform')}"
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in readable) + f"-{digest}"


def load_build_module():
    """Import the project's ``build_fmus`` module (next to the orchestrator package, else on sys.path).

    Raises
    ------
    InputError
        No ``build_fmus.py`` is found, or it lacks ``build_all``/``source_hash``.
    """
    sibling = Path(__file__).resolve().parents[1] / "build_fmus.py"
    module = sys.modules.get("build_fmus")
    if module is None and sibling.is_file():
        spec = importlib.util.spec_from_file_location("build_fmus", sibling)
        module = importlib.util.module_from_spec(spec)
        sys.modules["build_fmus"] = module
        try:
            spec.loader.exec_module(module)
        except Exception:
            del sys.modules["build_fmus"]
            raise
    if module is None:
        try:
            module = importlib.import_module("build_fmus")
        except ImportError:
            raise InputError("cannot build the FMUs: build_fmus.py not found next to the orchestrator "
                             "package (set boom.fmu / heating.fmu to ready-made FMUs instead)") from None
    for attr in ("build_all", "source_hash"):
        if not hasattr(module, attr):
            raise InputError(f"cannot build the FMUs: {module.__file__} has no {attr}()")
    return module


def _cache_error(root: Path, exc: OSError) -> InputError:
    """One line naming the cache folder that cannot be written (exit 2)."""
    where = "BOOMSIM_CACHE" if os.environ.get("BOOMSIM_CACHE") else "the FMU cache"
    return InputError(f"{where} {root}: cannot write there ({exc.strerror or exc}"
                      f"{': ' + str(exc.filename) if getattr(exc, 'filename', None) else ''}); "
                      f"set BOOMSIM_CACHE to a writable folder")


def built_fmus(names, elements: int, root: Path | None = None) -> dict[str, Path]:
    """Paths of the named project FMUs for ``elements`` beam elements, building the missing ones.

    Parameters
    ----------
    names : iterable of str
        Among `BUILT_FMUS`.
    elements : int
        Number of beam elements n (the FMUs are built for a fixed n).
    root : Path, optional
        Cache root (default `cache_root()`).

    Returns
    -------
    dict
        name -> path of the cached ``.fmu``.
    """
    names = list(dict.fromkeys(names))
    unknown = [n for n in names if n not in BUILT_FMUS]
    if unknown:
        raise InputError(f"heating.fmu: unknown built FMU '{unknown[0]}' (known: {', '.join(BUILT_FMUS)})")
    build = load_build_module()
    root = Path(root) if root is not None else cache_root()
    folder = root / "fmus" / str(build.source_hash())[:HASH_PREFIX] / python_tag() / f"n{int(elements)}"
    missing = [n for n in names if not (folder / f"{n}.fmu").is_file()]
    if missing:
        try:
            folder.mkdir(parents=True, exist_ok=True)
            tmp_dir = tempfile.TemporaryDirectory(prefix=".build-", dir=root)
        except OSError as exc:
            raise _cache_error(root, exc) from None
        # a wait of a few seconds: say what it is, on a terminal only (the kernels' first-ever compile, the long
        # wait, is announced by the FMUs themselves when they are initialised: cli._notices)
        if sys.stderr.isatty():
            print(f"boomsim: building {', '.join(missing)} for {elements} elements into {folder} (once per "
                  f"source version)", file=sys.stderr, flush=True)
        with tmp_dir as tmp:
            try:
                made = build.build_all(elements=int(elements), out_dir=Path(tmp), only=missing)
            except Exception as exc:
                text = str(exc)
                last = [ln for ln in text.splitlines() if ln.strip()]
                raise BuildError(f"building {', '.join(missing)} for {elements} elements failed: "
                                 f"{last[-1] if last else type(exc).__name__}", text) from None
            for n in missing:
                if n not in made:
                    raise InputError(f"build_fmus.build_all did not build {n} (got {sorted(made)})")
                os.replace(made[n], folder / f"{n}.fmu")
    return {n: folder / f"{n}.fmu" for n in names}


def file_digest(path: Path) -> str:
    """sha256 of a file, hex."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(HASH_CHUNK), b""):
            h.update(chunk)
    return h.hexdigest()


LIBRARY_SUFFIXES = (".so", ".dll", ".dylib")


def _share_libraries(folder: Path, store: Path) -> None:
    """Replace each shared library under ``folder/binaries`` by a hard link to its content-addressed copy."""
    for lib in sorted((folder / "binaries").rglob("*")):
        if not (lib.is_file() and lib.suffix in LIBRARY_SUFFIXES):
            continue
        digest = file_digest(lib)
        shared = store / f"{digest}{lib.suffix}"
        if not shared.is_file() or file_digest(shared) != digest:     # missing, or damaged since: replace it
            store.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(prefix=".lib-", dir=store)
            os.close(fd)
            shutil.copy2(lib, tmp)
            os.replace(tmp, shared)        # atomic; a concurrent writer publishes identical bytes
        try:
            link_tmp = lib.with_name(lib.name + ".link")
            os.link(shared, link_tmp)
            os.replace(link_tmp, lib)
        except OSError:                    # no hard links here: keep the private copy
            pass


def _intact(folder: Path, fmu: Path) -> bool:
    """Every file of the FMU's zip is in the unpacked folder with its size and CRC-32 (a damaged or half-deleted
    cache entry fails this: it is then unpacked again)."""
    import zlib
    with zipfile.ZipFile(fmu) as z:
        for info in z.infolist():
            if info.is_dir():
                continue
            path = folder / info.filename
            try:
                if path.stat().st_size != info.file_size:
                    return False
                crc = 0
                with open(path, "rb") as f:
                    for chunk in iter(lambda: f.read(HASH_CHUNK), b""):
                        crc = zlib.crc32(chunk, crc)
            except OSError:
                return False
            if crc != info.CRC:
                return False
    return True


def unpacked(fmu: Path, root: Path | None = None) -> Path:
    """Folder holding the unzipped FMU (content-addressed; unpacked once, atomically; a damaged entry is moved
    aside and unpacked again).

    Raises
    ------
    InputError
        The cache cannot be written (naming it), or the FMU is not a readable zip (naming the file).
    """
    root = Path(root) if root is not None else cache_root()
    try:
        return _unpacked(Path(fmu), root)
    except zipfile.BadZipFile as exc:
        raise InputError(f"{fmu}: not a readable FMU (zip) file ({exc})") from None
    except OSError as exc:
        if not Path(fmu).is_file():
            raise InputError(f"{fmu}: cannot read ({exc.strerror or exc})") from None
        raise _cache_error(root, exc) from None


def _unpacked(fmu: Path, root: Path) -> Path:
    target = root / "unpacked" / file_digest(fmu)[:32]
    if target.is_dir():
        if _intact(target, fmu):
            return target
        # damaged (a file deleted, truncated or edited): move it aside in one rename, so that no reader sees it
        # half deleted, remove it (a process that loaded it keeps its open files), and unpack again.
        aside = Path(tempfile.mkdtemp(prefix=".damaged-", dir=target.parent))
        try:
            os.rename(target, aside / "entry")
        except OSError:
            pass                            # a concurrent run moved it first
        shutil.rmtree(aside, ignore_errors=True)
        if target.is_dir() and _intact(target, fmu):
            return target                   # a concurrent run unpacked it again meanwhile
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".unpack-", dir=target.parent))
    try:
        with zipfile.ZipFile(fmu) as z:
            z.extractall(tmp)
        _share_libraries(tmp, target.parent / ".lib")
        try:
            os.rename(tmp, target)
        except OSError:
            if not target.is_dir():   # a concurrent run published it first: use theirs
                raise
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return target
