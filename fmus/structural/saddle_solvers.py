"""Saddle-point LU solvers of the generalized-alpha Newton iteration: [[S, Phi_q^T], [Phi_q, 0]] x = b.

Each factorisation equilibrates the matrix symmetrically (Jacobi on S, row maxima on Phi_q: the boom mixes a
500 kg hub with 1e-11 kg m^2 gradient inertias) and checks the normwise backward error of its solves
(``_SolveCheck``).  Two LUs with partial pivoting: banded (``_BandedFactorization``, LAPACK dgbtrf, cost linear
in n + m) when the problem gives its matrix as values on a ``SaddleLayout``, else sparse (``_Factorization``,
SuperLU).  The banded one runs as two compiled calls (factor, solve: ``saddle_lu_nb.py``, loaded by
``jit_cache``) when numba is importable; the numpy/scipy code here is the reference and the fallback.
"""
from __future__ import annotations

import time

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.linalg.lapack import dgbtrf as _dgbtrf, dgbtrs as _dgbtrs

from fmus.structural import jit_cache

LINEAR_BACKWARD_ERROR_TOL = 1e-11   # normwise backward error of one LU solve; one refinement step, then fail
DIAG_FLOOR = 1e-300                 # floor of |diagonal| in the equilibration (a coordinate with no mass/stiffness)
KERNEL_MODULE = "saddle_lu_nb"      # the compiled kernels (fmus/structural/saddle_lu_nb.py)


def kernels(announce=None):
    """The compiled kernel module, or None (numba missing, BOOMSIM_NUMBA=0, or the kernels failed to load)."""
    return jit_cache.load(KERNEL_MODULE, announce, jit_cache.STRUCTURAL_COMPILE_SECONDS,
                          label=jit_cache.STRUCTURAL_LABEL, group=jit_cache.STRUCTURAL_GROUP).module


class NewtonFailure(RuntimeError):
    """Newton did not converge in a step; carries ``t`` [s], ``h`` [s], ``reason`` and the ``info`` of the try."""

    def __init__(self, message, *, t=None, h=None, reason="", info=None):
        super().__init__(message)
        self.t = t
        self.h = h
        self.reason = reason
        self.info = info



def _amax(x):
    """max |x| (0 for an empty array); cheaper than np.max(np.abs(x), initial=0) on small arrays."""
    return float(np.abs(x).max()) if x.size else 0.0


def _rmatvec(A, y, n):
    """A^T y for a sparse (m, n) matrix A; a bincount on CSR data avoids building the transpose."""
    if A.shape[0] == 0:
        return np.zeros(n)
    if A.format == "csr":
        rows = np.repeat(y, np.diff(A.indptr))
        return np.bincount(A.indices, weights=A.data * rows, minlength=n)
    return A.T @ y


def _as_sparse(A, shape):
    """Return A as a scipy sparse matrix of the given shape (dense input accepted)."""
    if A is None:
        return sp.csr_matrix(shape)
    if sp.issparse(A):
        if A.shape != shape:
            raise ValueError(f"matrix has shape {A.shape}, expected {shape}")
        return A
    A = np.asarray(A, dtype=float)
    if A.shape != shape:
        raise ValueError(f"matrix has shape {A.shape}, expected {shape}")
    return sp.csr_matrix(A)


class SaddleLayout:
    """Fixed entry positions of a problem's iteration matrix [[S, Phi_q^T], [Phi_q, 0]] (banded fast path).

    A problem that offers ``saddle_values`` returns the matrix as values at these positions.  ``order``
    lists the unknowns (coordinates 0..n-1, multipliers n..n+m-1) in an order that makes the matrix banded
    (for a chain-like structure: each constraint block next to the coordinates it couples); None: reverse
    Cuthill-McKee on the pattern.  The LU is then LAPACK's banded one (dgbtrf, partial pivoting), whose
    cost is linear in n + m for a fixed bandwidth (measured against SuperLU: fmus/structural/README.md).

    Parameters
    ----------
    rows, cols : array of int (nnz,)
        Unique (row, column) of every stored entry, in the numbering of the unknowns [q, lam].
    n, m : int
        Numbers of coordinates and constraints.
    order : array of int (n + m,), optional
        New position -> unknown.
    """

    def __init__(self, rows, cols, n, m, order=None):
        rows = np.asarray(rows, dtype=np.int64)
        cols = np.asarray(cols, dtype=np.int64)
        N = n + m
        if order is None:
            from scipy.sparse.csgraph import reverse_cuthill_mckee
            P = sp.csr_matrix((np.ones(rows.size), (rows, cols)), shape=(N, N))
            order = reverse_cuthill_mckee((P + P.T).tocsr(), symmetric_mode=True)
        order = np.asarray(order, dtype=np.int64)
        if sorted(order.tolist()) != list(range(N)):
            raise ValueError("order must be a permutation of the n + m unknowns")
        inv = np.empty(N, dtype=np.int64)
        inv[order] = np.arange(N)
        pr, pc = inv[rows], inv[cols]                 # positions in the banded order
        self.n, self.m = int(n), int(m)
        self.rows, self.cols = rows, cols
        self.order = order
        self.kl = int(max(0, (pr - pc).max(initial=0)))
        self.ku = int(max(0, (pc - pr).max(initial=0)))
        kl, ku = self.kl, self.ku
        self.ld_lu = 2 * kl + ku + 1                  # LAPACK band storage with room for the pivoting fill
        # Fortran-order flat positions: band[kl + ku + i - j, j] = A[i, j]
        self.pos_lu = (kl + ku + pr - pc) + pc * self.ld_lu
        self.prow = pr
        # CSR of the banded-order matrix for the backward-error check (a sparse matvec: BLAS dgbmv is
        # multi-threaded from N ~ 500 on, and on a loaded 2-core machine its thread start costs ~7 ms)
        self.csr_index = np.argsort(pr * N + pc, kind="stable")
        self.csr_indices = pc[self.csr_index].astype(np.int32)
        self.csr_indptr = np.searchsorted(pr[self.csr_index], np.arange(N + 1)).astype(np.int32)
        g = (rows >= n) & (cols < n)                  # the Phi_q block, for the equilibration
        self.g_index = np.flatnonzero(g)
        self.g_index = self.g_index[np.argsort(rows[self.g_index], kind="stable")]    # grouped by row
        self.g_rows = rows[self.g_index] - n
        self.g_cols = cols[self.g_index]
        # row groups for one maximum.reduceat instead of the (10x slower) unbuffered maximum.at
        starts = np.flatnonzero(np.r_[True, self.g_rows[1:] != self.g_rows[:-1]]) if self.g_rows.size else \
            np.zeros(0, dtype=np.int64)
        self.g_groups = (starts, self.g_rows[starts])
        self._packed = None

    def packed(self, kernels):
        """The layout's index arrays packed into one int64 array for the compiled kernels (made once)."""
        if self._packed is None:
            self._packed = kernels.pack_layout(self.n, self.m, self.kl, self.ku, self.rows, self.cols, self.pos_lu,
                                               self.prow, self.csr_index, self.csr_indices, self.csr_indptr,
                                               self.order, self.g_index, self.g_rows, self.g_cols)
        return self._packed


class _BandedFactorization:
    """Equilibrated banded LU (LAPACK dgbtrf) of [[S, G^T], [G, 0]] given as values on a SaddleLayout.

    Same equilibration, backward-error check and refinement as _Factorization; the unknowns are permuted
    into the layout's banded order inside (norms are permutation invariant, so the check is unchanged).
    With ``kernels`` (the compiled module) the factorisation and each solve are one compiled call each,
    the same algorithm (dgbtf2/dgbtrs) on the same band storage; ``floor`` = (coef, factor) then also
    gives ``floor_unit = coef |diag_S factor| + DIAG_FLOOR`` (GeneralizedAlpha._build's residual floor).
    """

    def __init__(self, layout, values, diag_S, equilibrate=True, kernels=None, floor=None):
        n, m = layout.n, layout.m
        N = n + m
        self.diag_S = diag_S
        self.n, self.m = n, m
        self.layout = layout
        self.kernels = kernels
        kl, ku = layout.kl, layout.ku
        self._check = _SolveCheck()
        if kernels is not None:
            coef, factor = floor if floor is not None else (0.0, 0.0)
            self.packed = layout.packed(kernels)
            (self.lu, self.piv, self.d, self.fl, floor_unit,
             info) = kernels.factor(np.ascontiguousarray(values, dtype=float), np.ascontiguousarray(diag_S, dtype=float),
                                    self.packed, bool(equilibrate), float(coef), float(factor),
                                    LINEAR_BACKWARD_ERROR_TOL)
            if floor is not None:
                self.floor_unit = floor_unit
        else:
            data = np.asarray(values, dtype=float)
            if equilibrate:
                d = _equilibration(diag_S, m, layout.g_rows, layout.g_cols, data[layout.g_index], layout.g_groups)
                data = data * d[layout.rows] * d[layout.cols]
            else:
                d = np.ones(N)
            self.d = d
            ab = np.zeros(layout.ld_lu * N)
            ab[layout.pos_lu] = data
            self.A = sp.csr_matrix((data[layout.csr_index], layout.csr_indices, layout.csr_indptr), shape=(N, N))
            # row sums in CSR order, as the compiled scale_into adds them (bit for bit the same normA)
            self.normA = float(np.bincount(layout.prow[layout.csr_index], weights=np.abs(data[layout.csr_index]),
                                           minlength=N).max()) if N else 0.0
            self.dp = d[layout.order]                     # scaling in the banded order
            self.lu, self.piv, info = _dgbtrf(ab.reshape((layout.ld_lu, N), order="F"), kl, ku, overwrite_ab=1)
        if info > 0:
            raise NewtonFailure(f"iteration matrix is singular: zero pivot U[{info - 1}, {info - 1}]",
                                reason="singular matrix")

    def solve(self, b, counters=None):
        """Solve A x = b; the normwise backward error checked as ``_SolveCheck`` says, refined once if too large."""
        if self.kernels is not None:
            return self.solve_turned(np.ascontiguousarray(b, dtype=float), counters)[0]
        t_a = time.perf_counter()
        lay = self.layout
        N = lay.n + lay.m
        kl, ku = lay.kl, lay.ku
        be = b[lay.order] * self.dp
        y = self._check(lambda r: _dgbtrs(self.lu, kl, ku, r, self.piv)[0], self.A, self.normA, be)
        x = np.empty(N)
        x[lay.order] = self.dp * y
        if counters is not None:
            counters["time_solve"] += time.perf_counter() - t_a
        return x

    def solve_turned(self, b, counters=None, tri=None, rot=None, scale=None, out=None):
        """Compiled only: (x, dnorm) with x = Q A^-1 Q^T b (Q: ``rot`` (k, 3, 3), rot[k] on the 3-vector tri[k];
        None: x = A^-1 b)
        and dnorm = max_i<n |x_i scale_i| (scale None: unweighted), checked as ``solve``; x written to ``out``
        if given."""
        t_a = time.perf_counter()
        kn = self.kernels
        chk = self._check
        flags = kn.CHECK if (chk.pending or chk.always) else 0
        if rot is not None:
            flags |= kn.TURN
        else:
            tri, rot = _NO_TRIPLES, _NO_ROTATIONS
        if scale is not None:
            flags |= kn.WEIGHTED
        else:
            scale = _NO_SCALE
        x = np.empty(self.n + self.m) if out is None else out
        status, err, dnorm = kn.solve(self.lu, self.piv, self.packed, self.fl, b, x, tri, rot, scale, flags)
        if counters is not None:
            counters["time_solve"] += time.perf_counter() - t_a
        if status == 2:
            raise NewtonFailure(f"linear solve inaccurate: backward error {err:.3g} after refinement",
                                reason="ill-conditioned iteration matrix")
        if chk.pending:
            chk.pending = False
            chk.always = status == 1
        return x, dnorm


_NO_TRIPLES = np.zeros((0, 3), dtype=np.int64)
_NO_ROTATIONS = np.zeros((0, 3, 3))      # no triple turned (the kernel's rot argument, typed (k, 3, 3))
_NO_SCALE = np.zeros(0)


def _equilibration(diag_S, m, g_rows, g_cols, g_vals, groups=None):
    """Symmetric scaling d (n + m,) of [[S, G^T], [G, 0]]: 1/sqrt|S_ii| on the coordinates (floored), then
    1 / (row max of |G| d) on the constraints; G given by its entries (g_rows, g_cols, g_vals).

    ``groups`` (starts, rows), optional: the entries are sorted by row, and each row's run starts at ``starts``
    (SaddleLayout.g_groups); the row maxima are then one reduceat."""
    n = len(diag_S)
    adiag = np.abs(diag_S)
    floor = max(DIAG_FLOOR, np.finfo(float).eps * (adiag.max() if n else 1.0) * 1e-3)
    d = np.empty(n + m)
    d[:n] = 1.0 / np.sqrt(np.maximum(adiag, floor))
    gmax = np.zeros(m)
    if m and groups is not None:
        if groups[0].size:
            gmax[groups[1]] = np.maximum.reduceat(np.abs(g_vals) * d[:n][g_cols], groups[0])
    elif m:
        np.maximum.at(gmax, g_rows, np.abs(g_vals) * d[:n][g_cols])
    d[n:] = 1.0 / np.where(gmax > 0.0, gmax, 1.0)
    return d


def _refined_solve(lu_solve, A, normA, b):
    """y = A^-1 b from the factor's ``lu_solve``; check the normwise backward error, refine once if too large.

    Returns (y, refined).  Raises NewtonFailure when the error is still above LINEAR_BACKWARD_ERROR_TOL after
    one refinement."""
    y = lu_solve(b)
    for attempt in range(2):
        res = b - A @ y
        scale = normA * _amax(y) + _amax(b)
        err = _amax(res) / scale if scale > 0.0 else 0.0
        if err <= LINEAR_BACKWARD_ERROR_TOL:
            break
        if attempt == 1 or not np.isfinite(err):
            raise NewtonFailure(f"linear solve inaccurate: backward error {err:.3g} after refinement",
                                reason="ill-conditioned iteration matrix")
        y = y + lu_solve(res)
    return y, attempt > 0


class _SolveCheck:
    """When a factorisation's solves are checked: the first always; later ones only if it needed refinement.

    LU with partial pivoting gives the computed y of A y = b with |b - A y| <= c eps |L| |U| |y|, a bound
    that depends on the factors (their growth), not on b; so the normwise backward error of the first solve
    measures the factorisation, and one that passed without refinement is not re-checked on every later
    right-hand side (which cost a sparse product and three norms per Newton iteration).  A factorisation that
    needed refinement keeps being checked and refined."""

    def __init__(self):
        self.pending = True         # no solve yet
        self.always = False         # the first solve needed refinement

    def __call__(self, lu_solve, A, normA, b):
        if not (self.pending or self.always):
            return lu_solve(b)
        y, refined = _refined_solve(lu_solve, A, normA, b)
        if self.pending:
            self.pending = False
            self.always = refined
        return y


class _Factorization:
    """Equilibrated sparse LU (SuperLU) of a saddle-point matrix [[S, G^T], [G, 0]] with its scaling D (A_eq = D A D)."""

    def __init__(self, S, G, equilibrate=True):
        self._check = _SolveCheck()
        n = S.shape[0]
        m = G.shape[0]
        Sc = S.tocoo()
        Gc = G.tocoo()
        rows = np.concatenate([Sc.row, Gc.row + n, Gc.col])
        cols = np.concatenate([Sc.col, Gc.col, Gc.row + n])
        data = np.concatenate([Sc.data, Gc.data, Gc.data]).astype(float)
        diag = np.zeros(n)
        on = Sc.row == Sc.col
        np.add.at(diag, Sc.row[on], Sc.data[on])
        self.diag_S = diag                           # diagonal of S (unequilibrated), for the residual test
        if equilibrate:
            d = _equilibration(diag, m, Gc.row, Gc.col, Gc.data)
            data = data * d[rows] * d[cols]
        else:
            d = np.ones(n + m)
        self.d = d
        self.n, self.m = n, m
        A = sp.csc_matrix((data, (rows, cols)), shape=(n + m, n + m))
        self.A = A
        self.normA = float(abs(A).sum(axis=1).max()) if n + m else 0.0
        try:
            self.lu = spla.splu(A)
        except RuntimeError as exc:                  # "Factor is exactly singular"
            raise NewtonFailure(f"iteration matrix is singular: {exc}", reason="singular matrix") from exc

    def solve(self, b, counters=None):
        """Solve A x = b; the normwise backward error checked as ``_SolveCheck`` says, refined once if too large."""
        t_a = time.perf_counter()
        be = self.d * b
        y = self._check(self.lu.solve, self.A, self.normA, be)
        if counters is not None:
            counters["time_solve"] += time.perf_counter() - t_a
        return self.d * y

