"""Element-level checks of the variable-length ANCF beam (fmus/structural/ancf_beam.py), its
cross-sections (sections.py) and the mesh assembly (beam_mesh.py).

Data: Table-1 tube (R = 9.53e-3 m, h = 2.03e-4 m, E = 152.18 GPa, nu = 0.3, rho = 8026 kg/m3,
alpha_T = 1.69e-5 1/K) unless stated otherwise.
"""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from fmus.structural.ancf_beam import (AncfBeamElements, BeamMaterial, expand_scalar, shape_function_rates,
                                       shape_functions)
from fmus.structural.beam_mesh import BeamMesh
from fmus.structural.sections import RectangleSection, TubeSection

TUBE = TubeSection(9.53e-3, 2.03e-4)
STEEL = BeamMaterial(152.18e9, 0.3, 8026.0, 1.69e-5)
RECT = RectangleSection.from_area_and_inertia(1.4661e-3, 1.1073e-8)
ALU = BeamMaterial(68.335e9, 0.3, 2738.6, 2.3e-5)
RULES = [dict(), dict(shear_integration="full"), dict(n_gauss_axis=5), dict(elasticity="full3d"),
         dict(bending_strain="centreline")]


def _deformed(mesh, L, scale, seed=0):
    """Reference configuration plus a random perturbation of relative size `scale`."""
    rng = np.random.default_rng(seed)
    return mesh.reference_configuration(L) + scale * rng.standard_normal(mesh.n_coords)


def _rotate(q, R, t=np.zeros(3)):
    """Rigid motion of a beam vector: positions r -> R r + t, gradients g -> R g."""
    v = q.reshape(-1, 4, 3) @ R.T
    v[:, 0] += t
    return v.reshape(-1)


# ------------------------------------------------------------------------------------------ sections
def test_a_wall_as_thick_as_the_diameter_is_the_solid_rod_everywhere():
    """thickness = 2 radius is the largest wall orchestrator/scene.py and the thermal kernel accept (h <= 2R);
    the structural section and config take it too (they refused h = 2R, so a scene the table admitted failed
    in the FMU).  The section is then the solid disc of radius 2R: A = pi (2R)^2, I = pi (2R)^4 / 4 (closed
    form), to the quadrature's rounding."""
    from fmus.structural.structural_config import StructuralConfig
    from fmus.thermal.tube_heat import ThermalConfig
    R = 0.01
    s = TubeSection(R, 2.0 * R)
    assert np.sum(s.weights) == pytest.approx(np.pi * (2.0 * R) ** 2, rel=1e-13)
    assert s.I_yy == pytest.approx(np.pi * (2.0 * R) ** 4 / 4.0, rel=1e-13)
    assert np.sum(s.weights * s.z ** 2) == pytest.approx(np.pi * (2.0 * R) ** 4 / 4.0, rel=1e-13)
    from fmus.structural.assembly import BoomStructure
    state = BoomStructure(StructuralConfig(radius=R, thickness=2.0 * R, elements=2)).initial_state()
    assert np.all(np.isfinite(state.alpha.q))
    ThermalConfig(radius=R, thickness=2.0 * R)
    with pytest.raises(ValueError, match="boom.thickness"):
        TubeSection(R, 2.0 * R * (1.0 + 1e-12))


def test_tube_quadrature_is_exact_for_the_needed_moments():
    """Annulus R_i = R - h/2, R_o = R + h/2: A = pi(R_o^2 - R_i^2), I = pi(R_o^4 - R_i^4)/4,
    int z^4 dA = (3 pi/4)(R_o^6 - R_i^6)/6, int z sin(phi) dA = pi (R_o^3 - R_i^3)/3 (polar
    integration by hand).  The rule (8 angles x 3 Gauss radii) must reproduce them to rounding."""
    s = TUBE
    r_i, r_o = s.radius - s.thickness / 2, s.radius + s.thickness / 2
    w = s.weights
    assert np.sum(w) == pytest.approx(np.pi * (r_o**2 - r_i**2), rel=1e-13)
    assert s.A == pytest.approx(2 * np.pi * s.radius * s.thickness, rel=1e-13)
    I = np.pi * (r_o**4 - r_i**4) / 4
    assert np.sum(w * s.z**2) == pytest.approx(I, rel=1e-13) and s.I_yy == pytest.approx(I, rel=1e-14)
    assert np.sum(w * s.y**2) == pytest.approx(I, rel=1e-13) and s.I_zz == pytest.approx(I, rel=1e-14)
    assert np.sum(w * s.z**4) == pytest.approx(0.75 * np.pi * (r_o**6 - r_i**6) / 6, rel=1e-13)
    assert np.sum(w * s.y**2 * s.z**2) == pytest.approx(0.25 * np.pi * (r_o**6 - r_i**6) / 6, rel=1e-13)
    assert np.sum(w * s.z * s.sin_phi) == pytest.approx(np.pi * (r_o**3 - r_i**3) / 3, rel=1e-13)
    for odd in (s.y, s.z, s.y * s.z, s.y**3, s.sin_phi, s.cos_phi):
        assert abs(np.sum(w * odd)) < 1e-14 * np.sum(w * np.abs(odd))


def test_rectangle_section_of_the_validation_beam():
    """A = 1.4661e-3 m2, I = 1.1073e-8 m4 -> height sqrt(12 I/A) = 9.5201 mm, width A/height = 0.15400 m;
    3x3 Gauss is exact for int z^4 dA = width height^5 / 80; sin_phi = z/(height/2) (outer-fibre form)."""
    s = RECT
    assert s.height == pytest.approx(np.sqrt(12 * 1.1073e-8 / 1.4661e-3), rel=1e-14)
    assert s.width == pytest.approx(0.15400, rel=1e-4) and s.height == pytest.approx(9.520e-3, rel=1e-3)
    assert np.sum(s.weights) == pytest.approx(1.4661e-3, rel=1e-13)
    assert np.sum(s.weights * s.z**2) == pytest.approx(1.1073e-8, rel=1e-13) == s.I_yy
    assert np.sum(s.weights * s.y**2) == pytest.approx(s.height * s.width**3 / 12, rel=1e-13)
    assert np.sum(s.weights * s.z**4) == pytest.approx(s.width * s.height**5 / 80, rel=1e-13)
    assert np.max(s.sin_phi) < 1 and np.allclose(s.sin_phi, s.z / (s.height / 2), rtol=0, atol=1e-15)


@pytest.mark.parametrize("build, key", [
    (lambda: TubeSection(-1.0, 1e-4), "boom.radius"),
    (lambda: TubeSection(1e-2, 0.0), "boom.thickness"),
    (lambda: TubeSection(1e-2, 3e-2), "boom.thickness"),
    (lambda: TubeSection(1e-2, 1e-4, n_phi=4), "section.n_phi"),
    (lambda: RectangleSection(float("nan"), 1e-2), "boom.width"),
    (lambda: RectangleSection(0.1, "thin"), "boom.height"),
    (lambda: BeamMaterial(-1.0, 0.3, 8000.0), "boom.youngs_modulus"),
    (lambda: BeamMaterial(1e9, 0.5, 8000.0), "boom.poisson_ratio"),
    (lambda: BeamMaterial(1e9, 0.3, 0.0), "boom.density"),
    (lambda: AncfBeamElements(0, TUBE, STEEL), "boom.n_elements"),
    (lambda: AncfBeamElements(2, TUBE, STEEL).elastic_forces(np.zeros((2, 24)), 0.0), "boom.length"),
    (lambda: AncfBeamElements(2, TUBE, STEEL).thermal_forces(np.zeros((2, 24)), 1.0, np.ones(2), 0, 0), "T0"),
    (lambda: AncfBeamElements(2, TUBE, STEEL, shear_integration="none"), "shear_integration"),
    (lambda: AncfBeamElements(2, TUBE, STEEL, n_gauss_axis=2), "n_gauss_axis"),
    (lambda: AncfBeamElements(2, TUBE, STEEL, bending_strain="elastic-line"), "boom.bending_strain"),
])
def test_bad_input_names_the_parameter(build, key):
    """Bad input raises ValueError whose message names the scene key / parameter."""
    with pytest.raises(ValueError, match=key):
        build()


# ------------------------------------------------------------------------------------------ shape functions
def test_shape_functions_partition_of_unity_and_derivatives():
    """N1 + N5 = 1, N3 + N7 = y, N4 + N8 = z (Eq. 6), so a translation is reproduced exactly; the
    returned xi-derivatives match central differences (step 1e-5, error O(1e-10))."""
    xi = np.linspace(0.0, 1.0, 11)
    y, z = 3e-3, -7e-3
    N, N_xi, N_xixi = shape_functions(xi, 0.37, y, z)
    assert np.allclose(N[:, 0] + N[:, 4], 1.0, atol=1e-15)
    assert np.allclose(N[:, 2] + N[:, 6], y, atol=1e-17) and np.allclose(N[:, 3] + N[:, 7], z, atol=1e-17)
    h = 1e-5
    Np, Npx, _ = shape_functions(xi + h, 0.37, y, z)
    Nm, Nmx, _ = shape_functions(xi - h, 0.37, y, z)
    assert np.max(np.abs((Np - Nm) / (2 * h) - N_xi)) < 1e-9
    assert np.max(np.abs((Npx - Nmx) / (2 * h) - N_xixi)) < 1e-8


@pytest.mark.parametrize("rule", RULES)
@pytest.mark.parametrize("L", [0.1, 2.0, 7.5])
def test_reference_state_is_strain_free_and_objective(rule, L):
    """Straight boom with unit gradients (Hermite interpolation reproduces it exactly) has zero strain
    for any l; a large rigid rotation plus translation must keep U = 0 and Q = 0 (objectivity of the
    Green-Lagrange strains, Eqs. 21-23).  Tolerance: |Q| < 1e-9 EA (rounding of O(1) gradients)."""
    el = AncfBeamElements(10, TUBE, STEEL, **rule)
    mesh = BeamMesh(el)
    EA = STEEL.youngs_modulus * TUBE.A
    R = Rotation.from_rotvec([0.4, -2.1, 1.3]).as_matrix()
    for q in (mesh.reference_configuration(L), _rotate(mesh.reference_configuration(L), R, [3.0, -1.0, 2.0]),
              mesh.reference_configuration(L, root=(1.5, 0, 1), axis=(0, 0.6, 0.8), y_axis=(0, -0.8, 0.6))):
        Q, _ = el.elastic_forces(mesh.gather(q), L / 10)
        assert np.max(np.abs(Q)) < 1e-9 * EA
        assert abs(el.strain_energy(mesh.gather(q), L / 10)) < 1e-20 * EA * L


@pytest.mark.parametrize("rule", RULES)
def test_forces_rotate_with_the_body(rule):
    """Deformed state q: U(Rq + t) = U(q) and Q(Rq + t) = R Q(q) (frame indifference)."""
    el = AncfBeamElements(4, TUBE, STEEL, **rule)
    mesh = BeamMesh(el)
    q = _deformed(mesh, 2.0, 1e-2)
    R = Rotation.from_rotvec([1.0, 0.5, -2.5]).as_matrix()
    qr = _rotate(q, R, [0.3, 4.0, -2.0])
    Q, _ = el.elastic_forces(mesh.gather(q), 0.5)
    Qr, _ = el.elastic_forces(mesh.gather(qr), 0.5)
    assert el.strain_energy(mesh.gather(qr), 0.5) == pytest.approx(el.strain_energy(mesh.gather(q), 0.5),
                                                                    rel=1e-10)
    assert np.max(np.abs(Qr.reshape(4, 8, 3) - Q.reshape(4, 8, 3) @ R.T)) < 1e-9 * np.max(np.abs(Q))


# ------------------------------------------------------------------------------------------ tangents
def _fd_jacobian(f, q_e, h):
    """Central-difference d f / d q_e (each element column perturbed at once: elements are independent)."""
    n = q_e.shape[0]
    J = np.zeros((n, 24, 24))
    for a in range(24):
        dq = np.zeros_like(q_e)
        dq[:, a] = h
        J[:, :, a] = (f(q_e + dq) - f(q_e - dq)) / (2 * h)
    return J


@pytest.mark.parametrize("rule", RULES + [dict(shear_integration="gauss2")])
@pytest.mark.parametrize("section", [TUBE, RECT], ids=["tube", "rect"])
def test_elastic_tangent_matches_finite_differences(rule, section):
    """dQ/dq (analytic) vs central differences of Q at a deformed state (strains ~1e-2): the FD
    truncation error is O(h^2 Q''') ~ 1e-12 relative at h = 1e-6, rounding ~1e-10: tolerance 1e-6.
    Also Q = dU/dq (energy consistency, FD on U element by element) and dQ/dq symmetric."""
    mat = STEEL if section is TUBE else ALU
    el = AncfBeamElements(3, section, mat, **rule)
    mesh = BeamMesh(el)
    l = 0.6
    q_e = mesh.gather(_deformed(mesh, 3 * l, 1e-2, seed=3))
    Q, K = el.elastic_forces(q_e, l)
    K_fd = _fd_jacobian(lambda q: el.elastic_forces(q, l, jacobian=False)[0], q_e, 1e-6)
    assert np.max(np.abs(K - K_fd)) < 1e-6 * np.max(np.abs(K))
    assert np.max(np.abs(K - K.transpose(0, 2, 1))) < 1e-12 * np.max(np.abs(K))
    h = 1e-6
    Q_fd = np.zeros_like(Q)
    for j in range(3):
        for a in range(24):
            dq = np.zeros_like(q_e)
            dq[j, a] = h
            Q_fd[j, a] = (el.strain_energy(q_e + dq, l) - el.strain_energy(q_e - dq, l)) / (2 * h)
    assert np.max(np.abs(Q - Q_fd)) < 1e-6 * np.max(np.abs(Q))


@pytest.mark.parametrize("bending", ["continuum", "centreline"])
@pytest.mark.parametrize("section", [TUBE, RECT], ids=["tube", "rect"])
def test_thermal_tangent_matches_finite_differences(section, bending):
    """dQ_T/dq vs central differences (Q_T is quadratic in q, so FD is exact up to rounding): 1e-6."""
    mat = STEEL if section is TUBE else ALU
    el = AncfBeamElements(3, section, mat, bending_strain=bending)
    mesh = BeamMesh(el)
    q_e = mesh.gather(_deformed(mesh, 1.8, 1e-2, seed=5))
    T0, T1, T2 = np.array([290.0, 310.0, 335.0, 300.0]), np.array([0.0, 5.0, 8.0, 9.0]), np.array([1.0, -2, 0, 3])
    QT, KT = el.thermal_forces(q_e, 0.6, T0, T1, T2)
    KT_fd = _fd_jacobian(lambda q: el.thermal_forces(q, 0.6, T0, T1, T2, jacobian=False)[0], q_e, 1e-6)
    assert np.max(np.abs(KT - KT_fd)) < 1e-6 * np.max(np.abs(KT))
    zero = el.thermal_forces(q_e, 0.6, np.full(4, STEEL.reference_temperature), np.zeros(4), np.zeros(4))[0]
    assert np.max(np.abs(zero)) == 0.0


@pytest.mark.parametrize("rule, zero_modes", [(dict(), 6), (dict(shear_integration="full"), 6),
                                              (dict(n_gauss_axis=5), 6), (dict(shear_integration="gauss2"), 8),
                                              (dict(bending_strain="centreline"), 6),
                                              (dict(shear_integration="nodal"), "6 + 2n")])
@pytest.mark.parametrize("n", [1, 4])
def test_free_beam_has_only_rigid_body_modes(rule, zero_modes, n):
    """The unconstrained beam stiffness at the reference state must have exactly 6 zero eigenvalues
    (3 translations, 3 rotations).  The default Lobatto-3 shear rule keeps full rank; a 2-point Gauss
    shear rule ("gauss2") leaves one hourglass mode per bending plane (equal nodal slopes, zero
    deflection: gamma vanishes at both Gauss points) -- the reason it is not the default; so does the nodal
    rule with the paper's bending strain, once per element and plane (its centreline bubble is free).  With bending_strain="centreline" (nodal shear by default) that
    cubic bubble bends the centreline and the beam keeps full rank.
    Zero = below 1e-10 of the largest eigenvalue (the smallest elastic one is ~1e-6 of it)."""
    el = AncfBeamElements(n, TUBE, STEEL, **rule)
    mesh = BeamMesh(el)
    L = 0.75 * n
    _, K = el.elastic_forces(mesh.gather(mesh.reference_configuration(L)), L / n)
    w = np.linalg.eigvalsh(mesh.assemble_dense(K))
    expected = 6 + 2 * n if zero_modes == "6 + 2n" else zero_modes
    assert np.sum(np.abs(w) < 1e-10 * w.max()) == expected
    assert w.min() > -1e-10 * w.max()


# ------------------------------------------------------------------------------------------ inertia
def _brute_force_matrix(el, l, l_dot, l_ddot, which):
    """l int int rho N^T X over 6 Gauss points x the section rule, with X = N, N_dot or N_ddot
    evaluated pointwise by shape_function_rates (independent of the pre-integrated polynomials)."""
    g, w = np.polynomial.legendre.leggauss(6)
    xi, w = 0.5 * (g + 1), 0.5 * w
    sec = el.section
    out = np.zeros((el.n, 8, 8))
    for j in range(el.n):
        for x, wx in zip(xi, w):
            N, _, _ = shape_functions(x, l, sec.y, sec.z)
            Nd, Ndd = shape_function_rates(x, l, l_dot, l_ddot, el.n - j, sec.y, sec.z)
            X = {"M": N, "C": 2 * Nd, "K": Ndd, "G2": Nd}[which]
            left = Nd if which == "G2" else N
            out[j] += el.material.density * l * wx * np.einsum("p,pa,pb->ab", sec.weights, left, X)
    return out


@pytest.mark.parametrize("section", [TUBE, RECT], ids=["tube", "rect"])
def test_inertia_matrices_match_brute_force_quadrature(section):
    """M_e, C_e, K_e (Eqs. 17-19) and G2 vs a direct 3D quadrature of rho N^T N, 2 rho N^T N_dot,
    rho N^T N_ddot, rho N_dot^T N_dot (degree <= 6 in xi: 6 Gauss points exact): agreement to 1e-12
    relative; G1 == C_e / 2; expand_scalar gives the (x) I3 form; u^T M u = rho A l for translations."""
    mat = STEEL if section is TUBE else ALU
    el = AncfBeamElements(4, section, mat)
    l, l_dot, l_ddot = 0.3, 0.05, -0.02
    M8, C8, K8 = el.inertia_matrices(l, l_dot, l_ddot, scalar=True)
    G1, G2 = el.velocity_matrices(l, l_dot, scalar=True)
    for name, mine in (("M", M8), ("C", C8), ("K", K8), ("G2", G2)):
        ref = _brute_force_matrix(el, l, l_dot, l_ddot, name)
        assert np.max(np.abs(mine - ref)) < 1e-12 * np.max(np.abs(ref)), name
    assert np.allclose(G1, C8 / 2, rtol=0, atol=1e-15 * np.max(np.abs(C8)))
    M, C, K = el.inertia_matrices(l, l_dot, l_ddot)
    assert np.array_equal(M, expand_scalar(M8)) and np.array_equal(K, expand_scalar(K8))
    for d in np.eye(3):
        u = np.zeros(24)
        u[0:3] = u[12:15] = d
        assert u @ M[2] @ u == pytest.approx(mat.density * section.A * l, rel=1e-13)
    assert np.all(np.linalg.eigvalsh(M8) > 0)


def _rigid_deployment(n, L, L_dot, L_ddot):
    """Straight boom along x, root at 0, deploying rigidly: node k (0-based) sits at x_k = k L/n, so
    r_k = k l e_x, r_k_dot = k l_dot e_x, r_k_ddot = k l_ddot e_x, gradients constant (e_x, e_y, e_z)."""
    l, l_dot, l_ddot = L / n, L_dot / n, L_ddot / n
    q = np.zeros((n + 1, 4, 3))
    q[:, 1:] = np.eye(3)
    q[:, 0, 0] = l * np.arange(n + 1)
    qd = np.zeros_like(q)
    qd[:, 0, 0] = l_dot * np.arange(n + 1)
    qdd = np.zeros_like(q)
    qdd[:, 0, 0] = l_ddot * np.arange(n + 1)
    return q.reshape(-1), qd.reshape(-1), qdd.reshape(-1)


@pytest.mark.parametrize("L_ddot", [0.0, 0.1])
def test_rigid_deployment_gives_the_material_acceleration(L_ddot):
    """Material points move with x_dot = L_dot (Eq. 13), so on a straight rigidly deploying boom every
    point has acceleration L_ddot e_x: N q_dd + 2 N_dot q_d + N_ddot q = L_ddot e_x at any (xi, y, z)
    (zero at constant L_dot), and the element inertia force M q_dd + C q_d + K q equals
    int rho N^T (L_ddot e_x) = L_ddot * (M q_translation).  Exact up to rounding: 1e-12."""
    n, L, L_dot = 5, 0.9, 0.2
    el = AncfBeamElements(n, TUBE, STEEL)
    mesh = BeamMesh(el)
    q, qd, qdd = (mesh.gather(v) for v in _rigid_deployment(n, L, L_dot, L_ddot))
    l, l_dot, l_ddot = L / n, L_dot / n, L_ddot / n
    xi = np.linspace(0, 1, 7)
    y, z = TUBE.y[::5], TUBE.z[::5]
    for j in range(n):
        N, _, _ = shape_functions(xi[:, None], l, y[None], z[None])
        Nd, Ndd = shape_function_rates(xi[:, None], l, l_dot, l_ddot, n - j, y[None], z[None])
        E, Ed, Edd = (v[j].reshape(8, 3) for v in (q, qd, qdd))
        acc = N @ Edd + 2 * Nd @ Ed + Ndd @ E
        assert np.max(np.abs(acc - [L_ddot, 0, 0])) < 1e-12
        pos = N @ E
        assert np.allclose(pos[..., 0], (j + xi[:, None]) * l, rtol=0, atol=1e-15)
        assert np.allclose(pos[..., 1], y[None], rtol=0, atol=1e-17)
        assert np.allclose(pos[..., 2], z[None], rtol=0, atol=1e-17)
    M, C, K = el.inertia_matrices(l, l_dot, l_ddot)
    force = np.einsum("nab,nb->na", M, qdd) + np.einsum("nab,nb->na", C, qd) + np.einsum("nab,nb->na", K, q)
    t = np.zeros(24)
    t[[0, 12]] = 1.0
    expected = L_ddot * np.einsum("nab,b->na", M, t)
    assert np.max(np.abs(force - expected)) < 1e-12 * np.max(np.abs(M)) * max(1.0, L_dot)


def test_material_motion_matches_finite_differences_in_time():
    """Arbitrary motion: q(t) = q0 + q1 t + q2 t^2, L(t) = L0 + v t + a t^2/2.  A material point of
    element j (k = j+1) keeps x(t) = x(0) + L(t) - L(0) (Eq. 13), hence xi(t) = x(t)/l(t) - j.  Its
    position r(t) = N(xi(t), y, z, l(t)) q(t) is differenced in time (central, dt = 1e-4, error
    O(dt^2) ~ 1e-9): velocity vs N q_d + N_dot q (Eq. 11), acceleration vs N q_dd + 2 N_dot q_d +
    N_ddot q (Eqs. 10-15); then v^T (M q_dd + C q_d + K q) vs sum_p m_p (N v)_p . r_dd,FD(p) over the
    exact mass quadrature (Eqs. 16-19), and the kinetic energy 1/2 qd M qd + qd G1 q + 1/2 q G2 q vs
    sum 1/2 m |v|^2 from material_points.  Tolerances 1e-6 relative (FD error ~1e-8)."""
    n, L0, v, a = 3, 0.6, 0.15, -0.4
    el = AncfBeamElements(n, TUBE, STEEL)
    mesh = BeamMesh(el)
    rng = np.random.default_rng(7)
    q0 = mesh.reference_configuration(L0) + 1e-2 * rng.standard_normal(mesh.n_coords)
    q1, q2 = 0.1 * rng.standard_normal(mesh.n_coords), 0.1 * rng.standard_normal(mesh.n_coords)
    Lf = lambda t: L0 + v * t + 0.5 * a * t * t  # noqa: E731
    qf = lambda t: q0 + q1 * t + q2 * t * t  # noqa: E731
    t0, dt = 0.3, 1e-4
    L, Ld, Ldd = Lf(t0), v + a * t0, a
    l, l_dot, l_ddot = L / n, Ld / n, Ldd / n
    q, qd, qdd = (mesh.gather(x) for x in (qf(t0), q1 + 2 * q2 * t0, 2 * q2))
    g, w = np.polynomial.legendre.leggauss(5)
    xi0, wx = 0.5 * (g + 1), 0.5 * w
    sec = TUBE
    vtest = mesh.gather(rng.standard_normal(mesh.n_coords))
    lhs_v, rhs_v = 0.0, 0.0
    for j in range(n):
        x0 = (j + xi0) * l                                   # material coordinates at t0
        def pos(t):
            lt = Lf(t) / n
            xi = (x0 + Lf(t) - L) / lt - j
            N, _, _ = shape_functions(xi[:, None], lt, sec.y[None], sec.z[None])
            return N @ mesh.gather(qf(t))[j].reshape(8, 3)
        vel_fd = (pos(t0 + dt) - pos(t0 - dt)) / (2 * dt)
        acc_fd = (pos(t0 + dt) - 2 * pos(t0) + pos(t0 - dt)) / dt**2
        N, _, _ = shape_functions(xi0[:, None], l, sec.y[None], sec.z[None])
        Nd, Ndd = shape_function_rates(xi0[:, None], l, l_dot, l_ddot, n - j, sec.y[None], sec.z[None])
        E, Ed, Edd = (x[j].reshape(8, 3) for x in (q, qd, qdd))
        vel = N @ Ed + Nd @ E
        acc = N @ Edd + 2 * Nd @ Ed + Ndd @ E
        assert np.max(np.abs(vel - vel_fd)) < 1e-6 * np.max(np.abs(vel))
        assert np.max(np.abs(acc - acc_fd)) < 1e-6 * np.max(np.abs(acc))
        m = STEEL.density * l * wx[:, None] * sec.weights[None, :]
        rhs_v += np.sum(m[..., None] * (N @ vtest[j].reshape(8, 3)) * acc_fd)
    M, C, K = el.inertia_matrices(l, l_dot, l_ddot)
    force = np.einsum("nab,nb->na", M, qdd) + np.einsum("nab,nb->na", C, qd) + np.einsum("nab,nb->na", K, q)
    lhs_v = np.sum(vtest * force)
    assert lhs_v == pytest.approx(rhs_v, rel=1e-6)
    pos_p, vel_p, m_p = el.material_points(q, qd, l, l_dot)
    assert np.sum(m_p) == pytest.approx(STEEL.density * TUBE.A * L, rel=1e-13)
    G1, G2 = el.velocity_matrices(l, l_dot)
    T = sum(0.5 * qd[j] @ M[j] @ qd[j] + qd[j] @ G1[j] @ q[j] + 0.5 * q[j] @ G2[j] @ q[j] for j in range(n))
    assert T == pytest.approx(0.5 * np.sum(m_p * np.sum(vel_p**2, axis=1)), rel=1e-12)


# ------------------------------------------------------------------------------------------ mesh
def test_mesh_gather_scatter_and_assembly_are_consistent():
    """scatter_vector is the transpose of gather (v . gather(q) == scatter(v) . q); assemble_matrix
    (precomputed CSC pattern) equals the dense sum of element blocks and gather(q)^T m_e gather(q)."""
    el = AncfBeamElements(6, TUBE, STEEL)
    mesh = BeamMesh(el)
    rng = np.random.default_rng(11)
    q = rng.standard_normal(mesh.n_coords)
    v_e = rng.standard_normal((6, 24))
    assert np.sum(v_e * mesh.gather(q)) == pytest.approx(mesh.scatter_vector(v_e) @ q, rel=1e-13)
    m_e = rng.standard_normal((6, 24, 24))
    A = mesh.assemble_matrix(m_e)
    assert A.format == "csc" and A.shape == (84, 84)
    assert np.allclose(A.toarray(), mesh.assemble_dense(m_e), rtol=0, atol=1e-13)
    qe = mesh.gather(q)
    assert q @ (A @ q) == pytest.approx(np.einsum("na,nab,nb->", qe, m_e, qe), rel=1e-12)
    ref = mesh.reference_configuration(3.0, root=(1, 2, 3), axis=(0, 0, 2), y_axis=(1, 0, 0)).reshape(7, 4, 3)
    assert np.allclose(ref[:, 0], [[1, 2, 3 + 0.5 * k] for k in range(7)])
    assert np.allclose(ref[:, 1], [0, 0, 1]) and np.allclose(ref[:, 2], [1, 0, 0]) and np.allclose(ref[:, 3], [0, 1, 0])
    with pytest.raises(ValueError, match="y_axis"):
        mesh.reference_configuration(1.0, axis=(1, 0, 0), y_axis=(1, 1, 0))
