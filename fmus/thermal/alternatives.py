"""Simpler thermal models with the interface of `tube_heat.TubeHeat` (same config, state and outputs).

QuasiSteadyHeat  no heat capacity: at every advance T0, T1 jump to the steady solution of Eqs. (37) and (41)
                 with C_T dT/dt = 0, for the load and length at t_end (same K_x, K_phi, K_r, R_T; K_c with
                 the current l_dot); T2 = 0 (Eq. 42 unloaded).  T0 by damped Newton on
                 (K_x + K_c + K_r(T0)) T0 = R_T, tangent K_x + K_c + 4 K_r(T0).  At l_dot = 0 this is the
                 long-time limit of TubeHeat for a fixed length (tested).  Caveat: with l_dot != 0 the
                 steady problem is convection-dominated (cell Peclet rho c L_dot l/k_x ~ 1e4 for the paper's
                 boom), and the Galerkin K_c is a central difference: the steady profile then wiggles from
                 node to node.  It is not a limit the full model ever reaches while deploying.
PrescribedHeat   T0, T1 given (uniform floats or a time table with linear interpolation, held constant
                 outside it); root node T0 = root_temperature, T1 = 0; T2 = 0.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .tube_heat import (NEWTON_ATOL, NEWTON_MIN_FRACTION, STEADY_MAX_ITER, ThermalConfig, ThermalInputs,
                        ThermalSolverError, ThermalState, TubeHeat, _tri_mv, _tri_solve)

__all__ = ["QuasiSteadyHeat", "PrescribedConfig", "PrescribedHeat"]


def _end_state(model, state, t_end, inputs, T0, T1, S, clamped, L_end, Ld):
    """A ThermalState at t_end with zero rates (no heat capacity / prescribed)."""
    z = np.zeros(model.n_nodes)
    return ThermalState(t=float(t_end), T0=T0, T0_dot=z.copy(), T1=T1, T1_dot=z.copy(), T2=z.copy(),
                        T2_dot=z.copy(), boom_length=L_end, boom_length_rate=Ld, S=S,
                        shadowed_nodes=clamped, substeps=1, rejected_substeps=0,
                        next_step=state.next_step, load_on=t_end >= model.config.sun_on_time)


def _check_advance(model, state, t_end, inputs):
    L0, Ld = model._check_inputs(inputs)
    t0 = float(state.t)
    if not math.isfinite(t_end) or t_end < t0:
        raise ValueError(f"t_end must be finite and >= state.t = {t0}, got {t_end!r}")
    L_end = L0 + Ld * (t_end - t0)
    if L_end <= 0.0:
        raise ValueError(f"boom_length + boom_length_rate * (t_end - t) must be > 0 m, got {L_end!r} "
                         f"(boom_length={L0}, boom_length_rate={Ld})")
    S, clamped = model.solar_load(inputs.rz, t_end)
    return L_end, Ld, S, clamped


class QuasiSteadyHeat(TubeHeat):
    """Thermal model without heat capacity (steady Eqs. 37 and 41 at every advance).

    Parameters
    ----------
    config : ThermalConfig
        Same fields as for TubeHeat; theta, max_time_step and temperature_tolerance are unused.
    """

    def steady(self, length, length_rate, S, T0_guess=None):
        """Steady T0, T1 [K] of Eqs. (37), (41) for length [m], rate [m/s] and nodal S [W/m2].

        Raises
        ------
        ThermalSolverError
            Newton did not converge (e.g. no heat sink: emissivity and conductivity both 0).
        """
        cfg, n = self.config, self.n
        l, l_dot = length / n, length_rate / n
        lo, d, up = self._K_lin(l, l_dot)
        R = self._load * np.asarray(S, dtype=float)
        rad, rad4 = self._rad, self._rad4
        Jl, Ju = lo.copy(), up.copy()
        Jl[0] = Ju[0] = 0.0
        T = np.full(self.n_nodes, float(cfg.root_temperature)) if T0_guess is None \
            else np.array(T0_guess, dtype=float)
        T[0] = cfg.root_temperature
        if not (np.isfinite(T).all() and T.min() > 0):
            T = np.full(self.n_nodes, float(cfg.root_temperature))
        for _ in range(STEADY_MAX_ITER):
            T3 = T * T * T
            G = _tri_mv(lo, d, up, T) + rad * T3 * T - R
            G[0] = 0.0
            Jd = d + rad4 * T3
            Jd[0] = 1.0
            delta = _tri_solve(Jl, Jd, Ju, -G)
            if delta is None or not np.isfinite(delta).all():
                raise ThermalSolverError(f"steady T0: singular system at boom_length={length} "
                                         f"(is there a heat sink? emissivity={cfg.emissivity}, "
                                         f"conductivity_axial={cfg.conductivity_axial})")
            s = 1.0
            low = delta < (NEWTON_MIN_FRACTION - 1.0) * T
            if low.any():
                s = float(((NEWTON_MIN_FRACTION - 1.0) * T[low] / delta[low]).min())
            T = T + s * delta
            if s == 1.0 and np.abs(delta).max() <= NEWTON_ATOL:
                break
        else:
            raise ThermalSolverError(f"steady T0: Newton did not converge in {STEADY_MAX_ITER} iterations "
                                     f"at boom_length={length}, boom_length_rate={length_rate}")
        T3 = T * T * T
        K1d = d + self._Kphi[1] + rad4 * T3
        K1d[0] = 1.0
        K1l = lo + self._Kphi[0]
        K1u = up + self._Kphi[2]
        K1l[0] = K1u[0] = 0.0
        rhs = 0.5 * math.pi * R
        rhs[0] = 0.0
        T1 = _tri_solve(K1l, K1d, K1u, rhs)
        if T1 is None:
            raise ThermalSolverError(f"steady T1: singular system at boom_length={length}")
        return T, T1

    def advance(self, state: ThermalState, t_end: float, inputs: ThermalInputs) -> ThermalState:
        """Jump to the steady solution for the inputs at t_end (L = L + L_dot (t_end - t), sun state at t_end).

        Parameters and returns as `TubeHeat.advance`; substeps = 1.
        """
        L_end, Ld, S, clamped = _check_advance(self, state, t_end, inputs)
        T0, T1 = self.steady(L_end, Ld, S, T0_guess=state.T0)
        return _end_state(self, state, t_end, inputs, T0, T1, S, clamped, L_end, Ld)


@dataclass(frozen=True)
class PrescribedConfig(ThermalConfig):
    """ThermalConfig plus the prescribed temperatures.

    Parameters
    ----------
    prescribed_T0 : float
        Uniform average temperature [K] (root node: root_temperature).
    prescribed_T1 : float
        Uniform perturbation temperature [K] (root node: 0).
    prescribed_table : tuple of (t, T0, T1) rows
        If not empty, overrides the two floats: linear interpolation in t [s], constant outside.
    """

    prescribed_T0: float = 290.0
    prescribed_T1: float = 0.0
    prescribed_table: tuple = ()

    def __post_init__(self):
        super().__post_init__()
        if not (math.isfinite(self.prescribed_T0) and self.prescribed_T0 > 0):
            raise ValueError(f"heating.prescribed_T0 must be > 0 K, got {self.prescribed_T0!r}")
        if not math.isfinite(self.prescribed_T1):
            raise ValueError(f"heating.prescribed_T1 must be finite K, got {self.prescribed_T1!r}")
        if len(self.prescribed_table):
            try:
                table = np.array(self.prescribed_table, dtype=float)
            except (TypeError, ValueError):
                raise ValueError("heating.prescribed_table must be rows of (t, T0, T1) numbers, got "
                                 f"{self.prescribed_table!r}") from None
            if table.ndim != 2 or table.shape[1] != 3:
                raise ValueError(f"heating.prescribed_table must be rows of (t, T0, T1), got shape {table.shape}")
            if not np.isfinite(table).all():
                raise ValueError("heating.prescribed_table must be finite")
            if (np.diff(table[:, 0]) <= 0).any():
                raise ValueError(f"heating.prescribed_table times must increase strictly, got {table[:, 0]}")
            if (table[:, 1] <= 0).any():
                raise ValueError(f"heating.prescribed_table T0 must be > 0 K, got {table[:, 1]}")


class PrescribedHeat(TubeHeat):
    """Temperatures given, not computed (one-way or decoupled studies).

    Parameters
    ----------
    config : PrescribedConfig
    """

    def __init__(self, config: PrescribedConfig):
        if not isinstance(config, PrescribedConfig):
            raise TypeError(f"config must be a PrescribedConfig, got {type(config).__name__}")
        super().__init__(config)
        self._table = np.array(config.prescribed_table, dtype=float) if len(config.prescribed_table) else None

    def prescribed(self, t):
        """Prescribed (T0, T1) at time t [s] (uniform values, before the root condition)."""
        if self._table is None:
            return float(self.config.prescribed_T0), float(self.config.prescribed_T1)
        tt = self._table
        return float(np.interp(t, tt[:, 0], tt[:, 1])), float(np.interp(t, tt[:, 0], tt[:, 2]))

    def _fields(self, t):
        T0v, T1v = self.prescribed(t)
        T0 = np.full(self.n_nodes, T0v)
        T0[0] = self.config.root_temperature
        T1 = np.full(self.n_nodes, T1v)
        T1[0] = 0.0
        return T0, T1

    def initial_state(self) -> ThermalState:
        """The prescribed fields at t = 0."""
        state = super().initial_state()
        state.T0, state.T1 = self._fields(0.0)
        state.T2 = np.zeros(self.n_nodes)
        return state

    def advance(self, state: ThermalState, t_end: float, inputs: ThermalInputs) -> ThermalState:
        """The prescribed fields at t_end (S is still evaluated for the power outputs)."""
        L_end, Ld, S, clamped = _check_advance(self, state, t_end, inputs)
        T0, T1 = self._fields(t_end)
        return _end_state(self, state, t_end, inputs, T0, T1, S, clamped, L_end, Ld)
