"""Assumed-modes (Galerkin) reference model of an axially moving cantilever, optionally on a spinning hub.

This is the independent reference against which the ANCF boom is checked on the paper's section-3
validation case (Shen, Li, Liu, Hu, Figs. 2-3).  It imports nothing from ``fmus`` and uses numpy/scipy only.

Kinematics
----------
Hub (rotating) frame ``x y z`` spinning at the constant rate ``Omega`` about the global ``Z = z`` axis.  The
clamp sits at radius ``R`` (``hub_radius``) on the rotating x axis; the beam occupies ``0 <= x <= L(t)``
measured from the clamp.  The whole beam slides out of the clamp: every material point moves outward with the
axial speed ``v(t) = L_dot`` (axial strain neglected), so the tip ``x = L(t)`` is a material point and
material enters the domain at ``x = 0``.  Transverse deflections are Eulerian fields ``w(x, t)`` (z, out of
the rotation plane, bending stiffness ``E I_z``) and ``u(x, t)`` (y, in the rotation plane, ``E I_y``).  The
material derivative is ``D/Dt = d/dt + v d/dx``; because ``v`` does not depend on ``x``, ``D/Dt`` commutes
with ``d/dx``.

Acceleration of a material point (rotating frame, ``Omega x``-vector ``Omega e_z``)::

    r     = (R + x) e_x + u e_y + w e_z
    a_rel = v_dot e_x + (D2u/Dt2) e_y + (D2w/Dt2) e_z
    a     = a_rel + 2 Omega e_z x v_rel + Omega e_z x (Omega e_z x r)
    a_x   = v_dot - 2 Omega Du/Dt - Omega^2 (R + x)          (the Coriolis part is 2nd order in P u', dropped)
    a_y   = D2u/Dt2 + 2 Omega v - Omega^2 u                   (Coriolis of the axial motion, centrifugal softening)
    a_z   = D2w/Dt2

Axial force (tension ``P > 0``) from axial equilibrium ``dP/dx = rho A a_x`` with the free tip carrying the
tip mass ``m`` (``m a_x(L) = -P(L)``)::

    P(x, t) = -v_dot [m + rho A (L - x)] + Omega^2 [m (R + L) + rho A (R (L - x) + (L^2 - x^2) / 2)]   (A1)

Deploying with ``v_dot > 0`` compresses the beam (the clamp pushes the material), spin stretches it.

Transverse balance of a slice (the force the material right of ``x`` exerts on the left part is
``F_z = -EI w''' + P w'``)::

    rho A a_z + EI_z w'''' - (P w')' = 0                                     (A2)
    rho A a_y + EI_y u'''' - (P u')' = 0                                     (A3)
    x = 0 :  w = w' = 0 ;   x = L :  EI w'' = 0,  m a_z(L) = EI w''' - P(L) w'   (same for u with a_y)

(with ``a_z = D2w/Dt2 = w_tt + 2 v w_xt + v^2 w_xx + v_dot w_x``; inserting (A1) the ``v_dot w_x`` terms
cancel and (A2) becomes the classic ``rho A (w_tt + 2 v w_xt + v^2 w_xx + v_dot (L - x) w_xx) + EI w'''' = 0``
of Tabarrok et al. (1974) for ``Omega = m = 0``.)  A rigidly tilted line ``w = theta x`` sliding along itself
is an exact solution of the inertia/tension part, which fixes the signs of the ``v_dot`` terms.

Weak form (D'Alembert).  Multiply (A2) by a virtual deflection ``dw`` with ``dw(0) = dw'(0) = 0`` and integrate
by parts twice; the tip boundary terms ``(EI w''' - P w') dw(L)`` are exactly the tip-mass inertia::

    int rho A a_z dw dx + m a_z(L) dw(L) + int EI w'' dw'' dx + int P w' dw' dx = 0              (A4)

Galerkin with a time-varying basis (Stylianou-Tabarrok / Al-Bedoor-Khulief).  With ``xi = x / L(t)`` and
``w = sum_i phi_i(xi) a_i(t)``, a material point has ``D xi/Dt = eta = (v / L)(1 - xi)`` and
``D eta/Dt = (v_dot / L - 2 v^2 / L^2)(1 - xi)`` (the paper's Eqs. (14)-(15) with n = j = 1), hence::

    Dw/Dt   = sum [phi_i a_i' + eta phi_i' a_i]
    D2w/Dt2 = sum [phi_i a_i'' + 2 eta phi_i' a_i' + (eta^2 phi_i'' + (D eta/Dt) phi_i') a_i]

(' on ``phi`` is d/dxi).  Inserting into (A4) with ``dw = phi_j`` and ``dx = L dxi`` gives::

    M a'' + C a' + (K_v + K_E + K_P [- Omega^2 M for y]) a = f                                   (A5)
    M   = rho A L M0 + m t t^T                 M0_ji = int phi_j phi_i,   t_j = phi_j(1)
    C   = 2 rho A v C1                          C1_ji = int (1 - xi) phi_j phi_i'
    K_v = rho A [(v^2 / L) K2 + (v_dot - 2 v^2 / L) C1]        K2_ji = int (1 - xi)^2 phi_j phi_i''
    K_E = EI / L^3 S                            S_ji  = int phi_j'' phi_i''
    K_P = (1/L) [m (Omega^2 (R + L) - v_dot) G0 + rho A L (Omega^2 R - v_dot) G1 + Omega^2 rho A L^2/2 G2]
          G0 = int phi_j' phi_i',  G1 = int (1 - xi) phi_j' phi_i',  G2 = int (1 - xi^2) phi_j' phi_i'
    f   = 0 (z);   f = -2 Omega v (rho A L F0 + m t),  F0_j = int phi_j   (y)

The tip-mass contributions to ``C`` and ``K_v`` vanish because ``eta(1) = 0`` (the tip is a material point).
The matrices are non-symmetric in general (pseudo damping / stiffness of the paper, Eqs. (17)-(19)).

Basis.  ``"legendre"`` (default): ``phi_k'' = P_{k-1}(2 xi - 1)``, ``phi_k(0) = phi_k'(0) = 0``,
``k = 1..n``: all polynomials of degree <= n + 1 that satisfy the clamp, which makes ``S`` diagonal, is well
conditioned, contains the cubic initial shape exactly (n >= 2), and converges spectrally.  ``"eigen"``:
clamped-free Euler-Bernoulli eigenfunctions of the current length (the classic choice; slower convergence
because they all have ``phi''' (1) = 0``).  Quadrature: Gauss-Legendre, exact for the polynomial basis.

Initial conditions.  ``w(x, 0) = d (3 x^2 L0 - x^3) / (2 L0^3)`` (static tip-load shape, tip deflection d).
``initial_velocity = "spatial_rest"``: ``dw/dt = 0`` at fixed ``x``, i.e. ``Dw/Dt = v w0'`` (exactly
representable).  ``"material_rest"``: ``Dw/Dt = 0`` as far as the clamp allows -- exact material rest is
impossible, since ``w(0, t) = w'(0, t) = 0`` forces ``d(Dw/Dt)/dx (0) = v w''(0) != 0``; the velocity used
is the one of minimum kinetic energy (``M a' = -rho A v C1 a``), i.e. the mass-weighted projection of
``Dw/Dt = 0`` onto the admissible fields.  The in-plane field starts straight and spatially at rest
(``u = 0``, ``a_y' = 0``; the two conventions coincide for ``u = 0``).

Energy identity (used by the tests).  With ``E = int [rho A (Dw/Dt)^2 + EI w''^2] / 2 dx + m (Dw/Dt)(L)^2 / 2``,
(A2)-(A4) and Reynolds' transport theorem on ``[0, L(t)]`` give exactly::

    dE_z/dt = -v EI w''(0)^2 / 2 - int P w' D(w')/Dt dx                                          (A6)
    dE_y/dt = -v EI u''(0)^2 / 2 - int P u' D(u')/Dt dx + Omega^2 [int rho A u Du/Dt dx + m u Du/Dt |_L]
              - 2 Omega v [int rho A Du/Dt dx + m Du/Dt |_L]

so for ``P = 0`` the transverse energy of a deploying beam (v > 0) decreases and that of a retracting beam
grows (Tabarrok, Leech, Kim 1974).  The Galerkin solution satisfies (A6) only up to its discretisation error,
because ``Dw/Dt`` is not an admissible test function (``d(Dw/Dt)/dx (0) != 0``).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Union

import numpy as np
from numpy.polynomial.legendre import Legendre
from scipy.integrate import solve_ivp
from scipy.linalg import eig
from scipy.optimize import brentq

N_QUAD = 96                # Gauss points on [0, 1]: exact for the polynomial basis, < 1e-14 for eigenfunctions
RTOL = 1e-10               # solve_ivp relative tolerance (the brief asks for 1e-10)
ATOL_FRACTION = 1e-10      # absolute tolerance as a fraction of the initial tip deflection (or of 1 mm)
INITIAL_VELOCITIES = ("spatial_rest", "material_rest")
BASES = ("legendre", "eigen")

SpeedLike = Union[float, Callable[[float], tuple]]


@dataclass(frozen=True)
class MovingBeamCase:
    """Axially moving cantilever on an optionally spinning hub (paper section 3, Figs. 2-3).

    Parameters
    ----------
    length0 : float
        Initial free length L(0) [m].
    speed : float or callable
        Axial speed v = L_dot [m/s] (> 0 deploys, < 0 retracts, 0 fixed), or a callable ``t -> (v, v_dot)``
        [m/s, m/s2] for a variable speed (L is then integrated with the motion).
    duration : float
        Simulated time [s].
    E : float
        Young's modulus [Pa].
    rho : float
        Density [kg/m3].
    A : float
        Cross-section area [m2].
    I_z : float
        Second moment for bending in z, out of the rotation plane [m4].
    I_y : float
        Second moment for bending in y, in the rotation plane [m4].
    tip_mass : float
        Point mass at the tip [kg] (no rotary inertia).
    omega : float
        Constant hub spin rate about Z [rad/s].
    hub_radius : float
        Radius of the clamp from the spin axis [m].
    tip_deflection0 : float
        Initial tip deflection in z of the static tip-load shape [m].
    initial_velocity : str
        ``"spatial_rest"`` (dw/dt = 0 at fixed x) or ``"material_rest"`` (minimum-energy Dw/Dt ~ 0).
    """

    length0: float
    speed: SpeedLike
    duration: float
    E: float
    rho: float
    A: float
    I_z: float
    I_y: float
    tip_mass: float = 0.0
    omega: float = 0.0
    hub_radius: float = 0.0
    tip_deflection0: float = 5e-3
    initial_velocity: str = "spatial_rest"

    def __post_init__(self):
        positive = {"length0": "boom.initial_length", "E": "boom.youngs_modulus", "rho": "boom.density",
                    "A": "boom.area", "I_z": "boom.I_z", "I_y": "boom.I_y"}
        for name, key in positive.items():
            value = getattr(self, name)
            if not np.isfinite(value) or value <= 0.0:
                raise ValueError(f"{name} ({key}) must be finite and > 0, got {value!r}")
        for name, key in {"tip_mass": "boom.tip_mass", "hub_radius": "hub.radius",
                          "duration": "run.end_time"}.items():
            value = getattr(self, name)
            if not np.isfinite(value) or value < 0.0:
                raise ValueError(f"{name} ({key}) must be finite and >= 0, got {value!r}")
        for name, key in {"omega": "hub.spin_rate", "tip_deflection0": "boom.initial_tip_deflection"}.items():
            if not np.isfinite(getattr(self, name)):
                raise ValueError(f"{name} ({key}) must be finite, got {getattr(self, name)!r}")
        if self.initial_velocity not in INITIAL_VELOCITIES:
            raise ValueError(f"initial_velocity must be one of {INITIAL_VELOCITIES}, "
                             f"got {self.initial_velocity!r}")
        if not callable(self.speed):
            if not np.isfinite(self.speed):
                raise ValueError(f"speed (deployment.speed) must be finite, got {self.speed!r}")
            if self.length0 + self.speed * self.duration <= 0.0:
                raise ValueError(f"speed (deployment.speed) = {self.speed!r} m/s retracts the beam to "
                                 f"L = {self.length0 + self.speed * self.duration!r} m <= 0 "
                                 f"within duration {self.duration!r} s")


def paper_section3_case(**overrides) -> MovingBeamCase:
    """The paper's section-3 beam (Figs. 2-3): 1.8 m extruded at 0.1 m/s for 10 s, 5 mm tip deflection.

    ``I_z`` = the paper's I (bending in z); ``I_y = width^3 height / 12`` of the rectangle with
    ``width * height = A`` and ``height^2 = 12 I / A`` (width 0.154 m, height 9.52 mm).
    """
    A, I = 1.4661e-3, 1.1073e-8
    height = np.sqrt(12.0 * I / A)
    width = A / height
    values = dict(length0=1.8, speed=0.1, duration=10.0, E=68.335e9, rho=2738.6, A=A, I_z=I,
                  I_y=width**3 * height / 12.0)
    values.update(overrides)
    return MovingBeamCase(**values)


def clamped_free_roots(n: int) -> np.ndarray:
    """First n roots beta_k of 1 + cos(beta) cosh(beta) = 0 (clamped-free Euler-Bernoulli beam) [-]."""
    g = lambda b: np.cos(b) + 1.0 / np.cosh(b)   # same roots, bounded
    return np.array([brentq(g, (k - 1) * np.pi + 1e-9, k * np.pi, xtol=1e-15) for k in range(1, n + 1)])


def _eigen_functions(beta: np.ndarray, xi: np.ndarray):
    """Clamped-free modes phi = cosh - cos - sigma (sinh - sin) and two xi-derivatives, overflow-free."""
    b = beta[None, :]
    x = xi[:, None]
    em = np.exp(-b)
    sigma = (np.cosh(b) + np.cos(b)) / (np.sinh(b) + np.sin(b))
    # (1 - sigma) e^{b x} = 2 (sin b - cos b - e^{-b}) e^{b (x - 1)} / (1 - e^{-2b} + 2 sin b e^{-b})
    grow = 2.0 * (np.sin(b) - np.cos(b) - em) * np.exp(b * (x - 1.0)) / (1.0 - em**2 + 2.0 * np.sin(b) * em)
    decay = (1.0 + sigma) * np.exp(-b * x)
    c, s = np.cos(b * x), np.sin(b * x)
    phi = 0.5 * (grow + decay) - c + sigma * s
    dphi = b * (0.5 * (grow - decay) + s + sigma * c)
    d2phi = b**2 * (0.5 * (grow + decay) + c - sigma * s)
    return phi, dphi, d2phi


class ModalBasis:
    """Shape functions phi_i(xi) on [0, 1] and the xi-integrals of Eq. (A5) (length independent)."""

    def __init__(self, n_modes: int, kind: str = "legendre"):
        if kind not in BASES:
            raise ValueError(f"basis must be one of {BASES}, got {kind!r}")
        if int(n_modes) != n_modes or n_modes < 2:
            raise ValueError(f"n_modes must be an integer >= 2, got {n_modes!r}")
        n = int(n_modes)
        self.n, self.kind = n, kind
        g, wq = np.polynomial.legendre.leggauss(N_QUAD)
        xi, wq = 0.5 * (g + 1.0), 0.5 * wq
        ends = np.array([0.0, 1.0])
        if kind == "legendre":
            polys = [Legendre.basis(k, domain=[0.0, 1.0]) for k in range(n)]
            table = lambda p, x: np.column_stack([q(x) for q in p])
            d2 = [p for p in polys]
            d1 = [p.integ(1, lbnd=0.0) for p in polys]
            d0 = [p.integ(2, lbnd=0.0) for p in polys]
            phi, dphi, d2phi = table(d0, xi), table(d1, xi), table(d2, xi)
            end0, end1, end2 = table(d0, ends), table(d1, ends), table(d2, ends)
        else:
            beta = clamped_free_roots(n)
            phi, dphi, d2phi = _eigen_functions(beta, xi)
            end0, end1, end2 = _eigen_functions(beta, ends)
        self.root_d2 = end2[0]                       # phi_i''(0)
        self.tip, self.tip_d1 = end0[1], end1[1]     # phi_i(1), phi_i'(1)
        self.xi, self.wq = xi, wq
        self.phi, self.dphi, self.d2phi = phi, dphi, d2phi
        integral = lambda f, a, b: (a * (wq * f)[:, None]).T @ b   # X_ji = int f phi_a,j phi_b,i
        one = np.ones_like(xi)
        self.M0 = integral(one, phi, phi)
        self.C1 = integral(1.0 - xi, phi, dphi)
        self.K2 = integral((1.0 - xi) ** 2, phi, d2phi)
        self.S = integral(one, d2phi, d2phi)
        self.G0 = integral(one, dphi, dphi)
        self.G1 = integral(1.0 - xi, dphi, dphi)
        self.G2 = integral(1.0 - xi**2, dphi, dphi)
        self.X1 = integral(xi, phi, dphi)            # for dw/dt = 0 at fixed x
        self.F0 = wq @ phi


def _speed_function(case: MovingBeamCase):
    """Return t -> (v, v_dot) [m/s, m/s2]."""
    if callable(case.speed):
        return lambda t: tuple(float(s) for s in case.speed(t))
    v = float(case.speed)
    return lambda t: (v, 0.0)


def system_matrices(case: MovingBeamCase, basis: ModalBasis, L: float, v: float, v_dot: float,
                    direction: str = "z"):
    """Matrices M, C, K and load f of Eq. (A5) at one instant.

    Parameters
    ----------
    case : MovingBeamCase
        Beam, hub and tip data.
    basis : ModalBasis
        Shape functions.
    L : float
        Current free length [m].
    v, v_dot : float
        Axial speed [m/s] and acceleration [m/s2].
    direction : {"z", "y"}
        Out-of-plane (``E I_z``) or in-plane (``E I_y``, with Coriolis load and centrifugal softening).

    Returns
    -------
    M, C, K : ndarray, shape (n, n)
        Mass [kg], pseudo-damping [kg/s] and stiffness [N/m] in ``M a'' + C a' + K a = f``.
    f : ndarray, shape (n,)
        Generalised load [N].
    """
    if not L > 0.0:
        raise ValueError(f"speed (deployment.speed) drives the length to L = {L!r} m <= 0")
    b, m, rhoA, Om2, R = basis, case.tip_mass, case.rho * case.A, case.omega**2, case.hub_radius
    EI = case.E * (case.I_z if direction == "z" else case.I_y)
    M = rhoA * L * b.M0 + m * np.outer(b.tip, b.tip)
    C = 2.0 * rhoA * v * b.C1
    K_v = rhoA * ((v**2 / L) * b.K2 + (v_dot - 2.0 * v**2 / L) * b.C1)
    K_E = EI / L**3 * b.S
    K_P = (m * (Om2 * (R + L) - v_dot) * b.G0 + rhoA * L * (Om2 * R - v_dot) * b.G1
           + 0.5 * Om2 * rhoA * L**2 * b.G2) / L
    K = K_v + K_E + K_P
    if direction == "y":
        K = K - Om2 * M
        f = -2.0 * case.omega * v * (rhoA * L * b.F0 + m * b.tip)
    else:
        f = np.zeros(b.n)
    return M, C, K, f


def axial_force(case: MovingBeamCase, x, L: float, v_dot: float):
    """Axial tension P(x, t) of Eq. (A1) [N] at positions x [m] from the clamp."""
    x = np.asarray(x, dtype=float)
    rhoA, m, Om2, R = case.rho * case.A, case.tip_mass, case.omega**2, case.hub_radius
    return (-v_dot * (m + rhoA * (L - x))
            + Om2 * (m * (R + L) + rhoA * (R * (L - x) + 0.5 * (L**2 - x**2))))


def natural_frequencies(case: MovingBeamCase, length: float | None = None, n_modes: int = 6,
                        direction: str = "z", basis: str = "legendre") -> np.ndarray:
    """Free-vibration angular frequencies of the fixed-length beam (v = v_dot = 0) on the spinning hub.

    Parameters
    ----------
    case : MovingBeamCase
        Beam data; its speed is ignored.
    length : float, optional
        Beam length [m]; default ``case.length0``.
    n_modes : int
        Number of basis functions.
    direction : {"z", "y"}
        Out-of-plane or in-plane bending.
    basis : {"legendre", "eigen"}
        Shape functions.

    Returns
    -------
    ndarray, shape (n_modes,)
        Ascending angular frequencies [rad/s] (negative omega^2 returned as negative frequencies).
    """
    L = case.length0 if length is None else float(length)
    M, _, K, _ = system_matrices(case, ModalBasis(n_modes, basis), L, 0.0, 0.0, direction)
    lam = np.sort(eig(K, M, right=False).real)
    return np.sign(lam) * np.sqrt(np.abs(lam))


def _initial_state(case: MovingBeamCase, basis: ModalBasis, v: float):
    """Modal coordinates and rates at t = 0 for both directions."""
    L0, d, b = case.length0, case.tip_deflection0, basis
    M = case.rho * case.A * L0 * b.M0 + case.tip_mass * np.outer(b.tip, b.tip)
    w0 = 0.5 * d * (3.0 * b.xi**2 - b.xi**3)       # static tip-load shape in xi = x / L0
    load = case.rho * case.A * L0 * (b.phi.T @ (b.wq * w0)) + case.tip_mass * b.tip * d
    a0 = np.linalg.solve(M, load)                   # mass-weighted projection (exact for "legendre")
    rhoA = case.rho * case.A
    if case.initial_velocity == "spatial_rest":      # sum phi a' = xi (v / L) sum phi' a
        rhs = rhoA * v * (b.X1 @ a0) + case.tip_mass * (v / L0) * b.tip * (b.tip_d1 @ a0)
    else:                                            # min kinetic energy of Dw/Dt
        rhs = -rhoA * v * (b.C1 @ a0)
    adot0 = np.linalg.solve(M, rhs)
    return a0, adot0


def simulate(case: MovingBeamCase, t_eval, n_modes: int = 6, basis: str = "legendre",
             method: str = "DOP853", rtol: float = RTOL) -> dict:
    """Integrate Eq. (A5) for the out-of-plane and in-plane deflections.

    Parameters
    ----------
    case : MovingBeamCase
        The case.
    t_eval : array_like
        Output times [s], increasing, within ``[0, case.duration]``.
    n_modes : int
        Basis functions per direction (converged at 6-8 for the section-3 case).
    basis : {"legendre", "eigen"}
        Shape functions (see module docstring).
    method : str
        ``solve_ivp`` method (``"DOP853"`` or ``"Radau"``).
    rtol : float
        Relative tolerance of ``solve_ivp``.

    Returns
    -------
    dict
        ``t`` [s], ``tip_z`` and ``tip_y`` (tip deflections in the rotating hub frame) [m], ``L`` [m],
        ``v`` [m/s], ``v_dot`` [m/s2], modal coordinates ``a_z``, ``adot_z``, ``a_y``, ``adot_y``
        (shape (len(t), n_modes)), and ``basis`` (the ModalBasis used).
    """
    t_eval = np.asarray(t_eval, dtype=float)
    if t_eval.ndim != 1 or t_eval.size == 0 or np.any(np.diff(t_eval) < 0.0):
        raise ValueError("t_eval must be a non-empty increasing 1-D array")
    if t_eval[0] < 0.0 or t_eval[-1] > case.duration * (1.0 + 1e-12):
        raise ValueError(f"t_eval must lie in [0, duration = {case.duration!r} s], "
                         f"got [{t_eval[0]!r}, {t_eval[-1]!r}]")
    b = ModalBasis(n_modes, basis)
    n = b.n
    speed = _speed_function(case)
    v0, _ = speed(0.0)
    a0, adot0 = _initial_state(case, b, v0)
    spinning = case.omega != 0.0

    def rhs(t, y):
        L = y[-1]
        v, v_dot = speed(t)
        out = np.empty_like(y)
        blocks = ("z", "y") if spinning else ("z",)
        for k, direction in enumerate(blocks):
            a, adot = y[2 * k * n:(2 * k + 1) * n], y[(2 * k + 1) * n:(2 * k + 2) * n]
            M, C, K, f = system_matrices(case, b, L, v, v_dot, direction)
            out[2 * k * n:(2 * k + 1) * n] = adot
            out[(2 * k + 1) * n:(2 * k + 2) * n] = np.linalg.solve(M, f - C @ adot - K @ a)
        out[-1] = v
        return out

    y0 = [a0, adot0] + ([np.zeros(n), np.zeros(n)] if spinning else []) + [[case.length0]]
    y0 = np.concatenate(y0)
    scale = max(abs(case.tip_deflection0), 1e-3)
    atol = np.full(y0.size, ATOL_FRACTION * scale)
    atol[-1] = ATOL_FRACTION * case.length0
    sol = solve_ivp(rhs, (0.0, float(t_eval[-1])), y0, method=method, t_eval=t_eval, rtol=rtol, atol=atol)
    if not sol.success:
        raise RuntimeError(f"solve_ivp failed: {sol.message}")
    Y = sol.y.T
    a_z, adot_z = Y[:, :n], Y[:, n:2 * n]
    if spinning:
        a_y, adot_y = Y[:, 2 * n:3 * n], Y[:, 3 * n:4 * n]
    else:
        a_y, adot_y = np.zeros_like(a_z), np.zeros_like(a_z)
    vv = np.array([speed(t) for t in sol.t])
    return dict(t=sol.t, tip_z=a_z @ b.tip, tip_y=a_y @ b.tip, L=Y[:, -1], v=vv[:, 0], v_dot=vv[:, 1],
                a_z=a_z, adot_z=adot_z, a_y=a_y, adot_y=adot_y, basis=b)


def energy_balance(case: MovingBeamCase, result: dict, direction: str = "z") -> dict:
    """Transverse energy and its exact rate, Eq. (A6), evaluated on a simulated Galerkin solution.

    Parameters
    ----------
    case : MovingBeamCase
        The simulated case.
    result : dict
        Output of :func:`simulate`.
    direction : {"z", "y"}
        Which deflection.

    Returns
    -------
    dict
        ``E`` transverse mechanical energy (relative kinetic + bending) [J] and ``power`` = the right-hand
        side of Eq. (A6) [W], both at ``result["t"]``.  ``E(t) - E(0) = int power dt`` holds for the exact
        solution; for the Galerkin solution up to its discretisation error.
    """
    b = result["basis"]
    a, adot = (result["a_z"], result["adot_z"]) if direction == "z" else (result["a_y"], result["adot_y"])
    EI = case.E * (case.I_z if direction == "z" else case.I_y)
    rhoA, m, xi, wq = case.rho * case.A, case.tip_mass, b.xi, b.wq
    E, power = np.empty(len(a)), np.empty(len(a))
    for k, (L, v, v_dot) in enumerate(zip(result["L"], result["v"], result["v_dot"])):
        eta, deta = (v / L) * (1.0 - xi), -v / L
        w, dw, d2w = b.phi @ a[k], b.dphi @ a[k], b.d2phi @ a[k]
        W = b.phi @ adot[k] + eta * dw                           # Dw/Dt
        dW = b.dphi @ adot[k] + deta * dw + eta * d2w            # d(Dw/Dt)/dxi
        W_tip = b.tip @ adot[k]                                  # eta(1) = 0
        E[k] = (0.5 * rhoA * L * (wq @ W**2) + 0.5 * m * W_tip**2
                + 0.5 * EI / L**3 * (wq @ d2w**2))
        P = axial_force(case, xi * L, L, v_dot)
        p = -0.5 * v * EI * (b.root_d2 @ a[k] / L**2) ** 2 - (wq @ (P * dw * dW)) / L
        if direction == "y":
            p += case.omega**2 * (rhoA * L * (wq @ (w * W)) + m * (b.tip @ a[k]) * W_tip)
            p -= 2.0 * case.omega * v * (rhoA * L * (wq @ W) + m * W_tip)
        power[k] = p
    return dict(E=E, power=power)
