"""Connectivity and global assembly of one ANCF boom, and a small static Newton solver.

Global beam vector: n+1 nodes x 12 coordinates, node-major, node k (0-based) at [12k : 12k+12] holding
[r, r_x, r_y, r_z] (Eq. 4).  Element j couples nodes j and j+1, i.e. the contiguous slice
[12j : 12j+24] (Eq. 31 assembly).  The sparse pattern is computed once, so assembling a matrix is a
single weighted ``bincount`` into a fixed CSC data array.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

NEWTON_TOL = 1e-10          # ||dq|| / (1 + ||q||): Newton converges quadratically, so R is then ~0
NEWTON_MAX_ITER = 15        # per load step; a failing step is halved instead
NEWTON_DIVERGED = 1e2       # ||dq|| > this * (1 + ||q||): give the step up at once
MAX_LOAD_CUTS = 12          # halvings of the load increment before giving up


class BeamMesh:
    """Node-major coordinate layout of one boom and assembly of its element arrays.

    Parameters
    ----------
    elements : AncfBeamElements
        The element set (its ``n`` fixes the mesh).

    Attributes
    ----------
    n_coords : int
        12 (n + 1).
    element_dofs : ndarray (n, 24)
        Global indices of each element's coordinates.
    """

    def __init__(self, elements):
        self.elements = elements
        n = elements.n
        self.n_elements = n
        self.n_nodes = n + 1
        self.n_coords = 12 * (n + 1)
        self.element_dofs = 12 * np.arange(n)[:, None] + np.arange(24)[None, :]
        rows = np.broadcast_to(self.element_dofs[:, :, None], (n, 24, 24)).ravel()
        cols = np.broadcast_to(self.element_dofs[:, None, :], (n, 24, 24)).ravel()
        N = self.n_coords
        key = cols.astype(np.int64) * N + rows                     # CSC order: by column, then row
        uniq, self._slot = np.unique(key, return_inverse=True)
        self._indices = (uniq % N).astype(np.int32)
        self._indptr = np.searchsorted(uniq // N, np.arange(N + 1)).astype(np.int32)
        self._nnz = len(uniq)

    def gather(self, q_global):
        """Element coordinates (n, 24) from the global beam vector (12(n+1),)."""
        q = np.asarray(q_global, dtype=float)
        if q.shape != (self.n_coords,):
            raise ValueError(f"q_global must have shape ({self.n_coords},), got {q.shape}")
        return q[self.element_dofs]

    def scatter_vector(self, v_e):
        """Sum element vectors (n, 24) into a global vector (12(n+1),)."""
        v_e = np.asarray(v_e, dtype=float).reshape(self.n_elements, 2, 12)
        out = np.zeros((self.n_nodes, 12))
        out[:-1] += v_e[:, 0]
        out[1:] += v_e[:, 1]
        return out.reshape(-1)

    def assemble_matrix(self, m_e):
        """Sum element matrices (n, 24, 24) into a sparse CSC matrix (12(n+1), 12(n+1))."""
        data = np.bincount(self._slot, weights=np.asarray(m_e, dtype=float).ravel(), minlength=self._nnz)
        return sp.csc_matrix((data, self._indices, self._indptr), shape=(self.n_coords, self.n_coords))

    def assemble_dense(self, m_e):
        """Sum element matrices (n, 24, 24) into a dense array (for small static/eigen problems)."""
        m_e = np.asarray(m_e, dtype=float)
        out = np.zeros((self.n_coords, self.n_coords))
        for j in range(self.n_elements):
            out[12 * j:12 * j + 24, 12 * j:12 * j + 24] += m_e[j]
        return out

    def reference_configuration(self, L, root=(0.0, 0.0, 0.0), axis=(1.0, 0.0, 0.0), y_axis=(0.0, 1.0, 0.0)):
        """Straight, unstrained boom: r_k = root + k l axis, r_x = axis, r_y = y_axis, r_z = axis x y_axis.

        Parameters
        ----------
        L : float
            Boom length [m] (``boom.length``).
        root : array_like (3,)
            Position of node 0 [m].
        axis, y_axis : array_like (3,)
            Boom axis and section y direction; normalised, and must be orthogonal.

        Returns
        -------
        q : ndarray (12(n+1),)
        """
        L = float(L)
        if not (L > 0.0 and np.isfinite(L)):
            raise ValueError(f"boom.length must be > 0 m, got {L!r}")
        ex, ey = np.asarray(axis, float), np.asarray(y_axis, float)
        for name, v in (("axis", ex), ("y_axis", ey)):
            if v.shape != (3,) or not np.linalg.norm(v) > 0.0:
                raise ValueError(f"{name} must be a non-zero 3-vector, got {v!r}")
        ex, ey = ex / np.linalg.norm(ex), ey / np.linalg.norm(ey)
        if abs(ex @ ey) > 1e-12:
            raise ValueError(f"y_axis must be orthogonal to axis, got axis={axis!r}, y_axis={y_axis!r}")
        ez = np.cross(ex, ey)
        l = L / self.n_elements
        q = np.empty((self.n_nodes, 12))
        q[:, 0:3] = np.asarray(root, float)[None, :] + (l * np.arange(self.n_nodes))[:, None] * ex
        q[:, 3:6], q[:, 6:9], q[:, 9:12] = ex, ey, ez
        return q.reshape(-1)

    def tangent_and_residual(self, q, l, f_ext=None, T=None):
        """Static residual R = Q0 + Q^nu - Q_T - f_ext and its sparse tangent dR/dq."""
        q_e = self.gather(q)
        Q, K = self.elements.elastic_forces(q_e, l)
        if T is not None:
            QT, KT = self.elements.thermal_forces(q_e, l, *T)
            Q, K = Q - QT, K - KT
        R = self.scatter_vector(Q)
        if f_ext is not None:
            R = R - f_ext
        return R, self.assemble_matrix(K)


def solve_static(mesh, L, q0, fixed_dofs, f_ext=None, T=None, load_steps=1, tol=NEWTON_TOL,
                 max_iter=NEWTON_MAX_ITER):
    """Static equilibrium Q0 + Q^nu - Q_T(lambda T) = lambda f_ext by Newton with load stepping.

    Parameters
    ----------
    mesh : BeamMesh
    L : float
        Boom length [m].
    q0 : ndarray (12(n+1),)
        Start configuration; the ``fixed_dofs`` keep their values from it.
    fixed_dofs : array_like of int
        Prescribed coordinates (e.g. ``range(12)`` for a clamped root).
    f_ext : ndarray (12(n+1),) or None
        Dead load [N], scaled by lambda = 1/load_steps, 2/load_steps, ... 1.
    T : tuple (T0, T1, T2) of (n+1,) arrays or None
        Nodal temperatures [K]; T0 - T_ref, T1 and T2 are scaled by lambda too.
    load_steps : int
        Number of equal load increments to start with; an increment whose Newton iteration fails
        (diverges or exceeds ``max_iter``) is halved and retried, at most MAX_LOAD_CUTS times in all.

    Returns
    -------
    q : ndarray (12(n+1),)
        Equilibrium configuration.

    Raises
    ------
    RuntimeError
        If the load increment had to be halved more than MAX_LOAD_CUTS times.
    """
    if int(load_steps) != load_steps or load_steps < 1:
        raise ValueError(f"load_steps must be an integer >= 1, got {load_steps!r}")
    l = float(L) / mesh.n_elements
    q = np.array(q0, dtype=float)
    free = np.setdiff1d(np.arange(mesh.n_coords), np.asarray(fixed_dofs, dtype=int))
    T_ref = mesh.elements.material.reference_temperature
    f_full = None if f_ext is None else np.asarray(f_ext, dtype=float)
    T_full = None if T is None else tuple(np.asarray(t, dtype=float) for t in T)

    def newton(q_start, lam):
        """Equilibrium at load factor lam from q_start, or None if Newton fails."""
        f = None if f_full is None else lam * f_full
        Ts = None
        if T_full is not None:
            Ts = (T_ref + lam * (T_full[0] - T_ref), lam * T_full[1], lam * T_full[2])
        q = q_start.copy()
        for _ in range(max_iter):
            R, K = mesh.tangent_and_residual(q, l, f, Ts)
            dq = spla.spsolve(K[free][:, free], -R[free])
            if not np.all(np.isfinite(dq)) or np.linalg.norm(dq) > NEWTON_DIVERGED * (1.0 + np.linalg.norm(q)):
                return None
            q[free] += dq
            if np.linalg.norm(dq) <= tol * (1.0 + np.linalg.norm(q)):
                return q
        return None

    lam, dlam, cuts = 0.0, 1.0 / load_steps, 0
    while lam < 1.0 - 1e-14:
        step = min(dlam, 1.0 - lam)
        q_new = newton(q, lam + step)
        if q_new is None:
            cuts += 1
            if cuts > MAX_LOAD_CUTS:
                raise RuntimeError(f"solve_static: Newton failed at load factor {lam + step:.4g} "
                                   f"after {MAX_LOAD_CUTS} step halvings")
            dlam = 0.5 * step
            continue
        q, lam = q_new, lam + step
    return q
