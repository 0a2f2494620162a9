"""Generalized-alpha integrator for index-3 constrained mechanical systems (paper Eq. 31; Arnold & Bruls 2007).

Solves the differential-algebraic system

    M(t) a + f(q, v, t) + Phi_q(q, t)^T lam = 0,        Phi(q, t) = 0,

where ``f`` collects everything that is not inertia of the generalized accelerations (for the boom:
C(t) v + K(t) q + Q(q, t) - F_ext of Eq. 31).  Rheonomic constraints (a hub spun at a prescribed rate)
are allowed.

One step t_n -> t_{n+1} = t_n + h (THEORY_NOTES (c); Arnold & Bruls 2007, Eqs. 2.6-2.8), with the true
acceleration ``a`` and the auxiliary acceleration ``acc``:

    q_{n+1}   = q_n + h v_n + h^2 (1/2 - beta) acc_n + h^2 beta acc_{n+1}
    v_{n+1}   = v_n + h (1 - gamma) acc_n + h gamma acc_{n+1}
    (1 - alpha_m) acc_{n+1} + alpha_m acc_n = (1 - alpha_f) a_{n+1} + alpha_f a_n
    M(t_{n+1}) a_{n+1} + f(q_{n+1}, v_{n+1}, t_{n+1}) + Phi_q^T lam_{n+1} = 0,   Phi(q_{n+1}, t_{n+1}) = 0

with alpha_m = (2 rho_inf - 1)/(rho_inf + 1), alpha_f = rho_inf/(rho_inf + 1), gamma = 1/2 + alpha_f - alpha_m,
beta = (gamma + 1/2)^2 / 4.  The equilibrium is imposed at t_{n+1}, not at an interpolated time.

Newton on (q_{n+1}, lam_{n+1}) with the scaled iteration matrix of Bottasso, Bauchau & Cardona (2008):
the dynamic rows are multiplied by beta h^2 and the multiplier unknown is lam_tilde = beta h^2 lam, so

    [ (1-alpha_m)/(1-alpha_f) M + gamma h C_t + beta h^2 (K_t + H)   Phi_q^T ] [dq       ]     [ beta h^2 r ]
    [ Phi_q                                                           0      ] [dlam_tilde] = - [ Phi        ]

stays O(1) as h -> 0 (unscaled, its condition number grows like h^-4).  The LU solvers (equilibration,
banded or sparse LU, backward-error check) are in ``saddle_solvers.py``; on the banded fast path with numba
the LU and the Newton loop's vector arithmetic are compiled (``saddle_lu_nb.py``, ``_step_compiled``), the
numpy code (``_step_numpy``) being the reference and the fallback.  For the boom, production runs this class's
``advance`` loop, decision for decision, as one compiled call per communication step (``step_nb.py`` through
``compiled_advance.py``); the class is that port's reference (tests/test_compiled_advance.py).

Newton starts from the quadratic through the last three positions (``_predict``): extrapolating the
boom's 1e9 m/s^2 gradient accelerations made Newton fail.  Modified Newton keeps the LU across iterations
and steps and refreshes it when the observed contraction predicts more than ``REFRESH_ITERATIONS`` further
iterations and the matrix has cost more iterations than a build (``_refresh_due``); a problem with frames
(``frames``, ``rotating_triples``, ``rotating_groups``) has a reused LU turned with them (``_rotation``), each
triple with its own frame's rotation, or a spinning craft, and a boom swinging elastically, would need a new
matrix every few steps.  Measured figures behind these
choices: fmus/structural/README.md.

Convergence (``_NewtonMonitor``; all three must hold, relative so that the boom's EA/EI ~ 2e4 does not put
an absolute test at the round-off floor):
  * increment: eta ||w dq||_inf / (1 + ||q||_inf) <= tol, eta = theta/(1 - theta) from the observed contraction
    theta (Hairer & Wanner's estimate, essential for modified Newton), eta = 1 on the first increment; w the
    lever arms of ``advance(error_scale=...)`` (1 without them), so that a cross-section gradient counts by
    what it moves the tube wall;
  * residual, relative to the force level: |r_i| <= force_tol F + floor_i for every row, with
    F = ||M a||_inf + ||f||_inf + ||Phi_q^T lam||_inf and the round-off floor
    floor_i = ROUNDOFF_FACTOR eps (1 + ||q||_inf) d_i / (beta h^2), d_i the row's diagonal of the scaled
    iteration matrix: what a = beta'(q - q_base) can resolve once q is exact to eps (the eps/h^2 limit of
    lam in index-3 formulations);
  * constraints: ||Phi||_inf <= tol (1 + ||q||_inf)  (tol times a length scale).

Starting values.  ``initialize`` computes consistent a_0 and lam_0 and projects v_0 onto Phi_q v = -Phi_t.
With acc_0 = a_0 (the default) q and v are second order, but lam and a carry an O(h) transient
~ n (-rho_inf)^n.  acc_0 = a_0 + (alpha_m - alpha_f) h d3q/dt3 (Arnold & Bruls' perturbed start) alone does
not remove it: inserting the smooth ansatz acc_n = g''(t_n + c1 h), v_n = g'(t_n) + c2 h^2 d3g/dt3 into the
update formulas gives c1 = alpha_m - alpha_f and c2 = 1/6 - beta - (alpha_m - alpha_f)/2, so the discrete
velocities differ from the exact ones by O(h^2) in the constrained directions.  With ``h_start`` both
perturbations are applied (the velocity one as the minimum-M-norm dv with Phi_q dv = c2 h^2 Phi_q d3q/dt3)
and lam is second order from the first step (tests/test_generalized_alpha.py).  A later change of step
size restarts a smaller O(h) transient of the same kind.
"""
from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
import scipy.sparse as sp

from fmus.structural import saddle_solvers
from fmus.structural.saddle_solvers import (DIAG_FLOOR, LINEAR_BACKWARD_ERROR_TOL, NewtonFailure,  # noqa: F401
                                            SaddleLayout, _amax, _as_sparse, _BandedFactorization,
                                            _equilibration, _Factorization, _refined_solve, _rmatvec,
                                            _SolveCheck)

EPS = np.finfo(float).eps
_NO_ARRAY = np.zeros(0)         # "no array" for the compiled kernels (an empty float array, not None)


class DAEProblem(Protocol):
    """Duck-typed problem protocol (see module docstring for the equations).

    Optional fast path: ``saddle_layout`` (a SaddleLayout) with ``saddle_values(q, v, lam, t, cM, cC, cK) ->
    (values, diag_S)``, the iteration matrix [[S, Phi_q^T], [Phi_q, 0]], S = cM M + cC C_t + cK (K_t + H), as
    values on that layout, factored by the banded LU.  ``constraint_residual(q, t, lam) -> (Phi, Phi_q^T lam)``
    and ``mass_product(a, t) -> M(t) a`` give the Newton residual without sparse matrices; with all three the
    compiled step applies, which hands the problem views of one work array per step (they change between
    calls: a problem keeps no reference to its arguments).  ``frames(q, t) -> (g, 3, 3)`` (invertible frames
    that turn with parts of the body: a body frame, a node's triad) with ``rotating_triples`` ((k, 3) indices of
    the unknowns [q, lam] that are components of one global 3-vector) and ``rotating_groups`` ((k,): the frame
    each triple turns with) lets a reused LU turn with the body, triple by triple.
    """

    n_coords: int
    n_constraints: int

    def mass(self, t): ...                                  # sparse (n, n); may depend on t, not on q
    def forces(self, q, v, t, jacobian: bool): ...          # (f, K_t = df/dq, C_t = df/dv) or (f, None, None)
    def constraints(self, q, t, lam=None): ...              # (Phi (m,), Phi_q (m, n), H = d(Phi_q^T lam)/dq or None)
    def constraint_velocity_rhs(self, q, t): ...            # -Phi_t, so that Phi_q v = rhs
    def constraint_acceleration_rhs(self, q, v, t): ...     # gamma, so that Phi_q a = gamma


def _banded(problem):
    """True if the problem offers its iteration matrix as values on a SaddleLayout (the banded fast path)."""
    return getattr(problem, "saddle_layout", None) is not None and hasattr(problem, "saddle_values")


def _compiled_problem(problem):
    """True if the compiled step applies: banded matrix values, ``mass_product`` and ``constraint_residual``."""
    return _banded(problem) and hasattr(problem, "mass_product") and hasattr(problem, "constraint_residual")


def _inverse3(F):
    """F^-1 of a stack (g, 3, 3) by cofactors, elementwise in step_nb._invert3's order (bit for bit its result)."""
    c00 = F[:, 1, 1] * F[:, 2, 2] - F[:, 1, 2] * F[:, 2, 1]
    c01 = F[:, 1, 2] * F[:, 2, 0] - F[:, 1, 0] * F[:, 2, 2]
    c02 = F[:, 1, 0] * F[:, 2, 1] - F[:, 1, 1] * F[:, 2, 0]
    d = 1.0 / (F[:, 0, 0] * c00 + F[:, 0, 1] * c01 + F[:, 0, 2] * c02)
    out = np.empty_like(F)
    out[:, 0, 0] = c00 * d
    out[:, 1, 0] = c01 * d
    out[:, 2, 0] = c02 * d
    out[:, 0, 1] = (F[:, 0, 2] * F[:, 2, 1] - F[:, 0, 1] * F[:, 2, 2]) * d
    out[:, 1, 1] = (F[:, 0, 0] * F[:, 2, 2] - F[:, 0, 2] * F[:, 2, 0]) * d
    out[:, 2, 1] = (F[:, 0, 1] * F[:, 2, 0] - F[:, 0, 0] * F[:, 2, 1]) * d
    out[:, 0, 2] = (F[:, 0, 1] * F[:, 1, 2] - F[:, 0, 2] * F[:, 1, 1]) * d
    out[:, 1, 2] = (F[:, 0, 2] * F[:, 1, 0] - F[:, 0, 0] * F[:, 1, 2]) * d
    out[:, 2, 2] = (F[:, 0, 0] * F[:, 1, 1] - F[:, 0, 1] * F[:, 1, 0]) * d
    return out


def _product3(A, B):
    """A B of two stacks (g, 3, 3), each entry summed left to right as step_nb._rotation does (no BLAS, no FMA)."""
    out = np.empty_like(A)
    for i in range(3):
        for j in range(3):
            out[:, i, j] = A[:, i, 0] * B[:, 0, j] + A[:, i, 1] * B[:, 1, j] + A[:, i, 2] * B[:, 2, j]
    return out


def _triples(problem):
    """The problem's rotating triples as the compiled solve takes them (int64, C order)."""
    tri = getattr(problem, "rotating_triples", None)
    if tri is None:
        return None
    if tri.dtype != np.int64 or not tri.flags.c_contiguous:
        tri = np.ascontiguousarray(tri, dtype=np.int64)
    return tri


class WorkBudgetExceeded(NewtonFailure):
    """``advance`` used its step-attempt budget before reaching t_end (a hang guard, not a Newton failure)."""


@dataclass
class AlphaState:
    """Integrator state at time t: coordinates q, velocities v, true accelerations a, auxiliary accelerations
    acc (Arnold-Bruls), Lagrange multipliers lam.  dq_last = q_n - q_{n-1} and h_last of the step that produced
    it, and dq_prev = q_{n-1} - q_{n-2}, h_prev of the one before, only seed the Newton predictor (None / 0 after
    initialize).  ``jerk`` (set by a caller after initialize, None otherwise) is da/dt of the smooth motion at
    t: the next step then starts from acc = a + (alpha_m - alpha_f) h jerk with its own h, i.e. on the
    second-order solution instead of acc_0 = a_0 (whose O(h) error leaves an O(h^2) offset, e.g. in the
    angular momentum of a spinning craft).  Plain numpy, picklable."""

    t: float
    q: np.ndarray
    v: np.ndarray
    a: np.ndarray
    acc: np.ndarray
    lam: np.ndarray
    dq_last: np.ndarray | None = None
    h_last: float = 0.0
    h_next: float = 0.0          # adaptive stepping: the step size proposed for the next step (0: none yet)
    dq_prev: np.ndarray | None = None
    h_prev: float = 0.0
    jerk: np.ndarray | None = None   # da/dt at t for the first step's acc = a + (alpha_m - alpha_f) h jerk

    def copy(self) -> "AlphaState":
        """Deep copy."""
        return AlphaState(float(self.t), self.q.copy(), self.v.copy(), self.a.copy(), self.acc.copy(),
                          self.lam.copy(), None if self.dq_last is None else self.dq_last.copy(), self.h_last,
                          self.h_next, None if self.dq_prev is None else self.dq_prev.copy(), self.h_prev,
                          None if self.jerk is None else self.jerk.copy())


@dataclass
class StepInfo:
    """Outcome of one Newton solve (one step attempt)."""

    iterations: int = 0                # linear solves (Newton iterations); residual evaluations = this + 1
    converged: bool = False
    residual_norm: float = np.inf      # max_i |r_i| / (force_tol F + floor_i) at acceptance (<= 1 if converged) [-]
    constraint_norm: float = np.inf    # ||Phi||_inf at acceptance [constraint units, m or -]
    increment_norm: float = np.inf     # eta ||dq|| / (1 + ||q||) of the last increment [-]
    force_residual: float = np.inf     # ||r||_inf / F, F = ||M a||_inf + ||f||_inf + ||Phi_q^T lam||_inf [-]
    factorizations: int = 0            # LU factorisations done in this step
    contraction: float = np.nan        # last observed contraction rate theta
    reason: str = ""                   # why it failed (empty when converged)


@dataclass
class AdvanceStats:
    """Counters of one ``advance`` call (wall times from time.perf_counter) [s]."""

    steps: int = 0
    rejected: int = 0
    newton_iterations: int = 0
    factorizations: int = 0
    max_constraint_norm: float = 0.0
    min_step: float = np.inf
    max_step: float = 0.0
    max_error: float = 0.0             # adaptive: largest accepted local error / tolerance [-]
    error_rejected: int = 0            # adaptive: steps rejected for their local error (also in ``rejected``)
    time_residual: float = 0.0         # problem.forces/constraints callbacks without Jacobian
    time_jacobian: float = 0.0         # problem.forces/constraints with Jacobian
    time_factorization: float = 0.0    # iteration-matrix assembly (after the callbacks), equilibration and LU
    time_solve: float = 0.0            # LU solves and their residual checks
    time_total: float = 0.0
    failures: list = field(default_factory=list)   # (t, h, reason) of each rejected attempt


class StepController:
    """Step sizes of ``GeneralizedAlpha.advance`` over one call [state.t, t_end] (SciPy _ivp style).

    Fixed (``tolerance`` None): steps of h, a remainder between h and 2h split into two equal steps, halving
    on a Newton failure and doubling back.  Adaptive (``tolerance`` > 0, a length [m]): the local error is
    ~ h^3, so after a step with error err (x tolerance) the step that would just meet the tolerance is
    h SAFETY err^(-1/3); a step above the tolerance is retried with it (shrunk by a factor in [SHRINK_MIN,
    SHRINK_MAX]), an accepted one grows by at most GROW_MAX and only by a worthwhile factor (>= GROW_MIN: a
    constant step keeps the modified-Newton LU), and each call covers its interval with equal steps so that
    a stable step size stays the same across communication steps (``AlphaState.h_next`` carries it).
    """

    SLACK = 1e-9                  # a remainder within this relative margin of h is taken in one step
    SAFETY = 0.8                  # aim at this fraction of the step the error estimate allows
    GROW_MAX = 2.0                # largest growth of the step after an accepted step
    GROW_MIN = 1.25               # a smaller growth is not taken (keeps the step and its LU)
    KEEP = 0.9                    # an accepted step is kept unless its error allows less than this x h
    SHRINK_MIN = 0.2              # after a rejected step the step shrinks by a factor in
    SHRINK_MAX = 0.7              #   [SHRINK_MIN, SHRINK_MAX]
    ERROR_EXPONENT = -1.0 / 3.0   # local error ~ h^3

    def __init__(self, h, h_min, tolerance, h_next=0.0):
        self.h = h
        self.h_min = h_min
        self.tolerance = tolerance
        self.adaptive = tolerance is not None
        self.h_cur = min(h, h_next) if self.adaptive and h_next > 0.0 else h

    def next_time(self, t, t_end):
        """End of the next step attempt from t, or None when t_end is reached up to round-off."""
        remaining = t_end - t
        if remaining <= self.SLACK * self.h:
            return None
        h_cur = self.h_cur
        if self.adaptive:
            # equal steps over the rest of the interval, none longer than h_cur
            t_next = t + remaining / np.ceil(remaining / h_cur * (1.0 - self.SLACK))
            if t_end - t_next <= self.SLACK * self.h:
                t_next = t_end
        elif remaining <= h_cur * (1.0 + self.SLACK):
            t_next = t_end
        elif remaining < 2.0 * h_cur:
            t_next = t + 0.5 * remaining
        else:
            t_next = t + h_cur
        return t_next

    def newton_failed(self, h_try):
        """Halve after a Newton failure; False if that would go below h_min."""
        if 0.5 * h_try < self.h_min * (1.0 - self.SLACK):
            return False
        self.h_cur = 0.5 * h_try
        return True

    def error_factor(self, err):
        """h_allowed / h for a local error err (x tolerance), with the safety margin."""
        return self.SAFETY * err ** self.ERROR_EXPONENT if err > 0.0 else self.GROW_MAX

    def rejected_step(self, err, h_try):
        """Next step after a step of h_try rejected for its error; None if it would be below h_min."""
        h_new = h_try * max(self.SHRINK_MIN, min(self.error_factor(err), self.SHRINK_MAX))
        if h_new < self.h_min * (1.0 - self.SLACK):
            return None
        self.h_cur = h_new
        return h_new

    def accepted(self, err, h_try):
        """Next step size after an accepted step of h_try (err: its local error x tolerance; fixed: unused)."""
        if not self.adaptive:
            self.h_cur = min(self.h, 2.0 * self.h_cur)
            return
        h_allow = h_try * self.error_factor(err)
        if h_allow < self.KEEP * self.h_cur:
            self.h_cur = h_allow          # accepted, but near the limit (or a cut step was): shrink
        else:
            # grow by at most GROW_MAX over the step actually tested (a step cut short to land on t_end
            # proves nothing about longer ones), and only by a worthwhile factor; else keep step and LU
            candidate = min(self.h, h_allow, self.GROW_MAX * h_try)
            if candidate >= self.GROW_MIN * self.h_cur:
                self.h_cur = candidate


class _NewtonMonitor:
    """One step's Newton bookkeeping: the convergence tests of the module docstring, the contraction estimate
    and the refresh/divergence decisions, shared by ``_step_numpy`` and ``_step_compiled``."""

    __slots__ = ("ga", "info", "qscale", "tol_q", "noise", "dq_prev", "theta", "res_ratio", "inc", "F_last")

    def __init__(self, ga, info, qscale):
        self.ga = ga
        self.info = info
        self.qscale = qscale                  # 1 + ||q|| from the predictor: Newton moves it by ~1e-6 relative
        self.tol_q = ga.tol * qscale
        self.noise = max(ga.NOISE_FACTOR * EPS, ga.NOISE_TOL_FRACTION * ga.tol) * qscale
        self.dq_prev = None
        self.theta = np.nan
        self.res_ratio = np.nan
        self.inc = np.inf
        self.F_last = None

    def finite(self, F, phi_norm):
        """False (and the reason set) for a non-finite residual."""
        if F < np.inf and phi_norm < np.inf:           # also catches nan
            return True
        self.info.reason = "non-finite residual"
        return False

    def converged(self, k, res, phi_norm, F):
        """Record the residual tests of iterate k; True if all three tests hold."""
        info = self.info
        self.res_ratio = res / info.residual_norm if 0.0 < info.residual_norm < np.inf else np.nan
        info.residual_norm = res
        self.F_last = F                         # info.force_residual is formed once, after the loop
        info.constraint_norm = phi_norm
        if k > 0 and self.inc <= self.ga.tol and res <= 1.0 and phi_norm <= self.tol_q:
            info.converged = True
            info.iterations = k
            return True
        return False

    def exhausted(self, k, phi_norm):
        self.info.reason = (f"no convergence in {k} iterations (increment {self.inc:.2e}, residual "
                            f"{self.info.residual_norm:.2e} x tolerance, |Phi| {phi_norm:.2e}, contraction "
                            f"{self.theta:.2f})")

    def contraction(self, dnorm):
        """(theta, small): the contraction from the previous increment, and whether dnorm is below the tolerance
        (then it says nothing about the contraction, and only the residual's decrease can call for a refresh)."""
        return (dnorm / self.dq_prev if self.dq_prev > 0.0 else 0.0), dnorm <= self.tol_q

    def slow(self, theta, small, dnorm, k):
        """True if a reused matrix contracts too slowly and should be refreshed (``GeneralizedAlpha._refresh_due``)."""
        ga = self.ga
        return ga._refresh_due(ga._remaining(np.nan if small else theta, dnorm, self.tol_q, self.res_ratio,
                                             self.info.residual_norm, k), k)

    def diverges(self, theta, small):
        """Increments grow and so does the residual (the first increment after the predictor can be much smaller
        than the next one while the residual falls steadily); the reason is set."""
        if theta > self.ga.THETA_DIVERGE and not small and not self.res_ratio < 1.0:
            self.info.reason = f"Newton diverges (contraction {theta:.2f})"
            return True
        return False

    def increment(self, dnorm):
        """Record an accepted increment: eta ||dq|| / (1 + ||q||) with Hairer & Wanner's eta."""
        theta = self.theta
        if theta != theta or dnorm <= self.noise:
            eta = 1.0                         # first increment with this matrix, or noise level
        elif theta < 1.0:
            eta = theta / (1.0 - theta)
        else:
            eta = np.inf                      # not contracting (yet): a small increment proves nothing
        self.inc = eta * dnorm / self.qscale
        self.info.increment_norm = self.inc
        self.info.contraction = theta
        self.dq_prev = dnorm


class GeneralizedAlpha:
    """Generalized-alpha method of Arnold & Bruls (2007) for index-3 DAEs, scaled iteration matrix, modified Newton.

    Parameters
    ----------
    rho_inf : float
        Spectral radius at infinite frequency, in [0, 1] (1: no numerical dissipation, trapezoidal-like).
    tol : float
        Newton tolerance on increments and constraints, relative (see module docstring) [-].
    force_tol : float
        Newton tolerance on the residual relative to the force level [-].
    max_iterations : int
        Newton iterations (linear solves) per step before the step is declared failed.
    modified_newton : bool
        Reuse the LU factorisation across iterations and steps while it contracts fast enough.
    scaled : bool
        Use the beta h^2 scaling of the dynamic rows and lam_tilde = beta h^2 lam (Bottasso et al. 2008).
        False gives the plain iteration matrix, only for demonstrating why the scaling is needed.
    equilibrate : bool
        Symmetric diagonal equilibration of the iteration matrix before the LU.
    refresh_iterations : int
        Modified Newton refreshes (re-evaluates and refactors) the matrix when the observed contraction
        predicts more than this many further iterations, or when it does not contract, and (``refresh_cost``)
        the matrix has cost more iterations than a new one.
    refresh_cost : float
        A matrix build in Newton iterations: a refresh is due only once the iterations beyond REFRESH_BASE per
        step that the reused matrix has cost since it was built, with the current step's predicted ones, exceed
        it (``_refresh_due``).
    compiled : bool
        Use the compiled kernels (saddle_lu_nb) on the banded fast path if numba loads them; False, or numba
        unavailable, or BOOMSIM_NUMBA=0: the numpy reference path.

    Attributes
    ----------
    alpha_m, alpha_f, gamma, beta : float
        Method coefficients (Arnold-Bruls sign convention, THEORY_NOTES (c)).
    order : int
        Order of accuracy in q, v (and in lam with the perturbed start or after the start transient).
    kernels : module or None
        The compiled kernel module in use (None: numpy path).
    """

    order = 2
    NEWTON_TOL = 1e-10              # relative increment ||dq||/(1+||q||), and constraint residual / (1 + ||q||) [m]
    FORCE_TOL = 1e-8                # residual relative to the force level (lam to ~1e-8 of the largest force)
    MAX_NEWTON_ITERATIONS = 15      # more than this means the step is too large: reject and halve
    REFRESH_ITERATIONS = 3          # refresh a reused matrix when more further iterations are predicted (README)
    THETA_DIVERGE = 2.0             # increments growing faster than this while the residual grows: Newton diverges
    REFRESH_COST = 10.0             # a matrix build in iterations (build / iteration 7-12 on the compiled path, README)
    REFRESH_BASE = 2                # the iterations of a step with a fresh matrix: one to the solution, one to prove it
    REFRESH_AFTER_ITERATIONS = 5    # a step that needed more solves than this refactors at the start of the next
    INITIAL_PHI_TOL = 1e-8          # ||Phi(q0)|| above this (x (1 + ||q0||)) is an inconsistent start, not round-off
    ROUNDOFF_FACTOR = 10.0          # residual floor = this x eps x (1 + |q|) x (row diagonal) / (beta h^2)
    NOISE_FACTOR = 100.0            # increments below this x eps x (1 + |q|), or below NOISE_TOL_FRACTION x tol x
    NOISE_TOL_FRACTION = 1e-2       # (1 + |q|), are noise: accepted without a contraction estimate
    EXTRAPOLATE_MIN_DALPHA = 0.05   # the first steps' predictor uses da/dt = (acc - a)/((alpha_m - alpha_f) h)
                                    # only when |alpha_m - alpha_f| is at least this; nearer 1 it amplifies noise
    ROTATION_NEGLIGIBLE = 1e-12     # a reused matrix is not turned (see _rotation) for smaller rotation entries
    H_RELATIVE_MATCH = 1e-9         # a cached factorisation is reused for step sizes equal to this relative precision
    DEFAULT_MIN_STEP_FRACTION = 2.0**-10   # advance(): default h_min = h * this

    def __init__(self, rho_inf=0.8, *, tol=NEWTON_TOL, force_tol=FORCE_TOL, max_iterations=MAX_NEWTON_ITERATIONS,
                 modified_newton=True, scaled=True, equilibrate=True,
                 refresh_iterations=REFRESH_ITERATIONS, refresh_cost=REFRESH_COST, compiled=True):
        if not (np.isfinite(rho_inf) and 0.0 <= rho_inf <= 1.0):
            raise ValueError(f"rho_inf must be in [0, 1], got {rho_inf!r}")
        if not (np.isfinite(tol) and tol > 0.0):
            raise ValueError(f"tol must be > 0, got {tol!r}")
        if int(max_iterations) < 1:
            raise ValueError(f"max_iterations must be >= 1, got {max_iterations!r}")
        if int(refresh_iterations) < 1:
            raise ValueError(f"refresh_iterations must be >= 1, got {refresh_iterations!r}")
        self.rho_inf = float(rho_inf)
        self.alpha_m = (2.0 * rho_inf - 1.0) / (rho_inf + 1.0)
        self.alpha_f = rho_inf / (rho_inf + 1.0)
        self.gamma = 0.5 + self.alpha_f - self.alpha_m
        self.beta = 0.25 * (self.gamma + 0.5) ** 2
        if not (np.isfinite(force_tol) and force_tol > 0.0):
            raise ValueError(f"force_tol must be > 0, got {force_tol!r}")
        self.tol = float(tol)
        self.force_tol = float(force_tol)
        self.max_iterations = int(max_iterations)
        self.modified_newton = bool(modified_newton)
        self.scaled = bool(scaled)
        self.equilibrate = bool(equilibrate)
        self.refresh_iterations = int(refresh_iterations)
        if not (np.isfinite(refresh_cost) and refresh_cost >= 0.0):
            raise ValueError(f"refresh_cost must be >= 0, got {refresh_cost!r}")
        self.refresh_cost = float(refresh_cost)
        self._excess = 0.0          # iterations beyond REFRESH_BASE per step since the cached matrix was built
        self._cache = None          # (problem, n, m), _Factorization, h: reused by modified Newton
        self._counters = dict(time_residual=0.0, time_jacobian=0.0, time_factorization=0.0, time_solve=0.0,
                              factorizations=0)
        self.kernels = saddle_solvers.kernels() if compiled else None

    # ------------------------------------------------------------------------------------------------------------
    def reset_cache(self):
        """Forget the stored factorisation (e.g. after the problem changed its structure)."""
        self._cache = None

    def _consistent_solve(self, problem, t, q):
        """Factor [M Phi_q^T; Phi_q 0] at (q, t) and return (factorization, Phi, Phi_q, M)."""
        n = problem.n_coords
        m = problem.n_constraints
        M = _as_sparse(problem.mass(t), (n, n))
        Phi, Phi_q, _ = problem.constraints(q, t)
        Phi_q = _as_sparse(Phi_q, (m, n))
        fac = _Factorization(M, Phi_q, self.equilibrate)
        return fac, np.asarray(Phi, float).reshape(m), Phi_q, M

    def _consistent_acceleration(self, problem, t, q, v, fac):
        """Solve [M Phi_q^T; Phi_q 0][a; lam] = [-f; gamma] with a given factorisation."""
        n = problem.n_coords
        f, _, _ = problem.forces(q, v, t, False)
        gam = np.asarray(problem.constraint_acceleration_rhs(q, v, t), float).reshape(problem.n_constraints)
        x = fac.solve(np.concatenate([-np.asarray(f, float).reshape(n), gam]))
        return x[:n], x[n:]

    def initialize(self, problem, t0, q0, v0, *, h_start=None) -> AlphaState:
        """Consistent initial state.

        Parameters
        ----------
        problem : DAEProblem
        t0 : float
            Initial time [s].
        q0 : array (n,)
            Initial coordinates; must satisfy Phi(q0, t0) = 0 (checked) [m, -].
        v0 : array (n,)
            Initial velocities; replaced by the minimum-M-norm correction that satisfies Phi_q v = -Phi_t [m/s].
        h_start : float, optional
            Step size of the first steps [s].  If given, the perturbed start (module docstring) is used:
            acc_0 = a_0 + (alpha_m - alpha_f) h_start j and v_0 += c2 h_start^2 (constrained part of j), with
            j = d3q/dt3 from central differences of consistent accelerations; lam is then second order from
            the first step.  Else acc_0 = a_0 and v_0 satisfies the velocity constraint exactly.

        Returns
        -------
        AlphaState
            with a_0, lam_0 from [M Phi_q^T; Phi_q 0][a; lam] = [-f; gamma].

        Raises
        ------
        ValueError
            if shapes are wrong or |Phi(q0, t0)| > INITIAL_PHI_TOL (1 + |q0|).
        """
        n, m = int(problem.n_coords), int(problem.n_constraints)
        q0 = np.array(q0, dtype=float).reshape(-1)
        v0 = np.array(v0, dtype=float).reshape(-1)
        if q0.shape != (n,) or not np.all(np.isfinite(q0)):
            raise ValueError(f"q0 must be {n} finite values, got shape {q0.shape}")
        if v0.shape != (n,) or not np.all(np.isfinite(v0)):
            raise ValueError(f"v0 must be {n} finite values, got shape {v0.shape}")
        t0 = float(t0)
        fac, Phi, Phi_q, M = self._consistent_solve(problem, t0, q0)
        phi_norm = np.max(np.abs(Phi), initial=0.0)
        if phi_norm > self.INITIAL_PHI_TOL * (1.0 + np.max(np.abs(q0))):
            raise ValueError(f"q0 violates the constraints: max|Phi(q0, t0)| = {phi_norm:.3e} "
                             f"(limit {self.INITIAL_PHI_TOL:.1e} x (1 + |q0|)); project q0 first")
        rhs_v = np.asarray(problem.constraint_velocity_rhs(q0, t0), float).reshape(m)
        v = fac.solve(np.concatenate([M @ v0, rhs_v]))[:n]
        a0, lam0 = self._consistent_acceleration(problem, t0, q0, v, fac)
        acc0 = a0.copy()
        if h_start is not None:
            h_start = float(h_start)
            if not (np.isfinite(h_start) and h_start > 0.0):
                raise ValueError(f"h_start must be > 0 s, got {h_start!r}")
            # da/dt by a central difference over +-h_start of consistent accelerations at Taylor-predicted states
            a_pm = []
            for dt in (h_start, -h_start):
                q1 = q0 + dt * v + 0.5 * dt * dt * a0
                v1 = v + dt * a0
                fac1, _, _, _ = self._consistent_solve(problem, t0 + dt, q1)
                a_pm.append(self._consistent_acceleration(problem, t0 + dt, q1, v1, fac1)[0])
            jerk = (a_pm[0] - a_pm[1]) / (2.0 * h_start)
            dalpha = self.alpha_m - self.alpha_f
            acc0 = a0 + dalpha * h_start * jerk
            # the smooth discrete solution has v_n = v(t_n) + c2 h^2 d3q/dt3 in the constrained directions
            c2 = 1.0 / 6.0 - self.beta - 0.5 * dalpha
            if m:
                dv = fac.solve(np.concatenate([np.zeros(n), c2 * h_start**2 * (Phi_q @ jerk)]))[:n]
                v = v + dv
        return AlphaState(t0, q0, v, a0, acc0, lam0)

    # ------------------------------------------------------------------------------------------------------------
    def _tangent(self, problem, q, v, lam, t, h, M):
        """(S, Phi_q): s (beta' M + gamma' C_t + K_t + H) with s = beta h^2 (scaled) or 1, and Phi_q."""
        n, m = problem.n_coords, problem.n_constraints
        t_a = time.perf_counter()
        _, K_t, C_t = problem.forces(q, v, t, True)
        _, Phi_q, H = problem.constraints(q, t, lam)
        self._counters["time_jacobian"] += time.perf_counter() - t_a
        beta, gamma = self.beta, self.gamma
        s = beta * h * h if self.scaled else 1.0
        parts = [((1.0 - self.alpha_m) / (1.0 - self.alpha_f) / (beta * h * h) * s, M)]
        if C_t is not None:
            parts.append((gamma / (beta * h) * s, _as_sparse(C_t, (n, n))))
        if K_t is not None:
            parts.append((s, _as_sparse(K_t, (n, n))))
        if H is not None:
            parts.append((s, _as_sparse(H, (n, n))))
        coos = [A.tocoo() for _, A in parts]
        S = sp.coo_matrix((np.concatenate([cf * A.data for (cf, _), A in zip(parts, coos)]),
                           (np.concatenate([A.row for A in coos]), np.concatenate([A.col for A in coos]))),
                          shape=(n, n))
        return S, _as_sparse(Phi_q, (m, n))

    def iteration_matrix(self, problem, state, h):
        """Newton iteration matrix [[s S_t, Phi_q^T], [Phi_q, 0]] at the predictor of a step of size h from state.

        s = beta h^2 when ``scaled`` (else 1), before equilibration; for inspection (condition numbers).

        Parameters
        ----------
        problem : DAEProblem
        state : AlphaState
        h : float
            Step size [s].

        Returns
        -------
        scipy.sparse.csc_matrix (n + m, n + m)
        """
        h = float(h)
        n = problem.n_coords
        t1 = state.t + h
        M = _as_sparse(problem.mass(t1), (n, n))
        acc1 = self._predict(state, h)
        q = state.q + h * state.v + h * h * ((0.5 - self.beta) * state.acc + self.beta * acc1)
        v = state.v + h * ((1.0 - self.gamma) * state.acc + self.gamma * acc1)
        S, G = self._tangent(problem, q, v, state.lam, t1, h, M)
        return sp.bmat([[S, G.T], [G, None]], format="csc")


    def _build(self, problem, q, v, lam, t, h, M, c):
        """Evaluate the tangent at (q, v, lam, t) and factor the (scaled, equilibrated) iteration matrix."""
        t_b = time.perf_counter()
        jac0 = self._counters["time_jacobian"]
        self._excess = 0.0              # _refresh_due's account starts with each new matrix
        beta = self.beta
        s = beta * h * h if self.scaled else 1.0
        cM = (1.0 - self.alpha_m) / (1.0 - self.alpha_f) / (beta * h * h) * s
        # the round-off floor of the residual test: row diagonals of the *scaled* matrix (module docstring)
        floor = (self.ROUNDOFF_FACTOR * EPS / (beta * h * h), beta * h * h / s)
        if _banded(problem):
            # values on the problem's fixed, banded-orderable pattern: no scipy.sparse object, banded LU
            t_a = time.perf_counter()
            values, diag_S = problem.saddle_values(q, v, lam, t, cM, self.gamma / (beta * h) * s, s)
            self._counters["time_jacobian"] += time.perf_counter() - t_a
            fac = _BandedFactorization(problem.saddle_layout, values, diag_S, self.equilibrate, self.kernels,
                                       floor=floor)
        else:
            if M is None:
                M = _as_sparse(problem.mass(t), (problem.n_coords, problem.n_coords))
            S, Phi_q = self._tangent(problem, q, v, lam, t, h, M)
            fac = _Factorization(S, Phi_q, self.equilibrate)
        t_b += self._counters["time_jacobian"] - jac0      # assembly of S counts as factorisation time
        # orientation of the problem's body frame at the evaluation point, for the turned reuse (_rotation)
        fac.frame = None            # the inverted frames at the evaluation point, for the turned reuse (_rotation)
        if hasattr(problem, "frames") and getattr(problem, "rotating_triples", None) is not None:
            fac.frame = _inverse3(problem.frames(q, t))
        if getattr(fac, "floor_unit", None) is None:
            fac.floor_unit = floor[0] * np.abs(fac.diag_S * floor[1]) + DIAG_FLOOR
        self._counters["time_factorization"] += time.perf_counter() - t_b
        self._counters["factorizations"] += 1
        self._cache = (c, fac, h)
        return fac

    def _reusable(self, problem, n, m, h, compiled):
        """The cached factorisation if modified Newton may reuse it for this problem and step size, else None."""
        if not self.modified_newton or self._cache is None:
            return None
        ckey, cfac, ch = self._cache
        if ckey[0] is not problem or ckey[1] != n or ckey[2] != m or abs(ch - h) > self.H_RELATIVE_MATCH * h:
            return None
        if compiled and getattr(cfac, "kernels", None) is None:
            return None
        return cfac

    def _has_history(self, state):
        """True if the quadratic predictor has its three positions (two accepted steps)."""
        return state.dq_prev is not None and state.h_last > 0.0 and state.h_prev > 0.0

    def _predict(self, state, h):
        """Predicted auxiliary acceleration acc_{n+1}: Newton's starting point only, not the result.

        Positions only, so that the stiff, numerically damped coordinates (cross-section gradients whose
        accelerations reach 1e9 m/s^2 and alternate in sign from step to step) are held: the quadratic through
        the last three accepted positions q_{n-2}, q_{n-1}, q_n evaluated at t_n + h (O(h^3) on smooth motion;
        position noise amplified by at most the Lagrange weights, 7 for equal steps, <= 17 after a doubling).
        Before two steps exist, per coordinate: the O(h^3) extrapolation with the linearly extrapolated true
        acceleration (``_extrapolated``) where it agrees with the secant step (h/h_last)(q_n - q_{n-1}) (h v_0
        on the first step) to within the secant step's size, else no motion.  Measurements: README.md.
        """
        beta = self.beta
        if self._has_history(state):
            # the quadratic through q_{n-2}, q_{n-1}, q_n (Newton's divided differences) evaluated at t_n + h
            s1 = state.dq_last * (1.0 / state.h_last)
            s2 = state.dq_prev * (1.0 / state.h_prev)
            dq = h * s1 + (h * (h + state.h_last) / (state.h_last + state.h_prev)) * (s1 - s2)
            return (dq - h * state.v - h * h * (0.5 - beta) * state.acc) / (h * h * beta)
        if state.dq_last is None or state.h_last <= 0.0:
            dq_sec = h * state.v                          # first step: the (projected) initial velocity
        else:
            dq_sec = (h / state.h_last) * state.dq_last
        dq_ext = h * h * beta * self._extrapolated(state) + h * state.v + h * h * (0.5 - beta) * state.acc
        dq = np.where(np.abs(dq_ext - dq_sec) <= np.abs(dq_sec), dq_ext, 0.0)
        return (dq - h * state.v - h * h * (0.5 - beta) * state.acc) / (h * h * beta)

    def _extrapolated(self, state):
        """acc_{n+1} for the linearly extrapolated true acceleration (constant if alpha_m ~ alpha_f)."""
        am, af = self.alpha_m, self.alpha_f
        a1 = state.a
        if abs(am - af) >= self.EXTRAPOLATE_MIN_DALPHA:
            a1 = state.a + (state.acc - state.a) / (am - af)
        return ((1.0 - af) * a1 + af * state.a - am * state.acc) / (1.0 - am)

    def _remaining(self, theta, dnorm, target, res_ratio, res, k):
        """Further iterations predicted at linear contraction (increments: theta; residual: res_ratio)."""
        if theta >= 1.0:
            return np.inf                 # not contracting (nan: no estimate, judged by the residual alone)
        need = 0.0
        if 0.0 < theta < 1.0 and dnorm * theta / (1.0 - theta) > target:
            need = np.log(target * (1.0 - theta) / (theta * dnorm)) / np.log(theta)
        if res > 1.0 and res_ratio == res_ratio:
            need = max(need, np.log(1.0 / res) / np.log(res_ratio) if res_ratio < 1.0 else np.inf)
        if k + need > self.max_iterations - 1:
            return np.inf                 # would run out of iterations
        return need

    def _refresh_due(self, need, k):
        """Refresh the reused matrix at iteration k with ``need`` further iterations predicted: when need exceeds
        ``refresh_iterations`` and the iterations beyond REFRESH_BASE per step that the matrix has cost since it was
        built, with this step's predicted ones (k + 1 + need), exceed ``refresh_cost``.  So a build is bought when
        the extra iterations it would save have paid for it: within the step (a reused matrix far off), or over the
        steps it has served (a matrix slightly off, reused for many small steps)."""
        return need > self.refresh_iterations and \
            self._excess + max(0.0, k + 1.0 + need - self.REFRESH_BASE) > self.refresh_cost

    def _rotation(self, problem, fac, q, t):
        """Per rotating triple (k, 3, 3), how its frame turned since ``fac`` was evaluated, or None (no frames, or
        every turn negligible).

        The iteration matrix of a rigidly turned configuration is the turned matrix, A(Q q) = Q A(q) Q^T
        (elastic forces and constraint Jacobians are objective; mass and the moving-mesh terms are scalar
        (x) I3), so a reused LU is applied as x = Q A_old^-1 Q^T b (``_solve``).  Q is block-diagonal: each
        triple turns with its group's R_g = F_g(q) F_g(q_b)^-1, the hub frame's rotation for the hub and each
        node's triad [r_x, r_y, r_z] for the node's vectors, i.e. the node's rotation and its (small) strain since
        the build, under which a matrix transforms as F^-T A F^-1 (orthonormalising R_g, two Bjorck sweeps,
        changed no count: 23 942 against 23 944 Newton iterations on the headline).  The node frames are the
        corotational approximation: they follow the boom's elastic swing as well as the spin, which one body
        rotation does not (after the deployment a one-step-old matrix turned with the hub alone leaves a
        residual 10x a fresh one's in the stiff rows; docs/performance.md).
        """
        inv = getattr(fac, "frame", None)
        if inv is None:
            return None
        rot = _product3(problem.frames(q, t), inv)
        if np.abs(rot - np.eye(3)).max() <= self.ROTATION_NEGLIGIBLE:
            return None
        return rot[problem.rotating_groups]

    @staticmethod
    def _solve(problem, fac, b, counters, rot):
        """fac.solve(b), with the matrix turned by ``rot`` (k, 3, 3): Q A^-1 Q^T b over problem.rotating_triples,
        triple k turned by rot[k]."""
        if rot is None:
            return fac.solve(b, counters)
        tri = problem.rotating_triples
        b = b.copy()
        b[tri] = np.einsum("ki,kij->kj", b[tri], rot)     # Q^T b, each 3-vector b_k -> rot_k^T b_k
        x = fac.solve(b, counters)
        x[tri] = np.einsum("kij,kj->ki", rot, x[tri])     # Q x
        return x

    def step(self, problem, state: AlphaState, h) -> tuple[AlphaState, StepInfo]:
        """One generalized-alpha step of size h [s] from ``state``; raises NewtonFailure if Newton fails."""
        return self._step_to(problem, state, state.t + float(h))

    def _step_to(self, problem, state, t1, scale=None):
        """One step state.t -> t1; the compiled path when the kernels are loaded and the problem is banded."""
        h = t1 - state.t
        if not (np.isfinite(h) and h > 0.0):
            raise ValueError(f"step size h must be > 0 s, got {h!r}")
        if state.jerk is not None:
            # start on the second-order solution: acc_0 = a(t_0 + (alpha_m - alpha_f) h) to O(h^2)
            state = dataclasses.replace(state, acc=state.a + (self.alpha_m - self.alpha_f) * h * state.jerk,
                                        jerk=None)
        if self.kernels is not None and _compiled_problem(problem):
            return self._step_compiled(problem, state, t1, h, scale)
        return self._step_numpy(problem, state, t1, h, scale)

    def _finish(self, problem, state, t1, h, info, nw, k, r_norm):
        """After the Newton loop: force_residual, the failure (NewtonFailure, cache dropped) or the cache policy."""
        if nw.F_last is not None:
            info.force_residual = r_norm / nw.F_last if nw.F_last > 0.0 else 0.0
        if not info.converged:
            self._cache = None
            info.iterations = k
            raise NewtonFailure(f"generalized-alpha step t={state.t:.9g} s -> {t1:.9g} s (h={h:.3g} s) failed: "
                                f"{info.reason}", t=state.t, h=h, reason=info.reason, info=info)
        if info.iterations > self.REFRESH_AFTER_ITERATIONS:
            self._cache = None        # slow convergence: start the next step with a fresh matrix
        self._excess += max(0, info.iterations - self.REFRESH_BASE)

    def _step_numpy(self, problem, state, t1, h, scale):
        """One step on the numpy reference path (any problem)."""
        n, m = int(problem.n_coords), int(problem.n_constraints)
        am, af, beta, gamma = self.alpha_m, self.alpha_f, self.beta, self.gamma
        bh2 = beta * h * h
        s = bh2 if self.scaled else 1.0
        info = StepInfo()
        cnt = self._counters
        fast_mass = hasattr(problem, "mass_product")      # M a without an assembled M (optional fast path)
        fast_residual = hasattr(problem, "constraint_residual")
        M = None if fast_mass else _as_sparse(problem.mass(t1), (n, n))
        # affine maps q_{n+1} -> acc_{n+1}, v_{n+1}, a_{n+1} (Arnold-Bruls update formulas)
        q_base = state.q + h * state.v + h * h * (0.5 - beta) * state.acc
        v_base = state.v + h * (1.0 - gamma) * state.acc
        a_base = (am * state.acc - af * state.a) / (1.0 - af)
        a_coef = (1.0 - am) / (1.0 - af)
        q = q_base + bh2 * self._predict(state, h)
        lam = state.lam.copy()
        key = (problem, n, m)      # the problem object itself (not its id, which may be recycled)
        fac = self._reusable(problem, n, m, h, False)
        built_at = -1               # iteration at which the current matrix was evaluated (-1: previous step)
        rot = None if fac is None else self._rotation(problem, fac, q, t1)   # turn since fac was evaluated
        R = np.empty(n + m)
        nw = _NewtonMonitor(self, info, 1.0 + _amax(q))
        perf = time.perf_counter
        r = None
        for k in range(self.max_iterations + 1):
            acc1 = (q - q_base) * (1.0 / bh2)
            v = v_base + (h * gamma) * acc1
            a = a_base + a_coef * acc1
            t_a = perf()
            f = problem.forces(q, v, t1, False)[0]
            if fast_residual:
                Phi, cf = problem.constraint_residual(q, t1, lam)
            else:
                Phi, Phi_q, _ = problem.constraints(q, t1)
                cf = _rmatvec(_as_sparse(Phi_q, (m, n)), lam, n)
            Ma = problem.mass_product(a, t1) if fast_mass else M @ a
            cnt["time_residual"] += perf() - t_a
            r = Ma + f + cf
            R[:n] = s * r
            R[n:] = Phi
            phi_norm = _amax(Phi)
            if fac is not None:
                # residual relative to the force level, with the round-off floor of a = beta'(q - q_base)
                F = _amax(Ma) + _amax(f) + _amax(cf)
                if not nw.finite(F, phi_norm):
                    break
                res = _amax(r / (self.force_tol * F + nw.qscale * fac.floor_unit))
                if nw.converged(k, res, phi_norm, F):
                    break
            if k == self.max_iterations:
                nw.exhausted(k, phi_norm)
                break
            try:
                if fac is None or not self.modified_newton:
                    fac = self._build(problem, q, v, lam, t1, h, M, key)
                    built_at = k
                    rot = None
                    info.factorizations += 1
                dx = self._solve(problem, fac, R, cnt, rot)
                dnorm = _amax(dx[:n] if scale is None else dx[:n] * scale)
                if nw.dq_prev is not None:
                    theta, small = nw.contraction(dnorm)
                    if built_at != k and nw.slow(theta, small, dnorm, k):
                        # reused matrix contracts too slowly: re-evaluate at the current iterate and redo the solve
                        fac = self._build(problem, q, v, lam, t1, h, M, key)
                        built_at = k
                        rot = None
                        info.factorizations += 1
                        dx = fac.solve(R, cnt)
                        dnorm = _amax(dx[:n] if scale is None else dx[:n] * scale)
                        theta, small = nw.contraction(dnorm)
                    nw.theta = theta
                    if nw.diverges(theta, small):
                        break
            except NewtonFailure as exc:
                info.reason = exc.reason or str(exc)
                break
            nw.increment(dnorm)
            q = q - dx[:n]
            lam = lam - dx[n:] * (1.0 / s)
        self._finish(problem, state, t1, h, info, nw, k, None if r is None else _amax(r))
        return AlphaState(float(t1), q, v, a, acc1, lam, q - state.q, h,
                          dq_prev=state.dq_last, h_prev=state.h_last), info

    def _step_compiled(self, problem, state, t1, h, scale):
        """One step on the compiled path: ``_step_numpy``'s iteration (the same monitor, the same decisions),
        its vector arithmetic in saddle_lu_nb kernels on one work array W per step, LU and solves compiled."""
        kn = self.kernels
        n, m = problem.n_coords, problem.n_constraints
        am, af, beta, gamma = self.alpha_m, self.alpha_f, self.beta, self.gamma
        bh2 = beta * h * h
        s = bh2 if self.scaled else 1.0
        info = StepInfo()
        cnt = self._counters
        a_coef = (1.0 - am) / (1.0 - af)
        inv_bh2, hg, inv_s = 1.0 / bh2, h * gamma, 1.0 / s
        W = np.empty((kn.W_ROWS, n))
        history = self._has_history(state)
        coefs = np.array([h, state.h_last, state.h_prev, beta, gamma, am, af, bh2, inv_bh2, hg, a_coef])
        qmax = kn.start(W, state.q, state.v, state.acc, state.a, state.dq_last if history else state.q,
                        state.dq_prev if history else state.q, coefs, history)
        q, v, a = W[kn.W_Q], W[kn.W_V], W[kn.W_A]
        if not history:
            q[:] = W[kn.W_QB] + bh2 * self._predict(state, h)
            qmax = _amax(q)
            kn.iterate(W, inv_bh2, hg, a_coef)
        lam = state.lam.copy()
        key = (problem, n, m)
        fac = self._reusable(problem, n, m, h, True)
        built_at = -1
        rot = None if fac is None else self._rotation(problem, fac, q, t1)
        tri = _triples(problem)
        R = np.empty(n + m)
        dx = np.empty(n + m)
        nw = _NewtonMonitor(self, info, 1.0 + qmax)
        qscale = nw.qscale
        force_tol = self.force_tol
        perf = time.perf_counter
        r_norm = 0.0
        for k in range(self.max_iterations + 1):
            t_a = perf()
            f = problem.forces(q, v, t1, False)[0]
            Phi, cf = problem.constraint_residual(q, t1, lam)
            Ma = problem.mass_product(a, t1)
            cnt["time_residual"] += perf() - t_a
            # R = [s r, Phi], the norms and the residual test in one pass
            phi_norm, F, res, r_norm = kn.residual(Ma, f, cf, Phi, _NO_ARRAY if fac is None else fac.floor_unit,
                                                   R, s, force_tol, qscale)
            if fac is not None:
                if not nw.finite(F, phi_norm):
                    break
                if nw.converged(k, res, phi_norm, F):
                    break
            if k == self.max_iterations:
                nw.exhausted(k, phi_norm)
                break
            try:
                if fac is None or not self.modified_newton:
                    fac = self._build(problem, q, v, lam, t1, h, None, key)
                    built_at = k
                    rot = None
                    info.factorizations += 1
                dnorm = fac.solve_turned(R, cnt, tri, rot, scale, dx)[1]
                if nw.dq_prev is not None:
                    theta, small = nw.contraction(dnorm)
                    if built_at != k and nw.slow(theta, small, dnorm, k):
                        fac = self._build(problem, q, v, lam, t1, h, None, key)
                        built_at = k
                        rot = None
                        info.factorizations += 1
                        dnorm = fac.solve_turned(R, cnt, tri, None, scale, dx)[1]
                        theta, small = nw.contraction(dnorm)
                    nw.theta = theta
                    if nw.diverges(theta, small):
                        break
            except NewtonFailure as exc:
                info.reason = exc.reason or str(exc)
                break
            nw.increment(dnorm)
            kn.update(W, lam, dx, inv_s, inv_bh2, hg, a_coef)      # q, lam and with them acc, v, a
        self._finish(problem, state, t1, h, info, nw, k, r_norm)
        X = kn.finish(W, state.q)
        return AlphaState(float(t1), X[0], X[1], X[2], X[3], lam, X[4], h,
                          dq_prev=state.dq_last, h_prev=state.h_last), info

    # ------------------------------------------------------------------------------------------------------------
    def local_error(self, old: AlphaState, new: AlphaState, scale=None):
        """Estimated local truncation error of the step old -> new in q, weighted by ``scale`` [length].

        Inserting the smooth solution into the update formula for q (module docstring) with
        acc_n = a(t_n + (alpha_m - alpha_f) h) + O(h^2) gives

            q_{n+1} - q(t_{n+1}) = (beta + (alpha_m - alpha_f)/2 - 1/6) h^3 dddq + O(h^4),

        and h dddq ~ acc_{n+1} - acc_n, so e = c_e h^2 (acc_{n+1} - acc_n) with c_e = beta + (alpha_m - alpha_f)/2
        - 1/6 (0.0864 for rho_inf = 0.8; the Zienkiewicz-Xie estimator of Newmark, extended by the alpha shift).
        ``scale`` (n,) converts each coordinate's error into a length (1 for positions, a slope's lever arm
        for gradients); the result is max_i |e_i| scale_i.  Where the step does not resolve a mode (omega h
        >~ 1) the estimate is of the size of that mode's motion itself, which is what a step-size controller
        must see.
        """
        h = new.t - old.t
        if self.kernels is not None:
            return self.kernels.local_error(new.acc, old.acc, self.error_coefficient * h * h,
                                            _NO_ARRAY if scale is None else np.ascontiguousarray(scale, float))
        e = np.abs(self.error_coefficient * h * h * (new.acc - old.acc))
        if scale is not None:
            e = e * scale
        return float(np.max(e, initial=0.0))

    @property
    def error_coefficient(self):
        """c_e of ``local_error``: beta + (alpha_m - alpha_f)/2 - 1/6 [-]."""
        return self.beta + 0.5 * (self.alpha_m - self.alpha_f) - 1.0 / 6.0

    def advance(self, problem, state: AlphaState, t_end, h, *, h_min=None, tolerance=None,
                error_scale=None, max_attempts=None) -> tuple[AlphaState, AdvanceStats]:
        """Integrate from state.t to exactly t_end with steps <= h; halve on Newton failure.

        Step sizes: ``StepController`` (fixed steps for ``tolerance`` None, else each accepted step has
        ``local_error`` <= tolerance; the proposal survives between calls in ``AlphaState.h_next``).

        Parameters
        ----------
        problem : DAEProblem
        state : AlphaState
            Accepted state at the start [s, ...].
        t_end : float
            End time [s], >= state.t.  The last step lands on it exactly; a remainder between h and 2h is split
            into two equal steps instead of leaving a tiny last step.  A remainder below StepController.SLACK h
            (round-off of the caller's time arithmetic) only relabels the state's time.
        h : float
            Nominal (maximum) step size [s].
        h_min : float, optional
            Smallest step tried after repeated halving [s]; default h * DEFAULT_MIN_STEP_FRACTION.
        tolerance : float, optional
            Local error per step [m] for the adaptive policy; None: fixed steps.
        error_scale : ndarray (n,) or callable t -> ndarray (n,), optional
            Lever arm of each coordinate [m per coordinate unit]: weights the local error (``local_error``) and
            Newton's increment test (module docstring), so that a slope or a cross-section gradient counts by
            the displacement it gives a material point.  None: unweighted.
        max_attempts : int, optional
            Work budget: the most step attempts (accepted and rejected) this call may make; one more raises
            ``WorkBudgetExceeded`` with the state reached.  None: no limit.

        Returns
        -------
        (AlphaState, AdvanceStats)

        Raises
        ------
        NewtonFailure
            when a step fails at h_min (message gives t and the reason).
        WorkBudgetExceeded
            when ``max_attempts`` step attempts did not reach t_end.
        """
        h = float(h)
        t_end = float(t_end)
        if not (np.isfinite(h) and h > 0.0):
            raise ValueError(f"step size h must be > 0 s, got {h!r}")
        if h_min is None:
            h_min = h * self.DEFAULT_MIN_STEP_FRACTION
        h_min = float(h_min)
        if not (np.isfinite(h_min) and 0.0 < h_min <= h):
            raise ValueError(f"h_min must be in (0, h], got {h_min!r}")
        if not np.isfinite(t_end) or t_end < state.t - StepController.SLACK * h:
            raise ValueError(f"t_end={t_end!r} is before the state time {state.t!r}")
        if tolerance is not None:
            tolerance = float(tolerance)
            if not (np.isfinite(tolerance) and tolerance > 0.0):
                raise ValueError(f"tolerance must be > 0 m, got {tolerance!r}")
        ctl = StepController(h, h_min, tolerance, state.h_next)
        stats = AdvanceStats()
        c0 = dict(self._counters)
        t_start = time.perf_counter()
        while True:
            t_next = ctl.next_time(state.t, t_end)
            if t_next is None:
                # round-off remainder (|t_end - t| <= 1e-9 h): relabel the time instead of a degenerate step
                if state.t != t_end:
                    state = dataclasses.replace(state, t=t_end)
                break
            h_try = t_next - state.t
            if max_attempts is not None and stats.steps + stats.rejected >= max_attempts:
                self._fill(stats, c0, t_start)
                raise WorkBudgetExceeded(f"generalized-alpha stopped at t={state.t:.9g} s after {max_attempts} step "
                                         f"attempts (the work budget of one call), {t_end - state.t:.3g} s short "
                                         f"of t_end={t_end:.9g} s; last step h={h_try:.3g} s",
                                         t=state.t, h=h_try, reason="work budget")
            scale = error_scale(t_next) if callable(error_scale) else error_scale
            try:
                new_state, info = self._step_to(problem, state, t_next, scale)
            except NewtonFailure as exc:
                stats.rejected += 1
                stats.failures.append((state.t, h_try, exc.reason))
                if exc.info is not None:
                    stats.newton_iterations += exc.info.iterations
                if not ctl.newton_failed(h_try):
                    self._fill(stats, c0, t_start)
                    raise NewtonFailure(f"generalized-alpha gave up at t={state.t:.9g} s: step h={h_try:.3g} s "
                                        f"failed and h_min={h_min:.3g} s is reached; last reason: {exc.reason}",
                                        t=state.t, h=h_try, reason=exc.reason, info=exc.info) from exc
                continue
            err = 0.0
            if ctl.adaptive:
                err = self.local_error(state, new_state, scale) / tolerance
                if err > 1.0:
                    stats.rejected += 1
                    stats.error_rejected += 1
                    stats.newton_iterations += info.iterations
                    stats.failures.append((state.t, h_try, f"local error {err:.3g} x tolerance"))
                    if ctl.rejected_step(err, h_try) is None:
                        self._fill(stats, c0, t_start)
                        raise NewtonFailure(f"generalized-alpha gave up at t={state.t:.9g} s: the local error "
                                            f"{err:.3g} x tolerance needs a step below h_min={h_min:.3g} s",
                                            t=state.t, h=h_try, reason="local error", info=info)
                    continue
                stats.max_error = max(stats.max_error, err)
            ctl.accepted(err, h_try)
            state = new_state
            stats.steps += 1
            stats.newton_iterations += info.iterations
            stats.max_constraint_norm = max(stats.max_constraint_norm, info.constraint_norm)
            stats.min_step = min(stats.min_step, h_try)
            stats.max_step = max(stats.max_step, h_try)
        if ctl.adaptive:
            state = dataclasses.replace(state, h_next=ctl.h_cur)
        self._fill(stats, c0, t_start)
        return state, stats

    def _fill(self, stats, c0, t_start):
        """Copy the timing counters accumulated since c0 into stats."""
        for key in ("time_residual", "time_jacobian", "time_factorization", "time_solve"):
            setattr(stats, key, self._counters[key] - c0[key])
        stats.factorizations = self._counters["factorizations"] - c0["factorizations"]
        stats.time_total = time.perf_counter() - t_start


__all__ = ["AlphaState", "StepInfo", "AdvanceStats", "NewtonFailure", "WorkBudgetExceeded", "GeneralizedAlpha",
           "DAEProblem", "SaddleLayout", "StepController"]
