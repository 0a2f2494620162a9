"""Rigid hub in natural coordinates and the beam-hub joint (paper Eqs. 1-2, 29, 30, 44; THEORY_NOTES (d)).

Hub coordinates (Eq. 2): qh = [r_i, r_j, u, v] (12 entries, global frame).  r_i and r_j are the centres of
the bottom and top faces, on the hub axis z-bar, a distance L-bar (the hub height) apart; u || x-bar and
v || y-bar are unit vectors.  A body point with local coordinates (x, y, z) measured from r_i sits at
(Eq. 1, Garcia de Jalon's form)

    r = (1 - z/L) r_i + (z/L) r_j + x u + y v,    N-bar = [(1 - z/L) I3, (z/L) I3, x I3, y I3].

Every matrix below is built from scalar 3x3 blocks (s I3), which is what makes the momentum sums of
``momentum`` possible.  Default placement: hub centre at the origin, axis along global Z, u = X, v = Y.

All functions are pure (numpy in, numpy out).  Sign convention of the velocity terms: for a constraint
Phi(q) = 0 that is quadratic in q, d2Phi/dt2 = Phi_q a + (Phi_q v)_q v, and the ``*_velocity_terms``
functions return (Phi_q v)_q v, so that the acceleration right-hand side is gamma = -(that).
"""
from __future__ import annotations

import math

import numpy as np

I3 = np.eye(3)
# index slices of the four 3-vectors in qh
RI, RJ, U, V = slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12)
# node coordinates of the beam, q1 = [r_1, r_x1, r_y1, r_z1]
R1, RX1, RY1, RZ1 = slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12)


def _cross(a, b):
    """a x b for two 3-vectors (np.cross is ~50x slower on single vectors)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def _check_positive(name, value):
    """Raise ValueError unless value is a finite number > 0."""
    if not (np.isscalar(value) and np.isfinite(value) and value > 0.0):
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    return float(value)


def _vec(name, x, size):
    """x as a float array of the given size (ValueError naming it otherwise)."""
    x = np.asarray(x, dtype=float).reshape(-1)
    if x.shape != (size,) or not np.isfinite(x).all():
        raise ValueError(f"{name} must be {size} finite values, got shape {x.shape}")
    return x


def _select(block):
    """3 x 12 selection matrix of one 3-vector block (0: r_i, 1: r_j, 2: u, 3: v / r_x1 ...)."""
    S = np.zeros((3, 12))
    S[:, 3 * block:3 * block + 3] = I3
    return S


def mass_matrix(mass, radius):
    """Constant mass matrix M-bar of the hub, Eq. (29).

    M-bar = int rho N-bar^T N-bar dV for a homogeneous solid cylinder with r_i, r_j at the end-face centres:
    m [1/3, 1/6; 1/6, 1/3] (x) I3 on (r_i, r_j) and m R^2/4 I3 on u and on v, no coupling (the cross
    integrals int x dV, int y dV, int x y dV vanish by symmetry).  It does not depend on the height.

    Parameters
    ----------
    mass : float
        Hub mass m-bar [kg].
    radius : float
        Hub radius R-bar [m].

    Returns
    -------
    ndarray (12, 12)
        [kg] on the r blocks, [kg m2] on the u, v blocks.
    """
    m = _check_positive("hub.mass", mass)
    R = _check_positive("hub.radius", radius)
    M = np.zeros((12, 12))
    M[RI, RI] = M[RJ, RJ] = m / 3.0 * I3
    M[RI, RJ] = M[RJ, RI] = m / 6.0 * I3
    M[U, U] = M[V, V] = m * R * R / 4.0 * I3
    return M


def initial_hub_coordinates(height):
    """Default placement qh0 (12,): centre at the origin, axis along Z, u = X, v = Y [m, -].

    Parameters
    ----------
    height : float
        Hub height L-bar [m].
    """
    L = _check_positive("hub.height", height)
    return np.array([0.0, 0.0, -0.5 * L, 0.0, 0.0, 0.5 * L, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0])


def rigid_body_constraints(qh, height, lam=None):
    """The six rigid-body constraints of the natural coordinates (THEORY_NOTES (d)).

    Phi = [d.d - L^2, u.u - 1, v.v - 1, u.v, d.u, d.v],  d = r_j - r_i.

    Parameters
    ----------
    qh : array (12,)
        Hub coordinates [m, -].
    height : float
        Hub height L-bar [m].
    lam : array (6,), optional
        Multipliers; if given, H = d(Phi_q^T lam)/dqh is returned.

    Returns
    -------
    Phi : ndarray (6,)
        [m2, -, -, -, m, m].
    Phi_q : ndarray (6, 12)
    H : ndarray (12, 12) or None
        Constant in qh (all constraints are quadratic).
    """
    qh = _vec("qh", qh, 12)
    L = _check_positive("hub.height", height)
    Phi, J = _rigid_body_kernel(qh, L)
    H = None if lam is None else _vec("lam", lam, 6) @ RIGID_BODY_HESSIAN_BASIS.reshape(6, 144)
    return Phi, J, (None if H is None else H.reshape(12, 12))


def _rigid_body_kernel(qh, L):
    """(Phi (6,), Phi_q (6, 12)) of the rigid-body constraints; no validation (hot path: qh (12,) float)."""
    d = qh[RJ] - qh[RI]
    u, v = qh[U], qh[V]
    Phi = np.array([d @ d - L * L, u @ u - 1.0, v @ v - 1.0, u @ v, d @ u, d @ v])
    J = np.zeros((6, 12))
    J[0, RI], J[0, RJ] = -2.0 * d, 2.0 * d
    J[1, U] = 2.0 * u
    J[2, V] = 2.0 * v
    J[3, U], J[3, V] = v, u
    J[4, RI], J[4, RJ], J[4, U] = -u, u, d
    J[5, RI], J[5, RJ], J[5, V] = -v, v, d
    return Phi, J


def _rigid_body_hessian_basis():
    """H_k = d(Phi_q^T e_k)/dqh (6, 12, 12): constant, since all six constraints are quadratic in qh."""
    D = _select(1) - _select(0)       # d = D qh
    Us, Vs = _select(2), _select(3)
    return np.array([2.0 * D.T @ D, 2.0 * Us.T @ Us, 2.0 * Vs.T @ Vs, Us.T @ Vs + Vs.T @ Us,
                     D.T @ Us + Us.T @ D, D.T @ Vs + Vs.T @ D])


def rigid_body_velocity_terms(qh, qh_dot, height=None):
    """(Phi_q qh_dot)_q qh_dot of the rigid-body constraints (6,), so gamma = -(this) [m2/s2, 1/s2].

    = [2 |d'|^2, 2 |u'|^2, 2 |v'|^2, 2 u'.v', 2 d'.u', 2 d'.v'], d' = r_j' - r_i'.  qh and height are
    accepted for a uniform call signature; the terms do not depend on them.
    """
    w = _vec("qh_dot", qh_dot, 12)
    dd = w[RJ] - w[RI]
    ud, vd = w[U], w[V]
    return 2.0 * np.array([dd @ dd, ud @ ud, vd @ vd, ud @ vd, dd @ ud, dd @ vd])


def joint_constraints(qh, q1, radius, lam=None):
    """Beam-hub joint, Eq. (30), for beam node 1 q1 = [r_1, r_x1, r_y1, r_z1].

    Phi = [r_1 - (r_i + r_j)/2 - R u (3),  r_x1.d,  r_y1.d,  r_x1.v],  d = r_j - r_i.
    Together: r_x1 || u and r_y1 in the hub's x-y plane; the root point sits on the lateral surface at
    mid-height in the x-bar direction.  Stretch and shear of the root gradients stay free.

    Parameters
    ----------
    qh : array (12,)
        Hub coordinates [m, -].
    q1 : array (12,)
        Coordinates of beam node 1 [m, -].
    radius : float
        Hub radius R-bar [m].
    lam : array (6,), optional
        Multipliers; if given, H = d(Phi_q^T lam)/d[qh, q1] (24 x 24) is returned.

    Returns
    -------
    Phi : ndarray (6,)
        [m, m, m, m, m, m].
    J_hub : ndarray (6, 12)
        dPhi/dqh.
    J_node : ndarray (6, 12)
        dPhi/dq1.
    H : ndarray (24, 24) or None
        Ordered [qh, q1]; constant in the coordinates.
    """
    qh = _vec("qh", qh, 12)
    q1 = _vec("q1", q1, 12)
    R = float(radius)
    if not (np.isfinite(R) and R >= 0.0):
        raise ValueError(f"hub.radius must be a finite number >= 0, got {radius!r}")
    Phi, Jh, Jn = _joint_kernel(qh, q1, R)
    H = None
    if lam is not None:
        H = (_vec("lam", lam, 6) @ JOINT_HESSIAN_BASIS.reshape(6, 576)).reshape(24, 24)
    return Phi, Jh, Jn, H


_JOINT_JH = np.zeros((6, 12))
_JOINT_JH[0:3, RI] = _JOINT_JH[0:3, RJ] = -0.5 * I3
_JOINT_JN = np.zeros((6, 12))
_JOINT_JN[0:3, R1] = I3


def _joint_kernel(qh, q1, R):
    """(Phi (6,), J_hub, J_node (6, 12)) of the joint, Eq. (30); no validation (hot path)."""
    d = qh[RJ] - qh[RI]
    rx, ry, v = q1[RX1], q1[RY1], qh[V]
    Phi = np.empty(6)
    Phi[0:3] = q1[R1] - 0.5 * (qh[RI] + qh[RJ]) - R * qh[U]
    Phi[3], Phi[4], Phi[5] = rx @ d, ry @ d, rx @ v
    Jh = _JOINT_JH.copy()
    Jn = _JOINT_JN.copy()
    Jh[0:3, U] = -R * I3
    Jh[3, RI], Jh[3, RJ] = -rx, rx
    Jn[3, RX1] = d
    Jh[4, RI], Jh[4, RJ] = -ry, ry
    Jn[4, RY1] = d
    Jh[5, V] = rx
    Jn[5, RX1] = v
    return Phi, Jh, Jn


def _joint_hessian_basis():
    """H_k = d(Phi_q^T e_k)/d[qh, q1] (6, 24, 24) of the joint: constant (rows 0-2 linear, 3-5 bilinear)."""
    def sel(block):
        S = np.zeros((3, 24))
        S[:, 3 * block:3 * block + 3] = I3
        return S
    D = sel(1) - sel(0)
    Vs, RX, RY = sel(3), sel(5), sel(6)
    H = np.zeros((6, 24, 24))
    H[3] = RX.T @ D + D.T @ RX
    H[4] = RY.T @ D + D.T @ RY
    H[5] = RX.T @ Vs + Vs.T @ RX
    return H


def section_clamp_constraints(qh, q1, lam=None):
    """Two extra root constraints that hold the root cross-section perpendicular to the hub's u axis.

    Phi = [r_y1 . u, r_z1 . u].  Eq. (30) leaves the root section free to shear (r_z1 may tilt towards
    u while r_x1 stays along u); the bending moment at the root then has to build up through the shear
    over a length sqrt(EI / GA) (1.1 cm for the Table-1 tube), which softens the root once elements are
    that short.  With these two rows the root is an Euler-Bernoulli clamp (no root shear) [I].

    Returns
    -------
    Phi : ndarray (2,)
    J_hub, J_node : ndarray (2, 12)
    H : ndarray (24, 24) or None
        d(Phi_q^T lam)/d[qh, q1] when lam is given.
    """
    qh = _vec("qh", qh, 12)
    q1 = _vec("q1", q1, 12)
    Phi, Jh, Jn = _section_clamp_kernel(qh, q1)
    H = None
    if lam is not None:
        H = (_vec("lam", lam, 2) @ SECTION_CLAMP_HESSIAN_BASIS.reshape(2, 576)).reshape(24, 24)
    return Phi, Jh, Jn, H


def _section_clamp_kernel(qh, q1):
    """(Phi (2,), J_hub, J_node (2, 12)) of section_clamp_constraints; no validation (hot path)."""
    u = qh[U]
    Phi = np.array([q1[RY1] @ u, q1[RZ1] @ u])
    Jh = np.zeros((2, 12))
    Jn = np.zeros((2, 12))
    Jh[0, U], Jn[0, RY1] = q1[RY1], u
    Jh[1, U], Jn[1, RZ1] = q1[RZ1], u
    return Phi, Jh, Jn


def _section_clamp_hessian_basis():
    """H_k = d(Phi_q^T e_k)/d[qh, q1] (2, 24, 24) of the section clamp (bilinear in u and r_y1, r_z1)."""
    H = np.zeros((2, 24, 24))
    for k, blk in ((0, RY1), (1, RZ1)):
        rows = slice(12 + blk.start, 12 + blk.stop)
        H[k, U, rows] += I3
        H[k, rows, U] += I3
    return H


RIGID_BODY_HESSIAN_BASIS = _rigid_body_hessian_basis()          # (6, 12, 12), H = lam @ basis
JOINT_HESSIAN_BASIS = _joint_hessian_basis()                    # (6, 24, 24) over [qh, q1]
SECTION_CLAMP_HESSIAN_BASIS = _section_clamp_hessian_basis()    # (2, 24, 24) over [qh, q1]


def section_clamp_velocity_terms(qh_dot, q1_dot):
    """(Phi_q w)_q w of section_clamp_constraints for w = [qh_dot, q1_dot] (2,): 2 r_y1'.u', 2 r_z1'.u'."""
    wh = _vec("qh_dot", qh_dot, 12)
    w1 = _vec("q1_dot", q1_dot, 12)
    return 2.0 * np.array([w1[RY1] @ wh[U], w1[RZ1] @ wh[U]])


def joint_velocity_terms(qh, q1, qh_dot, q1_dot, radius=None):
    """(Phi_q w)_q w of the joint constraints for w = [qh_dot, q1_dot] (6,), so gamma = -(this) [m/s2].

    The three position rows are linear (zero); the bilinear rows give 2 r_x1'.d', 2 r_y1'.d', 2 r_x1'.v'.
    In the spin-driven mode (qh prescribed) the same expression with the prescribed qh_dot contains the
    Phi_qt terms, and gamma = -(this) - J_hub qh_ddot; see ``joint_rheonomic_rhs``.
    qh, q1 and radius are accepted for a uniform call signature; the terms do not depend on them.
    """
    wh = _vec("qh_dot", qh_dot, 12)
    w1 = _vec("q1_dot", q1_dot, 12)
    dd = wh[RJ] - wh[RI]
    return np.array([0.0, 0.0, 0.0, 2.0 * w1[RX1] @ dd, 2.0 * w1[RY1] @ dd, 2.0 * w1[RX1] @ wh[V]])


def joint_rheonomic_rhs(qh, qh_dot, qh_ddot, q1, q1_dot, radius):
    """Right-hand sides of the joint when the hub motion qh(t) is prescribed (spin-driven mode).

    Phi(q1, t) = Phi_joint(qh(t), q1).  Returns (velocity_rhs, acceleration_rhs), both (6,):
    velocity_rhs = -Phi_t = -J_hub qh_dot (so J_node q1_dot = velocity_rhs), and
    acceleration_rhs = -J_hub qh_ddot - joint_velocity_terms(qh_dot, q1_dot) (so J_node q1_ddot = that),
    which includes -(Phi_q q1_dot)_q q1_dot - 2 Phi_qt q1_dot - Phi_tt [m/s, m/s2].
    """
    _, Jh, _, _ = joint_constraints(qh, q1, radius)
    qh_dot = _vec("qh_dot", qh_dot, 12)
    qh_ddot = _vec("qh_ddot", qh_ddot, 12)
    return -Jh @ qh_dot, -Jh @ qh_ddot - joint_velocity_terms(qh, q1, qh_dot, q1_dot)


def hub_frame(qh, height):
    """Hub frame A = [u, v, (r_j - r_i)/L] (3 x 3, columns), Eq. (44).

    Local components of a global vector x are A^T x (exactly for a rigid configuration).

    Parameters
    ----------
    qh : array (12,)
        Hub coordinates [m, -].
    height : float
        Hub height L-bar [m].
    """
    return _hub_frame_kernel(_vec("qh", qh, 12), _check_positive("hub.height", height))


def _hub_frame_kernel(qh, L):
    """hub_frame without validation (hot path: outputs, the integrator's turned matrix reuse)."""
    A = np.empty((3, 3))
    A[:, 0], A[:, 1], A[:, 2] = qh[U], qh[V], (qh[RJ] - qh[RI]) / L
    return A


def attitude_angle(qh, height):
    """Attitude of the hub axis (Fig. 9): (unsigned angle, signed planar angle) [rad].

    unsigned = angle between z-bar = (r_j - r_i)/L and global Z, in [0, pi] (atan2 form, accurate near 0).
    planar = atan2(-zbar_X, zbar_Z): the angle measured counterclockwise from Z to z-bar in the X-Z plane
    viewed with X to the right and Z up (i.e. from -Y), the sign convention of Fig. 9 for the non-spinning
    case; meaningful when the motion is planar (zbar_Y ~ 0).

    Parameters
    ----------
    qh : array (12,)
        Hub coordinates [m, -].
    height : float
        Hub height L-bar [m].
    """
    return _attitude_kernel(hub_frame(qh, height)[:, 2])


def _attitude_kernel(zb):
    """attitude_angle from the hub axis z-bar (3,), without validation."""
    x, y, z = float(zb[0]), float(zb[1]), float(zb[2])
    return math.atan2(math.hypot(x, y), z), math.atan2(-x, z)


def torque_generalized_force(qh, torque, height):
    """Generalized force (12,) of a pure torque tau (global) acting on the hub [N m per coordinate unit].

    Choice: Q_g = (1/2) tau x g on each axis vector g of {u, v, w}, w = (r_j - r_i)/L, the w part mapped
    onto the coordinates as Q_rj = Q_w/L, Q_ri = -Q_w/L.  For a rigid virtual rotation dtheta
    (dg = dtheta x g) this gives sum_g (1/2)(tau x g).(dtheta x g) = (1/2)(3 tau.dtheta - tau.dtheta)
    = tau.dtheta, using sum_g g g^T = I for an orthonormal triad; a virtual translation
    (dr_i = dr_j, du = dv = 0) does no work, so there is no net force.

    Parameters
    ----------
    qh : array (12,)
        Hub coordinates [m, -].
    torque : array (3,)
        Torque vector tau in global components [N m].
    height : float
        Hub height L-bar [m].

    Returns
    -------
    ndarray (12,)
        Generalized force, to be added to the applied forces (f -= it in the residual convention
        M a + f + Phi_q^T lam = 0).
    """
    qh = _vec("qh", qh, 12)
    tau = _vec("torque", torque, 3)
    L = _check_positive("hub.height", height)
    w = (qh[RJ] - qh[RI]) / L
    Qw = 0.5 * _cross(tau, w)
    Q = np.zeros(12)
    Q[RI] = -Qw / L
    Q[RJ] = Qw / L
    Q[U] = 0.5 * _cross(tau, qh[U])
    Q[V] = 0.5 * _cross(tau, qh[V])
    return Q


def momentum(qh, qh_dot, mass, radius):
    """Linear momentum and angular momentum about the global origin of the hub.

    With the scalar structure M-bar = sum_ab m_ab E_ab (x) I3 (Eq. 29): p = int rho r' dV = (m/2)(r_i' + r_j'),
    H = int rho r x r' dV = sum_ab m_ab q_a x q_b' = (m/3)(r_i x r_i' + r_j x r_j') + (m/6)(r_i x r_j' + r_j x r_i')
    + (m R^2/4)(u x u' + v x v').

    Parameters
    ----------
    qh, qh_dot : array (12,)
        Hub coordinates [m, -] and their rates [m/s, 1/s].
    mass : float
        Hub mass [kg].
    radius : float
        Hub radius [m].

    Returns
    -------
    (ndarray (3,), ndarray (3,))
        Linear [kg m/s] and angular about the origin [kg m2/s].
    """
    qh = _vec("qh", qh, 12)
    w = _vec("qh_dot", qh_dot, 12)
    m = _check_positive("hub.mass", mass)
    R = _check_positive("hub.radius", radius)
    p = 0.5 * m * (w[RI] + w[RJ])
    H = (m / 3.0 * (_cross(qh[RI], w[RI]) + _cross(qh[RJ], w[RJ]))
         + m / 6.0 * (_cross(qh[RI], w[RJ]) + _cross(qh[RJ], w[RI]))
         + m * R * R / 4.0 * (_cross(qh[U], w[U]) + _cross(qh[V], w[V])))
    return p, H


def rigid_velocity(qh, omega_vec, v_centre=None):
    """Hub velocity qh_dot (12,) of the rigid motion with angular velocity omega and centre velocity v_c.

    The centre is the mid-point of the axis, c = (r_i + r_j)/2: r' = v_c + omega x (r - c) for r_i and r_j,
    g' = omega x g for u and v.  Satisfies the rigid-body velocity constraints exactly.

    Parameters
    ----------
    qh : array (12,)
        Hub coordinates [m, -].
    omega_vec : array (3,)
        Angular velocity, global components [rad/s].
    v_centre : array (3,), optional
        Velocity of the hub centre [m/s]; default 0.
    """
    qh = _vec("qh", qh, 12)
    om = _vec("omega", omega_vec, 3)
    vc = np.zeros(3) if v_centre is None else _vec("v_centre", v_centre, 3)
    c = 0.5 * (qh[RI] + qh[RJ])
    w = np.empty(12)
    w[RI] = vc + _cross(om, qh[RI] - c)
    w[RJ] = vc + _cross(om, qh[RJ] - c)
    w[U] = _cross(om, qh[U])
    w[V] = _cross(om, qh[V])
    return w


def prescribed_spin(t, omega, height):
    """Hub turning at the constant rate omega about its own axis (global Z) from the default placement.

    Spin-driven mode: the hub coordinates are not unknowns, and the joint becomes rheonomic.

    Parameters
    ----------
    t : float
        Time [s].
    omega : float
        Spin rate Omega about +Z [rad/s].
    height : float
        Hub height L-bar [m].

    Returns
    -------
    (qh, qh_dot, qh_ddot) : three ndarray (12,)
        [m, -], [m/s, 1/s], [m/s2, 1/s2].
    """
    if not (np.isscalar(omega) and np.isfinite(omega)):
        raise ValueError(f"hub.spin_rate must be finite, got {omega!r}")
    if not (np.isscalar(t) and np.isfinite(t)):
        raise ValueError(f"t must be finite, got {t!r}")
    qh = initial_hub_coordinates(height)
    c, s = np.cos(omega * t), np.sin(omega * t)
    qh[U] = [c, s, 0.0]
    qh[V] = [-s, c, 0.0]
    qd = np.zeros(12)
    qd[U] = omega * np.array([-s, c, 0.0])
    qd[V] = omega * np.array([-c, -s, 0.0])
    qdd = np.zeros(12)
    qdd[U] = -omega**2 * qh[U]
    qdd[V] = -omega**2 * qh[V]
    return qh, qd, qdd


__all__ = ["mass_matrix", "initial_hub_coordinates", "rigid_body_constraints", "rigid_body_velocity_terms",
           "joint_constraints", "joint_velocity_terms", "joint_rheonomic_rhs", "hub_frame", "attitude_angle",
           "torque_generalized_force", "momentum", "rigid_velocity", "prescribed_spin"]
