"""``boomsim export``: write a scene's coupled system for other FMI masters (SSP 1.0 and OSP libcosim).

The exported system is the one `orchestrator.master.run` would simulate: the same FMU files
(`master.resolve_fmus`, built on demand), the same start values (`Scene.start_values` matched against
the modelDescriptions) and the same connections (`master.plan_connections`, checked before anything is
written, so a mismatched replacement FMU is an `InterfaceError` naming the variable).

Two files describe it, each self-contained:

``DIR/<scene>.ssp``
    An SSP 1.0 package (zip): ``SystemStructure.ssd`` plus ``resources/<FMU>.fmu``.  Each FMU is an
    ``ssd:Component`` (instance name = its role, ``structural`` / ``thermal``) with a connector for every
    input and output, the scene's values as an inline ``ssd:ParameterBindings`` / ``ssv:ParameterSet``,
    every exchanged variable as an ``ssd:Connection``, and ``ssd:DefaultExperiment`` start/stop times.
    SSP 1.0 has no communication step; it is given as the OSP annotation that libcosim reads
    (``osp:FixedStepAlgorithm baseStepSize``, namespace `OSP_ANNOTATIONS_NS`), which other tools ignore.
``DIR/OspSystemStructure.xml``
    The OSP libcosim system structure (format version 0.1): ``StartTime``, ``EndTime``,
    ``BaseStepSize`` = ``run.communication_step``, ``Algorithm`` fixedStep, one ``Simulator`` per FMU
    (``source`` = the FMU copied beside the file, ``InitialValues`` = the start values) and one
    ``VariableConnection`` per exchanged variable.  (The OSP schema calls the stop time ``EndTime``.)

Coupling: libcosim's fixed-step algorithm steps all simulators from the outputs of the previous
communication point, which is ``run.coupling = "jacobi"``; an exported system therefore reproduces the
orchestrator's Jacobi run with ``run.input_hold = "constant"`` (tested to 1e-9 m on the tip deflection,
``tests/test_export.py``).  The scene's ``run.coupling`` and ``run.input_hold`` are not representable in
either format and are not exported.

Names: SSP/OSP address parameters by FMU variable name, which is the scene key (``boom.tip_mass``);
values are written with ``repr`` (shortest round-trip decimal), so a reader gets the same doubles.
"""
from __future__ import annotations

import io
import os
import shutil
import xml.etree.ElementTree as ET
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

from .errors import InputError
from .scene import Scene

SSD_NS = "http://ssp-standard.org/SSP1/SystemStructureDescription"
SSC_NS = "http://ssp-standard.org/SSP1/SystemStructureCommon"
SSV_NS = "http://ssp-standard.org/SSP1/SystemStructureParameterValues"
OSP_ANNOTATIONS_NS = "http://opensimulationplatform.com/SSP/OSPAnnotations"
OSP_NS = "http://opensimulationplatform.com/MSMI/OSPSystemStructure"
OSP_ANNOTATION_TYPE = "com.opensimulationplatform"   # ssc:Annotation type that libcosim looks for
OSP_FILE = "OspSystemStructure.xml"
SSD_FILE = "SystemStructure.ssd"
FMU_MIME = "application/x-fmu-sharedlibrary"
GENERATION_TOOL = "boomsim export"
# libcosim reads the .ssd with boost::property_tree, which matches element names *with their prefix*
# ("ssd:Elements", "ssv:Parameters", "osp:Algorithm"): the prefixes below are therefore fixed, not
# just cosmetic (ElementTree writes the registered prefix of each namespace).
PREFIXES = {"ssd": SSD_NS, "ssc": SSC_NS, "ssv": SSV_NS, "osp": OSP_ANNOTATIONS_NS}

_TYPE_TAG = {"Real": "Real", "Integer": "Integer", "Boolean": "Boolean", "String": "String"}


@dataclass
class ExportedSystem:
    """What `export` wrote.

    Attributes
    ----------
    ssp : Path
        The SSP 1.0 package ``<scene>.ssp``.
    osp : Path
        ``OspSystemStructure.xml``.
    fmus : dict[str, Path]
        Role -> the FMU copied beside ``osp``.
    instances : dict[str, str]
        Role -> instance (component / simulator) name.
    connections : list[tuple[str, str, str, str]]
        ``(from instance, output, to instance, input)`` for every exchanged variable.
    start_values : dict[str, dict]
        Role -> ``{variable: value}`` written as parameter bindings and initial values.
    communication_step, start_time, stop_time : float
        [s].
    """

    ssp: Path
    osp: Path
    fmus: dict[str, Path]
    instances: dict[str, str]
    connections: list = field(default_factory=list)
    start_values: dict = field(default_factory=dict)
    communication_step: float = 0.0
    start_time: float = 0.0
    stop_time: float = 0.0


def _text(value) -> str:
    """An XML attribute for a scene value: ``repr`` for floats (round-trips exactly), lower-case bools."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    return str(value)


def _register_prefixes() -> None:
    for prefix, uri in PREFIXES.items():
        ET.register_namespace(prefix, uri)


def _q(ns: str, tag: str) -> str:
    return f"{{{ns}}}{tag}"


def _ssd(scene: Scene, parts: dict, sources: dict[str, str], start: dict, connections: list) -> bytes:
    """The SystemStructure.ssd document (SSP 1.0)."""
    _register_prefixes()
    H, stop = scene["run.communication_step"], scene["run.end_time"]
    root = ET.Element(_q(SSD_NS, "SystemStructureDescription"),
                      {"version": "1.0", "name": scene.name, "generationTool": GENERATION_TOOL})
    system = ET.SubElement(root, _q(SSD_NS, "System"), {"name": scene.name})
    elements = ET.SubElement(system, _q(SSD_NS, "Elements"))
    for role, p in parts.items():
        comp = ET.SubElement(elements, _q(SSD_NS, "Component"),
                             {"name": role, "type": FMU_MIME, "source": sources[role]})
        conns = ET.SubElement(comp, _q(SSD_NS, "Connectors"))
        for v in p.md.modelVariables:
            if v.causality in ("input", "output") and v.type in _TYPE_TAG:
                c = ET.SubElement(conns, _q(SSD_NS, "Connector"), {"name": v.name, "kind": v.causality})
                ET.SubElement(c, _q(SSC_NS, _TYPE_TAG[v.type]))
        if start[role]:
            bindings = ET.SubElement(comp, _q(SSD_NS, "ParameterBindings"))
            binding = ET.SubElement(bindings, _q(SSD_NS, "ParameterBinding"))
            values = ET.SubElement(binding, _q(SSD_NS, "ParameterValues"))
            pset = ET.SubElement(values, _q(SSV_NS, "ParameterSet"), {"version": "1.0", "name": scene.name})
            params = ET.SubElement(pset, _q(SSV_NS, "Parameters"))
            for name, value in start[role].items():
                par = ET.SubElement(params, _q(SSV_NS, "Parameter"), {"name": name})
                ET.SubElement(par, _q(SSV_NS, _TYPE_TAG[p.vars[name].type]), {"value": _text(value)})
    if connections:
        cs = ET.SubElement(system, _q(SSD_NS, "Connections"))
        for a, out, b, inp in connections:
            ET.SubElement(cs, _q(SSD_NS, "Connection"), {"startElement": a, "startConnector": out,
                                                         "endElement": b, "endConnector": inp})
    exp = ET.SubElement(root, _q(SSD_NS, "DefaultExperiment"), {"startTime": "0.0", "stopTime": _text(stop)})
    ann = ET.SubElement(ET.SubElement(exp, _q(SSD_NS, "Annotations")), _q(SSC_NS, "Annotation"),
                        {"type": OSP_ANNOTATION_TYPE})
    alg = ET.SubElement(ann, _q(OSP_ANNOTATIONS_NS, "Algorithm"))
    ET.SubElement(alg, _q(OSP_ANNOTATIONS_NS, "FixedStepAlgorithm"), {"baseStepSize": _text(H)})
    ET.indent(root)
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True)


def _osp(scene: Scene, parts: dict, sources: dict[str, str], start: dict, connections: list) -> bytes:
    """The OspSystemStructure.xml document (OSP system structure 0.1, in its default namespace: the
    tags are written unqualified under an ``xmlns`` attribute on the root)."""
    H, stop = scene["run.communication_step"], scene["run.end_time"]
    root = ET.Element("OspSystemStructure", {"xmlns": OSP_NS, "version": "0.1"})
    for tag, text in (("StartTime", "0.0"), ("EndTime", _text(stop)), ("BaseStepSize", _text(H)),
                      ("Algorithm", "fixedStep")):
        ET.SubElement(root, tag).text = text
    sims = ET.SubElement(root, "Simulators")
    for role, p in parts.items():
        sim = ET.SubElement(sims, "Simulator", {"name": role, "source": sources[role], "stepSize": _text(H)})
        if start[role]:
            ivs = ET.SubElement(sim, "InitialValues")
            for name, value in start[role].items():
                iv = ET.SubElement(ivs, "InitialValue", {"variable": name})
                ET.SubElement(iv, _TYPE_TAG[p.vars[name].type], {"value": _text(value)})
    if connections:
        cs = ET.SubElement(root, "Connections")
        for a, out, b, inp in connections:
            vc = ET.SubElement(cs, "VariableConnection")
            ET.SubElement(vc, "Variable", {"simulator": a, "name": out})
            ET.SubElement(vc, "Variable", {"simulator": b, "name": inp})
    ET.indent(root)
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True)


def validate_ssd(ssp_path: str | os.PathLike) -> list[str]:
    """Validate the ``SystemStructure.ssd`` of an SSP package against the SSP 1.0 XML schema.

    The schema is the normative SSP 1.0 XSD shipped with fmpy (``fmpy/ssp/schema``, identical to the
    one pyssp-standard 0.9.1 ships); the check is ``fmpy.ssp.ssd.read_ssd(path, validate=True)``.

    Parameters
    ----------
    ssp_path : path
        The ``.ssp`` file.

    Returns
    -------
    list[str]
        The schema violations (empty: valid).
    """
    from fmpy.ssp.ssd import read_ssd
    try:
        read_ssd(str(ssp_path), validate=True)
    except Exception as exc:                  # fmpy raises a plain Exception listing the violations
        lines = [ln for ln in str(exc).splitlines() if ln.strip()]
        return lines[1:] if len(lines) > 1 else lines
    return []


def export(scene: Scene, out_dir: str | os.PathLike, *, cache: str | os.PathLike | None = None,
           validate: bool = True) -> ExportedSystem:
    """Write the scene's coupled system as ``<scene>.ssp`` (SSP 1.0) and ``OspSystemStructure.xml``.

    Parameters
    ----------
    scene : Scene
        From `orchestrator.scene.load_scene`.
    out_dir : path
        Output folder (created); existing files of the same names are replaced.
    cache : path, optional
        FMU cache root (default ``$BOOMSIM_CACHE`` or ``~/.cache/boomsim``).
    validate : bool
        Check the written .ssd against the SSP 1.0 schema (`validate_ssd`).

    Returns
    -------
    ExportedSystem

    Raises
    ------
    InputError
        Bad scene or FMU, or an interface mismatch (`InterfaceError`, naming the variable); nothing is
        written then.  Also raised if the written .ssd does not validate (a bug, reported as such).
    """
    from . import master
    cache = Path(cache) if cache is not None else None
    fmus = master.resolve_fmus(scene, cache)
    parts = {role: master.Participant(role, path, key) for role, (path, key) in fmus.items()}
    plan = master.plan_connections(scene, parts)
    start = scene.start_values({r: p.md for r, p in parts.items()})
    connections = ([(master.STRUCTURAL, n, master.THERMAL, n) for n in plan.s_to_t]
                   + [(master.THERMAL, n, master.STRUCTURAL, n) for n in plan.t_to_s])

    names: dict[str, str] = {}
    for role, p in parts.items():                 # file names inside the package and beside the OSP file
        name = p.path.name
        if name in names.values():
            name = f"{role}_{name}"
        names[role] = name

    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"--out: cannot create '{out}' ({exc.strerror or exc})") from None
    copied = {}
    for role, p in parts.items():
        dest = out / names[role]
        if not (dest.exists() and os.path.samefile(dest, p.path)):
            shutil.copyfile(p.path, dest)
        copied[role] = dest

    ssd = _ssd(scene, parts, {r: f"resources/{n}" for r, n in names.items()}, start, connections)
    ssp = out / f"{scene.name}.ssp"
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr(SSD_FILE, ssd)
        for role, p in parts.items():
            zf.write(p.path, f"resources/{names[role]}", compress_type=zipfile.ZIP_STORED)
    ssp.write_bytes(buf.getvalue())
    osp = out / OSP_FILE
    osp.write_bytes(_osp(scene, parts, names, start, connections))

    if validate:
        problems = validate_ssd(ssp)
        if problems:
            raise InputError(f"the exported {ssp.name} does not validate against SSP 1.0: {problems[0]}"
                             f"{f' (and {len(problems) - 1} more)' if len(problems) > 1 else ''}")
    return ExportedSystem(ssp=ssp, osp=osp, fmus=copied, instances={r: r for r in parts},
                          connections=connections, start_values=start,
                          communication_step=scene["run.communication_step"], start_time=0.0,
                          stop_time=scene["run.end_time"])
