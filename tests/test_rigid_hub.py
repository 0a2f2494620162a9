"""Tests of the rigid hub in natural coordinates and the beam-hub joint (fmus/structural/rigid_hub.py),
including free-hub dynamics integrated with fmus/structural/generalized_alpha.py."""
import numpy as np
import pytest
import scipy.sparse as sp
from scipy.spatial.transform import Rotation

from fmus.structural import rigid_hub as rh
from fmus.structural.generalized_alpha import GeneralizedAlpha

MASS, RADIUS, HEIGHT = 500.0, 1.5, 2.0        # paper section 4: hub mass [kg], radius [m], height [m]
J_AXIAL = MASS * RADIUS**2 / 2.0              # solid cylinder about its axis [kg m2]
J_TRANSVERSE = MASS * (3.0 * RADIUS**2 + HEIGHT**2) / 12.0   # about a diameter through the centre [kg m2]
FD_STEP = 1e-6


def placed(rotation, centre):
    """Hub coordinates of the default hub rotated by `rotation` about its centre and moved to `centre`."""
    A = rotation.as_matrix()
    q0 = rh.initial_hub_coordinates(HEIGHT)
    q = np.empty(12)
    q[0:3], q[3:6] = centre + A @ q0[0:3], centre + A @ q0[3:6]
    q[6:9], q[9:12] = A @ q0[6:9], A @ q0[9:12]
    return q


ROT = Rotation.from_rotvec([0.3, -0.2, 0.1])
CENTRE = np.array([0.5, -0.3, 0.2])
QH = placed(ROT, CENTRE)


def root_node(qh):
    """Beam node 1 in the reference joint state: at mid-height on the surface along u, r_x = u, r_y = v, r_z = w."""
    A = rh.hub_frame(qh, HEIGHT)
    return np.concatenate([0.5 * (qh[0:3] + qh[3:6]) + RADIUS * qh[6:9], A[:, 0], A[:, 1], A[:, 2]])


def fd_jacobian(fun, x, step=FD_STEP):
    """Central finite-difference Jacobian of fun at x."""
    cols = []
    for k in range(x.size):
        e = np.zeros_like(x)
        e[k] = step
        cols.append((fun(x + e) - fun(x - e)) / (2.0 * step))
    return np.column_stack(cols)


def cylinder_quadrature(n_r=4, n_z=4, n_phi=8):
    """Local points (x, y, z from r_i) and weights (volume) exact for polynomials of degree <= 7 in r and z and
    trigonometric degree < n_phi in phi over the solid cylinder (Gauss-Legendre in r and z, uniform in phi)."""
    gr, wr = np.polynomial.legendre.leggauss(n_r)
    gz, wz = np.polynomial.legendre.leggauss(n_z)
    r, wr = 0.5 * RADIUS * (gr + 1.0), 0.5 * RADIUS * wr
    z, wz = 0.5 * HEIGHT * (gz + 1.0), 0.5 * HEIGHT * wz
    phi = 2.0 * np.pi * np.arange(n_phi) / n_phi
    R_, P_, Z_ = np.meshgrid(r, phi, z, indexing="ij")
    W = (wr * r)[:, None, None] * (2.0 * np.pi / n_phi) * wz[None, None, :] * np.ones_like(R_)
    return np.column_stack([(R_ * np.cos(P_)).ravel(), (R_ * np.sin(P_)).ravel(), Z_.ravel()]), W.ravel()


def shape_matrix(x, y, z):
    """N-bar of Eq. (1): r = N-bar qh, 3 x 12."""
    return np.hstack([(1.0 - z / HEIGHT) * np.eye(3), (z / HEIGHT) * np.eye(3), x * np.eye(3), y * np.eye(3)])


# ---------------------------------------------------------------------------------------------------------------
def test_mass_matrix_equals_volume_integral():
    """Eq. (29) equals int rho N-bar^T N-bar dV over the homogeneous solid cylinder (r_i, r_j at the face
    centres), computed by a quadrature exact for this polynomial integrand; agreement to 1e-13 relative."""
    pts, w = cylinder_quadrature()
    rho = MASS / (np.pi * RADIUS**2 * HEIGHT)
    M = sum(wk * rho * shape_matrix(*p).T @ shape_matrix(*p) for p, wk in zip(pts, w))
    np.testing.assert_allclose(rh.mass_matrix(MASS, RADIUS), M, rtol=1e-13, atol=1e-13 * MASS)


def test_mass_matrix_gives_cylinder_inertia():
    """Kinetic energy 1/2 qd^T M qd of rigid rotations about the centre: J_axial = m R^2/2 about z-bar and
    J_transverse = m (3R^2 + L^2)/12 about x-bar (closed forms for the solid cylinder), to 1e-13."""
    M = rh.mass_matrix(MASS, RADIUS)
    A = ROT.as_matrix()
    for axis, J in ((A[:, 2], J_AXIAL), (A[:, 0], J_TRANSVERSE)):
        qd = rh.rigid_velocity(QH, 0.7 * axis)
        assert 0.5 * qd @ M @ qd == pytest.approx(0.5 * J * 0.7**2, rel=1e-13)


def test_bad_hub_parameters_raise():
    """Non-positive hub parameters raise ValueError naming the scene key."""
    with pytest.raises(ValueError, match="hub.mass"):
        rh.mass_matrix(-1.0, RADIUS)
    with pytest.raises(ValueError, match="hub.radius"):
        rh.mass_matrix(MASS, 0.0)
    with pytest.raises(ValueError, match="hub.height"):
        rh.rigid_body_constraints(QH, float("nan"))


def test_rigid_body_constraints_vanish_and_jacobians_match_finite_differences():
    """Phi = 0 (to 1e-15) at the default and at a rotated, shifted placement; Phi_q and H = d(Phi_q^T lam)/dq
    equal central finite differences (relative 1e-6; exact up to round-off for quadratic Phi); the velocity
    terms equal d2/ds2 Phi(q + s w) (central differences, relative 1e-6)."""
    rng = np.random.default_rng(1)
    for qh in (rh.initial_hub_coordinates(HEIGHT), QH):
        Phi, J, _ = rh.rigid_body_constraints(qh, HEIGHT)
        assert np.abs(Phi).max() < 1e-15 * HEIGHT**2 * 10
    q = QH + 0.05 * rng.standard_normal(12)              # generic (non-rigid) point for the derivative checks
    lam = rng.standard_normal(6)
    w = rng.standard_normal(12)
    _, J, H = rh.rigid_body_constraints(q, HEIGHT, lam)
    Jfd = fd_jacobian(lambda x: rh.rigid_body_constraints(x, HEIGHT)[0], q)
    np.testing.assert_allclose(J, Jfd, rtol=1e-6, atol=1e-6 * np.abs(J).max())
    Hfd = fd_jacobian(lambda x: rh.rigid_body_constraints(x, HEIGHT)[1].T @ lam, q)
    np.testing.assert_allclose(H, Hfd, rtol=1e-6, atol=1e-6 * np.abs(H).max())
    s = 1e-3
    d2 = (rh.rigid_body_constraints(q + s * w, HEIGHT)[0] - 2 * rh.rigid_body_constraints(q, HEIGHT)[0]
          + rh.rigid_body_constraints(q - s * w, HEIGHT)[0]) / s**2
    vt = rh.rigid_body_velocity_terms(q, w, HEIGHT)
    np.testing.assert_allclose(vt, d2, rtol=1e-6, atol=1e-6 * np.abs(vt).max())


def test_joint_constraints_jacobians_hessian_and_rank():
    """Joint of Eq. (30): Phi = 0 (to 1e-15) in the reference state (node 1 at mid-height on the surface,
    gradients = hub frame), also after a common rigid motion; J_hub, J_node and the 24 x 24 H equal central
    finite differences (rtol 1e-6, atol 1e-9 for the exact zeros); the combined 12 x 24 Jacobian
    [[J_rb, 0], [J_hub, J_node]] has full rank 12 at the reference state (smallest singular value > 1e-3 of the
    largest)."""
    for qh in (rh.initial_hub_coordinates(HEIGHT), QH):
        Phi, _, _, _ = rh.joint_constraints(qh, root_node(qh), RADIUS)
        assert np.abs(Phi).max() < 1e-15 * 10
    rng = np.random.default_rng(2)
    x = np.concatenate([QH, root_node(QH)]) + 0.05 * rng.standard_normal(24)
    lam = rng.standard_normal(6)
    _, Jh, Jn, H = rh.joint_constraints(x[:12], x[12:], RADIUS, lam)
    Jfd = fd_jacobian(lambda y: rh.joint_constraints(y[:12], y[12:], RADIUS)[0], x)
    np.testing.assert_allclose(np.hstack([Jh, Jn]), Jfd, rtol=1e-6, atol=1e-9)

    def gen_force(y):
        _, a, b, _ = rh.joint_constraints(y[:12], y[12:], RADIUS)
        return np.hstack([a, b]).T @ lam
    np.testing.assert_allclose(H, fd_jacobian(gen_force, x), rtol=1e-6, atol=1e-9)
    w = rng.standard_normal(24)
    s = 1e-3
    phi = lambda y: rh.joint_constraints(y[:12], y[12:], RADIUS)[0]
    d2 = (phi(x + s * w) - 2 * phi(x) + phi(x - s * w)) / s**2
    np.testing.assert_allclose(rh.joint_velocity_terms(x[:12], x[12:], w[:12], w[12:], RADIUS), d2,
                               rtol=1e-6, atol=1e-6)
    qh = rh.initial_hub_coordinates(HEIGHT)
    _, Jr, _ = rh.rigid_body_constraints(qh, HEIGHT)
    _, Jh, Jn, _ = rh.joint_constraints(qh, root_node(qh), RADIUS)
    J = np.block([[Jr, np.zeros((6, 12))], [Jh, Jn]])
    sv = np.linalg.svd(J, compute_uv=False)
    assert np.linalg.matrix_rank(J) == 12 and sv[-1] > 1e-3 * sv[0]


def test_spin_driven_joint_rhs_matches_time_derivatives():
    """Spin-driven mode: qh(t) from prescribed_spin (Omega = 0.3 rad/s) and an arbitrary node path q1(t) =
    q1_0 + t w + t^2/2 b.  With Phi(t) = Phi_joint(qh(t), q1(t)): J_node q1' - velocity_rhs = dPhi/dt and
    J_node q1'' - acceleration_rhs = d2Phi/dt2 (central differences, dt = 1e-4, absolute 1e-6).  Also
    prescribed_spin's qh_dot, qh_ddot equal the differences of qh(t), and qh(t) keeps Phi_rb = 0."""
    om, t0, dt = 0.3, 0.7, 1e-4
    rng = np.random.default_rng(3)
    q10 = root_node(rh.initial_hub_coordinates(HEIGHT))
    w, b = rng.standard_normal(12), rng.standard_normal(12)
    path = lambda t: q10 + t * w + 0.5 * t * t * b
    phi = lambda t: rh.joint_constraints(rh.prescribed_spin(t, om, HEIGHT)[0], path(t), RADIUS)[0]
    qh, qh_d, qh_dd = rh.prescribed_spin(t0, om, HEIGHT)
    q1, q1_d, q1_dd = path(t0), w + t0 * b, b
    _, _, Jn, _ = rh.joint_constraints(qh, q1, RADIUS)
    vel_rhs, acc_rhs = rh.joint_rheonomic_rhs(qh, qh_d, qh_dd, q1, q1_d, RADIUS)
    np.testing.assert_allclose(Jn @ q1_d - vel_rhs, (phi(t0 + dt) - phi(t0 - dt)) / (2 * dt), atol=1e-6)
    np.testing.assert_allclose(Jn @ q1_dd - acc_rhs, (phi(t0 + dt) - 2 * phi(t0) + phi(t0 - dt)) / dt**2,
                               atol=1e-6)
    qs = [rh.prescribed_spin(t, om, HEIGHT)[0] for t in (t0 - dt, t0, t0 + dt)]
    np.testing.assert_allclose(qh_d, (qs[2] - qs[0]) / (2 * dt), atol=1e-8)
    np.testing.assert_allclose(qh_dd, (qs[2] - 2 * qs[1] + qs[0]) / dt**2, atol=1e-6)
    assert np.abs(rh.rigid_body_constraints(qh, HEIGHT)[0]).max() < 1e-14


def test_torque_generalized_force_by_virtual_work():
    """For a rigid virtual rotation dtheta (dq = rigid_velocity(qh, dtheta)) the virtual work Q.dq equals
    tau.dtheta, and a virtual translation does no work (exact identities; checked to 1e-13 relative for random
    tau, dtheta at a rotated placement)."""
    rng = np.random.default_rng(4)
    for _ in range(5):
        tau, dth, dc = rng.standard_normal((3, 3))
        Q = rh.torque_generalized_force(QH, tau, HEIGHT)
        assert Q @ rh.rigid_velocity(QH, dth) == pytest.approx(tau @ dth, rel=1e-13, abs=1e-13)
        assert Q @ rh.rigid_velocity(QH, np.zeros(3), dc) == pytest.approx(0.0, abs=1e-13)


def test_momentum_matches_volume_integral_and_closed_form():
    """Rigid motion (omega, v_c) at a rotated placement: linear and angular momentum from ``momentum`` equal
    int rho r' dV and int rho r x r' dV (quadrature as above, relative 1e-13) and the closed form
    p = m v_c, H = m c x v_c + A diag(J_t, J_t, J_a) A^T omega (relative 1e-13)."""
    omega, vc = np.array([0.2, -0.1, 0.3]), np.array([0.01, 0.02, -0.03])
    qd = rh.rigid_velocity(QH, omega, vc)
    p, H = rh.momentum(QH, qd, MASS, RADIUS)
    pts, w = cylinder_quadrature()
    rho = MASS / (np.pi * RADIUS**2 * HEIGHT)
    P_int, H_int = np.zeros(3), np.zeros(3)
    for pt, wk in zip(pts, w):
        N = shape_matrix(*pt)
        P_int += wk * rho * N @ qd
        H_int += wk * rho * np.cross(N @ QH, N @ qd)
    A = ROT.as_matrix()
    H_exact = MASS * np.cross(CENTRE, vc) + A @ np.diag([J_TRANSVERSE, J_TRANSVERSE, J_AXIAL]) @ A.T @ omega
    np.testing.assert_allclose(p, P_int, rtol=1e-13)
    np.testing.assert_allclose(p, MASS * vc, rtol=1e-13)
    np.testing.assert_allclose(H, H_int, rtol=1e-13)
    np.testing.assert_allclose(H, H_exact, rtol=1e-13)


def test_hub_frame_and_attitude_angle_sign():
    """hub_frame is orthonormal for a rigid placement (1e-14); turning the hub counterclockwise by 0.2 rad as
    seen from -Y (X right, Z up), i.e. a rotation of -0.2 rad about +Y, gives the planar angle +0.2 and the
    unsigned angle 0.2; turning about +Y gives -0.2 and 0.2 (Fig. 9 convention)."""
    A = rh.hub_frame(QH, HEIGHT)
    np.testing.assert_allclose(A.T @ A, np.eye(3), atol=1e-14)
    for angle, planar in ((-0.2, 0.2), (0.2, -0.2)):
        qh = placed(Rotation.from_rotvec([0.0, angle, 0.0]), np.zeros(3))
        unsigned, signed = rh.attitude_angle(qh, HEIGHT)
        assert signed == pytest.approx(planar, abs=1e-14)
        assert unsigned == pytest.approx(0.2, abs=1e-14)


# ---------------------------------------------------------------------------------------------------------------
def _dense_csr(A):
    """A dense matrix as CSR with every entry stored (cheaper than scipy's dense -> sparse conversion)."""
    r, c = A.shape
    return sp.csr_matrix((A.ravel(), np.tile(np.arange(c), r), np.arange(0, r * c + 1, c)), shape=A.shape)


class FreeHub:
    """The free rigid hub as a DAEProblem: 12 natural coordinates, 6 rigid-body constraints, optional torque."""

    n_coords, n_constraints = 12, 6

    def __init__(self, torque=(0.0, 0.0, 0.0)):
        self.tau = np.asarray(torque, float)
        self.M = sp.csr_matrix(rh.mass_matrix(MASS, RADIUS))
        # Q(qh) is linear in qh: its Jacobian column by column (exact)
        self.K = sp.csr_matrix(-np.column_stack([rh.torque_generalized_force(e, self.tau, HEIGHT)
                                                 for e in np.eye(12)]))

    def mass(self, t):
        return self.M

    def forces(self, q, v, t, jacobian):
        f = -rh.torque_generalized_force(q, self.tau, HEIGHT)
        return (f, self.K, None) if jacobian else (f, None, None)

    def constraints(self, q, t, lam=None):
        Phi, J, H = rh.rigid_body_constraints(q, HEIGHT, lam)
        return Phi, _dense_csr(J), (None if H is None else _dense_csr(H))

    def constraint_velocity_rhs(self, q, t):
        return np.zeros(6)

    def constraint_acceleration_rhs(self, q, v, t):
        return -rh.rigid_body_velocity_terms(q, v, HEIGHT)


def run_free_hub(omega, h, t_end, torque=(0.0, 0.0, 0.0), v_centre=(0.01, 0.02, -0.03)):
    """Integrate the free hub from the rotated placement QH; returns (initial state, final state, stats, problem)."""
    p = FreeHub(torque)
    ga = GeneralizedAlpha(0.8)
    st0 = ga.initialize(p, 0.0, QH, rh.rigid_velocity(QH, omega, np.asarray(v_centre)), h_start=h)
    st, stats = ga.advance(p, st0, t_end, h)
    return st0, st, stats, p


def test_free_hub_spinning_about_tilted_axis_conserves_momenta_and_energy():
    """Torque-free hub spinning at 0.3 rad/s about its own axis, which is tilted (rotation vector (0.3, -0.2,
    0.1)), drifting at v_c = (1, 2, -3) cm/s; h = 10 ms, 2000 steps (20 s), rho_inf = 0.8, perturbed start.
    Expected: steady rotation about a principal axis is a relative equilibrium of the discrete scheme, and the
    constraint forces do no net work and exert no net force or torque, so linear and angular momentum and the
    kinetic energy stay constant up to the Newton tolerance and round-off (measured 2e-11, 1e-10, 2e-10; with
    the plain start a constant O(h^2) offset ~5e-8 is left by the start transient).  Asserted: relative changes < 1e-8;
    |Phi| <= tol (1 + |q|) at every step."""
    axis = ROT.as_matrix()[:, 2]
    st0, st, stats, p = run_free_hub(0.3 * axis, 0.01, 20.0)
    P0, H0 = rh.momentum(st0.q, st0.v, MASS, RADIUS)
    P, H = rh.momentum(st.q, st.v, MASS, RADIUS)
    E0, E = 0.5 * st0.v @ p.M @ st0.v, 0.5 * st.v @ p.M @ st.v
    assert np.linalg.norm(P - P0) < 1e-8 * np.linalg.norm(P0)
    assert np.linalg.norm(H - H0) < 1e-8 * np.linalg.norm(H0)
    assert abs(E - E0) < 1e-8 * E0
    assert stats.max_constraint_norm <= 1e-10 * (1.0 + np.abs(st.q).max())


def test_free_hub_precession_angular_momentum_error_is_second_order():
    """Torque-free precession (omega = 0.3 rad/s about z-bar plus 0.1 rad/s about x-bar, J_t != J_a): the
    angular momentum vector is constant in the exact solution but generalized-alpha does not conserve it
    exactly; the relative error after 5 s is O(h^2): fitted order over h = 20, 10, 5 ms within 2 +- 0.2, and
    < 1e-6 at h = 5 ms.  Linear momentum stays at 1e-8 (translations decouple exactly)."""
    A = ROT.as_matrix()
    hs = np.array([0.02, 0.01, 0.005])
    errs = []
    for h in hs:
        st0, st, _, _ = run_free_hub(0.3 * A[:, 2] + 0.1 * A[:, 0], h, 5.0)
        P0, H0 = rh.momentum(st0.q, st0.v, MASS, RADIUS)
        P, H = rh.momentum(st.q, st.v, MASS, RADIUS)
        errs.append(np.linalg.norm(H - H0) / np.linalg.norm(H0))
        assert np.linalg.norm(P - P0) < 1e-8 * np.linalg.norm(P0)
    assert abs(np.polyfit(np.log(hs), np.log(errs), 1)[0] - 2.0) < 0.2
    assert errs[-1] < 1e-6


def test_constant_axial_torque_spins_hub_up_at_tau_over_J():
    """Hub at rest, torque tau = 10 N m about its own (tilted) axis: closed form Omega(t) = tau t / J with
    J = m R^2/2 = 562.5 kg m2, axial angular momentum tau t, rotation angle tau t^2/(2J).  After 5 s, for
    h = 20, 10, 5 ms: both relative errors converge with fitted order 2 +- 0.1 and are < 1e-6 at h = 5 ms
    (measured 4.9e-8 and 3.1e-8); the angular momentum across the axis stays < 1e-8 of tau t."""
    A = ROT.as_matrix()
    tau, t_end = 10.0, 5.0
    hs = np.array([0.02, 0.01, 0.005])
    e_H, e_angle = [], []
    for h in hs:
        _, st, _, _ = run_free_hub(np.zeros(3), h, t_end, torque=tau * A[:, 2], v_centre=np.zeros(3))
        _, H = rh.momentum(st.q, st.v, MASS, RADIUS)
        u = st.q[6:9]
        angle = np.arctan2(u @ A[:, 1], u @ A[:, 0])
        e_H.append(abs(H @ A[:, 2] / (tau * t_end) - 1.0))
        e_angle.append(abs(angle / (tau * t_end**2 / (2.0 * J_AXIAL)) - 1.0))
        assert np.linalg.norm(H - (H @ A[:, 2]) * A[:, 2]) < 1e-8 * tau * t_end
    for errs in (e_H, e_angle):
        assert abs(np.polyfit(np.log(hs), np.log(errs), 1)[0] - 2.0) < 0.1
        assert errs[-1] < 1e-6
