"""The compiled advance (fmus/structural/step_nb.py via compiled_advance.py) against the integrator's Python loop.

Reference: ``GeneralizedAlpha.advance`` (generalized_alpha.py) on the same problem, the path BoomStructure takes
without a stepper.  Both run the same kernels for forces, iteration matrix and LU (beam_kernels_nb, saddle_lu_nb),
and the compiled advance ports the loop around them (step controller, predictor, modified-Newton decisions), so
every decision is expected to be the same: the step and iteration counts must be equal, and the states agree to
round-off (1e-9 of the peak deflection, the issue-13 trajectory tolerance; measured ~1e-11 and below).  The numpy
path (BOOMSIM_NUMBA=0) against the compiled one: tests/test_compiled_kernels.py's 10 s section-4 trajectory,
which runs this advance.
"""
from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from fmus.structural import assembly, compiled_advance, jit_cache                  # noqa: E402
from fmus.structural.assembly import BoomStructure, StructuralConfig, StructuralInputs   # noqa: E402
from fmus.structural.generalized_alpha import StepController                     # noqa: E402

TRAJECTORY_TOL = 1e-9           # relative to the peak tip deflection of the reference run
SPIN_3RPM = 3.0 * 2.0 * np.pi / 60.0


@pytest.fixture(scope="module", autouse=True)
def compiled():
    if os.environ.get(jit_cache.DISABLE_VARIABLE, "1").strip() == "0":
        pytest.skip(f"{jit_cache.DISABLE_VARIABLE}=0: the suite runs on the numpy kernels")
    loaded = assembly.load_kernels()
    if loaded.module is None:
        pytest.fail(f"the compiled kernel did not load: {loaded.message}")


def _inputs(n, t, torque=(0.0, 0.0, 0.0)):
    ramp = min(t, 1.0)
    return StructuralInputs(T0=np.full(n + 1, 290.0 + 10.0 * ramp), T1=np.linspace(0.0, 5.0, n + 1) * ramp,
                            T2=np.zeros(n + 1), tip_force=np.array([0.0, 0.0, 0.02 * ramp]),
                            hub_torque=np.array(torque, dtype=float))


def _history(model, t_end, H=0.04, torque=(0.0, 0.0, 0.0)):
    """(tip deflections and hub coordinates per communication step, [steps, rejected, Newton iterations])."""
    n = model.config.elements
    state = model.initial_state()
    rows, counts = [], np.zeros(3, dtype=int)
    for k in range(1, int(round(t_end / H)) + 1):
        state = model.advance(state, k * H, _inputs(n, k * H, torque))
        out = model.outputs(state)
        rows.append(np.concatenate([[out["tip_deflection_y"], out["tip_deflection_z"]], state.alpha.q[:12],
                                    state.alpha.lam]))
        counts += (state.steps, state.rejected_steps, state.newton_iterations)
    return np.array(rows), counts


def _pair(**kw):
    cfg = StructuralConfig(thermal_loads=True, **kw)
    model = BoomStructure(cfg)
    assert model.stepper is not None, compiled_advance.unsupported(model)
    reference = BoomStructure(cfg)
    reference.stepper = None            # GeneralizedAlpha.advance on the same compiled problem side
    return model, reference


CASES = [
    dict(hub="free", spin_rate=SPIN_3RPM),                                # section 4: deploying, free, spinning
    dict(hub="clamped"),                                                  # deploying on a clamped hub
    dict(hub="spin-driven", spin_rate=SPIN_3RPM),                         # rheonomic joint, turned LU reuse
    dict(hub="free", deployment=False, initial_length=2.0),               # fixed length (no moving-mesh terms)
    dict(hub="free", spin_rate=SPIN_3RPM, step_tolerance=0.0, time_step=0.005),   # fixed steps
    dict(hub="free", elements=4, bending_strain="centreline", section="rectangle"),
]


@pytest.mark.parametrize("kw", CASES, ids=["section4", "clamped", "spin-driven", "fixed-length", "fixed-steps",
                                           "rectangle-centreline"])
def test_compiled_advance_takes_the_python_loops_decisions(kw):
    """1 s (the stub's 410 rad/s ringing, many rejected steps) of each hub mode, fixed and moving length, fixed and
    adaptive steps: equal step, rejection and iteration counts and the same states to round-off."""
    model, reference = _pair(**kw)
    got, counts = _history(model, 1.0)
    want, counts_ref = _history(reference, 1.0)
    assert counts.tolist() == counts_ref.tolist()
    assert counts[0] > 25                          # sub-steps really were taken (more than one per H)
    peak = np.max(np.abs(want[:, :2]))
    assert peak > 1e-4
    assert np.max(np.abs(got[:, :2] - want[:, :2])) <= TRAJECTORY_TOL * peak
    # hub coordinates (O(1) m and unit vectors) to 1e-9 m; the multipliers to the Newton residual test's
    # force_tol (1e-6) of their largest value: the residual test leaves lam free at that level (measured: 0 on the
    # clamped hub, where every operation is the same; up to 2.6e-7 where the turned-LU reuse's 3 x 3 rotation is
    # summed in another order than numpy's matmul)
    assert np.max(np.abs(got[:, 2:14] - want[:, 2:14])) <= 1e-9
    lam_scale = np.max(np.abs(want[:, 14:]))
    assert np.max(np.abs(got[:, 14:] - want[:, 14:])) <= model.config.force_tolerance * lam_scale


def test_hub_torque_reaches_the_compiled_residual():
    """A torque about the hub axis on the free craft (rigid_hub.torque_generalized_force in the residual): the
    same history as the Python loop, and a different one from no torque (the term is really there)."""
    model, reference = _pair(hub="free", spin_rate=SPIN_3RPM, elements=4)
    torque = (0.0, 0.0, 2.0)
    got, counts = _history(model, 0.4, torque=torque)
    want, counts_ref = _history(reference, 0.4, torque=torque)
    assert counts.tolist() == counts_ref.tolist()
    hub_scale = np.max(np.abs(want[:, 2:14]))
    assert np.max(np.abs(got[:, 2:14] - want[:, 2:14])) <= 1e-10 * hub_scale
    free, _ = _history(BoomStructure(model.config), 0.4)
    assert np.max(np.abs(free[:, 2:14] - got[:, 2:14])) > 1e3 * 1e-10 * hub_scale


def _fail(model, **advance_kw):
    state = model.initial_state()
    n = model.config.elements
    with pytest.raises(assembly.StructuralSolverError) as info:
        model.advance(state, 0.04, _inputs(n, 0.04), **advance_kw)
    return info.value


def test_failures_raise_what_the_python_loop_raises():
    """The work budget and a Newton failure at h_min: the same exception types and messages as the Python loop
    (the FMU turns them into fmi2Discard and a log line, tests/test_misuse.py)."""
    model, reference = _pair(hub="free", spin_rate=SPIN_3RPM, elements=4)
    got, want = _fail(model, max_attempts=3), _fail(reference, max_attempts=3)
    assert isinstance(got, assembly.StructuralWorkBudgetError) and isinstance(want, assembly.StructuralWorkBudgetError)
    assert str(got) == str(want) and "after 3 step attempts" in str(got)
    # an increment tolerance below round-off: no step converges, halving down to h_min
    model, reference = _pair(hub="free", spin_rate=SPIN_3RPM, elements=4, newton_tolerance=1e-20)
    got, want = _fail(model), _fail(reference)
    assert not isinstance(got, assembly.StructuralWorkBudgetError)
    assert str(got) == str(want) and "h_min" in str(got) and "last reason: " in str(got)


def test_reset_restarts_from_a_fresh_matrix():
    """reset_solver_cache (an FMU state restore) drops the compiled stepper's LU: continuing from a saved state
    after a reset is the same as a fresh model continuing from it."""
    model, _ = _pair(hub="free", spin_rate=SPIN_3RPM, elements=4)
    n = model.config.elements
    state = model.advance(model.initial_state(), 0.2, _inputs(n, 0.2))
    model.reset_solver_cache()
    a = model.advance(state, 0.3, _inputs(n, 0.3))
    fresh = BoomStructure(model.config)
    b = fresh.advance(state, 0.3, _inputs(n, 0.3))
    assert a.newton_iterations == b.newton_iterations
    assert np.array_equal(a.alpha.q, b.alpha.q)


def test_a_changed_method_constant_is_refused(monkeypatch):
    """step_nb holds the controller's constants as literals; CompiledAdvance refuses to run if the Python class
    has other values (a change made in one place only)."""
    monkeypatch.setattr(StepController, "SAFETY", 0.7)
    with pytest.raises(RuntimeError, match="SAFETY"):
        BoomStructure(StructuralConfig(elements=2))


@pytest.mark.parametrize("kw", CASES[:4], ids=["section4", "clamped", "spin-driven", "fixed-length"])
def test_compiled_outputs_match_numpy(kw):
    """BoomStructure.outputs from step_nb.outputs against the numpy reference (BoomStructure(compiled=False)) at a
    moving, vibrating state: every scalar to 1e-12 of its size (the energies: of the larger of T and U; the tip
    deflections, differences of positions: of the boom length)."""
    model, _ = _pair(**kw)
    n = model.config.elements
    state = model.advance(model.initial_state(), 0.3, _inputs(n, 0.3))
    got = model.outputs(state)
    want = BoomStructure(model.config, compiled=False).outputs(state)
    assert set(got) == set(want)
    energy = max(abs(want["kinetic_energy"]), abs(want["strain_energy"]))
    for key, value in want.items():
        size = energy if key.endswith("energy") else max(np.max(np.abs(value)), 1e-300)
        if key == "constraint_residual":
            size = 1.0          # round-off level on both paths (~1e-16 m): compared absolutely
        if key.startswith("tip_"):
            size = max(size, want["boom_length"])   # a difference of positions: round-off of the lengths
        assert np.max(np.abs(np.asarray(got[key]) - np.asarray(value))) <= 1e-12 * size, key


def test_outputs_from_the_advance_call_are_those_of_a_separate_outputs_call():
    """advance_outputs (one compiled call per fmi2DoStep) leaves in CompiledAdvance._out what step_nb.outputs
    computes for the new state, bit for bit; outputs() of any other state, or under other inputs, calls
    step_nb.outputs again (reference: the separate step_nb.outputs call the stepper made before)."""
    n = 4
    model = BoomStructure(StructuralConfig(hub="free", spin_rate=SPIN_3RPM, elements=n))
    stepper = model.stepper
    k = stepper.k
    state = model.initial_state()
    first = model.outputs(state)
    for step in range(1, 6):
        before = state
        state = model.advance(state, 0.04 * step, _inputs(n, 0.04 * step))
        fused = stepper.outputs(state.alpha)
        inputs = stepper._inputs()
        separate = np.zeros(k.O_SIZE)
        k.outputs(stepper.ip, stepper.fp, stepper.model_arrays, inputs, stepper.time_buffers, state.alpha.q,
                  state.alpha.v, float(state.alpha.t), separate)
        assert np.array_equal(stepper._out, separate)
        assert fused["tip_deflection_z"] == float(separate[k.O_TIP_Z])
        # an earlier state is not answered from the cache
        again = stepper.outputs(before.alpha)
        assert stepper._out_of is None
        assert again["tip_deflection_z"] != fused["tip_deflection_z"]
    assert first["boom_length"] < fused["boom_length"]          # the deployment moved the boom on


def test_refresh_rule_is_one_rule_in_both_paths():
    """GeneralizedAlpha._refresh_due and step_nb._refresh_due on a grid of (need, k, excess): the same decisions;
    and what the rule says (reference: its definition, refresh_iterations = 3, refresh_cost = 10, REFRESH_BASE = 2):
    a build is bought when the predicted need exceeds 3 and the matrix's excess iterations, with this step's
    k + 1 + need - 2, exceed 10; refresh_cost = 0 is the former need > 3 rule."""
    from fmus.structural.generalized_alpha import GeneralizedAlpha
    k = BoomStructure(StructuralConfig(elements=2)).stepper.k
    ga = GeneralizedAlpha(0.8)
    assert (ga.refresh_iterations, ga.refresh_cost, ga.REFRESH_BASE) == (3, 10.0, 2)
    for need in (0.0, 2.5, 3.0, 3.5, 6.0, 9.4, 9.6, 12.0, np.inf):
        for it in (1, 2, 4):
            for excess in (0.0, 3.0, 8.0, 20.0):
                for cost in (0.0, 10.0):
                    ga.refresh_cost, ga._excess = cost, excess
                    want = ga._refresh_due(need, it)
                    assert k._refresh_due(need, it, excess, 3, cost) == want
                    assert want == (need > 3 and excess + max(0.0, it + 1 + need - 2) > cost)
                    if cost == 0.0:
                        assert want == (need > 3)
    ga.refresh_cost, ga._excess = 10.0, 0.0
    assert not ga._refresh_due(6.0, 1) and ga._refresh_due(9.6, 2) and ga._refresh_due(np.inf, 1)
    ga._excess = 8.0
    assert ga._refresh_due(3.5, 1) and not ga._refresh_due(3.0, 1)


def _cantilever_builds(compiled_loop, refresh_cost, steps=60, dt=0.05):
    """(Newton iterations, matrix builds, tip z history) of the Table-1 cantilever (benchmarks/bench_exudyn_peer.py:
    clamped, 7.5 m, 1.5 kg tip, 1 cm deflection, no heating) at fixed steps of dt."""
    cfg = StructuralConfig(elements=6, initial_length=7.5, deployment=False, hub="clamped", thermal_loads=False,
                           initial_tip_deflection=0.01, time_step=dt, step_tolerance=0.0)
    model = BoomStructure(cfg)
    model.integrator.refresh_cost = refresh_cost
    if compiled_loop:
        model.stepper.fp[model.stepper.k.F_REFRESH_COST] = refresh_cost
    else:
        model.stepper = None
    n = cfg.elements
    inputs = StructuralInputs(T0=np.full(n + 1, 290.0), T1=np.zeros(n + 1), T2=np.zeros(n + 1))
    state, its, builds, z = model.initial_state(), 0, 0, []
    f0 = model.integrator._counters["factorizations"]
    for j in range(1, steps + 1):
        state = model.advance(state, j * dt, inputs)
        its += state.newton_iterations
        if compiled_loop:
            builds += int(model.stepper.stats[model.stepper.k.ST_FACTORIZATIONS])
        z.append(model.outputs(state)["tip_deflection_z"])
    if not compiled_loop:
        builds = model.integrator._counters["factorizations"] - f0
    return its, builds, np.array(z)


def test_refresh_cost_account_is_kept_alike_and_saves_builds():
    """The cantilever at fixed 0.05 s steps, where a reused matrix is often predicted to need 4-8 more iterations:
    the compiled advance and the Python loop take the same iterations and builds (the excess account lives in
    step_nb's cst and in GeneralizedAlpha._excess), tip z to 1e-9 of the 1 cm amplitude; and the cost rule builds
    fewer matrices than the former need > 3 rule (refresh_cost = 0), its tip z within 1e-6 of the amplitude
    (modified Newton's answers differ at the Newton tolerance)."""
    its, builds, z = _cantilever_builds(True, 10.0)
    its_ref, builds_ref, z_ref = _cantilever_builds(False, 10.0)
    assert (its, builds) == (its_ref, builds_ref)
    assert np.max(np.abs(z - z_ref)) <= 1e-9 * 0.01
    its_old, builds_old, z_old = _cantilever_builds(True, 0.0)
    assert builds < builds_old
    assert np.max(np.abs(z - z_old)) <= 1e-6 * 0.01


@pytest.mark.parametrize("hub", ["free", "clamped"])
def test_turned_reuse_turns_every_triple_with_its_own_frame(hub):
    """The reused LU's turn (GeneralizedAlpha._rotation, compiled step_nb._rotation): for a deployed, bent boom
    turned rigidly by Q (every rotating triple: the free hub's coordinates and each node's four vectors), every
    triple's rotation is Q (exact: the frames turn with the body), to 1e-12; and for a bend of one node's triad
    only, that node's four triples turn and the others stay the identity.  Compiled and numpy agree bit for bit
    (the decisions of test_compiled_advance_takes_the_python_loops_decisions rest on it)."""
    from types import SimpleNamespace

    from fmus.structural import generalized_alpha as ga
    model = BoomStructure(StructuralConfig(hub=hub, spin_rate=SPIN_3RPM if hub == "free" else 0.0, elements=4,
                                           thermal_loads=False))
    problem, k, st = model.problem, model.stepper.k, model.stepper
    t = 1.0
    q = model.initial_state().alpha.q.copy()
    q[model.beam_slice] += 1e-3 * np.sin(np.arange(model.beam_slice.stop - model.beam_slice.start))   # bent
    c, s = np.cos(0.4), np.sin(0.4)
    Q = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])
    turned = q.copy()
    lo = 0 if hub == "free" else model.beam_slice.start     # a clamped hub's placement is not an unknown
    turned[lo:] = (q[lo:].reshape(-1, 3) @ Q.T).ravel()
    hub_expected = Q if hub == "free" else np.eye(3)      # a clamped hub's frame stays put
    integrator = ga.GeneralizedAlpha()
    fac = SimpleNamespace(frame=ga._inverse3(problem.frames(q, t)))
    cache = list(st.cache)
    inv = np.empty_like(st.cache[5])
    now = np.empty_like(inv)
    k._frames(st.ip, st.fp, st.model_arrays, q, t, now)
    for g in range(now.shape[0]):
        k._invert3(now[g], inv[g])
    cache[5] = inv
    cst = np.zeros(k.C_SIZE)
    cst[k.C_HAS_FRAME] = 1.0
    n_tri = len(problem.rotating_triples)
    for case, q_new in (("rigid", turned), ("one node", None)):
        if q_new is None:                        # node 2's triad bent by a small rotation about its r_x
            q_new = q.copy()
            b = model.beam_slice.start + 12 * 2
            a = 1e-3
            Rx = np.array([[1.0, 0.0, 0.0], [0.0, np.cos(a), -np.sin(a)], [0.0, np.sin(a), np.cos(a)]])
            q_new[b + 3:b + 12] = (q[b + 3:b + 12].reshape(3, 3) @ Rx.T).ravel()
        rot = integrator._rotation(problem, fac, q_new, t)
        rot_nb = np.empty((n_tri, 3, 3))
        turn = k._rotation(st.ip, st.fp, st.model_arrays, tuple(cache), cst, q_new, t, rot_nb)
        assert turn and rot is not None
        assert np.array_equal(rot, rot_nb)
        groups = problem.rotating_groups
        for j in range(n_tri):
            if case == "rigid":
                expected = hub_expected if groups[j] == 0 else Q
            else:
                expected = Rx if groups[j] == 1 + 2 else np.eye(3)
            assert np.abs(rot[j] - expected).max() <= 1e-12, (case, j, groups[j])


@pytest.mark.parametrize("kw", [dict(hub="free", spin_rate=SPIN_3RPM),
                                dict(hub="free", spin_rate=SPIN_3RPM, step_tolerance=0.0, time_step=0.005)])
def test_the_returned_state_advanced_again_gives_the_bits_of_a_copied_state(kw):
    """CompiledAdvance copies the array of the state it returned last (its rows are views of it) instead of
    concatenating the rows; any other state is concatenated.  Reference: the same run from a deep copy of every
    state (always the concatenation), expected bit for bit, including a state changed in place (the copy sees
    it through the views) and one whose row was replaced by a new array (no longer the stepper's: concatenated)."""
    import copy
    a, b = (BoomStructure(StructuralConfig(thermal_loads=True, elements=4, **kw)) for _ in range(2))
    assert a.stepper is not None and b.stepper is not None
    sa = a.initial_state()
    sb = copy.deepcopy(sa)
    for k in range(1, 31):
        t = 0.04 * k
        if k == 10:                         # in place, on the view of the stepper's array
            sa.alpha.v[5] += 1e-6
            sb.alpha.v[5] += 1e-6
        if k == 20:                         # a new array in place of a row
            sa.alpha.q = sa.alpha.q + 1e-9
            sb.alpha.q = sb.alpha.q + 1e-9
        sa = a.advance(sa, t, _inputs(4, t))
        sb = b.advance(copy.deepcopy(sb), t, _inputs(4, t))
        for name in ("q", "v", "a", "acc", "lam", "dq_last", "dq_prev"):
            assert np.array_equal(getattr(sa.alpha, name), getattr(sb.alpha, name)), (k, name)
        assert (sa.alpha.t, sa.alpha.h_last, sa.alpha.h_next, sa.alpha.h_prev) == \
            (sb.alpha.t, sb.alpha.h_last, sb.alpha.h_next, sb.alpha.h_prev)
        assert (sa.steps, sa.newton_iterations, sa.rejected_steps, sa.newton_failures) == \
            (sb.steps, sb.newton_iterations, sb.rejected_steps, sb.newton_failures)
        oa, ob = a.outputs(sa), b.outputs(sb)
        assert oa.keys() == ob.keys() and all(np.array_equal(oa[x], ob[x]) for x in oa)


def test_advance_counts_are_the_advance_stats():
    """BoomStructure.advance reads the kernel's counters from advance_counts; CompiledAdvance.advance builds its
    AdvanceStats from the same list (reference: the stats of the same call on a second, identical model)."""
    a, b = (BoomStructure(StructuralConfig(thermal_loads=True, elements=3, hub="free", spin_rate=SPIN_3RPM))
            for _ in range(2))
    k = a.stepper.k
    alpha_a, alpha_b = a.initial_state().alpha, b.initial_state().alpha
    for model in (a, b):
        model.problem.inputs = _inputs(3, 0.04)
    new_a, c, _ = a.stepper.advance_counts(alpha_a, 0.04, 0.04, 0.04 / 1024.0, 1e-6, None)
    new_b, stats = b.stepper.advance(alpha_b, 0.04, 0.04, h_min=0.04 / 1024.0, tolerance=1e-6)
    assert np.array_equal(new_a.q, new_b.q)
    assert (int(c[k.ST_STEPS]), int(c[k.ST_REJECTED]), int(c[k.ST_ITERATIONS]), int(c[k.ST_FACTORIZATIONS]),
            int(c[k.ST_ERROR_REJECTED])) == (stats.steps, stats.rejected, stats.newton_iterations,
                                             stats.factorizations, stats.error_rejected)
    assert stats.steps > 0 and stats.newton_iterations > 0
