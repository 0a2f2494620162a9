"""Bending frequencies of clamped ANCF cantilevers vs the exact Euler-Bernoulli tip-mass equation.

Linearised problem at the straight reference state (l_dot = 0): K_t phi = omega^2 M phi with
K_t = dQ/dq (elastic tangent), M the assembled Eq. (17) mass matrix plus the tip mass on the tip
position coordinates, all 12 root coordinates removed (clamp).

Exact reference (derived here).  w(x) = C1 cos bx + C2 sin bx + C3 cosh bx + C4 sinh bx, b^4 = omega^2 rho A/EI.
w(0) = w'(0) = 0 gives C3 = -C1, C4 = -C2; w''(L) = 0 and the tip-mass shear condition
EI w'''(L) = -m omega^2 w(L) then have a non-trivial solution iff, with lam = b L and mu = m/(rho A L),
    1 + cos(lam) cosh(lam) + mu lam (cos(lam) sinh(lam) - sin(lam) cosh(lam)) = 0.
(mu = 0: lam = 1.87510, 4.69409, 7.85476; mu -> inf: omega^2 -> 3 EI/(m L^3), the massless-spring limit.)
Roots by scipy brentq on the equation divided by cosh(lam) (no overflow).

Convergence, relative error of the first three x-z bending frequencies (default element;
``python benchmarks/bench_element.py modes``):

Table-1 tube, L = 7.5 m, tip mass 1.5 kg (exact omega = 0.59757, 8.26912, 26.31190 rad/s;
first period 10.515 s):
    n =  5   +5.2e-03  +4.8e-02  +1.4e-01
    n = 10   +1.3e-03  +1.2e-02  +3.1e-02
    n = 20   +3.2e-04  +2.8e-03  +7.4e-03
    n = 40   +7.8e-05  +6.8e-04  +1.8e-03
    n = 80   +1.7e-05  +1.4e-04  +3.7e-04
Section-3 rectangle (0.154 m x 9.52 mm), L = 1.8 m, no tip mass (exact 14.8975, 93.3611, 261.4139 rad/s):
    n =  5   +7.8e-03  +5.7e-02  +1.5e-01
    n = 10   +1.9e-03  +1.4e-02  +3.3e-02
    n = 20   +4.7e-04  +3.3e-03  +7.8e-03
    n = 40   +1.0e-04  +7.1e-04  +1.7e-03
    n = 80   +1.1e-05  +7.6e-05  +1.8e-04
Second order in 1/n (the piecewise-constant curvature of the linear r_y, r_z interpolation); the
first three are within 0.5 % from n = 40 on, the first from n = 10 on.  (At n = 80 the rectangle
error falls faster: the exact Timoshenko-Rayleigh frequencies of the real beam lie slightly below
Euler-Bernoulli, (h/L)^2 ~ 3e-5.)

With ``bending_strain="centreline"`` (shear-rigid, bending through the cubic centreline) the same errors at
n = 10 are 2e-7, 1.2e-5, 1.6e-4 (tube) and 4.5e-6, 3.8e-6, 1.7e-4 (rectangle), converging at 4th order to
the Rayleigh beam (Euler-Bernoulli plus the rotary inertia the element keeps; last test).
"""
import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.integrate import quad
from scipy.optimize import brentq

from fmus.structural.ancf_beam import AncfBeamElements, BeamMaterial
from fmus.structural.beam_mesh import BeamMesh
from fmus.structural.sections import RectangleSection, TubeSection

TUBE = TubeSection(9.53e-3, 2.03e-4)
STEEL = BeamMaterial(152.18e9, 0.3, 8026.0, 1.69e-5)
RECT = RectangleSection.from_area_and_inertia(1.4661e-3, 1.1073e-8)
ALU = BeamMaterial(68.335e9, 0.3, 2738.6)
XZ_SYMMETRIC = np.array([0, 2, 3, 5, 7, 9, 11])     # r_x, r_z, r_x,x, r_x,z, r_y,y, r_z,x, r_z,z per node


def exact_frequencies(EI, rhoA, L, m_tip, k):
    """First k roots omega [rad/s] of the clamped Euler-Bernoulli tip-mass equation (module docstring)."""
    mu = m_tip / (rhoA * L)
    g = lambda x: (1 + np.cos(x) * np.cosh(x) + mu * x * (np.cos(x) * np.sinh(x) - np.sin(x) * np.cosh(x))) \
        / np.cosh(x)  # noqa: E731
    grid = np.linspace(1e-3, 4.0 * (k + 1), 400 * (k + 1))
    v = g(grid)
    lams = [brentq(g, a, b, xtol=1e-14) for a, b, fa, fb in zip(grid[:-1], grid[1:], v[:-1], v[1:]) if fa * fb < 0]
    return np.array(lams[:k]) ** 2 * np.sqrt(EI / (rhoA * L**4))


def bending_frequencies(elements, L, m_tip, k):
    """Lowest k x-z bending frequencies [rad/s] of the root-clamped boom with a tip point mass.

    The straight reference is symmetric under y -> -y, so the linearised problem splits; the
    symmetric subspace (XZ_SYMMETRIC coordinates of every free node) holds the x-z bending, axial
    and in-plane section modes, and bending modes are those whose position part is mostly z.
    The pencil is stiff (lambda_max/lambda_min ~ 7e12: section-stretch modes with tiny mass), so a
    dense solver (scipy.linalg.eigh, error ~ eps lambda_max) was off by 2.6e-5 on omega_1 at n = 10.
    Shift-invert Lanczos (eigsh, sigma = 0) resolves the lowest modes to relative rounding: it agrees to
    1e-12 with a Rayleigh quotient evaluated through the element strain rows.
    """
    n = elements.n
    mesh = BeamMesh(elements)
    q = mesh.reference_configuration(L)
    M_e, _, _ = elements.inertia_matrices(L / n, 0.0, 0.0)
    _, K_e = elements.elastic_forces(mesh.gather(q), L / n)
    M, K = mesh.assemble_dense(M_e), mesh.assemble_dense(K_e)
    M[-12:-9, -12:-9] += m_tip * np.eye(3)
    dofs = (12 * np.arange(1, n + 1)[:, None] + XZ_SYMMETRIC[None, :]).ravel()
    w2, V = spla.eigsh(sp.csc_matrix(K[np.ix_(dofs, dofs)]), k=min(3 * k + 6, len(dofs) - 2),
                       M=sp.csc_matrix(M[np.ix_(dofs, dofs)]), sigma=0.0)
    order = np.argsort(w2)
    w2, V = w2[order], V[:, order]
    local = dofs % 12
    z_share = np.sum(V[local == 2] ** 2, axis=0) / np.sum(V[(local == 0) | (local == 2)] ** 2, axis=0)
    return np.sqrt(w2[z_share > 0.5][:k])


def rotary_inertia_correction(EI, rhoA, rhoI, L, m_tip, omega):
    """First-order relative frequency shift of rotary inertia rho I (Rayleigh beam) for the exact modes.

    Rayleigh quotient omega^2 = EI int w''^2 / (rho A int w^2 + rho I int w'^2 + m w(L)^2) is stationary at
    the Euler-Bernoulli mode w = cosh bx - cos bx - s (sinh bx - sin bx), s = (cosh bL + cos bL) /
    (sinh bL + sin bL) (w''(L) = 0), so d omega / omega = -1/2 rho I int w'^2 / (rho A int w^2 + m w(L)^2)
    with an O((r_g b)^4) error (r_g^2 = I/A); integrals by scipy quad to 1e-13."""
    out = []
    for w in np.atleast_1d(omega):
        b = (w**2 * rhoA / EI) ** 0.25
        s = (np.cosh(b * L) + np.cos(b * L)) / (np.sinh(b * L) + np.sin(b * L))
        phi = lambda x: np.cosh(b * x) - np.cos(b * x) - s * (np.sinh(b * x) - np.sin(b * x))  # noqa: E731
        dphi = lambda x: b * (np.sinh(b * x) + np.sin(b * x) - s * (np.cosh(b * x) - np.cos(b * x)))  # noqa: E731
        rot = rhoI * quad(lambda x: dphi(x) ** 2, 0.0, L, epsabs=0.0, epsrel=1e-13, limit=200)[0]
        trans = rhoA * quad(lambda x: phi(x) ** 2, 0.0, L, epsabs=0.0, epsrel=1e-13, limit=200)[0]
        out.append(-0.5 * rot / (trans + m_tip * phi(L) ** 2))
    return np.array(out)


def test_exact_frequency_equation_limits():
    """Reference check: mu = 0 gives the classic lam = 1.875104, 4.694091, 7.854757; a heavy tip
    (mu = 1e4) gives omega^2 = 3EI/(m L^3) within 1e-4 (relative correction ~ (33/140)/mu)."""
    lam = np.sqrt(exact_frequencies(1.0, 1.0, 1.0, 0.0, 3))
    assert lam == pytest.approx([1.875104, 4.694091, 7.854757], abs=2e-6)
    w = exact_frequencies(1.0, 1.0, 1.0, 1e4, 1)[0]
    assert w**2 == pytest.approx(3.0 / 1e4, rel=1e-4)


def test_tube_first_frequency_at_10_elements():
    """Table-1 tube, 7.5 m, 1.5 kg tip mass, 10 elements: first bending frequency within 0.5 % of exact
    (measured +0.13 %; period 10.50 s vs 10.515 s exact)."""
    el = AncfBeamElements(10, TUBE, STEEL)
    ex = exact_frequencies(STEEL.youngs_modulus * TUBE.I_yy, STEEL.density * TUBE.A, 7.5, 1.5, 1)
    w = bending_frequencies(el, 7.5, 1.5, 1)
    assert w[0] == pytest.approx(ex[0], rel=5e-3)


@pytest.mark.parametrize("case", ["tube", "rectangle"])
def test_first_three_frequencies_converge_at_second_order(case):
    """First three x-z bending frequencies at n = 10, 20, 40: within 0.5 % of exact at n = 40 (see the
    module table) and the error ratio e(20)/e(40) = 2^p with observed order 1.9 < p < 2.4 for every mode
    (measured p = 2.0-2.2).  The first mode of the section-3 beam is also within 0.5 % at n = 10."""
    sec, mat, L, m_tip = (TUBE, STEEL, 7.5, 1.5) if case == "tube" else (RECT, ALU, 1.8, 0.0)
    ex = exact_frequencies(mat.youngs_modulus * sec.I_yy, mat.density * sec.A, L, m_tip, 3)
    err = {n: bending_frequencies(AncfBeamElements(n, sec, mat), L, m_tip, 3) / ex - 1 for n in (10, 20, 40)}
    assert np.all(np.abs(err[40]) < 5e-3)
    assert abs(err[10][0]) < 5e-3
    p = np.log2(err[20] / err[40])
    assert np.all((p > 1.9) & (p < 2.4))
    assert np.all(err[10] > err[20]) and np.all(err[20] > 0)


def test_y_and_z_bending_coincide_for_the_tube():
    """Axisymmetric tube: on the full (unsplit) clamped eigenproblem, 10 elements, the four lowest
    frequencies are the pairs (y1, z1), (y2, z2), equal to 1e-8 relative (axial and torsion are far
    higher), and z1 equals the split-problem value of bending_frequencies."""
    el = AncfBeamElements(10, TUBE, STEEL)
    mesh = BeamMesh(el)
    L = 7.5
    q = mesh.reference_configuration(L)
    M_e, _, _ = el.inertia_matrices(L / 10, 0.0, 0.0)
    _, K_e = el.elastic_forces(mesh.gather(q), L / 10)
    M, K = mesh.assemble_matrix(M_e).tolil(), mesh.assemble_matrix(K_e)
    tip = slice(mesh.n_coords - 12, mesh.n_coords - 9)
    M[tip, tip] = M[tip, tip] + 1.5 * sp.eye(3)
    w2 = spla.eigsh(K.tocsc()[12:, 12:], k=4, M=M.tocsc()[12:, 12:], sigma=0.0, return_eigenvectors=False)
    w = np.sqrt(np.sort(w2))
    assert w[0] == pytest.approx(w[1], rel=1e-8) and w[2] == pytest.approx(w[3], rel=1e-8)
    assert w[0] == pytest.approx(bending_frequencies(el, L, 1.5, 1)[0], rel=1e-8)


@pytest.mark.parametrize("case", ["tube", "rectangle"])
def test_centreline_bending_converges_at_fourth_order_to_the_rayleigh_beam(case):
    """bending_strain="centreline" (shear-rigid, cubic-Hermite curvature): the element is an Euler-Bernoulli
    beam with the rotary inertia of r_z, so its limit is the Rayleigh beam, omega_EB (1 + d) with d from
    rotary_inertia_correction (tube -2.1e-7, -5.1e-6, -1.8e-5; rectangle -5.4e-6, -3.8e-5, -9.0e-5).
    Measured error against it, n = 10 / 20 / 40:
        tube       1.0e-8 / 8.1e-10 / 1.0e-10,  1.7e-5 / 1.1e-6 / 7.5e-8,  1.7e-4 / 1.1e-5 / 7.8e-7
        rectangle  8.8e-7 / 6.0e-8 / 5.0e-9,    3.4e-5 / 2.3e-6 / 1.9e-7,  2.6e-4 / 1.8e-5 / 1.5e-6
    Asserted: the first three within 0.5 % of Euler-Bernoulli at n = 10 (the issue's criterion, met at the
    element count where the paper strain fails for modes 2 and 3), within 2e-6 of the Rayleigh beam at
    n = 40, and observed order 3.5 < p < 4.5 on modes 2 and 3 over 10 -> 20 -> 40 (measured 3.6-3.95;
    mode 1 sits near the eigen-solver's resolution)."""
    sec, mat, L, m_tip = (TUBE, STEEL, 7.5, 1.5) if case == "tube" else (RECT, ALU, 1.8, 0.0)
    EI, rhoA = mat.youngs_modulus * sec.I_yy, mat.density * sec.A
    ex = exact_frequencies(EI, rhoA, L, m_tip, 3)
    rayleigh = ex * (1.0 + rotary_inertia_correction(EI, rhoA, mat.density * sec.I_yy, L, m_tip, ex))
    w = {n: bending_frequencies(AncfBeamElements(n, sec, mat, bending_strain="centreline"), L, m_tip, 3)
         for n in (10, 20, 40)}
    assert np.all(np.abs(w[10] / ex - 1) < 5e-3)
    err = {n: np.abs(w[n] / rayleigh - 1) for n in w}
    assert np.all(err[40] < 2e-6)
    p = np.log2(np.array([err[10][1:] / err[20][1:], err[20][1:] / err[40][1:]]))
    assert np.all((p > 3.5) & (p < 4.5))


@pytest.mark.parametrize("L", [0.1, 0.2])
def test_stubby_boom_shear_flexibility_paper_strain_has_it_centreline_does_not(L):
    """The section-4 start: the Table-1 tube at L = 0.1 and 0.2 m with its 1.5 kg tip mass (mu = m/(rho A L) =
    154 and 77: the tip mass dominates).  Expected (derived here): the tip-mass oscillator with the tip
    compliance of a Timoshenko cantilever, L^3/(3EI) + L/(GA) (the continuum element's shear has no
    correction factor), has omega_T / omega_EB = 1/sqrt(1 + 3 EI/(GA L^2)) = 1 - 1.726e-2 and 1 - 4.40e-3,
    to O(1/mu) of the shift.  The paper strain (continuum, n = 40, measured -1.714e-2 and -4.316e-3,
    converging at 2nd order: n = 80 gives -1.7230e-2) must match it within 2e-4; the centreline strain
    (n = 10, measured -1.8e-5 and -8.8e-6) stays at Euler-Bernoulli within 1e-4 -- the shear flexibility it
    lacks, and why it does not suit the section-4 start (module docstring of ancf_beam.py)."""
    EI, GA = STEEL.youngs_modulus * TUBE.I_yy, STEEL.shear_modulus * TUBE.A
    ex = exact_frequencies(EI, STEEL.density * TUBE.A, L, 1.5, 1)[0]
    timoshenko = 1.0 / np.sqrt(1.0 + 3.0 * EI / (GA * L**2)) - 1.0
    continuum = bending_frequencies(AncfBeamElements(40, TUBE, STEEL), L, 1.5, 1)[0] / ex - 1.0
    centreline = bending_frequencies(AncfBeamElements(10, TUBE, STEEL, bending_strain="centreline"), L, 1.5, 1)[0] \
        / ex - 1.0
    assert continuum == pytest.approx(timoshenko, abs=2e-4)
    assert abs(centreline) < 1e-4
