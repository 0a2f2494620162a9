"""The boom's advance over one communication step as one compiled call (step_nb), seen from Python.

``CompiledAdvance.advance`` has the signature, results and exceptions of ``GeneralizedAlpha.advance`` for the
boom problem: it packs the model's constants once (``__init__``), the held inputs per call, the state in and out,
and turns the kernel's status codes into the integrator's NewtonFailure / WorkBudgetExceeded with the same
messages; ``advance_counts`` is the same call without the AdvanceStats (the kernel's counters as a list), which
``BoomStructure.advance`` makes.  It is the production path of ``BoomStructure.advance`` when numba loads the
structural kernels; the integrator's Python loop (``GeneralizedAlpha.advance``) stays the reference, on numpy or
on the per-call kernels, and the fallback (tests/test_compiled_advance.py compares them).  The modified-Newton LU lives here,
across calls; ``reset()`` drops it (what ``GeneralizedAlpha.reset_cache`` is for the Python loop).
"""
from __future__ import annotations

import time

import numpy as np

from fmus.structural.generalized_alpha import (AdvanceStats, AlphaState, GeneralizedAlpha, NewtonFailure,
                                               StepController, WorkBudgetExceeded)
from fmus.structural.saddle_solvers import DIAG_FLOOR, LINEAR_BACKWARD_ERROR_TOL

HUB_MODE = {"clamped": 0, "free": 1, "spin-driven": 2}      # step_nb.HUB_*

# the method constants step_nb holds as literals (numba folds them), with the Python class they mirror
_CONSTANTS = {"SLACK": StepController, "SAFETY": StepController, "GROW_MAX": StepController,
              "GROW_MIN": StepController, "KEEP": StepController, "SHRINK_MIN": StepController,
              "SHRINK_MAX": StepController, "ERROR_EXPONENT": StepController,
              "THETA_DIVERGE": GeneralizedAlpha, "ROUNDOFF_FACTOR": GeneralizedAlpha,
              "NOISE_FACTOR": GeneralizedAlpha, "NOISE_TOL_FRACTION": GeneralizedAlpha,
              "EXTRAPOLATE_MIN_DALPHA": GeneralizedAlpha, "ROTATION_NEGLIGIBLE": GeneralizedAlpha,
              "H_RELATIVE_MATCH": GeneralizedAlpha, "REFRESH_BASE": GeneralizedAlpha}


def _f(x):
    return np.ascontiguousarray(x, dtype=float)


def _i(x):
    return np.ascontiguousarray(x, dtype=np.int64)


def unsupported(model) -> str | None:
    """Why the compiled advance cannot run this model (None: it can)."""
    ga = model.integrator
    if not model.problem.compiled:
        return "the structural kernels are not compiled"
    if not (ga.scaled and ga.modified_newton and ga.equilibrate):
        return "the integrator is not in its production setting (scaled, modified Newton, equilibrated)"
    return None


class CompiledAdvance:
    """``advance`` of a BoomStructure's problem in one step_nb call per communication step."""

    def __init__(self, model, module):
        for name, owner in _CONSTANTS.items():
            if getattr(module, name) != getattr(owner, name):
                raise RuntimeError(f"step_nb.{name} = {getattr(module, name)!r} differs from "
                                   f"{owner.__name__}.{name} = {getattr(owner, name)!r}")
        if module.DIAG_FLOOR != DIAG_FLOOR:
            raise RuntimeError("step_nb.DIAG_FLOOR differs from saddle_solvers.DIAG_FLOOR")
        k = module
        self.k = k
        self.model = model
        c = model.config
        ga = model.integrator
        problem = model.problem
        nb = problem._nb
        lay = model.saddle_layout
        n, nc, m = c.elements, model.n_coords, model.n_constraints
        ip = np.zeros(k.I_SIZE, dtype=np.int64)
        ip[k.I_N], ip[k.I_OFF], ip[k.I_NC], ip[k.I_M] = n, model.beam_slice.start, nc, m
        ip[k.I_TIP0], ip[k.I_HUB] = model.tip_slice.start, HUB_MODE[c.hub]
        ip[k.I_THERMAL], ip[k.I_MOVING] = int(model.thermal), int(model.moving)
        ip[k.I_MAXIT], ip[k.I_WIDTH], ip[k.I_NNZ] = ga.max_iterations, model.constraint_width, model.saddle_nnz
        ip[k.I_REFRESH], ip[k.I_REFRESH_AFTER] = ga.refresh_iterations, ga.REFRESH_AFTER_ITERATIONS
        fp = np.zeros(k.F_SIZE)
        fp[k.F_AM], fp[k.F_AF], fp[k.F_BETA], fp[k.F_GAMMA] = ga.alpha_m, ga.alpha_f, ga.beta, ga.gamma
        fp[k.F_TOL], fp[k.F_FORCE_TOL], fp[k.F_LINEAR_TOL] = ga.tol, ga.force_tol, LINEAR_BACKWARD_ERROR_TOL
        fp[k.F_REFRESH_COST] = ga.refresh_cost
        fp[k.F_TIP_MASS], fp[k.F_HEIGHT] = c.tip_mass, c.hub_height
        fp[k.F_SPIN_RATE] = c.spin_rate if c.hub == "spin-driven" else 0.0
        prof = model.profile
        fp[k.F_L0], fp[k.F_SPEED], fp[k.F_FINAL], fp[k.F_ACCEL] = (prof.initial_length, prof.speed,
                                                                  prof.final_length, prof.acceleration)
        if prof.moving:
            fp[k.F_T1], fp[k.F_T2], fp[k.F_T3], fp[k.F_V] = prof._phases()
        self.ip, self.fp = ip, fp
        model.error_scale(0.0)                      # builds its (fixed, slope) parts
        fixed, slope = model._error_scale_parts
        pairs = _f(k.bk.pair_parts(nb.Ak, nb.sgn))
        self.model_arrays = (
            _f(nb.Kg_parts), _f(nb.K0_parts), _f(nb.S_sec), _f(nb.l_power), _f(nb.Mxi), _f(nb.phipsi),
            _f(nb.phiddot), _f(nb.Ak), _f(nb.hub_mass), _f(model.qh0), _i(nb.H_rows), _i(nb.H_cols), _f(nb.H_vals),
            _f(nb.form_b), _f(nb.form_c), _f(nb.sgn), _f(nb.hessian_nonzero), _i(nb.G_nonzero),
            _f(nb.fixed_mass_values), _i(nb.slot), _i(nb.diag_slots), lay.packed(k.lu),
            _i(problem.rotating_triples), _f(fixed), _f(slope), _f(nb.c), _f(nb.psipsi),
            pairs, _i(problem.rotating_groups),                   # [k.M_GROUPS]: the rotating triples' frames
            nb.constraint_nz,                                      # [k.M_CONSTRAINT_NZ]
            np.zeros(pairs.shape[1:]))              # [k.M_PAIRS]: the pair matrices' buffer (step_nb._build)
        self.time_buffers = (np.zeros_like(nb.Kg), np.zeros_like(nb.K0), np.zeros((8, 8)), np.zeros_like(nb.T8),
                             np.zeros((8, 8)), np.zeros_like(nb.A), np.zeros(k.T_SIZE))
        N = nc + m
        self.cache = (np.zeros((N, 2 * lay.kl + lay.ku + 1)), np.zeros(2 * N, dtype=np.int64), np.ones(N),
                      np.zeros(2 + N + len(lay.rows)), np.zeros(nc), np.zeros((1 + model.n_nodes, 3, 3)))
        self.cst = np.zeros(k.C_SIZE)
        self._no_jerk = np.zeros(nc)
        self._torque_flag = np.zeros(1)
        self._zero3, self._zero_flag = np.zeros(3), np.zeros(1)
        self._last_inputs = None    # (problem.inputs, thermal parts the time buffers were built with, their packing)
        self.stats = np.zeros(k.ST_SIZE)
        self._out = np.zeros(k.O_SIZE)
        # (state, packed inputs) whose outputs advance's call left in _out (one compiled call per fmi2DoStep)
        self._out_of = None
        # (state, its six row objects, the array they are views of) of the state advance returned last
        self._x_of = None

    def reset(self):
        """Forget the modified-Newton LU (a restored FMU state starts with a fresh matrix)."""
        self.cst[self.k.C_VALID] = 0.0

    def advance(self, state: AlphaState, t_end, h, *, h_min, tolerance=None, max_attempts=None):
        """GeneralizedAlpha.advance(model.problem, state, t_end, h, h_min=, tolerance=, error_scale=the model's
        lever arms if tolerance else None, max_attempts=) with the problem's held inputs."""
        k = self.k
        new, c, time_total = self.advance_counts(state, t_end, h, h_min, tolerance, max_attempts)
        stats = AdvanceStats(steps=int(c[k.ST_STEPS]), rejected=int(c[k.ST_REJECTED]),
                             newton_iterations=int(c[k.ST_ITERATIONS]), factorizations=int(c[k.ST_FACTORIZATIONS]),
                             max_constraint_norm=c[k.ST_MAX_PHI], min_step=c[k.ST_MIN_STEP], max_step=c[k.ST_MAX_STEP],
                             max_error=c[k.ST_MAX_ERROR], error_rejected=int(c[k.ST_ERROR_REJECTED]),
                             time_total=time_total)
        return new, stats

    def advance_counts(self, state: AlphaState, t_end, h, h_min, tolerance, max_attempts):
        """``advance`` without its AdvanceStats: (new state, the kernel's stats as a list of floats (indexed by
        step_nb.ST_*), wall seconds of the compiled call).  BoomStructure.advance's call (it reads four counters)."""
        k = self.k
        inputs = self._inputs()
        has_last, has_prev = state.dq_last is not None, state.dq_prev is not None
        zero = self._no_jerk
        # one new array per call: the returned state's rows are views of it (an earlier state is never written).
        # The state this stepper returned last, its rows untouched (the same objects): one copy of its array
        # (0.5 us); any other state: one concatenation of the six rows (1.8 us; np.array of a tuple of arrays
        # costs 2-3x more: it inspects the tuple).  The same values either way: rows the state does not hold
        # (dq_last, dq_prev None) are zero
        last = self._x_of
        if (last is not None and last[0] is state and state.q is last[1] and state.v is last[2]
                and state.a is last[3] and state.acc is last[4] and state.dq_last is last[5]
                and state.dq_prev is last[6]):
            X = last[7].copy()
            if not has_last:
                X[k.X_DQ_LAST] = 0.0
            if not has_prev:
                X[k.X_DQ_PREV] = 0.0
        else:
            X = np.concatenate((state.q, state.v, state.a, state.acc, state.dq_last if has_last else zero,
                                state.dq_prev if has_prev else zero), dtype=float).reshape(6, -1)
            if X.shape[1] != zero.shape[0]:
                raise ValueError(f"the state has {X.size // 6} coordinates per row, the model {zero.shape[0]}")
        lam = np.array(state.lam, dtype=float)
        jerk = zero if state.jerk is None else np.ascontiguousarray(state.jerk, dtype=float)
        sv = np.array((state.t, state.h_last, state.h_prev, state.h_next, has_last, has_prev,
                       state.jerk is not None), dtype=float)
        st = self.stats
        self._out_of = None
        t_start = time.perf_counter()
        k.advance_outputs(self.ip, self.fp, self.model_arrays, inputs, self.time_buffers, self.cache, self.cst, X,
                          lam, jerk, sv, float(t_end), float(h), float(h_min), float(tolerance or 0.0),
                          -1 if max_attempts is None else int(max_attempts), st, self._out)
        time_total = time.perf_counter() - t_start
        c = st.tolist()
        if c[k.ST_STATUS] != k.OK:
            self._raise(int(c[k.ST_STATUS]), st, t_end, h_min, max_attempts)
        s = sv.tolist()
        q, v, a, acc = X[k.X_Q], X[k.X_V], X[k.X_A], X[k.X_ACC]
        dq_last = X[k.X_DQ_LAST] if s[k.S_HAS_LAST] else None
        dq_prev = X[k.X_DQ_PREV] if s[k.S_HAS_PREV] else None
        new = AlphaState(s[k.S_T], q, v, a, acc, lam, dq_last, s[k.S_H_LAST], s[k.S_H_NEXT], dq_prev, s[k.S_H_PREV],
                         state.jerk if s[k.S_HAS_JERK] else None)
        self._out_of = (new, inputs)        # self._out holds the outputs of this state with these inputs
        self._x_of = (new, q, v, a, acc, dq_last, dq_prev, X)
        return new, c, time_total

    def _inputs(self):
        """The held inputs as step_nb takes them (the thermal parts recomputed when the temperatures changed).

        Kept while the problem holds the same inputs object and the same thermal parts: ``outputs`` after an
        ``advance`` (every fmi2DoStep) then reuses what ``advance`` packed."""
        k = self.k
        problem = self.model.problem
        nb = problem._nb
        inp = problem.inputs
        kt = nb.thermal_parts(problem) if nb.thermal else nb.KT_parts
        last = self._last_inputs
        if last is not None and last[0] is inp and last[1] is kt:
            return last[2]
        if last is None or last[1] is not kt:   # new temperatures: the time buffers' thermal matrix is stale
            self.time_buffers[6][k.T_VALID] = 0.0
        if inp is None:                         # outputs of the initial state, before any inputs are held
            packed = kt, self._zero3, self._zero3, self._zero_flag
        else:
            self._torque_flag[0] = 1.0 if problem._hub_torque_on else 0.0
            packed = (kt, np.ascontiguousarray(inp.tip_force, dtype=float),
                      np.ascontiguousarray(inp.hub_torque, dtype=float), self._torque_flag)
        self._last_inputs = (inp, kt, packed)
        return packed

    def outputs(self, state: AlphaState) -> dict:
        """The scalar outputs of BoomStructure.outputs at the state (one step_nb.outputs call)."""
        k = self.k
        out = self._out
        inputs = self._inputs()
        done = self._out_of
        if done is None or done[0] is not state or done[1] is not inputs:
            self._out_of = None
            k.outputs(self.ip, self.fp, self.model_arrays, inputs, self.time_buffers, state.q, state.v,
                      float(state.t), out)
        spin = self.model.config.spin_rate != 0.0
        o = out.tolist()                    # Python floats, one conversion for all ten
        return {"tip_deflection_y": o[k.O_TIP_Y], "tip_deflection_z": o[k.O_TIP_Z],
                "hub_attitude_angle": o[k.O_ANGLE_UNSIGNED] if spin else o[k.O_ANGLE_PLANAR],
                "hub_spin_rate": o[k.O_SPIN_RATE], "boom_length": o[k.O_LENGTH],
                "boom_length_rate": o[k.O_LENGTH_RATE], "kinetic_energy": o[k.O_KINETIC],
                "strain_energy": o[k.O_STRAIN], "constraint_residual": o[k.O_PHI]}

    def reason(self, st) -> str:
        """The failed Newton iteration's reason, worded as generalized_alpha's _NewtonMonitor words it."""
        k = self.k
        code = int(st[k.ST_REASON])
        if code == k.R_EXHAUSTED:
            return (f"no convergence in {int(st[k.ST_R_K])} iterations (increment {st[k.ST_R_INC]:.2e}, residual "
                    f"{st[k.ST_R_RES]:.2e} x tolerance, |Phi| {st[k.ST_R_PHI]:.2e}, contraction "
                    f"{st[k.ST_R_THETA]:.2f})")
        if code == k.R_NONFINITE:
            return "non-finite residual"
        if code == k.R_DIVERGES:
            return f"Newton diverges (contraction {st[k.ST_R_THETA]:.2f})"
        if code == k.R_SINGULAR:
            return "singular matrix"
        if code == k.R_ILLCONDITIONED:
            return "ill-conditioned iteration matrix"
        return "unknown"

    def _raise(self, status, st, t_end, h_min, max_attempts):
        k = self.k
        t, h_try = float(st[k.ST_FAIL_T]), float(st[k.ST_FAIL_H])
        if status == k.BUDGET:
            raise WorkBudgetExceeded(f"generalized-alpha stopped at t={t:.9g} s after {max_attempts} step attempts "
                                     f"(the work budget of one call), {t_end - t:.3g} s short of t_end={t_end:.9g} "
                                     f"s; last step h={h_try:.3g} s", t=t, h=h_try, reason="work budget")
        if status == k.ERROR_FAILED:
            raise NewtonFailure(f"generalized-alpha gave up at t={t:.9g} s: the local error {st[k.ST_ERR]:.3g} x "
                                f"tolerance needs a step below h_min={h_min:.3g} s", t=t, h=h_try,
                                reason="local error")
        reason = self.reason(st)
        raise NewtonFailure(f"generalized-alpha gave up at t={t:.9g} s: step h={h_try:.3g} s failed and "
                            f"h_min={h_min:.3g} s is reached; last reason: {reason}", t=t, h=h_try, reason=reason)


__all__ = ["CompiledAdvance", "unsupported"]
