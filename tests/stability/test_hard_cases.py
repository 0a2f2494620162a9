"""Hard scenes that must stay numerically stable: the whole coupled system run through the FMUs.

Every test runs one hard scene with `orchestrator.master.run` and asserts (i) every recorded column is
finite, (ii) no `SimulationError` (the run raises it otherwise), (iii) the constraint residual stays at the
solver tolerance (< CONSTRAINT_TOL), (iv) the Newton work per communication step is bounded (below), and
(v) the physical behaviour expected for that scene, with its source in the docstring.

Newton bound.  The structural FMU's ``newton_iterations`` output is the *sum* over the sub-steps of one
communication step, including attempts rejected and retried with a halved step (generalized_alpha.advance).
A completed run therefore proves that every accepted sub-step converged within solver.max_newton_iterations
(otherwise the integrator raises); what is asserted on the outputs (``structural_steps`` and ``rejected_steps``
count the accepted and rejected sub-steps of a communication step): no step attempt needed more than
max_newton_iterations, the mean per attempt stays below NEWTON_MEAN_MAX, and attempts whose Newton iteration
failed (``newton_failures``; retried with a halved step) are at most NEWTON_FAILURE_MAX of all attempts.
Attempts rejected for a local error above the adaptive default solver.step_tolerance are the step-size
controller at work, not a failure of the scheme; their fraction is printed (-s), not bounded: the controller
grows a step by up to 2x on one step's estimate, and where an under-resolved mode makes that estimate
alternate (0.15-0.7 x tolerance from step to step, seen at H = 0.4 s) some growths are rejected.  Taking the
smallest of the last three estimates instead cut those rejections from ~400 to 30 in the 10x-steps run but
cost 11 % more accepted steps and 12 % more Newton iterations on Fig. 7(b), so the optimistic controller stays
(measured 2026-12-15: 0-5.7 % of the attempts here).

Cost (CI budget <= 4 min CPU for this file): element counts, steps and spans are chosen per test and stated
in each docstring; measured wall times on the shared 2-core machine are in the docstrings too.
Already covered elsewhere and not repeated: the 0.1 m hard start without heat (tests/test_boom_dynamics.py),
the retraction energy growth of the reference moving-beam model (tests/test_reference_moving_beam.py).
"""
from __future__ import annotations

import importlib.util
import math
import warnings
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("fmpy")
pytest.importorskip("pythonfmu")

from orchestrator.master import run                 # noqa: E402
from orchestrator.scene import load_scene           # noqa: E402
from orchestrator.signals import growth_rate        # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
SCENES = ROOT / "scenes"
CONSTRAINT_TOL = 1e-8     # m; the constraints are solved to Newton tolerance, measured <= 7e-13 m here
MAX_NEWTON = 15           # solver.max_newton_iterations default (orchestrator/scene.py)
NEWTON_MEAN_MAX = 6.0     # mean Newton iterations per step; quadratic convergence needs 2-4 (measured 2-5)
NEWTON_FAILURE_MAX = 0.05  # Newton failures / attempted sub-steps: a few at most (measured 0 % in the
                           # adaptive runs here, 2026-12-15); more means Newton is struggling (the fixed 0.1 s
                           # steps of the strict xfail: 9.1 %)

# Table-1 tube and radiation data (orchestrator/scene.py defaults) for the closed forms below.
SIGMA_SB = 5.670374419e-8          # W/(m2 K4)
RHO, C_HEAT, H_WALL, R_TUBE = 8026.0, 502.0, 2.03e-4, 9.53e-3
ALPHA_S, EPS = 0.5, 0.13
E_MOD, M_TIP = 152.18e9, 1.5
RHO_A = RHO * 2.0 * math.pi * R_TUBE * H_WALL          # kg/m
EI = E_MOD * math.pi * R_TUBE**3 * H_WALL              # N m2 (thin wall)


# the measured values below are of scenes/default.toml at its former mesh and tolerance (10 elements, 1e-6 m);
# the scene now runs 15 elements at 1e-7 m (docs/reference/README.md), which would move nodes and costs
FORMER_DEFAULT = ("boom.elements=10", "solver.step_tolerance=1e-6")


def _run(scene, overrides, expect_warning=False):
    """Run a scene file with overrides in memory; returns the Results (raises SimulationError on failure)."""
    with warnings.catch_warnings():
        if not expect_warning:
            warnings.simplefilter("error", RuntimeWarning)
        return run(load_scene(str(SCENES / scene), overrides=list(overrides)), None)


def _col(res, name):
    return np.asarray(res[name], dtype=float)


def _check_numerics(res, failure_max=NEWTON_FAILURE_MAX):
    """Common checks (i)-(iv) of the module docstring; returns the fraction of step attempts whose Newton
    iteration failed (and prints it with the fraction rejected for their local error)."""
    assert res.info["status"] == "completed"
    for name in res.keys():
        assert np.all(np.isfinite(_col(res, name))), name
    assert np.max(_col(res, "constraint_residual")) < CONSTRAINT_TOL
    newton = _col(res, "newton_iterations")[1:]
    rejected = _col(res, "rejected_steps")[1:]
    attempts = _col(res, "structural_steps")[1:] + rejected
    assert np.all(attempts >= 1)
    assert np.sum(newton) / np.sum(attempts) < NEWTON_MEAN_MAX
    assert np.all(newton <= MAX_NEWTON * attempts)
    failed = _col(res, "newton_failures")[1:]
    fraction = float(np.sum(failed) / np.sum(attempts))
    print(f"step attempts {int(np.sum(attempts))}: Newton failures {fraction:.4f}, local-error rejections "
          f"{float(np.sum(rejected - failed) / np.sum(attempts)):.4f}")
    assert fraction <= failure_max
    return fraction


def radiative_cooling(T_init, t):
    """Uniform shadowed tube wall: rho c h dT/dt = -sigma eps T^4 (Eq. 37 with R_T = 0 and no gradient; the
    discrete energy balance of fmus/thermal/tube_heat.py: P_rad = sigma eps T0^4 / h per unit volume), so
    T(t) = (T_init^-3 + 3 sigma eps t / (rho c h))^(-1/3)."""
    return (T_init**-3 + 3.0 * SIGMA_SB * EPS * t / (RHO * C_HEAT * H_WALL)) ** (-1.0 / 3.0)


def tip_mass_omega(L):
    """First bending frequency [rad/s] of the clamped tube with tip mass, Rayleigh: k = 3 EI/L^3 and
    m_eff = m_tip + (33/140) rho A L (static tip-load shape)."""
    return math.sqrt(3.0 * EI / L**3 / (M_TIP + 33.0 / 140.0 * RHO_A * L))


# ----------------------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def heated_hard_start():
    """scenes/default.toml (Fig. 7b: free hub at 3 rpm, beta = 80 deg, coupled heating, 10 elements from
    0.1 m = 1 cm elements), 0-45 s (deployment ends at 39 s), the scene's steps h <= H = 0.04 s (adaptive,
    midpoint hold).  ~6 s wall."""
    return _run("default.toml", [*FORMER_DEFAULT, "run.end_time=45"])


def test_heated_hard_start_from_0p1m_with_10_elements(heated_hard_start):
    """The 0.1 m start with 10 elements *with* coupled heating (the unheated one is in test_boom_dynamics).
    Expected: checks (i)-(iv); boom_length = the Fig. 5 trapezoid (0.1 m/s2 for 2 s, 0.2 m/s, -0.1 m/s2 from
    37 s) so L(39 s) = 0.1 + 0.2 + 7.0 + 0.2 = 7.5 m exactly (rtol 1e-12: the programme is evaluated in closed
    form); and the free hub's spin decreases as the boom's inertia grows, to 0.80 x 3 rpm by rigid-body
    angular momentum (test_boom_dynamics.rigid_spin_reference gives 0.80313 at 3 rpm): the mean over
    39-45 s within 3 % of that (the in-plane vibration modulates the spin by +-~3 % here, measured)."""
    res = heated_hard_start
    _check_numerics(res)
    t, L = _col(res, "time"), _col(res, "boom_length")
    expected = np.where(t < 2, 0.1 + 0.05 * t**2,
                        np.where(t < 37, 0.3 + 0.2 * (t - 2),
                                 np.where(t < 39, 7.3 + 0.2 * (t - 37) - 0.05 * (t - 37) ** 2, 7.5)))
    np.testing.assert_allclose(L, expected, rtol=1e-12, atol=1e-12)
    spin = _col(res, "hub_spin_rate_rpm")
    assert np.mean(spin[t >= 39]) == pytest.approx(0.80313 * 3.0, rel=0.03)


def _ten_times_steps(step, overrides):
    return _run("default.toml", [*FORMER_DEFAULT, "run.end_time=45", f"solver.time_step={step}",
                                 f"run.communication_step={step}"]
                + overrides)


def test_ten_times_larger_steps(heated_hard_start):
    """scenes/default.toml (heated hard start, 3 rpm, beta = 80 deg, midpoint hold) with solver.time_step =
    run.communication_step = 0.4 s (10x the scene's 0.04 s), 0-45 s (113 communication steps); the
    structural steps adapt below 0.4 s to the default solver.step_tolerance (1e-6 m).  Expected: checks
    (i)-(iv), and the tip z history agrees with the default-step run (fixture) to 20 % of its peak: the
    structural steps are error-controlled in both runs, so what differs is the exchange of the temperatures
    over the longer communication step, second order in H with the midpoint hold (docs/accuracy.md,
    tests/test_master.py), and the step cap.  ~10 s wall (before the adaptive steps: fixed 0.1 s steps
    failed, see the next test)."""
    res = _ten_times_steps(0.4, [])
    _check_numerics(res)
    fine = heated_hard_start
    t = _col(res, "time")
    z_fine = np.interp(t, _col(fine, "time"), _col(fine, "tip_deflection_z"))
    peak = np.max(np.abs(z_fine))
    assert np.max(np.abs(_col(res, "tip_deflection_z") - z_fine)) < 0.2 * peak


@pytest.mark.xfail(strict=True, reason="measured (2026-12-15, history predictor): with fixed structural steps "
                   "(solver.step_tolerance = 0) of solver.time_step = run.communication_step = 0.1 s the run "
                   "completes, but 9.1 % of the step attempts are Newton failures halved between 1.3 and ~3 s "
                   "(check: <= 5 %), and tip z is 149 % of its peak away from the adaptive run (check: 20 %): at "
                   "omega h = 41 fixed steps damp the start transient instead of resolving it.  (With the "
                   "former 'auto' predictor Newton diverged down to h_min at t = 16.8 s.)  Adaptive steps "
                   "(the default, previous test) pass.")
def test_ten_times_larger_fixed_steps(heated_hard_start):
    """The run that failed before the adaptive steps: h = H = 0.1 s (10x the former defaults), fixed structural
    steps (solver.step_tolerance = 0) and the constant hold: the plain scheme at omega h = 41 for the 0.1 m
    stub's first mode.  Same expectations as above.  Currently FAILS."""
    res = _ten_times_steps(0.1, ["solver.step_tolerance=0", "run.input_hold=constant"])
    _check_numerics(res)
    t = _col(res, "time")
    z_fine = np.interp(t, _col(heated_hard_start, "time"), _col(heated_hard_start, "tip_deflection_z"))
    assert np.max(np.abs(_col(res, "tip_deflection_z") - z_fine)) < 0.2 * np.max(np.abs(z_fine))


def test_retraction_7p5_to_0p5_gains_vibration_energy():
    """Retraction 7.5 m -> 0.5 m (scenes/deploy_noheat_0rpm.toml with deployment.speed = -0.2 m/s, ramps of
    0.1 m/s2, clamped hub, no heat, 1 mm initial tip deflection, 10 elements down to 5 cm, h = H = 0.01 s),
    0-37 s (the motion stops at 37 s).  ~8 s wall.
    Expected: checks (i)-(iv); a retracting beam gains vibration energy (axially moving beams, e.g.
    Tabarrok et al.; tests/test_reference_moving_beam.py).  Size of the gain: the tip-mass mode is slowly
    varying (L_dot/(L omega) <= 0.045 over the cruise, 0.011 at 0.5 m), so its action E/omega is an adiabatic
    invariant and E(37 s)/E(0) ~ omega(0.5 m)/omega(7.5 m) = 61.1 (tip_mass_omega).  Vibration energy
    E = kinetic_energy - (1/2)(m_tip + rho A L) L_dot^2 (the rigid axial sliding) + strain_energy.
    Tolerance 15 %: the adiabatic estimate ignores the boom's distributed mass leaving through the root
    (<= 3 % of m_eff), the generalized-alpha damping at omega h = 0.37 near the end and the ramps.
    Measured ratio 59.6 (2.5 % below).  Also max |tip z| shrinks (a ~ sqrt(E/k) ~ L^(3/4))."""
    res = _run("deploy_noheat_0rpm.toml", ["run.end_time=37", "boom.initial_length=7.5",
                                           "deployment.speed=-0.2", "deployment.final_length=0.5",
                                           "effects.hub=clamped"])
    _check_numerics(res)
    L, Ld = _col(res, "boom_length"), _col(res, "boom_length_rate")
    assert L[-1] == pytest.approx(0.5, rel=1e-12)
    ev = _col(res, "kinetic_energy") - 0.5 * (M_TIP + RHO_A * L) * Ld**2 + _col(res, "strain_energy")
    ratio = ev[-1] / ev[0]
    assert ratio == pytest.approx(tip_mass_omega(0.5) / tip_mass_omega(7.5), rel=0.15)
    z, t = np.abs(_col(res, "tip_deflection_z")), _col(res, "time")
    assert np.max(z[t > 35]) < 0.5 * np.max(z[t < 10])


def _rigid_spin_reference():
    """tests/test_boom_dynamics.rigid_spin_reference (independent rigid-body ODE), loaded by path."""
    spec = importlib.util.spec_from_file_location("_boom_dynamics_ref", ROOT / "tests" / "test_boom_dynamics.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.rigid_spin_reference


def test_fast_spin_30rpm_with_deployment():
    """Free hub spinning at 30 rpm (10x section 4) while the boom deploys 0.1 -> 7.5 m (Fig. 5 programme),
    no heat, 10 elements, h = H = 0.01 s, 0-50 s.  ~22 s wall.
    Expected: checks (i)-(iv), Newton failures (printed by -s) at most NEWTON_FAILURE_MAX; and the
    spin rate falls by angular-momentum conservation to the rigid-body value of
    test_boom_dynamics.rigid_spin_reference at 30 rpm (its docstring; the reference scales with Omega_0
    apart from the centrifugal stretch, 7e-5): mean over 40-50 s within 1 % (in-plane vibration modulation)."""
    from fmus.structural.assembly import BoomStructure, StructuralConfig
    res = _run("deploy_noheat_0rpm.toml", ["run.end_time=50", "hub.spin_rate_rpm=30"])
    over = _check_numerics(res)
    print(f"30 rpm: fraction of step attempts with a Newton failure: {over:.4f}")
    omega0 = 30.0 * 2.0 * math.pi / 60.0
    model = BoomStructure(StructuralConfig(hub="free", spin_rate=omega0, thermal_loads=False))
    omega_ref, _ = _rigid_spin_reference()(model, 50.0)
    t, spin = _col(res, "time"), _col(res, "hub_spin_rate_rpm")
    print(f"30 rpm: reference {omega_ref * 60 / (2 * math.pi):.5f} rpm, measured mean "
          f"{np.mean(spin[t >= 40]):.5f} rpm")
    assert np.mean(spin[t >= 40]) == pytest.approx(omega_ref * 60.0 / (2.0 * math.pi), rel=0.01)


FLUTTER_RATE = 1.007e-3   # 1/s, one-mode prediction at beta = +80 deg (fmus/thermal/tube_heat.py docstring)


def test_thermal_flutter_1000s_grows_at_the_physical_rate():
    """scenes/heated_cantilever.toml (Fig. 4: clamped 7.5 m tube, 1.5 kg tip mass, beta = +80 deg, sudden
    heating from 290 K), 0-1000 s, 6 elements, h = H = 0.05 s (20000 steps, ~30 s wall).
    Expected: checks (i)-(iv); growth rate (orchestrator.sweep.growth_rate on tip z) within 10 % of the
    one-mode prediction +1.007e-3 1/s (measured over 100 s: 1.021e-3 at h = 0.05, 1.017e-3 at 0.02);
    no blow-up from the scheme: the per-period oscillation amplitude A_k = (max - min)/2 of tip z over
    period k stays below A_1 exp(1.1 sigma_pred (t_k - t_1)) x 1.05 (the physical envelope with the 10 %
    rate tolerance, 5 % for the drift of the mean within the first period)."""
    res = _run("heated_cantilever.toml", ["run.end_time=1000", "boom.elements=6",
                                          "solver.time_step=0.05", "run.communication_step=0.05"])
    _check_numerics(res)
    t, z = _col(res, "time"), _col(res, "tip_deflection_z")
    fit = growth_rate(t, z)
    print(f"flutter 1000 s: rate {fit.rate:.4e} 1/s, period {fit.period:.3f} s, peaks {fit.peaks}")
    assert fit.rate == pytest.approx(FLUTTER_RATE, rel=0.10)
    k = np.floor(t / fit.period).astype(int)
    full = np.arange(k.max())                        # complete periods only
    amp = np.array([0.5 * np.ptp(z[k == j]) for j in full])
    tk = (full + 0.5) * fit.period
    bound = amp[0] * np.exp(1.1 * FLUTTER_RATE * (tk - tk[0])) * 1.05
    print(f"flutter: A_1 = {amp[0]:.4e} m, A_last = {amp[-1]:.4e} m, max A/bound = {np.max(amp / bound):.3f}")
    assert np.all(amp <= bound)


def test_thermal_shock_10x_flux_sun_switched_on_mid_deployment():
    """scenes/default.toml (heated hard start, 3 rpm, beta = 80 deg, 10 elements) with solar_flux = 13500
    W/m2 (10x Table 1) and sun_on_time = 20 s (mid-deployment), 0-24 s, the scene's h <= H = 0.04 s.
    Expected: checks (i)-(iv); before 20 s no solar load: T1 = 0 exactly and the tip T0 (a material point
    deployed at t = 0, far (>> the 1 cm conduction length sqrt(k t/(rho c))) from the root) follows
    radiative_cooling (closed form): cooling within 3 % of the closed-form drop
    (measured at 20 s: 1.2778 K vs 1.2638 K, 1.1 % faster; the fixed boom of the shadowed test matches to
    1e-3 K).  The difference is the mesh, explained 2026-12-15: while deploying, material passes the nodes at
    (1 - xi) L_dot coming from the root, newer and warmer, and the coarse-mesh Galerkin advection (K_c with the
    consistent C_T of Eq. 38) undershoots at the tip: 1.1 / 1.5 / 0.4 % too much cooling at n = 10 / 20 / 40,
    while a lumped C_T (scratch run) errs the other way by numerical diffusion, -2.2 / -0.74 / -0.15 %; both
    vanish under refinement.  After the switch-on the tip T0 rises by the uniform-wall ODE
    rho c h dT/dt = alpha_s S/pi - sigma eps T^4 with S = S0 cos(80 deg) (Eq. 33 for the straight boom),
    integrated over 20-24 s: rise within 10 % (the deflection tilts r_z: S = S0 (cos b + sin b w'), and
    the thermal bending towards -z reaches |w'| ~ 1.5 |z|/L ~ 8e-3 at the tip, i.e. up to -4.5 % of the
    load; measured rise 1.50 K vs 1.57 K); and T1 at the tip > 0 (the sunlit +z side is hotter)."""
    from scipy.integrate import solve_ivp
    res = _run("default.toml", [*FORMER_DEFAULT, "run.end_time=24", "heating.solar_flux=13500",
                                "heating.sun_on_time=20"])
    _check_numerics(res)
    t, T0, T1 = _col(res, "time"), _col(res, "T0[11]"), _col(res, "T1[11]")
    before = t <= 20.0
    assert np.all(T1[before] == 0.0)
    drop, drop_cf = 290.0 - T0[before], 290.0 - radiative_cooling(290.0, t[before])
    print(f"shock: pre-sun cooling at 20 s {drop[-1]:.4f} K vs closed form {drop_cf[-1]:.4f} K")
    assert np.all(np.abs(drop - drop_cf) <= 0.03 * drop_cf[-1])
    S = 13500.0 * math.cos(math.radians(80.0))
    i20 = int(np.argmin(np.abs(t - 20.0)))
    sol = solve_ivp(lambda _, y: (ALPHA_S * S / math.pi - SIGMA_SB * EPS * y**4) / (RHO * C_HEAT * H_WALL),
                    (20.0, 24.0), [T0[i20]], rtol=1e-10, atol=1e-10)
    rise_expected, rise = sol.y[0, -1] - T0[i20], T0[-1] - T0[i20]
    print(f"shock: tip T0 rise {rise:.4f} K, straight-boom ODE {rise_expected:.4f} K")
    assert rise == pytest.approx(rise_expected, rel=0.10)
    assert T1[-1] > 0.0


def test_abrupt_start_and_stop_of_deployment():
    """scenes/deploy_noheat_0rpm.toml (free hub, 0 rpm, no heat, 10 elements from 0.1 m) with
    deployment.acceleration = 0: the speed jumps 0 -> 0.2 m/s at t = 0 and 0.2 -> 0 at 37 s
    (L = 0.1 + 0.2 t reaches 7.5 m at 37 s), 0-45 s, h = H = 0.01 s.  ~9 s wall.
    Expected: checks (i)-(iv); boom_length = min(0.1 + 0.2 t, 7.5) to 1e-12 and boom_length_rate 0.2 then
    exactly 0 after 37 s; after the stop no energy enters the system (free hub, no heat, no external load:
    the length programme does work only while it moves), so kinetic + strain energy may only decrease by
    the algorithmic damping of generalized-alpha (rho_inf = 0.8): max over t > 37.1 s of E(t)/E(37.1 s) - 1
    < 1e-3 (generalized-alpha is not exactly energy conserving; its energy oscillation is O(h^2) of E)."""
    res = _run("deploy_noheat_0rpm.toml", ["run.end_time=45", "deployment.acceleration=0"])
    _check_numerics(res)
    t, L, Ld = _col(res, "time"), _col(res, "boom_length"), _col(res, "boom_length_rate")
    np.testing.assert_allclose(L, np.minimum(0.1 + 0.2 * t, 7.5), rtol=1e-12, atol=1e-12)
    assert np.all(Ld[t >= 37.0 + 1e-9] == 0.0) and np.all(Ld[(t > 0) & (t < 37.0 - 1e-9)] == 0.2)
    E = _col(res, "kinetic_energy") + _col(res, "strain_energy")
    after = t >= 37.1
    growth = np.max(E[after] / E[after][0]) - 1.0
    print(f"abrupt stop: E(37.1) = {E[after][0]:.4e} J, max relative rise after {growth:.2e}, "
          f"E(45)/E(37.1) = {E[-1] / E[after][0]:.6f}")
    assert growth < 1e-3


def test_boom_turned_away_from_the_sun_is_shadowed():
    """scenes/heated_cantilever.toml (clamped 7.5 m tube, coupled heating) with heating.incidence_deg = 180:
    S0_vec = S0 (0, 0, +1), so S = -S0 r_z.z/|r_z| < 0 at every node of the (nearly straight) boom, clamped
    to 0 (tube_heat module docstring: a section turned away is not cooled by the sun).  1 mm initial tip
    deflection, 6 elements, 0-20 s, the scene's h <= H = 0.04 s.  ~2 s wall.
    Expected: checks (i)-(iv); shadowed_nodes = 7 (all n + 1 nodes) after the first step; T1 = 0 everywhere
    (no load); the tip T0 follows radiative_cooling (closed form) to 0.02 K (6 elements of 1.25 m: the root
    node's fixed 290 K reaches the tip node only through the consistent capacity/conduction coupling of
    one element); no thermal bending: |tip z| <= its initial 1 mm (free vibration only)."""
    res = _run("heated_cantilever.toml", ["run.end_time=20", "boom.elements=6", "heating.incidence_deg=180",
                                          "boom.initial_tip_deflection=0.001"])
    _check_numerics(res)
    t = _col(res, "time")
    assert np.all(_col(res, "shadowed_nodes")[1:] == 7)
    for k in range(1, 8):
        assert np.all(_col(res, f"T1[{k}]") == 0.0)
    dT = _col(res, "T0[7]") - radiative_cooling(290.0, t)
    print(f"shadowed: max |T0_tip - closed form| = {np.max(np.abs(dT)):.4f} K")
    assert np.max(np.abs(dT)) < 0.02
    assert np.max(np.abs(_col(res, "tip_deflection_z"))) <= 0.001 * (1 + 1e-9)


def test_nonconverging_iterative_coupling_is_reported():
    """scenes/heated_cantilever.toml, 6 elements, 0-2 s in steps of 0.01 s, run.coupling = "iterative" with
    coupling_max_iterations = 1 and coupling_tolerance = 1e-14 K (below what one pass can reach: the
    temperatures still change by ~1e-8 K between passes).  ~1 s wall.
    Expected (orchestrator/master.py docstring): the run completes, run.json reports nonconverged_steps =
    every one of the 200 steps, warnings names run.coupling_max_iterations, a RuntimeWarning is issued, and
    the recorded coupling_residual (the last iterate change) is >= the tolerance at those steps."""
    with pytest.warns(RuntimeWarning, match="coupling_max_iterations"):
        res = _run("heated_cantilever.toml", ["run.end_time=2", "boom.elements=6", "run.coupling=iterative",
                                              "run.coupling_max_iterations=1", "run.coupling_tolerance=1e-14",
                                              "run.communication_step=0.01"],
                   expect_warning=True)
    _check_numerics(res)
    c = res.info["coupling"]
    assert c["nonconverged_steps"] == res.info["steps"]["planned"] == 200
    assert any("coupling_max_iterations" in w for w in res.info["warnings"])
    assert np.all(_col(res, "coupling_residual")[1:] >= 1e-14)
