"""The consistent initial state of the boom (BoomStructure.initial_state), as a mixin of BoomStructure.

The straight boom along the hub's u axis from its root R_bar u, deflected to the requested tip deflection in the
hub's z direction by a static pre-solve (a tip force found by secant iteration), so that the start carries no
spurious axial strain.  The deflected shape is at rest in space (the convention of the section-3 reference
model): nodes that move through it with the mesh get the velocity x_dot_k d(q_k)/dx.  An initial spin rate turns
everything rigidly about the hub axis through the hub centre (THEORY_NOTES (d)); ``hub.spin_start = "steady"``
starts on the steadily spinning, centrifugally stiffened shape instead.
"""
from __future__ import annotations

import dataclasses

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from fmus.structural import ancf_beam, rigid_hub
from fmus.structural.structural_config import StructuralState

STATIC_TOL = 1e-12          # relative force residual of the static pre-solve
STATIC_MAX_ITER = 30
DEFLECTION_SECANT_ITER = 8  # secant iterations on the tip force for the initial tip deflection


class InitialStateMixin:
    """BoomStructure's initial state: the static pre-solve and the start velocities (module docstring)."""

    def _root_frame(self, qh):
        u, v = qh[6:9], qh[9:12]
        w = (qh[3:6] - qh[0:3]) / self.config.hub_height
        root = 0.5 * (qh[0:3] + qh[3:6]) + self.config.hub_radius * u
        return root, u, v, w

    def _joint_equilibrium(self, q, qh, l, load):
        """Newton on Q(q) + load(q) = -Phi_q^T lam with the real joint (Eq. 30) to the hub held at qh.

        ``load(q)`` returns (f, K_f): the extra generalised force on the beam coordinates [N] and its
        tangent (sparse or None).  Converged when the increment is at round-off; the residual test alone
        cannot be reached for the 1 cm elements of a short start (EA/l x eps x |q| ~ 1e-9 N > 1e-12 of the
        load), where it would run all STATIC_MAX_ITER iterations on round-off (measured: 5 iterations do).
        Returns the equilibrium q.
        """
        nb = q.size
        lam = np.zeros(self.n_joint)
        for _ in range(STATIC_MAX_ITER):
            Q_e, dQ_e = self.elements.elastic_forces(self.mesh.gather(q), l, jacobian=True)
            Phi, _, Jn, H = self.joint(qh, q[:12], lam=lam)
            f, K_f = load(q)
            r = self.mesh.scatter_vector(Q_e) + f
            r[:12] += Jn.T @ lam
            K = self.mesh.assemble_matrix(dQ_e)
            if K_f is not None:
                K = K + K_f
            A = _saddle_matrix(K, H[12:, 12:], Jn, nb)
            dx = spla.spsolve(A, -np.concatenate([r, Phi]))
            q = q + dx[:nb]
            lam = lam + dx[nb:]
            scale = max(np.abs(f).max(), 1e-300)
            dq = np.linalg.norm(dx[:nb])
            qn = 1.0 + np.linalg.norm(q)
            if dq <= 1e-14 * qn or (np.linalg.norm(r) <= STATIC_TOL * scale and dq < 1e-12 * qn):
                break
        return q

    def _static_deflection(self, qb_straight, qh, L, P_dir):
        """Static shape under a tip force along P_dir giving the requested tip deflection.

        Equilibrium Q(q) - F = -Phi_q^T lam with the real joint (Eq. 30) to the hub held at its start
        placement, so the root gradients r_y1, r_z1 stretch and shear as they will in the dynamics; the
        tip force is found by secant iteration on the tip deflection.
        """
        c = self.config
        target = c.initial_tip_deflection
        if target == 0.0:
            return qb_straight
        n = c.elements
        l = L / n
        nb = qb_straight.size
        tip = slice(12 * n, 12 * n + 3)

        def solve(P, q):
            f_ext = np.zeros(nb)
            f_ext[tip] = -P * P_dir
            q = self._joint_equilibrium(q, qh, l, lambda _: (f_ext, None))
            return q, float(P_dir @ (q[tip] - q[0:3]))

        EI = c.youngs_modulus * (self.section.I_yy if abs(P_dir[2]) >= abs(P_dir[1]) else self.section.I_zz)
        P0 = 3.0 * EI * target / L**3
        q1, d1 = solve(P0, qb_straight)
        P1 = P0 * target / d1
        q2, d2 = solve(P1, q1)
        for _ in range(DEFLECTION_SECANT_ITER):
            if abs(d2 - target) <= 1e-12 * abs(target):
                break
            P0, d1, P1 = P1, d2, P1 + (target - d2) * (P1 - P0) / (d2 - d1)
            q2, d2 = solve(P1, q2)
        return q2

    def _mass_centre(self, qb, qh, L):
        """Centre of mass [m] of hub (its axis midpoint), boom (exact mass quadrature) and tip mass."""
        c = self.config
        n = c.elements
        zero = np.zeros_like(qb)
        pos, _, mass = self.elements.material_points(self.mesh.gather(qb), self.mesh.gather(zero), L / n, 0.0)
        first = (mass[:, None] * pos).sum(axis=0) + c.tip_mass * qb[12 * n:12 * n + 3] \
            + c.hub_mass * 0.5 * (qh[0:3] + qh[3:6])
        return first / (mass.sum() + c.tip_mass + c.hub_mass)

    def _steady_spin_shape(self, qb, qh, L, omega, centre):
        """The boom's relative equilibrium when the craft spins steadily at omega [rad/s] about ``centre``.

        Every material point then moves on a circle, a = omega x (omega x (r - centre)), and since the ANCF
        shape functions reproduce translations, the generalised acceleration is that map applied to every
        coordinate triple (positions about ``centre``, gradients about the origin): a_c = W2 (q - q_c) with
        W2 = [omega x]^2.  The equilibrium Q(q) + M_b a_c(q) = -Phi_q^T lam (M_b: beam and tip mass; hub held
        at its start placement, as in ``_static_deflection``) is the centrifugally stretched boom, so the run
        starts on the steady spin instead of releasing it (solver.spin_start = "steady").
        """
        c = self.config
        n = c.elements
        l = L / n
        M8 = self.elements.inertia_matrices(l, 0.0, 0.0, scalar=True)[0]
        tip = np.arange(12 * n, 12 * n + 3)
        Mb = (self.mesh.assemble_matrix(ancf_beam.expand_scalar(M8))
              + sp.csr_matrix((np.full(3, c.tip_mass), (tip, tip)), shape=(qb.size, qb.size))).tocsr()
        W = np.array([[0.0, -omega[2], omega[1]], [omega[2], 0.0, -omega[0]], [-omega[1], omega[0], 0.0]])
        W2 = W @ W
        shift = np.zeros((n + 1, 4, 3))
        shift[:, 0] = centre                             # positions about the centre, gradients about 0
        shift = shift.ravel()
        K_W = sp.kron(sp.identity(4 * (n + 1)), sp.csr_matrix(W2))          # d a_c / dq
        K_f = (Mb @ K_W).tocsr()

        def load(q):
            return Mb @ ((q - shift).reshape(-1, 3) @ W2.T).ravel(), K_f

        return self._joint_equilibrium(qb, qh, l, load)

    def _frozen_shape_velocity(self, qb, L, L_d):
        """Nodal rates for a deflected shape at rest in space while the mesh moves (x_dot_k = (k-1) l_dot).

        The rate of node k is x_dot_k times the spatial x-derivative of its coordinates; the derivative of the
        interpolated field is taken by central differences across the node (mean of both sides).
        """
        n = self.config.elements
        l, l_d = L / n, L_d / n
        qd = np.zeros_like(qb)
        if l_d == 0.0:
            return qd
        dx = 1e-6 * l
        for k in range(1, n + 1):
            xk = k * l
            plus = _interpolate_field(qb, l, n, min(xk + dx, n * l))
            minus = _interpolate_field(qb, l, n, xk - dx)
            span = min(xk + dx, n * l) - (xk - dx)
            qd[12 * k:12 * k + 12] = k * l_d * (plus - minus) / span
        return qd

    def initial_state(self) -> StructuralState:
        """Consistent initial state at t = 0 (positions, velocities, accelerations, multipliers)."""
        c = self.config
        n = c.elements
        L, L_d, _ = self.length(0.0)
        qh = self.qh0.copy()
        root, u, v, w = self._root_frame(qh)
        qb = self.mesh.reference_configuration(L, root=root, axis=u, y_axis=v)
        qb = self._static_deflection(qb, qh, L, w)
        qd_b = self._frozen_shape_velocity(qb, L, L_d)
        q = np.zeros(self.n_coords)
        qd = np.zeros(self.n_coords)
        q[self.beam_slice] = qb
        qd[self.beam_slice] = qd_b
        if self.hub_free:
            q[:12] = qh
        spinning = c.spin_rate != 0.0 and c.hub != "clamped"
        steady = spinning and c.spin_start == "steady"
        omega = c.spin_rate * w
        if spinning:
            centre = 0.5 * (qh[0:3] + qh[3:6])
            if steady:
                # a free craft turns about its centre of mass (the hub centre for a driven hub)
                spin_centre = self._mass_centre(qb, qh, L) if self.hub_free else centre
                qb = self._steady_spin_shape(qb, qh, L, omega, spin_centre)
                q[self.beam_slice] = qb
            if self.hub_free:
                qd[:12] = rigid_hub.rigid_velocity(qh, omega, np.zeros(3))
            nodes = qb.reshape(n + 1, 4, 3)
            spin = np.empty_like(nodes)
            spin[:, 0] = np.cross(omega, nodes[:, 0] - centre)
            spin[:, 1:] = np.cross(omega, nodes[:, 1:])
            qd[self.beam_slice] += spin.ravel()
        self.problem.inputs = self._neutral_inputs()
        alpha = self.integrator.initialize(self.problem, 0.0, q, qd)
        if steady:
            # on the steady spin every coordinate triple's acceleration turns with the craft: da/dt = omega x a
            tri = self.problem.rotating_triples
            tri = tri[tri.max(axis=1) < self.n_coords]
            jerk = np.zeros(self.n_coords)
            jerk[tri] = np.cross(omega, alpha.a[tri])
            alpha = dataclasses.replace(alpha, jerk=jerk)
        return StructuralState(alpha=alpha)

    # ---- time stepping


def _saddle_matrix(K, H11, Jn, nb):
    """[[K + H11 on the first node's 12 x 12 block, J^T], [J, 0]] (J: Jn on the first 12 columns) as CSC.

    Built from its triplets in one conversion: the canonical CSC matrix that K.tolil(), the block assignment and
    sp.bmat gave (same entries, the zeros of the new block and of Jn not stored; the same spsolve result, bit
    for bit), at a tenth of their cost (bmat and tolil were half of the static pre-solve's time).
    """
    K = K.tocoo()
    corner = (K.row < 12) & (K.col < 12)
    block = H11.copy()
    np.add.at(block, (K.row[corner], K.col[corner]), K.data[corner])
    br, bc = np.nonzero(block)
    jr, jc = np.nonzero(Jn)
    keep = ~corner
    rows = np.concatenate([K.row[keep], br, nb + jr, jc])
    cols = np.concatenate([K.col[keep], bc, jc, nb + jr])
    data = np.concatenate([K.data[keep], block[br, bc], Jn[jr, jc], Jn[jr, jc]])
    m = Jn.shape[0]
    return sp.csc_matrix((data, (rows, cols)), shape=(nb + m, nb + m))


def _hermite(xi, l):
    """Cubic Hermite functions N1, N2, N5, N6 of Eq. (6) and their xi-derivatives."""
    N = np.array([1 - 3 * xi**2 + 2 * xi**3, l * (xi - 2 * xi**2 + xi**3), 3 * xi**2 - 2 * xi**3, l * (-xi**2 + xi**3)])
    dN = np.array([-6 * xi + 6 * xi**2, l * (1 - 4 * xi + 3 * xi**2), 6 * xi - 6 * xi**2, l * (-2 * xi + 3 * xi**2)])
    return N, dN


def _interpolate_field(qb, l, n, x):
    """Nodal-type coordinates [r, r_x, r_y, r_z] of the ANCF field at axial position x (0 <= x <= n l)."""
    j = min(int(x // l), n - 1)
    xi = (x - j * l) / l
    a = qb[12 * j:12 * j + 12].reshape(4, 3)
    b = qb[12 * j + 12:12 * j + 24].reshape(4, 3)
    N, dN = _hermite(xi, l)
    r = N[0] * a[0] + N[1] * a[1] + N[2] * b[0] + N[3] * b[1]
    r_x = (dN[0] * a[0] + dN[1] * a[1] + dN[2] * b[0] + dN[3] * b[1]) / l
    r_y = (1 - xi) * a[2] + xi * b[2]
    r_z = (1 - xi) * a[3] + xi * b[3]
    return np.concatenate([r, r_x, r_y, r_z])
