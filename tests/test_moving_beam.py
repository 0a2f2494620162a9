"""Section-3 moving beam (paper Figs. 2-3): the ANCF boom against the assumed-modes reference.

Problem (paper section 3).  Aluminium beam, E = 68.335 GPa, rho = 2738.6 kg/m3, A = 1.4661e-3 m2,
I = 1.1073e-8 m4 (the rectangle height = sqrt(12 I / A) = 9.5201 mm, width = A / height = 0.15400 m, so the
ANCF section has exactly the paper's A and I), no tip mass, clamped root, 5 mm static tip deflection at
t = 0 with the deflected shape at rest in space ("spatial_rest"), extruded at 0.1 m/s from 1.8 m for 10 s.
Reference: ``tests/reference_models/moving_beam_modes.simulate`` (Galerkin, 6 clamped-free eigenfunctions in
x / L(t), fourth-order Magnus; converged to 1.3e-4 of the amplitude against 10 modes, measured).  Error
measure: max_t |z_ANCF(t) - z_ref(t)| / max_t |z_ref(t)| on a 0.01 s grid over the 10 s.

Convergence of that error in the element count (``python benchmarks/bench_structure.py moving-beam``; at the
test's dt = 6.25e-4 s, whose time error is 0.3 %):

    case                         n = 10    n = 20    n = 40
    deploy  1.8 -> 2.8 m           20.4 %     8.3 %     2.1 %
    retract 2.8 -> 1.8 m           16.3 %     6.7 %     1.6 %
    rotating hub 2 rad/s, R 1.5    21.5 %     8.5 %     2.0 %

Why 10 elements cannot reach 3 %.  The 24-coordinate element bends through its linearly interpolated
r_y, r_z (piecewise-constant curvature), so its frequencies converge as O(1/n^2) and lie above the exact
ones (tests/test_beam_frequencies.py: mode 1 +1.9e-3, mode 2 +1.4e-2, mode 3 +3.3e-2 at n = 10).  The
static tip-load shape of the initial condition carries 2.5 % of its tip deflection in mode 2 and 0.3 % in
mode 3 (phi_k(L)^2 / beta_k^4 against 1/3), and over the 10 s mode 2 runs ~100 cycles: a few 1e-3 of
frequency error puts it fully out of phase (up to 2 x 2.5 % of the amplitude), and mode 1's own phase error
at n = 10 is ~0.2 % x 14 cycles x 2 pi = 17 %.  The issue's "10 elements within 3 %" therefore does not
hold for the paper's strain; 40 elements do, and that is tested.

The remedy: ``bending_strain="centreline"`` (fmus/structural/ancf_beam.py) takes the bending terms of eps_xx
from the cubic centreline and integrates the transverse shear at the nodes, so the element bends like the
Euler-Bernoulli Hermite cubic (frequencies at 4th order, mode 1 within 1e-8 of the Rayleigh beam at n = 10;
tests/test_beam_frequencies.py).  Measured, same cases and reference:

    bending_strain = "centreline"     n = 10, dt = 1.25e-3   6.25e-4   3.125e-4      n = 20, dt = 6.25e-4
    deploy                                  1.45 %            0.73 %    0.23 %             0.91 %
    retract                                 1.00 %            0.62 %    0.17 %             0.61 %
    rotating                                1.43 %            0.84 %    0.23 %             0.91 %

What remains at n = 10 is time error (it falls with dt, and n = 20 is no better); 10 elements at the test's
dt = 6.25e-4 are tested against the 3 %.

Time step.  The generalized-alpha period error is 0.088 (omega h)^2 per cycle for rho_inf = 0.8 (scalar
amplification matrix; 1/12 for the trapezoidal rule), which again matters most for mode 2.  At n = 40,
splitting the error with a Richardson extrapolation dt -> 0 of the dt = 1.25e-3 and 6.25e-4 runs:

    n = 40                       spatial (dt -> 0)   time error at dt = 1.25e-3   6.25e-4
    deploy                           2.37 %                 1.33 %               0.33 %
    retract                          1.77 %                 1.21 %               0.30 %
    rotating                         2.23 %                 1.43 %               0.36 %

The two have opposite signs (the elements shorten the periods, the integrator lengthens them), so the total
can be smaller than either: 1.37 / 1.39 / 1.32 % at dt = 1.25e-3 (but 3.1 % for deploy at 2.5e-3).  A pass
should not rest on that cancellation, so the tests use dt = 6.25e-4, where spatial + time error added stay
below 3 % (2.70 % worst; at dt = 8e-4 the time error is ~0.8 % and the deploy sum would exceed 3 %).
Measured total at 6.25e-4: 2.11 %, 1.64 %, 2.00 %.  Cost: 16 000 steps at n = 40 per case, 13.5 s for
deploy on the 2-core machine (2026-12-15; 30-45 s before the speed-up rounds), against 10.9 s for the
centreline strain's 10 elements in the same session.

Root joint.  ``root_joint="paper"`` (Eq. 30 alone) leaves the root section free to shear; the fixed-length
period then moves away from the Euler-Bernoulli clamp as the mesh is refined (last test), which is why the
default is ``"clamped-section"``.
"""
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import brentq, least_squares

from fmus.structural.assembly import BoomStructure, StructuralConfig, StructuralInputs
from tests.reference_models.moving_beam_modes import paper_section3_case, simulate

PAPER_AREA, PAPER_INERTIA = 1.4661e-3, 1.1073e-8            # section 3 [m2], [m4]
HEIGHT = float(np.sqrt(12.0 * PAPER_INERTIA / PAPER_AREA))   # 9.5201e-3 m, bending in z
WIDTH = PAPER_AREA / HEIGHT                                  # 0.15400 m
E_ALU, RHO_ALU = 68.335e9, 2738.6
MOVING_ELEMENTS = 40        # the element count that reaches 3 % (module docstring table)
MOVING_TIME_STEP = 6.25e-4  # time error 0.3 % at n = 40: space + time < 3 % without cancellation
OUTPUT_STEP = 0.01          # comparison grid [s]
DURATION = 10.0             # paper section 3 [s]
HISTORY_TOLERANCE = 0.03    # the 3 % of the reference amplitude
REFERENCE_MODES = 6
PERIOD_TIME_STEP = 1e-3     # generalized-alpha period error 0.088 (omega h)^2 = 2e-5 at omega = 14.9 rad/s
PERIOD_WINDOW = 1.3         # ~3 periods of the 1.8 m beam [s]

# (BoomStructure overrides, reference-model overrides) of the three 10 s cases
MOVING_CASES = {
    "deploy": (dict(initial_length=1.8, speed=0.1, final_length=3.0, hub="clamped"), dict()),
    "retract": (dict(initial_length=2.8, speed=-0.1, final_length=1.6, hub="clamped"),
                dict(length0=2.8, speed=-0.1)),
    "rotating": (dict(initial_length=1.8, speed=0.1, final_length=3.0, hub="spin-driven", spin_rate=2.0,
                      hub_radius=1.5), dict(omega=2.0, hub_radius=1.5)),
}


def section3_config(elements, time_step, **overrides):
    """StructuralConfig of the section-3 beam (no heat, no tip mass, constant speed from t = 0)."""
    values = dict(elements=elements, initial_length=1.8, tip_mass=0.0, initial_tip_deflection=5e-3,
                  section="rectangle", width=WIDTH, height=HEIGHT, youngs_modulus=E_ALU, density=RHO_ALU,
                  deployment=False, acceleration=0.0, hub="clamped", thermal_loads=False, time_step=time_step,
                  step_tolerance=0.0)       # fixed steps: the tests study the error in time_step
    values.update(overrides)
    if "speed" in overrides:
        values["deployment"] = True
    return StructuralConfig(**values)


def tip_history(config, times):
    """Tip z-deflection in the hub frame [m] at the given times (advancing from t = 0)."""
    model = BoomStructure(config)
    state = model.initial_state()
    n = config.elements
    inputs = StructuralInputs(T0=np.full(n + 1, 290.0), T1=np.zeros(n + 1), T2=np.zeros(n + 1))
    z = [model.outputs(state)["tip_deflection_z"]]
    for t in times[1:]:
        state = model.advance(state, t, inputs)
        z.append(model.outputs(state)["tip_deflection_z"])
    return np.array(z)


def reference_error(times, z, ref_kw):
    """max |z - z_ref| / max |z_ref| against the assumed-modes solution (out-of-plane) of paper_section3_case."""
    ref = simulate(paper_section3_case(**ref_kw), times, n_modes=REFERENCE_MODES, in_plane=False)["tip_z"]
    return np.max(np.abs(z - ref)) / np.max(np.abs(ref))


@pytest.mark.parametrize("elements, strain", [(MOVING_ELEMENTS, "continuum"), (10, "centreline")])
@pytest.mark.parametrize("name", list(MOVING_CASES))
def test_tip_history_matches_the_assumed_modes_reference(name, elements, strain):
    """Section-3 beam over 10 s, dt = 6.25e-4 s: deploying 1.8 -> 2.8 m at 0.1 m/s, retracting 2.8 -> 1.8 m at
    -0.1 m/s, and deploying on a hub spun at 2 rad/s with the root at R = 1.5 m (hub="spin-driven"; reference
    with omega = 2, hub_radius = 1.5, out-of-plane deflection).  Expected: the assumed-modes solution
    (independent Galerkin model, module docstring).  Assert max |dz| / max |z_ref| <= 3 % (the issue's
    tolerance).  Paper strain at 40 elements: measured 2.11 %, 1.64 %, 2.00 % (at 10 elements 20.4 %, 16.3 %,
    21.5 %, at 20 elements 8.3 %, 6.7 %, 8.5 %: module docstring, why, and the split into spatial and time
    error).  bending_strain="centreline" at the issue's 10 elements (Euler-Bernoulli, to which it converges at
    4th order): measured 0.73 %, 0.62 %, 0.84 %, mostly time error (0.23 %, 0.17 % at dt = 3.125e-4)."""
    model_kw, ref_kw = MOVING_CASES[name]
    times = np.arange(0.0, DURATION + 1e-9, OUTPUT_STEP)
    z = tip_history(section3_config(elements, MOVING_TIME_STEP, bending_strain=strain, **model_kw), times)
    assert z[0] == pytest.approx(5e-3, rel=1e-9)          # static pre-solve hits the requested deflection
    error = reference_error(times, z, ref_kw)
    assert error <= HISTORY_TOLERANCE, f"{name}: tip history error {error:.2%}"


def _euler_bernoulli_period(length):
    """First period [s] of the clamped-free Euler-Bernoulli beam: omega = (beta L)^2 sqrt(EI / (rho A L^4)),
    beta L the first root of 1 + cos cosh = 0 (1.8751041)."""
    beta_l = brentq(lambda b: np.cos(b) + 1.0 / np.cosh(b), 1.0, 3.0, xtol=1e-15)
    omega = beta_l**2 * np.sqrt(E_ALU * PAPER_INERTIA / (RHO_ALU * PAPER_AREA * length**4))
    return 2.0 * np.pi / omega


def _generalized_alpha_period_elongation(rho_inf, omega_h):
    """Relative period error of generalized-alpha (this project's form, generalized_alpha.py) on
    x'' + omega^2 x = 0: phase of the principal eigenvalue of the one-step matrix of [x, v, a, acc]."""
    am, af = (2 * rho_inf - 1) / (rho_inf + 1), rho_inf / (rho_inf + 1)
    g = 0.5 + af - am
    b = 0.25 * (g + 0.5) ** 2
    lhs = np.array([[1, 0, 0, -b], [0, 1, 0, -g], [omega_h**2, 0, 1, 0], [0, 0, -(1 - af), 1 - am]])
    rhs = np.array([[1, 1, 0, 0.5 - b], [0, 1, 0, 1 - g], [0, 0, 0, 0], [0, 0, af, -am]])
    ev = np.linalg.eigvals(np.linalg.solve(lhs, rhs))
    principal = ev[np.argmax(np.abs(ev.imag))]      # the oscillating pair; the other roots are real (spurious)
    return omega_h / abs(np.angle(principal)) - 1.0


def _first_period(times, z, guesses):
    """First period [s] from a least-squares fit of sum_k (A_k cos w_k t + B_k sin w_k t), k = 1..3, with the
    w_k free (started at the exact values): robust against the 2.5 % of mode 2 that biases zero crossings."""
    k = len(guesses)

    def residual(p):
        w, A, B = p[:k], p[k:2 * k], p[2 * k:]
        return np.cos(np.outer(times, w)) @ A + np.sin(np.outer(times, w)) @ B - z

    basis = np.hstack([np.cos(np.outer(times, guesses)), np.sin(np.outer(times, guesses))])
    p0 = np.concatenate([guesses, np.linalg.lstsq(basis, z, rcond=None)[0]])
    fit = least_squares(residual, p0, x_scale="jac", xtol=1e-15, ftol=1e-15, gtol=1e-15)
    assert np.max(np.abs(fit.fun)) < 1e-2 * np.max(np.abs(z))     # the 3-mode fit explains the history
    return 2.0 * np.pi / fit.x[0]


def test_paper_root_joint_does_not_converge_to_the_euler_bernoulli_clamp():
    """Fixed 1.8 m section-3 beam, free vibration from the 5 mm static deflection, dt = 1e-3 s, 1.3 s.
    Expected: the Euler-Bernoulli clamped-free period 2 pi / 14.8975 = 0.42176 s (closed form above).
    The measured periods are corrected for the generalized-alpha elongation 0.088 (omega h)^2 = +2.0e-5
    (scalar amplification matrix), leaving the spatial error.  Measured (relative period error):

        root_joint          n = 10      n = 20      n = 40      n = 80
        "clamped-section"  -1.92e-3    -4.65e-4    -1.02e-4
        "paper" (Eq. 30)               +9.56e-4    +2.77e-3    +5.76e-3

    clamped-section converges at second order (the eigenvalue table of tests/test_beam_frequencies.py:
    frequency +1.9e-3, +4.7e-4, +1.0e-4); with Eq. (30) alone the root section shears, the root moment
    builds up over ~sqrt(EI / GA) = 4 mm, and the error grows with refinement (n = 80 from the benchmark
    run).  Asserts: clamped-section negative, decreasing, |e_40| < 2e-4 (the eigenvalue value is 1.0e-4),
    observed orders log2(e_10/e_20) = 2.05 and log2(e_20/e_40) = 2.19 in [1.8, 2.6] (second order; the
    eigenvalue table gives 2.0 and 2.2, the finer pair a little above 2 because the exact Timoshenko
    frequencies of the real section lie below Euler-Bernoulli); paper joint e_20 > +5e-4 and e_40 > 2 e_20
    (moving away from the clamp as n grows)."""
    period_exact = _euler_bernoulli_period(1.8)
    omega = 2.0 * np.pi / period_exact
    guesses = omega * np.array([1.0, 6.2669, 17.5475])        # (beta_k L / beta_1 L)^2 of the clamped-free beam
    elongation = _generalized_alpha_period_elongation(0.8, omega * PERIOD_TIME_STEP)
    times = np.arange(0.0, PERIOD_WINDOW + 1e-9, 2e-3)
    err = {}
    for joint, counts in (("clamped-section", (10, 20, 40)), ("paper", (20, 40))):
        for n in counts:
            z = tip_history(section3_config(n, PERIOD_TIME_STEP, root_joint=joint), times)
            period = _first_period(times, z, guesses) / (1.0 + elongation)
            err[joint, n] = period / period_exact - 1.0
    c10, c20, c40 = (err["clamped-section", n] for n in (10, 20, 40))
    assert c10 < c20 < c40 < 0.0
    assert abs(c40) < 2e-4
    assert 1.8 <= np.log2(c10 / c20) <= 2.6 and 1.8 <= np.log2(c20 / c40) <= 2.6
    p20, p40 = err["paper", 20], err["paper", 40]
    assert p20 > 5e-4 and p40 > 2.0 * p20


@pytest.mark.integration
@pytest.mark.parametrize("scene", ["moving_beam", "moving_beam_rotating"])
def test_shipped_scene_reproduces_the_reference_end_to_end(scene, tmp_path):
    """scenes/moving_beam*.toml as a user runs them: orchestrator + the structural FMU built for 10 elements,
    bending_strain = "centreline", adaptive steps at solver.step_tolerance = 1e-7 m, outputs every 0.01 s.
    Expected: the assumed-modes reference (non-rotating; rotating at 2 rad/s with the root on the axis,
    hub radius 0 as in the scene).  Assert max |dz| / max |z_ref| <= 3 %; measured 1.16 % and 1.23 %
    (5.6 % at the default step_tolerance 1e-6 m, 20 % with the paper's strain)."""
    pytest.importorskip("fmpy")
    pytest.importorskip("pythonfmu")
    from orchestrator.master import run
    from orchestrator.scene import load_scene
    path = Path(__file__).resolve().parents[1] / "scenes" / f"{scene}.toml"
    results = run(load_scene(str(path)), tmp_path / "out", cache=tmp_path / "cache")
    t, z = np.asarray(results["time"]), np.asarray(results["tip_deflection_z"])
    ref_kw = dict(omega=2.0, hub_radius=0.0) if scene.endswith("rotating") else dict()
    assert t[-1] == pytest.approx(DURATION)
    error = reference_error(t, z, ref_kw)
    assert error <= HISTORY_TOLERANCE, f"{scene}: tip history error {error:.2%}"
