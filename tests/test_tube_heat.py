"""Tests of the tube heat kernel (fmus/thermal/tube_heat.py), paper Eqs. (32)-(43).

Closed forms used below (derived from Eqs. 37-43 for a uniform field far from the root, where K_x and K_c
vanish on uniform vectors and the row sums of C_T, K_phi are rho c and k_phi/R^2):
    T0:  rho c h dT0/dt = alpha_s S/pi - sigma eps T0^4       -> T0_eq = (alpha_s S/(pi sigma eps))^(1/4)
         linearised: tau0 = rho c h/(4 sigma eps T0_eq^3)
         exact:  t = rho c h/(2 sigma eps T0_eq^3) [F(u) - F(u0)],  u = T0/T0_eq,
                 F(u) = 1/2 ln|(1+u)/(1-u)| + atan(u)   (partial fractions of 1/(T_eq^4 - T^4))
    T1:  rho c dT1/dt = alpha_s S/(2h) - (k_phi/R^2 + 4 sigma eps T0^3/h) T1
         -> T1_eq = alpha_s S/(2h)/(k_phi/R^2 + 4 sigma eps T0^3/h),  tau1 = rho c/(k_phi/R^2 + 4 sigma eps T0^3/h)
    boundary layers at the fixed root (steady, no deployment):
         T0: k_x T0'' = (sigma eps/h)(T0^4 - T0_eq^4); first integral k_x/2 T0'^2 = F0(T0) - F0(T0_eq),
             F0(T) = (sigma eps/h)(T^5/5 - T0_eq^4 T); tail T0_eq - T0 ~ exp(-x/lambda0),
             lambda0 = sqrt(k_x h/(4 sigma eps T0_eq^3))
         T1 (with T0 uniform at T0_eq): T1 = T1_eq (1 - exp(-x/lambda1)),
             lambda1 = sqrt(k_x/(k_phi/R^2 + 4 sigma eps T0^3/h))
"""
import math
import pickle

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.signal import argrelextrema

from fmus.thermal.tube_heat import (STEFAN_BOLTZMANN, ThermalConfig, ThermalInputs, ThermalSolverError,
                                    ThermalState, TubeHeat, capacitance_matrix, conductance_axial,
                                    conductance_circumferential, convection_matrix, heat_load,
                                    radiation_matrix, solar_vector)

SIG = STEFAN_BOLTZMANN
BASE = ThermalConfig()  # Table 1


def straight(n, direction=(0.0, 0.0, 1.0)):
    """Slopes r_z of the undeformed boom (along +X, r_z = +Z)."""
    return np.tile(np.asarray(direction, dtype=float), (n + 1, 1))


def T0_equilibrium(cfg, S):
    return (cfg.absorptivity * S / (math.pi * SIG * cfg.emissivity)) ** 0.25


def T1_sink(cfg, T0):
    """k_phi/R^2 + 4 sigma eps T0^3/h [W/(m3 K)]."""
    return cfg.conductivity_circumferential / cfg.radius**2 + 4 * SIG * cfg.emissivity * T0**3 / cfg.thickness


def T1_equilibrium(cfg, S, T0):
    return cfg.absorptivity * S / (2 * cfg.thickness) / T1_sink(cfg, T0)


def tau1(cfg, T0):
    return cfg.density * cfg.specific_heat / T1_sink(cfg, T0)


def run(model, t_end, inputs, state=None):
    return model.advance(model.initial_state() if state is None else state, t_end, inputs)


# ------------------------------------------------------------------------------------- configuration
@pytest.mark.parametrize("field, value, key", [
    ("radius", -1.0, "boom.radius"),
    ("thickness", 0.0, "boom.thickness"),
    ("thickness", 1.0, "boom.thickness"),
    ("elements", 0, "boom.elements"),
    ("elements", 2.5, "boom.elements"),
    ("density", math.nan, "boom.density"),
    ("emissivity", 1.5, "boom.emissivity"),
    ("absorptivity", -0.1, "boom.absorptivity"),
    ("conductivity_axial", -1.0, "boom.conductivity_axial"),
    ("solar_flux", -5.0, "heating.solar_flux"),
    ("incidence", 4.0, "heating.incidence_deg"),
    ("root_temperature", 0.0, "heating.root_temperature"),
    ("initial_temperature", -3.0, "heating.initial_temperature"),
    ("initial_T1", math.inf, "heating.initial_T1"),
    ("theta", 0.9, "solver.thermal_theta"),
    ("max_time_step", 0.0, "solver.thermal_max_step"),
    ("temperature_tolerance", -1.0, "solver.thermal_tolerance"),
])
def test_bad_config_raises_value_error_naming_the_scene_key(field, value, key):
    """Each invalid parameter raises ValueError whose message names its scene key and the value."""
    with pytest.raises(ValueError, match=key.replace(".", r"\.")) as info:
        ThermalConfig(**{field: value})
    if field != "incidence":
        assert repr(value) in str(info.value) or str(value) in str(info.value)


def test_bad_inputs_raise_value_error_naming_the_input():
    """NaN slopes, wrong shapes, non-positive lengths and a backward t_end are rejected with named messages."""
    model = TubeHeat(ThermalConfig(elements=4, initial_length=1.0))
    state = model.initial_state()
    rz = straight(4)
    rz[3, 2] = math.nan
    with pytest.raises(ValueError, match=r"rz\[3,2\] is nan"):
        model.advance(state, 1.0, ThermalInputs(rz, 1.0, 0.0))
    with pytest.raises(ValueError, match=r"rz must have shape \(5, 3\)"):
        model.advance(state, 1.0, ThermalInputs(np.zeros((4, 3)), 1.0, 0.0))
    zero = straight(4)
    zero[2] = 0.0
    with pytest.raises(ValueError, match=r"rz\[2\] has zero length"):
        model.solar_load(zero, 0.0)
    with pytest.raises(ValueError, match="boom_length must be > 0"):
        model.advance(state, 1.0, ThermalInputs(straight(4), 0.0, 0.0))
    with pytest.raises(ValueError, match="boom_length_rate must be finite"):
        model.advance(state, 1.0, ThermalInputs(straight(4), 1.0, math.nan))
    with pytest.raises(ValueError, match="boom_length \\+ boom_length_rate"):
        model.advance(state, 10.0, ThermalInputs(straight(4), 1.0, -0.2))
    with pytest.raises(ValueError, match="t_end must be"):
        model.advance(model.advance(state, 1.0, ThermalInputs(straight(4), 1.0, 0.0)), 0.5,
                      ThermalInputs(straight(4), 1.0, 0.0))


# ------------------------------------------------------------------------------------- operators
def test_element_operators_against_their_integrals():
    """Eqs. (38), (39), (43) against Gauss quadrature of their weighted-residual integrals.

    C_T = rho c int N_i N_j dxi, K_phi = k_phi/R^2 int N_i N_j dxi, K_x = k_x/l^2 int N_i' N_j' dxi and
    K_c = rho c int N_i N_j' xi_dot dxi with xi_dot = (l_dot/l)(n - k + 1 - xi) (material points move at
    L_dot = n l_dot).  3-point Gauss is exact (degree <= 2), so the match is to round-off (1e-12 relative).
    K_x @ 1 = 0 and K_c @ 1 = 0 exactly (a uniform field is neither conducted nor convected), and
    K_c = 0 when l_dot = 0.
    """
    rho, c, kx, kphi, R = 8026.0, 502.0, 16.6, 16.6, 9.53e-3
    g, wg = np.polynomial.legendre.leggauss(3)
    xi, wg = 0.5 * (g + 1.0), 0.5 * wg
    N = np.stack([1.0 - xi, xi])  # (2, q)
    dN = np.array([-1.0, 1.0])
    l, l_dot, n = 0.37, 0.02, 10
    assert np.allclose(capacitance_matrix(rho, c), rho * c * (N * wg) @ N.T, rtol=1e-12, atol=0)
    assert np.allclose(conductance_circumferential(kphi, R), kphi / R**2 * (N * wg) @ N.T, rtol=1e-12, atol=0)
    assert np.allclose(conductance_axial(kx, l), kx / l**2 * np.outer(dN, dN), rtol=1e-12, atol=0)
    for k in (1, 4, n):
        xi_dot = (l_dot / l) * (n - k + 1 - xi)
        quad = rho * c * (N * wg * xi_dot) @ np.ones((len(xi), 1)) * dN[None, :]
        Kc = convection_matrix(rho, c, l, l_dot, k, n)
        assert np.allclose(Kc, quad, rtol=1e-12, atol=0)
        assert np.array_equal(Kc @ np.ones(2), np.zeros(2))
        assert np.array_equal(convection_matrix(rho, c, l, 0.0, k, n), np.zeros((2, 2)))
    assert np.array_equal(conductance_axial(kx, l) @ np.ones(2), np.zeros(2))
    # K_r T0 reproduces the lumped radiation sigma eps T0^4/(2h) at each node, R_T the lumped load (Eq. 40).
    T = np.array([300.0, 350.0])
    assert np.allclose(radiation_matrix(SIG, 0.13, 2e-4, T) @ T, SIG * 0.13 * T**4 / 4e-4, rtol=1e-14)
    assert np.allclose(heat_load(0.5, [100.0, 200.0], 2e-4), 0.5 * np.array([100.0, 200.0]) / (2 * math.pi * 2e-4))


def test_assembled_residual_matches_dense_element_assembly():
    """The tridiagonal residual used by the solver equals the dense assembly of the element functions.

    Residual of Eq. (37): C_T dT0 + (K_x + K_c + K_r(T0)) T0 - R_T, random T0, dT0, S, deploying boom.
    Both are exact assemblies of the same numbers: agreement to 1e-12 relative.  The assembled K_x and K_c
    annihilate the uniform vector (to round-off relative to their largest entries), and K_c = 0 for l_dot = 0.
    """
    n = 7
    model = TubeHeat(ThermalConfig(elements=n))
    rng = np.random.default_rng(1)
    T0 = 280.0 + 100.0 * rng.random(n + 1)
    T0_dot = rng.standard_normal(n + 1)
    S = 1000.0 * rng.random(n + 1)
    L, L_dot = 2.3, 0.2
    mats = model.global_matrices(L, L_dot, T0)
    dense = (mats["C_T"] @ T0_dot + (mats["K_x"] + mats["K_c"] + mats["K_r"]) @ T0 - mats["R_T_per_S"] * S)
    banded = model.average_residual(T0, T0_dot, L, L_dot, S)
    assert np.allclose(banded, dense, rtol=1e-12, atol=1e-12 * np.abs(dense).max())
    ones = np.ones(n + 1)
    assert np.abs(mats["K_x"] @ ones).max() <= 1e-12 * np.abs(mats["K_x"]).max()
    assert np.abs(mats["K_c"] @ ones).max() <= 1e-12 * np.abs(mats["K_c"]).max()
    assert np.array_equal(model.global_matrices(L, 0.0, T0)["K_c"], np.zeros((n + 1, n + 1)))


def test_radiation_tangent_matches_finite_differences():
    """Newton tangent K_x + K_c + 4 K_r(T0) vs central differences of the Eq. (37) residual.

    Central differences with step 1e-3 K have truncation error ~ (1e-3)^2 * 4 T^2 / T^3 relative ~ 1e-8 on
    the radiation diagonal; tolerance 1e-7 relative to the largest entry.
    """
    n = 6
    model = TubeHeat(ThermalConfig(elements=n))
    rng = np.random.default_rng(2)
    T0 = 250.0 + 200.0 * rng.random(n + 1)
    L, L_dot, S = 1.7, -0.15, 500.0 * rng.random(n + 1)
    zero = np.zeros(n + 1)
    J = model.average_tangent(T0, L, L_dot)
    step = 1e-3
    fd = np.empty((n + 1, n + 1))
    for j in range(n + 1):
        e = np.zeros(n + 1)
        e[j] = step
        fd[:, j] = (model.average_residual(T0 + e, zero, L, L_dot, S)
                    - model.average_residual(T0 - e, zero, L, L_dot, S)) / (2 * step)
    assert np.abs(J - fd).max() <= 1e-7 * np.abs(J).max()


# ------------------------------------------------------------------------------------- solar load
def test_solar_load_straight_boom_clamping_and_sign_convention():
    """Eq. (33) with S0 = S0 (sin(beta), 0, -cos(beta)):

    - straight boom (r_z = +Z): S = S0 cos(beta) at every node, for beta = 0, 80 deg and -80 deg;
    - a section turned away (r_z = -Z) would get S = -S0 cos(beta) < 0: clamped to 0 and counted;
    - signed incidence: for beta > 0 the sunlight travels towards +X (root to tip), so a section tilted
      by a positive slope w' (r_z = (-w', 0, 1)) faces the sun more: S = S0 (cos(beta) + sin(beta) w')/|r_z|;
      for beta < 0 it faces it less;
    - before sun_on_time, S = 0 and nothing is counted.
    """
    n = 4
    for beta in (0.0, math.radians(80), -math.radians(80)):
        model = TubeHeat(ThermalConfig(elements=n, incidence=beta))
        S, clamped = model.solar_load(straight(n), 1.0)
        assert np.allclose(S, 1350.0 * math.cos(beta), rtol=1e-15) and clamped == 0
    model = TubeHeat(ThermalConfig(elements=n, incidence=math.radians(30)))
    rz = straight(n)
    rz[[1, 3]] = (0.0, 0.0, -1.0)
    S, clamped = model.solar_load(rz, 1.0)
    assert clamped == 2 and S[1] == 0.0 and S[3] == 0.0 and S[0] == pytest.approx(1350 * math.cos(math.radians(30)))
    state = model.advance(model.initial_state(), 0.1, ThermalInputs(rz, 1.0, 0.0))
    assert model.outputs(state)["shadowed_nodes"] == 2
    w_slope = 0.01
    tilted = np.tile([-w_slope, 0.0, 1.0], (n + 1, 1))
    for beta in (math.radians(80), -math.radians(80)):
        model = TubeHeat(ThermalConfig(elements=n, incidence=beta))
        expected = 1350.0 * (math.cos(beta) + math.sin(beta) * w_slope) / math.hypot(1.0, w_slope)
        assert np.allclose(model.solar_load(tilted, 1.0)[0], expected, rtol=1e-14)
        assert np.sign(solar_vector(1350.0, beta)[0]) == np.sign(beta)
    assert model.solar_load(tilted, 1.0)[0][0] < 1350.0 * math.cos(math.radians(80))  # beta < 0: less sun
    late = TubeHeat(ThermalConfig(elements=n, sun_on_time=5.0))
    S, clamped = late.solar_load(-straight(n), 4.99)
    assert np.array_equal(S, np.zeros(n + 1)) and clamped == 0


def test_absorbed_power_of_straight_boom():
    """P_absorbed = 2 R alpha_s S0 cos(beta) L for the straight boom (projected width 2R, Eq. 40 summed)."""
    beta, L = math.radians(40), 3.0
    model = TubeHeat(ThermalConfig(elements=8, incidence=beta))
    out = model.outputs(model.advance(model.initial_state(), 0.5, ThermalInputs(straight(8), L, 0.0)))
    assert out["absorbed_power"] == pytest.approx(2 * 9.53e-3 * 0.5 * 1350 * math.cos(beta) * L, rel=1e-13)
    assert set(out) >= {"T0", "T1", "T2", "shadowed_nodes", "substeps", "absorbed_power", "radiated_power",
                        "root_heat_flow", "stored_energy"}


# ------------------------------------------------------------------------------------- relaxation
@pytest.mark.parametrize("beta_deg", [0.0, 80.0])
def test_far_field_reaches_radiative_equilibrium(beta_deg):
    """7.5 m tube, n = 20, root at 290 K: the tip node (19 elements from the root, far outside the root
    boundary layers of a few cm) follows the uniform-field ODE of the module docstring.

    (a) T0(t) at the tip vs the exact solution t(T0) of rho c h T0' = alpha_s S/pi - sigma eps T0^4 up to
        3000 s with fixed 2 s steps; Wilson-theta is second order, the measured error is 9e-5 K: tolerance 2e-3 K.
    (b) After 40000 s (step control on, steps up to 10 s): T0_tip and T1_tip within 0.01 K of T0_eq and
        T1_eq(T0_eq) (413.19 K and 8.613 K at beta = 0; 266.73 K and 1.5561 K at 80 deg); measured 1e-11 K.
    (c) The late-time decay rate of |T0_tip - T0_eq| equals the linearised 1/tau0 = 4 sigma eps T0_eq^3/(rho c h)
        within 1 % (the fit window, 0.5 K > |dev| > 0.005 K, keeps the nonlinear correction 3 dev/T0 < 0.6 %).
        Steps stay <= 10 s (a h = h/tau0 <= 0.025): Wilson-theta's decay rate is (1 + 0.3 (a h)^2)-accurate
        only for small a h (+3 % at a h = 0.25, +29 % at 0.5, from the amplification matrix).
    """
    beta = math.radians(beta_deg)
    n, L = 20, 7.5
    cfg = ThermalConfig(elements=n, initial_length=L, incidence=beta, max_time_step=2.0,
                        temperature_tolerance=math.inf)
    S = cfg.solar_flux * math.cos(beta)
    Te = T0_equilibrium(cfg, S)
    rhoch = cfg.density * cfg.specific_heat * cfg.thickness
    F = lambda u: 0.5 * np.log(np.abs((1 + u) / (1 - u))) + np.arctan(u)
    model = TubeHeat(cfg)
    inputs = ThermalInputs(straight(n), L, 0.0)
    state, times, tips = model.initial_state(), [], []
    for t in np.arange(100.0, 3001.0, 100.0):
        state = model.advance(state, t, inputs)
        times.append(t)
        tips.append(state.T0[-1])
    tips = np.array(tips)
    t_exact = rhoch / (2 * SIG * cfg.emissivity * Te**3) * (F(tips / Te) - F(290.0 / Te))
    # compare in temperature: dT = (t_exact - t) * dT0/dt
    rate = SIG * cfg.emissivity * (Te**4 - tips**4) / rhoch
    assert np.abs((t_exact - np.array(times)) * rate).max() < 2e-3
    # (b), (c): continue with step control
    controlled = TubeHeat(ThermalConfig(elements=n, initial_length=L, incidence=beta, max_time_step=10.0))
    times, devs = [], []
    for t in np.arange(3100.0, 40001.0, 100.0):
        state = controlled.advance(state, t, inputs)
        times.append(t)
        devs.append(state.T0[-1] - Te)
    assert abs(state.T0[-1] - Te) < 0.01
    assert abs(state.T1[-1] - T1_equilibrium(cfg, S, Te)) < 0.01
    devs, times = np.abs(np.array(devs)), np.array(times)
    window = (devs < 0.5) & (devs > 0.005)
    slope = np.polyfit(times[window], np.log(devs[window]), 1)[0]
    tau0 = rhoch / (4 * SIG * cfg.emissivity * Te**3)
    assert -slope * tau0 == pytest.approx(1.0, rel=0.01)


def test_T1_and_T2_relax_with_tau1():
    """T0 held at T0_eq (initial = root = T0_eq, so T0 stays uniform), sun on at t = 0, T2(0) = 1 K:
    at the tip T1(t) = T1_eq (1 - exp(-t/tau1)) and T2(t) = exp(-t/tau1), tau1 = rho c/(k_phi/R^2 +
    4 sigma eps T0^3/h) = 20.87 s.  Fixed 0.05 s steps (a h = 2.4e-3): Wilson's decay rate is too fast by
    0.38 (a h)^2 = 2.2e-6 relative (amplification matrix), so the T1 error peaks near
    T1_eq * 2.2e-6 * max(s e^-s) = 7e-6 K (measured 6.6e-6; tolerance 2e-5 K; T2: 7.7e-7, tolerance 2e-5 K);
    the fitted time constant agrees within 1e-5 relative (measured 2e-6).
    """
    n, L = 20, 7.5
    S = 1350.0
    Te = T0_equilibrium(BASE, S)
    cfg = ThermalConfig(elements=n, initial_length=L, initial_temperature=Te, root_temperature=Te,
                        initial_T2=1.0, max_time_step=0.05, temperature_tolerance=math.inf)
    model = TubeHeat(cfg)
    inputs = ThermalInputs(straight(n), L, 0.0)
    state, times, T1, T2 = model.initial_state(), [], [], []
    for t in np.arange(5.0, 100.01, 5.0):
        state = model.advance(state, t, inputs)
        times.append(t)
        T1.append(state.T1[-1])
        T2.append(state.T2[-1])
    times, T1, T2 = map(np.array, (times, T1, T2))
    tau, T1e = tau1(cfg, Te), T1_equilibrium(cfg, S, Te)
    assert np.abs(state.T0 - Te).max() < 1e-9
    assert np.abs(T1 - T1e * (1 - np.exp(-times / tau))).max() < 2e-5
    assert np.abs(T2 - np.exp(-times / tau)).max() < 2e-5
    fitted = -1.0 / np.polyfit(times, np.log(1.0 - T1 / T1e), 1)[0]
    assert fitted == pytest.approx(tau, rel=1e-5)


# ------------------------------------------------------------------------------------- Wilson-theta
def wilson_amplification(z, theta):
    """Amplification matrix of (y, h y') for y' = -a y, z = a h, derived from the scheme's three lines."""
    A = np.zeros((2, 2))
    for j, (y, u) in enumerate(np.eye(2)):
        y_theta = (y + theta * u / 2) / (1 + theta * z / 2)  # trapezoid over theta h, collocation at t_theta
        u_theta = -z * y_theta
        A[:, j] = (y + u + (u_theta - u) / (2 * theta), u + (u_theta - u) / theta)
    return A


@pytest.mark.parametrize("z", [0.2, 5.0])
def test_wilson_step_reproduces_the_scalar_amplification(z):
    """T2 far from the root obeys T2' = -T2/tau1 exactly (no load, uniform): the kernel's T2 sequence must be
    A^k (1, -z) with the amplification matrix A of the scheme (consistent start: h T2' = -z T2).  This checks
    the implementation against the stated scheme (to 1e-10) and the scheme's theory: spectral radius < 1 and
    (theta-1)/theta for z -> infinity (rho_infinity = 0.2857 for theta = 1.4).
    """
    n, L, theta = 20, 7.5, 1.4
    Te = T0_equilibrium(BASE, 1350.0)
    h = z * tau1(BASE, Te)
    cfg = ThermalConfig(elements=n, initial_length=L, initial_temperature=Te, root_temperature=Te,
                        initial_T2=1.0, theta=theta, max_time_step=h, temperature_tolerance=math.inf)
    model = TubeHeat(cfg)
    state = model.initial_state()
    A = wilson_amplification(z, theta)
    v = np.array([1.0, -z])
    for k in range(1, 9):
        state = model.advance(state, k * h, ThermalInputs(straight(n), L, 0.0))
        v = A @ v
        assert state.T2[-1] == pytest.approx(v[0], abs=1e-10)
    assert np.abs(np.linalg.eigvals(A)).max() < 1.0
    rho_inf = np.abs(np.linalg.eigvals(wilson_amplification(1e9, theta))).max()
    assert rho_inf == pytest.approx((theta - 1) / theta, rel=1e-6)


def test_wilson_theta_is_second_order():
    """Deploying boom (2 m -> 6 m at 0.1 m/s over 40 s, n = 10, beta = 30 deg, sun on at t = 0): the error
    of T0 and T1 at t = 40 s against a 1/256 s reference, for fixed steps 1, 1/2, 1/4, 1/8 s.  Theory:
    Wilson-theta (with rates made consistent at the start) is second order; the fitted slope of log(error)
    vs log(dt) must be 2 within 0.15 (measured 1.97 for T0, 1.98 for T1; at dt >= 2 s, a h >= 0.1 for T1,
    the fit drifts to 1.8-1.9: pre-asymptotic).
    """
    def final(dt):
        cfg = ThermalConfig(elements=10, initial_length=2.0, incidence=math.radians(30), max_time_step=dt,
                            temperature_tolerance=math.inf)
        model = TubeHeat(cfg)
        return model.advance(model.initial_state(), 40.0, ThermalInputs(straight(10), 2.0, 0.1))

    ref = final(1.0 / 256)
    dts = np.array([1.0, 0.5, 0.25, 0.125])
    states = [final(dt) for dt in dts]
    e0 = [np.abs(s.T0 - ref.T0).max() for s in states]
    e1 = [np.abs(s.T1 - ref.T1).max() for s in states]
    assert np.polyfit(np.log(dts), np.log(e0), 1)[0] == pytest.approx(2.0, abs=0.15)
    assert np.polyfit(np.log(dts), np.log(e1), 1)[0] == pytest.approx(2.0, abs=0.15)


def test_second_order_with_inputs_that_change_every_advance():
    """Inputs are held over an advance, so with a varying deployment speed they jump at every communication
    point; the kernel then corrects the carried rates by C_T^-1 times the jump of the right-hand side.
    Problem: L(t) = 2 + 0.01 t^2/2 m (0.01 m/s2, up to the paper's 0.2 m/s at 20 s), beta = 30 deg, n = 10;
    one advance per dt with L_dot held at its midpoint value (exact L at every communication point), fixed
    sub-steps of dt.  Reference: dt = 1/128 s.  Both the midpoint hold and Wilson-theta are second order, so the fitted
    slope of log(error) vs log(dt) for dt = 1, 1/2, 1/4, 1/8 s must be 2 within 0.2 (measured 1.97 for T0,
    1.91 for T1; without the rate correction it is 1.11: first order).
    """
    def final(dt):
        n = 10
        model = TubeHeat(ThermalConfig(elements=n, initial_length=2.0, incidence=math.radians(30),
                                       max_time_step=dt, temperature_tolerance=math.inf))
        state = model.initial_state()
        for k in range(int(round(20.0 / dt))):
            t = k * dt
            state = model.advance(state, t + dt, ThermalInputs(straight(n), 2.0 + 0.005 * t**2, 0.01 * (t + dt / 2)))
        return state

    ref = final(1.0 / 128)
    dts = np.array([1.0, 0.5, 0.25, 0.125])
    states = [final(dt) for dt in dts]
    for field in ("T0", "T1"):
        errors = [np.abs(getattr(s, field) - getattr(ref, field)).max() for s in states]
        assert np.polyfit(np.log(dts), np.log(errors), 1)[0] == pytest.approx(2.0, abs=0.2)


def test_large_steps_at_ten_times_the_flux_stay_positive_and_monotone():
    """7.5 m tube, n = 10, S0 = 13500 W/m2 (10 x), advances of 100 s with max_time_step = 100 s, 6000 s.

    With the step control (tolerance 0.05 K) every node's T0 rises monotonically to T0_eq = 734.8 K (any
    reversal bounded by the per-sub-step tolerance 0.05 K, measured 1.6e-3 K), stays positive, ends within
    0.01 K of T0_eq; the tip T1 rises, then falls monotonically (its equilibrium drops as T0 rises), within
    the same bound (measured 1.4e-4 K).  11400 sub-steps in all.  Without control (one raw 100 s Wilson
    step per advance, a h = 4.6 for T1) Newton still converges and T0 stays positive, but T1 overshoots
    its later maximum, as the scheme's complex amplification predicts (test above; measured T1 peak 181 K
    vs 82.7 K, T0 reversals of 3.8 K): that is why the control exists.
    """
    n, L = 10, 7.5
    inputs = ThermalInputs(straight(n), L, 0.0)
    histories = {}
    for tol in (0.05, math.inf):
        cfg = ThermalConfig(elements=n, initial_length=L, solar_flux=13500.0, max_time_step=100.0,
                            temperature_tolerance=tol)
        model = TubeHeat(cfg)
        state = model.initial_state()
        T0s, T1s = [state.T0], [state.T1]
        for k in range(1, 61):
            state = model.advance(state, 100.0 * k, inputs)
            T0s.append(state.T0)
            T1s.append(state.T1)
        histories[tol] = np.array(T0s), np.array(T1s)
        assert np.array(T0s).min() > 0.0
    T0s, T1s = histories[0.05]
    Te = T0_equilibrium(ThermalConfig(solar_flux=13500.0), 13500.0)
    assert np.diff(T0s[:, 1:], axis=0).min() >= -0.05
    assert abs(T0s[-1, -1] - Te) < 0.01
    tip = T1s[:, -1]
    peak = int(np.argmax(tip))
    assert np.diff(tip[:peak + 1]).min() >= -0.05 and np.diff(tip[peak:]).max() <= 0.05
    raw_T1 = histories[math.inf][1][:, -1]
    assert raw_T1.max() > 1.5 * tip.max()


# ------------------------------------------------------------------------------------- moving mesh
def test_uniform_temperature_stays_uniform_while_deploying_and_retracting():
    """No heating (solar_flux 0) and no radiation (emissivity 0), T = 290 K everywhere including the root:
    Eq. (37) reduces to C_T T0' + (K_x + K_c) T0 = 0 and K_x 1 = K_c 1 = 0, so T0 stays 290 K exactly
    while the boom deploys 0.1 -> 7.5 m and retracts to 1 m; checked to round-off (1e-10 K)."""
    n = 10
    cfg = ThermalConfig(elements=n, solar_flux=0.0, emissivity=0.0)
    model = TubeHeat(cfg)
    state = model.initial_state()
    L, t = 0.1, 0.0
    for rate, duration in ((0.2, 37.0), (-0.5, 13.0)):
        for _ in range(int(duration / 0.5)):
            state = model.advance(state, t + 0.5, ThermalInputs(straight(n), L, rate))
            t, L = t + 0.5, L + 0.5 * rate
            assert np.abs(state.T0 - 290.0).max() < 1e-10
    assert state.boom_length == pytest.approx(1.0)


def paper_speed(t):
    """Fig. 5 deployment speed [m/s]: +0.1 m/s2 to 2 s, 0.2 m/s to 37 s, -0.1 m/s2 to 39 s, then 0."""
    if t < 2.0:
        return 0.1 * t
    if t < 37.0:
        return 0.2
    if t < 39.0:
        return 0.2 - 0.1 * (t - 37.0)
    return 0.0


def test_energy_balance_over_the_paper_deployment():
    """Fig. 5 deployment 0.1 -> 7.5 m under beta = 0 sunlight, n = 10, 50 s, communication step 0.05 s
    (length rate = the Fig. 5 speed at each step's midpoint; each step starts at the kernel's own length).

    Balance (module docstring): with E' = int rho c A (T0 - T_root) dx, dE'/dt = P_abs - P_rad + P_root;
    material entering at T_root adds rho c A T_root L_dot to int rho c A T0 dx but nothing to E'.  The
    powers jump with the inputs at communication points, so each step's start value is read after a
    zero-length advance with the new inputs.  The stored-energy change must match the trapezoidal time
    integral of the powers within 0.1 % of the absorbed energy (measured 2e-7; 4e-9 at dt = 0.025 s).
    """
    n, dt = 10, 0.05
    model = TubeHeat(ThermalConfig(elements=n))
    state = model.initial_state()
    E0 = model.outputs(state)["stored_energy"]
    net = absorbed = 0.0

    def powers(out):
        return out["absorbed_power"] - out["radiated_power"] + out["root_heat_flow"], out["absorbed_power"]

    for k in range(int(50.0 / dt)):
        t = k * dt
        inputs = ThermalInputs(straight(n), state.boom_length, paper_speed(t + 0.5 * dt))
        start = powers(model.outputs(model.advance(state, state.t, inputs)))
        state = model.advance(state, t + dt, inputs)
        end = powers(model.outputs(state))
        net += 0.5 * dt * (start[0] + end[0])
        absorbed += 0.5 * dt * (start[1] + end[1])
    assert state.boom_length == pytest.approx(7.5, rel=1e-12)
    assert abs(model.outputs(state)["stored_energy"] - E0 - net) < 1e-3 * absorbed


# ------------------------------------------------------------------------------------- boundary layers
def steady_state(cfg, L, t_end):
    model = TubeHeat(cfg)
    state = model.advance(model.initial_state(), t_end, ThermalInputs(straight(cfg.elements), L, 0.0))
    return model, state


def test_T0_boundary_layer_at_the_fixed_root():
    """Steady T0 near the 290 K root (beta = 0, T0_eq = 413.19 K), tube 0.6 m, meshes l = 10, 5, 2.5 mm.

    Exact: the first integral k_x/2 T0'^2 = F0(T0) - F0(T0_eq) (module docstring), integrated from T0(0) = 290 K
    (solve_ivp, rtol 1e-12).  Linear elements with lumped radiation converge as l^2: fitted order 2 +- 0.2;
    measured 2.00; finest-mesh error (x <= 0.3 m) measured 3.4e-3 K: bound 0.01 K (the linearised estimate,
    as for T1 below with a = 0: |m/mu - 1| = (l/lambda0)^2/24 = 1.6e-4, times 123 K/e, is 7e-3 K).  Tail: T0_eq - T0 ~
    exp(-x/lambda0), lambda0 = sqrt(k_x h/(4 sigma eps T0_eq^3)) = 40.25 mm, fitted on 0.2 < x < 0.35 m
    (|dev| < 0.94 K: nonlinear correction to the local rate ~ 3 dev/(2 T0_eq) < 0.35 %; discretisation
    (l/lambda0)^2/24 = 1.6e-4) on the finest mesh: within 0.5 % (measured 0.04 %).
    """
    L = 0.6
    Te = T0_equilibrium(BASE, 1350.0)
    sig_eps_h = SIG * BASE.emissivity / BASE.thickness
    k = BASE.conductivity_axial
    F0 = lambda T: sig_eps_h * (T**5 / 5 - Te**4 * T)
    exact = solve_ivp(lambda x, T: [math.sqrt(max(0.0, 2 * (F0(T[0]) - F0(Te)) / k))], [0, L], [290.0],
                      rtol=1e-12, atol=1e-12, dense_output=True)
    errors, hs = [], []
    for n in (60, 120, 240):
        _, state = steady_state(ThermalConfig(elements=n, initial_length=L, max_time_step=200.0,
                                              temperature_tolerance=1.0), L, 20000.0)
        assert np.abs(state.T0_dot).max() < 1e-9  # steady
        x = np.linspace(0.0, L, n + 1)
        near = x <= 0.3
        errors.append(np.abs(state.T0 - exact.sol(x)[0])[near].max())
        hs.append(L / n)
    assert np.polyfit(np.log(hs), np.log(errors), 1)[0] == pytest.approx(2.0, abs=0.2)
    assert errors[-1] < 0.01
    tail = (x > 0.2) & (x < 0.35)
    lam_fit = -1.0 / np.polyfit(x[tail], np.log(Te - state.T0[tail]), 1)[0]
    lam0 = math.sqrt(k * BASE.thickness / (4 * SIG * BASE.emissivity * Te**3))
    assert lam_fit == pytest.approx(lam0, rel=0.005)


def test_T1_boundary_layer_at_the_fixed_root():
    """Steady T1 with T0 uniform at T0_eq (root held at T0_eq): exact T1 = T1_eq (1 - exp(-x/lambda1)),
    lambda1 = sqrt(k_x/(k_phi/R^2 + 4 sigma eps T0_eq^3/h)) = 9.27 mm.  Tube 0.15 m, meshes l = 5, 2.5,
    1.25 mm: fitted order 2 +- 0.2 (measured errors 0.035, 0.0086, 0.0021 K).  Finest-mesh bound 0.005 K: the
    discrete solution is exp(-m x) with (node equation with consistent K_phi, lumped 4 K_r)
    m/mu - 1 = (l/lambda1)^2 (a/(12(a+b)) - 1/24) = 6.8e-4 (a = k_phi/R^2, b = 4 sigma eps T0^3/h), giving an
    error near T1_eq max(s e^-s) 6.8e-4 = 2.2e-3 K.
    """
    L = 0.15
    Te = T0_equilibrium(BASE, 1350.0)
    lam1 = math.sqrt(BASE.conductivity_axial / T1_sink(BASE, Te))
    T1e = T1_equilibrium(BASE, 1350.0, Te)
    errors, hs = [], []
    for n in (30, 60, 120):
        _, state = steady_state(ThermalConfig(elements=n, initial_length=L, initial_temperature=Te,
                                              root_temperature=Te, max_time_step=200.0,
                                              temperature_tolerance=1.0), L, 3000.0)
        x = np.linspace(0.0, L, n + 1)
        near = x <= 0.08
        errors.append(np.abs(state.T1 - T1e * (1 - np.exp(-x / lam1)))[near].max())
        hs.append(L / n)
    assert np.polyfit(np.log(hs), np.log(errors), 1)[0] == pytest.approx(2.0, abs=0.2)
    assert errors[-1] < 0.005


# ------------------------------------------------------------------------------------- sub-stepping
def test_substepping_lands_exactly_and_handles_edge_cases():
    """advance lands exactly on t_end (incl. a 1e-15 s remainder and a zero-length call), never takes a
    sub-step longer than max_time_step (counted: ceil(T/max) <= substeps), splits at sun_on_time (the same
    result as two advances split there, to 1e-12 K), gives the sunless solution before it, returns a new
    state without touching the old one, and (10 x flux, tolerance 0.05 K) changes no temperature by more
    than substeps * 0.05 K per advance."""
    n, L = 6, 2.0
    inputs = ThermalInputs(straight(n), L, 0.0)
    model = TubeHeat(ThermalConfig(elements=n, initial_length=L, max_time_step=0.3))
    s0 = model.initial_state()
    T0_before = s0.T0.copy()
    s1 = model.advance(s0, 10.0, inputs)
    assert s1.t == 10.0 and s1.substeps >= math.ceil(10.0 / 0.3)
    assert np.array_equal(s0.T0, T0_before) and s0.t == 0.0
    s2 = model.advance(s1, 10.0 + 1e-15, inputs)
    assert s2.t == 10.0 + 1e-15 and np.abs(s2.T0 - s1.T0).max() < 1e-12
    s3 = model.advance(s2, s2.t, inputs)
    assert s3.t == s2.t and np.array_equal(s3.T0, s2.T0) and s3.substeps == 0
    fixed = dict(elements=n, initial_length=L, max_time_step=0.1, temperature_tolerance=math.inf)
    late = TubeHeat(ThermalConfig(sun_on_time=5.35, **fixed))
    whole = late.advance(late.initial_state(), 10.0, inputs)
    split = late.advance(late.advance(late.initial_state(), 5.35, inputs), 10.0, inputs)
    assert np.abs(whole.T0 - split.T0).max() < 1e-12 and np.abs(whole.T1 - split.T1).max() < 1e-12
    dark = TubeHeat(ThermalConfig(solar_flux=0.0, **fixed))
    before = late.advance(late.initial_state(), 5.35, inputs)
    assert np.abs(before.T0 - dark.advance(dark.initial_state(), 5.35, inputs).T0).max() < 1e-12
    assert np.array_equal(before.T1, np.zeros(n + 1))
    assert whole.T1[-1] > 0.0
    # the control's contract: no sub-step changes a temperature by more than temperature_tolerance
    hot = TubeHeat(ThermalConfig(elements=n, initial_length=L, solar_flux=13500.0, temperature_tolerance=0.05))
    state = hot.initial_state()
    for t in (1.0, 2.0, 3.0):
        new = hot.advance(state, t, inputs)
        change = max(np.abs(new.T0 - state.T0).max(), np.abs(new.T1 - state.T1).max())
        assert new.substeps > 1 and change <= 0.05 * new.substeps
        state = new


def test_state_pickles_and_restores_exactly():
    """The FMU saves the state whole: a pickled and restored state advances to bit-identical results."""
    model = TubeHeat(ThermalConfig(elements=5, initial_length=1.0))
    inputs = ThermalInputs(straight(5), 1.0, 0.1)
    state = model.advance(model.initial_state(), 3.0, inputs)
    copy = pickle.loads(pickle.dumps(state))
    assert isinstance(copy, ThermalState)
    a, b = model.advance(state, 7.0, inputs), model.advance(copy, 7.0, inputs)
    assert np.array_equal(a.T0, b.T0) and np.array_equal(a.T1, b.T1) and a.next_step == b.next_step


def test_newton_failure_raises_thermal_solver_error():
    """A poisoned state (T0 = NaN) cannot be integrated at any step: ThermalSolverError, not a silent NaN."""
    model = TubeHeat(ThermalConfig(elements=3, initial_length=1.0))
    state = model.initial_state()
    state.T0 = np.array([290.0, np.nan, 290.0, 290.0])
    with pytest.raises(ThermalSolverError, match="sub-step fell below"):
        model.advance(state, 1.0, ThermalInputs(straight(3), 1.0, 0.0))


# ------------------------------------------------------------------------------------- thermal flutter
E, ALPHA_T, L_BOOM, M_TIP = 152.18e9, 1.69e-5, 7.5, 1.5  # Table 1, section 3 (Fig. 4 case)
EI = E * math.pi * BASE.radius**3 * BASE.thickness
MODE = dict(phi_d=lambda x: 3 * x / L_BOOM**2 * (1 - x / (2 * L_BOOM)),  # phi = (x/L)^2 (3 - x/L)/2
            phi_dd=lambda x: 3 / L_BOOM**2 * (1 - x / L_BOOM))
M_MODE = 33 / 140 * BASE.density * 2 * math.pi * BASE.radius * BASE.thickness * L_BOOM + M_TIP
K_MODE = 3 * EI / L_BOOM**3


def one_mode_growth_rate(beta, dS_dslope):
    """Largest real part of the eigenvalues of the linear (q, q', p) system of the module docstring.

    M q'' + K q + c p = 0, tau1 p' = q - p, c = (EI alpha_T/(2R)) g dS/dw' phi'(L)^2, where dS/dw' is the
    kernel's own sensitivity of S to the slope and g = T1_eq per unit S.
    """
    S = BASE.solar_flux * math.cos(beta)
    Te = T0_equilibrium(BASE, S)
    g = BASE.absorptivity / (2 * BASE.thickness) / T1_sink(BASE, Te)
    c = EI * ALPHA_T / (2 * BASE.radius) * g * dS_dslope * MODE["phi_d"](L_BOOM) ** 2
    tau = tau1(BASE, Te)
    A = np.array([[0, 1, 0], [-K_MODE / M_MODE, 0, -c / M_MODE], [1 / tau, 0, -1 / tau]])
    return np.linalg.eigvals(A).real.max(), c, tau


def slope_sensitivity(beta):
    """dS/dw' of the kernel at the straight boom (central difference in the slope, exact for linear S)."""
    model = TubeHeat(ThermalConfig(elements=1, incidence=beta))
    rz = lambda w: np.array([[-w, 0.0, 1.0]] * 2)
    return (model.solar_load(rz(1e-4), 1.0)[0][0] - model.solar_load(rz(-1e-4), 1.0)[0][0]) / 2e-4


def test_one_mode_model_predicts_flutter_for_positive_incidence():
    """Module docstring derivation: the (q, q', p) system is unstable iff c > 0 (Routh-Hurwitz), i.e. iff the
    kernel's dS/dw' > 0.  For the 7.5 m tube with 1.5 kg tip mass (period 10.5 s) at beta = +80 deg the growth
    rate is positive (~ +1.0e-3 1/s) and at -80 deg negative (~ -1.0e-3 1/s); the small-coupling formula
    c tau1/(2M(1 + omega^2 tau1^2)) gives the same within 2 %."""
    omega = math.sqrt(K_MODE / M_MODE)
    assert 2 * math.pi / omega == pytest.approx(10.5, abs=0.05)
    for sign in (+1, -1):
        beta = sign * math.radians(80)
        dS = slope_sensitivity(beta)
        assert np.sign(dS) == sign
        rate, c, tau = one_mode_growth_rate(beta, dS)
        assert np.sign(rate) == sign
        assert rate == pytest.approx(c * tau / (2 * M_MODE * (1 + omega**2 * tau**2)), rel=0.02)


def coupled_one_mode_growth(beta, dt, n=10, t_end=900.0):
    """Growth rate of the tip-mode amplitude when the kernel is coupled to the one-mode cantilever.

    Newmark average acceleration (no numerical damping) for M q'' + K q = -(EI alpha_T/R) int T1 phi'' dx
    (Simpson per element, exact for the linear T1 times linear phi''), the kernel advanced with r_z from the
    mid-step deflection, two fixed-point passes per step (second-order coupling).  Thermal start at
    equilibrium (T0 = T0_eq including the root, T1 = T1_eq): the sudden thermal moment kicks the mode;
    growth from the peak-to-peak amplitude per half period after 150 s.
    """
    S = BASE.solar_flux * math.cos(beta)
    Te = T0_equilibrium(BASE, S)
    cfg = ThermalConfig(elements=n, initial_length=L_BOOM, incidence=beta, initial_temperature=Te,
                        root_temperature=Te, initial_T1=T1_equilibrium(BASE, S, Te), max_time_step=dt)
    model = TubeHeat(cfg)
    x = np.linspace(0.0, L_BOOM, n + 1)
    xm, l = 0.5 * (x[1:] + x[:-1]), L_BOOM / n
    dd, ddm, d1 = MODE["phi_dd"](x), MODE["phi_dd"](xm), MODE["phi_d"](x)

    def force(T1):
        f, fm = T1 * dd, 0.5 * (T1[1:] + T1[:-1]) * ddm
        return -(EI * ALPHA_T / BASE.radius) * np.sum(l / 6 * (f[:-1] + 4 * fm + f[1:]))

    def slopes(q):
        rz = np.column_stack((-q * d1, np.zeros(n + 1), np.ones(n + 1)))
        return rz / np.linalg.norm(rz, axis=1)[:, None]

    state = model.initial_state()
    q, v = 0.0, 0.0
    a = (force(state.T1) - K_MODE * q) / M_MODE
    qs = [q]
    for k in range(int(round(t_end / dt))):
        q_mid = q + 0.5 * dt * v
        for _ in range(2):
            new = model.advance(state, (k + 1) * dt, ThermalInputs(slopes(q_mid), L_BOOM, 0.0))
            a1 = (force(new.T1) - K_MODE * (q + dt * v + dt**2 / 4 * a)) / (M_MODE + K_MODE * dt**2 / 4)
            q1 = q + dt * v + dt**2 / 4 * (a + a1)
            q_mid = 0.5 * (q + q1)
        v, q, a, state = v + dt / 2 * (a + a1), q1, a1, new
        qs.append(q)
    t, qs = np.arange(len(qs)) * dt, np.array(qs)
    ext = np.sort(np.concatenate((argrelextrema(qs, np.greater)[0], argrelextrema(qs, np.less)[0])))
    p2p = np.abs(np.diff(qs[ext]))
    tm = 0.5 * (t[ext][1:] + t[ext][:-1])
    keep = tm > 150.0
    return np.polyfit(tm[keep], np.log(p2p[keep]), 1)[0]


def test_kernel_coupled_to_one_mode_beam_flutters_only_for_positive_incidence():
    """The kernel itself (not only the 3x3 model) feeds energy into the first bending mode at +80 deg and
    takes it out at -80 deg.  The coupled growth rate converges in dt at second order (measured ratios to
    the 3x3 prediction 0.922/0.919 at dt = 1 s and 0.983/0.979 at 0.5 s); the Richardson extrapolation
    (4 r(0.5) - r(1))/3 must match the 3x3 prediction within 2 % (measured +0.26 % and -0.06 %; remaining
    differences: n = 10 linear T1 near the root, T0 responding to S, |r_z| normalisation, each < 1 %)."""
    for sign in (+1, -1):
        beta = sign * math.radians(80)
        predicted = one_mode_growth_rate(beta, slope_sensitivity(beta))[0]
        coarse, fine = coupled_one_mode_growth(beta, 1.0), coupled_one_mode_growth(beta, 0.5)
        assert np.sign(coarse) == np.sign(fine) == sign
        assert (4 * fine - coarse) / 3 == pytest.approx(predicted, rel=0.02)


def test_work_budget_stops_advance_with_the_state_unchanged():
    """max_attempts bounds one advance call (the FMU's hang guard): 10 s with sub-steps of at most
    solver.thermal_max_step = 0.1 s needs >= 100 attempts, so a budget of 5 raises ThermalWorkBudgetError naming
    it; the same call with a budget of 1000 reaches 10 s."""
    from fmus.thermal.tube_heat import ThermalWorkBudgetError

    model = TubeHeat(ThermalConfig(elements=4, initial_length=1.0, max_time_step=0.1))
    state = model.initial_state()
    inputs = ThermalInputs(straight(4), 1.0, 0.0)
    with pytest.raises(ThermalWorkBudgetError, match="5 sub-step attempts"):
        model.advance(state, 10.0, inputs, max_attempts=5)
    assert state.t == 0.0
    assert model.advance(state, 10.0, inputs, max_attempts=1000).t == pytest.approx(10.0, abs=1e-12)
