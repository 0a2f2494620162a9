"""Build the boomsim FMUs: FMI 2.0 co-simulation, packaged with pythonfmu 0.7.0.

    python build_fmus.py                      # all four FMUs, 10 elements, into build/fmus
    python build_fmus.py --elements 5 --out /tmp/fmus --only BoomThermal BoomThermalQuasiSteady

Each FMU ships, as pythonfmu project files in ``resources/``:

- its wrapper script (a module name unique to this FMU, e.g. ``boom_thermal_fmu.py``);
- ``fmus/fmu_support.py`` under the per-FMU name ``<script>_support.py``. Two pythonfmu FMUs in one process
  share any top-level module name, and the copy imported first wins;
- the parameter table ``fmus/parameters.toml`` and its reader ``fmus/parameter_table.py`` (as
  ``<script>_table.py``): the FMU's parameters, defaults and ranges come from it;
- the kernel package it needs, ``fmus/structural/*.py`` or ``fmus/thermal/*.py`` (wrapper scripts excluded).
  There is **no** ``fmus/__init__.py``, so ``fmus`` stays a namespace package, and two FMUs loaded in one process
  merge ``fmus.structural`` and ``fmus.thermal``;
- ``requirements.txt`` (numpy, scipy) and ``boomsim_build.json``, the build record: element count, source hash
  and the SHA-256 of every shipped kernel file;
- ``fmus/fmu_boot.py`` as ``<script>_boot.py`` and ``boomsim_python.json``, the record of the *target Python*
  (``--python``, default the interpreter running the build): version, prefix, standard-library folders,
  site-packages, libpython, numpy/scipy versions. The wrapper script imports the boot module first; in a host
  without Python it puts that standard library and those site-packages on ``sys.path`` before numpy is imported.

The Linux binary (pythonfmu's ``libpythonfmu-export.so``, not linked against libpython) is patched with the
``patchelf`` wheel: DT_NEEDED gains the target's libpython soname (``libpython3.11.so.1.0``) and DT_RUNPATH its
``LIBDIR``. A host with no Python then loads libpython with the FMU; a Python host already has it loaded under
that soname, so nothing is loaded twice. A target Python without a shared libpython (built without
``--enable-shared``) leaves the binary unpatched, with a warning: such an FMU runs in Python hosts only.

After pythonfmu has written the FMU, ``modelDescription.xml`` gets the ``<ModelStructure>`` that pythonfmu leaves
incomplete. ``<Outputs>`` lists every output with ``dependencies=""``: in co-simulation an output at the end of
a step depends on the inputs only through the state, so there is no direct feedthrough. ``<InitialUnknowns>``
lists every output, depending on the parameters and on no input. The initial outputs come from
``initial_state()`` of a kernel built from the parameters.

The same pass declares what pythonfmu's ``Real`` cannot: ``unit``, ``min``, ``max`` and ``nominal`` of every
parameter from its row of ``parameters.toml`` (``min``/``max`` are inclusive in FMI; an exclusive bound such as
``> 0`` is written as ``min="0"`` and the FMU itself refuses 0), and the ``unit`` of every input and output (the
``[unit]`` that ends its description), each unit declared in ``<UnitDefinitions>`` with its SI base-unit
exponents where known (FMI 2.0.4, section 2.2.2).

``build_all`` runs the build in a child process. pythonfmu imports the wrapper scripts and the kernels at build
time and leaves them in ``sys.modules`` and ``sys.path``. A caller that later loads the FMUs in its own process
(the orchestrator) would otherwise run the repository's modules instead of the shipped ones.
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path
from xml.etree import ElementTree as ET

REPO = Path(__file__).resolve().parent
DEFAULT_OUT = REPO / "build" / "fmus"
DEFAULT_ELEMENTS = 10
SUPPORT_SOURCE = REPO / "fmus" / "fmu_support.py"
TABLE_SOURCE = REPO / "fmus" / "parameter_table.py"    # shipped as <script>_table.py (fmu_support imports it)
TABLE_DATA = REPO / "fmus" / "parameters.toml"         # the parameter table, shipped as is
BOOT_SOURCE = REPO / "fmus" / "fmu_boot.py"
PYTHON_RECORD = "boomsim_python.json"             # fmu_boot.RECORD_FILE
PYTHON_QUERY = r"""
import importlib.metadata as md, json, os, site, sys, sysconfig
def version(name):
    try:
        return md.version(name)
    except md.PackageNotFoundError:
        return None
bases = [os.path.join(p, "lib") for p in {sys.base_prefix, sys.base_exec_prefix}]
sites = [p for p in site.getsitepackages() if os.path.isdir(p)]
stdlib = [p for p in sys.path[1:] if any(p.startswith(b) for b in bases) and p not in sites
          and not p.endswith(("site-packages", "dist-packages"))]
cv = sysconfig.get_config_var
print(json.dumps({
    "executable": sys.executable, "version": "%d.%d.%d" % sys.version_info[:3],
    "version_info": list(sys.version_info[:3]), "prefix": sys.prefix, "base_prefix": sys.base_prefix,
    "stdlib": stdlib, "stdlib_dir": sysconfig.get_path("stdlib"), "site": sites,
    "shared": bool(cv("Py_ENABLE_SHARED")), "libdir": cv("LIBDIR"), "soname": cv("INSTSONAME"),
    "ldlibrary": cv("LDLIBRARY"), "platform": sysconfig.get_platform(),
    "packages": {n: version(n) for n in ("numpy", "scipy", "numba", "pythonfmu")}}))
"""
REQUIREMENTS = "numpy>=1.24\nscipy>=1.10\n"      # as in pyproject.toml

#: FMU name -> (wrapper script relative to the repository, kernel subpackage it ships).
FMUS: dict[str, tuple[str, str]] = {
    "BoomStructure": ("fmus/structural/boom_structure_fmu.py", "structural"),
    "BoomThermal": ("fmus/thermal/boom_thermal_fmu.py", "thermal"),
    "BoomThermalQuasiSteady": ("fmus/thermal/boom_thermal_quasisteady_fmu.py", "thermal"),
    "BoomThermalPrescribed": ("fmus/thermal/boom_thermal_prescribed_fmu.py", "thermal"),
}


# modules that a kernel package ships under its own package name but whose one source lives in another package
# (two FMUs in one process must not share a module name): the thermal FMU gets the structural jit_cache as
# fmus/thermal/jit_cache.py
SHARED_SOURCES = {"thermal": [REPO / "fmus" / "structural" / "jit_cache.py"]}


def kernel_files(subpackage: str) -> list[Path]:
    """The kernel modules of ``fmus/<subpackage>`` that an FMU ships (wrapper scripts ``*_fmu.py`` excluded), with
    the shared modules of ``SHARED_SOURCES``."""
    folder = REPO / "fmus" / subpackage
    files = [p for p in folder.glob("*.py") if not p.name.endswith("_fmu.py")] + SHARED_SOURCES.get(subpackage, [])
    return sorted(files, key=lambda f: f.name)


def source_files() -> list[Path]:
    """Every file whose content goes into an FMU, plus this build script."""
    files = {SUPPORT_SOURCE, TABLE_SOURCE, TABLE_DATA, BOOT_SOURCE, Path(__file__).resolve()}
    for script, sub in FMUS.values():
        files.add(REPO / script)
        files.update(kernel_files(sub))
    return sorted(f for f in files if f.is_file())


def source_hash() -> str:
    """SHA-256 (hex) over the FMU sources (names and bytes) and the pythonfmu version.

    Together with the element count it identifies a build, which is how the orchestrator caches FMUs.
    """
    import pythonfmu

    digest = hashlib.sha256(f"pythonfmu {pythonfmu.__version__}\n".encode())
    for f in source_files():
        digest.update(f.relative_to(REPO).as_posix().encode() + b"\0")
        digest.update(hashlib.sha256(f.read_bytes()).hexdigest().encode() + b"\n")
    return digest.hexdigest()


def fmu_build_info(fmu: str | os.PathLike) -> dict:
    """The build record (``resources/boomsim_build.json``) of a built FMU."""
    with zipfile.ZipFile(fmu) as zf:
        return json.loads(zf.read("resources/boomsim_build.json"))


def build_all(elements: int = DEFAULT_ELEMENTS, out_dir: str | os.PathLike = DEFAULT_OUT,
              only: list[str] | tuple[str, ...] | None = None,
              python: str | os.PathLike | None = None) -> dict[str, Path]:
    """Build the FMUs for ``elements`` boom elements into ``out_dir``, in a child process.

    Parameters
    ----------
    elements : int
        Element count n; the FMUs publish n + 1 nodes of every node array.
    out_dir : path
        Destination folder (created). Existing FMUs of the same name are replaced atomically.
    only : sequence of str, optional
        Subset of ``FMUS`` to build (default: all four).
    python : path, optional
        The Python the FMUs are to use in a host without Python: an interpreter, a venv folder or an
        installation prefix (default: this interpreter). It needs numpy and scipy (``target_python``).

    Returns
    -------
    dict
        FMU name -> path of the ``.fmu`` file.
    """
    names = _check_names(only)
    _check_elements(elements)
    out = Path(out_dir).resolve()
    cmd = [sys.executable, str(Path(__file__).resolve()), "--elements", str(int(elements)),
           "--out", str(out), "--only", *names]
    if python is not None:
        cmd += ["--python", str(python)]
    proc = subprocess.run(cmd, capture_output=True, text=True, cwd=REPO)
    if proc.returncode != 0:
        raise RuntimeError(f"building {', '.join(names)} failed (exit {proc.returncode}):\n{proc.stderr}")
    return {name: out / f"{name}.fmu" for name in names}


def _check_names(only) -> list[str]:
    names = list(FMUS) if only is None else list(only)
    unknown = [n for n in names if n not in FMUS]
    if unknown or not names:
        raise ValueError(f"only must name some of {', '.join(FMUS)}, got {only!r}")
    return names


def _check_elements(elements) -> None:
    if isinstance(elements, bool) or int(elements) != elements or elements < 1:
        raise ValueError(f"boom.elements must be an integer >= 1, got {elements!r}")


def _interpreter(python: str | os.PathLike) -> Path:
    """The executable for ``--python``: an interpreter file, or ``bin/python3`` of a venv or prefix folder."""
    path = Path(python).expanduser()
    if path.is_dir():
        for name in ("python3", "python"):
            if (path / "bin" / name).is_file():
                return (path / "bin" / name).absolute()
        raise ValueError(f"--python {python}: the folder has no bin/python3")
    if not path.is_file():
        raise ValueError(f"--python {python}: no such interpreter")
    return path.absolute()


def target_python(python: str | os.PathLike | None = None) -> dict:
    """Describe the Python an FMU will use in a host without Python (the record ``boomsim_python.json``).

    Runs the interpreter (``python``: a file, a venv or a prefix; default ``sys.executable``) and records its
    version, prefixes, standard-library entries of ``sys.path``, site-packages, libpython and the versions of
    numpy, scipy, numba and pythonfmu there.

    Raises
    ------
    ValueError
        The interpreter does not run, is older than 3.11, or lacks numpy or scipy.
    """
    exe = Path(sys.executable) if python is None else _interpreter(python)
    try:
        proc = subprocess.run([str(exe), "-c", PYTHON_QUERY], capture_output=True, text=True, timeout=60,
                              env={k: v for k, v in os.environ.items() if not k.startswith("PYTHON")})
    except OSError as exc:
        raise ValueError(f"--python {exe}: cannot run it ({exc})") from None
    if proc.returncode != 0:
        raise ValueError(f"--python {exe}: it failed to describe itself:\n{proc.stderr[-2000:]}")
    info = json.loads(proc.stdout)
    if tuple(info["version_info"][:2]) < (3, 11):
        raise ValueError(f"--python {exe}: Python {info['version']} is older than 3.11 (pyproject.toml)")
    missing = [n for n in ("numpy", "scipy") if not info["packages"][n]]
    if missing:
        raise ValueError(f"--python {exe}: {' and '.join(missing)} not installed there "
                         f"({exe} -m pip install numpy scipy)")
    return info


def _patchelf() -> str:
    """The patchelf executable (the ``patchelf`` wheel puts it next to this interpreter)."""
    found = shutil.which("patchelf", path=os.pathsep.join([str(Path(sys.executable).parent),
                                                           os.environ.get("PATH", "")]))
    if found is None:
        raise RuntimeError("patchelf not found: install the patchelf wheel (pip install patchelf), "
                           "a dependency in pyproject.toml")
    return found


def link_libpython(binary: bytes, target: dict) -> bytes:
    """The Linux FMU binary with the target's libpython as DT_NEEDED and its LIBDIR as DT_RUNPATH."""
    with tempfile.TemporaryDirectory(prefix="boomsim_patchelf_") as tmp:
        so = Path(tmp) / "fmu.so"
        so.write_bytes(binary)
        tool = _patchelf()
        needed = subprocess.run([tool, "--print-needed", str(so)], capture_output=True, text=True,
                                check=True).stdout.split()
        cmd = [tool, "--set-rpath", target["libdir"]]
        if target["soname"] not in needed:
            cmd += ["--add-needed", target["soname"]]
        subprocess.run(cmd + [str(so)], capture_output=True, text=True, check=True)
        return so.read_bytes()


def _build_here(elements: int, out_dir: Path, names: list[str], python=None) -> dict[str, Path]:
    """Build in this process (the command line; ``build_all`` calls it in a child)."""
    if str(REPO) not in sys.path:
        sys.path.insert(0, str(REPO))   # the wrapper scripts import fmus.<kernel> as the tests do
    target = target_python(python)
    if not (target["shared"] and target["soname"] and target["libdir"]):
        print(f"warning: {target['executable']} has no shared libpython (built without --enable-shared): the "
              f"FMUs are not linked to libpython and run in Python hosts only (docs/fmus.md)", file=sys.stderr)
    out_dir.mkdir(parents=True, exist_ok=True)
    digest = source_hash()
    return {name: _build_one(name, elements, out_dir, digest, target) for name in names}


def _build_one(name: str, elements: int, out_dir: Path, digest: str, target: dict) -> Path:
    from pythonfmu import FmuBuilder, __version__ as pythonfmu_version

    script_rel, sub = FMUS[name]
    script = REPO / script_rel
    kernels = kernel_files(sub)
    with tempfile.TemporaryDirectory(prefix=f"boomsim_{name}_") as tmp:
        stage = Path(tmp) / "stage"
        (stage / "fmus" / sub).mkdir(parents=True)
        for f in kernels:
            shutil.copy2(f, stage / "fmus" / sub / f.name)
        support = stage / f"{script.stem}_support.py"
        shutil.copy2(SUPPORT_SOURCE, support)
        boot = stage / f"{script.stem}_boot.py"
        shutil.copy2(BOOT_SOURCE, boot)
        table_module = stage / f"{script.stem}_table.py"
        shutil.copy2(TABLE_SOURCE, table_module)
        table_data = stage / TABLE_DATA.name
        shutil.copy2(TABLE_DATA, table_data)
        record = stage / PYTHON_RECORD
        record.write_text(json.dumps(target, indent=2), encoding="utf-8")
        (stage / "requirements.txt").write_text(REQUIREMENTS, encoding="utf-8")
        info = {
            "model": name,
            "elements": int(elements),
            "source_hash": digest,
            "pythonfmu": pythonfmu_version,
            "kernel_package": f"fmus.{sub}",
            "kernel_files": {f.name: hashlib.sha256(f.read_bytes()).hexdigest() for f in kernels},
        }
        (stage / "boomsim_build.json").write_text(json.dumps(info, indent=2), encoding="utf-8")
        built = FmuBuilder.build_FMU(
            script, dest=Path(tmp) / f"{name}.fmu",
            project_files=[stage / "fmus", support, boot, table_module, table_data, record,
                           stage / "requirements.txt",
                           stage / "boomsim_build.json"],
            canGetAndSetFMUstate=True, canSerializeFMUstate=True)
        final = out_dir / f"{name}.fmu"
        partial = out_dir / f".{name}.fmu.partial"
        _write_with_model_structure(Path(built), partial, target)
        os.replace(partial, final)
    return final


#: Units as FMI 2.0 <BaseUnit> exponents (and factor to SI), for the units the tables use; others get no BaseUnit.
BASE_UNITS: dict[str, dict[str, str]] = {
    "m": {"m": "1"}, "kg": {"kg": "1"}, "s": {"s": "1"}, "K": {"K": "1"}, "1/K": {"K": "-1"},
    "Pa": {"kg": "1", "m": "-1", "s": "-2"}, "kg/m3": {"kg": "1", "m": "-3"},
    "J/(kg K)": {"m": "2", "s": "-2", "K": "-1"}, "W/(m K)": {"kg": "1", "m": "1", "s": "-3", "K": "-1"},
    "W/m2": {"kg": "1", "s": "-3"}, "m/s": {"m": "1", "s": "-1"}, "m/s2": {"m": "1", "s": "-2"},
    "N": {"kg": "1", "m": "1", "s": "-2"}, "N m": {"kg": "1", "m": "2", "s": "-2"},
    "J": {"kg": "1", "m": "2", "s": "-2"}, "deg": {"rad": "1", "factor": repr(3.141592653589793 / 180.0)},
    "rpm": {"rad": "1", "s": "-1", "factor": repr(2.0 * 3.141592653589793 / 60.0)},
}
NO_UNIT = ("", "-", "1")        # dimensionless: no unit attribute


def _declare_units_and_ranges(root: ET.Element) -> None:
    """Add unit / min / max / nominal to the ScalarVariables (see the module docstring) and <UnitDefinitions>."""
    if str(REPO) not in sys.path:
        sys.path.insert(0, str(REPO))
    from fmus import parameter_table
    used = []
    for v in root.find("ModelVariables").findall("ScalarVariable"):
        typed = next(iter(v), None)
        if typed is None or typed.tag not in ("Real", "Integer"):
            continue
        row = parameter_table.ROWS.get(v.get("name")) if v.get("causality") == "parameter" else None
        if row is not None:
            unit = row.unit
            for attr, bound in (("min", row.minimum), ("max", row.maximum)):
                if bound is not None:
                    typed.set(attr, repr(float(bound)) if typed.tag == "Real" else str(int(bound)))
            if row.nominal is not None and typed.tag == "Real":
                typed.set("nominal", repr(float(row.nominal)))
        else:
            described = (v.get("description") or "").rstrip()
            unit = described[described.rindex("[") + 1:-1] if described.endswith("]") and "[" in described else ""
        if typed.tag == "Real" and unit not in NO_UNIT:   # FMI 2.0: Integer has no unit attribute
            typed.set("unit", unit)
            if unit not in used:
                used.append(unit)
    old = root.find("UnitDefinitions")
    if old is not None:
        root.remove(old)
    if not used:
        return
    units = ET.Element("UnitDefinitions")
    for unit in used:
        node = ET.SubElement(units, "Unit", name=unit)
        if unit in BASE_UNITS:
            ET.SubElement(node, "BaseUnit", BASE_UNITS[unit])
    # Schema order: ModelExchange, CoSimulation, UnitDefinitions, TypeDefinitions, LogCategories, ...
    children = list(root)
    after = [i for i, c in enumerate(children) if c.tag in ("ModelExchange", "CoSimulation")]
    root.insert(after[-1] + 1 if after else 0, units)


def _write_with_model_structure(src: Path, dst: Path, target: dict | None = None) -> None:
    """Copy the FMU zip, replacing ``<ModelStructure>`` in modelDescription.xml and declaring units and ranges
    (``_declare_units_and_ranges``; see the module docstring).

    With a ``target`` (``target_python``) that has a shared libpython, the Linux binary is linked to it
    (``link_libpython``)."""
    with zipfile.ZipFile(src) as zin:
        root = ET.fromstring(zin.read("modelDescription.xml"))
        variables = root.find("ModelVariables").findall("ScalarVariable")
        outputs = [i for i, v in enumerate(variables, 1) if v.get("causality") == "output"]
        parameters = [i for i, v in enumerate(variables, 1) if v.get("causality") == "parameter"]
        structure = root.find("ModelStructure")
        if structure is not None:
            root.remove(structure)
        structure = ET.SubElement(root, "ModelStructure")
        if outputs:
            node = ET.SubElement(structure, "Outputs")
            for i in outputs:
                ET.SubElement(node, "Unknown", index=str(i), dependencies="")
            node = ET.SubElement(structure, "InitialUnknowns")
            deps = " ".join(map(str, parameters))
            for i in outputs:
                ET.SubElement(node, "Unknown", index=str(i), dependencies=deps)
        _declare_units_and_ranges(root)
        ET.indent(root, space="  ")
        xml = ET.tostring(root, encoding="UTF-8", xml_declaration=True)
        sources = {item.filename: zin.read(item.filename) for item in zin.infolist()
                   if item.filename.startswith("resources/") and item.filename.endswith(".py")}
        compiled = _bytecode(sources, target)
        with zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as zout:
            link = target is not None and target["shared"] and target["soname"] and target["libdir"]
            for item in zin.infolist():
                data = xml if item.filename == "modelDescription.xml" else zin.read(item.filename)
                if link and item.filename.startswith("binaries/linux64/") and item.filename.endswith(".so"):
                    data = link_libpython(data, target)
                zout.writestr(item.filename, data)
            for name, data in compiled.items():
                zout.writestr(name, data)


def _bytecode(sources: dict[str, bytes], target: dict | None) -> dict[str, bytes]:
    """``__pycache__`` entries for the FMU's Python files: bytecode of the target Python, validated against the
    source's hash (``checked-hash``, PEP 552), not its time stamp, which unzipping resets.

    Why: an FMU is unzipped to a new folder by most hosts (fmpy's simulate_fmu, libcosim), where every import of
    the wrapper and its kernel package would compile ~8000 lines from source (0.2-0.4 s per instantiation, and in
    every run where bytecode is not written, e.g. PYTHONDONTWRITEBYTECODE=1). A Python of another version ignores
    the files (their tag names the version), and a changed source makes Python compile it as before. Compiled by
    the target interpreter (``compileall``); if it cannot, the FMU ships no bytecode (a warning says why)."""
    exe = (target or {}).get("executable") or sys.executable
    with tempfile.TemporaryDirectory(prefix="boomsim_pyc_") as tmp:
        root = Path(tmp)
        for name, data in sources.items():
            (root / name).parent.mkdir(parents=True, exist_ok=True)
            (root / name).write_bytes(data)
        try:
            proc = subprocess.run([exe, "-m", "compileall", "-q", "--invalidation-mode", "checked-hash",
                                   str(root / "resources")], capture_output=True, text=True, timeout=300,
                                  env={k: v for k, v in os.environ.items() if not k.startswith("PYTHON")})
        except (OSError, subprocess.TimeoutExpired) as exc:
            proc = None
            why = str(exc)
        else:
            why = (proc.stderr or proc.stdout).strip()[-500:]
        if proc is None or proc.returncode != 0:
            print(f"warning: the FMU ships no bytecode ({exe} -m compileall failed: {why})", file=sys.stderr)
            return {}
        return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("__pycache__/*.pyc"))}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description="Build the boomsim FMUs (FMI 2.0 co-simulation, pythonfmu 0.7.0).",
        epilog="examples:\n  python build_fmus.py\n"
               "  python build_fmus.py --elements 5 --out /tmp/fmus --only BoomThermal",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--elements", type=int, default=DEFAULT_ELEMENTS,
                        help=f"number of boom elements n (default {DEFAULT_ELEMENTS})")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT,
                        help="output folder (default build/fmus in the repository)")
    parser.add_argument("--only", nargs="+", choices=list(FMUS), metavar="NAME",
                        help=f"build only these ({', '.join(FMUS)})")
    parser.add_argument("--python", metavar="PATH",
                        help="the Python the FMUs use in a host without Python: an interpreter, a venv or an "
                             "installation prefix, with numpy and scipy (default: this interpreter)")
    args = parser.parse_args(argv)
    try:
        _check_elements(args.elements)
        if args.python is not None:
            target_python(args.python)          # fail before building, with the reason
    except ValueError as err:
        parser.error(str(err))
    for name, path in _build_here(args.elements, args.out.resolve(), _check_names(args.only),
                                  args.python).items():
        print(f"{name}: {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
