"""The boom's generalized-alpha advance over one communication step as one compiled (numba) call.

``advance`` runs what ``GeneralizedAlpha.advance`` runs for the boom problem of assembly.py, with the same
decisions in the same order: the step controller (``StepController``: fixed steps, or the local-error control with
the lever arms of ``BoomStructure.error_scale``), the Newton predictor (``GeneralizedAlpha._predict``), modified
Newton with the reused, turned LU and its refresh/divergence tests (``_NewtonMonitor``, ``_remaining``,
``_rotation``), the equilibrated banded LU with its backward-error check (saddle_lu_nb) and the residual and
iteration matrix of Eq. 31 (beam_kernels_nb), the length programme (deployment.DeploymentProfile) and the
prescribed spin and hub torque (rigid_hub).  The Python code is the reference: the kernels called here are the
ones tests/test_compiled_kernels.py compares with numpy, tests/test_compiled_advance.py compares this advance
with ``GeneralizedAlpha.advance`` on the same kernels (equal step and iteration counts), and the 10 s section-4
trajectory of tests/test_compiled_kernels.py compares it with the numpy path.  Why one call: from Python each compiled call costs
~3 us and each Newton iteration made a dozen, which with the Python around them was ~95 % of a sub-step.

Loaded through jit_cache as a member of the structural kernel group (``from . import``: beam_kernels_nb and
saddle_lu_nb are its siblings in the content-hashed package).  Arguments are packed (numba's dispatch costs
~0.2 us per argument): ``ip``/``fp`` integer and float parameters indexed by the I_*/F_* constants, ``model``
the constant arrays, ``inputs`` the held inputs, ``tb`` the time buffers, ``cache`` the modified-Newton LU kept
across calls (``cst`` its scalars), ``X`` the state rows X_* and ``sv`` its scalars S_*; ``stats`` receives
the counters ST_*.  compiled_advance.py packs and unpacks them.
"""
import math

import numpy as np
from numba import njit

from . import beam_kernels_nb as bk
from . import saddle_lu_nb as lu

EPS = 2.220446049250313e-16

# ---- integer parameters
I_N, I_OFF, I_NC, I_M, I_TIP0, I_HUB, I_THERMAL, I_MOVING, I_MAXIT, I_WIDTH, I_NNZ = range(11)
I_REFRESH, I_REFRESH_AFTER = 11, 12
I_SIZE = 13
HUB_CLAMPED, HUB_FREE, HUB_SPIN = 0, 1, 2
# ---- float parameters
(F_AM, F_AF, F_BETA, F_GAMMA, F_TOL, F_FORCE_TOL, F_TIP_MASS, F_HEIGHT, F_SPIN_RATE, F_L0, F_SPEED, F_FINAL,
 F_ACCEL, F_T1, F_T2, F_T3, F_V, F_LINEAR_TOL, F_REFRESH_COST) = range(19)
F_SIZE = 19
# ---- state rows and scalars
X_Q, X_V, X_A, X_ACC, X_DQ_LAST, X_DQ_PREV = range(6)
X_ROWS = 6
S_T, S_H_LAST, S_H_PREV, S_H_NEXT, S_HAS_LAST, S_HAS_PREV, S_HAS_JERK = range(7)
S_SIZE = 7
# ---- the LU cache's scalars, the time buffers' key
C_VALID, C_H, C_PENDING, C_ALWAYS, C_HAS_FRAME, C_EXCESS = range(6)   # C_EXCESS: _refresh_due's account
C_SIZE = 6
T_VALID, T_L, T_LD, T_LDD, T_ROWS_VALID, T_ROWS_L, T_PAIRS_VALID, T_PAIRS_L = range(8)
T_SIZE = 8
# ---- model arrays appended after the 28 of the first layout (an older step_nb reads the ones it knows)
M_GROUPS = 28                   # _BoomProblem.rotating_groups: the frame each rotating triple turns with
M_CONSTRAINT_NZ = 29            # bk.constraint_nonzeros: the constraint gradient's nonzero structure
M_PAIRS = 30                    # the pair matrices at the l of key[T_PAIRS_L] (a buffer, written by _build)
# ---- statistics and the outcome
(ST_STATUS, ST_STEPS, ST_REJECTED, ST_ERROR_REJECTED, ST_ITERATIONS, ST_FACTORIZATIONS, ST_MAX_PHI, ST_MIN_STEP,
 ST_MAX_STEP, ST_MAX_ERROR, ST_FAIL_T, ST_FAIL_H, ST_REASON, ST_R_K, ST_R_INC, ST_R_RES, ST_R_PHI, ST_R_THETA,
 ST_R_VALUE, ST_ERR) = range(20)
ST_SIZE = 20
OK, NEWTON_FAILED, ERROR_FAILED, BUDGET = 0, 1, 2, 3                        # ST_STATUS
# one step attempt's outcome (_attempt's info)
N_ITERATIONS, N_REASON, N_INCREMENT, N_RESIDUAL, N_PHI, N_THETA, N_VALUE, N_BUILDS = range(8)
N_SIZE = 8
R_NONE, R_EXHAUSTED, R_NONFINITE, R_DIVERGES, R_SINGULAR, R_ILLCONDITIONED = range(6)   # ST_REASON

# StepController and GeneralizedAlpha constants (the same values; compiled_advance checks they agree)
SLACK, SAFETY, GROW_MAX, GROW_MIN, KEEP, SHRINK_MIN, SHRINK_MAX = 1e-9, 0.8, 2.0, 1.25, 0.9, 0.2, 0.7
ERROR_EXPONENT = -1.0 / 3.0
THETA_DIVERGE, ROUNDOFF_FACTOR, NOISE_FACTOR, NOISE_TOL_FRACTION = 2.0, 10.0, 100.0, 1e-2
EXTRAPOLATE_MIN_DALPHA, ROTATION_NEGLIGIBLE, H_RELATIVE_MATCH = 0.05, 1e-12, 1e-9
REFRESH_BASE = 2
DIAG_FLOOR = 1e-300


# ---------------------------------------------------------------------------------------------------------------
@njit(cache=True)
def _length(fp, t):
    """(L, L_dot, L_ddot) at t: deployment.DeploymentProfile.__call__ (phases t1, t2, t3 and v from Python)."""
    L0 = fp[F_L0]
    speed = fp[F_SPEED]
    a = fp[F_ACCEL]
    moving = speed != 0.0 and fp[F_FINAL] != L0
    if not moving or t <= 0.0:
        rate = 0.0
        if moving and t == 0.0 and a == 0.0:
            rate = speed
        acc = a * np.sign(speed) if moving and t == 0.0 else 0.0
        return L0, rate, acc
    s = np.sign(speed)
    t1, t2, t3, v = fp[F_T1], fp[F_T2], fp[F_T3], fp[F_V]
    if t >= t3:
        return fp[F_FINAL], 0.0, 0.0
    if t < t1:
        return L0 + s * 0.5 * a * t ** 2, s * a * t, s * a
    d1 = 0.5 * a * t1 ** 2
    if t < t2:
        return L0 + s * (d1 + v * (t - t1)), s * v, 0.0
    tau = t - t2
    d2 = d1 + v * (t2 - t1)
    return L0 + s * (d2 + v * tau - 0.5 * a * tau ** 2), s * (v - a * tau), -s * a


@njit(cache=True)
def _at(ip, fp, model, inputs, tb, t):
    """(l, inertia) at t, the time buffers refreshed when (l, l_dot, l_ddot) changed (assembly._CompiledPath.at)."""
    Kg_parts, K0_parts, S_sec, l_power, Mxi, phipsi, phiddot = model[0], model[1], model[2], model[3], model[4], \
        model[5], model[6]
    KT_parts = inputs[0]
    Kg, K0, M8, T8, F, A, key = tb
    n = ip[I_N]
    L, L_d, L_dd = _length(fp, t)
    l, l_d, l_dd = L / n, L_d / n, L_dd / n
    inertia = ip[I_MOVING] != 0 and not (l_d == 0.0 and l_dd == 0.0)
    if key[T_VALID] == 0.0 or key[T_L] != l or key[T_LD] != l_d or key[T_LDD] != l_dd:
        bk.update_time(Kg_parts, K0_parts, l, l_d / l, l_dd / l, inertia, S_sec, l_power, Mxi, phipsi, phiddot,
                       ip[I_THERMAL] != 0, KT_parts, Kg, K0, M8, T8, F)
        key[T_VALID] = 1.0
        key[T_L] = l
        key[T_LD] = l_d
        key[T_LDD] = l_dd
    return l, inertia


@njit(cache=True)
def _rows(model, tb, l):
    """The row matrices A at l (assembly._CompiledPath.rows), rebuilt only when l changed."""
    A = tb[5]
    key = tb[6]
    if key[T_ROWS_VALID] == 0.0 or key[T_ROWS_L] != l:
        bk.update_rows(model[7], l, A)
        key[T_ROWS_VALID] = 1.0
        key[T_ROWS_L] = l
    return A


@njit(cache=True)
def _hub(ip, fp, model, q, t):
    """Hub coordinates qh (12,) at (q, t): q[:12] (free), the default placement (clamped) or the prescribed
    spin about Z at fp[F_SPIN_RATE] (rigid_hub.prescribed_spin)."""
    qh0 = model[9]
    if ip[I_HUB] == HUB_FREE:
        return q[:12]
    if ip[I_HUB] == HUB_CLAMPED:
        return qh0
    qh = qh0.copy()
    c = np.cos(fp[F_SPIN_RATE] * t)
    s = np.sin(fp[F_SPIN_RATE] * t)
    qh[6], qh[7], qh[8] = c, s, 0.0
    qh[9], qh[10], qh[11] = -s, c, 0.0
    return qh


@njit(cache=True)
def _hub_frame(ip, fp, model, q, t, out):
    """The hub frame [u, v, (r_j - r_i)/L-bar] (3 x 3) into out (_BoomProblem.rotation; for a clamped hub its fixed
    placement's)."""
    qh = _hub(ip, fp, model, q, t)
    L = fp[F_HEIGHT]
    for i in range(3):
        out[i, 0] = qh[6 + i]
        out[i, 1] = qh[9 + i]
        out[i, 2] = (qh[3 + i] - qh[i]) / L


@njit(cache=True)
def _frames(ip, fp, model, q, t, out):
    """_BoomProblem.frames into out (1 + nodes, 3, 3): the hub frame [u, v, (r_j - r_i)/L-bar] (the identity for
    a clamped hub), then every node's triad [r_x, r_y, r_z]."""
    if ip[I_HUB] == HUB_CLAMPED:
        for i in range(3):
            for j in range(3):
                out[0, i, j] = 1.0 if i == j else 0.0
    else:
        _hub_frame(ip, fp, model, q, t, out[0])
    off = ip[I_OFF]
    for j in range(out.shape[0] - 1):
        base = off + 12 * j
        for c in range(3):
            for i in range(3):
                out[1 + j, i, c] = q[base + 3 * (c + 1) + i]


@njit(cache=True)
def _invert3(F, out):
    """out = F^-1 (3 x 3) by cofactors."""
    c00 = F[1, 1] * F[2, 2] - F[1, 2] * F[2, 1]
    c01 = F[1, 2] * F[2, 0] - F[1, 0] * F[2, 2]
    c02 = F[1, 0] * F[2, 1] - F[1, 1] * F[2, 0]
    det = F[0, 0] * c00 + F[0, 1] * c01 + F[0, 2] * c02
    d = 1.0 / det
    out[0, 0] = c00 * d
    out[1, 0] = c01 * d
    out[2, 0] = c02 * d
    out[0, 1] = (F[0, 2] * F[2, 1] - F[0, 1] * F[2, 2]) * d
    out[1, 1] = (F[0, 0] * F[2, 2] - F[0, 2] * F[2, 0]) * d
    out[2, 1] = (F[0, 1] * F[2, 0] - F[0, 0] * F[2, 1]) * d
    out[0, 2] = (F[0, 1] * F[1, 2] - F[0, 2] * F[1, 1]) * d
    out[1, 2] = (F[0, 2] * F[1, 0] - F[0, 0] * F[1, 2]) * d
    out[2, 2] = (F[0, 0] * F[1, 1] - F[0, 1] * F[1, 0]) * d


@njit(cache=True)
def _hub_torque(q, tau, L, f):
    """f[:12] -= rigid_hub.torque_generalized_force(q[:12], tau, L) (no arrays: 0.2 us were three allocations)."""
    w0, w1, w2 = (q[3] - q[0]) / L, (q[4] - q[1]) / L, (q[5] - q[2]) / L
    x = 0.5 * (tau[1] * w2 - tau[2] * w1)
    y = 0.5 * (tau[2] * w0 - tau[0] * w2)
    z = 0.5 * (tau[0] * w1 - tau[1] * w0)
    f[0] -= -x / L
    f[1] -= -y / L
    f[2] -= -z / L
    f[3] -= x / L
    f[4] -= y / L
    f[5] -= z / L
    for o in (6, 9):
        g0, g1, g2 = q[o], q[o + 1], q[o + 2]
        f[o] -= 0.5 * (tau[1] * g2 - tau[2] * g1)
        f[o + 1] -= 0.5 * (tau[2] * g0 - tau[0] * g2)
        f[o + 2] -= 0.5 * (tau[0] * g1 - tau[1] * g0)


@njit(cache=True)
def _residual_parts(ip, fp, model, inputs, tb, q, v, a, lam, t, l, inertia, f, Phi, cf, Ma, work):
    """(f, Phi, Phi_q^T lam, M a) at t into the given arrays: _BoomProblem.forces / constraint_residual /
    mass_product (compiled), bit for bit as the per-call kernels give them, the constraints on the gradient's
    nonzeros only (bk.constraint_residual_nz); work = beam_forces_into's arrays (_residual_work)."""
    Kg, K0, M8, T8 = tb[0], tb[1], tb[2], tb[3]
    tip_force, hub_torque, torque_on = inputs[1], inputs[2], inputs[3][0] != 0.0
    off = ip[I_OFF]
    bk.beam_forces_into(q, v, off, l, Kg, K0, ip[I_THERMAL] != 0, inertia, T8, ip[I_TIP0], tip_force, f, work)
    if ip[I_HUB] == HUB_FREE and torque_on:
        _hub_torque(q, hub_torque, fp[F_HEIGHT], f)
    qh = _hub(ip, fp, model, q, t)
    bk.constraint_residual_nz(q, qh, off, lam, model[M_CONSTRAINT_NZ], model[14], ip[I_WIDTH], Phi, cf)
    bk.mass_product_into(a, off, ip[I_N], M8, ip[I_HUB] == HUB_FREE, model[8], ip[I_TIP0], fp[F_TIP_MASS], Ma)


@njit(cache=True)
def _residual_work(ip, m):
    """The work arrays of _residual_parts (allocated once per step attempt, not per iteration)."""
    n = ip[I_N]
    return np.empty((n, 8, 3)), np.empty((n, 28)), np.empty((n, 36)), np.empty((n, 8, 8))


@njit(cache=True)
def _build(ip, fp, model, inputs, tb, cache, cst, q, v, lam, t, h, l, inertia):
    """GeneralizedAlpha._build on the banded compiled path: the scaled iteration matrix at (q, v, lam, t), its
    equilibrated LU into the cache, the frame for the turned reuse; returns LAPACK's info (> 0: singular)."""
    Kg, K0, M8, T8 = tb[0], tb[1], tb[2], tb[3]
    sgn, H_rows, H_cols, H_vals, form_b = model[15], model[10], model[11], model[12], model[13]
    hessian_nonzero, G_nonzero, fixed_mass, slot, diag_slots, lay = model[16], model[17], model[18], model[19], \
        model[20], model[21]
    LU, piv, d, fl, floor_unit, frame = cache
    am, af, beta, gamma = fp[F_AM], fp[F_AF], fp[F_BETA], fp[F_GAMMA]
    s = beta * h * h
    cM = (1.0 - am) / (1.0 - af) / (beta * h * h) * s
    cC = gamma / (beta * h) * s
    A = _rows(model, tb, l)
    Pt = model[M_PAIRS]                       # the tangent's Gauss-Newton part from the pair matrices at l,
    key = tb[6]                               # formed again only when l changed (as the row matrices)
    if key[T_PAIRS_VALID] == 0.0 or key[T_PAIRS_L] != l:
        bk.pair_matrices(model[27], l, Pt)
        key[T_PAIRS_VALID] = 1.0
        key[T_PAIRS_L] = l
    qh = _hub(ip, fp, model, q, t)
    off = ip[I_OFF]
    values, diag_S = bk.saddle_values(q, off, l, Kg, K0, A, sgn, ip[I_THERMAL] != 0, inertia, M8, T8, cM, cC, s, qh,
                                      off, lam, H_rows, H_cols, H_vals, form_b, hessian_nonzero, ip[I_WIDTH],
                                      G_nonzero, fixed_mass, slot, ip[I_NNZ], diag_slots, Pt)
    coef = ROUNDOFF_FACTOR * EPS / (beta * h * h)
    info = lu.factor_into(values, diag_S, lay, True, coef, beta * h * h / s, fp[F_LINEAR_TOL], LU, piv, d, fl,
                          floor_unit)
    cst[C_VALID] = 0.0
    cst[C_EXCESS] = 0.0                       # _refresh_due's account starts with each new matrix, as in _build's twin
    if info > 0:
        return info
    cst[C_VALID] = 1.0
    cst[C_H] = h
    cst[C_PENDING] = 1.0                      # _SolveCheck: the first solve with a new LU is checked
    cst[C_ALWAYS] = 0.0
    now = np.empty(frame.shape)              # the frames at the evaluation point, kept inverted for _rotation
    _frames(ip, fp, model, q, t, now)
    for g in range(frame.shape[0]):
        _invert3(now[g], frame[g])
    cst[C_HAS_FRAME] = 1.0
    return 0


@njit(cache=True)
def _rotation(ip, fp, model, cache, cst, q, t, rot):
    """GeneralizedAlpha._rotation: per rotating triple k, rot[k] = F_g(q, t) F_g^-1 of its group g (the inverted
    frames of the build in cache[5]); False if there are no frames or every turn is negligible."""
    if cst[C_HAS_FRAME] == 0.0:
        return False
    inv = cache[5]
    groups = model[M_GROUPS]
    G = inv.shape[0]
    now = np.empty((G, 3, 3))
    _frames(ip, fp, model, q, t, now)
    R = np.empty((G, 3, 3))
    big = 0.0
    for g in range(G):
        for i in range(3):
            for j in range(3):
                s = 0.0
                for k in range(3):
                    s += now[g, i, k] * inv[g, k, j]
                R[g, i, j] = s
                e = abs(s - (1.0 if i == j else 0.0))
                if e > big:
                    big = e
    for k in range(groups.size):
        g = groups[k]
        for i in range(3):
            for j in range(3):
                rot[k, i, j] = R[g, i, j]
    return big > ROTATION_NEGLIGIBLE


@njit(cache=True)
def _solve(model, cache, cst, R, dx, turn, rot, scale, weighted):
    """_BandedFactorization.solve_turned with the cached LU: returns (status, dnorm); status 2 = ill-conditioned."""
    LU, piv, d, fl, floor_unit, frame = cache
    flags = lu.CHECK if (cst[C_PENDING] != 0.0 or cst[C_ALWAYS] != 0.0) else 0
    if turn:
        flags |= lu.TURN
    if weighted:
        flags |= lu.WEIGHTED
    status, err, dnorm = lu.solve(LU, piv, model[21], fl, R, dx, model[22], rot, scale, flags)
    if status == 2:
        return status, dnorm, err
    if cst[C_PENDING] != 0.0:
        cst[C_PENDING] = 0.0
        cst[C_ALWAYS] = 1.0 if status == 1 else 0.0
    return status, dnorm, err


@njit(cache=True)
def _fresh_solve(ip, fp, model, inputs, tb, cache, cst, q, v, lam, t, h, l, inertia, R, dx, rot, scale, weighted):
    """A new iteration matrix at the iterate (``_build``) and the solve with it: (reason, value, dnorm) with
    reason R_NONE, or R_SINGULAR (value: the zero pivot's index) or R_ILLCONDITIONED (value: the backward error)."""
    pivot = _build(ip, fp, model, inputs, tb, cache, cst, q, v, lam, t, h, l, inertia)
    if pivot > 0:
        return R_SINGULAR, float(pivot - 1), 0.0
    status, dnorm, err = _solve(model, cache, cst, R, dx, False, rot, scale, weighted)
    if status == 2:
        return R_ILLCONDITIONED, err, dnorm
    return R_NONE, 0.0, dnorm


@njit(cache=True)
def _remaining(theta, dnorm, target, res_ratio, res, k, max_iterations):
    """GeneralizedAlpha._remaining: further iterations predicted at linear contraction."""
    if theta >= 1.0:
        return np.inf
    need = 0.0
    if 0.0 < theta < 1.0 and dnorm * theta / (1.0 - theta) > target:
        need = math.log(target * (1.0 - theta) / (theta * dnorm)) / math.log(theta)
    if res > 1.0 and res_ratio == res_ratio:
        need = max(need, math.log(1.0 / res) / math.log(res_ratio) if res_ratio < 1.0 else np.inf)
    if k + need > max_iterations - 1:
        return np.inf
    return need


@njit(cache=True)
def _refresh_due(need, k, excess, refresh, cost):
    """GeneralizedAlpha._refresh_due: more than ``refresh`` further iterations are predicted, and the iterations
    beyond REFRESH_BASE per step that the reused matrix has cost since it was built (``excess``), with this step's
    predicted ones, exceed ``cost`` (a build, in iterations)."""
    return need > refresh and excess + max(0.0, k + 1.0 + need - REFRESH_BASE) > cost


@njit(cache=True)
def _attempt(ip, fp, model, inputs, tb, cache, cst, X, lam0, jerk, sv, t1, scale, weighted, Y, lam, info):
    """One step sv[S_T] -> t1 (GeneralizedAlpha._step_to + _step_compiled + _finish): the new state into Y and
    lam; info[N_*]: its Newton iterations, the failure's reason and figures, the matrices built.  Returns True if
    Newton converged."""
    nc = ip[I_NC]
    am, af, beta, gamma = fp[F_AM], fp[F_AF], fp[F_BETA], fp[F_GAMMA]
    t0 = sv[S_T]
    h = t1 - t0
    q0, v0, a0, dq_last, dq_prev = X[X_Q], X[X_V], X[X_A], X[X_DQ_LAST], X[X_DQ_PREV]
    acc0 = X[X_ACC]
    if sv[S_HAS_JERK] != 0.0:                  # acc_0 = a_0 + (alpha_m - alpha_f) h jerk (AlphaState.jerk)
        acc0 = np.empty(nc)
        for i in range(nc):
            acc0[i] = a0[i] + (am - af) * h * jerk[i]
    bh2 = beta * h * h
    s = bh2
    a_coef = (1.0 - am) / (1.0 - af)
    inv_bh2, hg, inv_s = 1.0 / bh2, h * gamma, 1.0 / s
    h_last, h_prev = sv[S_H_LAST], sv[S_H_PREV]
    W = np.empty((lu.W_ROWS, nc))
    history = sv[S_HAS_PREV] != 0.0 and h_last > 0.0 and h_prev > 0.0
    coefs = np.array([h, h_last, h_prev, beta, gamma, am, af, bh2, inv_bh2, hg, a_coef])
    qmax = lu.start(W, q0, v0, acc0, a0, dq_last, dq_prev, coefs, history)
    q, v, a = W[lu.W_Q], W[lu.W_V], W[lu.W_A]
    if not history:
        # GeneralizedAlpha._predict before two steps exist: per coordinate the O(h^3) extrapolation where it
        # agrees with the secant step, else no motion
        QB = W[lu.W_QB]
        has_last = sv[S_HAS_LAST] != 0.0 and h_last > 0.0
        ext_on = abs(am - af) >= EXTRAPOLATE_MIN_DALPHA
        qmax = 0.0
        for i in range(nc):
            dq_sec = (h / h_last) * dq_last[i] if has_last else h * v0[i]
            a1 = a0[i] + (acc0[i] - a0[i]) / (am - af) if ext_on else a0[i]
            ext = ((1.0 - af) * a1 + af * a0[i] - am * acc0[i]) / (1.0 - am)
            dq_ext = h * h * beta * ext + h * v0[i] + h * h * (0.5 - beta) * acc0[i]
            dq = dq_ext if abs(dq_ext - dq_sec) <= abs(dq_sec) else 0.0
            pred = (dq - h * v0[i] - h * h * (0.5 - beta) * acc0[i]) / (h * h * beta)
            q[i] = QB[i] + bh2 * pred
            if abs(q[i]) > qmax or q[i] != q[i]:
                qmax = abs(q[i])
        lu.iterate(W, inv_bh2, hg, a_coef)
    for k in range(lam0.size):
        lam[k] = lam0[k]
    l, inertia = _at(ip, fp, model, inputs, tb, t1)
    have = cst[C_VALID] != 0.0 and abs(cst[C_H] - h) <= H_RELATIVE_MATCH * h
    built_at = -1
    rot = np.empty((model[22].shape[0], 3, 3))  # per rotating triple (_rotation)
    turn = _rotation(ip, fp, model, cache, cst, q, t1, rot) if have else False
    floor_unit = cache[4]
    R = np.empty(nc + lam.size)
    dx = np.empty(nc + lam.size)
    f, cf, Ma, Phi = np.empty(nc), np.empty(nc), np.empty(nc), np.empty(lam.size)
    work = _residual_work(ip, lam.size)
    # _NewtonMonitor
    qscale = 1.0 + qmax
    tol = fp[F_TOL]
    tol_q = tol * qscale
    noise = max(NOISE_FACTOR * EPS, NOISE_TOL_FRACTION * tol) * qscale
    has_dq_prev = False
    dq_prev_n = 0.0
    theta = np.nan
    res_ratio = np.nan
    inc = np.inf
    residual_norm = np.inf
    converged = False
    reason = R_NONE
    value = 0.0
    builds = 0
    maxit = ip[I_MAXIT]
    none = np.zeros(0)
    weighted_scale = scale if weighted else none
    k = 0
    for k in range(maxit + 1):
        _residual_parts(ip, fp, model, inputs, tb, q, v, a, lam, t1, l, inertia, f, Phi, cf, Ma, work)
        phi_norm, F, res, _ = lu.residual(Ma, f, cf, Phi, floor_unit if have else none, R, s,
                                               fp[F_FORCE_TOL], qscale)
        if have:
            if not (F < np.inf and phi_norm < np.inf):
                reason = R_NONFINITE
                break
            res_ratio = res / residual_norm if 0.0 < residual_norm < np.inf else np.nan
            residual_norm = res
            info[N_PHI] = phi_norm
            if k > 0 and inc <= tol and res <= 1.0 and phi_norm <= tol_q:
                converged = True
                break
        if k == maxit:
            reason = R_EXHAUSTED
            info[N_PHI] = phi_norm
            break
        if not have:
            reason, value, dnorm = _fresh_solve(ip, fp, model, inputs, tb, cache, cst, q, v, lam, t1, h, l, inertia,
                                                R, dx, rot, weighted_scale, weighted)
            if reason != R_NONE:
                break
            have = True
            built_at = k
            turn = False
            builds += 1
        else:
            status, dnorm, err = _solve(model, cache, cst, R, dx, turn, rot, weighted_scale, weighted)
            if status == 2:
                reason = R_ILLCONDITIONED
                value = err
                break
        if has_dq_prev:
            th = dnorm / dq_prev_n if dq_prev_n > 0.0 else 0.0
            small = dnorm <= tol_q
            if built_at != k and _refresh_due(_remaining(np.nan if small else th, dnorm, tol_q, res_ratio,
                                                         residual_norm, k, maxit), k, cst[C_EXCESS], ip[I_REFRESH],
                                              fp[F_REFRESH_COST]):
                # the reused matrix contracts too slowly: re-evaluate at the current iterate and redo the solve
                reason, value, dnorm = _fresh_solve(ip, fp, model, inputs, tb, cache, cst, q, v, lam, t1, h, l,
                                                    inertia, R, dx, rot, weighted_scale, weighted)
                if reason != R_NONE:
                    break
                built_at = k
                turn = False
                builds += 1
                th = dnorm / dq_prev_n if dq_prev_n > 0.0 else 0.0
                small = dnorm <= tol_q
            theta = th
            if theta > THETA_DIVERGE and not small and not res_ratio < 1.0:
                reason = R_DIVERGES
                break
        # _NewtonMonitor.increment
        if theta != theta or dnorm <= noise:
            eta = 1.0
        elif theta < 1.0:
            eta = theta / (1.0 - theta)
        else:
            eta = np.inf
        inc = eta * dnorm / qscale
        dq_prev_n = dnorm
        has_dq_prev = True
        lu.update(W, lam, dx, inv_s, inv_bh2, hg, a_coef)
    info[N_ITERATIONS] = k
    info[N_REASON] = reason
    info[N_INCREMENT] = inc
    info[N_RESIDUAL] = residual_norm
    info[N_THETA] = theta
    info[N_VALUE] = value
    info[N_BUILDS] = builds
    if not converged:
        cst[C_VALID] = 0.0                      # _finish: a failed step drops the matrix
        return False
    if k > ip[I_REFRESH_AFTER]:
        cst[C_VALID] = 0.0                      # slow convergence: the next step starts with a fresh matrix
    cst[C_EXCESS] += max(0, k - REFRESH_BASE)
    acc = W[lu.W_ACC]
    for i in range(nc):
        Y[X_Q, i] = q[i]
        Y[X_V, i] = v[i]
        Y[X_A, i] = a[i]
        Y[X_ACC, i] = acc[i]
        Y[X_DQ_LAST, i] = q[i] - q0[i]
        Y[X_DQ_PREV, i] = dq_last[i]
    return True


@njit(cache=True)
def _error_scale(ip, fp, model, t, out):
    """BoomStructure.error_scale(t) into out: fixed + (4 l(t) / 27) slope."""
    fixed, slope = model[23], model[24]
    c = 4.0 * (_length(fp, t)[0] / ip[I_N]) / 27.0
    for i in range(out.size):
        out[i] = fixed[i] + c * slope[i]


@njit(cache=True)
def advance(ip, fp, model, inputs, tb, cache, cst, X, lam_x, jerk, sv, t_end, h, h_min, tolerance, max_attempts,
            stats):
    """GeneralizedAlpha.advance from the state (X, lam_x, sv) to t_end with steps <= h (``tolerance`` > 0:
    adaptive with the lever arms; <= 0: fixed steps); the state is updated in place when stats[ST_STATUS] is OK.
    max_attempts < 0: no work budget.  On a failure the state is left as it was at the call."""
    nc = ip[I_NC]
    m = lam_x.size
    adaptive = tolerance > 0.0
    h_next = sv[S_H_NEXT]
    h_cur = min(h, h_next) if adaptive and h_next > 0.0 else h
    err_coef = fp[F_BETA] + 0.5 * (fp[F_AM] - fp[F_AF]) - 1.0 / 6.0
    Xc = X.copy()
    lam_c = lam_x.copy()
    svc = sv.copy()
    Y = np.empty_like(X)
    lam_y = np.empty(m)
    scale = np.ones(nc)
    info = np.zeros(N_SIZE)
    for i in range(ST_SIZE):
        stats[i] = 0.0
    stats[ST_MIN_STEP] = np.inf
    status = OK
    while True:
        t = svc[S_T]
        remaining = t_end - t
        if remaining <= SLACK * h:
            if t != t_end:
                svc[S_T] = t_end      # round-off remainder: relabel the time instead of a degenerate step
            break
        if adaptive:
            t_next = t + remaining / np.ceil(remaining / h_cur * (1.0 - SLACK))
            if t_end - t_next <= SLACK * h:
                t_next = t_end
        elif remaining <= h_cur * (1.0 + SLACK):
            t_next = t_end
        elif remaining < 2.0 * h_cur:
            t_next = t + 0.5 * remaining
        else:
            t_next = t + h_cur
        h_try = t_next - t
        if max_attempts >= 0 and stats[ST_STEPS] + stats[ST_REJECTED] >= max_attempts:
            status = BUDGET
            stats[ST_FAIL_T] = t
            stats[ST_FAIL_H] = h_try
            break
        if adaptive:
            _error_scale(ip, fp, model, t_next, scale)
        ok = _attempt(ip, fp, model, inputs, tb, cache, cst, Xc, lam_c, jerk, svc, t_next, scale, adaptive, Y,
                      lam_y, info)
        stats[ST_FACTORIZATIONS] += info[N_BUILDS]
        if not ok:
            stats[ST_REJECTED] += 1
            stats[ST_ITERATIONS] += info[N_ITERATIONS]
            stats[ST_REASON] = info[N_REASON]
            stats[ST_R_K] = info[N_ITERATIONS]
            stats[ST_R_INC] = info[N_INCREMENT]
            stats[ST_R_RES] = info[N_RESIDUAL]
            stats[ST_R_PHI] = info[N_PHI]
            stats[ST_R_THETA] = info[N_THETA]
            stats[ST_R_VALUE] = info[N_VALUE]
            if 0.5 * h_try < h_min * (1.0 - SLACK):
                status = NEWTON_FAILED
                stats[ST_FAIL_T] = t
                stats[ST_FAIL_H] = h_try
                break
            h_cur = 0.5 * h_try
            continue
        err = 0.0
        if adaptive:
            e = 0.0
            coef = err_coef * h_try * h_try
            for i in range(nc):
                x = abs(coef * (Y[X_ACC, i] - Xc[X_ACC, i])) * scale[i]
                if x > e or x != x:
                    e = x
            err = e / tolerance
            if err > 1.0:
                stats[ST_REJECTED] += 1
                stats[ST_ERROR_REJECTED] += 1
                stats[ST_ITERATIONS] += info[N_ITERATIONS]
                fac = SAFETY * err ** ERROR_EXPONENT if err > 0.0 else GROW_MAX
                h_new = h_try * max(SHRINK_MIN, min(fac, SHRINK_MAX))
                if h_new < h_min * (1.0 - SLACK):
                    status = ERROR_FAILED
                    stats[ST_FAIL_T] = t
                    stats[ST_FAIL_H] = h_try
                    stats[ST_ERR] = err
                    break
                h_cur = h_new
                continue
            stats[ST_MAX_ERROR] = max(stats[ST_MAX_ERROR], err)
        # StepController.accepted
        if not adaptive:
            h_cur = min(h, 2.0 * h_cur)
        else:
            h_allow = h_try * (SAFETY * err ** ERROR_EXPONENT if err > 0.0 else GROW_MAX)
            if h_allow < KEEP * h_cur:
                h_cur = h_allow
            else:
                candidate = min(h, h_allow, GROW_MAX * h_try)
                if candidate >= GROW_MIN * h_cur:
                    h_cur = candidate
        # the accepted state: Y, lam_y; the step before it becomes the predictor's older history
        svc[S_HAS_PREV] = svc[S_HAS_LAST]
        svc[S_H_PREV] = svc[S_H_LAST]
        svc[S_HAS_LAST] = 1.0
        svc[S_H_LAST] = h_try
        svc[S_T] = t_next
        svc[S_HAS_JERK] = 0.0
        svc[S_H_NEXT] = 0.0
        Xc, Y = Y, Xc
        lam_c, lam_y = lam_y, lam_c
        stats[ST_STEPS] += 1
        stats[ST_ITERATIONS] += info[N_ITERATIONS]
        stats[ST_MAX_PHI] = max(stats[ST_MAX_PHI], info[N_PHI])
        stats[ST_MIN_STEP] = min(stats[ST_MIN_STEP], h_try)
        stats[ST_MAX_STEP] = max(stats[ST_MAX_STEP], h_try)
    stats[ST_STATUS] = status
    if status != OK:
        return
    if adaptive:
        svc[S_H_NEXT] = h_cur
    for r in range(X.shape[0]):
        for i in range(nc):
            X[r, i] = Xc[r, i]
    for k in range(m):
        lam_x[k] = lam_c[k]
    for i in range(S_SIZE):
        sv[i] = svc[i]


# ---- outputs of a state (BoomStructure.outputs' scalars)
(O_TIP_Y, O_TIP_Z, O_ANGLE_UNSIGNED, O_ANGLE_PLANAR, O_SPIN_RATE, O_LENGTH, O_LENGTH_RATE, O_KINETIC, O_STRAIN,
 O_PHI) = range(10)
O_SIZE = 10


@njit(cache=True)
def outputs(ip, fp, model, inputs, tb, q, v, t, out):
    """BoomStructure.outputs' scalars at (q, v, t) into out (O_*): the tip deflection in the hub frame (Eq. 44),
    the hub attitude angles, its spin rate, L and L_dot, the kinetic energy of boom, tip mass and free hub, the
    strain energy (_CompiledPath.energies, _kinetic_energy_rest) and max |Phi|."""
    n = ip[I_N]
    off = ip[I_OFF]
    l, inertia = _at(ip, fp, model, inputs, tb, t)
    M8, T8, F = tb[2], tb[3], tb[4]
    key = tb[6]
    A = _rows(model, tb, l)
    qh = _hub(ip, fp, model, q, t)
    frame = np.empty((3, 3))
    _hub_frame(ip, fp, model, q, t, frame)
    tip = off + 12 * n
    for c in range(3):
        s = 0.0
        for i in range(3):
            s += frame[i, c] * (q[tip + i] - q[off + i])
        if c == 1:
            out[O_TIP_Y] = s
        elif c == 2:
            out[O_TIP_Z] = s
    x, y, z = frame[0, 2], frame[1, 2], frame[2, 2]
    out[O_ANGLE_UNSIGNED] = math.atan2(math.hypot(x, y), z)
    out[O_ANGLE_PLANAR] = math.atan2(-x, z)
    qh_d = np.zeros(12)
    if ip[I_HUB] == HUB_FREE:
        for i in range(12):
            qh_d[i] = v[i]
    elif ip[I_HUB] == HUB_SPIN:
        w = fp[F_SPIN_RATE]
        c, s = np.cos(w * t), np.sin(w * t)
        qh_d[6], qh_d[7] = w * -s, w * c
        qh_d[9], qh_d[10] = w * -c, w * -s
    out[O_SPIN_RATE] = qh_d[6] * qh[9] + qh_d[7] * qh[10] + qh_d[8] * qh[11]
    L, L_d, _ = _length(fp, t)
    out[O_LENGTH] = L
    out[O_LENGTH_RATE] = L_d
    l_d = key[T_LD]
    T_boom, U = bk.boom_energies(q, v, off, n, l, A, model[25], model[15], M8, F, model[26], T8[1], l_d / l,
                                 ip[I_MOVING] != 0 and l_d != 0.0)
    vt = 0.0
    for i in range(3):
        vt += v[tip + i] * v[tip + i]
    T = T_boom + 0.5 * fp[F_TIP_MASS] * vt
    if ip[I_HUB] == HUB_FREE:
        hub_mass = model[8]
        e = 0.0
        for i in range(12):
            s = 0.0
            for j in range(12):
                s += hub_mass[i, j] * qh_d[j]
            e += qh_d[i] * s
        T += 0.5 * e
    out[O_KINETIC] = T
    out[O_STRAIN] = U
    Phi = np.empty(ip[I_M])
    bk.constraint_residual_nz(q, qh, off, np.zeros(ip[I_M]), model[M_CONSTRAINT_NZ], model[14], ip[I_WIDTH], Phi,
                              np.empty(ip[I_NC]))
    big = 0.0
    for k in range(Phi.size):
        if abs(Phi[k]) > big or Phi[k] != Phi[k]:
            big = abs(Phi[k])
    out[O_PHI] = big


@njit(cache=True)
def advance_outputs(ip, fp, model, inputs, tb, cache, cst, X, lam_x, jerk, sv, t_end, h, h_min, tolerance,
                    max_attempts, stats, out):
    """``advance``, then on success ``outputs`` of the new state into out: the two calls of every fmi2DoStep in
    one (the ~40 arguments are unboxed once; the same arithmetic in the same order as the two calls)."""
    advance(ip, fp, model, inputs, tb, cache, cst, X, lam_x, jerk, sv, t_end, h, h_min, tolerance, max_attempts,
            stats)
    if stats[ST_STATUS] == OK:
        outputs(ip, fp, model, inputs, tb, X[X_Q], X[X_V], sv[S_T], out)


def warm_up():
    """Compile ``advance`` for the argument types compiled_advance passes (a one-element clamped boom's shapes);
    max_attempts = 0 returns before the first step, so no value needs to be consistent."""
    n, nc, m, rows = 1, 24, 6, 2
    i64 = np.int64
    N = nc + m
    ip = np.zeros(I_SIZE, dtype=i64)
    ip[I_N], ip[I_NC], ip[I_M] = n, nc, m
    fp = np.zeros(F_SIZE)
    fp[F_BETA], fp[F_L0], fp[F_FINAL], fp[F_HEIGHT] = 0.3, 1.0, 1.0, 1.0
    ii = np.arange(N, dtype=i64)
    none = np.zeros(0, dtype=i64)
    lay = lu.pack_layout(nc, m, 0, 0, ii, ii, ii, ii, ii, ii, np.arange(N + 1, dtype=i64), ii, none, none, none)
    e8 = np.zeros((n, 8, 8))
    model = (np.zeros((5, 28, 36)), np.zeros((3, 36)), np.eye(8), np.zeros(8), np.eye(8), e8, e8.copy(),
             np.zeros((3, rows, 64)), np.eye(12), np.zeros(12), np.zeros(1, dtype=i64), np.zeros(1, dtype=i64),
             np.zeros(1), np.zeros((m, 24)), np.zeros(m), np.ones(rows), np.zeros((1, m)), np.zeros(1, dtype=i64),
             np.ones(1), np.zeros(1, dtype=i64), np.arange(nc, dtype=i64), lay, np.zeros((0, 3), dtype=i64),
             np.ones(nc), np.zeros(nc), np.zeros(rows), e8.copy(), np.zeros((5, 7, 252)), np.zeros(0, dtype=i64),
             bk.constraint_nonzeros(np.zeros(1, dtype=i64), np.zeros(1, dtype=i64), np.zeros(1), np.zeros((m, 24))),
             np.zeros((7, 252)))
    inputs = (np.zeros((3, n, 8, 8)), np.zeros(3), np.zeros(3), np.zeros(1))
    tb = (np.zeros((28, 36)), np.zeros(36), np.zeros((8, 8)), np.zeros((3, n, 8, 8)), np.zeros((8, 8)),
          np.zeros((rows, 64)), np.zeros(T_SIZE))
    cache = (np.zeros((N, 1)), np.zeros(2 * N, dtype=i64), np.zeros(N), np.zeros(2 + 2 * N), np.zeros(nc),
             np.zeros((n + 2, 3, 3)))
    q = np.zeros(nc)
    q[3:6] = 1.0
    outputs(ip, fp, model, inputs, tb, q, q, 0.0, np.zeros(O_SIZE))
    stats = np.zeros(ST_SIZE)
    advance_outputs(ip, fp, model, inputs, tb, cache, np.zeros(C_SIZE), np.zeros((X_ROWS, nc)), np.zeros(m),
                    np.zeros(nc), np.zeros(S_SIZE), 1e-3, 1e-3, 1e-6, 1e-6, 0, stats, np.zeros(O_SIZE))
    assert stats[ST_STATUS] == BUDGET
