"""Compiled (numba) kernels of the generalized-alpha step: the equilibrated banded LU of the saddle-point
iteration matrix and the per-iteration vector arithmetic of the Newton loop.

Loaded only through ``jit_cache.load("saddle_lu_nb")`` (a content-hashed copy in the user cache, so that
numba's on-disk cache survives an FMU's unpacking); the numpy/scipy code in ``saddle_solvers.py`` and
``generalized_alpha.py`` is the reference and the fallback.  Self-contained: numpy, numba and math only.

The LU is LAPACK's unblocked banded one, dgbtf2 / dgbtrs (partial pivoting, row interchanges applied as the
elimination goes; scipy's dgbtrf takes that unblocked route for half-bandwidths below its block size 32,
the boom's are 23-26), written on the same band storage: ``lu`` is (N, 2 kl + ku + 1) in C order, i.e.
LAPACK's Fortran (ldab, N) array, A[i, j] at lu[j, kl + ku + i - j].  Around it, in the same call, what
``_BandedFactorization`` does in numpy: the symmetric equilibration (Jacobi on S, row maxima on Phi_q), the
scatter of the values into the band, and the normwise backward-error check with one refinement step
(``_SolveCheck``).
"""
import math

import numpy as np
from numba import njit, uint64

DIAG_FLOOR = 1e-300                     # as saddle_solvers.DIAG_FLOOR
EPS = 2.220446049250313e-16             # np.finfo(float).eps


@njit(cache=True)
def _amax(x):
    """max |x_i| (0 for an empty array); a nan anywhere gives nan, as numpy's max does."""
    m = 0.0
    for i in range(x.size):
        a = abs(x[i])
        if a > m or a != a:
            m = a
    return m


# ---- packed layout: one int64 array (fewer arguments: numba's dispatch costs ~0.15 us per argument) ----------
H_N, H_M, H_KL, H_KU, H_NNZ, H_NG = 0, 1, 2, 3, 4, 5       # header of the packed layout
HEADER = 8


@njit(cache=True)
def _parts(lay):
    """Views of the packed layout: rows, cols, pos_lu, prow, csr_index, csr_indices, csr_indptr, order, g_index,
    g_rows, g_cols (see pack_layout)."""
    N = lay[H_N] + lay[H_M]
    nnz = lay[H_NNZ]
    ng = lay[H_NG]
    o = HEADER
    rows = lay[o:o + nnz]
    o += nnz
    cols = lay[o:o + nnz]
    o += nnz
    pos_lu = lay[o:o + nnz]
    o += nnz
    prow = lay[o:o + nnz]
    o += nnz
    csr_index = lay[o:o + nnz]
    o += nnz
    indices = lay[o:o + nnz]
    o += nnz
    indptr = lay[o:o + N + 1]
    o += N + 1
    order = lay[o:o + N]
    o += N
    g_index = lay[o:o + ng]
    o += ng
    g_rows = lay[o:o + ng]
    o += ng
    g_cols = lay[o:o + ng]
    return rows, cols, pos_lu, prow, csr_index, indices, indptr, order, g_index, g_rows, g_cols


def pack_layout(n, m, kl, ku, rows, cols, pos_lu, prow, csr_index, indices, indptr, order, g_index, g_rows, g_cols):
    """The layout's index arrays as one int64 array (plain numpy; called once per layout), followed by the band's
    profile (``_profile``): per column j the last row whose first entry is in a column <= j, per row its last
    entry's column, both in the banded order (diagonal included)."""
    header = np.zeros(HEADER, dtype=np.int64)
    header[[H_N, H_M, H_KL, H_KU, H_NNZ, H_NG]] = n, m, kl, ku, len(rows), len(g_index)
    N = n + m
    ld = 2 * kl + ku + 1
    pr = np.asarray(prow, dtype=np.int64).ravel()
    pc = np.asarray(pos_lu, dtype=np.int64).ravel() // ld       # pos_lu = (kl + ku + pr - pc) + pc ld
    diag = np.arange(N, dtype=np.int64)
    first = diag.copy()
    np.minimum.at(first, pr, pc)
    row_last = diag.copy()
    np.maximum.at(row_last, pr, pc)
    last_row = diag.copy()
    np.maximum.at(last_row, first, diag)
    last_row = np.maximum.accumulate(last_row) if N else last_row
    return np.concatenate([header] + [np.asarray(a, dtype=np.int64).ravel() for a in
                                      (rows, cols, pos_lu, prow, csr_index, indices, indptr, order, g_index,
                                       g_rows, g_cols, last_row, row_last)])


@njit(cache=True)
def _profile(lay):
    """(last_row, row_last) of pack_layout: views at the end of the packed layout."""
    N = lay[H_N] + lay[H_M]
    end = lay.size
    return lay[end - 2 * N:end - N], lay[end - N:end]


@njit(cache=True)
def factor(values, diag_S, lay, equilibrate, floor_coef, diag_factor, tol):
    """Equilibrate, scatter into the band and LU-factor [[S, G^T], [G, 0]] given as ``values`` on ``lay``.

    Returns (lu, piv, d, fl, floor_unit, info): the factors in band storage, piv (2 N,): the pivot rows (0-based,
    LAPACK's ipiv - 1) and the first row of U per column (``_gbtf2``), the scaling d (n + m,) in the unknowns' numbering, fl = [normA, tol, dp (N) = d in the
    banded order, the equilibrated values in the banded order's CSR order (nnz)] for ``solve``'s check, the
    residual floor per unit length ``floor_coef |diag_S diag_factor| + DIAG_FLOOR`` and LAPACK's info (> 0:
    U[info-1, info-1] is exactly zero).
    """
    n = lay[H_N]
    N = n + lay[H_M]
    ld = 2 * lay[H_KL] + lay[H_KU] + 1
    lu = np.empty((N, ld))
    piv = np.empty(2 * N, dtype=np.int64)
    d = np.empty(N)
    fl = np.empty(2 + N + values.size)
    floor_unit = np.empty(n)
    info = factor_into(values, diag_S, lay, equilibrate, floor_coef, diag_factor, tol, lu, piv, d, fl, floor_unit)
    return lu, piv, d, fl, floor_unit, info


@njit(cache=True)
def factor_into(values, diag_S, lay, equilibrate, floor_coef, diag_factor, tol, lu, piv, d, fl, floor_unit):
    """``factor`` into given arrays (lu (N, 2 kl + ku + 1), piv (2 N,), d (N,), fl (2 + N + nnz,), floor_unit (n,),
    any content: overwritten); returns LAPACK's info.  The compiled step keeps one set across steps."""
    scale_into(values, diag_S, lay, equilibrate, floor_coef, diag_factor, tol, lu, d, fl, floor_unit)
    N = lay[H_N] + lay[H_M]
    last_row, row_last = _profile(lay)
    return _gbtf2(lu, piv, N, lay[H_KL], lay[H_KU], last_row, row_last.copy())


@njit(cache=True)
def scale_into(values, diag_S, lay, equilibrate, floor_coef, diag_factor, tol, lu, d, fl, floor_unit):
    """``factor_into`` before the LU: the equilibration d, the scaled values in the band lu, fl and floor_unit."""
    n = lay[H_N]
    m = lay[H_M]
    kl = lay[H_KL]
    ku = lay[H_KU]
    N = n + m
    rows, cols, pos_lu, prow, csr_index, indices, indptr, order, g_index, g_rows, g_cols = _parts(lay)
    for i in range(N):
        d[i] = 1.0
    if equilibrate:
        big = 0.0
        for i in range(n):
            a = abs(diag_S[i])
            if a > big:
                big = a
        floor = EPS * (big if n > 0 else 1.0) * 1e-3
        if floor < DIAG_FLOOR:
            floor = DIAG_FLOOR
        for i in range(n):
            a = abs(diag_S[i])
            d[i] = 1.0 / math.sqrt(a if a > floor else floor)
        gmax = np.zeros(m)
        for k in range(g_index.size):
            v = abs(values[g_index[k]]) * d[g_cols[k]]
            r = g_rows[k]
            if v > gmax[r]:
                gmax[r] = v
        for r in range(m):
            d[n + r] = 1.0 / (gmax[r] if gmax[r] > 0.0 else 1.0)
    # one pass over the values in the banded order's CSR order: the scaled value goes to the check's CSR copy
    # and to the band, its row sum into normA (the same products as values[k] d[rows[k]] d[cols[k]], each row
    # summed in CSR order as saddle_solvers does); unsigned indices (numba does not wrap them around): 1.6-1.7x
    # faster than the four passes (scale, scatter with row sums, CSR copy) this replaced
    ld = 2 * kl + ku + 1
    flat = lu.reshape(N * ld)
    for k in range(N * ld):
        flat[k] = 0.0
    fl[1] = tol
    for i in range(N):
        fl[2 + i] = d[order[i]]
    dp = fl[2:2 + N]
    a_csr = fl[2 + N:]
    kv = kl + ku
    normA = 0.0
    for i in range(N):
        di = dp[i]
        s = 0.0
        k0 = indptr[i]
        k1 = indptr[i + 1]
        base = uint64(kv + i)
        for k in range(k0, k1):
            uk = uint64(k)
            c = uint64(indices[uk])
            x = values[uint64(csr_index[uk])] * di * dp[c]
            a_csr[uk] = x
            flat[c * uint64(ld - 1) + base] = x
            s += abs(x)
        if s > normA:
            normA = s
    fl[0] = normA
    for i in range(n):
        floor_unit[i] = floor_coef * abs(diag_S[i] * diag_factor) + DIAG_FLOOR


@njit(cache=True)
def _gbtf2(ab, piv, N, kl, ku, last_row, ext):
    """LAPACK dgbtf2 (0-based) on ab (N, 2 kl + ku + 1): A[i, j] at ab[j, kl + ku + i - j]; returns info.

    The loops skip the band's structural zeros (the boom's matrix is block tridiagonal in 12 x 12 blocks, so a
    band of half-widths 26 is about half zeros): column j's multipliers stop at ``last_row[j]`` (rows below
    start right of j and no elimination moves a row's first entry left), and the rank-1 update at the pivot
    row's last entry ``ext[j]`` (``ext``: each row's last entry, initially pattern's, then swapped with its row
    and widened by each elimination that updates the row).  The skipped operations are on exact zeros, so
    the factors and pivots are LAPACK's (tests/test_saddle_solvers.py).  piv (2 N,): [0, N) the pivot rows
    (0-based, LAPACK's ipiv - 1), [N, 2 N) per column the first row of U with an entry in it (for ``_gbtrs``).

    The inner loops index the flat band with unsigned integers, which numba does not wrap around: LLVM then
    vectorises them (2-3x faster than indexing the 2-D array or its slices, the same operations in the same
    order)."""
    kv = ku + kl
    ld = ab.shape[1]
    f = ab.reshape(N * ld)
    info = 0
    for j in range(N):
        bj = j * ld
        if j + kv < N:                              # the fill-in rows of column j + kv start at zero
            for i in range(kl):
                f[(j + kv) * ld + i] = 0.0
        km = min(kl, N - 1 - j, last_row[j] - j)
        jp = 0                                      # idamax: the first largest |entry| in the column
        best = abs(f[bj + kv])
        for i in range(1, km + 1):
            a = abs(f[bj + kv + i])
            if a > best:
                best = a
                jp = i
        piv[j] = jp + j
        if f[bj + kv + jp] != 0.0:
            if jp != 0:                             # interchange rows j and j + jp over their entries
                ju = max(ext[j], ext[j + jp])
                for c in range(j, ju + 1):
                    r0 = c * ld + kv + j - c
                    t = f[r0 + jp]
                    f[r0 + jp] = f[r0]
                    f[r0] = t
                e = ext[j]
                ext[j] = ext[j + jp]
                ext[j + jp] = e
            if km > 0:
                ju = ext[j]
                rp = 1.0 / f[bj + kv]
                um = uint64(bj + kv + 1)            # the multipliers l_{j+1..j+km, j}
                for i in range(km):
                    f[um + uint64(i)] *= rp
                for c in range(j + 1, ju + 1):      # rank-1 update (dger with alpha = -1)
                    r0 = c * ld + kv + j - c
                    ajc = f[r0]
                    if ajc != 0.0:
                        t = -ajc
                        uc = uint64(r0 + 1)
                        for i in range(km):
                            ui = uint64(i)
                            f[uc + ui] += f[um + ui] * t
                for i in range(1, km + 1):          # an updated row reaches the pivot row's last entry
                    if f[bj + kv + i] != 0.0 and ext[j + i] < ju:
                        ext[j + i] = ju
        elif info == 0:
            info = j + 1
    first = piv[N:2 * N]                            # per column the first row of U reaching it
    for c in range(N):
        first[c] = N
    for i in range(N):
        if i < first[ext[i]]:
            first[ext[i]] = i
    for c in range(N - 2, -1, -1):
        if first[c + 1] < first[c]:
            first[c] = first[c + 1]
    return info


@njit(cache=True)
def _gbtrs(ab, piv, kl, ku, x, last_row):
    """LAPACK dgbtrs (no transpose, one right-hand side) in place on x (unsigned inner indices as _gbtf2),
    over the factors' non-zeros only (last_row and piv's second half, see _gbtf2)."""
    N = x.size
    kv = kl + ku
    ld = ab.shape[1]
    f = ab.reshape(N * ld)
    if kl > 0:
        for j in range(N - 1):
            lm = min(kl, N - 1 - j, last_row[j] - j)
            p = piv[j]
            if p != j:
                t = x[p]
                x[p] = x[j]
                x[j] = t
            xj = x[j]
            if xj != 0.0:
                t = -xj
                ux = uint64(j + 1)
                uf = uint64(j * ld + kv + 1)
                for i in range(lm):
                    ui = uint64(i)
                    x[ux + ui] += f[uf + ui] * t
    for j in range(N - 1, -1, -1):                  # dtbsv: upper triangular, kl + ku super-diagonals
        if x[j] != 0.0:
            x[j] = x[j] / f[j * ld + kv]
            t = x[j]
            i0 = max(0, j - kv, piv[N + j])
            cnt = j - i0
            ux = uint64(i0)
            uf = uint64(j * ld + kv - cnt)
            for i in range(cnt):                    # each x_i gets one update per column: order-free
                ui = uint64(i)
                x[ux + ui] -= t * f[uf + ui]


@njit(cache=True)
def _residual(a_csr, indices, indptr, y, b, out):
    """out = b - A y (CSR, each row summed in stored order as scipy does); returns max |out|."""
    N = b.size
    for i in range(N):
        s = 0.0
        for k in range(indptr[i], indptr[i + 1]):
            uk = uint64(k)                          # unsigned: no wrap-around test (~1.4x faster checked solves)
            s += a_csr[uk] * y[uint64(indices[uk])]
        out[i] = b[i] - s
    return _amax(out)


CHECK, TURN, WEIGHTED = 1, 2, 4                         # flags of solve


@njit(cache=True)
def solve(lu, piv, lay, fl, b, x, tri, rot, scale, flags):
    """x = A^-1 b (into x) for the factorisation of ``factor``; with flags & TURN the matrix turned by ``rot``
    (k, 3, 3), x = Q A^-1 Q^T b over the 3-vectors ``tri``, triple k turned by rot[k]; with flags & CHECK the normwise backward error is checked and
    refined once when above fl[1].  Returns (status, err, dnorm): status 0 ok, 1 refined, 2 still above the
    tolerance (or not finite) after the refinement; dnorm = max_i<n |x_i| (x scale_i with flags & WEIGHTED)."""
    n = lay[H_N]
    kl = lay[H_KL]
    ku = lay[H_KU]
    N = b.size
    rows, cols, pos_lu, prow, csr_index, indices, indptr, order, g_index, g_rows, g_cols = _parts(lay)
    normA = fl[0]
    tol = fl[1]
    dp = fl[2:2 + N]
    a_csr = fl[2 + N:]
    turn = (flags & TURN) != 0
    src = b
    if turn:                                        # Q^T b: each 3-vector b_k -> rot_k^T b_k
        src = b.copy()
        for k in range(tri.shape[0]):
            i0, i1, i2 = tri[k, 0], tri[k, 1], tri[k, 2]
            r = rot[k]
            b0, b1, b2 = src[i0], src[i1], src[i2]
            src[i0] = b0 * r[0, 0] + b1 * r[1, 0] + b2 * r[2, 0]
            src[i1] = b0 * r[0, 1] + b1 * r[1, 1] + b2 * r[2, 1]
            src[i2] = b0 * r[0, 2] + b1 * r[1, 2] + b2 * r[2, 2]
    be = np.empty(N)
    for i in range(N):
        be[i] = src[order[i]] * dp[i]
    y = be.copy()
    last_row = _profile(lay)[0]
    _gbtrs(lu, piv, kl, ku, y, last_row)
    status = 0
    err = 0.0
    if (flags & CHECK) != 0:
        res = np.empty(N)
        for attempt in range(2):
            rmax = _residual(a_csr, indices, indptr, y, be, res)
            sc = normA * _amax(y) + _amax(be)
            err = rmax / sc if sc > 0.0 else 0.0
            if err <= tol:
                break
            if attempt == 1 or not math.isfinite(err):
                status = 2
                break
            _gbtrs(lu, piv, kl, ku, res, last_row)
            for i in range(N):
                y[i] += res[i]
            status = 1
    for i in range(N):
        x[order[i]] = dp[i] * y[i]
    if turn:                                        # Q x
        for k in range(tri.shape[0]):
            i0, i1, i2 = tri[k, 0], tri[k, 1], tri[k, 2]
            r = rot[k]
            x0, x1, x2 = x[i0], x[i1], x[i2]
            x[i0] = x0 * r[0, 0] + x1 * r[0, 1] + x2 * r[0, 2]
            x[i1] = x0 * r[1, 0] + x1 * r[1, 1] + x2 * r[1, 2]
            x[i2] = x0 * r[2, 0] + x1 * r[2, 1] + x2 * r[2, 2]
    dnorm = 0.0
    weighted = (flags & WEIGHTED) != 0
    for i in range(n):
        a = abs(x[i] * scale[i]) if weighted else abs(x[i])
        if a > dnorm or a != a:
            dnorm = a
    return status, err, dnorm


# ---- the Newton loop's vector arithmetic on one work array W (rows below) -----------------------------------
W_Q, W_QB, W_VB, W_AB, W_ACC, W_V, W_A = 0, 1, 2, 3, 4, 5, 6
W_ROWS = 7
C_H, C_HLAST, C_HPREV, C_BETA, C_GAMMA, C_AM, C_AF, C_BH2, C_INV_BH2, C_HG, C_ACOEF = range(11)   # coefs of start


@njit(cache=True)
def _iterate(W, inv_bh2, hg, a_coef):
    """acc = (q - q_base) / (beta h^2), v = v_base + gamma h acc, a = a_base + a_coef acc (Eqs. 2.6-2.8)."""
    q = W[W_Q]
    qb = W[W_QB]
    vb = W[W_VB]
    ab = W[W_AB]
    acc = W[W_ACC]
    v = W[W_V]
    a = W[W_A]
    for i in range(q.size):
        c = (q[i] - qb[i]) * inv_bh2
        acc[i] = c
        v[i] = vb[i] + hg * c
        a[i] = ab[i] + a_coef * c


@njit(cache=True)
def iterate(W, inv_bh2, hg, a_coef):
    """W's acc, v and a rows from its q row (``_iterate``)."""
    _iterate(W, inv_bh2, hg, a_coef)


@njit(cache=True)
def start(W, q, v, acc, a, dq_last, dq_prev, c, history):
    """A step's affine bases q_base, v_base, a_base into W and Newton's start q_0 into W's q row; returns
    max |q_0| (with ``history``; else 0 and W's q row is q_base: the caller adds its own prediction).

    ``history``: q_0 from the quadratic through q_{n-2}, q_{n-1}, q_n at t_n + h (generalized_alpha._predict),
    then W's acc, v and a rows too.  The coefficients c are indexed by C_*."""
    n = q.size
    h = c[C_H]
    beta = c[C_BETA]
    cc = h * h * (0.5 - beta)
    g1 = h * (1.0 - c[C_GAMMA])
    am = c[C_AM]
    af = c[C_AF]
    one_af = 1.0 - af
    hhb = h * h * beta
    bh2 = c[C_BH2]
    i_last = i_prev = w = 0.0
    if history:
        h_last = c[C_HLAST]
        h_prev = c[C_HPREV]
        i_last = 1.0 / h_last
        i_prev = 1.0 / h_prev
        w = h * (h + h_last) / (h_last + h_prev)
    Q = W[W_Q]
    QB = W[W_QB]
    VB = W[W_VB]
    AB = W[W_AB]
    qmax = 0.0
    for i in range(n):
        qb = q[i] + h * v[i] + cc * acc[i]
        QB[i] = qb
        VB[i] = v[i] + g1 * acc[i]
        AB[i] = (am * acc[i] - af * a[i]) / one_af
        if history:
            s1 = dq_last[i] * i_last
            s2 = dq_prev[i] * i_prev
            dq = h * s1 + w * (s1 - s2)
            acc1 = (dq - h * v[i] - cc * acc[i]) / hhb
            q0 = qb + bh2 * acc1
            Q[i] = q0
            if abs(q0) > qmax or q0 != q0:
                qmax = abs(q0)
        else:
            Q[i] = qb
    if history:
        _iterate(W, c[C_INV_BH2], c[C_HG], c[C_ACOEF])
    return qmax


@njit(cache=True)
def residual(Ma, f, cf, Phi, floor_unit, R, s, force_tol, qscale):
    """Newton residual r = M a + f + Phi_q^T lam into R = [s r, Phi]; returns (||Phi||, F, res, ||r||) with
    F = ||M a|| + ||f|| + ||Phi_q^T lam|| and res = max_i |r_i| / (force_tol F + qscale floor_i) (0 if
    floor_unit is empty), all infinity norms (a nan anywhere gives nan, as numpy's max does).  Two passes: the
    three norms, r and R in one, the test (which needs F) in the second."""
    n = Ma.size
    am = af = ac = 0.0
    rmax = 0.0
    for i in range(n):
        x, y, z = Ma[i], f[i], cf[i]
        r = x + y + z
        R[i] = s * r
        x, y, z = abs(x), abs(y), abs(z)
        if x > am or x != x:
            am = x
        if y > af or y != y:
            af = y
        if z > ac or z != z:
            ac = z
        a = abs(r)
        if a > rmax or a != a:
            rmax = a
    F = am + af + ac
    den0 = force_tol * F
    res = 0.0
    if floor_unit.size > 0:
        for i in range(n):
            e = abs((Ma[i] + f[i] + cf[i]) / (den0 + qscale * floor_unit[i]))
            if e > res or e != e:
                res = e
    phi = 0.0
    for k in range(Phi.size):
        R[n + k] = Phi[k]
        a = abs(Phi[k])
        if a > phi or a != a:
            phi = a
    return phi, F, res, rmax


@njit(cache=True)
def update(W, lam, dx, inv_s, inv_bh2, hg, a_coef):
    """Newton's update in place, q -= dx[:n], lam -= dx[n:] / s, then W's acc, v and a rows at the new q."""
    q = W[W_Q]
    n = q.size
    for i in range(n):
        q[i] -= dx[i]
    for k in range(lam.size):
        lam[k] -= dx[n + k] * inv_s
    _iterate(W, inv_bh2, hg, a_coef)


@njit(cache=True)
def finish(W, q_old):
    """The accepted step's arrays as rows of one new array: q, v, a, acc, q - q_old."""
    n = q_old.size
    X = np.empty((5, n))
    for i in range(n):
        q = W[W_Q, i]
        X[0, i] = q
        X[1, i] = W[W_V, i]
        X[2, i] = W[W_A, i]
        X[3, i] = W[W_ACC, i]
        X[4, i] = q - q_old[i]
    return X


@njit(cache=True)
def local_error(acc_new, acc_old, coef, scale):
    """max_i |coef (acc_new - acc_old)_i| scale_i (scale empty: unweighted)."""
    e = 0.0
    weighted = scale.size > 0
    for i in range(acc_new.size):
        x = abs(coef * (acc_new[i] - acc_old[i]))
        if weighted:
            x = x * scale[i]
        if x > e or x != x:
            e = x
    return e


def warm_up():
    """Nothing to compile at load: production calls these kernels only from inside step_nb's compiled advance,
    which compiles them with it; the per-call path (the integrator's Python loop, the reference for tests and
    the fallback) compiles each at its first call and caches it on disk."""
