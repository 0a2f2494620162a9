"""``boomsim check``: does a scene's system fit the FMI ecosystem?

Three checks, all of which must hold for exit status 0 (1 otherwise; 2 for bad input, raised as
`InputError` and reported by the CLI):

1. **FMU validation**: every FMU the scene uses passes ``fmpy.validate_fmu`` with zero messages
   (modelDescription schema, names, ModelStructure, start values, causality/variability, units).
2. **Interface**: the FMUs offer every variable the scene's coupling exchanges (the contract of
   `orchestrator.master`: ``T0/T1/T2[k]`` thermal outputs -> structural inputs, ``rz[k,i]``,
   ``boom_length``, ``boom_length_rate`` structural outputs -> thermal inputs, per ``effects.heating``),
   with the right causality and type Real, and no node beyond ``boom.elements + 1``.  Unlike a run,
   which stops at the first mismatch, every difference is listed by variable name.  This is how a
   swapped thermal FMU (``heating.fmu``) or structure (``boom.fmu``) is checked.
3. **Cross-master agreement**: the scene runs for `CHECK_STEPS` communication steps in the
   orchestrator with ``run.coupling = "jacobi"`` and, exported with `orchestrator.export`, in OSP libcosim
   (``OspSystemStructure.xml``, fixed-step algorithm = Jacobi); the largest difference of
   ``tip_deflection_z`` over the steps must be at most `AGREEMENT_TOL`.  Skipped (not failed) when
   libcosimpy is not installed, and skipped when check 2 failed (nothing could run).

Every FMU run happens in a child process (``python -m orchestrator.check --child ...``) that leaves with
``os._exit`` after flushing: pythonfmu 0.7.0 can abort a process at exit after its instances were freed,
and the two masters must not share one interpreter (module names of two loads of the same FMU,
docs/fmus.md).  `run_child` is also what the tests use to drive libcosim.
"""
from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

from .errors import InputError
from .scene import Scene

CHECK_STEPS = 10          # communication steps run in each master (enough to exercise both exchanges)
AGREEMENT_TOL = 1e-9      # m: the masters do the same arithmetic on the same time points and step sizes;
                          # measured: bit-identical (docs/libcosim.md); 1e-9 m is the acceptance level
CHILD_TIMEOUT = 300.0     # s: a hung child (e.g. a GIL deadlock in an FMU) fails the check, not the shell
REPO = Path(__file__).resolve().parents[1]
_NODE = re.compile(r"^(T[012])\[(\d+)\]$")


@dataclass
class CheckReport:
    """Outcome of `check_scene`: per check a list of problems (empty = passed) and the numbers."""

    validation: dict[str, list[str]] = field(default_factory=dict)     # FMU path -> fmpy messages
    interface: list[str] = field(default_factory=list)                 # differences, by variable name
    tip_difference: float | None = None                                # m, max over the steps
    steps: int = 0
    skipped: list[str] = field(default_factory=list)                   # checks not run, with the reason
    errors: list[str] = field(default_factory=list)                    # a master that failed to run

    @property
    def ok(self) -> bool:
        return (not any(self.validation.values()) and not self.interface and not self.errors
                and (self.tip_difference is None or self.tip_difference <= AGREEMENT_TOL))


# --------------------------------------------------------------------------------------------------
# 2. interface
# --------------------------------------------------------------------------------------------------
def interface_differences(scene: Scene, parts: dict) -> list[str]:
    """Every way the loaded FMUs differ from the coupling contract, one line per variable.

    Parameters
    ----------
    scene : Scene
    parts : dict role -> `orchestrator.master.Participant`

    Returns
    -------
    list[str]
        ``"<role> FMU <file>: <variable>: <difference> (<purpose>)"``; empty when the FMUs fit.  Mirrors
        `orchestrator.master.plan_connections` (which `check_scene` also calls, to confirm), but lists
        all differences instead of raising at the first.
    """
    from .master import STRUCTURAL, THERMAL
    out: list[str] = []
    nodes = scene["boom.elements"] + 1

    def need(p, name, causality, purpose):
        v = p.vars.get(name)
        where = f"{p.label}: {name}"
        if v is None:
            out.append(f"{where}: missing, needed as {causality} ({purpose})")
        elif v.causality != causality:
            out.append(f"{where}: causality '{v.causality}', expected '{causality}' ({purpose})")
        elif v.type != "Real":
            out.append(f"{where}: type {v.type}, expected Real ({purpose})")

    s = parts[STRUCTURAL]
    rz_nodes = sorted({int(m.group(1)) for n in s.vars if (m := re.match(r"^rz\[(\d+),\d+\]$", n))})
    if rz_nodes and rz_nodes[-1] != nodes:
        out.append(f"{s.label}: rz[{rz_nodes[-1]},3]: the FMU has {rz_nodes[-1]} nodes, boom.elements + 1 = {nodes}")
    if THERMAL not in parts:
        return out
    th = parts[THERMAL]
    heating = scene["effects.heating"]
    for name in sorted(n for n in th.vars if (m := _NODE.match(n)) and int(m.group(2)) > nodes):
        out.append(f"{th.label}: {name}: node beyond boom.elements + 1 = {nodes}")
    for j in range(3):
        for k in range(1, nodes + 1):
            name = f"T{j}[{k}]"
            need(th, name, "output", f"temperatures for the structure, heating = '{heating}'")
            need(s, name, "input", f"temperatures from the thermal FMU, heating = '{heating}'")
    geometry = ["boom_length", "boom_length_rate"]
    rz = [f"rz[{k},{i}]" for k in range(1, nodes + 1) for i in range(1, 4)]
    required = {"coupled": geometry + rz, "one-way": geometry}.get(heating, [])
    optional = geometry + rz if heating == "prescribed" else []
    for name in required:
        need(th, name, "input", f"heating = '{heating}'")
        need(s, name, "output", f"input of the thermal FMU, heating = '{heating}'")
    for name in optional:
        if th.has(name, "input"):
            need(s, name, "output", f"input of the thermal FMU, heating = '{heating}'")
    return out


# --------------------------------------------------------------------------------------------------
# child processes
# --------------------------------------------------------------------------------------------------
def scene_spec(scene: Scene) -> dict:
    """A JSON description of a scene that `spec_scene` rebuilds identically in another process: the name
    and the explicitly set keys with their (already typed and path-resolved) values, so the child's
    start-value check sees the same explicit set."""
    return {"name": scene.name, "values": {k: scene[k] for k in sorted(scene.explicit)}}


def spec_scene(spec: dict) -> Scene:
    """The scene of `scene_spec`: the defaults with the explicit values applied."""
    from .scene import default_scene
    return default_scene(spec["name"]).with_overrides(list(spec["values"].items()))


def _child_orchestrator(cfg: dict) -> dict:
    """Run a scene spec in the orchestrator; return the recorded columns asked for."""
    from . import master
    res = master.run(spec_scene(cfg["scene"]), cfg.get("out"), cache=cfg.get("cache"))
    return {"time": list(map(float, res.time)),
            "columns": {c: list(map(float, res[c])) for c in cfg["columns"]}}


def _child_libcosim(cfg: dict) -> dict:
    """Load an exported system in libcosim (``kind`` "osp": OspSystemStructure.xml, "ssp": the .ssp
    package), step it ``steps`` times and return the requested variables after every step.

    ``cfg["read"]`` lists ``[instance, variable]`` pairs (Real), ``cfg["read_integer"]`` Integer ones;
    parameters can be read too (to confirm libcosim applied the exported values: libcosim only warns
    when a parameter binding does not apply)."""
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy._internal import get_last_error_message

    log_output_level(CosimLogLevel.ERROR)
    if cfg["kind"] == "osp":
        ex = CosimExecution.from_osp_config_file(cfg["path"])
    else:
        ex = CosimExecution.from_ssp_file(cfg["path"])
    obs = CosimObserver.create_last_value()
    ex.add_observer(obs)
    refs = {}
    for inst, name in cfg.get("read", []) + cfg.get("read_integer", []):
        i = ex.slave_index_from_instance_name(inst)
        if i is None:
            raise RuntimeError(f"libcosim has no instance '{inst}'")
        by_name = {v.name.decode(): v.reference for v in ex.slave_variables(i)}
        if name not in by_name:
            raise RuntimeError(f"libcosim instance '{inst}' has no variable '{name}'")
        refs[(inst, name)] = (i, by_name[name])
    out = {"time_ns": [], "values": {f"{i}.{n}": [] for i, n in cfg.get("read", []) + cfg.get("read_integer", [])}}
    for k in range(cfg["steps"]):
        if not ex.step(1):
            raise RuntimeError(f"libcosim step {k + 1} failed: {get_last_error_message()}")
        out["time_ns"].append(int(ex.status().current_time))
        for kind, read in (("read", obs.last_real_values), ("read_integer", obs.last_integer_values)):
            for inst, name in cfg.get(kind, []):
                i, vr = refs[(inst, name)]
                out["values"][f"{inst}.{name}"].append(read(i, [vr])[0])
    return out


CHILDREN = {"orchestrator": _child_orchestrator, "libcosim": _child_libcosim}


def run_child(mode: str, cfg: dict, workdir: str | os.PathLike | None = None,
              timeout: float = CHILD_TIMEOUT) -> dict:
    """Run one master (``"orchestrator"`` or ``"libcosim"``) in a fresh interpreter; return its result.

    Raises
    ------
    RuntimeError
        The child failed; the message holds its error (and the tail of its stderr).
    """
    with tempfile.TemporaryDirectory(prefix="boomsim-check-", dir=workdir) as tmp:
        cfg_path, out_path = Path(tmp) / "cfg.json", Path(tmp) / "out.json"
        cfg_path.write_text(json.dumps(cfg))
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join([str(REPO)] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p])
        try:
            proc = subprocess.run([sys.executable, "-m", "orchestrator.check", "--child", mode, str(cfg_path),
                                   str(out_path)], capture_output=True, text=True, timeout=timeout, env=env)
        except subprocess.TimeoutExpired:
            raise RuntimeError(f"{mode} did not finish within {timeout:.0f} s") from None
        result = json.loads(out_path.read_text()) if out_path.is_file() else None
        if result is None or result.get("error"):
            err = result.get("error") if result else f"exit status {proc.returncode}"
            tail = "\n".join(proc.stderr.strip().splitlines()[-5:])
            raise RuntimeError(f"{mode}: {err}" + (f"\n{tail}" if tail else ""))
        return result["result"]


def _child_main(mode: str, cfg_path: str, out_path: str) -> None:
    result = {"error": None, "result": None}
    try:
        result["result"] = CHILDREN[mode](json.loads(Path(cfg_path).read_text()))
    except BaseException as exc:                              # reported through the file
        lines = [ln for ln in str(exc).splitlines() if ln.strip()]
        result["error"] = f"{type(exc).__name__}: {lines[0] if lines else ''}"
    Path(out_path).write_text(json.dumps(result))
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)          # skip pythonfmu 0.7.0's exit-time double free (docs/fmus.md)


# --------------------------------------------------------------------------------------------------
# the check
# --------------------------------------------------------------------------------------------------
def check_scene(scene: Scene, *, steps: int = CHECK_STEPS, cache: str | os.PathLike | None = None,
                report=print, workdir: str | os.PathLike | None = None) -> CheckReport:
    """Run the three checks of the module docstring on a scene, printing as it goes.

    Parameters
    ----------
    scene : Scene
    steps : int
        Communication steps run in each master (``run.end_time`` is set to ``steps * H``).
    cache : path, optional
        FMU cache root.
    report : callable(str)
        Where the lines go (``print`` for the CLI).
    workdir : path, optional
        Parent of the temporary export folder.

    Returns
    -------
    CheckReport
        ``.ok`` tells whether all held.

    Raises
    ------
    InputError
        Bad scene, missing FMU, ``steps < 1`` (exit 2).
    """
    from . import master

    if steps < 1:
        raise InputError(f"--steps must be >= 1, got {steps}")
    rep = CheckReport(steps=steps)
    fmus = master.resolve_fmus(scene, Path(cache) if cache is not None else None)
    parts = {role: master.Participant(role, path, key) for role, (path, key) in fmus.items()}
    _check_validation(parts, rep, report)
    _check_interface(scene, parts, rep, report)
    if rep.interface:
        rep.skipped.append("run: the interface does not fit")
        report("run: skipped (the interface does not fit)")
        return rep
    try:
        import libcosimpy  # noqa: F401
    except ImportError:
        rep.skipped.append("libcosim: libcosimpy is not installed (pip install libcosimpy)")
        report("libcosim: skipped (libcosimpy is not installed)")
        return rep
    _check_agreement(scene, parts, rep, report, steps=steps, cache=cache, workdir=workdir)
    return rep


def _check_validation(parts: dict, rep: CheckReport, report) -> None:
    """1. every FMU through ``fmpy.validate_fmu``."""
    from fmpy.validation import validate_fmu
    for role, p in parts.items():
        msgs = [str(m) for m in validate_fmu(str(p.path))]
        rep.validation[str(p.path)] = msgs
        report(f"validate {role} FMU {p.path.name}: " + ("ok" if not msgs else f"{len(msgs)} message(s)"))
        for m in msgs:
            report(f"    {m}")


def _check_interface(scene: Scene, parts: dict, rep: CheckReport, report) -> None:
    """2. every difference from the coupling contract, confirmed by the master's own plan."""
    from . import master
    from .errors import InterfaceError
    rep.interface = interface_differences(scene, parts)
    try:
        master.plan_connections(scene, parts)
        planned = None
    except InterfaceError as exc:
        planned = str(exc)
    if planned and not rep.interface:                     # the contract above missed what the master checks
        rep.interface.append(planned)
    swapped = [k for k in ("boom.fmu", "heating.fmu") if scene[k]]
    label = f" (replaced: {', '.join(f'{k} = {scene[k]}' for k in swapped)})" if swapped else ""
    report(f"interface{label}: " + ("ok" if not rep.interface else f"{len(rep.interface)} difference(s)"))
    for line in rep.interface:
        report(f"    {line}")


def _check_agreement(scene: Scene, parts: dict, rep: CheckReport, report, *, steps: int, cache, workdir) -> None:
    """3. ``steps`` communication steps in the orchestrator (Jacobi) and in libcosim: tip z must agree."""
    from . import export as export_mod
    from . import master
    H = scene["run.communication_step"]
    # libcosim's fixed-step algorithm is Jacobi with the latest values held over the step
    short = scene.with_overrides([("run.coupling", "jacobi"), ("run.input_hold", "constant"),
                                  ("run.end_time", steps * H), ("run.output_step", 0.0)])
    col = "tip_deflection_z"
    if col not in parts[master.STRUCTURAL].vars:
        rep.errors.append(f"{parts[master.STRUCTURAL].label} has no output '{col}' to compare")
        report(f"run: {rep.errors[-1]}")
        return
    with tempfile.TemporaryDirectory(prefix="boomsim-export-", dir=workdir) as tmp:
        exported = export_mod.export(short, tmp, cache=cache)
        try:
            orch = run_child("orchestrator", {"scene": scene_spec(short), "columns": [col], "cache":
                                              str(cache) if cache is not None else None}, workdir)
            lc = run_child("libcosim", {"kind": "osp", "path": str(exported.osp), "steps": steps,
                                        "read": [[master.STRUCTURAL, col]]}, workdir)
        except RuntimeError as exc:
            rep.errors.append(str(exc))
            report(f"run: failed: {exc}")
            return
    a, b = orch["columns"][col][1:], lc["values"][f"{master.STRUCTURAL}.{col}"]
    if len(a) != len(b) or len(a) != steps:
        rep.errors.append(f"step counts differ: orchestrator {len(a)}, libcosim {len(b)}")
        report(f"run: {rep.errors[-1]}")
        return
    rep.tip_difference = max(abs(x - y) for x, y in zip(a, b))
    verdict = "ok" if rep.tip_difference <= AGREEMENT_TOL else f"exceeds {AGREEMENT_TOL:g} m"
    report(f"run: {steps} steps of {H:g} s, orchestrator (jacobi) vs libcosim (OspSystemStructure.xml): "
           f"max |d tip_deflection_z| = {rep.tip_difference:.3e} m, {verdict}")


if __name__ == "__main__" and len(sys.argv) == 5 and sys.argv[1] == "--child":
    _child_main(sys.argv[2], sys.argv[3], sys.argv[4])
