"""An effect switched off gives the answer of the full model with that effect made neutral.

Issue: "Simulate only what the scene calls for ... a scene with an effect off gives the same answer as the
full model with that effect's parameters neutral (solver tolerance)".  Three effects, each checked where it
is switched off:

- thermal loads Q_T (Eq. 28), kernel: ``thermal_loads=False`` never evaluates Q_T; with T0 = T_ref and
  T1 = T2 = 0 the temperature increments entering Eq. (28) are exactly 0.0, so Q_T = 0 and dQ_T/dq = 0;
- moving-mesh inertia C(t), K(t) (Eqs. 18, 19), kernel: ``deployment=False`` never builds them; with
  l_dot = l_ddot = 0 their factors 2 l_dot/l and (l_dot/l)^2, l_ddot/l are exactly 0.0, so C = K = 0;
- heating at scene level: ``effects.heating = "off"`` does not load the thermal FMU at all; the neutral
  coupled run needs S0 = 0 AND emissivity 0 (see `test_zero_flux_alone_is_not_neutral`).

Because every neutral term is an exact floating-point zero, the neutral and the switched-off runs do the same
arithmetic and agree to the last bit (measured: difference 0.0 everywhere).  The assertions use the solver's
own accuracy as tolerance (NEWTON_RTOL below), as the issue asks; each test also has a control showing the
comparison would detect the effect if it were not neutral.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from fmus.structural.assembly import BoomStructure, StructuralConfig, StructuralInputs

REPO = Path(__file__).resolve().parents[1]
# Tolerance of the comparisons, relative to the largest |value| of the compared quantity: the structural
# Newton tolerance (solver.newton_tolerance default, a scaled increment), i.e. "equal to solver tolerance".
NEWTON_RTOL = 1e-10
KERNEL_ELEMENTS = 3          # small meshes keep the kernel runs at a fraction of a second
KERNEL_END_TIME = 0.2        # s, 20 structural steps of 0.01 s
COMM_STEP = 0.01             # s, inputs held over each advance like the FMU does


def _config(**kw):
    """Default (deploying, free hub, Table 1 tube) config with a small mesh."""
    return StructuralConfig(elements=KERNEL_ELEMENTS, **kw)


def _neutral_inputs(model):
    """T0 = T_ref at every node, T1 = T2 = 0 [K]: the thermal strain of Eq. (24) vanishes identically."""
    n1 = model.n_nodes
    return StructuralInputs(np.full(n1, model.config.reference_temperature), np.zeros(n1), np.zeros(n1))


def _trajectory(model, inputs, end_time=KERNEL_END_TIME):
    """q(t) at every communication point, advancing with inputs held per step (as the FMU does)."""
    state = model.initial_state()
    qs = [state.alpha.q.copy()]
    for k in range(1, int(round(end_time / COMM_STEP)) + 1):
        state = model.advance(state, k * COMM_STEP, inputs)
        qs.append(state.alpha.q.copy())
    return np.array(qs)


def _probe_state(model, seed=0):
    """A deformed, moving state: the initial state plus small random displacements and velocities."""
    rng = np.random.default_rng(seed)
    a = model.initial_state().alpha
    q = a.q + 1e-4 * rng.standard_normal(a.q.size)
    v = a.v + 1e-3 * rng.standard_normal(a.v.size)
    return q, v


def _rel_diff(a, b):
    """max |a - b| / max |b| (0 when both vanish)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    scale = np.max(np.abs(b))
    return float(np.max(np.abs(a - b)) / scale) if scale > 0 else float(np.max(np.abs(a - b)))


def _dense(m):
    return m.toarray() if hasattr(m, "toarray") else np.asarray(m)


class _ForcedMovingMesh(BoomStructure):
    """BoomStructure on the moving-mesh code path (``moving`` set) although the boom length is fixed."""

    def __init__(self, config):
        super().__init__(config)
        self.moving = True


# --------------------------------------------------------------------------------------------------
# Kernel: thermal loads
# --------------------------------------------------------------------------------------------------
def test_thermal_loads_off_equals_neutral_temperatures_in_forces_and_tangents():
    """Residual f and tangents K_t, C_t of Eq. (31) at a deformed moving state, 3 elements, deploying boom.

    thermal_loads=False assembles Q - ... without Q_T; thermal_loads=True with T0 = T_ref, T1 = T2 = 0
    evaluates Q_T = l int E alpha_T (T - T_ref) d eps_xx/dq (Eq. 28) with T - T_ref = 0.0 exactly, hence
    Q_T = 0 and dQ_T/dq = 0.  Expected: identical f, K_t, C_t (tolerance NEWTON_RTOL relative; bitwise in
    practice).  Control: T1 = 1 K at the tip node changes f by far more than the tolerance.
    """
    off = BoomStructure(_config(thermal_loads=False))
    on = BoomStructure(_config(thermal_loads=True))
    assert not off.thermal and on.thermal
    q, v = _probe_state(on)
    t = 0.5
    on.problem.inputs = _neutral_inputs(on)
    off.problem.inputs = _neutral_inputs(off)
    f_on, K_on, C_on = on.problem.forces(q, v, t, True)
    f_off, K_off, C_off = off.problem.forces(q, v, t, True)
    assert _rel_diff(f_on, f_off) <= NEWTON_RTOL
    assert _rel_diff(_dense(K_on), _dense(K_off)) <= NEWTON_RTOL
    assert _rel_diff(_dense(C_on), _dense(C_off)) <= NEWTON_RTOL

    hot = _neutral_inputs(on)
    hot.T1[-1] = 1.0
    on.problem.inputs = hot
    f_hot = on.problem.forces(q, v, t, False)[0]
    assert _rel_diff(f_hot, f_off) > 10 * NEWTON_RTOL      # the comparison sees a 1 K gradient (measured 3.6e-7)


def test_thermal_loads_off_equals_neutral_temperatures_over_a_run():
    """0.2 s of the deploying free spacecraft, 3 elements, dt = 0.01 s: q(t) with and without Q_T.

    Same argument as above (Q_T = 0 exactly at T = T_ref, T1 = T2 = 0), so the Newton iterates coincide and
    the trajectories agree to solver tolerance: max |dq| <= NEWTON_RTOL max |q| (measured 0.0).
    """
    off = BoomStructure(_config(thermal_loads=False))
    on = BoomStructure(_config(thermal_loads=True))
    q_off = _trajectory(off, _neutral_inputs(off))
    q_on = _trajectory(on, _neutral_inputs(on))
    assert _rel_diff(q_on, q_off) <= NEWTON_RTOL
    # The run is not trivial: the boom deploys (the tip moves by mm over 0.2 s).
    assert np.max(np.abs(q_off[-1] - q_off[0])) > 1e-4


# --------------------------------------------------------------------------------------------------
# Kernel: moving-mesh terms of deployment
# --------------------------------------------------------------------------------------------------
def test_deployment_off_and_zero_speed_take_the_same_path():
    """deployment=False vs deployment=True with deployment.speed = 0.

    Both give DeploymentProfile.moving = False (speed 0 holds the length), so neither assembles C or K and
    L(t) = boom.initial_length for all t: the comparison is of identical code paths, stated here so that a
    change of that rule shows up.  The real check of the neutral moving-mesh terms is the next test.
    """
    off = BoomStructure(_config(deployment=False))
    still = BoomStructure(_config(deployment=True, speed=0.0))
    assert not off.moving and not still.moving
    for t in (0.0, 1.0, 50.0):
        assert still.length(t) == off.length(t) == (0.1, 0.0, 0.0)


def test_moving_mesh_matrices_vanish_at_zero_length_rate():
    """Fixed-length boom (deployment=False) vs the same model with the moving-mesh terms forced on.

    Eqs. (18), (19): C_e = 2 l (l_dot/l) int rho N^T (phi psi) and K_e = l int rho N^T [(l_dot/l)^2 (...) +
    (l_ddot/l) (...)], both exactly 0 at l_dot = l_ddot = 0.  Expected: every element C, K entry is 0.0 at
    zero rates, which is why the moving model keeps none of them while its length is at rest (before the
    start, after the stop: _BoomProblem._at stores C8 = K8 = None), and f, K_t, C_t at a deformed moving
    state are identical (tolerance NEWTON_RTOL relative).  Control: the element matrices at l_dot = 0.2/3
    m/s are non-zero (the moving path does compute something while the length changes).
    """
    off = BoomStructure(_config(deployment=False, thermal_loads=False))
    forced = _ForcedMovingMesh(_config(deployment=False, thermal_loads=False))
    t = 0.3
    _, C0, K0 = forced.elements.inertia_matrices(0.1 / KERNEL_ELEMENTS, 0.0, 0.0)
    assert np.all(C0 == 0.0) and np.all(K0 == 0.0)
    d = forced.problem._at(t)
    assert d["C8"] is None and d["K8"] is None
    _, C_e, K_e = forced.elements.inertia_matrices(0.1 / KERNEL_ELEMENTS, 0.2 / KERNEL_ELEMENTS, 0.0)
    assert np.max(np.abs(C_e)) > 0 and np.max(np.abs(K_e)) > 0

    q, v = _probe_state(off)
    for m in (off, forced):
        m.problem.inputs = _neutral_inputs(m)
    f_off, K_off, C_off = off.problem.forces(q, v, t, True)
    f_f, K_f, C_f = forced.problem.forces(q, v, t, True)
    assert _rel_diff(f_f, f_off) <= NEWTON_RTOL
    assert _rel_diff(_dense(K_f), _dense(K_off)) <= NEWTON_RTOL
    assert np.max(np.abs(_dense(C_f))) == 0.0 and np.max(np.abs(_dense(C_off))) == 0.0


def test_deployment_off_equals_forced_moving_mesh_over_a_run():
    """0.2 s of the fixed 0.1 m boom on the free hub, 3 elements: q(t) without and with C, K (= 0) assembled.

    Expected: equal to solver tolerance, max |dq| <= NEWTON_RTOL max |q| (measured 0.0): C v + K q = 0
    adds nothing to the residual and the zero C, K add nothing to the iteration matrix.
    """
    off = BoomStructure(_config(deployment=False, thermal_loads=False))
    forced = _ForcedMovingMesh(_config(deployment=False, thermal_loads=False))
    q_off = _trajectory(off, _neutral_inputs(off))
    q_f = _trajectory(forced, _neutral_inputs(forced))
    assert _rel_diff(q_f, q_off) <= NEWTON_RTOL
    assert np.max(np.abs(q_off[:, off.tip_slice][:, 2] - q_off[0, off.tip_slice][2])) > 1e-5   # tip vibrates


# --------------------------------------------------------------------------------------------------
# Scene level (orchestrator + FMUs)
# --------------------------------------------------------------------------------------------------
SCENE = REPO / "scenes" / "default.toml"
SHORT = ["run.end_time=0.5", "boom.elements=2"]
# Thermal parameters under which the coupled thermal FMU is a fixed point at T_ref = 290 K: no absorbed sun
# (S0 = 0) and no emission to 0 K space (emissivity 0); uniform T0 = root temperature is annihilated by
# K_x and K_c (their rows sum to zero), so dT/dt = 0 and T0 = 290, T1 = T2 = 0 exactly (Eqs. 37-42).
NEUTRAL_HEATING = ["effects.heating=coupled", "heating.solar_flux=0", "boom.emissivity=0",
                   "heating.initial_temperature=290", "heating.root_temperature=290"]
STRUCTURAL_COLUMNS = ["tip_deflection_y", "tip_deflection_z", "hub_attitude_angle", "boom_length",
                      "kinetic_energy", "strain_energy"] + [f"rz[{k},{i}]" for k in (1, 2, 3) for i in (1, 2, 3)]


@pytest.fixture(scope="module")
def runner(tmp_path_factory):
    """run(scene overrides) -> (results, run.json dict), sharing one FMU cache for the module."""
    pytest.importorskip("fmpy")
    pytest.importorskip("pythonfmu")
    from orchestrator.master import run
    from orchestrator.scene import load_scene
    cache = tmp_path_factory.mktemp("cache")
    done = {}

    def go(overrides):
        key = tuple(overrides)
        if key not in done:                # the same scene is run once per module
            out = tmp_path_factory.mktemp(f"run{len(done)}")
            res = run(load_scene(str(SCENE), overrides=SHORT + overrides), out, cache=cache)
            done[key] = res, json.loads((out / "run.json").read_text())
        return done[key]

    return go


def _max_column_diff(a, b, columns):
    """Largest relative difference over the columns, each relative to its own max |value|."""
    return max(_rel_diff(a[c], b[c]) for c in columns)


@pytest.mark.integration
def test_heating_off_loads_no_thermal_fmu_and_equals_neutral_coupled_heating(runner):
    """0.5 s of the default scene (deploying, 3 rpm free hub), 2 elements: heating off vs coupled-neutral.

    Off: only the structural FMU is loaded (run.json lists no thermal FMU, no connections, no coupling
    scheme) and it receives effects.heating = "off" (Q_T not assembled).  Coupled with NEUTRAL_HEATING: the
    thermal FMU stays at T0 = 290 K = T_ref, T1 = T2 = 0 (checked exactly), so Q_T = 0 and the structure sees
    no thermal load.  Expected: every structural output column equal to NEWTON_RTOL relative (measured 0.0).
    """
    off, info_off = runner(["effects.heating=off"])
    neutral, info_on = runner(NEUTRAL_HEATING)
    assert list(info_off["fmus"]) == ["structural"]
    assert info_off["connections"] == {"structural->thermal": [], "thermal->structural": []}
    assert info_off["coupling"]["scheme"] is None
    assert "thermal" not in info_off["wall_time"]["do_step"]
    assert info_off["fmus"]["structural"]["start_values"]["effects.heating"] == "off"
    assert sorted(info_on["fmus"]) == ["structural", "thermal"]

    for k in (1, 2, 3):
        assert np.all(np.asarray(neutral[f"T0[{k}]"]) == 290.0)
        assert np.all(np.asarray(neutral[f"T1[{k}]"]) == 0.0)
    assert _max_column_diff(neutral, off, STRUCTURAL_COLUMNS) <= NEWTON_RTOL


@pytest.mark.integration
def test_zero_flux_alone_is_not_neutral(runner):
    """Control for the test above: S0 = 0 but the default emissivity 0.13 is NOT a neutral heating.

    The tube radiates to 0 K space: uniform T cools at dT0/dt = -sigma eps T0^4/(rho c h) (Eq. 37 with
    R_T = 0; about -0.064 K/s at 290 K), so T0 < T_ref and Q_T != 0.  Expected: T0 at the tip below 290 K
    and a structural difference above the NEWTON_RTOL tolerance, i.e. the comparison detects a thermal
    load of a few hundredths of a kelvin.  (The brief's neutral set, flux 0 and T = 290 K, omits this.)
    """
    off, _ = runner(["effects.heating=off"])
    cooled, _ = runner(["effects.heating=coupled", "heating.solar_flux=0"])
    assert np.asarray(cooled["T0[3]"])[-1] < 290.0
    assert _max_column_diff(cooled, off, STRUCTURAL_COLUMNS) > 10 * NEWTON_RTOL


@pytest.mark.integration
def test_deployment_off_equals_zero_speed_scene(runner):
    """0.5 s, heating off, 2 elements: effects.deployment = false vs deployment with deployment.speed = 0.

    Both hold L = boom.initial_length = 0.1 m (no moving-mesh terms, see the kernel tests for why that is
    exact).  Expected: boom_length = 0.1 m and boom_length_rate = 0 throughout, and every structural column
    equal to NEWTON_RTOL relative (measured 0.0).
    """
    off, _ = runner(["effects.heating=off", "effects.deployment=false"])
    still, _ = runner(["effects.heating=off", "effects.deployment=true", "deployment.speed=0"])
    assert np.all(np.asarray(off["boom_length"]) == 0.1)
    assert np.all(np.asarray(still["boom_length_rate"]) == 0.0)
    assert _max_column_diff(still, off, STRUCTURAL_COLUMNS) <= NEWTON_RTOL
