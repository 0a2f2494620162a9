"""Build the boomsim FMUs: FMI 2.0 co-simulation, packaged with pythonfmu 0.7.0.

    python build_fmus.py                      # all four FMUs, 10 elements, into build/fmus
    python build_fmus.py --elements 5 --out /tmp/fmus --only BoomThermal BoomThermalQuasiSteady

Each FMU ships, as pythonfmu project files in ``resources/``:

- its wrapper script (a module name unique to this FMU, e.g. ``boom_thermal_fmu.py``);
- ``fmus/fmu_support.py`` under the per-FMU name ``<script>_support.py``. Two pythonfmu FMUs in one process
  share any top-level module name, and the copy imported first wins;
- the kernel package it needs, ``fmus/structural/*.py`` or ``fmus/thermal/*.py`` (wrapper scripts excluded).
  There is **no** ``fmus/__init__.py``, so ``fmus`` stays a namespace package, and two FMUs loaded in one process
  merge ``fmus.structural`` and ``fmus.thermal``;
- ``requirements.txt`` (numpy, scipy) and ``boomsim_build.json``, the build record: element count, source hash
  and the SHA-256 of every shipped kernel file.

After pythonfmu has written the FMU, ``modelDescription.xml`` gets the ``<ModelStructure>`` that pythonfmu leaves
incomplete. ``<Outputs>`` lists every output with ``dependencies=""``: in co-simulation an output at the end of
a step depends on the inputs only through the state, so there is no direct feedthrough. ``<InitialUnknowns>``
lists every output, depending on the parameters and on no input. The initial outputs come from
``initial_state()`` of a kernel built from the parameters.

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
REQUIREMENTS = "numpy>=1.24\nscipy>=1.10\n"      # as in pyproject.toml

#: FMU name -> (wrapper script relative to the repository, kernel subpackage it ships).
FMUS: dict[str, tuple[str, str]] = {
    "BoomStructure": ("fmus/structural/boom_structure_fmu.py", "structural"),
    "BoomThermal": ("fmus/thermal/boom_thermal_fmu.py", "thermal"),
    "BoomThermalQuasiSteady": ("fmus/thermal/boom_thermal_quasisteady_fmu.py", "thermal"),
    "BoomThermalPrescribed": ("fmus/thermal/boom_thermal_prescribed_fmu.py", "thermal"),
}


def kernel_files(subpackage: str) -> list[Path]:
    """The kernel modules of ``fmus/<subpackage>`` that an FMU ships (wrapper scripts ``*_fmu.py`` excluded)."""
    folder = REPO / "fmus" / subpackage
    return sorted(p for p in folder.glob("*.py") if not p.name.endswith("_fmu.py"))


def source_files() -> list[Path]:
    """Every file whose content goes into an FMU, plus this build script."""
    files = {SUPPORT_SOURCE, Path(__file__).resolve()}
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
              only: list[str] | tuple[str, ...] | None = None) -> dict[str, Path]:
    """Build the FMUs for ``elements`` boom elements into ``out_dir``, in a child process.

    Parameters
    ----------
    elements : int
        Element count n; the FMUs publish n + 1 nodes of every node array.
    out_dir : path
        Destination folder (created). Existing FMUs of the same name are replaced atomically.
    only : sequence of str, optional
        Subset of ``FMUS`` to build (default: all four).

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


def _build_here(elements: int, out_dir: Path, names: list[str]) -> dict[str, Path]:
    """Build in this process (the command line; ``build_all`` calls it in a child)."""
    if str(REPO) not in sys.path:
        sys.path.insert(0, str(REPO))   # the wrapper scripts import fmus.<kernel> as the tests do
    out_dir.mkdir(parents=True, exist_ok=True)
    digest = source_hash()
    return {name: _build_one(name, elements, out_dir, digest) for name in names}


def _build_one(name: str, elements: int, out_dir: Path, digest: str) -> Path:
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
            project_files=[stage / "fmus", support, stage / "requirements.txt", stage / "boomsim_build.json"],
            canGetAndSetFMUstate=True, canSerializeFMUstate=True)
        final = out_dir / f"{name}.fmu"
        partial = out_dir / f".{name}.fmu.partial"
        _write_with_model_structure(Path(built), partial)
        os.replace(partial, final)
    return final


def _write_with_model_structure(src: Path, dst: Path) -> None:
    """Copy the FMU zip, replacing ``<ModelStructure>`` in modelDescription.xml (see the module docstring)."""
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
        ET.indent(root, space="  ")
        xml = ET.tostring(root, encoding="UTF-8", xml_declaration=True)
        with zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as zout:
            for item in zin.infolist():
                data = xml if item.filename == "modelDescription.xml" else zin.read(item.filename)
                zout.writestr(item.filename, data)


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
    args = parser.parse_args(argv)
    try:
        _check_elements(args.elements)
    except ValueError as err:
        parser.error(str(err))
    for name, path in _build_here(args.elements, args.out.resolve(), _check_names(args.only)).items():
        print(f"{name}: {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
