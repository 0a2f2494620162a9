"""Static validation of the ANCF boom (ancf_beam.py + beam_mesh.solve_static).

Table-1 tube: R = 9.53e-3 m, h = 2.03e-4 m, E = 152.18 GPa, nu = 0.3, alpha_T = 1.69e-5 1/K;
E I_yy = 84.0 N m2 with the exact annulus I_yy = pi (R_o^4 - R_i^4)/4 (the section rule is exact).

Measured (n = 10, default rules; ``python benchmarks/bench_element.py locking``), tip deflection under a
small tip load divided by the Timoshenko value P L^3/(3 E I) + P L/(G A), element l/R = 1 ... 100:
0.9970 at l/R = 1, 0.9975 for l/R >= 5 -- i.e. 1 - 1/(4 n^2) = 0.9975, the error of a piecewise-
constant curvature (derived in test_tip_load_matches_beam_theory_over_the_boom_range).  No shear locking
appears with any of the shear rules (full Gauss, 2-point Gauss, Lobatto-3): the cubic centreline lets
gamma vanish.  Against P L^3/(3EI) alone the L = 0.1 m boom (l/R = 1.05) is 3.2 % softer: that is the
physical shear flexibility P L/(G A) of a stubby beam, not an element error (measured 1.032).
"""
import numpy as np
import pytest
from scipy.integrate import solve_bvp
from scipy.optimize import brentq
from scipy.special import ellipe, ellipeinc, ellipk, ellipkinc

from fmus.structural.ancf_beam import AncfBeamElements, BeamMaterial
from fmus.structural.beam_mesh import BeamMesh, solve_static
from fmus.structural.sections import RectangleSection, TubeSection

TUBE = TubeSection(9.53e-3, 2.03e-4)
STEEL = BeamMaterial(152.18e9, 0.3, 8026.0, 1.69e-5)
CLAMP = np.arange(12)          # all 12 root coordinates fixed
EI = STEEL.youngs_modulus * TUBE.I_yy


def arc_tip(kappa, L):
    """Tip of a root-clamped beam (root at 0, axis +x) bent into a circle of curvature kappa towards -z."""
    return np.array([np.sin(kappa * L) / kappa, 0.0, -(1.0 - np.cos(kappa * L)) / kappa])


def elastica_tip(alpha):
    """Dimensionless tip position (x/L, 0, z/L) of the inextensible elastica under a dead tip load in -z.

    theta(s) = tangent angle below the x axis: EI theta'' = -P cos(theta), theta(0) = 0, theta'(L) = 0
    (moment P (x_tip - x) at s).  Solved with solve_bvp in s/L on [theta, theta', x, z] with
    alpha = P L^2/EI, tolerance 1e-10.
    """
    s = np.linspace(0.0, 1.0, 41)
    y0 = np.zeros((4, s.size))
    y0[2] = s
    sol = solve_bvp(lambda s, y: np.vstack([y[1], -alpha * np.cos(y[0]), np.cos(y[0]), -np.sin(y[0])]),
                    lambda ya, yb: np.array([ya[0], yb[1], ya[2], ya[3]]), s, y0, tol=1e-10, max_nodes=10000)
    assert sol.status == 0
    return np.array([sol.y[2, -1], 0.0, sol.y[3, -1]])


def elastica_tip_elliptic(alpha):
    """Same tip in closed form (Bisshopp & Drucker 1945).  The first integral
    theta'^2 = 2 alpha (sin theta0 - sin theta) (s in units of L) with 1 + sin(theta) = 2 k^2 sin^2(phi)
    gives sqrt(alpha) = K(k) - F(phi0, k), sin(phi0) = 1/(k sqrt 2), sin(theta0) = 2 k^2 - 1, and
    x/L = sqrt(2 sin(theta0)/alpha),  z/L = -(1 - 2 (E(k) - E(phi0, k)) / sqrt(alpha))."""
    def parts(m):
        phi0 = np.arcsin(1.0 / np.sqrt(2.0 * m))
        return ellipk(m) - ellipkinc(phi0, m), ellipe(m) - ellipeinc(phi0, m)
    m = brentq(lambda m: parts(m)[0] - np.sqrt(alpha), 0.5 + 1e-12, 1.0 - 1e-15, xtol=1e-15)
    F, E = parts(m)
    return np.array([np.sqrt(2.0 * (2.0 * m - 1.0) / alpha), 0.0, -(1.0 - 2.0 * E / np.sqrt(alpha))])


def tube_curvature_per_T1():
    """Free thermal curvature per unit T1 of the annulus [1/(m K)]: kappa / T1 = alpha_T int z sin(phi) dA / I_yy
    = alpha_T (4/3)(R_o^3 - R_i^3)/(R_o^4 - R_i^4)  (= alpha_T/R (1 - h^2/(6 R^2)))."""
    r_i, r_o = TUBE.radius - TUBE.thickness / 2, TUBE.radius + TUBE.thickness / 2
    return STEEL.expansion_coefficient * (4 / 3) * (r_o**3 - r_i**3) / (r_o**4 - r_i**4)


def _tube_mesh(n, **rule):
    el = AncfBeamElements(n, TUBE, STEEL, **rule)
    return el, BeamMesh(el)


def _tip_load(mesh, L, P, component=2):
    f = np.zeros(mesh.n_coords)
    f[mesh.n_coords - 12 + component] = P
    return f


# ------------------------------------------------------------------------------------------ small loads
@pytest.mark.parametrize("L", [0.1, 0.25, 0.75, 2.5, 7.5])
def test_tip_load_matches_beam_theory_over_the_boom_range(L):
    """Clamped Table-1 cantilever, 10 elements (l/R = 1.05 ... 78.7 for L = 0.1 ... 7.5 m), small tip
    load P (deflection ~1e-6 L, linear regime).

    Reference: Timoshenko delta = P L^3/(3EI) + P L/(G A) (the continuum element's shear stiffness has
    no correction factor, k = 1).  The element's curvature is constant per element (linear r_z), equal
    to the element mean of the linear moment; then
        delta_b = int k(x)(L - x) dx = P L^3/(3EI) - (P/EI) sum_j int_j (m - m_j)^2 dx
                = P L^3/(3EI) (1 - 1/(4 n^2)),
    so the expected ratio delta / (delta_b,exact + shear) is close to 1 - 1/(4n^2) = 0.9975.
    Assertions: within 1 % of Timoshenko (the issue's criterion), within 1e-3 of the refined
    prediction, and within 1 % of P L^3/(3EI) where shear is < 0.7 % (L >= 0.25 m)."""
    n = 10
    el, mesh = _tube_mesh(n)
    P = 1e-6 * EI / L**2
    q = solve_static(mesh, L, mesh.reference_configuration(L), CLAMP, _tip_load(mesh, L, P))
    delta = q[-10]
    bending, shear = P * L**3 / (3 * EI), P * L / (STEEL.shear_modulus * TUBE.A)
    assert delta / (bending + shear) == pytest.approx(1.0, abs=0.01)
    assert delta == pytest.approx(bending * (1 - 1 / (4 * n * n)) + shear, rel=1e-3)
    if L >= 0.25:
        assert delta / bending == pytest.approx(1.0, abs=0.01)


@pytest.mark.parametrize("n", [1, 3, 10])
@pytest.mark.parametrize("L", [0.1, 0.75, 7.5])
def test_centreline_bending_is_the_nodally_exact_euler_bernoulli_cantilever(L, n):
    """bending_strain="centreline": eps_xx bends with the centreline curvature r_c'' (cubic Hermite) and the
    transverse shear is integrated at the nodes only, where it ties r_z to the centreline and carries no
    energy at equilibrium.  The element is then the shear-rigid Euler-Bernoulli Hermite cubic, which is
    exact for the cubic deflection of a tip-loaded cantilever: delta = P L^3/(3EI) and tip slope
    P L^2/(2EI) for any n, also for the stubby L = 0.1 m boom (where the continuum element adds the
    physical shear flexibility P L/(GA), 3.5 %).  Small load (delta ~ 3e-7 L): tolerance 1e-6."""
    el, mesh = _tube_mesh(n, bending_strain="centreline")
    P = 1e-6 * EI / L**2
    q = solve_static(mesh, L, mesh.reference_configuration(L), CLAMP, _tip_load(mesh, L, P))
    assert q[-10] == pytest.approx(P * L**3 / (3 * EI), rel=1e-6)
    assert q[-7] == pytest.approx(P * L**2 / (2 * EI), rel=1e-6)


def test_full_3d_law_poisson_locks_and_the_split_does_not():
    """Same cantilever, L = 7.5 m: with the full isotropic law at every section point (no D0/D^nu split)
    the constant-in-(y, z) transverse strains cannot follow -nu eps_xx, and the bending stiffness rises
    to (lambda + 2G) I = E I (1 - nu)/((1 + nu)(1 - 2 nu)) = 1.3462 E I (THEORY_NOTES (a)).  Expected
    delta_split / delta_full3d = 1.3462 within 0.5 %; this is the check that the locking test can fail."""
    L, n, nu = 7.5, 10, STEEL.poisson_ratio
    P = 1e-6 * EI / L**2
    deltas = []
    for rule in ({}, {"elasticity": "full3d"}):
        el, mesh = _tube_mesh(n, **rule)
        q = solve_static(mesh, L, mesh.reference_configuration(L), CLAMP, _tip_load(mesh, L, P))
        deltas.append(q[-10])
    assert deltas[0] / deltas[1] == pytest.approx((1 - nu) / ((1 + nu) * (1 - 2 * nu)), rel=5e-3)


def _sliding_clamp():
    """Root position and rotation fixed, root cross-section free to stretch and contract:
    fix r (3), r_x,y r_x,z, r_y,x r_y,z, r_z,x r_z,y; leave r_x,x, r_y,y, r_z,z free."""
    return np.array([0, 1, 2, 4, 5, 6, 8, 9, 10])


def test_axial_load_gives_EA_and_the_poisson_contraction():
    """Tip axial load P on the 2.5 m tube with the sliding clamp: uniform uniaxial stress.  The D^nu part
    restores the 3D coupling on the axis, so eps_xx = P/(E A), and the section contracts with
    eps_yy = eps_zz = -nu eps_xx (Green-Lagrange, so |r_y|^2 = 1 + 2 eps_yy).  Small P (eps ~ 1e-6):
    expected to 1e-5 relative (the O(eps) geometric nonlinearity)."""
    L, n = 2.5, 10
    el, mesh = _tube_mesh(n)
    EA = STEEL.youngs_modulus * TUBE.A
    P = 1e-6 * EA
    q = solve_static(mesh, L, mesh.reference_configuration(L), _sliding_clamp(), _tip_load(mesh, L, P, 0))
    qq = q.reshape(-1, 4, 3)
    eps = P / EA
    assert qq[-1, 0, 0] - L == pytest.approx(L * (np.sqrt(1 + 2 * eps) - 1), rel=1e-5)
    eps_yy = 0.5 * (np.sum(qq[:, 2] ** 2, axis=1) - 1)
    eps_zz = 0.5 * (np.sum(qq[:, 3] ** 2, axis=1) - 1)
    assert np.allclose(eps_yy, -STEEL.poisson_ratio * eps, rtol=1e-5, atol=0)
    assert np.allclose(eps_zz, -STEEL.poisson_ratio * eps, rtol=1e-5, atol=0)


def test_uniform_heating_stretches_by_alpha_dT():
    """Uniform T0 = T_ref + 50 K, T1 = T2 = 0, sliding clamp: Eq. (24) puts the thermal strain on eps_xx only,
    so the free rod has eps_xx = alpha dT exactly (Green-Lagrange: stretch sqrt(1 + 2 alpha dT)) and,
    through D^nu, eps_yy = eps_zz = -nu alpha dT (the paper neglects the transverse thermal strain;
    a real free expansion would give +alpha dT).  Tolerance 1e-9 (the stress-free state is exact)."""
    L, n, dT = 2.5, 10, 50.0
    el, mesh = _tube_mesh(n)
    T = (np.full(n + 1, STEEL.reference_temperature + dT), np.zeros(n + 1), np.zeros(n + 1))
    q = solve_static(mesh, L, mesh.reference_configuration(L), _sliding_clamp(), T=T)
    qq = q.reshape(-1, 4, 3)
    eT = STEEL.expansion_coefficient * dT
    assert qq[-1, 0, 0] == pytest.approx(L * np.sqrt(1 + 2 * eT), rel=1e-9)
    assert np.allclose(0.5 * (np.sum(qq[:, 2] ** 2, axis=1) - 1), -STEEL.poisson_ratio * eT, rtol=1e-9, atol=0)


@pytest.mark.parametrize("bending", ["continuum", "centreline"])
@pytest.mark.parametrize("field", ["T1", "T2", "rectangle T1"])
def test_small_thermal_gradient_curvature(field, bending):
    """Uniform T1 (sin phi, towards +z) or T2 (cos phi, towards +y) on the clamped 7.5 m tube: thermal moment
    M = E alpha T1 int z sin(phi) dA with int z sin(phi) dA = pi (R_o^3 - R_i^3)/3, so the free curvature is
    kappa = alpha T1 (4/3)(R_o^3 - R_i^3)/(R_o^4 - R_i^4) (= alpha T1/R (1 - h^2/6R^2)), bending away from
    the heated side.  Rectangle (section-3 beam, 1.8 m): T1 is the outer-fibre value, dT = T1 z/(height/2),
    kappa = alpha T1/(height/2).  Small kappa L = 0.05: tip deflection vs the arc, 1e-4 relative."""
    n = 10
    if field == "rectangle T1":
        sec = RectangleSection.from_area_and_inertia(1.4661e-3, 1.1073e-8)
        mat = BeamMaterial(68.335e9, 0.3, 2738.6, 2.3e-5)
        L, factor, comp = 1.8, 1 / (sec.height / 2), 2
    else:
        sec, mat, L, comp = TUBE, STEEL, 7.5, 2 if field == "T1" else 1
        factor = tube_curvature_per_T1() / STEEL.expansion_coefficient
    el = AncfBeamElements(n, sec, mat, bending_strain=bending)
    mesh = BeamMesh(el)
    kappa = 0.05 / L
    amp = kappa / (mat.expansion_coefficient * factor)
    T = [np.full(n + 1, mat.reference_temperature), np.zeros(n + 1), np.zeros(n + 1)]
    T[2 if field == "T2" else 1][:] = amp
    q = solve_static(mesh, L, mesh.reference_configuration(L), CLAMP, T=tuple(T))
    assert q[-12 + comp] == pytest.approx(arc_tip(kappa, L)[2], rel=1e-4)
    assert abs(q[-12 + (3 - comp)]) < 1e-12 * L


# ------------------------------------------------------------------------------------------ large rotation
def test_elastica_reference_is_consistent():
    """The two independent elastica solutions (solve_bvp; elliptic integrals) agree to 1e-7 for
    P L^2/EI = 10 (x/L = 0.44500, z/L = -0.81061, i.e. horizontal / vertical tip displacements 0.5550 L
    and 0.8106 L as tabulated by Bisshopp & Drucker)."""
    a, b = elastica_tip(10.0), elastica_tip_elliptic(10.0)
    assert np.max(np.abs(a - b)) < 1e-7
    assert a[0] == pytest.approx(0.44500, abs=1e-5) and a[2] == pytest.approx(-0.81061, abs=1e-5)


@pytest.mark.parametrize("bending", ["continuum", "centreline"])
def test_large_tip_load_matches_the_elastica(bending):
    """Dead tip load P L^2/EI = 10 on the clamped 7.5 m tube (tip rotation ~ 80 deg), 10 elements,
    2 load steps: tip position vs elastica_tip within 1 % of the tip displacement |u| = 0.98 L
    (measured 0.57 %; 0.14 % at n = 20, 0.035 % at n = 40: second order; bending_strain="centreline"
    0.24 % at n = 10)."""
    L, n, alpha = 7.5, 10, 10.0
    el, mesh = _tube_mesh(n, bending_strain=bending)
    P = alpha * EI / L**2
    q = solve_static(mesh, L, mesh.reference_configuration(L), CLAMP, _tip_load(mesh, L, -P), load_steps=2)
    ref = elastica_tip(alpha) * L
    u_ref = np.linalg.norm(ref - [L, 0, 0])
    assert np.linalg.norm(q[-12:-9] - ref) < 0.01 * u_ref


def _thermal_arc_error(n, kL, L=7.5, **rule):
    """|tip - arc_tip| / L of the clamped tube of length L bent by the uniform T1 whose free curvature is kL / L."""
    el, mesh = _tube_mesh(n, **rule)
    kappa = kL / L
    T = (np.full(n + 1, STEEL.reference_temperature), np.full(n + 1, kappa / tube_curvature_per_T1()), np.zeros(n + 1))
    q = solve_static(mesh, L, mesh.reference_configuration(L), CLAMP, T=T, load_steps=6)
    return np.linalg.norm(q[-12:-9] - arc_tip(kappa, L)) / L


def test_thermal_arc_up_to_a_half_circle():
    """Uniform T1 bends the clamped 7.5 m tube into an exact circular arc of curvature
    kappa = T1 * tube_curvature_per_T1() (the Green-Lagrange correction is O((kappa R)^2) < 1e-5).
    Tip vs arc_tip for kappa L = pi/2 and pi (half circle): |error|/L < 1e-3 with 20 elements
    (measured 8.7e-5 and 5.6e-4), and second-order convergence of the half-circle error over
    n = 10, 20, 40 (measured 2.16e-3, 5.60e-4, 1.43e-4: order 1.95, 1.97; asserted 1.8 < order < 2.2).
    The error comes from the linear interpolation of r_y, r_z: the chord (r_z,k+1 - r_z,k)/l misses the
    element rotation Delta = kappa l by O(Delta^2)."""
    errors = {(n, kL): _thermal_arc_error(n, kL)
              for n, kLs in ((10, (np.pi,)), (20, (np.pi / 2, np.pi)), (40, (np.pi,))) for kL in kLs}
    assert errors[20, np.pi / 2] < 1e-3
    assert errors[20, np.pi] < 1e-3
    orders = np.log2([errors[10, np.pi] / errors[20, np.pi], errors[20, np.pi] / errors[40, np.pi]])
    assert np.all((orders > 1.8) & (orders < 2.2))


def test_thermal_arc_with_the_centreline_bending_strain():
    """As test_thermal_arc_up_to_a_half_circle with bending_strain="centreline": half-circle tip error/L
    at n = 10, 20, 40 measured 1.26e-2, 3.18e-3, 7.94e-4 -- second order (asserted 1.8 < order < 2.2)
    and within 1e-3 at n = 40.  Larger than the paper strain's error (2.2e-3 at n = 10) because the
    bending strain -z a'.e reads the curvature against the linearly interpolated r_z, whose length
    drops by xi (1 - xi)(1 - cos Delta) inside a rotated element (the chord c of the paper strain
    loses only Delta^2/24); at the paper's largest thermal bending, kappa L = 0.12, Delta = 0.012."""
    errors = [_thermal_arc_error(n, np.pi, bending_strain="centreline") for n in (10, 20, 40)]
    assert errors[-1] < 1e-3
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all((orders > 1.8) & (orders < 2.2))
