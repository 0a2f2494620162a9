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

Bases (all in ``xi``, so the basis moves with ``L(t)``; Gauss-Legendre quadrature, ``N_QUAD`` points):
``"eigen"``: clamped-free Euler-Bernoulli eigenfunctions (the classic choice).  They satisfy both free-end
conditions exactly, which suits the beam without a tip mass; the cubic initial shape is only projected
(tip error 1e-4 at n = 6).  ``"hybrid"``: ``n - 1`` eigenfunctions plus the static tip-load cubic
(orthogonalised): contains the initial shape exactly and can carry a tip shear force, needed with a tip
mass (first tip-mass frequency exact to 1e-12 at n = 6 against 2e-5 for ``"eigen"``).  ``"legendre"``:
``phi_k'' = P_{k-1}(2 xi - 1)``, all polynomials of degree <= n + 1 meeting the clamp; a third, independent
set (slow here: its top Ritz modes are far too stiff).  ``"auto"`` picks ``"eigen"`` without and
``"hybrid"`` with a tip mass.

Initial conditions.  ``w(x, 0) = d (3 x^2 L0 - x^3) / (2 L0^3)`` (static tip-load shape, tip deflection d).
``initial_velocity = "spatial_rest"``: ``dw/dt = 0`` at fixed ``x``, i.e. ``Dw/Dt = v w0'`` (exactly
representable).  ``"material_rest"``: ``Dw/Dt = 0`` as far as the clamp allows -- exact material rest is
impossible, since ``w(0, t) = w'(0, t) = 0`` forces ``d(Dw/Dt)/dx (0) = v w''(0) != 0``; the velocity used
is the one of minimum kinetic energy (``M a' = -rho A v C1 a``), i.e. the mass-weighted projection of
``Dw/Dt = 0`` onto the admissible fields.  ``"grid_rest"``: ``a' = 0``, i.e. ``dw/dt = 0`` at fixed
``xi = x / L`` -- what zero transverse nodal velocities mean on a uniformly stretching finite-element mesh
(nodes at ``x_k = (k - 1) L / n``, paper Eq. (8)), up to the ANCF slope coordinates being physical slopes.
The three differ by ``O(v w0' / (omega d)) ~ 0.6 %`` of the amplitude here, so a comparison at the 0.5 %
level must use the same one.  The in-plane field starts straight and at rest (``u = 0``, ``a_y' = 0``; all
conventions coincide for ``u = 0``).

Energy identity (used by the tests).  With ``E = int [rho A (Dw/Dt)^2 + EI w''^2] / 2 dx + m (Dw/Dt)(L)^2 / 2``,
(A2)-(A4) and Reynolds' transport theorem on ``[0, L(t)]`` give exactly::

    dE_z/dt = -v EI w''(0)^2 / 2 - int P w' D(w')/Dt dx                                          (A6)
    dE_y/dt = -v EI u''(0)^2 / 2 - int P u' D(u')/Dt dx + Omega^2 [int rho A u Du/Dt dx + m u Du/Dt |_L]
              - 2 Omega v [int rho A Du/Dt dx + m Du/Dt |_L]

so for ``P = 0`` the transverse energy of a deploying beam (v > 0) decreases and that of a retracting beam
grows (Tabarrok, Leech, Kim 1974).  The Galerkin solution satisfies (A6) only up to its discretisation error,
because ``Dw/Dt`` is not an admissible test function (``d(Dw/Dt)/dx (0) != 0``) and because the free-end
conditions hold only weakly for bases that do not satisfy them (``"hybrid"``, ``"legendre"``).

Time integration.  (A5) is linear, ``z' = A(t) z``, with ``A`` drifting slowly through ``L(t)``.  Default:
fourth-order Magnus (exponential) steps of ``MAGNUS_CFL`` over the highest Ritz frequency; ``solve_ivp``
(DOP853, rtol 1e-10) is available and is the check (they agree to ~1e-9 of the amplitude, see the tests).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Union

import numpy as np
from numpy.polynomial.legendre import Legendre
from scipy.integrate import solve_ivp
from scipy.linalg import eig, eigh
from scipy.optimize import brentq

N_QUAD = 96                # Gauss points on [0, 1]: exact for the polynomial basis, < 1e-14 for eigenfunctions
RTOL = 1e-10               # solve_ivp relative tolerance (the brief asks for 1e-10)
ATOL_FRACTION = 1e-10      # absolute tolerance per mode, as a fraction of the response scale
MAGNUS_CFL = 1.0           # Magnus step x highest Ritz frequency; ~1e-9 relative tip error (see tests)
INITIAL_VELOCITIES = ("spatial_rest", "material_rest", "grid_rest")
BASES = ("hybrid", "eigen", "legendre")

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
        ``"spatial_rest"`` (dw/dt = 0 at fixed x), ``"material_rest"`` (minimum-energy Dw/Dt ~ 0) or
        ``"grid_rest"`` (dw/dt = 0 at fixed x / L); see the module docstring.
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

    def __init__(self, n_modes: int, kind: str = "eigen"):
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
        elif kind == "eigen":
            beta = clamped_free_roots(n)
            phi, dphi, d2phi = _eigen_functions(beta, xi)
            end0, end1, end2 = _eigen_functions(beta, ends)
        else:
            # n - 1 eigenfunctions plus the static tip-load cubic, orthogonalised against them (int phi^2 = 1)
            beta = clamped_free_roots(n - 1)
            x = np.concatenate([xi, ends])
            f = list(_eigen_functions(beta, x))
            cubic = [0.5 * (3.0 * x**2 - x**3), 0.5 * (6.0 * x - 3.0 * x**2), 0.5 * (6.0 - 6.0 * x)]
            c = f[0][:-2].T @ (wq * cubic[0][:-2])     # <cubic, phi_k>, the phi_k being orthonormal
            extra = [cu - fk @ c for cu, fk in zip(cubic, f)]
            norm = np.sqrt(wq @ extra[0][:-2] ** 2)
            f = [np.column_stack([fk, e / norm]) for fk, e in zip(f, extra)]
            (phi, end0), (dphi, end1), (d2phi, end2) = [(fk[:-2], fk[-2:]) for fk in f]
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


def _resolve_basis(case: MovingBeamCase, basis: str) -> str:
    """Map ``"auto"`` to a basis: clamped-free eigenfunctions without a tip mass (they meet both free-end
    conditions exactly), else the hybrid set (the tip shear EI w''' = m a_z needs a function with
    phi'''(1) != 0; pure eigenfunctions then converge only algebraically)."""
    if basis == "auto":
        return "eigen" if case.tip_mass == 0.0 else "hybrid"
    return basis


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
                        direction: str = "z", basis: str = "auto") -> np.ndarray:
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
    basis : {"auto", "eigen", "hybrid", "legendre"}
        Shape functions (``"auto"`` as in :func:`simulate`).

    Returns
    -------
    ndarray, shape (n_modes,)
        Ascending angular frequencies [rad/s] (negative omega^2 returned as negative frequencies).
    """
    L = case.length0 if length is None else float(length)
    M, _, K, _ = system_matrices(case, ModalBasis(n_modes, _resolve_basis(case, basis)), L, 0.0, 0.0,
                                 direction)
    lam = np.sort(eig(K, M, right=False).real)
    return np.sign(lam) * np.sqrt(np.abs(lam))


def _initial_state(case: MovingBeamCase, basis: ModalBasis, v: float):
    """Modal coordinates and rates at t = 0 for both directions."""
    L0, d, b = case.length0, case.tip_deflection0, basis
    M = case.rho * case.A * L0 * b.M0 + case.tip_mass * np.outer(b.tip, b.tip)
    w0 = 0.5 * d * (3.0 * b.xi**2 - b.xi**3)       # static tip-load shape in xi = x / L0
    load = case.rho * case.A * L0 * (b.phi.T @ (b.wq * w0)) + case.tip_mass * b.tip * d
    a0 = np.linalg.solve(M, load)                   # mass-weighted projection (exact for hybrid, legendre)
    rhoA = case.rho * case.A
    if case.initial_velocity == "spatial_rest":      # sum phi a' = xi (v / L) sum phi' a
        rhs = rhoA * v * (b.X1 @ a0) + case.tip_mass * (v / L0) * b.tip * (b.tip_d1 @ a0)
    elif case.initial_velocity == "material_rest":   # min kinetic energy of Dw/Dt
        rhs = -rhoA * v * (b.C1 @ a0)
    else:                                            # grid_rest: w frozen at fixed xi
        rhs = np.zeros(b.n)
    adot0 = np.linalg.solve(M, rhs)
    return a0, adot0


class _ModalOperator:
    """Fast evaluation of Eq. (A5) for one direction in fixed modal coordinates ``a = T q``.

    ``T`` holds the Ritz modes of the non-moving beam at ``L0`` (columns scaled to unit maximum
    deflection), so each state component is one vibration mode in metres and the absolute tolerance of
    the integrator means the same thing for every mode.  ``M^-1`` is applied through Sherman-Morrison
    (``M = rho A L M0 + m t t^T``), so every matrix product is precomputed and only 14 scalar
    coefficients depend on time: ``q'' = -(c(t) @ W) [q; q'] + g(t)``.
    """

    NAMES = ("C1", "K2", "S", "G0", "G1", "G2")

    def __init__(self, case: MovingBeamCase, basis: ModalBasis, direction: str):
        self.case, self.direction = case, direction
        b, rhoA, n = basis, case.rho * case.A, basis.n
        M, _, K, _ = system_matrices(case, b, case.length0, 0.0, 0.0, direction)
        if direction == "y":
            K = K + case.omega**2 * M            # keep the pencil positive definite
        lam, T = eigh(0.5 * (K + K.T), M)
        self.omega_ritz = np.sqrt(lam)               # Ritz frequencies at L0 [rad/s]
        T = T / np.max(np.abs(np.vstack([b.phi, b.tip[None, :]]) @ T), axis=0)
        self.T, self.T_inv = T, np.linalg.inv(T)
        tq = T.T @ b.tip
        B0 = np.linalg.inv(T.T @ b.M0 @ T)
        B1 = B0 @ np.outer(tq, tq) @ B0
        X = np.array([T.T @ getattr(b, name) @ T for name in self.NAMES])
        W = np.zeros((14, n, 2 * n))
        W[0:6, :, :n] = B0 @ X
        W[6:12, :, :n] = B1 @ X
        W[12, :, n:] = B0 @ X[0]
        W[13, :, n:] = B1 @ X[0]
        self.W = W.reshape(14, -1)
        self.tau = tq @ B0 @ tq
        F0q = T.T @ b.F0
        self.g0, self.g1, self.h0, self.h1 = B0 @ F0q, B1 @ F0q, B0 @ tq, B1 @ tq
        self.n, self.rhoA = n, rhoA
        self.EI = case.E * (case.I_z if direction == "z" else case.I_y)

    def linear_part(self, L, v, v_dot):
        """``J`` (n x 2n) [1/s2, 1/s] and ``g`` (n) [m/s2] with ``q'' = J [q; q'] + g``."""
        c, rhoA = self.case, self.rhoA
        if not L > 0.0:
            raise ValueError(f"speed (deployment.speed) drives the length to L = {L!r} m <= 0")
        m, Om2, R = c.tip_mass, c.omega**2, c.hub_radius
        mu = m / (rhoA * L)
        s = mu / (1.0 + mu * self.tau)
        cK = [(v_dot - 2.0 * v**2 / L) / L, v**2 / L**2, self.EI / (rhoA * L**4),
              mu * (Om2 * (R + L) - v_dot) / L, (Om2 * R - v_dot) / L, 0.5 * Om2]
        coef = np.array(cK + [-s * k for k in cK] + [2.0 * v / L, -2.0 * s * v / L])
        J = -(coef @ self.W).reshape(self.n, 2 * self.n)
        if self.direction == "y":
            J[:, :self.n] += Om2 * np.eye(self.n)
            g = -2.0 * c.omega * v * ((self.g0 - s * self.g1) + mu * (self.h0 - s * self.h1))
        else:
            g = np.zeros(self.n)
        return J, g

    def acceleration(self, L, v, v_dot, y):
        """Modal acceleration q'' of Eq. (A5) [m/s2] for the state y = [q, q'] [m, m/s]."""
        J, g = self.linear_part(L, v, v_dot)
        return J @ y + g


def _length_function(case: MovingBeamCase, speed):
    """Return t -> L(t) [m]: exact for a constant speed, else a tight quadrature of v(t)."""
    if not callable(case.speed):
        return lambda t: case.length0 + float(case.speed) * t
    sol = solve_ivp(lambda t, L: [speed(t)[0]], (0.0, case.duration), [case.length0], method="DOP853",
                    rtol=1e-13, atol=1e-14 * case.length0, dense_output=True)
    return lambda t: float(sol.sol(t)[0])


_TAYLOR = 1.0 / np.cumprod(np.concatenate([[1.0], np.arange(1.0, 13.0)]))   # 1/k!, k = 0..12


def expm_taylor(X: np.ndarray) -> np.ndarray:
    """Matrix exponential by scaling and squaring of the degree-12 Taylor polynomial (numpy only).

    Used instead of ``scipy.linalg.expm``, which for these 10-20 sized matrices is dominated by BLAS
    thread start-up on a loaded machine (x15 slower measured).  After scaling ``||X||_1 <= 1/4``, so the
    truncation error is below ``0.25^13 / 13! = 2e-18`` relative.  The polynomial is evaluated by
    Paterson-Stockmeyer in powers of ``X^4`` (5 products).
    """
    norm = np.abs(X).sum(axis=0).max()
    s = int(np.ceil(np.log2(norm / 0.25))) if norm > 0.25 else 0
    X = X / 2.0**s
    c, eye = _TAYLOR, np.eye(len(X))
    X2 = X @ X
    X3 = X2 @ X
    X4 = X2 @ X2
    B = [c[k] * eye + c[k + 1] * X + c[k + 2] * X2 + c[k + 3] * X3 for k in (0, 4, 8)]
    P = B[0] + X4 @ (B[1] + X4 @ (B[2] + c[12] * X4))
    for _ in range(s):
        P = P @ P
    return P


def _magnus4(op, speed, length, z0, t_eval, step):
    """Fourth-order Magnus integrator for the linear system z' = A(t) z, z = [q, q', 1] (Blanes et al.).

    ``z_{k+1} = exp(Omega) z_k`` with ``Omega = h (A1 + A2) / 2 + sqrt(3) h^2 [A2, A1] / 12`` and ``A1, A2``
    at the two Gauss points.  The velocities are scaled by the Ritz frequencies at ``L0``
    (``q' / omega_k``) so that ``h A`` is balanced.  The output times are hit exactly (each interval of
    ``t_eval`` is split into equal steps <= ``step``).
    """
    n = op.n
    d = np.concatenate([np.ones(n), 1.0 / op.omega_ritz, [1.0]])
    ratio = d[:, None] / d[None, :]

    template = np.zeros((2 * n + 1, 2 * n + 1))
    template[:n, n:2 * n] = np.eye(n)

    def A(t):
        v, v_dot = speed(t)
        J, g = op.linear_part(length(t), v, v_dot)
        full = template.copy()
        full[n:2 * n, :2 * n], full[n:2 * n, 2 * n] = J, g
        return full * ratio

    c1, c2 = 0.5 - np.sqrt(3.0) / 6.0, 0.5 + np.sqrt(3.0) / 6.0
    z, t, out = d * z0, 0.0, []
    for t_next in t_eval:
        k = int(np.ceil((t_next - t) / step - 1e-9))
        h = (t_next - t) / max(k, 1)
        for _ in range(k):
            A1, A2 = A(t + c1 * h), A(t + c2 * h)
            z = expm_taylor(0.5 * h * (A1 + A2) + (np.sqrt(3.0) / 12.0) * h**2 * (A2 @ A1 - A1 @ A2)) @ z
            t += h
        t = t_next
        out.append(z / d)
    return np.array(out)


def simulate(case: MovingBeamCase, t_eval, n_modes: int = 6, basis: str = "auto",
             method: str = "magnus4", rtol: float = RTOL, magnus_step: float | None = None,
             in_plane: bool = True) -> dict:
    """Integrate Eq. (A5) for the out-of-plane and in-plane deflections.

    Parameters
    ----------
    case : MovingBeamCase
        The case.
    t_eval : array_like
        Output times [s], increasing, within ``[0, case.duration]``.
    n_modes : int
        Basis functions per direction (6 converges the section-3 tip history to ~1e-4 of its amplitude).
    basis : {"auto", "eigen", "hybrid", "legendre"}
        Shape functions (module docstring); ``"auto"`` = ``"eigen"`` without a tip mass, else ``"hybrid"``.
    method : str
        ``"magnus4"`` (default: fixed-step fourth-order Magnus, agrees with DOP853 to ~1e-9 of the
        amplitude, 5-30x faster) or a ``solve_ivp`` method such as ``"DOP853"`` (with ``rtol`` and an
        absolute tolerance of ``ATOL_FRACTION`` times the response scale per vibration mode).
    rtol : float
        Relative tolerance of ``solve_ivp``.
    magnus_step : float, optional
        Largest Magnus step [s]; default ``MAGNUS_CFL`` over the highest Ritz frequency at the shortest
        length of the run.
    in_plane : bool
        Integrate the in-plane (y) deflection when the hub spins (its modes are ~16x faster, so it costs
        most of the time); ``False`` returns NaN for ``tip_y``.  Without spin, or at zero speed, the
        in-plane deflection is identically zero and is not integrated.

    Returns
    -------
    dict
        ``t`` [s], ``tip_z`` and ``tip_y`` (tip deflections in the rotating hub frame) [m], ``L`` [m],
        ``v`` [m/s], ``v_dot`` [m/s2], basis coordinates ``a_z``, ``adot_z``, ``a_y``, ``adot_y``
        (shape (len(t), n_modes)), ``basis`` (the ModalBasis used) and ``nfev`` (solve_ivp only).

    Raises
    ------
    ValueError
        Bad ``t_eval``, ``n_modes``, ``basis`` or ``magnus_step``, or a speed that shortens the beam to zero.
    """
    t_eval = np.asarray(t_eval, dtype=float)
    if t_eval.ndim != 1 or t_eval.size == 0 or np.any(np.diff(t_eval) < 0.0):
        raise ValueError("t_eval must be a non-empty increasing 1-D array")
    if t_eval[0] < 0.0 or t_eval[-1] > case.duration * (1.0 + 1e-12):
        raise ValueError(f"t_eval must lie in [0, duration = {case.duration!r} s], "
                         f"got [{t_eval[0]!r}, {t_eval[-1]!r}]")
    b = ModalBasis(n_modes, _resolve_basis(case, basis))
    n = b.n
    speed = _speed_function(case)
    v0, _ = speed(0.0)
    a0, adot0 = _initial_state(case, b, v0)
    # z and y are decoupled in the linear theory: integrate them separately, so that the much stiffer
    # in-plane modes (E I_y >> E I_z) do not set the step of the out-of-plane problem.
    runs = {"z": (a0, adot0, abs(case.tip_deflection0))}
    y_forced = case.omega != 0.0 and (callable(case.speed) or case.speed != 0.0)
    if y_forced and in_plane:
        runs["y"] = (np.zeros(n), np.zeros(n), _coriolis_deflection_scale(case, speed))
    out = dict(basis=b, nfev=0)
    length = _length_function(case, speed)
    for direction, (a_start, adot_start, scale) in runs.items():
        op = _ModalOperator(case, b, direction)
        q0, qdot0 = op.T_inv @ a_start, op.T_inv @ adot_start
        if method == "magnus4":
            step = magnus_step
            if step is None:
                L_min = min(length(t) for t in np.linspace(0.0, t_eval[-1], 201))
                step = MAGNUS_CFL / (op.omega_ritz.max() * (case.length0 / L_min) ** 2)
            if not (np.isfinite(step) and step > 0.0):
                raise ValueError(f"magnus_step must be > 0 s, got {step!r}")
            Z = _magnus4(op, speed, length, np.concatenate([q0, qdot0, [1.0]]), t_eval, step)
            t_out, Q, Qdot, L_out = t_eval, Z[:, :n], Z[:, n:2 * n], np.array([length(t) for t in t_eval])
        else:
            def rhs(t, y, op=op):
                v, v_dot = speed(t)
                return np.concatenate([y[n:2 * n], op.acceleration(y[-1], v, v_dot, y[:2 * n]), [v]])

            y0 = np.concatenate([q0, qdot0, [case.length0]])
            atol = np.full(y0.size, ATOL_FRACTION * max(scale, 1e-9))
            atol[-1] = ATOL_FRACTION * case.length0
            sol = solve_ivp(rhs, (0.0, float(t_eval[-1])), y0, method=method, t_eval=t_eval,
                            rtol=rtol, atol=atol)
            if not sol.success:
                raise RuntimeError(f"solve_ivp failed ({direction}): {sol.message}")
            t_out, Q, Qdot, L_out = sol.t, sol.y[:n].T, sol.y[n:2 * n].T, sol.y[-1]
            out["nfev"] += sol.nfev
        out[f"a_{direction}"], out[f"adot_{direction}"] = Q @ op.T.T, Qdot @ op.T.T
        out["t"], out["L"] = t_out, L_out
    if "a_y" not in out:
        fill = np.nan if y_forced else 0.0
        out["a_y"], out["adot_y"] = np.full_like(out["a_z"], fill), np.full_like(out["a_z"], fill)
    out["tip_z"], out["tip_y"] = out["a_z"] @ b.tip, out["a_y"] @ b.tip
    vv = np.array([speed(t) for t in out["t"]])
    out["v"], out["v_dot"] = vv[:, 0], vv[:, 1]
    return out


def _coriolis_deflection_scale(case: MovingBeamCase, speed) -> float:
    """Order of the in-plane tip deflection under the Coriolis load 2 Omega v rho A [m] (sets atol only)."""
    t = np.linspace(0.0, case.duration, 201)
    v = np.abs([speed(ti)[0] for ti in t])
    L = case.length0 + np.max(np.abs(np.concatenate([[0.0], np.cumsum(v[1:] * np.diff(t))])))
    EI = case.E * case.I_y
    q = 2.0 * abs(case.omega) * np.max(v)
    return q * (case.rho * case.A * L**4 / (8.0 * EI) + case.tip_mass * L**3 / (3.0 * EI))


def _energy(case, b, a, adot, L, v, direction):
    """Transverse energy of one state (complex-safe, for the complex-step derivative) [J]."""
    EI = case.E * (case.I_z if direction == "z" else case.I_y)
    eta = (v / L) * (1.0 - b.xi)
    W = b.phi @ adot + eta * (b.dphi @ a)                       # Dw/Dt
    d2w = b.d2phi @ a
    return (0.5 * case.rho * case.A * L * (b.wq @ W**2) + 0.5 * case.tip_mass * (b.tip @ adot) ** 2
            + 0.5 * EI / L**3 * (b.wq @ d2w**2))


def energy_balance(case: MovingBeamCase, result: dict, direction: str = "z") -> dict:
    """Transverse energy, its exact continuum rate Eq. (A6) and the rate of the Galerkin model.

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
        At ``result["t"]``: ``E`` transverse mechanical energy (relative kinetic + bending) [J];
        ``power`` the right-hand side of Eq. (A6) evaluated on the Galerkin fields [W]; ``rate`` the
        exact time derivative of ``E`` along the Galerkin equations (A5) (complex-step derivative, with
        a'' from :func:`system_matrices`) [W].  For the exact solution ``rate == power``; the Galerkin
        model satisfies it up to its discretisation error.
    """
    b = result["basis"]
    a, adot = (result["a_z"], result["adot_z"]) if direction == "z" else (result["a_y"], result["adot_y"])
    EI = case.E * (case.I_z if direction == "z" else case.I_y)
    rhoA, m, xi, wq = case.rho * case.A, case.tip_mass, b.xi, b.wq
    E, power, rate = (np.empty(len(a)) for _ in range(3))
    h = 1e-30                                                    # complex step
    for k, (L, v, v_dot) in enumerate(zip(result["L"], result["v"], result["v_dot"])):
        eta, deta = (v / L) * (1.0 - xi), -v / L
        w, dw, d2w = b.phi @ a[k], b.dphi @ a[k], b.d2phi @ a[k]
        W = b.phi @ adot[k] + eta * dw                           # Dw/Dt
        dW = b.dphi @ adot[k] + deta * dw + eta * d2w            # d(Dw/Dt)/dxi
        W_tip = b.tip @ adot[k]                                  # eta(1) = 0
        E[k] = _energy(case, b, a[k], adot[k], L, v, direction)
        P = axial_force(case, xi * L, L, v_dot)
        p = -0.5 * v * EI * (b.root_d2 @ a[k] / L**2) ** 2 - (wq @ (P * dw * dW)) / L
        if direction == "y":
            p += case.omega**2 * (rhoA * L * (wq @ (w * W)) + m * (b.tip @ a[k]) * W_tip)
            p -= 2.0 * case.omega * v * (rhoA * L * (wq @ W) + m * W_tip)
        power[k] = p
        M, C, K, f = system_matrices(case, b, L, v, v_dot, direction)
        addot = np.linalg.solve(M, f - C @ adot[k] - K @ a[k])
        rate[k] = _energy(case, b, a[k] + 1j * h * adot[k], adot[k] + 1j * h * addot,
                          L + 1j * h * v, v + 1j * h * v_dot, direction).imag / h
    return dict(E=E, power=power, rate=rate)
