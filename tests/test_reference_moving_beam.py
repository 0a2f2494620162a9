"""Verification of the assumed-modes reference model of the axially moving cantilever.

The model (tests/reference_models/moving_beam_modes.py) is the yardstick for the ANCF boom on the paper's
section-3 case (Figs. 2-3), so it is checked here against closed forms, published values, an independent
collocation discretisation, exact energy identities and its own convergence in the number of modes.
"""
import numpy as np
import pytest
from scipy.integrate import quad
from scipy.linalg import eig, expm
from scipy.optimize import brentq

from tests.reference_models import moving_beam_modes as mb

CASE = mb.paper_section3_case()
RHO_A = CASE.rho * CASE.A
# Magnus step x highest Ritz frequency for the long runs: tip error 5e-9 of the amplitude against DOP853
# (measured; 2.4e-10 at the default 1.0), far below the 1e-4 effects the long-run tests resolve.
FAST_CFL = 2.0


def _scale(case, L, I):
    """sqrt(EI / (rho A L^4)) [rad/s]: omega = beta^2 times this for a uniform cantilever."""
    return np.sqrt(case.E * I / (case.rho * case.A * L**4))


def _tip_mass_roots(ratio, count):
    """Roots beta L of 1 + cos cosh + ratio * beta L (cos sinh - sin cosh) = 0 (clamped beam, tip mass m,
    ratio = m / (rho A L)); the equation is divided by cosh to keep it bounded."""
    f = lambda b: (1.0 + np.cos(b) * np.cosh(b) + ratio * b * (np.cos(b) * np.sinh(b) - np.sin(b) * np.cosh(b))
                   ) / np.cosh(b)
    grid = np.linspace(0.05, 15.0, 3000)
    vals = f(grid)
    roots = [brentq(f, grid[i], grid[i + 1], xtol=1e-15)
             for i in range(len(grid) - 1) if vals[i] * vals[i + 1] < 0.0]
    return np.array(roots[:count])


def _chebyshev(N):
    """Chebyshev points on [-1, 1] and the differentiation matrix (Trefethen, Spectral Methods in MATLAB)."""
    s = np.cos(np.pi * np.arange(N + 1) / N)
    c = np.r_[2.0, np.ones(N - 1), 2.0] * (-1.0) ** np.arange(N + 1)
    dS = s[:, None] - s[None, :]
    D = np.outer(c, 1.0 / c) / (dS + np.eye(N + 1))
    return D - np.diag(D.sum(axis=1)), s


def _collocation_frequencies(case, L, direction="z", N=24):
    """Rotating clamped-free beam by Chebyshev collocation of the strong form, independent of the modal code.

    Non-dimensional in xi = x / L: phi'''' - (p phi')' [- Omega^2 rho A L^4/EI phi for y] = lam phi with
    p = P L^2 / EI from Eq. (A1) (m = 0, v_dot = 0); BCs phi(0) = phi'(0) = 0, phi''(1) = phi'''(1) = 0
    (P(L) = 0).  omega = sqrt(lam EI / (rho A L^4)).  N = 24 reproduces the exact non-rotating roots to 6e-10.
    """
    D, s = _chebyshev(N)
    xi = 0.5 * (1.0 + s)                    # s = 1 is the tip (row 0), s = -1 the clamp (row N)
    D1 = 2.0 * D
    D2, D3 = D1 @ D1, D1 @ D1 @ D1
    D4 = D2 @ D2
    EI = case.E * (case.I_z if direction == "z" else case.I_y)
    g = RHO_A * case.omega**2 * L**4 / EI
    p = g * (case.hub_radius / L * (1.0 - xi) + 0.5 * (1.0 - xi**2))
    dp = -g * (case.hub_radius / L + xi)
    A = D4 - dp[:, None] * D1 - p[:, None] * D2
    if direction == "y":
        A -= g * np.eye(N + 1)
    B = np.eye(N + 1)
    A[0], A[1], A[N], A[N - 1] = D2[0], D3[0], np.eye(N + 1)[N], D1[N]
    B[[0, 1, N - 1, N]] = 0.0
    lam = eig(A, B, right=False)
    lam = np.sort(lam[np.isfinite(lam) & (np.abs(lam) < 1e8)].real)
    return np.sqrt(lam[lam > 0.0] * EI / (RHO_A * L**4))


# ------------------------------------------------------------------------------------------------ fixed length
@pytest.mark.parametrize("basis", ["eigen", "hybrid", "legendre"])
def test_fixed_length_first_frequency_is_the_exact_clamped_free_one(basis):
    """Non-rotating fixed 1.8 m beam: omega_1 = beta_1^2 sqrt(EI/(rho A L^4)), beta_1 the first root of
    1 + cos b cosh b = 0 (found by brentq, 1.87510407).  Brief: within 1e-4 relative.  Measured at n = 6:
    eigen 4e-16 (the exact modes are in the basis), hybrid 4e-16, legendre 8e-11 (Rayleigh-Ritz)."""
    exact = mb.clamped_free_roots(1)[0] ** 2 * _scale(CASE, CASE.length0, CASE.I_z)
    model = mb.natural_frequencies(CASE, n_modes=6, basis=basis)[0]
    assert model == pytest.approx(exact, rel=1e-4)
    assert abs(mb.clamped_free_roots(1)[0] - 1.8751040687) < 1e-9   # textbook value


@pytest.mark.parametrize("ratio", [0.2, 1.0])
def test_fixed_length_frequencies_with_tip_mass_match_the_frequency_equation(ratio):
    """Fixed 1.8 m beam with a tip mass m = ratio * rho A L: exact beta from
    1 + cos cosh + ratio b (cos sinh - sin cosh) = 0 (brentq).  Default ("auto" -> hybrid) basis, n = 6.
    Measured: mode 1 3e-13, mode 2 1.6e-9 relative; tolerances 1e-10 and 1e-8 (brief: 1e-4 on mode 1)."""
    case = mb.paper_section3_case(tip_mass=ratio * RHO_A * CASE.length0)
    exact = _tip_mass_roots(ratio, 2) ** 2 * _scale(CASE, CASE.length0, CASE.I_z)
    model = mb.natural_frequencies(case, n_modes=6)[:2]
    assert model[0] == pytest.approx(exact[0], rel=1e-10)
    assert model[1] == pytest.approx(exact[1], rel=1e-8)


def _southwell_coefficients():
    """K1 = int (1 - xi^2)/2 phi'^2 / int phi^2 and K2 = int (1 - xi) phi'^2 / int phi^2 for the exact first
    clamped-free mode (scipy quad): d(omega^2)/d(Omega^2) at Omega = 0 is K1 + (R/L) K2 (first-order
    perturbation of the eigenvalue with the centrifugal tension of Eq. (A1))."""
    b = mb.clamped_free_roots(1)[0]
    sig = (np.cosh(b) + np.cos(b)) / (np.sinh(b) + np.sin(b))
    phi = lambda x: np.cosh(b * x) - np.cos(b * x) - sig * (np.sinh(b * x) - np.sin(b * x))
    dphi = lambda x: b * (np.sinh(b * x) + np.sin(b * x) - sig * (np.cosh(b * x) - np.cos(b * x)))
    den = quad(lambda x: phi(x) ** 2, 0.0, 1.0, epsabs=1e-13)[0]
    K1 = quad(lambda x: 0.5 * (1.0 - x**2) * dphi(x) ** 2, 0.0, 1.0, epsabs=1e-13)[0] / den
    K2 = quad(lambda x: (1.0 - x) * dphi(x) ** 2, 0.0, 1.0, epsabs=1e-13)[0] / den
    return K1, K2


@pytest.mark.parametrize("hub_radius", [0.0, 1.5])
def test_rotating_beam_follows_the_southwell_coefficient(hub_radius):
    """Southwell form omega^2 = omega_0^2 + K_s Omega^2 out of plane and omega_0y^2 + (K_s - 1) Omega^2 in
    plane, K_s = K1 + (R/L) K2 from the exact mode by quadrature (independent of the model's basis and
    matrices).  K1 must equal the published 1.1933 (e.g. Bramwell; Wright et al. 1982) to its 5 digits.
    The model slope is taken at Omega = 1e-3 omega_0, where the O(Omega^2 / omega_0^2) departure from the
    straight line is ~1e-6.  Measured: z 7e-8, y 1.3e-6 relative; tolerance 1e-5.  (K1 = 1.193336,
    K2 = 1.570878.)"""
    K1, K2 = _southwell_coefficients()
    assert K1 == pytest.approx(1.1933, abs=1e-4)
    K_s = K1 + hub_radius / CASE.length0 * K2
    still = mb.paper_section3_case(hub_radius=hub_radius)
    for direction, expected in (("z", K_s), ("y", K_s - 1.0)):
        w0 = mb.natural_frequencies(still, direction=direction)[0]
        Omega = 1e-3 * w0
        w = mb.natural_frequencies(mb.paper_section3_case(hub_radius=hub_radius, omega=Omega),
                                   direction=direction)[0]
        assert (w**2 - w0**2) / Omega**2 == pytest.approx(expected, rel=1e-5)


@pytest.mark.parametrize("spin", [1.0, 2.0])
@pytest.mark.parametrize("hub_radius", [0.0, 1.5])
def test_rotating_beam_frequencies_match_chebyshev_collocation(spin, hub_radius):
    """Fast spin (Omega = spin * sqrt(EI_z/(rho A L^4)), i.e. 4.2 and 8.5 rad/s at 1.8 m): first two
    out-of-plane and in-plane frequencies of the modal model (n = 6) against the strong-form Chebyshev
    collocation (N = 24, 6e-10 accurate at Omega = 0).  Measured <= 2.9e-6 (z, the Galerkin error of six
    non-rotating modes; 4e-8 at spin 1, R = 0) and <= 3e-9 (y); tolerance 1e-5.  The collocation itself
    reproduces the published non-dimensional frequencies 3.6816 (spin 1) and 4.1373 (spin 2) at R = 0
    (Wright et al. 1982), which are given to 5 digits (tolerance 2e-5; measured 3.68165, 4.13732)."""
    s = _scale(CASE, CASE.length0, CASE.I_z)
    case = mb.paper_section3_case(omega=spin * s, hub_radius=hub_radius)
    for direction in ("z", "y"):
        reference = _collocation_frequencies(case, CASE.length0, direction)[:2]
        model = mb.natural_frequencies(case, n_modes=6, direction=direction)[:2]
        np.testing.assert_allclose(model, reference, rtol=1e-5)
    if hub_radius == 0.0:
        published = {1.0: 3.6816, 2.0: 4.1373}[spin]
        assert _collocation_frequencies(case, CASE.length0)[0] / s == pytest.approx(published, rel=2e-5)


@pytest.mark.parametrize("method", ["magnus4", "DOP853"])
def test_fixed_length_time_history_equals_modal_superposition(method):
    """Fixed length (speed 0) spinning beam with a tip mass (Omega = 2 rad/s, R = 1.5 m, m = 1 kg), released
    from the 5 mm static shape at rest: the model's ODE is M a'' + K a = 0 with constant matrices, whose
    exact solution is a(t) = V cos(omega t) V^-1 a(0).  The time integrators must reproduce it: measured
    magnus4 3e-13, DOP853 2e-10 of the 5 mm amplitude; tolerance 1e-8."""
    case = mb.paper_section3_case(speed=0.0, duration=2.0, omega=2.0, hub_radius=1.5, tip_mass=1.0)
    t = np.linspace(0.0, 2.0, 201)
    result = mb.simulate(case, t, n_modes=4, method=method)
    basis = result["basis"]
    M, _, K, _ = mb.system_matrices(case, basis, case.length0, 0.0, 0.0, "z")
    lam, V = eig(K, M)
    coeff = np.linalg.solve(V, result["a_z"][0])
    exact = (np.cos(np.sqrt(lam.real)[None, :] * t[:, None]) * coeff) @ V.T @ basis.tip
    assert result["tip_z"][0] == pytest.approx(5e-3, rel=1e-14)   # hybrid basis holds the cubic exactly
    assert np.max(np.abs(result["tip_z"] - exact.real)) < 1e-8 * 5e-3
    assert np.all(result["tip_y"] == 0.0)                          # no Coriolis load without axial motion


def test_fast_modal_operator_equals_the_assembled_matrices():
    """The integrators use a precomputed modal operator (Sherman-Morrison for M^-1); it must equal
    a'' = M^-1 (f - C a' - K a) with the matrices of Eq. (A5) assembled directly, for a random state at
    L = 2.3 m, v = 0.1 m/s, v_dot = 0.05 m/s2, m = 1 kg, Omega = 2 rad/s, R = 1.5 m (both directions).
    Agreement to rounding; tolerance 1e-10 relative."""
    case = mb.paper_section3_case(tip_mass=1.0, omega=2.0, hub_radius=1.5)
    basis = mb.ModalBasis(5, "hybrid")
    rng = np.random.default_rng(1)
    L, v, v_dot = 2.3, 0.1, 0.05
    for direction in ("z", "y"):
        op = mb._ModalOperator(case, basis, direction)
        a, adot = 1e-3 * rng.standard_normal(5), 1e-2 * rng.standard_normal(5)
        M, C, K, f = mb.system_matrices(case, basis, L, v, v_dot, direction)
        direct = np.linalg.solve(M, f - C @ adot - K @ a)
        fast = op.T @ op.acceleration(L, v, v_dot, np.concatenate([op.T_inv @ a, op.T_inv @ adot]))
        np.testing.assert_allclose(fast, direct, rtol=1e-10, atol=1e-10 * np.abs(direct).max())


def test_taylor_exponential_matches_scipy_expm():
    """expm_taylor (used by the Magnus steps) against scipy.linalg.expm for random 13x13 matrices of norm up
    to 30 (scaling and squaring range).  Measured <= 9e-14 relative; tolerance 1e-12."""
    rng = np.random.default_rng(2)
    for size in (0.1, 1.0, 5.0, 30.0):
        X = rng.standard_normal((13, 13)) * size / np.sqrt(13.0)
        ref = expm(X)
        assert np.max(np.abs(mb.expm_taylor(X) - ref)) < 1e-12 * np.max(np.abs(ref))


def _highest_ritz_frequency(n):
    """Highest frequency of the n-mode eigenfunction model at L0 [rad/s] (sets the Magnus step)."""
    return mb.natural_frequencies(CASE, n_modes=n)[-1]


def test_magnus_agrees_with_dop853_on_the_deploying_beam():
    """Section-3 extrusion (v = 0.1 m/s from 1.8 m): Magnus (default step) against solve_ivp DOP853
    (rtol 1e-10) over the first second (z, n = 6), and over 0.1 s for the in-plane deflection at
    Omega = 2 rad/s (n = 4; DOP853 is slow there: in-plane modes are 16x faster).  Measured z 3.0e-10,
    y 2e-11 of the amplitude; tolerance 1e-8.  At FAST_CFL: measured 4.5e-9, tolerance 2e-8."""
    t = np.linspace(0.0, 1.0, 21)
    a = mb.simulate(CASE, t, n_modes=6, method="magnus4")
    b = mb.simulate(CASE, t, n_modes=6, method="DOP853")
    assert np.max(np.abs(a["tip_z"] - b["tip_z"])) < 1e-8 * 5e-3
    coarse = mb.simulate(CASE, t, n_modes=6, magnus_step=FAST_CFL / _highest_ritz_frequency(6))
    assert np.max(np.abs(coarse["tip_z"] - b["tip_z"])) < 2e-8 * 5e-3
    spin = mb.paper_section3_case(omega=2.0, duration=0.1)
    t = np.linspace(0.0, 0.1, 21)
    a = mb.simulate(spin, t, n_modes=4, method="magnus4")
    b = mb.simulate(spin, t, n_modes=4, method="DOP853")
    assert np.max(np.abs(a["tip_y"] - b["tip_y"])) < 1e-8 * np.max(np.abs(b["tip_y"]))


# --------------------------------------------------------------------------------------------- moving beam
def test_initial_conditions_follow_the_stated_conventions():
    """Initial state at v = 0.1 m/s (legendre basis, which holds every field below exactly):
    w(x,0) = d (3 x^2 L0 - x^3)/(2 L0^3) at the quadrature points; "spatial_rest": dw/dt(x, 0) = 0 at fixed
    x, i.e. sum phi a' - (xi v/L) sum phi' a = 0; "material_rest": the Dw/Dt field is M-orthogonal to every
    basis function (minimum kinetic energy), with a smaller kinetic energy than spatial rest.  Rounding
    level; tolerance 1e-12 of the scale (d, v d / L)."""
    d, L0, v = 5e-3, CASE.length0, 0.1
    basis = mb.ModalBasis(6, "legendre")
    xi = basis.xi
    a0, adot0 = mb._initial_state(CASE, basis, v)
    assert np.max(np.abs(basis.phi @ a0 - 0.5 * d * (3 * xi**2 - xi**3))) < 1e-12 * d
    w_t = basis.phi @ adot0 - xi * v / L0 * (basis.dphi @ a0)
    assert np.max(np.abs(w_t)) < 1e-12 * v * d / L0
    material = mb.MovingBeamCase(**{**CASE.__dict__, "initial_velocity": "material_rest"})
    _, adot_m = mb._initial_state(material, basis, v)
    W_m = basis.phi @ adot_m + v / L0 * (1 - xi) * (basis.dphi @ a0)
    assert np.max(np.abs(basis.phi.T @ (basis.wq * W_m))) < 1e-12 * v * d / L0
    W_s = basis.phi @ adot0 + v / L0 * (1 - xi) * (basis.dphi @ a0)
    assert basis.wq @ W_m**2 < basis.wq @ W_s**2


def test_mode_count_convergence_of_the_deploying_tip_history(monkeypatch):
    """Section-3 extrusion, 10 s: the tip history changes by less than 0.5 % of its amplitude from n to
    n + 2 modes (brief), for n = 4 and 6 (measured 0.043 % and 0.011 %: the eigenfunction basis converges
    like the n^-3 tail of the tip-load shape's modal content).  A second basis (hybrid: 7 eigenfunctions +
    the cubic, n = 8) must agree with eigenfunctions n = 8 within 0.1 % (measured 0.015 %; its own 6 -> 8
    change is 0.056 %).  Magnus at twice the default step (5e-9 of the amplitude, see FAST_CFL)."""
    monkeypatch.setattr(mb, "MAGNUS_CFL", FAST_CFL)
    t = np.linspace(0.0, 10.0, 401)
    tips = {n: mb.simulate(CASE, t, n_modes=n)["tip_z"] for n in (4, 6, 8)}
    amplitude = np.max(np.abs(tips[8]))
    for n in (4, 6):
        assert np.max(np.abs(tips[n + 2] - tips[n])) < 5e-3 * amplitude
    hybrid = mb.simulate(CASE, t, n_modes=8, basis="hybrid")["tip_z"]
    assert np.max(np.abs(hybrid - tips[8])) < 1e-3 * amplitude


@pytest.mark.parametrize("speed, length0", [(0.1, 1.8), (-0.1, 2.8)])
def test_deploying_beam_loses_and_retracting_beam_gains_energy(speed, length0, monkeypatch):
    """Constant-speed extrusion / retraction, no spin, no tip mass (P = 0), 10 s.  Exact identity (A6):
    dE/dt = -v EI w''(0)^2 / 2, so E decreases monotonically when deploying and grows when retracting
    (Tabarrok, Leech & Kim 1974: retraction destabilises).  Checks: (i) E(t) is strictly monotone in the
    right direction at every sample; (ii) the Galerkin energy rate equals the identity's right-hand side
    evaluated on the Galerkin fields to within 1e-4 of its peak (measured at n = 6: 3.4e-5 deploying,
    4.0e-5 retracting; a discretisation error: 8.7e-5, 3.4e-5, 1.3e-5 for n = 4, 6, 8 deploying);
    (iii) the size of the change: the deployment is slow (eps = v / (omega_1 L) <= 6e-3), so each mode keeps
    its action E_k / omega_k (adiabatic invariant) and every omega_k ~ L^-2, hence
    E(10 s) / E(0) = (L0 / L(10 s))^2 = 0.4133 (deploying) and 2.420 (retracting) up to O(eps); measured
    0.41305 and 2.41992 (-5e-4, +1e-5); tolerance 1e-2.  (The identity is checked pointwise on the
    computed trajectory, so the integration accuracy of FAST_CFL does not enter.)"""
    monkeypatch.setattr(mb, "MAGNUS_CFL", FAST_CFL)
    case = mb.paper_section3_case(speed=speed, length0=length0)
    result = mb.simulate(case, np.linspace(0.0, 10.0, 401), n_modes=6)
    balance = mb.energy_balance(case, result)
    E, rate, power = balance["E"], balance["rate"], balance["power"]
    if speed > 0.0:
        assert np.all(np.diff(E) < 0.0) and np.all(power <= 0.0)
    else:
        assert np.all(np.diff(E) > 0.0) and np.all(power >= 0.0)
    assert np.max(np.abs(rate - power)) < 1e-4 * np.max(np.abs(power))
    assert E[-1] / E[0] == pytest.approx((length0 / result["L"][-1]) ** 2, rel=1e-2)


def _smooth_speed(t, v_max=0.2, T=10.0):
    """v = v_max sin^2(pi t / T) [m/s] and its derivative [m/s2]: a deployment with v_dot != 0."""
    return v_max * np.sin(np.pi * t / T) ** 2, v_max * np.pi / T * np.sin(2.0 * np.pi * t / T)


def test_energy_identity_with_axial_force_spin_and_coriolis(monkeypatch):
    """Accelerating deployment (v = 0.2 sin^2(pi t/10) m/s, 1.8 -> 2.8 m) on a hub spinning at 2 rad/s with
    R = 1.5 m, so P(x,t) of Eq. (A1) carries both v_dot and centrifugal parts, and the in-plane equation
    the Coriolis load 2 Omega v and the softening -Omega^2 u.  The Galerkin energy rate must match the exact
    identity (A6), whose every term comes from a different part of the derivation:
    out of plane over 10 s (n = 6: measured 7.1e-4, 4: 1.5e-3, 8: 4.1e-4 of the peak power; tolerance
    1.5e-3), in plane over 0.3 s (n = 4: measured 5.8e-6; tolerance 1e-4)."""
    monkeypatch.setattr(mb, "MAGNUS_CFL", FAST_CFL)
    case = mb.paper_section3_case(speed=_smooth_speed, omega=2.0, hub_radius=1.5)
    result = mb.simulate(case, np.linspace(0.0, 10.0, 201), n_modes=6, in_plane=False)
    assert result["L"][-1] == pytest.approx(2.8, rel=1e-9)   # int_0^10 v dt = 1 m
    balance = mb.energy_balance(case, result, "z")
    assert np.max(np.abs(balance["rate"] - balance["power"])) < 1.5e-3 * np.max(np.abs(balance["power"]))
    short = mb.simulate(case, np.linspace(0.0, 0.3, 61), n_modes=4)
    balance = mb.energy_balance(case, short, "y")
    assert np.max(np.abs(balance["rate"] - balance["power"])) < 1e-4 * np.max(np.abs(balance["power"]))


def test_in_plane_deflection_is_the_quasi_static_coriolis_lag():
    """Extrusion at v = 0.1 m/s on a hub spinning at Omega = +2 rad/s about Z: the Coriolis load
    -2 Omega v rho A (per length, along -y) bends the beam backwards, u_s = -2 Omega v rho A L^4/(8 EI_y)
    (uniformly loaded cantilever; centrifugal correction (K_s - 1) Omega^2/omega_y^2 ~ 1e-5).  Released
    straight, the tip oscillates about u_s with amplitude ~|u_s| at omega_y1 ~ 240 rad/s, so its time mean
    over T = 0.5 s differs from the mean of u_s(L(t)) by at most ~1/(omega_y1 T) = 0.83 %; tolerance that
    bound + 0.3 % (higher modes, growth of L).  Measured 0.70 %.  Sign: tip_y < 0 (lag)."""
    case = mb.paper_section3_case(omega=2.0, duration=0.5)
    result = mb.simulate(case, np.linspace(0.0, 0.5, 2001), n_modes=4)
    u_s = -2.0 * case.omega * 0.1 * RHO_A * result["L"] ** 4 / (8.0 * case.E * case.I_y)
    bound = 1.0 / (mb.natural_frequencies(case, direction="y")[0] * 0.5)
    assert np.mean(result["tip_y"]) / np.mean(u_s) == pytest.approx(1.0, abs=bound + 3e-3)
    assert np.mean(result["tip_y"]) < 0.0


# ----------------------------------------------------------------------------------------------- bad input
@pytest.mark.parametrize("override, name", [
    ({"length0": -1.0}, "length0"),
    ({"E": 0.0}, "E"),
    ({"tip_mass": -1.0}, "tip_mass"),
    ({"speed": -0.2}, "speed"),              # retracts 1.8 m to -0.2 m within 10 s
    ({"initial_velocity": "at_rest"}, "initial_velocity"),
    ({"omega": np.inf}, "omega"),
])
def test_bad_case_parameters_raise_value_error_naming_them(override, name):
    """Invalid case data raise ValueError whose message names the parameter."""
    with pytest.raises(ValueError, match=rf"^{name}\b"):
        mb.paper_section3_case(**override)


def test_bad_simulation_arguments_raise_value_error():
    """n_modes < 2, an unknown basis and t_eval outside [0, duration] are rejected."""
    with pytest.raises(ValueError, match="n_modes"):
        mb.simulate(CASE, [0.0, 1.0], n_modes=1)
    with pytest.raises(ValueError, match="basis"):
        mb.simulate(CASE, [0.0, 1.0], basis="chebyshev")
    with pytest.raises(ValueError, match="t_eval"):
        mb.simulate(CASE, [0.0, 11.0])
