"""The boomsim FMUs in OSP libcosim (libcosimpy) agree with the orchestrator's Jacobi coupling.

Problem: the scene ``scenes/default.toml`` (free hub at 3 rpm, deployment, beta = 80 deg, coupled heating)
with ``boom.elements = 4``, ``run.end_time = 0.5`` s, ``run.communication_step = 0.01`` s, run twice:

- by the orchestrator (`orchestrator.master.run`, fmpy host) with ``run.coupling = "jacobi"``: per step
  t_n -> t_n+1 both FMUs get the other's outputs at t_n, then both step (see orchestrator/master.py);
- by libcosim's fixed-step algorithm, which is the same Jacobi scheme: after every step it copies each
  connected output to its input, and all slaves then step from those values.  Initial exchange: libcosim
  copies outputs to inputs while both FMUs are in initialization mode; the orchestrator sets the thermal
  inputs rz(0), L(0), dL/dt(0) before the thermal FMU leaves initialization and the structural inputs
  T(0) after the structure left it.  The values are the same, because the initial outputs of both FMUs
  depend on their parameters only (``<InitialUnknowns>``, docs/fmus.md).

Same FMU files (the ones the orchestrator built and recorded in run.json), same start values (run.json
``fmus.<role>.start_values``), same connections (run.json ``connections``), same inputs at every step and
the same Python kernels, and the same doubles for the communication points t_n = (n H_ns) / 1e9 and the step
sizes H_n = t_{n+1} - t_n (libcosim's ``to_double_duration``; orchestrator.master._steps): the results must
be bit-identical (``test_outputs_are_bit_identical``).  Until 2026-12-15 the orchestrator passed H itself,
which differs from t_{n+1} - t_n in the last bit at most steps, and 28 output columns differed by up to 2.3e-10
(first T1[4] at step 6).

Both hosts run in child processes (this file is their entry point): the test process loads no FMU, so a
different build of the same FMU loaded earlier in the session cannot be picked up (docs/fmus.md, module
names), and the children leave with ``os._exit`` after flushing, which skips pythonfmu 0.7.0's exit-time
double free (docs/fmus.md).
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
SCENE = "scenes/default.toml"
ELEMENTS = 4                 # the brief allows 2 or 4; 4 keeps the run at ~1 s per host
END_TIME = 0.5               # s
COMM_STEP_NS = 10_000_000    # communication step H = 0.01 s, in libcosim's nanoseconds
STEPS = 50                   # END_TIME / H
TIP_TOL = 1e-9               # m, absolute: the acceptance tolerance of the brief
CHILD_TIMEOUT = 300          # s; a child that hangs (e.g. a GIL deadlock) fails the test, not CI
OVERRIDES = [f"run.end_time={END_TIME}", f"run.communication_step={COMM_STEP_NS * 1e-9}",
             f"boom.elements={ELEMENTS}", "run.input_hold=constant"]   # libcosim holds the latest values


# --------------------------------------------------------------------------------------------------
# Child-process hosts
# --------------------------------------------------------------------------------------------------
def _orchestrator_child(cfg: dict) -> None:
    """Run the scene with each coupling in ``cfg["couplings"]`` into ``cfg["out"]/<coupling>``."""
    sys.path.insert(0, str(REPO))
    from orchestrator.master import run
    from orchestrator.scene import load_scene
    for coupling in cfg["couplings"]:
        run(load_scene(str(REPO / SCENE), overrides=OVERRIDES + [f"run.coupling={coupling}"]),
            Path(cfg["out"]) / coupling, cache=cfg["cache"])


def _libcosim_child(cfg: dict) -> None:
    """Load the orchestrator's FMUs into a libcosim execution, connect them as run.json says, set the
    same start values, step ``STEPS`` times and write every output after every step to ``cfg["out"]``."""
    from libcosimpy.CosimEnums import CosimVariableCausality, CosimVariableType
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave
    from libcosimpy._internal import get_last_error_message

    info = json.loads(Path(cfg["run_json"]).read_text())
    result = {"error": None, "time_ns": [], "real": {}, "integer": {}}

    def fail(msg):
        result["error"] = f"{msg}: {get_last_error_message()}"
        raise RuntimeError(result["error"])

    try:
        log_output_level(CosimLogLevel.WARNING)
        ex = CosimExecution.from_step_size(COMM_STEP_NS)
        idx, var, slaves = {}, {}, []
        for role in ("structural", "thermal"):
            slave = CosimLocalSlave(fmu_path=info["fmus"][role]["path"], instance_name=role)
            slaves.append(slave)                       # keep alive until _exit
            i = ex.add_local_slave(slave)
            if i < 0:
                fail(f"add_local_slave({role})")
            idx[role] = i
            var[role] = {v.name.decode(): (v.reference, CosimVariableType(v.type),
                                           CosimVariableCausality(v.causality)) for v in ex.slave_variables(i)}
        setters = {CosimVariableType.REAL: (ex.real_initial_value, float),
                   CosimVariableType.INTEGER: (ex.integer_initial_value, int),
                   CosimVariableType.BOOLEAN: (ex.boolean_initial_value, bool),
                   CosimVariableType.STRING: (ex.string_initial_value, str)}
        for role in idx:
            for name, value in info["fmus"][role]["start_values"].items():
                vr, typ, _ = var[role][name]
                setter, conv = setters[typ]
                if not setter(idx[role], vr, conv(value)):
                    fail(f"initial value {role}.{name} = {value!r}")
        for src, dst, key in (("structural", "thermal", "structural->thermal"),
                              ("thermal", "structural", "thermal->structural")):
            for name in info["connections"][key]:
                if ex.connect_real_variables(idx[src], var[src][name][0], idx[dst], var[dst][name][0]) != 0:
                    fail(f"connect {src}.{name} -> {dst}.{name}")
        obs = CosimObserver.create_last_value()
        ex.add_observer(obs)
        outs = {role: {typ: [(n, vr) for n, (vr, t, c) in var[role].items()
                             if c == CosimVariableCausality.OUTPUT and t == typ]
                       for typ in (CosimVariableType.REAL, CosimVariableType.INTEGER)} for role in idx}
        for role in idx:
            for n, _ in outs[role][CosimVariableType.REAL]:
                result["real"][f"{role}:{n}"] = []
            for n, _ in outs[role][CosimVariableType.INTEGER]:
                result["integer"][f"{role}:{n}"] = []
        for k in range(STEPS):
            if not ex.step(1):
                fail(f"step {k + 1}")
            result["time_ns"].append(int(ex.status().current_time))
            for role in idx:
                for typ, read, key in ((CosimVariableType.REAL, obs.last_real_values, "real"),
                                       (CosimVariableType.INTEGER, obs.last_integer_values, "integer")):
                    pairs = outs[role][typ]
                    if pairs:
                        for (n, _), v in zip(pairs, read(idx[role], [vr for _, vr in pairs])):
                            result[key][f"{role}:{n}"].append(v)
    except Exception as exc:                           # reported to the test through the file
        result["error"] = result["error"] or f"{type(exc).__name__}: {exc}"
    Path(cfg["out"]).write_text(json.dumps(result))


def _spawn(mode: str, cfg: dict, tmp: Path) -> None:
    cfg_path = tmp / f"{mode}_cfg.json"
    cfg_path.write_text(json.dumps(cfg))
    proc = subprocess.run([sys.executable, str(Path(__file__).resolve()), mode, str(cfg_path)],
                          cwd=REPO, capture_output=True, text=True, timeout=CHILD_TIMEOUT)
    if proc.returncode != 0:
        pytest.fail(f"{mode} child exited {proc.returncode}\nstdout:\n{proc.stdout[-3000:]}\n"
                    f"stderr:\n{proc.stderr[-3000:]}")


# --------------------------------------------------------------------------------------------------
# Tests
# --------------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """Orchestrator Jacobi and Gauss-Seidel runs, and the libcosim run of the same FMUs."""
    pytest.importorskip("libcosimpy")
    pytest.importorskip("fmpy")
    pytest.importorskip("pythonfmu")
    from orchestrator.results import Results
    tmp = tmp_path_factory.mktemp("libcosim")
    _spawn("orchestrator", {"couplings": ["jacobi", "gauss-seidel"], "out": str(tmp / "orch"),
                            "cache": str(tmp / "cache")}, tmp)
    jac, gs = Results.load(tmp / "orch" / "jacobi"), Results.load(tmp / "orch" / "gauss-seidel")
    _spawn("libcosim", {"run_json": str(tmp / "orch" / "jacobi" / "run.json"), "out": str(tmp / "lc.json")}, tmp)
    lc = json.loads((tmp / "lc.json").read_text())
    return jac, gs, lc


INTEGER_OUTPUTS = ("newton_iterations", "structural_steps", "rejected_steps", "newton_failures", "shadowed_nodes")


def _lc_column(lc: dict, col: str, kind: str = "real") -> np.ndarray:
    """libcosim values of an orchestrator column at t_1..t_N (``role.name`` clash prefixes handled)."""
    role, _, name = col.rpartition(".") if col.startswith(("structural.", "thermal.")) else ("", "", col)
    keys = [k for k in lc[kind] if k.split(":", 1)[1] == name and (not role or k.startswith(role + ":"))]
    assert len(keys) == 1, f"column {col}: libcosim outputs {keys}"
    return np.asarray(lc[kind][keys[0]], dtype=float)


@pytest.mark.integration
def test_libcosim_loads_and_runs_the_fmus(runs):
    """libcosim loads both pythonfmu FMUs, takes every start value and connection, and steps 50 times.

    Expected: no libcosim error; the communication points are exactly t_n = n * 10^7 ns, n = 1..50
    (integer time, exact); the orchestrator recorded the same 51 points (t_0 = 0 and t_1..t_50), bit for bit
    equal to the doubles libcosim passes to fmi2DoStep, ns / 1e9 (orchestrator.master._steps computes
    (n H_ns) / 1e9; n * 0.01 in floating point would differ in the last bit at 8 of the 50 points)."""
    jac, _, lc = runs
    assert lc["error"] is None, lc["error"]
    assert lc["time_ns"] == [n * COMM_STEP_NS for n in range(1, STEPS + 1)]
    assert np.array_equal(jac["time"][1:], np.asarray(lc["time_ns"]) / 1e9)
    assert jac.info["status"] == "completed" and jac.info["coupling"]["scheme"] == "jacobi"


@pytest.mark.integration
def test_tip_deflection_matches_orchestrator_jacobi(runs):
    """Tip deflection histories, libcosim vs the orchestrator's Jacobi run, t_1..t_50.

    Expected: equal up to round-off (module docstring: same FMUs, inputs, call sequence).
    Tolerance: 1e-9 m absolute (the acceptance tolerance of the brief; the deflections are ~1e-3 m).
    Discrimination: the orchestrator's Gauss-Seidel run, which differs from Jacobi only in the lag of the
    temperatures, must differ from the Jacobi run by more than that tolerance, so that the comparison
    resolves the coupling scheme (measured ~8e-9 m); heating effects are larger still (~3e-7 m)."""
    jac, gs, lc = runs
    assert lc["error"] is None, lc["error"]
    for col in ("tip_deflection_z", "tip_deflection_y"):
        err = np.max(np.abs(_lc_column(lc, col) - jac[col][1:]))
        assert err <= TIP_TOL, f"{col}: max |libcosim - orchestrator jacobi| = {err:.3e} m > {TIP_TOL} m"
    scheme_gap = np.max(np.abs(gs["tip_deflection_z"] - jac["tip_deflection_z"]))
    assert scheme_gap > TIP_TOL, f"Jacobi vs Gauss-Seidel differ by only {scheme_gap:.3e} m"


@pytest.mark.integration
def test_every_output_matches_orchestrator_jacobi(runs):
    """Every FMU output (rz, L, dL/dt, energies, hub angle, T0/T1/T2 at every node, ...) at t_1..t_50.

    Expected: equal up to round-off (module docstring).  Tolerance: Real outputs 1e-9 relative to the
    column's largest magnitude (floor 1: absolute for values below 1, e.g. T1 ~ 0.03 K, rz components);
    Integer outputs (newton_iterations, structural_steps, rejected_steps, newton_failures, shadowed_nodes)
    identical, since identical arithmetic must take the same Newton path and the same adaptive steps.  The
    Jacobi vs Gauss-Seidel gap of the temperatures is printed on failure, to judge whether a failure is a
    scheme mismatch."""
    jac, gs, lc = runs
    assert lc["error"] is None, lc["error"]
    coupling_cols = {"coupling_residual", "coupling_residual_rz", "coupling_iterations"}
    compared = 0
    for col in jac:
        if col == "time" or col in coupling_cols:
            continue
        name = col.rpartition(".")[2]
        kind = "integer" if name in INTEGER_OUTPUTS else "real"
        ref = jac[col][1:]
        got = _lc_column(lc, col, kind)
        if kind == "integer":
            assert np.array_equal(got, ref), f"{col}: libcosim {got} vs orchestrator {ref}"
        else:
            tol = 1e-9 * max(1.0, float(np.max(np.abs(ref))))
            err = float(np.max(np.abs(got - ref)))
            gap = float(np.max(np.abs(gs[col] - jac[col])))
            assert err <= tol, f"{col}: max |libcosim - jacobi| = {err:.3e} > {tol:.3e} (|GS - jacobi| = {gap:.3e})"
        compared += 1
    n = ELEMENTS + 1
    assert compared >= 3 * n + 3 * n, f"only {compared} columns compared"   # rz[k,i] and T0/T1/T2[k] at least


@pytest.mark.integration
def test_outputs_are_bit_identical(runs):
    """Every output column, libcosim vs the orchestrator's Jacobi run, t_1..t_50: exactly equal.

    Expected: identical arithmetic (module docstring: same FMU files, start values, inputs, communication
    points and step sizes as doubles), so no round-off difference at all; the 1e-9 tolerances of the two tests
    above are the brief's acceptance level, this test is the stronger statement that the two hosts drive the
    FMUs identically.  Measured before the step sizes agreed: 28 columns differed, up to 2.3e-10."""
    jac, _, lc = runs
    assert lc["error"] is None, lc["error"]
    differ = []
    for col in jac:
        if col == "time" or col in {"coupling_residual", "coupling_residual_rz", "coupling_iterations"}:
            continue
        kind = "integer" if col.rpartition(".")[2] in INTEGER_OUTPUTS else "real"
        d = np.abs(_lc_column(lc, col, kind) - np.asarray(jac[col][1:], dtype=float))
        if d.max() > 0.0:
            differ.append(f"{col} (max {d.max():.3e} from step {int(np.flatnonzero(d > 0)[0]) + 1})")
    assert not differ, f"{len(differ)} columns differ: " + ", ".join(differ[:8])


if __name__ == "__main__":                               # child-process entry point (see module docstring)
    _mode, _cfg = sys.argv[1], json.loads(Path(sys.argv[2]).read_text())
    _status = 0
    try:
        {"orchestrator": _orchestrator_child, "libcosim": _libcosim_child}[_mode](_cfg)
    except BaseException:
        import traceback
        traceback.print_exc()
        _status = 1
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(_status)                                    # skip pythonfmu 0.7.0's exit-time double free
