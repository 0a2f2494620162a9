"""Tests of the generalized-alpha index-3 DAE integrator (fmus/structural/generalized_alpha.py).

Small problems implementing the DAEProblem protocol are defined here: a linear oscillator, a planar pendulum
in Cartesian coordinates (exact solution from Jacobi elliptic functions), a bead on a rotating wire
(rheonomic constraint, exact solution in cosh/sinh) and a stiffening sinh spring that defeats Newton at large
steps.
"""
import pickle

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.special import ellipj, ellipk

from fmus.structural.generalized_alpha import AlphaState, GeneralizedAlpha, NewtonFailure


# ---------------------------------------------------------------------------------------------------------------
# problems (sparse matrices built from (data, indices, indptr): from dense they cost ~0.1 ms per call)
_NO_ROWS = sp.csr_matrix((0, 1))
_ZERO2 = sp.csr_matrix((2, 2))


def _row(values):
    """1 x 2 CSR matrix with the given entries."""
    return sp.csr_matrix((values, np.array([0, 1]), np.array([0, 2])), shape=(1, 2))


class Oscillator:
    """x'' + w^2 x = 0 (m = 1), no constraints."""

    n_coords, n_constraints = 1, 0

    def __init__(self, w):
        self.w = w
        self.M = sp.identity(1, format="csr")
        self.K = sp.csr_matrix([[w * w]])

    def mass(self, t):
        return self.M

    def forces(self, q, v, t, jacobian):
        f = self.w**2 * q
        return (f, self.K, None) if jacobian else (f, None, None)

    def constraints(self, q, t, lam=None):
        return np.zeros(0), _NO_ROWS, None

    def constraint_velocity_rhs(self, q, t):
        return np.zeros(0)

    def constraint_acceleration_rhs(self, q, v, t):
        return np.zeros(0)


G, LEN, TH0 = 9.81, 1.0, 0.5     # pendulum: gravity [m/s2], length [m], amplitude [rad]


class Pendulum:
    """Point mass m = 1 at q = (x, y) in gravity -y, Phi = x^2 + y^2 - L^2 (index 3)."""

    n_coords, n_constraints = 2, 1
    M = sp.identity(2, format="csr")
    f = np.array([0.0, G])

    def mass(self, t):
        return self.M

    def forces(self, q, v, t, jacobian):
        return self.f, None, None

    def constraints(self, q, t, lam=None):
        H = None if lam is None else 2.0 * lam[0] * sp.identity(2, format="csr")
        return np.array([q @ q - LEN**2]), _row(2.0 * q), H

    def constraint_velocity_rhs(self, q, t):
        return np.zeros(1)

    def constraint_acceleration_rhs(self, q, v, t):
        return np.array([-2.0 * v @ v])


def pendulum_exact(t):
    """Exact pendulum released from rest at angle TH0 at t = 0: sin(th/2) = k sn(K - w0 t, k), k = sin(TH0/2).

    Returns q, v, lam with lam = tension / (2L), tension = m g cos th + m L th'^2 (energy: th'^2 = 2g/L (cos th -
    cos TH0)).
    """
    k = np.sin(TH0 / 2.0)
    w0 = np.sqrt(G / LEN)
    sn, cn, dn, _ = ellipj(ellipk(k * k) - w0 * t, k * k)
    th = 2.0 * np.arcsin(k * sn)
    thd = -2.0 * k * w0 * cn * dn / np.sqrt(1.0 - (k * sn) ** 2)
    q = LEN * np.array([np.sin(th), -np.cos(th)])
    v = LEN * thd * np.array([np.cos(th), np.sin(th)])
    lam = (G * np.cos(th) + LEN * thd**2) / (2.0 * LEN)
    return q, v, lam


class BeadOnRotatingWire:
    """Bead (m = 1) on a straight wire through the origin turning at rate W in the plane: rheonomic
    Phi = -x sin(W t) + y cos(W t).  Exact: rho'' = W^2 rho, lam = -2 W rho' (Coriolis force)."""

    n_coords, n_constraints = 2, 1
    W = 1.0
    M = sp.identity(2, format="csr")

    def mass(self, t):
        return self.M

    def forces(self, q, v, t, jacobian):
        return np.zeros(2), None, None

    def constraints(self, q, t, lam=None):
        s, c = np.sin(self.W * t), np.cos(self.W * t)
        return np.array([-q[0] * s + q[1] * c]), _row(np.array([-s, c])), (None if lam is None else _ZERO2)

    def constraint_velocity_rhs(self, q, t):
        s, c = np.sin(self.W * t), np.cos(self.W * t)
        return np.array([self.W * (q[0] * c + q[1] * s)])             # -Phi_t

    def constraint_acceleration_rhs(self, q, v, t):
        s, c = np.sin(self.W * t), np.cos(self.W * t)
        W = self.W                                                     # -2 Phi_qt v - Phi_tt
        return np.array([2.0 * W * (v[0] * c + v[1] * s) - W * W * (q[0] * s - q[1] * c)])

    def exact(self, t, rho0=1.0):
        rho, rhod = rho0 * np.cosh(self.W * t), rho0 * self.W * np.sinh(self.W * t)
        e = np.array([np.cos(self.W * t), np.sin(self.W * t)])
        return rho * e, -2.0 * self.W * rhod


class SinhSpring:
    """x'' + k d sinh(x/d) = 0: stiffening spring; from x0 = 0.5 Newton fails for steps >~ 0.1 s."""

    n_coords, n_constraints = 1, 0
    k, d = 100.0, 0.1
    M = sp.identity(1, format="csr")

    def mass(self, t):
        return self.M

    def forces(self, q, v, t, jacobian):
        f = self.k * self.d * np.sinh(q / self.d)
        return (f, sp.csr_matrix([[self.k * np.cosh(q[0] / self.d)]]), None) if jacobian else (f, None, None)

    def constraints(self, q, t, lam=None):
        return np.zeros(0), _NO_ROWS, None

    def constraint_velocity_rhs(self, q, t):
        return np.zeros(0)

    def constraint_acceleration_rhs(self, q, v, t):
        return np.zeros(0)

    def energy(self, state):
        return 0.5 * state.v[0] ** 2 + self.k * self.d**2 * np.cosh(state.q[0] / self.d)


class StiffAndSoft:
    """Uncoupled: x soft (m = 1, k = 1), y stiff like an ANCF cross-section gradient (m = 1e-9, k = 1e9 plus
    a hardening 1e12 y^3): omega_y h ~ 1e7 at h = 10 ms."""

    n_coords, n_constraints = 2, 0
    M = sp.csr_matrix(np.diag([1.0, 1e-9]))
    k3 = 1e12

    def mass(self, t):
        return self.M

    def forces(self, q, v, t, jacobian):
        f = np.array([q[0], 1e9 * q[1] + self.k3 * q[1] ** 3])
        if jacobian:
            return f, sp.csr_matrix(np.diag([1.0, 1e9 + 3.0 * self.k3 * q[1] ** 2])), None
        return f, None, None

    def constraints(self, q, t, lam=None):
        return np.zeros(0), sp.csr_matrix((0, 2)), None

    def constraint_velocity_rhs(self, q, t):
        return np.zeros(0)

    def constraint_acceleration_rhs(self, q, v, t):
        return np.zeros(0)


def slope(hs, errors):
    """Least-squares slope of log(error) against log(h)."""
    return np.polyfit(np.log(hs), np.log(errors), 1)[0]


# ---------------------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("rho", [0.0, 0.5, 0.8, 1.0])
def test_parameters(rho):
    """Arnold-Bruls coefficients: gamma = 1/2 - alpha_m + alpha_f, beta = (gamma + 1/2)^2/4 (exact identities,
    to 1e-15); rho_inf = 1 gives alpha_m = alpha_f = 1/2, gamma = 1/2, beta = 1/4 (trapezoidal rule)."""
    ga = GeneralizedAlpha(rho)
    assert ga.gamma == pytest.approx(0.5 - ga.alpha_m + ga.alpha_f, abs=1e-15)
    assert ga.beta == pytest.approx(0.25 * (ga.gamma + 0.5) ** 2, abs=1e-15)
    assert ga.order == 2
    if rho == 1.0:
        assert (ga.alpha_m, ga.alpha_f, ga.gamma, ga.beta) == pytest.approx((0.5, 0.5, 0.5, 0.25), abs=1e-15)


def test_bad_parameters_raise():
    """Out-of-range method parameters raise ValueError naming the parameter."""
    with pytest.raises(ValueError, match="rho_inf"):
        GeneralizedAlpha(1.5)
    with pytest.raises(ValueError, match="tol"):
        GeneralizedAlpha(0.8, tol=0.0)


@pytest.mark.parametrize("rho", [0.5, 0.8, 1.0])
def test_oscillator_second_order(rho):
    """x'' + w^2 x = 0, x(0) = 1, x'(0) = 0, w = 2 pi; exact x = cos(w t).  Error of the state
    sqrt(dx^2 + (dv/w)^2) at t = 1 for h = 1/50 ... 1/400; fitted order |p - 2| < 0.1.
    (The error of x alone at t = 1, a maximum of cos, is second order in the phase error and shows p ~ 4:
    measure the whole state.)"""
    w = 2.0 * np.pi
    hs = 1.0 / np.array([50, 100, 200, 400])
    errs = []
    for h in hs:
        ga = GeneralizedAlpha(rho)
        st = ga.initialize(Oscillator(w), 0.0, [1.0], [0.0])
        st, _ = ga.advance(Oscillator(w), st, 1.0, h)
        errs.append(np.hypot(st.q[0] - np.cos(w), (st.v[0] + w * np.sin(w)) / w))
    assert abs(slope(hs, errs) - GeneralizedAlpha.order) < 0.1


@pytest.mark.parametrize("rho", [0.0, 0.5, 0.8])
def test_spectral_radius_at_infinity(rho):
    """One-step map of the oscillator, state (x, h v, h^2 acc) with a = -w^2 x: for w h -> infinity its spectral
    radius is rho_inf (definition of the parameter, Chung & Hulbert 1993).  Measured deviation decays like
    (w h)^(-2/3) (8e-5 at 1e6, 5e-6 at 1e8); at w h = 1e8 it must be < 2e-5."""
    w, h = 1e8, 1.0
    p = Oscillator(w)
    ga = GeneralizedAlpha(rho, tol=1e-13)
    A = np.zeros((3, 3))
    for j in range(3):
        x, v, acc = np.eye(3)[j]
        st = AlphaState(0.0, np.array([x]), np.array([v]), np.array([-w * w * x]), np.array([acc]), np.zeros(0))
        new, _ = ga.step(p, st, h)
        A[:, j] = [new.q[0], new.v[0], new.acc[0]]
    assert max(abs(np.linalg.eigvals(A))) == pytest.approx(rho, abs=2e-5)


def test_pendulum_second_order_in_q_v_and_lam():
    """Pendulum (index 3, Cartesian coordinates), started on the exact solution at t0 = 0.3 s (moving), run
    1 s; exact solution from Jacobi elliptic functions.  Fitted orders over h = 1/100 ... 1/800 of the errors
    at the end in q, v and lam: |p - 2| < 0.1 for q and v, < 0.15 for lam (its start transient ~ n rho^n has
    died out by then, rho_inf = 0.8)."""
    t0 = 0.3
    q0, v0, _ = pendulum_exact(t0)
    qe, ve, le = pendulum_exact(t0 + 1.0)
    hs = 1.0 / np.array([100, 200, 400, 800])
    eq, ev, el = [], [], []
    for h in hs:
        ga = GeneralizedAlpha(0.8)
        st = ga.initialize(Pendulum(), t0, q0, v0)
        st, _ = ga.advance(Pendulum(), st, t0 + 1.0, h)
        eq.append(np.abs(st.q - qe).max())
        ev.append(np.abs(st.v - ve).max())
        el.append(abs(st.lam[0] - le))
    assert abs(slope(hs, eq) - 2.0) < 0.1
    assert abs(slope(hs, ev) - 2.0) < 0.1
    assert abs(slope(hs, el) - 2.0) < 0.15


def test_perturbed_start_removes_the_order_one_lambda_transient():
    """Pendulum from the exact moving state at t0 = 0.3 s; max |lam error| over the first 0.15 s.
    Consistent start (acc_0 = a_0, exact v_0): O(h) transient, fitted order |p - 1| < 0.15 (Arnold & Bruls).
    Perturbed start (h_start = h: acc_0 shifted by (alpha_m - alpha_f) h q''', v_0 by c2 h^2 q''' in the
    constrained direction, derived in the module docstring): order >= 1.8 and at least 20 x smaller errors
    at every h."""
    t0 = 0.3
    q0, v0, _ = pendulum_exact(t0)
    hs = 1.0 / np.array([100, 200, 400, 800])
    e_plain, e_pert = [], []
    for h in hs:
        for h_start, out in ((None, e_plain), (h, e_pert)):
            ga = GeneralizedAlpha(0.8)
            st = ga.initialize(Pendulum(), t0, q0, v0, h_start=h_start)
            err = 0.0
            for _ in range(int(round(0.15 / h))):
                st, _ = ga.step(Pendulum(), st, h)
                err = max(err, abs(st.lam[0] - pendulum_exact(st.t)[2]))
            out.append(err)
    assert abs(slope(hs, e_plain) - 1.0) < 0.15
    assert slope(hs, e_pert) > 1.8
    assert np.all(np.array(e_pert) * 20.0 < np.array(e_plain))


def test_rheonomic_constraint_second_order():
    """Bead on a wire turning at W = 1 rad/s (rheonomic constraint), rho(0) = 1, rho'(0) = 0: exact
    rho = cosh(W t), lam = -2 W rho'.  Errors at t = 1 s for h = 1/50 ... 1/400 with the perturbed start: fitted
    order |p - 2| < 0.1 in q and < 0.15 in lam; every accepted step satisfies |Phi| <= tol (1 + |q|)."""
    p = BeadOnRotatingWire()
    hs = 1.0 / np.array([50, 100, 200, 400])
    eq, el = [], []
    for h in hs:
        ga = GeneralizedAlpha(0.8)
        st = ga.initialize(p, 0.0, [1.0, 0.0], [0.0, 0.0], h_start=h)
        st, stats = ga.advance(p, st, 1.0, h)
        qe, le = p.exact(1.0)
        eq.append(np.abs(st.q - qe).max())
        el.append(abs(st.lam[0] - le))
        assert stats.max_constraint_norm <= ga.tol * (1.0 + np.abs(st.q).max())
    assert abs(slope(hs, eq) - 2.0) < 0.1
    assert abs(slope(hs, el) - 2.0) < 0.15


def test_constraint_residual_stays_at_tolerance_over_long_run():
    """10^4 steps (h = 1 ms, 10 s, ~16 swings) of the pendulum: |Phi| <= tol (1 + |q|) = 2e-10 m^2 at every
    accepted step (AdvanceStats.max_constraint_norm) and when recomputed at the end; no rejected step.  The
    index-3 formulation enforces Phi = 0 at every step, so there is no drift."""
    p = Pendulum()
    ga = GeneralizedAlpha(0.8)
    st = ga.initialize(p, 0.0, [LEN * np.sin(TH0), -LEN * np.cos(TH0)], [0.0, 0.0])
    st, stats = ga.advance(p, st, 10.0, 1e-3)
    limit = ga.tol * (1.0 + LEN)
    assert stats.steps == 10000 and stats.rejected == 0
    assert stats.max_constraint_norm <= limit
    assert abs(p.constraints(st.q, st.t)[0][0]) <= limit
    assert st.t == 10.0


def test_modified_newton_reuses_one_factorisation_on_linear_problem():
    """Linear oscillator at fixed h: the iteration matrix is exact and constant, so modified Newton factors
    once for 400 steps; full Newton factors at every iteration (counts are exact)."""
    ga = GeneralizedAlpha(0.8)
    st = ga.initialize(Oscillator(2.0 * np.pi), 0.0, [1.0], [0.0])
    _, stats = ga.advance(Oscillator(2.0 * np.pi), st, 1.0, 1.0 / 400)
    assert stats.factorizations == 1
    full = GeneralizedAlpha(0.8, modified_newton=False)
    st = full.initialize(Oscillator(2.0 * np.pi), 0.0, [1.0], [0.0])
    _, stats = full.advance(Oscillator(2.0 * np.pi), st, 1.0, 1.0 / 400)
    assert stats.factorizations == stats.newton_iterations


def test_advance_lands_on_t_end_and_splits_the_remainder():
    """advance(0 -> 0.0105, h = 1e-3): nine steps of 1 ms, then the 1.5 ms remainder as two 0.75 ms steps (no
    0.5 ms sliver); the final time equals t_end exactly.  A remainder below 1e-9 h only relabels the time."""
    ga = GeneralizedAlpha(0.8)
    st = ga.initialize(Oscillator(1.0), 0.0, [1.0], [0.0])
    st, stats = ga.advance(Oscillator(1.0), st, 0.0105, 1e-3)
    assert st.t == 0.0105
    assert stats.steps == 11
    assert stats.min_step == pytest.approx(0.00075, rel=1e-9)
    snapped, stats = ga.advance(Oscillator(1.0), st, 0.0105 + 1e-15, 1e-3)   # round-off remainder: relabel only
    assert snapped.t == 0.0105 + 1e-15 and stats.steps == 0 and np.array_equal(snapped.q, st.q)


def test_step_rejection_by_halving():
    """Sinh spring from x0 = 0.5: a 0.1 s step fails (Newton does not converge in 15 iterations, or the
    predictor overflows sinh).  advance with h = 0.1 gets through by halving: the rejections are counted and
    listed with their reasons, the smallest accepted step is < h, and the run lands on t_end exactly.  (A
    mechanism test: steps this large are far from accurate for this stiff nonlinear spring.)"""
    p = SinhSpring()
    ga = GeneralizedAlpha(0.8)
    st0 = ga.initialize(p, 0.0, [0.5], [0.0])
    with pytest.raises(NewtonFailure) as exc:
        ga.step(p, st0, 0.1)
    assert not exc.value.info.converged and exc.value.info.iterations >= 1
    with np.errstate(over="ignore"):              # the test problem's sinh overflows in rejected predictors
        st, stats = ga.advance(p, st0, 0.5, 0.1)
    assert stats.rejected >= 1 and len(stats.failures) == stats.rejected
    assert all(reason for (_, _, reason) in stats.failures)
    assert stats.min_step < 0.1
    assert st.t == 0.5


def test_newton_failure_at_h_min_is_reported():
    """The same problem with h = 0.2 s and h_min = 0.1 s: 0.2 and 0.1 fail at t = 0 and 0.05 is below h_min, so
    advance raises NewtonFailure whose message names the time and h_min, and carries t and the reason."""
    p = SinhSpring()
    ga = GeneralizedAlpha(0.8)
    st0 = ga.initialize(p, 0.0, [0.5], [0.0])
    with pytest.raises(NewtonFailure, match=r"t=0 s.*h_min=0.1 s") as exc:
        ga.advance(p, st0, 0.5, 0.2, h_min=0.1)
    assert exc.value.t == 0.0 and exc.value.reason


def test_scaling_keeps_iteration_matrix_conditioned():
    """Pendulum at its start: condition number of the iteration matrix for h = 1e-2 ... 1e-6.
    Scaled (beta h^2 rows, lam_tilde): independent of h (max/min < 1.01) and < 10.
    Unscaled: grows like h^-4 (Schur complement ~ h^2, mass block ~ h^-2): fitted slope -4 +- 0.1.
    With h = 1e-5 the scaled Newton converges in at most two iterations at every step (100 steps).  (The
    unscaled variant also converges here: SuperLU's partial pivoting undoes a pure diagonal scaling; the
    scaling is what keeps the matrix, the equilibration and the tolerances meaningful as h -> 0.)"""
    p = Pendulum()
    hs = np.array([1e-2, 1e-3, 1e-4, 1e-5, 1e-6])
    conds = {}
    for scaled in (True, False):
        ga = GeneralizedAlpha(0.8, scaled=scaled)
        st = ga.initialize(p, 0.0, [LEN * np.sin(TH0), -LEN * np.cos(TH0)], [0.0, 0.0])
        conds[scaled] = [np.linalg.cond(ga.iteration_matrix(p, st, h).toarray()) for h in hs]
    assert max(conds[True]) / min(conds[True]) < 1.01 and max(conds[True]) < 10.0
    assert abs(slope(hs, conds[False]) + 4.0) < 0.1
    ga = GeneralizedAlpha(0.8)
    st = ga.initialize(p, 0.0, [LEN * np.sin(TH0), -LEN * np.cos(TH0)], [0.0, 0.0])
    for _ in range(100):
        st, info = ga.step(p, st, 1e-5)
        assert info.converged and info.iterations <= 2


def test_initialize_projects_velocity_and_rejects_inconsistent_positions():
    """Pendulum at (L sin th0, -L cos th0) with v0 = (1, 1): the minimum-M-norm consistent velocity removes the
    radial component, v = v0 - (v0.e_r) e_r (exact, to 1e-14); a0 and lam0 satisfy M a + f + Phi_q^T lam = 0 and
    Phi_q a = gamma (to 1e-12).  q0 off the circle by 1e-3 raises ValueError naming q0."""
    p = Pendulum()
    q0 = LEN * np.array([np.sin(TH0), -np.cos(TH0)])
    e_r = q0 / LEN
    v0 = np.array([1.0, 1.0])
    st = GeneralizedAlpha(0.8).initialize(p, 0.0, q0, v0)
    np.testing.assert_allclose(st.v, v0 - (v0 @ e_r) * e_r, atol=1e-14)
    _, J, _ = p.constraints(st.q, 0.0)
    np.testing.assert_allclose(st.a + p.f + J.T @ st.lam, 0.0, atol=1e-12)
    assert J @ st.a == pytest.approx(p.constraint_acceleration_rhs(st.q, st.v, 0.0), abs=1e-12)
    with pytest.raises(ValueError, match="q0"):
        GeneralizedAlpha(0.8).initialize(p, 0.0, q0 * 1.001, v0)


def test_state_pickles_and_restart_reproduces_the_run():
    """AlphaState survives pickling unchanged; a fresh integrator continuing from the unpickled state reproduces
    the original integrator's continuation bit for bit once that one has dropped its factorisation cache (the
    cache is the only thing outside the state)."""
    p = Pendulum()
    ga = GeneralizedAlpha(0.8)
    st = ga.initialize(p, 0.0, [LEN * np.sin(TH0), -LEN * np.cos(TH0)], [0.0, 0.0])
    st, _ = ga.advance(p, st, 0.2, 1e-3)
    restored = pickle.loads(pickle.dumps(st))
    for name in ("q", "v", "a", "acc", "lam"):
        assert np.array_equal(getattr(st, name), getattr(restored, name))
    ga.reset_cache()
    a, _ = ga.advance(p, st, 0.3, 1e-3)
    b, _ = GeneralizedAlpha(0.8).advance(p, restored, 0.3, 1e-3)
    assert np.array_equal(a.q, b.q) and np.array_equal(a.lam, b.lam)


class AccelerationExtrapolating(GeneralizedAlpha):
    """Newton started from the linearly extrapolated true acceleration a_{n+1} = a_n + h da/dt (the former
    predictor="extrapolate" option, kept here as the counter-example of the position-only predictor)."""

    def _predict(self, state, h):
        return self._extrapolated(state)


def test_predictor_survives_stiff_initial_imbalance():
    """StiffAndSoft from x = 1, y = 1e-3 at rest: the stiff coordinate starts out of equilibrium with
    a = -1e15 m/s^2 (as an ANCF gradient does after an inconsistent pre-solve).  The default predictor holds
    such a coordinate, so advance(1 s, h = 10 ms) needs no rejection, y stays bounded (|y| <= 1e-3) and the soft
    coordinate equals the 1-DOF oscillator integrated alone with the same steps (the equations are uncoupled,
    so the discrete solutions agree to the Newton tolerance: 1e-9).  An acceleration-extrapolating start
    (AccelerationExtrapolating) moves y by ~h^2 a and Newton fails down to h_min (NewtonFailure)."""
    p = StiffAndSoft()
    ga = GeneralizedAlpha(0.8)
    st, stats = ga.advance(p, ga.initialize(p, 0.0, [1.0, 1e-3], [0.0, 0.0]), 1.0, 1e-2)
    alone = GeneralizedAlpha(0.8)
    ref, _ = alone.advance(Oscillator(1.0), alone.initialize(Oscillator(1.0), 0.0, [1.0], [0.0]), 1.0, 1e-2)
    assert stats.rejected == 0 and stats.steps == 100
    assert abs(st.q[1]) <= 1e-3
    assert abs(st.q[0] - ref.q[0]) < 1e-9
    bad = AccelerationExtrapolating(0.8)
    with pytest.raises(NewtonFailure):
        bad.advance(p, bad.initialize(p, 0.0, [1.0, 1e-3], [0.0, 0.0]), 1.0, 1e-2)


# ---------------------------------------------------------------------------------------------------------------
# adaptive step-size control (GeneralizedAlpha.local_error, advance(tolerance=...))
def _smooth_oscillator_state(ga, w, h, steps):
    """The oscillator x'' + w^2 x = 0 after ``steps`` fixed steps of h from x = 1, v = 0 (start transient gone)."""
    st = ga.initialize(Oscillator(w), 0.0, [1.0], [0.0])
    for _ in range(steps):
        st, _ = ga.step(Oscillator(w), st, h)
    return st


@pytest.mark.parametrize("rho", [0.5, 0.8])
def test_local_error_estimate_matches_the_true_local_error(rho):
    """One step of the oscillator (w = 2 pi, h = 1/200) from a state on the smooth discrete solution (237 steps
    in: the ~n (-rho)^n start transient is below 1e-9, and t = 1.185 s is away from the turning points where
    dddq = -w^2 v vanishes and only O(h^4) is left); the true local error is q_{n+1} minus the exact flow
    of (q_n, v_n) over h (closed form cos/sin).  Expected (module docstring of local_error, Taylor expansion):
    e = c_e h^2 (acc_{n+1} - acc_n) approximates it to O(h^4) against O(h^3), so the ratio is 1 + O(w h)
    (measured 0.98-1.02); tolerance: ratio in [0.9, 1.1]."""
    w, h = 2.0 * np.pi, 1.0 / 200.0
    ga = GeneralizedAlpha(rho)
    st = _smooth_oscillator_state(ga, w, h, 237)
    new, _ = ga.step(Oscillator(w), st, h)
    exact = st.q[0] * np.cos(w * h) + st.v[0] / w * np.sin(w * h)
    estimate = ga.error_coefficient * h * h * (new.acc[0] - st.acc[0])
    assert estimate / (new.q[0] - exact) == pytest.approx(1.0, abs=0.1)
    assert ga.local_error(st, new) == pytest.approx(abs(estimate), rel=1e-12)


def test_adaptive_global_error_follows_the_tolerance():
    """Oscillator w = 2 pi over 0-2 s (exact x = cos w t), adaptive with tolerance 1e-5 ... 1e-8 and h <= 0.1.
    Expected: local error ~ h^3 is held at the tolerance, so h ~ tol^(1/3) and the global error of this
    second-order method ~ h^2 ~ tol^(2/3): fitted slope of log(error) against log(tol) within 2/3 +- 0.12
    (a slope near 1/3 would mean first order); the step count grows like tol^(-1/3) (slope -1/3 +- 0.08);
    every accepted step meets the tolerance (stats.max_error <= 1)."""
    w = 2.0 * np.pi
    tols = np.array([1e-5, 1e-6, 1e-7, 1e-8])
    errs, steps = [], []
    for tol in tols:
        ga = GeneralizedAlpha(0.8)
        st = ga.initialize(Oscillator(w), 0.0, [1.0], [0.0])
        st, stats = ga.advance(Oscillator(w), st, 2.0, 0.1, tolerance=tol)
        assert stats.max_error <= 1.0
        errs.append(np.hypot(st.q[0] - np.cos(2.0 * w), (st.v[0] + w * np.sin(2.0 * w)) / w))
        steps.append(stats.steps)
    assert slope(tols, errs) == pytest.approx(2.0 / 3.0, abs=0.12)
    assert slope(tols, steps) == pytest.approx(-1.0 / 3.0, abs=0.08)


def test_adaptive_steps_shrink_for_a_fast_mode_and_grow_back():
    """x'' + w(t)^2 x = 0, x(0) = 1, x'(0) = 0, with w = w0 exp(-lam t) falling from w0 = 400 to 4 rad/s over
    0-2 s (lam = ln(100)/2), like the first bending mode of the boom deploying from 0.1 m.  Exact solution
    (s = (w0/lam) exp(-lam t) turns the equation into Bessel's of order 0): x = c1 J0(s) + c2 Y0(s),
    x' = lam s (c1 J1(s) + c2 Y1(s)), c1, c2 from the initial values.
    Expected: the local error of a step is e ~ c_e h^3 w^3 x_amp (local_error, dddq ~ w^3 x_amp), so with
    tolerance 1e-6 the steps follow h = (tol / (c_e w^3 x_amp))^(1/3): 4.6e-5 s at the start (x_amp = 1) and
    2.5e-3 s at the end (x_amp = 11.44 exact) -- each within a factor 2.5 (the safety margin 0.8 and the
    growth/shrink limits; measured 1.0 and 2.0); the state at t = 2 s, sqrt(dx^2 + (dv/w)^2), is within 2 %
    of the exact amplitude (measured 2.2 %, 0.50 %, 0.11 % at tolerances 1e-5, 1e-6, 1e-7: the tol^(2/3) of a
    second-order method); fixed steps of 0.05 s (w h = 20 at the start) wreck the fast start (rho_inf = 0.8;
    measured error 580 %): error above 50 %."""
    from scipy.special import j0, j1, y0, y1
    w0, lam = 400.0, np.log(100.0) / 2.0

    class Chirp(Oscillator):
        def forces(self, q, v, t, jacobian):
            k = (w0 * np.exp(-lam * t)) ** 2
            return (k * q, sp.csr_matrix([[k]]), None) if jacobian else (k * q, None, None)

    s0 = w0 / lam
    c1, c2 = np.linalg.solve([[j0(s0), y0(s0)], [j1(s0), y1(s0)]], [1.0, 0.0])
    s2 = s0 * np.exp(-2.0 * lam)
    x_end, v_end = c1 * j0(s2) + c2 * y0(s2), lam * s2 * (c1 * j1(s2) + c2 * y1(s2))
    w_end = w0 * np.exp(-2.0 * lam)
    amp_end = np.hypot(x_end, v_end / w_end)

    def relative_error(st):
        return np.hypot(st.q[0] - x_end, (st.v[0] - v_end) / w_end) / amp_end

    ga = GeneralizedAlpha(0.8)
    st, stats = ga.advance(Chirp(1.0), ga.initialize(Chirp(1.0), 0.0, [1.0], [0.0]), 2.0, 0.05, tolerance=1e-6)

    def h_law(w, amp):
        return (1e-6 / (ga.error_coefficient * w**3 * amp)) ** (1.0 / 3.0)
    assert h_law(w0, 1.0) / 2.5 <= stats.min_step <= 2.5 * h_law(w0, 1.0)
    assert h_law(w_end, amp_end) / 2.5 <= st.h_next <= 2.5 * h_law(w_end, amp_end)
    assert relative_error(st) < 0.02
    fixed = GeneralizedAlpha(0.8)
    st_fixed, _ = fixed.advance(Chirp(1.0), fixed.initialize(Chirp(1.0), 0.0, [1.0], [0.0]), 2.0, 0.05)
    assert relative_error(st_fixed) > 0.5


def test_adaptive_state_survives_copy_and_pickle_and_bad_tolerance_raises():
    """h_next (the controller's proposal) is part of AlphaState: copy() and pickle keep it (a rolled-back FMU
    resumes with the same step); a tolerance <= 0 or nan raises ValueError naming it."""
    ga = GeneralizedAlpha(0.8)
    st = ga.initialize(Oscillator(2.0 * np.pi), 0.0, [1.0], [0.0])
    st, _ = ga.advance(Oscillator(2.0 * np.pi), st, 0.3, 0.1, tolerance=1e-6)
    assert 0.0 < st.h_next <= 0.1
    assert st.copy().h_next == st.h_next
    assert pickle.loads(pickle.dumps(st)).h_next == st.h_next
    for bad in (0.0, -1e-6, float("nan")):
        with pytest.raises(ValueError, match="tolerance"):
            ga.advance(Oscillator(2.0 * np.pi), st, 0.5, 0.1, tolerance=bad)


def test_backward_error_is_checked_once_per_factorisation_unless_it_needed_refinement():
    """generalized_alpha._SolveCheck.  Expected (LU with partial pivoting: |b - A y| <= c eps |L||U||y|, a bound
    set by the factors, not by b; Higham, Accuracy and Stability of Numerical Algorithms, Thm. 9.4): a
    factorisation's first solve is checked, later right-hand sides are not; one whose first solve needed the
    refinement step is refined on every solve.  Checked by counting products with A on a 6 x 6 system whose
    "LU" is exact, and on one whose solver errs by 1e-8 relative (backward error ~1e-8 > 1e-11): there every
    solve must come back refined to round-off (1e-13 relative) and cost two products with A."""
    from fmus.structural import generalized_alpha as ga

    rng = np.random.default_rng(3)
    A0 = rng.normal(size=(6, 6)) + 6.0 * np.eye(6)

    class Counted:
        products = 0

        def __matmul__(self, y):
            Counted.products += 1
            return A0 @ y

    A = Counted()
    normA = float(np.abs(A0).sum(axis=1).max())
    exact = ga._SolveCheck()
    for _ in range(5):
        b = rng.normal(size=6)
        y = exact(lambda r: np.linalg.solve(A0, r), A, normA, b)
        assert np.allclose(A0 @ y, b, rtol=0, atol=1e-12)
    assert Counted.products == 1

    Counted.products = 0
    sloppy = ga._SolveCheck()
    for _ in range(5):
        b = rng.normal(size=6)
        y = sloppy(lambda r: np.linalg.solve(A0, r) * (1.0 + 1e-8), A, normA, b)
        assert np.linalg.norm(A0 @ y - b) <= 1e-13 * np.linalg.norm(b)
    assert Counted.products == 2 * 5
