"""Variable-length 3D ANCF beam element (24 coordinates), all n elements of a boom at once.

Paper: Shen, Li, Liu, Hu, section 2 and 2.1.  Element j = left node k (k = j + 1, 1-based) has the
coordinates q = [r_k, r_x,k, r_y,k, r_z,k, r_k+1, r_x,k+1, r_y,k+1, r_z,k+1] (24, global frame, Eq. 4),
shape functions N = [N1 I3 ... N8 I3] of Eq. (6) with the element length l(t) = L(t)/n (Eq. 8), and
the position field r = N(xi, y, z, t) q(t) = r_c(xi) + y r_y(xi) + z r_z(xi).

Inertia (Eqs. 10-19).  Material points move outward with x_dot = L_dot = n l_dot (Eq. 13), so
xi_dot = (l_dot/l)(s - xi) and xi_ddot = (l_ddot/l - 2 l_dot^2/l^2)(s - xi) with s = n - k + 1
(Eqs. 14-15).  Writing N_a = c_a phi_a(xi) with c = [1, l, y, z, 1, l, y, z],
    N_dot_a  = (l_dot/l) c_a psi_a,            psi_a = phi_a' (s - xi) + delta_a phi_a,
    N_ddot_a = c_a [ (l_ddot/l) psi_a + (l_dot/l)^2 (phi_a'' (s-xi)^2 - 2 (1 - delta_a) phi_a' (s-xi)) ],
where delta_a = 1 for the l-scaled functions N2, N6 (their explicit time dependence, N_t, N_xt, N_tt of
Eqs. 11-12) and 0 otherwise.  Because int y dA = int z dA = int yz dA = 0 every inertia matrix is
(an 8x8 scalar matrix) (x) I3, and the scalar matrix is rho l [A X(c) + I_zz X(y) + I_yy X(z)]; its
xi-integrals are polynomials in s, pre-integrated once with INERTIA_GAUSS points (exact).

Elastic forces, enhanced continuum mechanics (Eqs. 20-27, THEORY_NOTES (a)).  Green-Lagrange
strains (Eqs. 21-23) from the gradients r_x = a + y b + z c (a = r_x on the axis, b = d r_x/d y =
(r_y,k+1 - r_y,k)/l, c = (r_z,k+1 - r_z,k)/l), r_y = d, r_z = e.  Every strain at a section point is a
linear combination of the 15 products h_pq = X_p . X_q of the five vectors X = [a, b, c, d, e] = P(xi) E
(E = the 8 nodal vectors; the terms with b, c carry y, z, y^2, yz, z^2).  Per axial point the energy
is therefore an exact quadratic form 1/2 (h - h_ref)^T D (h - h_ref), whose 15x15 matrix D is integrated
over the section once (D0 = diag(E, E, E, kG, G, kG) over the section rule, plus A * D^nu on the three
normal strains at the centroid, D^nu = lambda 1 1^T + (2G - E) I3, Eq. 27).  D is factored once,
D = sum sgn_r L_r L_r^T; with the 8x8 matrices A_r = P^T W_r P (W_r = symmetric 5x5 form of L_r,
times the axial weight) every "row" r gives sigma_r = 1/2 q^T (A_r (x) I3) q - c_r and
    U = l sum_r sgn_r sigma_r^2 / 2,   Q = (K8 (x) I3) q,   K8 = l sum_r sgn_r sigma_r A_r,
    dQ/dq = l sum_r sgn_r Z_r Z_r^T + K8 (x) I3,   Z_r = (A_r (x) I3) q.
sigma needs only the 8x8 Gram matrix of the nodal vectors, so nothing at run time loops over section
points (n = 10: force 0.05 ms, force + tangent 0.12 ms; benchmarks/bench_element.py).  Positions are
measured from each element's left node (strains are translation invariant), which keeps the Gram
matrix free of cancellation far from the origin.

Thermal force (Eq. 28, THEORY_NOTES (f)).  T - T_ref = (T0(xi) - T_ref) + T1(xi) sin(phi) + T2(xi) cos(phi),
T0, T1, T2 linear in xi (Eq. 36); Q_T = l int int E alpha_T (T - T_ref) d eps_xx/dq.  eps_xx is linear in
h, so Q_T = (KT8 (x) I3) q with three pre-integrated section vectors, and dQ_T/dq = KT8 (x) I3 exactly.
The generalised elastic force is Q0 + Q^nu - Q_T (Eq. 25); the paper's T_0 of Eqs. (24), (28) is the
reference temperature T_ref here.  Because Eq. (24) puts the thermal strain on eps_xx only and D^nu
carries none, a freely heated rod gets eps_xx = alpha dT but eps_yy = eps_zz = -nu alpha dT (the paper's
"ignoring thermally induced transverse deformations"; a free 3D expansion would give +alpha dT; tested).

Axial integration: what locks and what is done about it (the paper is silent; all numbers measured on
the Table-1 tube, tests/test_beam_statics.py and benchmarks/bench_element.py):
* Poisson locking -- removed by the D0/D^nu split itself.  With the full 3D law at every section point
  (``elasticity="full3d"``) bending stiffens to (lambda + 2G)/E = 1.346 E I (measured 1.3462).
* Shear locking (THEORY_NOTES (a) warns of it) -- does NOT occur in the linear range.  Tip-loaded
  clamped cantilever, 10 elements, tip deflection / Timoshenko value P L^3/(3EI) + P L/(GA):
        l/R                  1       2       5      10..100
        Gauss (exact)      0.9972  0.9974  0.9975  0.9975
        Lobatto-3          0.9970  0.9974  0.9975  0.9975
        Gauss-2            0.9976  0.9975  0.9975  0.9975
  = 1 - 1/(4 n^2), the error of a piecewise-constant curvature: the cubic centreline lets
  gamma = w' - theta vanish, so no parasitic shear grows with l/R.
* Curvature-thickness (transverse normal) locking -- severe in large rotations.  Linear r_y, r_z
  shorten between the nodes when the section rotates by Delta = kappa l along an element:
  eps_zz = -xi (1 - xi)(1 - cos Delta) at every interior point.  Its energy relative to bending is
  ~ Delta^2 l^2 / (60 R^2) (upper estimate; the element partly relaxes), large for l/R = 78.  Remedy
  (default ``transverse_integration="nodal"``): eps_yy, eps_zz, gamma_yz and the Poisson part D^nu are
  integrated with the 2-point Lobatto rule (the nodes), where the spurious term vanishes.  Effect on
  a uniform thermal curvature, 10 elements: kappa L = 0.12 (the paper's largest thermal bending) tip
  deflection 0.68 % too small with Gauss points -> error 2e-7 L; kappa L = 0.5: 8.4 % -> 1.2e-5 L.
* Non-linear shear locking -- the a . r_z term of gamma_zx gets a cubic bubble
  (Delta^3/6) xi (1 - xi)(2 xi - 1) in a rotated state.  Remedy (default ``shear_integration="reduced"``):
  gamma_xy, gamma_zx with the 3-point Lobatto rule xi = 0, 1/2, 1, where the bubble vanishes and the
  quadratic linear-range shear is still integrated with full rank.  Half-circle thermal arc, error/L
  at n = 10, 20, 40: Lobatto-3 2.2e-3, 5.6e-4, 1.4e-4 (clean second order); Gauss 2.8e-2, 2.6e-5,
  1.3e-4 (erratic on coarse meshes).  The 2-point Gauss rule ("gauss2") is not used: it leaves one
  hourglass mode per bending plane in a free beam (equal nodal slopes, zero deflection; tested).
* eps_xx uses ``n_gauss_axis`` Gauss points (default 3: exact for the linearised stiffness, as in
  Chrono's ANCF 3243; 5 moves the half-circle tip by < 2e-5 L; 2 would leave an axial hourglass
  mode, so >= 3 is enforced).
Remaining large-rotation error: O(Delta^2) from the chord c = (r_z,k+1 - r_z,k)/l measuring the element
rotation (half circle: 0.2 % of L at 10 elements; kappa L = 0.12: 2e-7 L).

Bending convergence and ``bending_strain="centreline"`` (not in the paper; default "continuum" = Eq. 21).
The paper's strain bends through c = d r_z / dx, constant per element, and the shear gamma_zx = a . r_z
(3 Lobatto points, or exact) holds the quadratic slope a to the linear r_z, so the deflection is a C1
piecewise quadratic: tip load 1 - 1/(4 n^2) of exact, frequencies O(1/n^2) too high (mode 1 +1.3e-3 on the
Table-1 tube at n = 10, +1.9e-3 on the section-3 beam, whose 10 s moving-beam history is then 20 % off:
tests/test_moving_beam.py).  This is the element's interpolation, not locking (no growth with l/R).  The
variant uses the exact identity a . c = (a . e)' - a' . e (e = r_z, a' = d a/dx = r_c''/l^2 the centreline
curvature vector; likewise a . b with d = r_y) and drops the derivative of the axis shear: the linear bending
terms of eps_xx become -y a'.d - z a'.e (a sixth vector f = size a' in X; paired only with d and e, its
1/l, 1/l^2 parts fall into the existing 1/l, 1/l^2 parts of A_r and K_T; the row count drops from 42 to 36
at the default rules).  Its transverse shear is integrated at the nodes
(``shear_integration="nodal"``, the default with it): three points would again force a' to follow the linear
r_z.  At the nodes the shear ties r_z to the centreline and, with nothing else acting on r_z's tilt, carries
no energy at equilibrium, so the element is the shear-rigid Euler-Bernoulli Hermite cubic: tip load exact for
any n (test_beam_statics), frequencies at 4th order to the Rayleigh beam (rotary inertia of r_z kept; mode 1
within 1.1e-8 at n = 10 on the tube, test_beam_frequencies), the section-3 histories within 0.6-0.85 % at 10
elements, all 6 rigid-body modes and no other zero-energy mode.  What it gives up: the transverse shear
flexibility P L/(GA) (3.5 % of the stubby 0.1 m boom's tip deflection, < 0.1 % from 0.75 m; first frequency
of the Table-1 tube with its tip mass, against the paper strain at n = 80: +1.75 % at L = 0.1 m, +0.44 % at
0.2 m, +0.07 % at 0.5 m, < 2e-5 from 2 m -- so it does not suit the section-4 start from 0.1 m, where ~100
cycles at 410 rad/s turn that into a different phase of the out-of-plane vibration: default scene, tip z
over 0-40 s 44 % of its peak away from the paper strain at n = 80, while n = 10, 20, 40 of either strain
agree among themselves), and
large-rotation accuracy: -z a'.e reads the curvature against the interpolated r_z, which shortens by
xi (1 - xi)(1 - cos Delta) inside a rotated element, so a half-circle thermal arc is 1.26e-2 L off at
n = 10 (2nd order: 7.9e-4 L at n = 40) against 2.2e-3 L with the paper's strain; at the paper's largest
thermal bending (kappa L = 0.12, Delta = 0.012 per element) both are far below 1e-5 L.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

INERTIA_GAUSS = 5           # Gauss points in xi for M, C, K, G1, G2 and material points: exact (degree <= 6)
DEFAULT_N_GAUSS_AXIS = 3    # exact for the linearised stiffness (degree-4 integrand in xi)
MIN_GAUSS_AXIS = 3          # 2 points leave an axial hourglass mode (u' is quadratic in xi)
BENDING_STRAINS = ("continuum", "centreline")   # eps_xx bending terms: paper (Eq. 21) or centreline curvature
EIGEN_CUTOFF = 1e-13        # relative size below which a mode of the section stiffness is dropped

_NX = 6                                # X = [a, b, c, d, e, f]
_PAIRS = [(p, q) for p in range(_NX) for q in range(p, _NX)]    # 21 products h_pq = X_p . X_q
_NH = len(_PAIRS)
_PAIR = {pq: i for i, pq in enumerate(_PAIRS)}
_A, _B, _C, _D, _E, _F = range(_NX)    # X = [r_x on the axis, dr_x/dy, dr_x/dz, r_y, r_z, dr_x/dx on the axis]
_H_REF = np.zeros(_NH)
for _p in (_A, _D, _E):
    _H_REF[_PAIR[(_p, _p)]] = 1.0      # straight, unstretched: |r_x| = |r_y| = |r_z| = 1, all orthogonal
_DELTA = np.array([0, 1, 0, 0, 0, 1, 0, 0], dtype=float)        # N2, N6 carry the factor l(t)
_CENTRE = np.array([0, 1, 4, 5])       # r_k, r_x,k, r_k+1, r_x,k+1: centreline functions
_YPAIR = np.array([2, 6])              # r_y,k, r_y,k+1 (N3, N7 ~ y)
_ZPAIR = np.array([3, 7])              # r_z,k, r_z,k+1 (N4, N8 ~ z)


@dataclass(frozen=True)
class BeamMaterial:
    """Isotropic linear-elastic, thermally expanding boom material (SI units).

    Parameters
    ----------
    youngs_modulus : float
        E [Pa] (``boom.youngs_modulus``).
    poisson_ratio : float
        nu [-], -1 < nu < 0.5 (``boom.poisson_ratio``): G > 0 and K > 0, the isotropic strain energy positive.
    density : float
        rho [kg/m3] (``boom.density``).
    expansion_coefficient : float
        alpha_T [1/K] (``boom.expansion_coefficient``).
    reference_temperature : float
        Stress-free temperature T_ref [K] (the paper's T_0 of Eqs. 24, 28).
    shear_correction : float
        Factor k on G for the transverse shears gamma_xy, gamma_zx (1 = plain continuum; the paper
        does not use one).
    """

    youngs_modulus: float
    poisson_ratio: float
    density: float
    expansion_coefficient: float = 0.0
    reference_temperature: float = 290.0
    shear_correction: float = 1.0

    def __post_init__(self):
        checks = [("boom.youngs_modulus", self.youngs_modulus, lambda v: v > 0.0),
                  ("boom.poisson_ratio", self.poisson_ratio, lambda v: -1.0 < v < 0.5),
                  ("boom.density", self.density, lambda v: v > 0.0),
                  ("boom.expansion_coefficient", self.expansion_coefficient, lambda v: v >= 0.0),
                  ("boom.reference_temperature", self.reference_temperature, lambda v: v > 0.0),
                  ("boom.shear_correction", self.shear_correction, lambda v: v > 0.0)]
        for name, value, ok in checks:
            try:
                good = np.isfinite(float(value)) and ok(float(value))
            except (TypeError, ValueError):
                good = False
            if not good:
                raise ValueError(f"{name} is out of range, got {value!r}")

    @property
    def shear_modulus(self) -> float:
        """G = E / (2 (1 + nu)) [Pa]."""
        return self.youngs_modulus / (2.0 * (1.0 + self.poisson_ratio))

    @property
    def lame_lambda(self) -> float:
        """lambda = E nu / ((1 + nu)(1 - 2 nu)) [Pa]."""
        nu = self.poisson_ratio
        return self.youngs_modulus * nu / ((1.0 + nu) * (1.0 - 2.0 * nu))


# --------------------------------------------------------------------------------------------------
# shape functions
def _phi(xi):
    """Scalar functions phi_a(xi) with N_a = c_a phi_a, and their first two xi-derivatives, (..., 8)."""
    xi = np.asarray(xi, dtype=float)
    one, zero = np.ones_like(xi), np.zeros_like(xi)
    f = np.stack([1 - 3 * xi**2 + 2 * xi**3, xi - 2 * xi**2 + xi**3, 1 - xi, 1 - xi,
                  3 * xi**2 - 2 * xi**3, -xi**2 + xi**3, xi, xi], axis=-1)
    d = np.stack([-6 * xi + 6 * xi**2, 1 - 4 * xi + 3 * xi**2, -one, -one,
                  6 * xi - 6 * xi**2, -2 * xi + 3 * xi**2, one, one], axis=-1)
    dd = np.stack([-6 + 12 * xi, -4 + 6 * xi, zero, zero, 6 - 12 * xi, -2 + 6 * xi, zero, zero], axis=-1)
    return f, d, dd


def _coefficients(l, y, z):
    """c_a = [1, l, y, z, 1, l, y, z] broadcast over y, z, shape (..., 8)."""
    y, z = np.broadcast_arrays(np.asarray(y, dtype=float), np.asarray(z, dtype=float))
    one = np.ones_like(y)
    return np.stack([one, l * one, y, z, one, l * one, y, z], axis=-1)


def shape_functions(xi, l, y=0.0, z=0.0):
    """Scalar shape functions N1..N8 of Eq. (6) and their xi-derivatives.

    Parameters
    ----------
    xi : array_like
        Axial coordinate xi in [0, 1] (Eq. 7).
    l : float
        Element length [m].
    y, z : array_like
        Cross-section coordinates [m], broadcast against xi.

    Returns
    -------
    N, N_xi, N_xixi : ndarray (..., 8)
        N_a, dN_a/dxi, d2N_a/dxi2; the 3x24 matrix is N (x) I3, i.e. r = sum_a N_a q[3a:3a+3].
    """
    xi, y, z = np.broadcast_arrays(np.asarray(xi, float), np.asarray(y, float), np.asarray(z, float))
    f, d, dd = _phi(xi)
    c = _coefficients(l, y, z)
    return c * f, c * d, c * dd


def shape_function_rates(xi, l, l_dot, l_ddot, s, y=0.0, z=0.0):
    """Material time derivatives N_dot, N_ddot of Eqs. (11)-(15) at a material point.

    Parameters
    ----------
    xi : array_like
        Current xi of the material point.
    l, l_dot, l_ddot : float
        Element length and its rates [m, m/s, m/s2].
    s : array_like
        n - k + 1 for element k (1-based), i.e. n - j for the 0-based element index j.
    y, z : array_like
        Cross-section coordinates [m].

    Returns
    -------
    N_dot, N_ddot : ndarray (..., 8)
        Scalar factors of N_dot and N_ddot (times I3), so that the material velocity is
        N q_dot + N_dot q and the acceleration N q_ddot + 2 N_dot q_dot + N_ddot q (Eq. 10).
    """
    xi, s, y, z = np.broadcast_arrays(*(np.asarray(v, float) for v in (xi, s, y, z)))
    f, d, dd = _phi(xi)
    c = _coefficients(l, y, z)
    u = (s - xi)[..., None]
    psi = d * u + _DELTA * f
    N_dot = (l_dot / l) * c * psi
    N_ddot = c * ((l_ddot / l) * psi + (l_dot / l) ** 2 * (dd * u**2 - 2.0 * (1.0 - _DELTA) * d * u))
    return N_dot, N_ddot


def expand_scalar(m8):
    """(..., 8, 8) scalar matrices -> (..., 24, 24) matrices m8 (x) I3 (coordinate order 3a + i)."""
    m8 = np.asarray(m8)
    out = np.zeros(m8.shape[:-2] + (8, 3, 8, 3), dtype=m8.dtype)
    for i in range(3):                       # three strided copies: ~4x faster than a broadcast product
        out[..., :, i, :, i] = m8
    return out.reshape(m8.shape[:-2] + (24, 24))


def thermal_matrix_at(parts, l):
    """KT8(l) = l B0 + B1 + B2 / l (+ B3 / l^2 + B4 / l^3) from ``AncfBeamElements.thermal_matrix_parts``."""
    KT8 = l * parts[0]
    for k, Bk in enumerate(parts[1:]):
        KT8 = KT8 + Bk / l**k
    return KT8


def _check_length(l):
    """Return float(l) or raise for a non-positive element length."""
    try:
        lf = float(l)
    except (TypeError, ValueError):
        lf = float("nan")
    if not (lf > 0.0 and np.isfinite(lf)):
        raise ValueError(f"element length l = boom.length / boom.n_elements must be > 0 m, got {l!r}")
    return lf


def _gauss(m):
    """m-point Gauss-Legendre rule on [0, 1]: (xi, w)."""
    g, w = np.polynomial.legendre.leggauss(m)
    return 0.5 * (g + 1.0), 0.5 * w


def _lobatto2():
    """2-point Lobatto (trapezoidal) rule on [0, 1]: the element's two nodes."""
    return np.array([0.0, 1.0]), np.array([0.5, 0.5])


def _lobatto3():
    """3-point Lobatto (Simpson) rule on [0, 1]: nodes and midpoint."""
    return np.array([0.0, 0.5, 1.0]), np.array([1.0, 4.0, 1.0]) / 6.0


def _length_parts(P, W):
    """The 1/l^k parts, k = 0..4, of P^T W P for P = P0 + P1/l + P2/l^2 (``_p_matrices``: P = [P0, P1, P2],
    each (..., 6, 8)) and W (..., 6, 6) broadcast against them."""
    return [sum(np.swapaxes(P[a], -1, -2) @ W @ P[k - a] for a in range(3) if 0 <= k - a < 3) for k in range(5)]


def _drop_zero_tail(parts):
    """The parts without the trailing all-zero ones (the continuum strain has no 1/l^3, 1/l^4 terms)."""
    parts = list(parts)
    while len(parts) > 1 and not np.any(parts[-1]):
        parts.pop()
    return tuple(parts)


def _sym(v):
    """Coefficients on the h_pq (..., 21) -> symmetric 6x6 W with v . h = 1/2 <W, X X^T>."""
    v = np.asarray(v)
    W = np.zeros(v.shape[:-1] + (_NX, _NX))
    for i, (p, q) in enumerate(_PAIRS):
        if p == q:
            W[..., p, p] = 2.0 * v[..., i]
        else:
            W[..., p, q] = v[..., i]
            W[..., q, p] = v[..., i]
    return W


class AncfBeamElements:
    """All n variable-length ANCF elements of one boom, evaluated together (vectorised).

    Parameters
    ----------
    n_elements : int
        Number of elements n (``boom.n_elements``); element j (0-based) has left node k = j + 1.
    section : TubeSection or RectangleSection
        Cross-section with A, I_yy, I_zz, quadrature y, z, weights, sin_phi, cos_phi, size.
    material : BeamMaterial
    shear_integration : {"reduced", "full", "gauss2"}
        Axial rule for gamma_xy, gamma_zx: "reduced" (default) = 3-point Lobatto (nodes + midpoint,
        removes the large-rotation shear locking), "full" = ``n_gauss_axis`` Gauss points (exact),
        "gauss2" = 2 Gauss points (has hourglass modes; for studies only).
    n_gauss_axis : int
        Gauss points along xi (>= 3) for eps_xx and Q_T (3 is exact for the linearised stiffness).
    transverse_integration : {"nodal", "gauss"}
        Axial rule for eps_yy, eps_zz, gamma_yz and D^nu: "nodal" (default, 2-point Lobatto; removes
        curvature-thickness locking) or "gauss" (``n_gauss_axis`` points, locks in large rotations).
    elasticity : {"enhanced", "full3d"}
        "enhanced" is the paper's D0 + D^nu split (Eq. 20); "full3d" applies the full isotropic law
        at every section point, all strains at the Gauss points (Poisson-locks; kept only to
        demonstrate the locking; the thermal force stays that of Eq. 28).

    Notes
    -----
    Coordinates: q_e has shape (n, 24), element j holding global nodes j and j+1 (Eq. 4 order).
    Matrices are returned as (n, 24, 24) (``scalar=False``) or as their 8x8 scalar factors
    (n, 8, 8) with matrix = factor (x) I3 (``scalar=True``, expand with :func:`expand_scalar`).
    """

    def __init__(self, n_elements, section, material, *, shear_integration=None,
                 n_gauss_axis=DEFAULT_N_GAUSS_AXIS, transverse_integration="nodal",
                 elasticity="enhanced", bending_strain="continuum"):
        try:
            ok = int(n_elements) == n_elements and int(n_elements) >= 1
        except (TypeError, ValueError):
            ok = False
        if not ok:
            raise ValueError(f"boom.n_elements must be an integer >= 1, got {n_elements!r}")
        if bending_strain not in BENDING_STRAINS:
            raise ValueError(f"boom.bending_strain must be one of {BENDING_STRAINS}, got {bending_strain!r}")
        if shear_integration is None:
            shear_integration = "nodal" if bending_strain == "centreline" else "reduced"
        if shear_integration not in ("reduced", "full", "gauss2", "nodal"):
            raise ValueError("shear_integration must be 'reduced', 'full', 'gauss2' or 'nodal', "
                             f"got {shear_integration!r}")
        if transverse_integration not in ("nodal", "gauss"):
            raise ValueError(f"transverse_integration must be 'nodal' or 'gauss', got {transverse_integration!r}")
        if elasticity not in ("enhanced", "full3d"):
            raise ValueError(f"elasticity must be 'enhanced' or 'full3d', got {elasticity!r}")
        try:
            ok = int(n_gauss_axis) == n_gauss_axis and int(n_gauss_axis) >= MIN_GAUSS_AXIS
        except (TypeError, ValueError):
            ok = False
        if not ok:
            raise ValueError(f"n_gauss_axis must be an integer >= {MIN_GAUSS_AXIS}, got {n_gauss_axis!r}")
        if not isinstance(material, BeamMaterial):
            raise ValueError(f"material must be a BeamMaterial, got {type(material).__name__}")
        self.n = int(n_elements)
        self.section = section
        self.material = material
        self.shear_integration = shear_integration
        self.n_gauss_axis = int(n_gauss_axis)
        self.transverse_integration = transverse_integration
        self.elasticity = elasticity
        self.bending_strain = bending_strain
        self.s = (self.n - np.arange(self.n)).astype(float)     # n - k + 1 of Eqs. (14)-(15)
        self._setup_inertia()
        self._setup_elastic()
        self._A_cache = None        # (l, A_r at l) of the last call, see _row_matrices

    # ---------------------------------------------------------------------------- inertia (Eqs. 16-19)
    def _setup_inertia(self):
        """Pre-integrate the xi-parts of M, C, K, G2 as polynomials in s (exact Gauss rule)."""
        g, w = np.polynomial.legendre.leggauss(INERTIA_GAUSS)
        xi, w = 0.5 * (g + 1.0), 0.5 * w
        f, d, dd = _phi(xi)
        x = xi[:, None]
        ab = lambda u, v: np.einsum("g,ga,gb->ab", w, u, v)     # noqa: E731  int u_a v_b dxi
        psi0 = -x * d + _DELTA * f                               # psi = s d + psi0
        self._Mxi = ab(f, f)
        self._A1, self._A0 = ab(f, d), ab(f, psi0)               # int phi psi = s A1 + A0
        one_m_delta = 1.0 - _DELTA
        self._B2 = ab(f, dd)                                     # int phi (dd u^2 - 2(1-delta) d u)
        self._B1 = ab(f, -2.0 * x * dd - 2.0 * one_m_delta * d)
        self._B0 = ab(f, x**2 * dd + 2.0 * one_m_delta * x * d)
        self._E2 = ab(d, d)                                      # int psi psi = s^2 E2 + s E1 + E0
        self._E1 = ab(d, psi0) + ab(psi0, d)
        self._E0 = ab(psi0, psi0)
        # the polynomials in s evaluated once per element (n, 8, 8): int phi psi, int phi (psi' terms), int psi psi
        s = self.s[:, None, None]
        self._phipsi = s * self._A1 + self._A0
        self._phi_ddot = s * s * self._B2 + s * self._B1 + self._B0
        self._psipsi = s * s * self._E2 + s * self._E1 + self._E0
        sec = self.section
        S = np.zeros((8, 8))
        S[np.ix_(_CENTRE, _CENTRE)] = sec.A
        S[np.ix_(_YPAIR, _YPAIR)] = sec.I_zz                     # int y^2 dA
        S[np.ix_(_ZPAIR, _ZPAIR)] = sec.I_yy                     # int z^2 dA
        self._S_sec = self.material.density * S
        self._l_power = _DELTA                                   # c_a = l for N2, N6

    def _section_factor(self, l):
        """rho * (section integral of c_a c_b) (8, 8) for element length l."""
        lp = l ** self._l_power
        return self._S_sec * np.outer(lp, lp)

    def _out(self, m8, scalar):
        """Return scalar factors or the expanded (n, 24, 24) matrices."""
        return m8 if scalar else expand_scalar(m8)

    def inertia_matrices(self, l, l_dot, l_ddot, *, scalar=False):
        """Mass, pseudo-damping and pseudo-stiffness matrices of every element, Eqs. (17)-(19).

        Parameters
        ----------
        l, l_dot, l_ddot : float
            Element length l = L/n and its rates [m, m/s, m/s2].
        scalar : bool
            Return the 8x8 scalar factors (matrix = factor (x) I3) instead of 24x24 matrices.

        Returns
        -------
        M_e, C_e, K_e : ndarray (n, 24, 24) or (n, 8, 8)
            M_e = l int int rho N^T N [kg], C_e = 2 l int int rho N^T N_dot [kg/s] and
            K_e = l int int rho N^T N_ddot [kg/s2]; C_e, K_e are non-symmetric and depend on the
            element index through s = n - k + 1.  The element inertia force is M q_dd + C q_d + K q.
        """
        l = _check_length(l)
        F = l * self._section_factor(l)
        a, b = l_dot / l, l_ddot / l
        M8 = np.broadcast_to(F * self._Mxi, (self.n, 8, 8)).copy()
        phipsi = self._phipsi                      # s A1 + A0 per element (constant)
        C8 = 2.0 * a * F * phipsi
        K8 = F * (a * a * self._phi_ddot + b * phipsi)
        return self._out(M8, scalar), self._out(C8, scalar), self._out(K8, scalar)

    def velocity_matrices(self, l, l_dot, *, scalar=False):
        """Matrices of the material kinetic energy T = 1/2 qd^T M qd + qd^T G1 q + 1/2 q^T G2 q.

        Parameters
        ----------
        l, l_dot : float
            Element length [m] and its rate [m/s].
        scalar : bool
            Return 8x8 scalar factors.

        Returns
        -------
        G1, G2 : ndarray (n, 24, 24) or (n, 8, 8)
            G1 = l int rho N^T N_dot (= C_e / 2) [kg/s], G2 = l int rho N_dot^T N_dot [kg/s2] (symmetric).
        """
        l = _check_length(l)
        F = l * self._section_factor(l)
        a = l_dot / l
        G1 = a * F * self._phipsi
        G2 = a * a * F * self._psipsi
        return self._out(G1, scalar), self._out(G2, scalar)

    # ---------------------------------------------------------------------------- elastic (Eqs. 20-28)
    def _section_strain_map(self, y, z):
        """C (npts, 6, 21): Voigt strain [xx, yy, zz, xy, yz, zx] = C (h - h_ref) at section points.

        The rows b, c, f of X are scaled by the section size, so y and z enter as y/size, z/size.  With
        ``bending_strain="centreline"`` the bending terms y a.b, z a.c of eps_xx become -y f.d, -z f.e
        (the identity a.c = (a.e)' - a'.e without the derivative of the axis shear, see the module notes).
        """
        yh, zh = np.asarray(y) / self.section.size, np.asarray(z) / self.section.size
        C = np.zeros(yh.shape + (6, _NH))
        P = _PAIR
        C[..., 0, P[(_A, _A)]] = 0.5
        if self.bending_strain == "centreline":
            C[..., 0, P[(_D, _F)]] = -yh
            C[..., 0, P[(_E, _F)]] = -zh
        else:
            C[..., 0, P[(_A, _B)]] = yh
            C[..., 0, P[(_A, _C)]] = zh
        C[..., 0, P[(_B, _B)]] = 0.5 * yh**2
        C[..., 0, P[(_B, _C)]] = yh * zh
        C[..., 0, P[(_C, _C)]] = 0.5 * zh**2
        C[..., 1, P[(_D, _D)]] = 0.5
        C[..., 2, P[(_E, _E)]] = 0.5
        C[..., 3, P[(_A, _D)]] = 1.0
        C[..., 3, P[(_B, _D)]] = yh
        C[..., 3, P[(_C, _D)]] = zh
        C[..., 4, P[(_D, _E)]] = 1.0
        C[..., 5, P[(_A, _E)]] = 1.0
        C[..., 5, P[(_B, _E)]] = yh
        C[..., 5, P[(_C, _E)]] = zh
        return C

    def section_stiffness(self):
        """Section-integrated 21x21 stiffness matrices of the strain groups and their axial rules.

        Returns
        -------
        groups : list of (D, rule)
            D (21, 21) [N]: energy per unit length of the axis = 1/2 (h - h_ref)^T D (h - h_ref)
            (Eqs. 20, 26, 27); rule = (xi (m,), w (m,)) on [0, 1].  Groups sharing a rule are merged.
        """
        mat, sec = self.material, self.section
        E, G, lam = mat.youngs_modulus, mat.shear_modulus, mat.lame_lambda
        kG = mat.shear_correction * G
        C = self._section_strain_map(sec.y, sec.z)
        w = sec.weights

        def integrate(D6):
            return np.einsum("s,sia,ij,sjb->ab", w, C, D6, C)

        gauss = _gauss(self.n_gauss_axis)
        D_shear_all = integrate(np.diag([0.0, 0.0, 0.0, kG, 0.0, kG]))
        if self.shear_integration == "full":
            shear = [(D_shear_all, gauss)]
        elif self.shear_integration == "gauss2":
            shear = [(D_shear_all, _gauss(2))]
        elif self.shear_integration == "nodal":
            shear = [(D_shear_all, _lobatto2())]
        else:
            shear = [(D_shear_all, _lobatto3())]
        if self.elasticity == "full3d":
            D6 = np.zeros((6, 6))
            D6[:3, :3] = lam * np.ones((3, 3)) + 2.0 * G * np.eye(3)
            D6[4, 4] = G
            parts = [(integrate(D6), gauss)] + shear
        else:
            C0 = self._section_strain_map(0.0, 0.0)[:3]            # normal strains on the axis
            D_nu = lam * np.ones((3, 3)) + (2.0 * G - E) * np.eye(3)
            D_trans = integrate(np.diag([0.0, E, E, 0.0, G, 0.0])) + sec.A * C0.T @ D_nu @ C0   # Eq. (27)
            trans_rule = _lobatto2() if self.transverse_integration == "nodal" else gauss
            parts = [(integrate(np.diag([E, 0.0, 0.0, 0.0, 0.0, 0.0])), gauss),
                     (D_trans, trans_rule)] + shear
        groups = []
        for D, rule in parts:
            for k, (Dg, rg) in enumerate(groups):
                if rg[0].shape == rule[0].shape and np.allclose(rg[0], rule[0]):
                    groups[k] = (Dg + D, rg)
                    break
            else:
                groups.append((D, rule))
        return groups

    def _setup_elastic(self):
        """Factor the section stiffness, place the axial points and pre-integrate the thermal vectors."""
        groups = self.section_stiffness()
        factors = []
        for D, _ in groups:
            lam, V = np.linalg.eigh(0.5 * (D + D.T))
            keep = np.abs(lam) > EIGEN_CUTOFF * np.abs(lam).max()
            Lt = np.sqrt(np.abs(lam[keep]))[:, None] * V[:, keep].T
            Lt[:, ~np.any(D != 0.0, axis=0)] = 0.0    # products no strain uses: exact zeros, not eigh's round-off
            factors.append((Lt, np.sign(lam[keep])))
        # one "row" r per (axial point, retained mode): sigma_r = 1/2 q^T (A_r (x) I3) q - c_r with
        # A_r = P^T W_r P (8x8) = sum_k A_k / l^k; rows are independent, so no padding is needed
        Ak, c, sgn, xi_rows = [[] for _ in range(5)], [], [], []
        for (Lt, sg), (_, (xis, ws)) in zip(factors, groups):
            Ps = self._p_matrices(xis)
            for i, (xi, wi) in enumerate(zip(xis, ws)):
                W = _sym(np.sqrt(wi) * Lt)                       # (r, 6, 6)
                for k, part in enumerate(_length_parts([P[i] for P in Ps], W)):
                    Ak[k].append(part)
                c.append(np.sqrt(wi) * Lt @ _H_REF)
                sgn.append(sg)
                xi_rows.append(np.full(len(sg), xi))
        self._A = _drop_zero_tail(np.concatenate(a).reshape(-1, 64) for a in Ak)   # (rows, 64) each
        self._c = np.concatenate(c)
        self._sgn = np.concatenate(sgn)
        self._xi_rows = np.concatenate(xi_rows)
        self.n_rows = len(self._c)

        # thermal (Eq. 28): eps_xx = C[0] (h - h_ref); mu_k = int f_k d eps_xx/dh dA, f = 1, sin, cos
        sec = self.section
        Cx = self._section_strain_map(sec.y, sec.z)[:, 0, :]
        f = np.stack([np.ones_like(sec.weights), sec.sin_phi, sec.cos_phi])
        mu = np.einsum("s,ks,sa->ka", sec.weights, f, Cx)          # (3, 21)
        ST = _sym(mu)                                              # (3, 6, 6)
        self._xi_T, self._w_T = _gauss(self.n_gauss_axis)
        Qs = [Qk[:, None] for Qk in self._p_matrices(self._xi_T)]
        self._PTP = _drop_zero_tail(_length_parts(Qs, ST))        # (MT, 3, 8, 8): the 1/l^k parts

    def _p_matrices(self, xi):
        """P = P0 + P1 / l + P2 / l^2 with X = P E, X = [a, size b, size c, r_y, r_z, size a'] at each xi.

        Each part has shape (m, 6, 8); a' = d a / d x = r_c'' / l^2 (xi-derivatives) is the centreline's
        curvature vector, used only by ``bending_strain="centreline"`` (its rows are zero otherwise).
        """
        _, d, dd = _phi(xi)
        m = len(xi)
        P0, P1, P2 = np.zeros((m, _NX, 8)), np.zeros((m, _NX, 8)), np.zeros((m, _NX, 8))
        rs = self.section.size
        P1[:, _F, 1], P1[:, _F, 5] = rs * dd[:, 1], rs * dd[:, 5]
        P2[:, _F, 0], P2[:, _F, 4] = rs * dd[:, 0], rs * dd[:, 4]
        P0[:, _A, 1], P0[:, _A, 5] = d[:, 1], d[:, 5]             # N2'/l = phi2', N6'/l = phi6'
        P1[:, _A, 0], P1[:, _A, 4] = d[:, 0], d[:, 4]
        P1[:, _B, 2], P1[:, _B, 6] = -rs, rs
        P1[:, _C, 3], P1[:, _C, 7] = -rs, rs
        P0[:, _D, 2], P0[:, _D, 6] = 1.0 - xi, xi
        P0[:, _E, 3], P0[:, _E, 7] = 1.0 - xi, xi
        return P0, P1, P2

    def _row_matrices(self, l):
        """A_r = sum_k A_k / l^k (rows, 64) at element length l.

        The last result is kept: the residuals and the tangent of one time step all share one l, and on a
        fixed-length boom every call does.
        """
        cache = self._A_cache
        if cache is not None and cache[0] == l:
            return cache[1]
        A = self._A[0].copy()
        for k, Ak in enumerate(self._A[1:], start=1):
            A += Ak / l**k
        self._A_cache = (l, A)
        return A

    def _elastic_core(self, q_e, l):
        """Row matrices A_r (rows, 64) at this l, nodal vectors E (n, 8, 3) and sigma (n, rows)."""
        l = _check_length(l)
        E = np.array(q_e, dtype=float).reshape(-1, 8, 3)        # a copy: modified below
        if E.shape[0] != self.n:
            raise ValueError(f"q_e must have shape ({self.n}, 24), got {np.shape(q_e)}")
        # strains are translation invariant (A_r annihilates a translation), so measure the positions
        # from each element's left node: keeps the Gram matrix O(l^2) and free of cancellation
        E[:, 4] -= E[:, 0]
        E[:, 0] = 0.0
        A = self._row_matrices(l)                                  # (rows, 64)
        G = (E @ E.transpose(0, 2, 1)).reshape(self.n, 64)        # Gram matrix of the nodal vectors
        sigma = 0.5 * G @ A.T - self._c                            # (n, rows)
        return l, E, A, sigma

    def elastic_forces(self, q_e, l, *, jacobian=True, linear8=None):
        """Generalised elastic forces Q0 + Q^nu of Eqs. (26)-(27) and their tangent.

        Parameters
        ----------
        q_e : ndarray (n, 24)
            Element coordinates [m, -].
        l : float
            Element length [m] (Q depends on it through r_x = N_xi q / l).
        jacobian : bool
            Also return dQ/dq.
        linear8 : ndarray (n, 8, 8), optional
            A translation-free linear force (linear8 (x) I3) q added to Q and its tangent, e.g. -KT8 of the
            thermal force (``thermal_matrix``): one product instead of a second pass over the elements.

        Returns
        -------
        Q : ndarray (n, 24)
            dU/dq [N]; the elastic part of the element residual.
        dQdq : ndarray (n, 24, 24) or None
            Symmetric analytic tangent [N/m].
        """
        l, E, A, sigma = self._elastic_core(q_e, l)
        K8 = l * ((sigma * self._sgn) @ A).reshape(self.n, 8, 8)   # sum_r sgn sigma_r A_r
        if linear8 is not None:
            K8 += linear8
        Q = (K8 @ E).reshape(self.n, 24)
        if not jacobian:
            return Q, None
        Z = (A.reshape(-1, 8) @ E).reshape(self.n, -1, 24)          # Z_r = (A_r (x) I3) q, (n, rows, 24)
        K = (l * Z.transpose(0, 2, 1)) @ (Z * self._sgn[:, None])
        K5 = K.reshape(self.n, 8, 3, 8, 3)
        for i in range(3):
            K5[:, :, i, :, i] += K8
        return Q, K

    def compiled_data(self):
        """The element constants in the layout of beam_kernels_nb (float64 / int64, C-contiguous, writable).

        Returns a dict: ``Ak`` (parts, rows, 64) the 1/l^k parts of A_r, ``c``, ``sgn`` (rows,); the residual's
        reduced form ``Kg`` (m, 28, 36), ``K0`` (m, 36), the 1/l^m parts of
            K8[u] = l (1/2 sum_p g[p] Kg(l)[p, u] - K0(l)[u]),
        which is l sum_r sgn_r sigma_r A_r written as one linear map of the 28 products g[p] = G[a, b], 1 <= a <= b
        <= 7, of the Gram matrix G (row and column 0 vanish: positions are taken from the left node) onto the 36
        entries u = (a <= b) of the symmetric K8 (Kg = sum_r sgn_r Ahat_r Au_r^T, Ahat_r[p] = A_r[a, b] + A_r[b, a]
        (a < b) or A_r[a, a], Au_r[u] = A_r[a, b]; K0 = sum_r sgn_r c_r Au_r): 28 x 36 multiplications per element
        instead of 2 x rows x 64; ``S_sec`` (8, 8) and ``l_power`` (8,) of the section factor, ``Mxi`` (8, 8), and
        the element polynomials in s ``phipsi``, ``phiddot``, ``psipsi`` (n, 8, 8) of the inertia and velocity
        matrices (Eqs. 17-19); for the thermal parts (``thermal_matrix_parts``) ``PTP`` (parts, MT, 3, 8, 8), the
        axial points and weights ``xi_T``, ``w_T`` and ``E_alpha`` = E alpha_T, ``T_ref``.
        """
        Ak = np.ascontiguousarray(np.stack(self._A), dtype=float)          # (k, rows, 64)
        A8 = Ak.reshape(len(Ak), -1, 8, 8)
        gp = [(a, b) for a in range(1, 8) for b in range(a, 8)]
        up = [(a, b) for a in range(8) for b in range(a, 8)]
        ga, gb = np.array(gp).T
        ua, ub = np.array(up).T
        Ahat = np.where(ga < gb, A8[:, :, ga, gb] + A8[:, :, gb, ga], A8[:, :, ga, ga])   # (k, rows, 28)
        Au = A8[:, :, ua, ub]                                                           # (k, rows, 36)
        K = len(Ak)
        Kg = np.zeros((2 * K - 1, len(gp), len(up)))
        for k in range(K):
            for k2 in range(K):
                Kg[k + k2] += Ahat[k].T @ (self._sgn[:, None] * Au[k2])
        K0 = np.stack([(self._sgn * self._c) @ Au[k] for k in range(K)])
        as_f = lambda x: np.array(x, dtype=float, order="C")             # noqa: E731  (a writable copy)
        return {"Ak": Ak, "c": as_f(self._c), "sgn": as_f(self._sgn), "Kg": as_f(Kg), "K0": as_f(K0),
                "S_sec": as_f(self._S_sec), "l_power": as_f(self._l_power), "Mxi": as_f(self._Mxi),
                "phipsi": as_f(self._phipsi), "phiddot": as_f(self._phi_ddot), "psipsi": as_f(self._psipsi),
                "PTP": as_f(np.stack(self._PTP)), "xi_T": as_f(self._xi_T), "w_T": as_f(self._w_T),
                "E_alpha": float(self.material.youngs_modulus * self.material.expansion_coefficient),
                "T_ref": float(self.material.reference_temperature)}

    def strain_energy(self, q_e, l):
        """Mechanical strain energy U of all elements (Eq. 20 without the thermal strain) [J].

        Parameters
        ----------
        q_e : ndarray (n, 24)
        l : float
            Element length [m].
        """
        l, _, _, sigma = self._elastic_core(q_e, l)
        return float(0.5 * l * np.sum(self._sgn * sigma**2))

    def thermal_forces(self, q_e, l, T0, T1, T2, *, jacobian=True, scalar=False):
        """Thermal generalised force Q_T of Eq. (28) and its tangent dQ_T/dq.

        Parameters
        ----------
        q_e : ndarray (n, 24)
        l : float
            Element length [m].
        T0, T1, T2 : array_like (n+1,)
            Nodal mean temperature [K] and the sin(phi), cos(phi) perturbation amplitudes [K] of
            Eq. (36), interpolated linearly in xi.  (Rectangle: outer-fibre amplitudes, see sections.)
        jacobian : bool
            Also return dQ_T/dq.
        scalar : bool
            Return the tangent as its 8x8 scalar factor KT8 (tangent = KT8 (x) I3).

        Returns
        -------
        Q_T : ndarray (n, 24)
            l int int E alpha_T (T - T_ref) d eps_xx/dq [N]; enters the residual with a minus sign.
        dQTdq : ndarray (n, 24, 24), (n, 8, 8) with ``scalar``, or None
            Exact tangent (Q_T is linear in the products h, so dQ_T/dq = KT8 (x) I3).
        """
        KT8 = self.thermal_matrix(l, T0, T1, T2)
        Q_T = self.apply_thermal_matrix(KT8, q_e)
        return Q_T, (None if not jacobian else KT8 if scalar else expand_scalar(KT8))

    def apply_thermal_matrix(self, KT8, q_e):
        """Q_T = (KT8 (x) I3) q of thermal_forces for a KT8 from thermal_matrix (Q_T is linear in q) [N]."""
        E = np.array(q_e, dtype=float).reshape(self.n, 8, 3)
        E[:, 4] -= E[:, 0]                                          # translation invariant, as above
        E[:, 0] = 0.0
        return (KT8 @ E).reshape(self.n, 24)

    def thermal_matrix(self, l, T0, T1, T2):
        """The 8x8 scalar factor KT8 (n, 8, 8) of Eq. (28): Q_T = (KT8 (x) I3) q, a function of l and T only.

        eps_xx is quadratic in q, so d eps_xx/dq is linear and Q_T = K_T(l, T) q exactly; a caller whose
        temperatures stay fixed over many residual evaluations (one communication step) computes this once
        per element length.  Arguments as thermal_forces; raises ValueError for a bad temperature array.
        """
        return thermal_matrix_at(self.thermal_matrix_parts(T0, T1, T2), _check_length(l))

    def thermal_matrix_parts(self, T0, T1, T2):
        """(B0, B1, B2[, B3, B4]), each (n, 8, 8), with KT8(l) = sum_k B_k l^(1-k) (``thermal_matrix``).

        The length enters KT8 only through the slope shape functions (l S_xi) and the 1/l of d/dx, so for
        fixed temperatures the parts (three, for either bending strain) are computed once and every new element
        length of a deployment costs one scaled add per part.  Raises ValueError for a bad temperature array.
        """
        mat = self.material
        T = []
        for name, Tk in (("T0", T0), ("T1", T1), ("T2", T2)):
            Tk = np.asarray(Tk, dtype=float)
            if Tk.shape != (self.n + 1,) or not np.all(np.isfinite(Tk)):
                raise ValueError(f"{name} must be a finite array of shape ({self.n + 1},), got {Tk!r}")
            T.append(Tk)
        T[0] = T[0] - mat.reference_temperature
        Tn = np.stack(T, axis=-1)                                   # (n+1, 3)
        xi = self._xi_T[None, :, None]
        tau = (1.0 - xi) * Tn[:-1, None, :] + xi * Tn[1:, None, :]  # (n, MT, 3)
        tau = tau * (mat.youngs_modulus * mat.expansion_coefficient * self._w_T)[None, :, None]
        tau = tau.reshape(self.n, -1)
        return tuple((tau @ P.reshape(-1, 64)).reshape(self.n, 8, 8) for P in self._PTP)

    # ---------------------------------------------------------------------------- mass quadrature
    def material_points(self, q_e, qd_e, l, l_dot):
        """Quadrature of the boom's mass: positions, material velocities and point masses.

        Parameters
        ----------
        q_e, qd_e : ndarray (n, 24)
            Element coordinates and their time derivatives.
        l, l_dot : float
            Element length [m] and rate [m/s].

        Returns
        -------
        positions : ndarray (m, 3)
            r = N q at the points [m].
        velocities : ndarray (m, 3)
            Material velocity N q_dot + N_dot q (Eq. 11) [m/s].
        masses : ndarray (m,)
            rho l w_xi w_A [kg]; sum = rho A L.  Exact for mass, linear and angular momentum and
            kinetic energy (INERTIA_GAUSS points in xi times the section rule).
        """
        l = _check_length(l)
        E = np.asarray(q_e, dtype=float).reshape(self.n, 8, 3)
        Ed = np.asarray(qd_e, dtype=float).reshape(self.n, 8, 3)
        sec = self.section
        g, w = np.polynomial.legendre.leggauss(INERTIA_GAUSS)
        xi, w = 0.5 * (g + 1.0), 0.5 * w
        XI, Y = np.meshgrid(xi, sec.y, indexing="ij")
        _, Z = np.meshgrid(xi, sec.z, indexing="ij")
        N, _, _ = shape_functions(XI, l, Y, Z)                                 # (g, p, 8)
        Nd, _ = shape_function_rates(XI[None], l, l_dot, 0.0, self.s[:, None, None],
                                     Y[None], Z[None])                         # (n, g, p, 8)
        pos = np.einsum("gpa,nai->ngpi", N, E)
        vel = np.einsum("gpa,nai->ngpi", N, Ed) + np.einsum("ngpa,nai->ngpi", Nd, E)
        m = self.material.density * l * np.outer(w, sec.weights)
        masses = np.broadcast_to(m, (self.n,) + m.shape)
        return pos.reshape(-1, 3), vel.reshape(-1, 3), masses.reshape(-1).copy()
