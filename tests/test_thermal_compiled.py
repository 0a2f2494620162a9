"""The compiled thermal advance (fmus/thermal/tube_heat_nb.py) against the numpy reference (TubeHeat.advance_numpy).

Reference: the numpy code of tube_heat.py, run on the same inputs (``TubeHeat(config, compiled=False)``).  The
compiled kernel performs the same floating-point operations in the same order, with LAPACK dgtsv's pivoting
written out; the only differences are in how libraries round a few operations (numpy's ``rz @ S0`` goes to
BLAS, ``T0**4`` to libm's pow), so the two agree to round-off.  Tolerance: every field of every advanced state
within ``REL_TOL`` = 1e-12 of its magnitude (max |field|), per communication step, along whole trajectories; a
rate (T0_dot, ...) is the difference quotient 2 (T_theta - T_n) / (theta h) - dT_n, whose round-off is that of T
divided by h, so its magnitude is taken as max(|dT|, |T| / h) with h the proposed next sub-step.  A trajectory is
a contraction (Wilson-theta at theta = 1.4 damps every mode), so round-off does not grow: measured worst
1.4e-14 on the 100 s headline shape, 2.2e-14 over these tests (rates: 3e-15 on their scale, 1e-12 of |dT| alone).
The discrete decisions (sub-step counts, rejections, sun state, clamped nodes) must be equal, not close.  The
proposed next sub-step, 0.9 h tol / err, divides by the departure from linear extrapolation
err ~ |T_n+1 - T_n - h dT_n|, where terms of size h |dT| cancel to O(h^2): that ratio amplifies the temperatures'
round-off, so it is held to STEP_PROPOSAL_RTOL = 1e-10 relative (measured worst 4e-12).

Skipped when numba is not importable or BOOMSIM_NUMBA=0 (the suite then runs on the numpy path); the fallback
tests run in subprocesses either way.
"""
from __future__ import annotations

import math
import os
import pickle
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from fmus.structural.deployment import DeploymentProfile                     # noqa: E402
from fmus.thermal import tube_heat as th                                     # noqa: E402
from fmus.thermal.tube_heat import ThermalConfig, ThermalInputs, TubeHeat     # noqa: E402

REL_TOL = 1e-12
STEP_PROPOSAL_RTOL = 1e-10      # next_step (module docstring)
FIELDS = ("T0", "T1", "T2", "T0_dot", "T1_dot", "T2_dot", "S")
H = 0.04                        # the headline communication step [s]
FIG5 = DeploymentProfile(0.1, speed=0.2, final_length=7.5, acceleration=0.1)   # the headline deployment (Fig. 5)


@pytest.fixture(scope="module")
def kernel():
    status = th.load_kernel()
    if status.module is None:
        pytest.skip(f"compiled thermal kernel unavailable: {status.message}")
    return status.module


def _pair(cfg):
    a, b = TubeHeat(cfg, compiled=True), TubeHeat(cfg, compiled=False)
    assert a.compiled and not b.compiled
    return a, b


def _same_state(sa, sb, where):
    """The compiled state sa matches the numpy state sb (module docstring); returns the worst relative difference."""
    worst = 0.0
    for f in FIELDS:
        x, y = getattr(sa, f), getattr(sb, f)
        scale = max(float(np.max(np.abs(y))), 1e-300)
        if f.endswith("_dot"):      # a rate is a difference quotient: its round-off scales with |T| / h
            scale = max(scale, float(np.max(np.abs(getattr(sb, f[:2])))) / sb.next_step)
        d = float(np.max(np.abs(x - y))) / scale if np.any(x != y) else 0.0
        assert d <= REL_TOL, f"{where}: {f} differs by {d:.3g} of its magnitude"
        worst = max(worst, d)
    assert (sa.t, sa.substeps, sa.rejected_substeps, sa.load_on, sa.shadowed_nodes) == \
        (sb.t, sb.substeps, sb.rejected_substeps, sb.load_on, sb.shadowed_nodes), where
    assert sa.boom_length == sb.boom_length and sa.boom_length_rate == sb.boom_length_rate, where
    assert abs(sa.next_step - sb.next_step) <= STEP_PROPOSAL_RTOL * sb.next_step, where
    return worst


def _outcome(model, state, t_end, inputs, **kw):
    """("ok", state) or (exception type, message)."""
    try:
        return "ok", model.advance(state, t_end, inputs, **kw)
    except (ValueError, th.ThermalSolverError) as err:
        return type(err), str(err)


def _same_outcome(a, b, sa, sb, t_end, inputs, where, **kw):
    ra, rb = _outcome(a, sa, t_end, inputs, **kw), _outcome(b, sb, t_end, inputs, **kw)
    assert ra[0] == rb[0], f"{where}: {ra} vs {rb}"
    if ra[0] == "ok":
        _same_state(ra[1], rb[1], where)
    else:
        assert ra[1] == rb[1], where
    return ra, rb


def _vibrating_rz(t, n):
    """Slopes like the structural FMU's: a bending mode at ~0.7 Hz and the decaying 65 Hz start ringing."""
    x = np.linspace(0.0, 1.0, n + 1)
    slope = 2e-3 * math.sin(4.4 * t) * x * (2.0 - x) + 1e-3 * math.sin(410.0 * t) * math.exp(-t) * x
    rz = np.zeros((n + 1, 3))
    rz[:, 0], rz[:, 1], rz[:, 2] = -slope, 1e-4 * math.cos(0.3 * t), 1.0
    return rz


def test_constants_and_layout_match_the_reference(kernel):
    """The kernel's copies of tube_heat's solver constants are the same numbers (it must stay self-contained), and
    its packed-argument layout is the one TubeHeat uses."""
    for name in ("NEWTON_ATOL", "NEWTON_MAX_ITER", "NEWTON_MIN_FRACTION", "STEP_SAFETY", "STEP_GROW_MAX",
                 "STEP_SHRINK_MIN", "NEWTON_FAIL_SHRINK", "MIN_TIME_STEP", "TINY_STEP", "LANDING_RTOL"):
        assert getattr(kernel, name) == getattr(th, name), name
    # the packed-argument layout TubeHeat._advance_compiled writes and reads
    assert (kernel.N_PAR, kernel.N_BUF, kernel.P_SUN) == (23, 7, 20)
    assert (kernel.B_X, kernel.B_XD, kernel.B_S) == (0, 3, 6)
    assert (th._P_LOAD_ON, th._P_NEXT, th._Q_SUBSTEPS, th._Q_REJECTED, th._Q_CLAMPED) == \
        (kernel.P_LOAD_ON, kernel.P_NEXT, kernel.Q_SUBSTEPS, kernel.Q_REJECTED, kernel.Q_CLAMPED)
    assert (th._Q_FAIL_T, th._Q_FAIL_ERR, th._Q_FAIL_NEWTON, th._Q_FAIL_T0MAX) == \
        (kernel.Q_FAIL_T, kernel.Q_FAIL_ERR, kernel.Q_FAIL_NEWTON, kernel.Q_FAIL_T0MAX)
    assert (th._BUDGET, th._BAD_RZ, kernel.OK) == (kernel.BUDGET, kernel.BAD_RZ, 0)
    order = (kernel.P_T0, kernel.P_TEND, kernel.P_L0, kernel.P_LD, kernel.P_LOLD, kernel.P_LDOLD, kernel.P_LOAD_ON,
             kernel.P_NEXT, kernel.P_MAX_ATTEMPTS, kernel.P_THETA, kernel.P_TOL, kernel.P_T_ON, kernel.P_HMAX)
    assert order == tuple(range(13))


def test_headline_trajectory_matches_numpy(kernel):
    """The headline shape: 10 elements, sun at 80 deg, H = 0.04 s, deploying 0.1 -> 7.5 m (0-39 s) then fixed
    length to 45 s, 1125 communication steps; every state within REL_TOL (module docstring)."""
    a, b = _pair(ThermalConfig(elements=10, incidence=math.radians(80.0)))
    sa, sb = a.initial_state(), b.initial_state()
    lengths = set()
    for k in range(1125):
        t = k * H
        L, Ld, _ = FIG5(t)
        lengths.add(Ld == 0.0)
        inputs = ThermalInputs(_vibrating_rz(t, 10), L, Ld)
        sa = a.advance(sa, t + H, inputs, max_attempts=100000)
        sb = b.advance(sb, t + H, inputs, max_attempts=100000)
        _same_state(sa, sb, f"step {k}")
    assert lengths == {True, False}                 # deploying and fixed-length steps both covered
    assert np.ptp(sb.T1) > 0.5                       # the sun has loaded the tube (not a trivial history)


def test_sun_switching_on_rejections_and_shadow_match_numpy(kernel):
    """Sun on inside an advance (sub-steps end at sun_on_time, rates made consistent again), a tight tolerance with
    long steps allowed (sub-steps rejected and shortened), initial T1/T2 perturbations, and the outer nodes turned
    away from the sun (clamped); the reference counts rejections and clamped nodes, so neither case is vacuous."""
    cfg = ThermalConfig(elements=6, initial_length=3.0, sun_on_time=0.37, incidence=math.radians(60.0),
                        temperature_tolerance=0.01, max_time_step=5.0, initial_T1=0.3, initial_T2=-0.2)
    a, b = _pair(cfg)
    sa, sb = a.initial_state(), b.initial_state()
    rz = np.tile((0.0, 0.0, 1.0), (7, 1))
    rz[5:] = (0.9, 0.0, 0.2)                         # -S0 . rz < 0: clamped
    rejected = shadow = 0
    for k, t_end in enumerate((0.1, 0.2, 0.5, 1.0, 3.0, 7.0, 20.0, 60.0, 200.0)):
        rz_k = rz.copy()
        rz_k[:, 0] += 0.3 * math.sin(k)              # the load jumps at every communication point
        inputs = ThermalInputs(rz_k, 3.0 + 0.01 * k, 0.01 if k < 6 else -0.001)
        sa = a.advance(sa, t_end, inputs)
        sb = b.advance(sb, t_end, inputs)
        _same_state(sa, sb, f"advance to {t_end}")
        rejected += sb.rejected_substeps
        shadow = max(shadow, sb.shadowed_nodes)
    assert rejected > 0 and shadow == 2


@pytest.mark.parametrize("n", [1, 3, 10, 40])
def test_random_inputs_match_numpy(kernel, n):
    """Random slopes (some nodes clamped), lengths, rates (deploying, retracting, fixed), step lengths from 1e-13 s
    (the Euler remainder) to 30 s, and random restarts from the other path's state: outcomes equal (state within
    REL_TOL, or the same error)."""
    rng = np.random.default_rng(1000 + n)
    cfg = ThermalConfig(elements=n, incidence=math.radians(rng.uniform(-90, 90)), sun_on_time=rng.uniform(0, 2),
                        temperature_tolerance=float(rng.choice([0.005, 0.05, 0.5])),
                        max_time_step=float(rng.choice([0.01, 0.2, 1.0])))
    a, b = _pair(cfg)
    sa, sb = a.initial_state(), b.initial_state()
    L = 1.0
    for k in range(60):
        dt = float(rng.choice([1e-13, 1e-3, 0.04, 0.3, 2.0, 30.0]))
        Ld = float(rng.choice([0.0, 0.2, -0.01 * L, rng.uniform(-0.05, 0.5)]))
        rz = rng.normal(size=(n + 1, 3)) * (0.2, 0.05, 1.0) + (0.0, 0.0, 0.5)
        ra, rb = _same_outcome(a, b, sa, sb, sa.t + dt, ThermalInputs(rz, L, Ld), f"n={n} step {k}")
        if ra[0] == "ok":
            sa, sb = ra[1], rb[1]
            L = sb.boom_length
            if k % 7 == 3:
                sa = pickle.loads(pickle.dumps(sb))          # continue the compiled path from the numpy state
    assert sb.t > 10.0


def test_work_budget_raises_the_same_error(kernel):
    """advance(max_attempts=) stops both paths at the same attempt with the same ThermalWorkBudgetError text."""
    a, b = _pair(ThermalConfig(elements=10, incidence=math.radians(80.0), temperature_tolerance=0.001))
    inputs = ThermalInputs(_vibrating_rz(0.0, 10), 7.5, 0.0)
    for attempts in (0, 1, 5, 37):
        ra, rb = _same_outcome(a, b, a.initial_state(), b.initial_state(), 100.0, inputs, f"budget {attempts}",
                               max_attempts=attempts)
        assert ra[0] is th.ThermalWorkBudgetError, ra
        assert f"after {attempts} sub-step attempts" in ra[1]
    ra, _ = _same_outcome(a, b, a.initial_state(), b.initial_state(), 100.0, inputs, "enough", max_attempts=100000)
    assert ra[0] == "ok"


def test_bad_inputs_raise_the_same_errors(kernel):
    """The compiled path checks in the numpy path's order and raises its messages."""
    a, b = _pair(ThermalConfig(elements=4))
    good = np.tile((0.0, 0.0, 1.0), (5, 1))
    nan_rz, zero_rz = good.copy(), good.copy()
    nan_rz[2, 1] = math.nan
    zero_rz[3] = 0.0
    cases = {
        "nan rz": (1.0, ThermalInputs(nan_rz, 1.0, 0.0)),
        "zero rz": (1.0, ThermalInputs(zero_rz, 1.0, 0.0)),
        "shape": (1.0, ThermalInputs(good[:4], 1.0, 0.0)),
        "list rz": (1.0, ThermalInputs(good.tolist(), 1.0, 0.0)),          # accepted by both
        "F-order rz": (1.0, ThermalInputs(np.asfortranarray(good), 1.0, 0.0)),
        "length": (1.0, ThermalInputs(good, -1.0, 0.0)),
        "rate": (1.0, ThermalInputs(good, 1.0, math.inf)),
        "t_end": (-1.0, ThermalInputs(good, 1.0, 0.0)),
        "t_end nan": (math.nan, ThermalInputs(good, 1.0, 0.0)),
        "retracted": (2.0, ThermalInputs(good, 1.0, -1.0)),
        "nan rz and t_end": (-1.0, ThermalInputs(nan_rz, 1.0, 0.0)),
    }
    for label, (t_end, inputs) in cases.items():
        ra, _ = _same_outcome(a, b, a.initial_state(), b.initial_state(), t_end, inputs, label)
        assert (ra[0] == "ok") == (label in ("list rz", "F-order rz")), (label, ra)


def test_compiled_state_pickles_and_continues_exactly(kernel):
    """The FMU saves and restores the ThermalState by pickling: a compiled-path state (its arrays are rows of one
    buffer) round-trips, and advancing from the copy gives bit-identical results."""
    model = TubeHeat(ThermalConfig(elements=10, incidence=math.radians(80.0)), compiled=True)
    s = model.initial_state()
    for k in range(30):
        s = model.advance(s, (k + 1) * H, ThermalInputs(_vibrating_rz(k * H, 10), *FIG5(k * H)[:2]))
    copy = pickle.loads(pickle.dumps(s))
    inputs = ThermalInputs(_vibrating_rz(1.2, 10), *FIG5(1.2)[:2])
    x, y = model.advance(s, 1.2 + H, inputs), model.advance(copy, 1.2 + H, inputs)
    for f in FIELDS:
        assert np.array_equal(getattr(x, f), getattr(y, f)), f
    assert x.next_step == y.next_step and x.load_on == y.load_on
    # the model itself pickles too (it did before the compiled path); the copy loads the kernel again
    twin = pickle.loads(pickle.dumps(model))
    z = twin.advance(copy, 1.2 + H, inputs)
    assert twin.compiled and all(np.array_equal(getattr(x, f), getattr(z, f)) for f in FIELDS)
    numpy_twin = pickle.loads(pickle.dumps(TubeHeat(model.config, compiled=False)))
    assert not numpy_twin.compiled


FALLBACK_SCRIPT = r'''
import json, os, sys
if BLOCK:
    sys.modules["numba"] = None          # import numba now raises ImportError, as on a machine without it
sys.path.insert(0, REPO)
import math
import numpy as np
from fmus.thermal import tube_heat as th
from fmus.thermal.boom_thermal_fmu import BoomThermalFmu
model = th.TubeHeat(th.ThermalConfig(elements=3))
rz = np.tile((0.0, 0.0, 1.0), (4, 1))
state = model.advance(model.initial_state(), 0.5, th.ThermalInputs(rz, 1.0, 0.1))
fmu = BoomThermalFmu(instance_name="fallback", elements=3)
fmu.setup_experiment(0.0)                # the FMI 2.0 life cycle the FMU base class enforces
fmu.enter_initialization_mode()
fmu.exit_initialization_mode()
fmu.do_step(0.0, 0.04)
fmu.do_step(0.04, 0.04)
print(json.dumps({"compiled": model.compiled, "message": model.kernel_status.message, "t": state.t,
                  "T0": state.T0.tolist(), "log": [[int(m.status), m.msg] for m in fmu.log_queue]}))
'''


@pytest.mark.parametrize("how", ["numba unimportable", "BOOMSIM_NUMBA=0"])
def test_fallback_runs_numpy_and_the_fmu_warns_once(tmp_path, how, run_python):
    """With numba unimportable (sys.modules["numba"] = None in a fresh interpreter) or BOOMSIM_NUMBA=0, TubeHeat runs
    the numpy code and says why, the thermal FMU logs exactly one warning saying so, and nothing is compiled."""
    block = how == "numba unimportable"
    script = FALLBACK_SCRIPT.replace("REPO)", repr(str(REPO)) + ")").replace("BLOCK", repr(block))
    env = dict(os.environ, BOOMSIM_CACHE=str(tmp_path / "cache"), BOOMSIM_JIT_CACHE=str(tmp_path / "jit"))
    env.pop("BOOMSIM_NUMBA", None)
    if not block:
        env["BOOMSIM_NUMBA"] = "0"
    report = run_python(script, env, timeout=600)
    assert report["compiled"] is False
    expected = "numba is not importable" if block else "BOOMSIM_NUMBA=0"
    assert expected in report["message"] and "numpy kernels are used" in report["message"]
    reference = TubeHeat(ThermalConfig(elements=3), compiled=False)
    ref = reference.advance(reference.initial_state(), 0.5,
                            ThermalInputs(np.tile((0.0, 0.0, 1.0), (4, 1)), 1.0, 0.1))
    assert report["t"] == 0.5 and report["T0"] == ref.T0.tolist()     # the numpy path, bit for bit
    warnings = [msg for status, msg in report["log"] if status == 1]     # fmi2Warning
    assert len(warnings) == 1 and expected in warnings[0], report["log"]
    assert not (tmp_path / "jit" / "jit").exists()                         # nothing was copied or compiled


def test_first_load_announces_the_compile_once(tmp_path, run_python):
    """An empty cache compiles, and the thermal FMU says so first, in one log line naming the thermal kernel and the
    expected time; a second instance in the same process logs nothing about it, and the next process loads the
    cached copy (a content-hashed copy of fmus/thermal/tube_heat_nb.py) without announcing."""
    try:
        import numba  # noqa: F401
    except ImportError:
        pytest.skip("numba is not installed")
    script = textwrap.dedent(f'''
        import json, sys
        sys.path.insert(0, {str(REPO)!r})
        from fmus.thermal import tube_heat
        from fmus.thermal.boom_thermal_fmu import BoomThermalFmu
        logs = []
        for name in ("a", "b"):
            fmu = BoomThermalFmu(instance_name=name, elements=3)
            fmu.setup_experiment(0.0)
            fmu.enter_initialization_mode()
            fmu.exit_initialization_mode()
            fmu.do_step(0.0, 0.04)
            logs.append([m.msg for m in fmu.log_queue])
        loaded = tube_heat.load_kernel()
        print(json.dumps({{"logs": logs, "module": loaded.module is not None, "compiled": loaded.compiled_now,
                          "message": loaded.message, "file": loaded.module and loaded.module.__file__}}))
    ''')
    env = dict(os.environ, BOOMSIM_CACHE=str(tmp_path / "cache"), BOOMSIM_JIT_CACHE=str(tmp_path / "jit"))
    env.pop("BOOMSIM_NUMBA", None)
    first, second = (run_python(script, env) for _ in range(2))
    about = [[m for m in log if "thermal kernel" in m] for log in first["logs"]]
    assert len(about[0]) == 1 and about[1] == [], first["logs"]
    assert about[0][0].startswith("compiling the thermal kernel, once per machine: ~"), about
    assert first["module"] and first["compiled"]
    assert second["module"] and not second["compiled"]
    assert not any("thermal kernel" in m for log in second["logs"] for m in log), second["logs"]
    assert "loaded the compiled thermal kernel" in second["message"]
    assert Path(first["file"]).parents[2] == tmp_path / "jit" / "jit"      # jit/<name>-<hash>/<package>/<file>
    assert Path(first["file"]).read_bytes() == (REPO / "fmus" / "thermal" / "tube_heat_nb.py").read_bytes()


def test_solver_failure_raises_the_same_error(kernel):
    """Sub-steps shrinking below MIN_TIME_STEP raise the same ThermalSolverError on both paths: Newton failing (a
    NaN in the state) and the step control failing (rates of 1e15 K/s, so every sub-step changes T by far more than
    the tolerance)."""
    a, b = _pair(ThermalConfig(elements=5, initial_length=2.0))
    inputs = ThermalInputs(np.tile((0.0, 0.0, 1.0), (6, 1)), 2.0, 0.0)
    state = b.advance(b.initial_state(), 1.0, inputs)
    broken_t0 = pickle.loads(pickle.dumps(state))
    broken_t0.T0[3] = math.nan
    wild_rates = pickle.loads(pickle.dumps(state))
    wild_rates.T0_dot[1:] = 1e15
    for label, s, expected in (("nan", broken_t0, "Newton did not converge"), ("rates", wild_rates, "change ")):
        ra, _ = _same_outcome(a, b, s, s, 2.0, inputs, label)
        assert ra[0] is th.ThermalSolverError and expected in ra[1], ra
