"""The exchange between the FMUs and the coupling schemes, one named step function each.

`Exchange` holds what one communication step needs: the FMUs' latest outputs (``y_s``, ``y_t``, as
float arrays in the order of their get buffers), the index maps from those arrays to the other FMU's
inputs, the input buffers, and the input hold (``run.input_hold``: the history the midpoint hold
extrapolates from).  A step function ``step(x, t, h)`` advances both FMUs over [t, t + h] and returns
the coupling columns of the step, ``(coupling_residual, coupling_residual_rz, coupling_iterations)``;
`SCHEMES` maps ``run.coupling`` to it, as ``scipy.integrate.solve_ivp`` maps its ``method`` names to
solver classes.  `step_alone` steps a structure without a thermal FMU (``effects.heating = "off"``) and
returns ().  The schemes themselves are described in orchestrator/master.py's docstring.
"""
from __future__ import annotations

import numpy as np

from .fmi_host import _Block, _fmi_function, _Gather

STRUCTURAL, THERMAL = "structural", "thermal"
KINDS = ("Real", "Integer", "Boolean")


def _res_max(a, b) -> float:
    """max |a - b| (0 for no entries), as np.max(np.abs(a - b), initial=0.0)."""
    return float(np.abs(a - b).max()) if len(a) else 0.0


def _to_midpoint(u, u_prev):
    """u_n + (u_n - u_{n-1})/2, the value at the step's middle; u_n on the first step (no history)."""
    return u if u_prev is None else 1.5 * u - 0.5 * u_prev


class Exchange:
    """The coupled state of one run, built once the structural FMU has left initialization mode.

    Parameters
    ----------
    parts : dict
        role -> initialised `Participant` (the thermal one only instantiated: see `initialise_thermal`).
    plan : Plan
        The exchanged variable names (``s_to_t``, ``t_to_s``).
    outs : dict
        role -> recorded output variables, in modelDescription order (the results.csv columns).
    scene : Scene
        For ``run.coupling``, ``run.coupling_tolerance``, ``run.coupling_max_iterations``, ``run.input_hold``.
    rec : RunRecord
        Its ``timed(role)`` times every step and state call; its ``getset`` and ``current`` every get/set.
    """

    def __init__(self, parts, plan, outs, scene, rec):
        self.parts, self.rec, self.timed = parts, rec, rec.timed
        self.heated = THERMAL in parts
        s = parts[STRUCTURAL]
        self.get_s, self.s_perm, s_order = self._outputs(s, outs[STRUCTURAL])
        self.newton_idx = s_order.index("newton_iterations") if "newton_iterations" in s_order else None
        self.cres_idx = s_order.index("constraint_residual") if "constraint_residual" in s_order else None
        if self.cres_idx is not None:
            rec.cres_max = 0.0
        self.fs, self.cs = s.fmu, s.fmu.component
        self.s_step = _fmi_function(s.fmu, "fmi2DoStep")
        self.tol, self.kmax = scene["run.coupling_tolerance"], scene["run.coupling_max_iterations"]
        self.no_rollback = scene["run.coupling"] != "iterative"
        self.midpoint = scene["run.input_hold"] == "midpoint"
        self.u_t_prev = self.u_s_prev = self.T_old = None
        self.y_s = self.get_s()
        self.y_t = None
        self.s_cols = slice(1, 1 + len(self.s_perm))          # results.csv columns of each FMU
        self.t_cols = None
        if self.heated:
            th = parts[THERMAL]
            self.idx_s2t = np.array([s_order.index(n) for n in plan.s_to_t], dtype=int)
            self.rz_sel = np.flatnonzero([n.startswith("rz[") for n in plan.s_to_t])   # rz among the s->t inputs
            self.idx_rz = self.idx_s2t[self.rz_sel]
            self.t_in = self._block(th, plan.s_to_t)
            self.s_in = self._block(s, plan.t_to_s)
            self.get_t, self.t_perm, t_order = self._outputs(th, outs[THERMAL])
            self.idx_t2s = np.array([t_order.index(n) for n in plan.t_to_s], dtype=int)
            self.ft, self.ct = th.fmu, th.fmu.component
            self.t_step = _fmi_function(th.fmu, "fmi2DoStep")
            self.t_cols = slice(self.s_cols.stop, self.s_cols.stop + len(self.t_perm))
            self.extra_cols = slice(self.t_cols.stop, None)

    def _block(self, p, names, kind="Real") -> _Block:
        return _Block(p.fmu, [p.vars[n].valueReference for n in names], kind, self.rec.getset, self.rec.current,
                      p.role)

    def _outputs(self, p, vs):
        """(get() of all recorded outputs, permutation back to modelDescription order, get() order of names)."""
        groups = {k: [v for v in vs if v.type == k] for k in KINDS}
        order = [v.name for k in KINDS for v in groups[k]]
        perm = np.array([order.index(v.name) for v in vs], dtype=int)
        return _Gather([self._block(p, [v.name for v in groups[k]], k) for k in groups]).get, perm, order

    def initialise_thermal(self) -> None:
        """Give the thermal FMU the structure's outputs at t = 0, let it leave initialization, pass T(0) back."""
        if not self.heated:
            return
        th = self.parts[THERMAL]
        self.t_in.set(self.y_s[self.idx_s2t])
        self.rec.current["role"] = THERMAL
        th.fmu.exitInitializationMode()
        th.initialized = True
        self.y_t = self.get_t()
        self.s_in.set(self.y_t[self.idx_t2s])

    def fill(self, row: np.ndarray, t: float, extra=()) -> np.ndarray:
        """One results.csv row in place: time, structural outputs, thermal outputs, coupling columns."""
        row[0] = t
        self.y_s.take(self.s_perm, out=row[self.s_cols], mode="clip")   # a permutation: clip never acts
        if self.heated:
            self.y_t.take(self.t_perm, out=row[self.t_cols], mode="clip")
            row[self.extra_cols] = extra
        return row

    def newton_iterations(self):
        return None if self.newton_idx is None else self.y_s[self.newton_idx]

    def constraint_residual(self):
        return None if self.cres_idx is None else self.y_s[self.cres_idx]

    # -- the input hold -------------------------------------------------------------------------
    def hold_rz(self, u):
        """The value the thermal FMU holds over the step for the structure's outputs u = u_n."""
        if self.midpoint:
            u, self.u_t_prev = _to_midpoint(u, self.u_t_prev), u
        return u

    def hold_T(self, u):
        """The value the structure holds for the thermal outputs u = u_n, when T(t_n+1) is not known."""
        if self.midpoint:
            u, self.u_s_prev = _to_midpoint(u, self.u_s_prev), u
        return u

    def between(self, old, new):
        """The value held when the step-end value is known: (u_n + u_n+1)/2 (midpoint), else u_n+1."""
        return 0.5 * (old + new) if self.midpoint else new

    # -- single calls ---------------------------------------------------------------------------
    def do_step_s(self, t, h, no_rollback=True):
        with self.timed(STRUCTURAL):
            self.s_step(self.cs, t, h, no_rollback)
        self.y_s = self.get_s()

    def do_step_t(self, t, h, no_rollback=True):
        with self.timed(THERMAL):
            self.t_step(self.ct, t, h, no_rollback)
        self.y_t = self.get_t()


# --------------------------------------------------------------------------------------------------
# One communication step per scheme
# --------------------------------------------------------------------------------------------------
def step_alone(x: Exchange, t: float, h: float):
    """No thermal FMU: step the structure."""
    x.do_step_s(t, h, x.no_rollback)
    return ()


def step_jacobi(x: Exchange, t: float, h: float):
    """Both FMUs step from the outputs at t_n (each sees the other one step late)."""
    u_t = x.hold_rz(x.y_s[x.idx_s2t])
    u_s = x.hold_T(x.y_t[x.idx_t2s])
    x.t_in.set(u_t)
    x.s_in.set(u_s)
    with x.timed(THERMAL):
        x.t_step(x.ct, t, h, True)
    with x.timed(STRUCTURAL):
        x.s_step(x.cs, t, h, True)
    x.y_t, x.y_s = x.get_t(), x.get_s()
    return _res_max(x.y_t[x.idx_t2s], u_s), _res_max(x.y_s[x.idx_rz], u_t[x.rz_sel]), 1


def step_gauss_seidel(x: Exchange, t: float, h: float):
    """The thermal FMU steps with rz(t_n), then the structure with T(t_n+1) (the paper's order)."""
    T_old = x.y_t[x.idx_t2s] if x.midpoint else None
    u_t = x.hold_rz(x.y_s[x.idx_s2t])
    x.t_in.set(u_t)
    x.do_step_t(t, h)
    x.s_in.set(x.between(T_old, x.y_t[x.idx_t2s]))
    x.do_step_s(t, h)
    return 0.0, _res_max(x.y_s[x.idx_rz], u_t[x.rz_sel]), 1


def step_iterative(x: Exchange, t: float, h: float):
    """Gauss-Seidel repeated from saved FMU states until the temperatures settle (the implicit coupling)."""
    with x.timed(STRUCTURAL, "fmu_state"):
        st_s = x.fs.getFMUstate()
    with x.timed(THERMAL, "fmu_state"):
        st_t = x.ft.getFMUstate()
    rz_old, T_old = x.y_s[x.idx_s2t], x.y_t[x.idx_t2s]
    x.t_in.set(x.hold_rz(rz_old))                # pass 1 = Gauss-Seidel
    x.do_step_t(t, h, False)
    T_held = x.y_t[x.idx_t2s]
    x.s_in.set(x.between(T_old, T_held))
    x.do_step_s(t, h, False)
    k = 1
    while True:
        # re-step the thermal FMU with the newest rz; stop when its temperatures settle
        with x.timed(THERMAL, "fmu_state"):
            x.ft.setFMUstate(st_t)
        x.t_in.set(x.between(rz_old, x.y_s[x.idx_s2t]))
        x.do_step_t(t, h, False)
        T_new = x.y_t[x.idx_t2s]
        res = _res_max(T_new, T_held)
        if res < x.tol:
            break
        if k >= x.kmax:
            x.rec.info["coupling"]["nonconverged_steps"] += 1
            break
        with x.timed(STRUCTURAL, "fmu_state"):
            x.fs.setFMUstate(st_s)
        x.s_in.set(x.between(T_old, T_new))
        x.do_step_s(t, h, False)
        T_held = T_new
        k += 1
    with x.timed(STRUCTURAL, "fmu_state"):
        x.fs.freeFMUstate(st_s)
    with x.timed(THERMAL, "fmu_state"):
        x.ft.freeFMUstate(st_t)
    return res, 0.0, k


SCHEMES = {"jacobi": step_jacobi, "gauss-seidel": step_gauss_seidel, "iterative": step_iterative}
