"""numba twin of ``tube_heat.TubeHeat.advance``: one compiled call per communication step.

Self-contained on purpose (imports only math, numpy and numba): ``jit_cache.load`` copies this file to a
content-hashed folder of the user cache and imports it from there, so that numba's on-disk cache (keyed by the
file's path and time stamp) survives the FMU's unpacking to a new folder.  tube_heat.py is the reference and the
fallback; ``advance`` here takes the same decisions with the same floating-point operations in the same order
(the solar load of Eq. 33, the rate jump at the communication point, the consistent rates when the sun switches
on, Wilson-theta sub-steps with Newton on T0 and the linear T1/T2 solve, the sub-step control and the work
budget).  The tridiagonal solves are LAPACK's dgtsv (Gaussian elimination with partial pivoting) written out,
so that they round as scipy's does (tests/test_thermal_compiled.py compares the two paths).

Arguments are packed (each array argument costs the dispatcher microseconds): ``ops`` holds the constant
assembled operators of a model (rows ``OP_*``, built by ``TubeHeat._compiled_operators``), ``buf`` the state in
and out (rows ``B_*``), ``par`` the scalars in and out (``P_*``, ``Q_*``).
"""
import math

import numpy as np
from numba import njit

# tube_heat's constants (tests/test_thermal_compiled.py checks that they are equal)
NEWTON_ATOL = 1e-9
NEWTON_MAX_ITER = 12
NEWTON_MIN_FRACTION = 0.5
STEP_SAFETY = 0.9
STEP_GROW_MAX = 2.0
STEP_SHRINK_MIN = 0.1
NEWTON_FAIL_SHRINK = 0.5
MIN_TIME_STEP = 1e-9
TINY_STEP = 1e-12
LANDING_RTOL = 1e-9

# ops rows, each of length n + 1 (lower and upper diagonals use the first n entries)
OP_CL, OP_CD, OP_CU = 0, 1, 2            # C_T
OP_PL, OP_PD, OP_PU = 3, 4, 5            # K_phi
OP_XL, OP_XD, OP_XU = 6, 7, 8            # K_x times l^2
OP_VL, OP_VD, OP_VU = 9, 10, 11          # K_c times l / l_dot
OP_RAD, OP_RAD4, OP_RAD6, OP_LOAD = 12, 13, 14, 15
OP_RL, OP_RD, OP_RU = 16, 17, 18         # C_T with the Dirichlet row of the root
N_OPS = 19
# buf rows: in X (T0, T1, T2), Xd, the S of the state; out the same, and S at t_end in B_S
B_X, B_XD, B_S = 0, 3, 6
N_BUF = 7
# par: inputs
P_T0, P_TEND, P_L0, P_LD, P_LOLD, P_LDOLD, P_LOAD_ON, P_NEXT, P_MAX_ATTEMPTS = 0, 1, 2, 3, 4, 5, 6, 7, 8
P_THETA, P_TOL, P_T_ON, P_HMAX = 9, 10, 11, 12
P_SUN = 20                               # the sun vector S0: par[20:23]
# par: outputs (P_LOAD_ON and P_NEXT are written back too)
Q_SUBSTEPS, Q_REJECTED, Q_CLAMPED, Q_FAIL_T, Q_FAIL_ERR, Q_FAIL_NEWTON, Q_FAIL_T0MAX = 13, 14, 15, 16, 17, 18, 19
N_PAR = 23
# return codes
OK, BUDGET, SOLVER_FAILED, BAD_RZ = 0, 1, 2, 3



# min/max with the semantics of the reference, NaN included: Python's builtins (the first argument unless the
# second compares smaller / larger) and numpy's reductions (a NaN anywhere makes the result NaN)
@njit(cache=True)
def _py_min(a, b):
    return b if b < a else a


@njit(cache=True)
def _py_max(a, b):
    return b if b > a else a


@njit(cache=True)
def _np_min(m, v):
    """One step of a numpy min reduction (start m = inf)."""
    return v if (v < m or v != v) and m == m else m


@njit(cache=True)
def _np_max(m, v):
    """One step of a numpy max reduction (start m = -inf)."""
    return v if (v > m or v != v) and m == m else m


@njit(cache=True)
def _gtsv(dl, d, du, b):
    """Solve the tridiagonal systems (dl, d, du) x = b[j] for every row j of b, in place (dl, d, du, b are
    overwritten); LAPACK dgtsv's elimination with partial pivoting and its back substitution.  0, or the
    1-based index of a zero pivot."""
    N = d.shape[0]
    nr = b.shape[0]
    for i in range(N - 1):
        if abs(d[i]) >= abs(dl[i]):
            if d[i] != 0.0:
                fact = dl[i] / d[i]
                d[i + 1] = d[i + 1] - fact * du[i]
                for j in range(nr):
                    b[j, i + 1] = b[j, i + 1] - fact * b[j, i]
            else:
                return i + 1
            if i < N - 2:
                dl[i] = 0.0
        else:
            fact = d[i] / dl[i]
            d[i] = dl[i]
            temp = d[i + 1]
            d[i + 1] = du[i] - fact * temp
            if i < N - 2:
                dl[i] = du[i + 1]
                du[i + 1] = -fact * dl[i]
            du[i] = temp
            for j in range(nr):
                temp = b[j, i]
                b[j, i] = b[j, i + 1]
                b[j, i + 1] = temp - fact * b[j, i + 1]
    if d[N - 1] == 0.0:
        return N
    for j in range(nr):
        b[j, N - 1] = b[j, N - 1] / d[N - 1]
        if N > 1:
            b[j, N - 2] = (b[j, N - 2] - du[N - 2] * b[j, N - 1]) / d[N - 2]
        for i in range(N - 3, -1, -1):
            b[j, i] = (b[j, i] - du[i] * b[j, i + 1] - dl[i] * b[j, i + 2]) / d[i]
    return 0


@njit(cache=True)
def _mv(lo, d, up, x, y):
    """y = tridiagonal (lo, d, up) times x, summed as tube_heat._tri_mv does (diagonal, lower, upper)."""
    N = d.shape[0]
    for i in range(N):
        v = d[i] * x[i]
        if i > 0:
            v = v + lo[i - 1] * x[i - 1]
        if i < N - 1:
            v = v + up[i] * x[i + 1]
        y[i] = v


@njit(cache=True)
def _k_lin(ops, l, l_dot, K):
    """K[0..2] = K_x + K_c at element length l and rate l_dot (tube_heat.TubeHeat._K_lin)."""
    a = 1.0 / l ** 2
    b = l_dot / l
    for i in range(ops.shape[1]):
        K[0, i] = a * ops[OP_XL, i] + b * ops[OP_VL, i]
        K[1, i] = a * ops[OP_XD, i] + b * ops[OP_VD, i]
        K[2, i] = a * ops[OP_XU, i] + b * ops[OP_VU, i]


@njit(cache=True)
def _solve_root(ops, rhs, W):
    """rhs <- (C_T with the root's Dirichlet row)^-1 rhs, rows of rhs the right-hand sides."""
    N = ops.shape[1]
    for i in range(N):
        W[0, i] = ops[OP_RL, i]
        W[1, i] = ops[OP_RD, i]
        W[2, i] = ops[OP_RU, i]
    return _gtsv(W[0], W[1], W[2], rhs)


@njit(cache=True)
def _consistent_rates(ops, X, Xd, l, l_dot, R, W):
    """Xd <- the rates that satisfy Eqs. (37), (41), (42) at X (tube_heat.TubeHeat._consistent_rates)."""
    N = ops.shape[1]
    K = W[0:3]
    _k_lin(ops, l, l_dot, K)
    y = W[3]
    K1l, K1d, K1u = W[4], W[5], W[6]
    rhs = W[7:10]
    _mv(K[0], K[1], K[2], X[0], y)
    for i in range(N):
        T0 = X[0, i]
        rad = ops[OP_RAD, i]
        rhs[0, i] = R[i] - y[i] - rad * math.pow(T0, 4.0)
        K1l[i] = K[0, i] + ops[OP_PL, i]
        K1d[i] = K[1, i] + ops[OP_PD, i] + 4.0 * rad * math.pow(T0, 3.0)
        K1u[i] = K[2, i] + ops[OP_PU, i]
    c = 0.5 * math.pi
    _mv(K1l, K1d, K1u, X[1], y)
    for i in range(N):
        rhs[1, i] = c * R[i] - y[i]
    _mv(K1l, K1d, K1u, X[2], y)
    for i in range(N):
        rhs[2, i] = 0.0 - y[i]
    for r in range(3):
        rhs[r, 0] = 0.0
    info = _solve_root(ops, rhs, W[10:13])
    for r in range(3):
        for i in range(N):
            Xd[r, i] = rhs[r, i]
    return info


@njit(cache=True)
def _rate_jump(ops, X, Xd, l_o, ld_o, R_o, l_n, ld_n, R_n, W):
    """Xd += C_T^-1 [dR - dK X], the jump of the consistent rates at a communication point
    (tube_heat.TubeHeat._rate_jump); root column 0."""
    N = ops.shape[1]
    Ko = W[0:3]
    Kn = W[3:6]
    _k_lin(ops, l_o, ld_o, Ko)
    _k_lin(ops, l_n, ld_n, Kn)
    dK = W[6:9]
    for r in range(3):
        for i in range(N):
            dK[r, i] = Kn[r, i] - Ko[r, i]
    rhs = W[9:12]
    y = W[12]
    c = 0.5 * math.pi
    for r in range(3):
        _mv(dK[0], dK[1], dK[2], X[r], y)
        for i in range(N):
            dR = R_n[i] - R_o[i]
            if r == 0:
                v = dR
            elif r == 1:
                v = c * dR
            else:
                v = 0.0
            rhs[r, i] = v - y[i]
        rhs[r, 0] = 0.0
    info = _solve_root(ops, rhs, W[13:16])
    for r in range(3):
        for i in range(N):
            Xd[r, i] = Xd[r, i] + rhs[r, i]
    return info


@njit(cache=True)
def _substep(ops, X, Xd, h, th, l_theta, l_dot, R, X_new, Xd_new, W):
    """One Wilson-theta sub-step of length h (tube_heat.TubeHeat._substep): True with (X_new, Xd_new) at t + h,
    or False if Newton or a solve failed."""
    N = ops.shape[1]
    a = 2.0 / (th * h)
    K = W[0:3]
    _k_lin(ops, l_theta, l_dot, K)
    lo, d, up = K[0], K[1], K[2]
    Cl, Cd, Cu = ops[OP_CL], ops[OP_CD], ops[OP_CU]
    rad, rad4, rad6 = ops[OP_RAD], ops[OP_RAD4], ops[OP_RAD6]
    CXd = W[3:6]
    for r in range(3):
        _mv(Cl, Cd, Cu, Xd[r], CXd[r])
    Jl, Jd_lin, Ju = W[6], W[7], W[8]
    for i in range(N):
        aCl = a * Cl[i]
        Jl[i] = aCl + lo[i]
        Jd_lin[i] = a * Cd[i] + d[i]
        Ju[i] = aCl + up[i]
    Jl[0] = 0.0
    Ju[0] = 0.0
    T0 = X[0]
    base = W[9]
    _mv(lo, d, up, T0, base)
    for i in range(N):
        base[i] = base[i] - CXd[0, i] - R[i]
    D, T = W[10], W[11]
    tmin = math.inf
    t0min = math.inf
    thh = th * h
    for i in range(N):
        D[i] = thh * Xd[0, i]
    D[0] = 0.0
    for i in range(N):
        T[i] = T0[i] + D[i]
        tmin = _np_min(tmin, T[i])
        t0min = _np_min(t0min, T0[i])
    if tmin <= NEWTON_MIN_FRACTION * t0min:
        for i in range(N):
            D[i] = 0.0
            T[i] = T0[i]
    G = W[12]
    Jd = W[13]
    delta = W[14:15]
    sl, sd, su = W[15], W[16], W[17]
    converged = False
    for _ in range(NEWTON_MAX_ITER):
        _mv(Jl, Jd_lin, Ju, D, G)
        for i in range(N):
            T3 = T[i] * T[i] * T[i]
            G[i] = G[i] + base[i] + rad[i] * (T3 * T[i])
            Jd[i] = Jd_lin[i] + rad4[i] * T3
        G[0] = 0.0
        Jd[0] = 1.0
        for i in range(N):
            delta[0, i] = -G[i]
            sl[i] = Jl[i]
            sd[i] = Jd[i]
            su[i] = Ju[i]
        if _gtsv(sl, sd, su, delta) != 0:
            return False
        dv = delta[0]
        dmax = -math.inf
        for i in range(N):
            dmax = _np_max(dmax, abs(dv[i]))
        if not math.isfinite(dmax):
            return False
        s = 1.0
        low = False
        for i in range(N):
            if dv[i] < (NEWTON_MIN_FRACTION - 1.0) * T[i]:
                q = (NEWTON_MIN_FRACTION - 1.0) * T[i] / dv[i]
                s = q if not low else _np_min(s, q)
                low = True
        if low:
            for i in range(N):
                D[i] = D[i] + s * dv[i]
        else:
            for i in range(N):
                D[i] = D[i] + dv[i]
        if s == 1.0:
            done = dmax <= NEWTON_ATOL
            if not done:
                q = -math.inf
                for i in range(N):
                    q = _np_max(q, rad6[i] * (T[i] * T[i]) * (dv[i] * dv[i]) / Jd[i])
                done = q <= 0.1 * NEWTON_ATOL
            if done:
                for i in range(N):
                    T[i] = T0[i] + D[i]
                converged = True
                break
        for i in range(N):
            T[i] = T0[i] + D[i]
    if not converged:
        return False
    # T1, T2 at t_theta: linear, with 4 K_r at the new T0
    K1l, K1d, K1u = W[18], W[19], W[20]
    for i in range(N):
        K1l[i] = lo[i] + ops[OP_PL, i]
        K1d[i] = d[i] + ops[OP_PD, i] + rad4[i] * (T[i] * T[i] * T[i])
        K1u[i] = up[i] + ops[OP_PU, i]
    rhs = W[21:23]
    y = W[23]
    c = 0.5 * math.pi
    for r in range(2):
        _mv(K1l, K1d, K1u, X[r + 1], y)
        for i in range(N):
            rhs[r, i] = CXd[r + 1, i] - y[i]
    for i in range(N):
        rhs[0, i] = rhs[0, i] + c * R[i]
    rhs[0, 0] = 0.0
    rhs[1, 0] = 0.0
    for i in range(N):
        aCl = a * Cl[i]
        sd[i] = a * Cd[i] + K1d[i]
        sl[i] = aCl + K1l[i]
        su[i] = aCl + K1u[i]
    sd[0] = 1.0
    sl[0] = 0.0
    su[0] = 0.0
    if _gtsv(sl, sd, su, rhs) != 0:
        return False
    # back-interpolation from t_theta to t_n + h, all three fields
    f = h / (2.0 * th)
    total = 0.0
    ok = True
    for r in range(3):
        for i in range(N):
            DX = D[i] if r == 0 else rhs[r - 1, i]
            dd = a * DX - 2.0 * Xd[r, i]
            x = X[r, i] + h * Xd[r, i] + f * dd
            X_new[r, i] = x
            Xd_new[r, i] = Xd[r, i] + dd / th
            if r == 0:
                if not x > 0.0:
                    ok = False
            else:
                total += x
    return ok and math.isfinite(total)


@njit(cache=True)
def solar_load(s0, s1, s2, rz, S):
    """S <- the clamped projected flux of Eq. (33) per node, -S0 . rz_k / |rz_k| >= 0; the number of clamped nodes,
    or -1 if an rz is not finite or has zero length (the caller raises tube_heat's error)."""
    clamped = 0
    for k in range(rz.shape[0]):
        x, y, z = rz[k, 0], rz[k, 1], rz[k, 2]
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
            return -1
        norm = math.sqrt(x * x + y * y + z * z)
        if norm == 0.0:
            return -1
        v = -(x * s0 + y * s1 + z * s2) / norm
        if v < 0.0:
            v = 0.0
            clamped += 1
        S[k] = v
    return clamped


@njit(cache=True)
def advance(ops, buf, rz, par):
    """tube_heat.TubeHeat.advance from par[P_T0] to par[P_TEND] with the inputs held; the state in ``buf`` is
    replaced by the state at t_end (buf[B_S] by S at t_end), par[Q_*] and par[P_NEXT], par[P_LOAD_ON] are
    written.  Returns OK, BUDGET (par[Q_FAIL_T]: where), SOLVER_FAILED (par[Q_FAIL_*]) or BAD_RZ; buf is then
    unspecified."""
    N = ops.shape[1]
    n = N - 1
    t0, t_end, L0, Ld = par[P_T0], par[P_TEND], par[P_L0], par[P_LD]
    th, tol, t_on, hmax_cfg = par[P_THETA], par[P_TOL], par[P_T_ON], par[P_HMAX]
    max_attempts = par[P_MAX_ATTEMPTS]
    load_flag = par[P_LOAD_ON]                     # -1: None (rates not yet consistent), 0: False, 1: True
    W = np.empty((24, N))
    V = np.empty((4, N))                           # S_in, R_in, zeros, R_old
    S_in, R_in, zeros = V[0], V[1], V[2]
    clamped = solar_load(par[P_SUN], par[P_SUN + 1], par[P_SUN + 2], rz, S_in)
    if clamped < 0:
        return BAD_RZ
    load = ops[OP_LOAD]
    for i in range(N):
        R_in[i] = load[i] * S_in[i]
        zeros[i] = 0.0
    X = np.empty((3, N))
    Xd = np.empty((3, N))
    for r in range(3):
        for i in range(N):
            X[r, i] = buf[B_X + r, i]
            Xd[r, i] = buf[B_XD + r, i]
    X_new = np.empty((3, N))
    Xd_new = np.empty((3, N))
    h_next = _py_min(par[P_NEXT], hmax_cfg)
    t = t0
    substeps = 0
    rejected = 0
    l_dot = Ld / n
    if load_flag >= 0 and (t0 >= t_on) == (load_flag > 0):
        R_old = V[3]
        for i in range(N):
            R_old[i] = load[i] * buf[B_S, i]
        R_new = R_in if load_flag > 0 else zeros
        jump = Ld != par[P_LDOLD] or L0 != par[P_LOLD]
        for i in range(N):
            if R_new[i] != R_old[i]:
                jump = True
        if jump:
            _rate_jump(ops, X, Xd, par[P_LOLD] / n, par[P_LDOLD] / n, R_old, L0 / n, l_dot, R_new, W)
    h = 0.0
    while t < t_end:
        sun = t >= t_on
        R = R_in if sun else zeros
        if load_flag < 0 or sun != (load_flag > 0):
            _consistent_rates(ops, X, Xd, (L0 + Ld * (t - t0)) / n, l_dot, R, W)
            rate = -math.inf
            for r in range(3):
                for i in range(N):
                    rate = _np_max(rate, abs(Xd[r, i]))
            if rate > 0.0:
                h_next = _py_min(h_next, STEP_SAFETY * tol / rate)
            load_flag = 1.0 if sun else 0.0
        t_stop = t_on if t < t_on < t_end else t_end
        remaining = t_stop - t
        if remaining < TINY_STEP:
            for r in range(3):
                for i in range(N):
                    X[r, i] = X[r, i] + remaining * Xd[r, i]
            t = t_stop
            continue
        landing = False
        while True:
            hmax = _py_min(h_next, hmax_cfg)
            if remaining <= hmax * (1.0 + LANDING_RTOL):
                h = remaining
                landing = True
            elif remaining < 2.0 * hmax:
                h = 0.5 * remaining
                landing = False
            else:
                h = hmax
                landing = False
            if max_attempts >= 0 and substeps + rejected >= max_attempts:
                par[Q_FAIL_T] = t
                return BUDGET
            l_theta = (L0 + Ld * (t + th * h - t0)) / n
            good = False
            if l_theta > 0:
                good = _substep(ops, X, Xd, h, th, l_theta, l_dot, R, X_new, Xd_new, W)
            if not good:
                err = math.inf
                h_next = NEWTON_FAIL_SHRINK * h
            else:
                e1 = -math.inf
                e2 = -math.inf
                for r in range(3):
                    for i in range(N):
                        step = X_new[r, i] - X[r, i]
                        e1 = _np_max(e1, abs(step))
                        e2 = _np_max(e2, abs(step - h * Xd[r, i]))
                err = _py_max(e1, e2) / tol
                if err <= 1.0:
                    h_next = h * _py_min(STEP_GROW_MAX, STEP_SAFETY / err) if err > 0 else h * STEP_GROW_MAX
                    if h < hmax:
                        h_next = _py_max(h_next, hmax)
                    break
                h_next = h * _py_max(STEP_SHRINK_MIN, STEP_SAFETY / err)
            rejected += 1
            if h_next < MIN_TIME_STEP:
                par[Q_FAIL_T] = t
                par[Q_FAIL_ERR] = err
                par[Q_FAIL_NEWTON] = 0.0 if good else 1.0
                m = -math.inf
                for i in range(N):
                    m = _np_max(m, X[0, i])
                par[Q_FAIL_T0MAX] = m
                par[Q_SUBSTEPS] = substeps
                par[Q_REJECTED] = rejected
                return SOLVER_FAILED
        for r in range(3):
            for i in range(N):
                X[r, i] = X_new[r, i]
                Xd[r, i] = Xd_new[r, i]
        t = t_stop if landing else t + h
        substeps += 1
    sun_end = t_end >= t_on
    for r in range(3):
        for i in range(N):
            buf[B_X + r, i] = X[r, i]
            buf[B_XD + r, i] = Xd[r, i]
    for i in range(N):
        buf[B_S, i] = S_in[i] if sun_end else 0.0
    par[P_NEXT] = h_next
    par[P_LOAD_ON] = load_flag
    par[Q_SUBSTEPS] = substeps
    par[Q_REJECTED] = rejected
    par[Q_CLAMPED] = clamped if sun_end else 0
    return OK


def warm_up():
    """Compile ``advance`` (and through it every helper) for the argument types TubeHeat passes: a two-element
    boom, one step with the sun switching on."""
    N = 3
    ops = np.zeros((N_OPS, N))
    ops[OP_CL] = ops[OP_CU] = 1.0
    ops[OP_CD] = 4.0
    ops[OP_RL] = ops[OP_RU] = 1.0
    ops[OP_RD] = 4.0
    ops[OP_RL, 0] = ops[OP_RU, 0] = 0.0
    ops[OP_RD, 0] = 1.0
    ops[OP_RAD] = 1e-9
    ops[OP_RAD4] = 4e-9
    ops[OP_RAD6] = 6e-9
    buf = np.zeros((N_BUF, N))
    buf[B_X] = 290.0
    rz = np.zeros((N, 3))
    rz[:, 2] = 1.0
    par = np.zeros(N_PAR)
    par[P_TEND], par[P_L0], par[P_LOLD] = 0.1, 1.0, 1.0
    par[P_LOAD_ON], par[P_NEXT], par[P_MAX_ATTEMPTS] = -1.0, 1.0, 100.0
    par[P_THETA], par[P_TOL], par[P_T_ON], par[P_HMAX] = 1.4, 0.05, 0.05, 1.0
    par[P_SUN + 2] = -1.0
    advance(ops, buf, rz, par)
