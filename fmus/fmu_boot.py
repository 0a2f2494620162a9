"""FMU bootstrap: put the recorded Python's standard library and packages on ``sys.path`` before numpy is imported.

Standard library only. ``build_fmus.py`` ships this file in every FMU as ``resources/<script>_boot.py`` (a module
name unique to the FMU) with ``resources/boomsim_python.json``, the record of the Python the FMU was built for
(its prefix, standard-library folders, site-packages, libpython, numpy/scipy versions). The wrapper script
imports it on its first line, before the support module imports numpy. In the repository (tests, build time)
there is no such module and the wrappers skip the import.

Why. pythonfmu 0.7.0's binary calls plain ``Py_Initialize()`` (no home, no path configuration) when the host
process has no interpreter running, then inserts ``resources/`` at ``sys.path[0]`` and imports the wrapper
script. ``build_fmus.py`` makes the binary load libpython itself (DT_NEEDED + RUNPATH). Python then guesses its
home from the first ``python3`` on the host's ``PATH`` and falls back to its compile-time prefix. Measured with
``env -i PATH=/usr/bin:/bin``: pyenv's 3.11.7 libpython took Debian's ``/usr/lib/python3.11`` standard library,
and no venv's site-packages at all. This module corrects that.

What it does, in order:

1. The target Python is ``$BOOMSIM_FMU_PYTHON`` if set (an interpreter, a venv folder or an installation prefix),
   else the record.
2. **Embedded** (the process was not started as a Python program, ``sys.orig_argv == []``: a C/C++ host, a
   proxy process): unless ``PYTHONHOME`` is set, ``sys.path`` becomes the entries in front of the standard
   library (``resources/`` folders, ``PYTHONPATH``), then the target's standard library, then the target's
   site-packages (through ``site.addsitedir``, so ``.pth`` files work), and ``sys.prefix``/``sys.executable``
   name the target. The interpreter's guessed standard-library and site folders are dropped. With
   ``PYTHONHOME`` set, the target's site-packages are appended only.
3. **Python host** (fmpy, libcosimpy, the orchestrator): nothing changes, unless numpy or scipy is missing
   there; then the target's site-packages are appended (the host's own packages keep precedence).
4. numpy is imported and scipy looked up. If that fails, or the target is another Python minor version, or its
   folders are gone, ``ImportError`` is raised with a message saying what is missing and how to fix it.
   pythonfmu logs it (status fatal) and ``fmi2Instantiate`` returns NULL; the host process survives.

``BOOMSIM_FMU_TRACE=1`` prints one line per decision to stderr.
"""
import os
import sys

RECORD_FILE = "boomsim_python.json"     # written into resources/ by build_fmus.py
OVERRIDE = "BOOMSIM_FMU_PYTHON"          # run-time choice of the Python (interpreter, venv or prefix)
TRACE = "BOOMSIM_FMU_TRACE"
REQUIRED = ("numpy", "scipy")

HERE = os.path.dirname(os.path.abspath(__file__))
_MODEL = os.path.basename(__file__).rsplit("_boot.py", 1)[0]


def _trace(text):
    if os.environ.get(TRACE, "") not in ("", "0") and sys.stderr is not None:
        sys.stderr.write(f"[boomsim {_MODEL}] {text}\n")
        sys.stderr.flush()


def _inside(path, folder):
    path, folder = os.path.normpath(path), os.path.normpath(folder)
    return path == folder or path.startswith(folder.rstrip(os.sep) + os.sep)


def _read_record():
    import json          # after _make_libpython_global: json's C accelerator is an extension module
    try:
        with open(os.path.join(HERE, RECORD_FILE), encoding="utf-8") as f:
            return json.load(f)
    except (OSError, ValueError):
        return None


def _from_path(spec):
    """A target description from a path alone (no subprocess): a python executable, a venv or a prefix."""
    spec = os.path.abspath(os.path.expanduser(spec))
    if os.path.isfile(spec):
        root = os.path.dirname(os.path.dirname(spec))
        executable = spec
    else:
        root = spec
        executable = next((os.path.join(root, "bin", n) for n in ("python3", "python")
                           if os.path.isfile(os.path.join(root, "bin", n))), "")
    if not os.path.isdir(root):
        return {"source": f"${OVERRIDE}={spec}", "missing": f"the folder {root} does not exist"}
    base, system_site, version = root, False, None
    cfg = os.path.join(root, "pyvenv.cfg")
    if os.path.isfile(cfg):                                  # a venv: its base installation is `home`/..
        with open(cfg, encoding="utf-8") as f:
            for line in f:
                key, _, value = line.partition("=")
                key, value = key.strip().lower(), value.strip()
                if key == "home":
                    base = os.path.dirname(value.rstrip(os.sep))
                elif key == "include-system-site-packages":
                    system_site = value.lower() == "true"
                elif key in ("version", "version_info"):
                    version = value
    lib = os.path.join(root, "lib")
    have = sorted(n for n in (os.listdir(lib) if os.path.isdir(lib) else []) if n.startswith("python3."))
    if version is None and len(have) == 1:
        version = have[0][len("python"):]
    info = [int(p) for p in (version or "0.0").split(".")[:2]]
    xy = f"{info[0]}.{info[1]}"
    base_lib = os.path.join(base, "lib", f"python{xy}")
    site = [os.path.join(root, "lib", f"python{xy}", "site-packages")]
    if system_site and base != root:
        site.append(os.path.join(base_lib, "site-packages"))
    if base == root:                                         # a system installation (Debian: dist-packages)
        site += [d for d in (os.path.join(root, "local", "lib", f"python{xy}", "dist-packages"),
                             os.path.join(root, "lib", "python3", "dist-packages")) if os.path.isdir(d)]
    return {"source": f"${OVERRIDE}={spec}", "executable": executable, "version": version or "unknown",
            "version_info": info, "prefix": root, "base_prefix": base,
            "stdlib": [os.path.join(base, "lib", f"python{info[0]}{info[1]}.zip"), base_lib,
                       os.path.join(base_lib, "lib-dynload")], "stdlib_dir": base_lib,
            "site": site}


def _target():
    spec = os.environ.get(OVERRIDE, "").strip()
    if spec:
        return _from_path(spec)
    record = _read_record()
    if record is None:
        return {"source": "this FMU", "missing": f"its record resources/{RECORD_FILE} is missing or unreadable"}
    return dict(record, source=f"the build record (resources/{RECORD_FILE})")


def _describe_running():
    v = sys.version_info
    return f"Python {v[0]}.{v[1]}.{v[2]} with sys.prefix {sys.prefix}"


def _fix_hint(target, problem):
    exe = target.get("executable") or "/path/to/python3"
    install = "" if problem else f"install numpy and scipy for that Python ({exe} -m pip install numpy scipy), or "
    return (f"Fix: {install}point the FMU at a Python {sys.version_info[0]}.{sys.version_info[1]} (or its venv) "
            f"with numpy and scipy: "
            f"{OVERRIDE}=/path/to/venv in the host's environment, or rebuild with "
            f"'python build_fmus.py --python /path/to/python' (docs/fmus.md, 'Moving an FMU').")


def _problem(target):
    """Why the target cannot serve this interpreter (None if it can)."""
    if target.get("missing"):
        return f"the Python named by {target['source']} is unusable: {target['missing']}"
    want = tuple(target.get("version_info", (0, 0))[:2])
    if want != tuple(sys.version_info[:2]):
        return (f"{target['source']} names Python {target.get('version')} ({target.get('prefix')}), but this "
                f"FMU runs in {_describe_running()}: packages of another minor version cannot be imported")
    gone = [p for p in [target.get("stdlib_dir")] + target.get("site", [])[:1] if p and not os.path.isdir(p)]
    if gone:
        return (f"the Python named by {target['source']} is gone from this machine: {' and '.join(gone)} "
                f"{'does' if len(gone) == 1 else 'do'} not exist")
    return None


def _other_boot_ran():
    return any(name.endswith("_fmu_boot") and name != __name__ and getattr(mod, "DONE", False)
               for name, mod in list(sys.modules.items()))


def _add_site(dirs):
    import site
    for d in dirs:
        if os.path.isdir(d) and d not in sys.path:
            site.addsitedir(d)


def _loaded_libpython():
    """Path of the libpython mapped into this process (Linux: /proc/self/maps), or None."""
    try:
        with open("/proc/self/maps", encoding="utf-8", errors="replace") as f:
            for line in f:
                path = line.split(None, 5)[-1].strip() if line.count(" ") >= 5 else ""
                if os.path.basename(path).startswith("libpython3") and ".so" in os.path.basename(path):
                    return path
    except OSError:
        pass
    return None


def _make_libpython_global():
    """Give libpython's symbols global scope, so that extension modules (numpy's, lib-dynload's) can bind to them.

    A host that dlopens the FMU binary with RTLD_LOCAL (the usual choice) loads libpython, the binary's
    DT_NEEDED, as local to the FMU: extension modules, which are not linked against libpython, then fail with
    "undefined symbol: PyObject_SelfIter" (measured). Opening libpython again with RTLD_GLOBAL promotes it
    (glibc). The only dlopen the standard library offers before ctypes (itself an extension module) is the
    import system's: ``_imp.create_dynamic`` with ``sys.setdlopenflags``. libpython defines no
    ``PyInit_`` function, so the call raises ImportError after the dlopen has done its work.
    """
    path = _loaded_libpython()
    if path is None:
        return "no libpython mapped (a statically linked interpreter): nothing to promote"
    import _imp
    from importlib.machinery import ModuleSpec
    flags = sys.getdlopenflags()
    sys.setdlopenflags(os.RTLD_NOW | os.RTLD_GLOBAL)
    try:
        _imp.create_dynamic(ModuleSpec("_boomsim_libpython", None, origin=path))
    except ImportError:
        pass
    finally:
        sys.setdlopenflags(flags)
    return f"{path} opened with RTLD_GLOBAL"


def _embedded(target):
    if os.environ.get("PYTHONHOME"):
        _trace(f"PYTHONHOME is set: standard library kept ({sys.prefix}); site-packages appended")
        _add_site(target["site"])
        return
    if _other_boot_ran():
        _trace("another boomsim FMU set up this interpreter already; site-packages appended if new")
        _add_site(target["site"])
        return
    guessed = {sys.prefix, sys.base_prefix, sys.exec_prefix, sys.base_exec_prefix}
    guessed_libs = [os.path.join(p, sub) for p in guessed for sub in ("lib", "lib64", os.path.join("local", "lib"))]
    user = [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]
    keep = [p for p in sys.path
            if _inside(p, HERE) or p in user or not any(_inside(p, g) for g in guessed_libs)]
    dropped = [p for p in sys.path if p not in keep]
    early = sorted(n for n, m in list(sys.modules.items())
                   if getattr(getattr(m, "__spec__", None), "origin", "frozen") not in ("frozen", "built-in")
                   and any(_inside(getattr(m, "__file__", None) or "/", g) for g in guessed_libs)
                   and not _inside(getattr(m, "__file__", None) or "/", target["base_prefix"]))
    sys.path[:] = keep + [p for p in target["stdlib"] if p not in keep]
    sys.prefix = sys.exec_prefix = target["prefix"]
    sys.base_prefix = sys.base_exec_prefix = target["base_prefix"]
    if target.get("executable") and os.path.isfile(target["executable"]):
        sys.executable = target["executable"]
    _add_site(target["site"])
    _trace(f"embedded interpreter {_describe_running()} (from {target['source']}); dropped {dropped}; "
           f"imported from there before this module: {early}; sys.path = {sys.path}")


def _check_packages(target, problem, embedded):
    import importlib.util
    try:
        import numpy  # noqa: F401
        missing = [name for name in REQUIRED[1:] if importlib.util.find_spec(name) is None]
        error = None
    except Exception as exc:             # ImportError, or a numpy built for another ABI
        missing, error = ["numpy"], exc
    if not missing:
        _trace(f"numpy {numpy.__version__} from {os.path.dirname(numpy.__file__)}")
        return
    what = f"{' and '.join(missing)} cannot be imported in {_describe_running()}"
    if error is not None:
        what += f" ({type(error).__name__}: {error})"
    why = f"; {problem}" if problem else (f"; {target['source']} names {target.get('executable') or target.get('prefix')}"
                                          f" (site-packages {', '.join(target.get('site', []))})")
    message = f"boomsim FMU {_MODEL}: {what}{why}. {_fix_hint(target, problem)}"
    if embedded and sys.stderr is not None:   # pythonfmu 0.7.0 logs nothing when loggingOn = false
        sys.stderr.write(message + "\n")
        sys.stderr.flush()
    raise ImportError(message)


def run():
    embedded = not getattr(sys, "orig_argv", [None])
    promoted = _make_libpython_global() if embedded else ""
    target = _target()
    problem = _problem(target)
    _trace(f"{'embedded' if embedded else 'Python host'}: {_describe_running()}; target {target.get('prefix')} "
           f"from {target['source']}" + (f"; problem: {problem}" if problem else ""))
    if promoted:
        _trace(promoted)
    if problem is None:
        if embedded:
            _embedded(target)
        else:
            import importlib.util
            if any(importlib.util.find_spec(name) is None for name in REQUIRED):
                _trace(f"the host lacks {REQUIRED}: appending {target['site']}")
                _add_site(target["site"])
    _check_packages(target, problem, embedded)


DONE = False
run()
DONE = True
