"""numba kernels of the structural Newton iteration: the compiled twin of ancf_beam's elastic and thermal forces
(Eqs. 20-28), of the moving-mesh inertia terms (Eqs. 17-19) and of assembly._BoomProblem's residual pieces and
saddle-matrix values (Eq. 31).

Self-contained on purpose (imports only numpy and numba): jit_cache.load copies this file to a content-hashed
folder of the user cache and imports it from there, so that numba's on-disk cache (``cache=True``, keyed by the
file's path and time stamp) survives the FMU's unpacking to a new folder.  The numpy code in ancf_beam.py and
assembly.py is the reference and the fallback; every kernel here evaluates the same sums
(tests/test_compiled_kernels.py compares them to 1e-12).

Element data (``ancf_beam.AncfBeamElements.compiled_data``): the row matrices A_r = sum_k A_k / l^k (rows, 64),
the offsets c_r and signs sgn_r; with the Gram matrix G of an element's nodal vectors (positions from its left
node) sigma_r = 1/2 <G, A_r> - c_r, K8 = l sum_r sgn_r sigma_r A_r, Q = (K8 (x) I3) q and
dQ/dq = l sum_r sgn_r Z_r Z_r^T + K8 (x) I3 with Z_r = (A_r (x) I3) q.  Over all elements at once these are
matrix products ([G_j] A^T, [w_j] A, A [E_j], Z_j^T W Z_j): they go to BLAS through np.dot, the rest are short
loops.  One call per Newton-iteration quantity; everything that depends on the time alone (element length,
thermal matrix at that length, inertia factors) is computed once per time by ``update_time``.
"""
import numpy as np
from numba import njit


@njit(cache=True)
def update_time(Kg_parts, K0_parts, l, a_rate, b_rate, inertia, S_sec, l_power, Mxi, phipsi, phiddot, thermal,
                KT_parts, Kg, K0, M8, T8, F):
    """Everything that depends on the time alone (through l, l_dot / l, l_ddot / l), written into the buffers.

    Kg = sum_m Kg_m / l^m, K0 = sum_m K0_m / l^m (the residual's reduced elastic map, AncfBeamElements.
    compiled_data); F = l rho int c_a c_b dA, the section factor, and M8 = F Mxi (Eq. 17); T8[0] = KT =
    l B_0 + B_1 + B_2 / l if ``thermal`` (ancf_beam.thermal_matrix_at); if ``inertia``, T8[1] = C8 =
    2 (l_dot/l) F phipsi and T8[2] = Kin = F ((l_dot/l)^2 phiddot + (l_ddot/l) phipsi) per element (Eqs. 18-19,
    ancf_beam.inertia_matrices).
    """
    # reciprocal powers: one division per power, not per entry (divisions do not pipeline)
    for p in range(Kg.shape[0]):
        for u in range(Kg.shape[1]):
            Kg[p, u] = Kg_parts[0, p, u]
    for u in range(K0.shape[0]):
        K0[u] = K0_parts[0, u]
    for m in range(1, Kg_parts.shape[0]):
        rm = 1.0 / l ** m
        for p in range(Kg.shape[0]):
            for u in range(Kg.shape[1]):
                Kg[p, u] += Kg_parts[m, p, u] * rm
    for m in range(1, K0_parts.shape[0]):
        rm = 1.0 / l ** m
        for u in range(K0.shape[0]):
            K0[u] += K0_parts[m, u] * rm
    lp = np.empty(8)
    for a in range(8):
        lp[a] = l ** l_power[a]
    for a in range(8):
        for b in range(8):
            F[a, b] = l * (S_sec[a, b] * (lp[a] * lp[b]))
            M8[a, b] = F[a, b] * Mxi[a, b]
    n = T8.shape[1]
    if thermal:
        for j in range(n):
            for a in range(8):
                for b in range(8):
                    T8[0, j, a, b] = l * KT_parts[0, j, a, b]
        for p in range(1, KT_parts.shape[0]):
            rp = 1.0 / l ** (p - 1)
            for j in range(n):
                for a in range(8):
                    for b in range(8):
                        T8[0, j, a, b] = T8[0, j, a, b] + KT_parts[p, j, a, b] * rp
    if inertia:
        for j in range(n):
            for a in range(8):
                for b in range(8):
                    T8[1, j, a, b] = 2.0 * a_rate * F[a, b] * phipsi[j, a, b]
                    T8[2, j, a, b] = F[a, b] * (a_rate * a_rate * phiddot[j, a, b] + b_rate * phipsi[j, a, b])


@njit(cache=True)
def update_rows(Ak, l, A):
    """A (rows, 64) <- A_0 + A_1 / l + A_2 / l^2, the row matrices at l (ancf_beam._row_matrices), for the tangent."""
    rows = A.shape[0]
    for r in range(rows):
        for k in range(64):
            A[r, k] = Ak[0, r, k]
    for p in range(1, Ak.shape[0]):
        rp = 1.0 / l ** p
        for r in range(rows):
            for k in range(64):
                A[r, k] += Ak[p, r, k] * rp


@njit(cache=True)
def _local_nodes(q, off, n, E):
    """E (n, 8, 3) <- every element's nodal vectors, positions measured from its left node (strains are
    translation invariant; keeps the Gram matrix free of cancellation far from the origin)."""
    for j in range(n):
        base = off + 12 * j
        for a in range(8):
            for i in range(3):
                E[j, a, i] = q[base + 3 * a + i]
        for i in range(3):
            E[j, 4, i] -= E[j, 0, i]
            E[j, 0, i] = 0.0


@njit(cache=True)
def _elastic_matrices(E, Kg, K0, l):
    """K8 (n, 8, 8) = l sum_r sgn_r sigma_r A_r of every element (ancf_beam.elastic_forces' K8), in the reduced
    form l (1/2 g Kg - K0) over the 28 Gram products g and the 36 entries of the symmetric K8."""
    n = E.shape[0]
    K8 = np.empty((n, 8, 8))
    _elastic_matrices_into(E, Kg, K0, l, np.empty((n, 28)), np.empty((n, 36)), K8)
    return K8


@njit(cache=True)
def _elastic_matrices_into(E, Kg, K0, l, g, Ku, K8):
    """``_elastic_matrices`` with its work arrays g (n, 28), Ku (n, 36) and the result K8 (n, 8, 8) given."""
    n = E.shape[0]
    for j in range(n):
        p = 0
        for a in range(1, 8):
            for b in range(a, 8):
                g[j, p] = E[j, a, 0] * E[j, b, 0] + E[j, a, 1] * E[j, b, 1] + E[j, a, 2] * E[j, b, 2]
                p += 1
    np.dot(g, Kg, Ku)                     # (n, 36)
    for j in range(n):
        u = 0
        for a in range(8):
            for b in range(a, 8):
                x = l * (0.5 * Ku[j, u] - K0[u])
                K8[j, a, b] = x
                K8[j, b, a] = x
                u += 1


@njit(cache=True)
def _scatter(Q, off, n, f):
    """f[node-major system index] += element vectors Q (n, 8, 3) (element j: nodes j and j + 1)."""
    for j in range(n):
        base = off + 12 * j
        for a in range(8):
            for i in range(3):
                f[base + 3 * a + i] += Q[j, a, i]


@njit(cache=True)
def beam_forces(q, v, off, l, Kg, K0, thermal, inertia, T8, tip0, tip_force, n_coords):
    """Residual force f (n_coords,) of the boom: Q0 + Q^nu - Q_T (Eqs. 25-28) plus, with ``inertia``, the
    moving-mesh terms C v + K q (Eqs. 18-19), node by node, minus the tip force; hub entries 0.

    off: index of node 1's first coordinate; Kg, K0 and T8 = [KT, C8, Kin] (3, n, 8, 8) from update_time.
    """
    f = np.empty(n_coords)
    beam_forces_into(q, v, off, l, Kg, K0, thermal, inertia, T8, tip0, tip_force, f)
    return f


@njit(cache=True)
def beam_forces_into(q, v, off, l, Kg, K0, thermal, inertia, T8, tip0, tip_force, f, work=None):
    """``beam_forces`` into f (overwritten); each element's force is added to f as it is formed.  ``work``:
    optional (E (n, 8, 3), g (n, 28), Ku (n, 36), K8 (n, 8, 8)) reused across calls (numba allocations cost
    ~0.3 us each)."""
    n = T8.shape[1]
    if work is None:
        E, g, Ku, K8 = np.empty((n, 8, 3)), np.empty((n, 28)), np.empty((n, 36)), np.empty((n, 8, 8))
    else:
        E, g, Ku, K8 = work
    _local_nodes(q, off, n, E)
    _elastic_matrices_into(E, Kg, K0, l, g, Ku, K8)
    for i in range(f.size):
        f[i] = 0.0
    for j in range(n):
        base = off + 12 * j
        Kj = K8[j]
        Ej = E[j]
        if thermal:
            for a in range(8):
                for b in range(8):
                    Kj[a, b] = Kj[a, b] - T8[0, j, a, b]
        if inertia:
            # Kin acts on the absolute coordinates: Kin q_e = Kin E + (Kin[:, 0] + Kin[:, 4]) r_1, since E
            # differs from q_e only in its positions (E_0 = 0 = r_1 - r_1, E_4 = r_2 - r_1)
            r10, r11, r12 = q[base], q[base + 1], q[base + 2]
            for a in range(8):
                for b in range(8):
                    Kj[a, b] = Kj[a, b] + T8[2, j, a, b]
            for a in range(8):
                k0 = T8[2, j, a, 0] + T8[2, j, a, 4]
                s0, s1, s2 = k0 * r10, k0 * r11, k0 * r12
                for b in range(8):
                    kab = Kj[a, b]
                    cab = T8[1, j, a, b]
                    vb = base + 3 * b
                    s0 += kab * Ej[b, 0] + cab * v[vb]
                    s1 += kab * Ej[b, 1] + cab * v[vb + 1]
                    s2 += kab * Ej[b, 2] + cab * v[vb + 2]
                fa = base + 3 * a
                f[fa] += s0
                f[fa + 1] += s1
                f[fa + 2] += s2
        else:
            for a in range(8):
                s0 = s1 = s2 = 0.0
                for b in range(8):
                    kab = Kj[a, b]
                    s0 += kab * Ej[b, 0]
                    s1 += kab * Ej[b, 1]
                    s2 += kab * Ej[b, 2]
                fa = base + 3 * a
                f[fa] += s0
                f[fa + 1] += s1
                f[fa + 2] += s2
    for i in range(3):
        f[tip0 + i] -= tip_force[i]


@njit(cache=True)
def _row_products(E, A):
    """Zall (8 rows, 3 n), row 8 r + a, column 3 j + i: (A_r E_j)[a, i], i.e. Z_r = (A_r (x) I3) q of every row
    and element in one BLAS product."""
    n = E.shape[0]
    rows = A.shape[0]
    Eb = np.empty((8, 3 * n))
    for j in range(n):
        for b in range(8):
            for i in range(3):
                Eb[b, 3 * j + i] = E[j, b, i]
    return np.dot(A.reshape((8 * rows, 8)), Eb)


@njit(cache=True)
def _all_positive(sgn):
    """True if every sgn_r is +1 (a positive semi-definite section stiffness: every section and material the
    project ships), so that sum_r sgn_r Z_r Z_r^T = Z^T Z."""
    for r in range(sgn.shape[0]):
        if sgn[r] != 1.0:
            return False
    return True


@njit(cache=True)
def _gauss_newton(Zall, j, sgn, positive, Z, ZW, GN):
    """GN (24, 24) <- sum_r sgn_r Z_r Z_r^T of element j, without the factor l (Z, ZW (rows, 24) work arrays).

    One BLAS product: Z^T Z if ``positive`` (_all_positive), else ZW^T Z with ZW_r = sgn_r Z_r.  Zall is read
    as (8 rows, n, 3), so that element j's Z is copied in runs of 3 (Z[r, 3 a + i] = Zall[8 r + a, 3 j + i])."""
    rows = Z.shape[0]
    n = Zall.shape[1] // 3
    Zs = Zall.reshape((8 * rows, n, 3))
    Z3 = Z.reshape((8 * rows, 3))
    for ra in range(8 * rows):
        Z3[ra, 0] = Zs[ra, j, 0]
        Z3[ra, 1] = Zs[ra, j, 1]
        Z3[ra, 2] = Zs[ra, j, 2]
    if positive:
        np.dot(Z.T, Z, GN)
    else:
        for r in range(rows):
            for p in range(24):
                ZW[r, p] = sgn[r] * Z[r, p]
        np.dot(ZW.T, Z, GN)


PAIRS = np.array([(a, b) for a in range(8) for b in range(a, 8)], dtype=np.int64)      # the 36 blocks a <= b


def pair_parts(Ak, sgn):
    """The 1/l^k parts (2 K - 1, 7, 252) of the pair matrices (``pair_matrices``) from the row matrices' parts
    Ak (K, rows, 64) and the signs sgn (rows,): part k = sum_(u + w = k) sum_r sgn_r Au_r[a, c] Aw_r[b, d].
    Plain numpy, once per model."""
    K = Ak.shape[0]
    A8 = Ak.reshape(K, -1, 8, 8)[:, :, :, 1:]                          # column 0 meets E's zero row
    out = np.zeros((2 * K - 1, 7, 7 * len(PAIRS)))
    for u in range(K):
        for w in range(K):
            for p, (a, b) in enumerate(PAIRS):
                # out[k, d, 7 p + c] = P_p[c, d]
                out[u + w, :, 7 * p:7 * p + 7] += np.einsum("r,rc,rd->dc", sgn, A8[u, :, a], A8[w, :, b])
    return out


@njit(cache=True)
def pair_matrices(parts, l, Pt):
    """Pt (7, 252) <- sum_k parts[k] / l^k: Pt[d - 1, 7 p + c - 1] = P_p[c, d] = sum_r sgn_r A_r[a, c] A_r[b, d]
    for the block p = (a <= b) of PAIRS and c, d = 1..7, the row matrices A_r at l."""
    for d in range(7):
        for u in range(Pt.shape[1]):
            Pt[d, u] = parts[0, d, u]
    for k in range(1, parts.shape[0]):
        rk = 1.0 / l ** k
        for d in range(7):
            for u in range(Pt.shape[1]):
                Pt[d, u] += parts[k, d, u] * rk


@njit(cache=True)
def _pair_products(E, Pt):
    """(Et (3 n, 7), T (3 n, 252)): Et[3 j + i, c - 1] = E_j[c, i] and T = Et Pt, i.e. T[3 j + i, 7 p + c - 1] =
    sum_d P_p[c, d] E_j[d, i] (one BLAS product for all elements)."""
    n = E.shape[0]
    Et = np.empty((3 * n, 7))
    for j in range(n):
        for c in range(7):
            for i in range(3):
                Et[3 * j + i, c] = E[j, c + 1, i]
    return Et, np.dot(Et, Pt)


@njit(cache=True)
def _pair_blocks(Et, T, j, K8, S8, l, cK, slot, data, G3):
    """Element j's block cK (l GN + K8 (x) I3) + S8 (x) I3 (saddle_values) summed into data at its slots
    (slot[576 j + 24 (3 a + i) + 3 b + i2]), GN's 3 x 3 blocks as E_j^T P_ab E_j from the pair products
    (``_pair_products``; E_j's row 0 is zero), each a <= b once for itself and its transpose: 36 x 63 products
    instead of Z^T Z's 24 x 24 x rows.  The nine sums of a block run side by side (nine independent add chains,
    each summed over c in order); G3 (9,) is work."""
    e0, e1, e2 = Et[3 * j], Et[3 * j + 1], Et[3 * j + 2]
    t0, t1, t2 = T[3 * j], T[3 * j + 1], T[3 * j + 2]
    base = 576 * j
    for p in range(36):
        a = PAIRS[p, 0]
        b = PAIRS[p, 1]
        o = 7 * p
        s00 = s01 = s02 = s10 = s11 = s12 = s20 = s21 = s22 = 0.0
        for c in range(7):
            x0, x1, x2 = e0[c], e1[c], e2[c]
            y0, y1, y2 = t0[o + c], t1[o + c], t2[o + c]
            s00 += x0 * y0
            s01 += x0 * y1
            s02 += x0 * y2
            s10 += x1 * y0
            s11 += x1 * y1
            s12 += x1 * y2
            s20 += x2 * y0
            s21 += x2 * y1
            s22 += x2 * y2
        G3[0], G3[1], G3[2], G3[3], G3[4], G3[5], G3[6], G3[7], G3[8] = s00, s01, s02, s10, s11, s12, s20, s21, s22
        k_ab = K8[j, a, b]
        s_ab = S8[a, b]
        s_ba = S8[b, a]
        for i in range(3):
            for i2 in range(3):
                g = l * G3[3 * i + i2]
                x = (g + k_ab) * cK + s_ab if i == i2 else g * cK
                data[slot[base + 24 * (3 * a + i) + 3 * b + i2]] += x
                if a != b:                  # the transposed entry (3 b + i2, 3 a + i): K8 is symmetric, S8 not
                    y = (g + k_ab) * cK + s_ba if i == i2 else g * cK
                    data[slot[base + 24 * (3 * b + i2) + 3 * a + i]] += y


@njit(cache=True)
def _tangents(E, A, sgn, l, K8):
    """dQ/dq (n, 24, 24) = l sum_r sgn_r Z_r Z_r^T + K8 (x) I3 of every element, Z_r = (A_r (x) I3) q."""
    n = E.shape[0]
    rows = A.shape[0]
    Zall = _row_products(E, A)
    positive = _all_positive(sgn)
    Z, ZW, GN = np.empty((rows, 24)), np.empty((rows, 24)), np.empty((24, 24))
    K = np.empty((n, 24, 24))
    for j in range(n):
        _gauss_newton(Zall, j, sgn, positive, Z, ZW, GN)
        Kj = K[j]
        for a in range(8):
            for i in range(3):
                ai = 3 * a + i
                for b in range(8):
                    for i2 in range(3):
                        x = l * GN[ai, 3 * b + i2]
                        if i2 == i:
                            x += K8[j, a, b]
                        Kj[ai, 3 * b + i2] = x
    return K


@njit(cache=True)
def element_forces(q, off, n, l, Kg, K0, A, sgn, jacobian):
    """(Q (n, 24), dQ/dq (n, 24, 24) or an empty array) of ancf_beam.AncfBeamElements.elastic_forces for the
    elements of the system vector q (element j: q[off + 12 j : off + 12 j + 24]); A = the row matrices at l."""
    E = np.empty((n, 8, 3))
    _local_nodes(q, off, n, E)
    K8 = _elastic_matrices(E, Kg, K0, l)
    Q = np.empty((n, 24))
    for j in range(n):
        for a in range(8):
            for i in range(3):
                s = 0.0
                for b in range(8):
                    s += K8[j, a, b] * E[j, b, i]
                Q[j, 3 * a + i] = s
    if jacobian:
        return Q, _tangents(E, A, sgn, l, K8)
    return Q, np.empty((0, 24, 24))


@njit(cache=True)
def _constraint_gradient(q, qh, nb0, H_rows, H_cols, H_vals, form_b):
    """(x = [q_hub, q_1] (24,), Gx = H x + b (m, 24)): the constraint form of assembly, H as COO triplets."""
    x = np.empty(24)
    Gx = np.empty((form_b.shape[0], 24))
    _constraint_gradient_into(q, qh, nb0, H_rows, H_cols, H_vals, form_b, x, Gx)
    return x, Gx


@njit(cache=True)
def _constraint_gradient_into(q, qh, nb0, H_rows, H_cols, H_vals, form_b, x, Gx):
    """``_constraint_gradient`` into x (24,) and Gx (m, 24)."""
    for i in range(12):
        x[i] = qh[i]
        x[12 + i] = q[nb0 + i]
    mc = form_b.shape[0]
    for k in range(mc):
        for p in range(24):
            Gx[k, p] = 0.0
    Gf = Gx.reshape(24 * mc)
    for e in range(H_rows.shape[0]):
        Gf[H_rows[e]] += H_vals[e] * x[H_cols[e]]
    for k in range(mc):
        for p in range(24):
            Gx[k, p] += form_b[k, p]


@njit(cache=True)
def constraint_residual(q, qh, nb0, lam, H_rows, H_cols, H_vals, form_b, form_c, width, n_coords):
    """(Phi (m,), Phi_q^T lam (n_coords,)) of assembly._BoomProblem.constraint_residual:
    Phi = 1/2 (Gx + b) . x + c, and lam . G on the leading ``width`` coordinates."""
    Phi = np.empty(form_b.shape[0])
    f = np.empty(n_coords)
    constraint_residual_into(q, qh, nb0, lam, H_rows, H_cols, H_vals, form_b, form_c, width, Phi, f)
    return Phi, f


@njit(cache=True)
def constraint_residual_into(q, qh, nb0, lam, H_rows, H_cols, H_vals, form_b, form_c, width, Phi, f, work=None):
    """``constraint_residual`` into Phi and f (overwritten); work: optional (x (24,), Gx (m, 24))."""
    if work is None:
        x, Gx = np.empty(24), np.empty((form_b.shape[0], 24))
    else:
        x, Gx = work
    _constraint_gradient_into(q, qh, nb0, H_rows, H_cols, H_vals, form_b, x, Gx)
    mc = Gx.shape[0]
    for k in range(mc):
        s = 0.0
        for i in range(24):
            s += (Gx[k, i] + form_b[k, i]) * x[i]
        Phi[k] = 0.5 * s + form_c[k]
    for i in range(f.size):
        f[i] = 0.0
    lead = 24 - width
    for k in range(mc):
        lk = lam[k]
        for p in range(width):
            f[p] += lk * Gx[k, lead + p]


@njit(cache=True)
def mass_product(acc, off, n, M8, hub_free, hub_mass, tip0, tip_mass, n_coords):
    """M a (n_coords,): element products with M8 (Eq. 17), the hub block (Eq. 29) and the tip mass."""
    out = np.empty(n_coords)
    mass_product_into(acc, off, n, M8, hub_free, hub_mass, tip0, tip_mass, out)
    return out


@njit(cache=True)
def mass_product_into(acc, off, n, M8, hub_free, hub_mass, tip0, tip_mass, out):
    """``mass_product`` into out (overwritten)."""
    for i in range(out.size):
        out[i] = 0.0
    for j in range(n):
        base = off + 12 * j
        for a in range(8):
            s0 = s1 = s2 = 0.0
            for b in range(8):
                m = M8[a, b]
                ab = base + 3 * b
                s0 += m * acc[ab]
                s1 += m * acc[ab + 1]
                s2 += m * acc[ab + 2]
            oa = base + 3 * a
            out[oa] += s0
            out[oa + 1] += s1
            out[oa + 2] += s2
    if hub_free:
        for p in range(12):
            s = 0.0
            for k in range(12):
                s += hub_mass[p, k] * acc[k]
            out[p] += s
    for i in range(3):
        out[tip0 + i] += tip_mass * acc[tip0 + i]


def constraint_nonzeros(H_rows, H_cols, H_vals, form_b):
    """The nonzero structure of the constraint gradient Gx = H x + b (m, 24) for ``constraint_residual_nz``: a tuple
    (ptr (m + 1,), col (nz,), hptr (nz + 1,), hcol (nh,), hval (nh,), bval (nz,)): constraint k's nonzero entries
    are ptr[k] <= e < ptr[k + 1], at x index col[e] (ascending), with the H entries hptr[e] <= h < hptr[e + 1]
    (hval[h] x[hcol[h]], in the COO order of H_rows) and b entry bval[e].  Plain numpy, once per model."""
    m = form_b.shape[0]
    ptr, col, hptr, hcol, hval, bval = [0], [], [0], [], [], []
    for k in range(m):
        for p in range(24):
            mine = np.flatnonzero(H_rows == 24 * k + p)          # ascending: the reference's summation order
            if mine.size == 0 and form_b[k, p] == 0.0:
                continue
            col.append(p)
            hcol.extend(H_cols[mine].tolist())
            hval.extend(H_vals[mine].tolist())
            hptr.append(len(hcol))
            bval.append(form_b[k, p])
        ptr.append(len(col))
    i64 = lambda x: np.array(x, dtype=np.int64)                  # noqa: E731
    return (i64(ptr), i64(col), i64(hptr), i64(hcol), np.array(hval, dtype=float), np.array(bval, dtype=float))


@njit(cache=True)
def constraint_residual_nz(q, qh, nb0, lam, nz, form_c, width, Phi, f):
    """``constraint_residual_into`` on the gradient's nonzeros only (``constraint_nonzeros``): Phi and f
    (overwritten) bit for bit as the dense loops give them (a skipped term is an exact zero, the others are summed
    in the same order); free hub: 84 of the 14 x 24 entries, ~260 multiplications instead of ~1100."""
    ptr, col, hptr, hcol, hval, bval = nz
    for i in range(f.size):
        f[i] = 0.0
    lead = 24 - width
    for k in range(Phi.size):
        s = 0.0
        lk = lam[k]
        for e in range(ptr[k], ptr[k + 1]):
            p = col[e]
            gx = 0.0
            for h in range(hptr[e], hptr[e + 1]):
                c = hcol[h]
                gx += hval[h] * (qh[c] if c < 12 else q[nb0 + c - 12])
            b = bval[e]
            gx += b
            xp = qh[p] if p < 12 else q[nb0 + p - 12]
            s += (gx + b) * xp
            if p >= lead:
                f[p - lead] += lk * gx
        Phi[k] = 0.5 * s + form_c[k]


@njit(cache=True)
def newton_residual(q, v, acc, lam, qh, off, l, Kg, K0, thermal, inertia, M8, T8, tip0, tip_force, hub_free, hub_mass,
                    tip_mass, H_rows, H_cols, H_vals, form_b, form_c, width, n_coords):
    """(f, Phi, Phi_q^T lam, M a) of one Newton iteration in one call: beam_forces, constraint_residual and
    mass_product with the same arguments (assembly._BoomProblem.newton_residual)."""
    f = beam_forces(q, v, off, l, Kg, K0, thermal, inertia, T8, tip0, tip_force, n_coords)
    Phi, cf = constraint_residual(q, qh, off, lam, H_rows, H_cols, H_vals, form_b, form_c, width, n_coords)
    Ma = mass_product(acc, off, T8.shape[1], M8, hub_free, hub_mass, tip0, tip_mass, n_coords)
    return f, Phi, cf, Ma


@njit(cache=True)
def boom_energies(q, v, off, n, l, A, c, sgn, M8, F, psipsi, C8, a_rate, mesh_moving):
    """(kinetic energy of the boom, strain energy U) at (q, v) (BoomStructure.kinetic_energy's boom part,
    AncfBeamElements.strain_energy).

    T = 1/2 qd^T M qd (+ qd^T G1 q + 1/2 q^T G2 q with G1 = C8 / 2, G2 = (l_dot/l)^2 F psipsi if
    ``mesh_moving``); U = l/2 sum_r sgn_r sigma_r^2 with the row matrices A at l (update_rows).
    """
    T = 0.0
    E = np.empty((n, 8, 3))
    for j in range(n):
        base = off + 12 * j
        for a in range(8):
            for i in range(3):
                s = 0.0
                for b in range(8):
                    s += M8[a, b] * v[base + 3 * b + i]
                T += 0.5 * v[base + 3 * a + i] * s
        if mesh_moving:
            for a in range(8):
                for b in range(8):
                    g1 = 0.5 * C8[j, a, b]
                    g2 = a_rate * a_rate * F[a, b] * psipsi[j, a, b]
                    for i in range(3):
                        T += (g1 * v[base + 3 * a + i] + 0.5 * g2 * q[base + 3 * a + i]) * q[base + 3 * b + i]
    _local_nodes(q, off, n, E)
    G = np.empty((n, 64))
    for j in range(n):
        for a in range(8):
            for b in range(a, 8):
                s = E[j, a, 0] * E[j, b, 0] + E[j, a, 1] * E[j, b, 1] + E[j, a, 2] * E[j, b, 2]
                G[j, 8 * a + b] = s
                G[j, 8 * b + a] = s
    S = np.dot(G, A.T)
    U = 0.0
    for j in range(n):
        for r in range(S.shape[1]):
            sig = 0.5 * S[j, r] - c[r]
            U += sgn[r] * sig * sig
    return T, 0.5 * l * U


@njit(cache=True)
def _s8(j, M8, T8, cM, cC, cK, thermal, inertia, S8):
    """Element j's 8 x 8 coefficient of I3 in its saddle block: S8 = cM M8 - cK KT8 + cC C8 + cK Kin (T8[0..2]:
    KT8, C8, Kin; the thermal and moving-mesh terms only where they are on)."""
    for a in range(8):
        for b in range(8):
            s8 = cM * M8[a, b]
            if thermal:
                s8 = s8 - cK * T8[0, j, a, b]
            if inertia:
                s8 = s8 + cC * T8[1, j, a, b] + cK * T8[2, j, a, b]
            S8[a, b] = s8


@njit(cache=True)
def _element_values_rows(E, A, sgn, K8, thermal, inertia, M8, T8, cM, cC, cK, l, slot, data):
    """saddle_values' element blocks from the row products Z (``_gauss_newton``): one pass per element, summed in
    the reference's order (entry 3 a + i, 3 b + i2): the block cK (l GN + K8 (x) I3) + S8 (x) I3, S8 = cM M8 -
    cK KT8 + cC C8 + cK Kin, goes to its slots as it is formed (no (n, 24, 24) array, no separate scaling passes)."""
    n = E.shape[0]
    rows = A.shape[0]
    Zall = _row_products(E, A)
    positive = _all_positive(sgn)
    Z, ZW, GN = np.empty((rows, 24)), np.empty((rows, 24)), np.empty((24, 24))
    S8 = np.empty((8, 8))
    k = 0
    for j in range(n):
        _gauss_newton(Zall, j, sgn, positive, Z, ZW, GN)
        _s8(j, M8, T8, cM, cC, cK, thermal, inertia, S8)
        for a in range(8):
            for i in range(3):
                ai = 3 * a + i
                for b in range(8):
                    s8 = S8[a, b]
                    k8 = K8[j, a, b]
                    for i2 in range(3):
                        x = l * GN[ai, 3 * b + i2]
                        if i2 == i:
                            x = (x + k8) * cK + s8
                        else:
                            x = x * cK
                        data[slot[k]] += x
                        k += 1


@njit(cache=True)
def _element_values_pairs(E, Pt, K8, thermal, inertia, M8, T8, cM, cC, cK, l, slot, data):
    """``_element_values_rows`` from the pair matrices Pt (``pair_matrices``, ``_pair_blocks``): S8 formed once
    per element (not once per (a, i, b)), each 3 x 3 block once for itself and its transpose."""
    n = E.shape[0]
    Et, T = _pair_products(E, Pt)
    S8 = np.empty((8, 8))
    G3 = np.empty(9)
    for j in range(n):
        _s8(j, M8, T8, cM, cC, cK, thermal, inertia, S8)
        _pair_blocks(Et, T, j, K8, S8, l, cK, slot, data, G3)


@njit(cache=True)
def saddle_values(q, off, l, Kg, K0, A, sgn, thermal, inertia, M8, T8, cM, cC, cK, qh, nb0, lam, H_rows, H_cols,
                  H_vals, form_b, hessian_nonzero, width, G_nonzero, fixed_mass_values, slot, nnz, diag_slots,
                  Pt=None):
    """(values on the saddle pattern, diag S) of assembly._BoomProblem.saddle_values, in one call.

    A: the row matrices at l (update_rows).  Element blocks cK dQ/dq + (cM M8 - cK KT8 + cC C8 + cK Kin) (x) I3, then cM times the fixed mass (hub, tip),
    cK times the constraint Hessian lam . H_k (``hessian_nonzero`` = its basis at the structural non-zeros,
    (nh, m)) and the Jacobian G twice, summed into ``slot`` in the order of the numpy reference's bincount.
    ``Pt``: the pair matrices at l (``pair_matrices``); the Gauss-Newton blocks then come from them
    (``_element_values_pairs``) instead of the row products Z (the same sums in another order: round-off).
    """
    n = T8.shape[1]
    E = np.empty((n, 8, 3))
    _local_nodes(q, off, n, E)
    K8 = _elastic_matrices(E, Kg, K0, l)
    data = np.zeros(nnz)
    if Pt is None:
        _element_values_rows(E, A, sgn, K8, thermal, inertia, M8, T8, cM, cC, cK, l, slot, data)
    else:
        _element_values_pairs(E, Pt, K8, thermal, inertia, M8, T8, cM, cC, cK, l, slot, data)
    k = 576 * n
    for p in range(fixed_mass_values.shape[0]):
        data[slot[k]] += cM * fixed_mass_values[p]
        k += 1
    x, Gx = _constraint_gradient(q, qh, nb0, H_rows, H_cols, H_vals, form_b)
    mc = Gx.shape[0]
    for p in range(hessian_nonzero.shape[0]):
        s = 0.0
        for kk in range(mc):
            s += lam[kk] * hessian_nonzero[p, kk]
        data[slot[k]] += cK * s
        k += 1
    lead = 24 - width
    for rep in range(2):
        for p in range(G_nonzero.shape[0]):
            idx = G_nonzero[p]
            data[slot[k]] += Gx[idx // width, lead + idx % width]
            k += 1
    diag = np.empty(diag_slots.shape[0])
    for p in range(diag_slots.shape[0]):
        diag[p] = data[diag_slots[p]]
    return data, diag


@njit(cache=True)
def thermal_parts(T0, T1, T2, T_ref, E_alpha, xi_T, w_T, PTP, out):
    """out (K, n, 8, 8) <- the parts of KT8 (ancf_beam.AncfBeamElements.thermal_matrix_parts): with the nodal
    temperatures interpolated linearly to the axial points xi_T, tau_j[p, c] = E alpha w_p T_c(xi_p) of element j
    (T_0 - T_ref, T_1, T_2), part k = sum_(p, c) tau_j[p, c] PTP[k, p, c]."""
    K = PTP.shape[0]
    MT = xi_T.size
    n = T0.size - 1
    tau = np.empty((MT, 3))
    for j in range(n):
        for p in range(MT):
            x = xi_T[p]
            w = E_alpha * w_T[p]
            tau[p, 0] = ((1.0 - x) * (T0[j] - T_ref) + x * (T0[j + 1] - T_ref)) * w
            tau[p, 1] = ((1.0 - x) * T1[j] + x * T1[j + 1]) * w
            tau[p, 2] = ((1.0 - x) * T2[j] + x * T2[j + 1]) * w
        for k in range(K):
            for a in range(8):
                for b in range(8):
                    s = 0.0
                    for p in range(MT):
                        for c in range(3):
                            s += tau[p, c] * PTP[k, p, c, a, b]
                    out[k, j, a, b] = s


def warm_up():
    """Compile (first-ever load) or load from numba's cache (later loads) what production calls from Python:
    ``thermal_parts`` (the structural FMU's per-communication-step thermal matrix).  Every other kernel here runs
    inside step_nb's compiled advance (compiled with it) or on the integrator's per-call path (the reference for
    tests and the fallback when the stepper does not apply), where it compiles at its first call and is cached
    on disk like the others: loading them all at every FMU instantiation cost 0.36 s of a 0.9 s warm start."""
    n = 1
    T = np.full(n + 1, 300.0)
    thermal_parts(T, T, T, 290.0, 1.0, np.array([0.5]), np.array([1.0]), np.zeros((3, 1, 3, 8, 8)),
                  np.zeros((3, n, 8, 8)))
