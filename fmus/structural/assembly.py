"""The spacecraft as one constrained system: rigid hub + deploying ANCF boom + tip mass (Eq. 31).

Coordinates e (node-major, hub first so that the hub couples only to its neighbour, node 1):
    free hub          e = [q_hub (12), q_1, ..., q_{n+1}]  (12 each: r, r_x, r_y, r_z)
    clamped hub       e = [q_1, ..., q_{n+1}]               hub held at its reference placement
    spin-driven hub   e = [q_1, ..., q_{n+1}]               hub turned at a prescribed constant rate
Constraints: the six rigid-body constraints of the natural coordinates (free hub only) and the six of the
beam-hub joint, Eq. (30) (rheonomic for the spin-driven hub).

The structure in five modules, one job each:
    structural_config   StructuralConfig (validated), StructuralInputs, StructuralState, the solver errors;
    boom_problem        the equation system, Eq. (31), in generalized_alpha's protocol (numpy reference and the
                        per-call compiled kernels);
    initial_state       the consistent start (static pre-solve, mesh-motion velocities, spin);
    boom_outputs        outputs, energies, momentum;
    assembly (here)     BoomStructure: the patterns and element data, ``advance`` and the lever arms.

``advance`` runs one compiled call per communication step (compiled_advance, step_nb) when numba loads the
structural kernels (one compile per machine, jit_cache), else the integrator's Python loop
(GeneralizedAlpha.advance) on numpy (BoomStructure(compiled=False), no numba, BOOMSIM_NUMBA=0).
fmus/structural/README.md has the measured speeds.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np
import scipy.sparse as sp

from fmus.structural import ancf_beam, beam_mesh, compiled_advance, jit_cache, rigid_hub, sections
from fmus.structural.boom_outputs import OutputsMixin
from fmus.structural.boom_problem import _BoomProblem, _CompiledPath
from fmus.structural.deployment import DeploymentProfile
from fmus.structural.generalized_alpha import GeneralizedAlpha, NewtonFailure, SaddleLayout, WorkBudgetExceeded
from fmus.structural.initial_state import InitialStateMixin
from fmus.structural.structural_config import (StructuralConfig, StructuralInputs, StructuralSolverError,
                                               StructuralState, StructuralWorkBudgetError)

KERNEL_MODULE = "beam_kernels_nb"   # the compiled problem side, loaded through jit_cache (its group: step_nb,
                                    # the whole advance, and saddle_lu_nb)
_FLOAT64 = np.dtype(np.float64)
_minimum, _add = np.minimum.reduce, np.add.reduce      # check_inputs' fast path
H_MIN_FRACTION = 1.0 / 1024.0  # smallest sub-step as a fraction of solver.time_step before giving up
H_MIN_FRACTION_ADAPTIVE = 2.0**-20   # the same with adaptive steps: the error control, not Newton, sets the
                                     # early steps (~1e-4 s for the 0.1 m start, whatever solver.time_step is)


def load_kernels(announce=None) -> jit_cache.Loaded:
    """The compiled structural kernel through jit_cache (once per process; ``announce(line)`` is told before a
    first-ever compile).  ``.module`` is None where numba cannot be used; ``.message`` says why or what happened."""
    return jit_cache.load(KERNEL_MODULE, announce=announce, expected_seconds=jit_cache.STRUCTURAL_COMPILE_SECONDS,
                          label=jit_cache.STRUCTURAL_LABEL, group=jit_cache.STRUCTURAL_GROUP)


class BoomStructure(InitialStateMixin, OutputsMixin):
    """Structural model of the spacecraft: build once from a config, then advance states."""

    def __init__(self, config: StructuralConfig, *, compiled: bool | None = None):
        """``compiled``: None (default) runs the Newton iteration's problem side on the numba kernels when
        jit_cache loads them and on numpy otherwise (numba missing, or BOOMSIM_NUMBA=0); False always on numpy;
        True on numba or raises RuntimeError saying why not.  ``kernel_status`` is jit_cache's report."""
        c = config
        self.config = c
        n = c.elements
        if c.section == "tube":
            section = sections.TubeSection(c.radius, c.thickness)
        else:
            section = sections.RectangleSection(c.width, c.height)
        material = ancf_beam.BeamMaterial(c.youngs_modulus, c.poisson_ratio, c.density,
                                          c.expansion_coefficient, c.reference_temperature)
        self.section = section
        self.elements = ancf_beam.AncfBeamElements(n, section, material, bending_strain=c.bending_strain)
        self.mesh = beam_mesh.BeamMesh(self.elements)
        self.profile = (DeploymentProfile(c.initial_length, c.speed, c.final_length, c.acceleration)
                        if c.deployment else DeploymentProfile(c.initial_length))
        self.moving = self.profile.moving
        self.thermal = bool(c.thermal_loads)
        self.hub_free = c.hub == "free"
        self.n_nodes = n + 1
        self._node_shape = (n + 1,)
        nb = 12 * (n + 1)
        off = 12 if self.hub_free else 0
        self.beam_slice = slice(off, off + nb)
        self.n_coords = off + nb
        self.section_clamp = c.root_joint == "clamped-section"
        self.n_joint = 8 if self.section_clamp else 6
        self.n_constraints = self.n_joint + (6 if self.hub_free else 0)
        tip0 = off + 12 * n
        self.tip_slice = slice(tip0, tip0 + 3)
        self.qh0 = rigid_hub.initial_hub_coordinates(c.hub_height)
        # constant part of the mass matrix: hub (Eq. 29) and the tip point mass
        Mf = sp.lil_matrix((self.n_coords, self.n_coords))
        if self.hub_free:
            Mf[0:12, 0:12] = rigid_hub.mass_matrix(c.hub_mass, c.hub_radius)
        for i in range(3):
            Mf[tip0 + i, tip0 + i] = c.tip_mass
        self.M_fixed = Mf.tocsr()
        self._hub_mass = rigid_hub.mass_matrix(c.hub_mass, c.hub_radius) if self.hub_free else None
        self.zero = sp.csr_matrix((self.n_coords, self.n_coords))
        self.dofs = self.beam_slice.start + self.mesh.element_dofs     # (n, 24) system indices per element
        self.constraint_width = self.beam_slice.start + 12             # constraints touch [hub,] node 1 only
        self._setup_constraint_form()
        self._setup_pattern()
        self._setup_saddle_pattern()
        # force_tol 1e-6 (the integrator's generic default is 1e-8): the boom's force level F is set by its
        # stiff internal and constraint forces (100-450 N while a 1.5 kg tip moves), so 1e-6 F leaves <= 5e-4 N
        # at the tip, ~4e-8 m in a 0.02 s step against the 1e-6 m local error.  Measured on Fig. 7(b), 0-40 s:
        # 11 % fewer Newton iterations and 28 % fewer LU builds, tip, hub and T1 errors against the 1e-8 m
        # reference equal to 3 digits; momentum of the free spinning craft unchanged (docs/performance.md)
        self.integrator = GeneralizedAlpha(c.spectral_radius, tol=c.newton_tolerance, force_tol=c.force_tolerance,
                                           max_iterations=c.max_newton_iterations)
        self._block_patterns = {}
        self._error_scale_parts = None      # (fixed, slope) arrays of error_scale, built on first use
        if compiled is False:
            self.kernel_status = jit_cache.Loaded(None, message="the numpy kernels were asked for (compiled=False)")
        else:
            self.kernel_status = load_kernels()
            if compiled and self.kernel_status.module is None:
                raise RuntimeError(f"compiled structural kernels requested, but {self.kernel_status.message}")
        self.problem = _BoomProblem(self, self.kernel_status.module)
        # production: the whole advance as one compiled call (compiled_advance); the integrator's Python loop is
        # the reference and the fallback
        self.stepper = None
        if self.kernel_status.module is not None and compiled_advance.unsupported(self) is None:
            self.stepper = compiled_advance.CompiledAdvance(self, jit_cache.load("step_nb",
                                                                                 group=jit_cache.STRUCTURAL_GROUP).module)

    def reset_solver_cache(self):
        """Forget the modified-Newton LU (kept across advance calls by the integrator or the compiled stepper)."""
        self.integrator.reset_cache()
        if self.stepper is not None:
            self.stepper.reset()

    # ---- helpers
    def length(self, t):
        """(L, L_dot, L_ddot) at time t [m, m/s, m/s2]."""
        return self.profile(t)

    def assemble(self, m_e):
        """Sum element matrices (n, 24, 24) into a system-sized CSC matrix (hub rows and columns empty)."""
        data = np.bincount(self._slot, weights=np.asarray(m_e, dtype=float).ravel(), minlength=self._nnz)
        return sp.csc_matrix((data, self._indices, self._indptr), shape=(self.n_coords, self.n_coords))

    def _setup_saddle_pattern(self):
        """Fixed CSC pattern of the Newton matrix [[S, G^T], [G, 0]] and the slot of every block entry."""
        n, N, mc = self.config.elements, self.n_coords, self.n_constraints
        w = self.beam_slice.start + 12               # constraint columns [0, w)
        dofs = self.beam_slice.start + 12 * np.arange(n)[:, None] + np.arange(24)[None, :]
        r_e = np.broadcast_to(dofs[:, :, None], (n, 24, 24)).ravel()
        c_e = np.broadcast_to(dofs[:, None, :], (n, 24, 24)).ravel()
        Mf = self.M_fixed.tocoo()
        self.fixed_mass_values = Mf.data.copy()
        # only the structural non-zeros of the constraint blocks (the rigid-body rows do not touch node 1):
        # they set the bandwidth of the banded LU
        rh, ch = np.unravel_index(self.constraint_H_nonzero, (w, w))
        rg, cg = np.unravel_index(self.constraint_G_nonzero, (mc, w))
        rows = np.concatenate([r_e, Mf.row, rh, N + rg, cg])
        cols = np.concatenate([c_e, Mf.col, ch, cg, N + rg])
        T = N + mc
        uniq, self.saddle_slot = np.unique(cols.astype(np.int64) * T + rows, return_inverse=True)
        self.saddle_indices = (uniq % T).astype(np.int32)
        self.saddle_nnz = len(uniq)
        diag_keys = np.arange(N, dtype=np.int64) * T + np.arange(N)
        self.saddle_diag_slots = np.searchsorted(uniq, diag_keys)
        assert np.all(uniq[self.saddle_diag_slots] == diag_keys)
        # banded order: [rigid-body rows, hub,] joint rows, then the beam node by node.  The joint couples
        # the hub and node 1 only and each element two neighbouring nodes, so the half-bandwidths are 23
        # (one element's 24 coordinates), not N
        rows_c = N + np.arange(mc)
        if self.hub_free:
            order = np.concatenate([rows_c[:6], np.arange(12), rows_c[6:], np.arange(12, N)])
        else:
            order = np.concatenate([rows_c, np.arange(N)])
        self.saddle_layout = SaddleLayout(self.saddle_indices, (uniq // T).astype(np.int32), N, mc, order=order)

    def _setup_constraint_form(self):
        """Constant H_k (24, 24), b_k (24,), c_k of Phi_k(x) = 1/2 x.H_k x + b_k.x + c_k, x = [q_hub, q_1].

        From rigid_hub's reference functions: H_k their (constant) Hessian bases, b = Phi_x(0), c = Phi(0);
        checked against the reference functions at the start configuration (a constraint that is not
        quadratic would fail here, not silently in the Newton iteration).
        """
        c = self.config
        blocks = []
        if self.hub_free:
            rb = np.zeros((6, 24, 24))
            rb[:, :12, :12] = rigid_hub.RIGID_BODY_HESSIAN_BASIS
            blocks.append(rb)
        blocks.append(rigid_hub.JOINT_HESSIAN_BASIS)
        if self.section_clamp:
            blocks.append(rigid_hub.SECTION_CLAMP_HESSIAN_BASIS)
        H = np.concatenate(blocks)

        def reference(qh, q1):
            phi, jac = [], []
            if self.hub_free:
                P, J, _ = rigid_hub.rigid_body_constraints(qh, c.hub_height)
                phi.append(P)
                jac.append(np.hstack([J, np.zeros((6, 12))]))
            P, Jh, Jn, _ = self.joint(qh, q1)
            phi.append(P)
            jac.append(np.hstack([Jh, Jn]))
            return np.concatenate(phi), np.vstack(jac)

        c0, b = reference(np.zeros(12), np.zeros(12))
        self.constraint_form_H = np.ascontiguousarray(H.reshape(-1, 24))
        self.constraint_form_b = b
        self.constraint_form_c = c0
        self.constraint_hessian_basis = np.ascontiguousarray(
            H[:, 24 - self.constraint_width:, 24 - self.constraint_width:]).reshape(self.n_constraints, -1)
        # structural non-zeros of G = Phi_x[:, -w:] (rows of H_k or b_k) and of H = lam . H_k, flat indices
        w = self.constraint_width
        Hw = H[:, 24 - w:, 24 - w:]
        self.constraint_G_nonzero = np.flatnonzero((np.abs(H).sum(axis=1)[:, 24 - w:] > 0) | (b[:, 24 - w:] != 0))
        self.constraint_H_nonzero = np.flatnonzero(np.abs(Hw).sum(axis=0) > 0)
        rng = np.random.default_rng(0)
        for x in (np.concatenate([self.qh0, self.qh0]), rng.standard_normal(24)):
            P, J = reference(x[:12], x[12:])
            Gx = (self.constraint_form_H @ x).reshape(-1, 24) + b
            assert np.allclose(Gx, J, rtol=1e-12, atol=1e-12)
            assert np.allclose(0.5 * (Gx + b) @ x + c0, P, rtol=1e-12, atol=1e-12)

    def _setup_pattern(self):
        """CSC pattern of the assembled element matrices in system numbering (computed once)."""
        n, N = self.config.elements, self.n_coords
        dofs = self.beam_slice.start + 12 * np.arange(n)[:, None] + np.arange(24)[None, :]
        rows = np.broadcast_to(dofs[:, :, None], (n, 24, 24)).ravel()
        cols = np.broadcast_to(dofs[:, None, :], (n, 24, 24)).ravel()
        uniq, self._slot = np.unique(cols.astype(np.int64) * N + rows, return_inverse=True)
        self._indices = (uniq % N).astype(np.int32)
        self._indptr = np.searchsorted(uniq // N, np.arange(N + 1)).astype(np.int32)
        self._nnz = len(uniq)

    def joint(self, qh, q1, lam=None):
        """Beam-hub joint rows: Eq. (30), plus the two section-clamp rows unless boom.root_joint = "paper"."""
        if not self.section_clamp:
            return rigid_hub.joint_constraints(qh, q1, self.config.hub_radius, lam=lam)
        la, lb = (None, None) if lam is None else (lam[:6], lam[6:])
        P1, Jh1, Jn1, H1 = rigid_hub.joint_constraints(qh, q1, self.config.hub_radius, lam=la)
        P2, Jh2, Jn2, H2 = rigid_hub.section_clamp_constraints(qh, q1, lam=lb)
        H = None if lam is None else H1 + H2
        return np.concatenate([P1, P2]), np.vstack([Jh1, Jh2]), np.vstack([Jn1, Jn2]), H

    def joint_velocity_terms(self, qh, q1, qh_d, q1_d):
        """(Phi_q w)_q w of the joint rows."""
        g = rigid_hub.joint_velocity_terms(qh, q1, qh_d, q1_d, self.config.hub_radius)
        if self.section_clamp:
            g = np.concatenate([g, rigid_hub.section_clamp_velocity_terms(qh_d, q1_d)])
        return g

    def leading_block(self, block, rows):
        """Sparse (rows x n_coords) matrix whose only non-zeros are the dense block in its top-left corner."""
        r, w = block.shape
        key = (rows, r, w)
        pattern = self._block_patterns.get(key)
        if pattern is None:
            indptr = np.concatenate([np.arange(0, r * w + 1, w), np.full(rows - r, r * w)])
            pattern = (np.tile(np.arange(w), r), indptr)
            self._block_patterns[key] = pattern
        indices, indptr = pattern
        return sp.csr_matrix((np.ascontiguousarray(block).ravel(), indices, indptr), shape=(rows, self.n_coords))

    def _neutral_inputs(self):
        T = np.full(self.n_nodes, self.config.reference_temperature)
        z = np.zeros(self.n_nodes)
        return StructuralInputs(T, z.copy(), z.copy())

    def check_inputs(self, inputs: StructuralInputs):
        """Raise ValueError naming the first bad input value."""
        # fast path (every advance call): the shapes, T0 > 0, and one finiteness test of a sum (finite values of
        # any size sum to a finite or infinite value, nan or inf make it non-finite); the loops below name the
        # culprit of a failed test (and pass an overflowing sum of finite values).  Float arrays (what the FMU
        # passes) take one sum of their concatenation (one reduction instead of five), their dtype tested by
        # identity (numpy's float64 descriptor is one object; an equal one that is not takes the general test),
        # the ufuncs' reduce without ndarray.min/sum's Python wrappers (3.8 us a call, 4.4 before: docs/performance.md)
        try:
            T0, T1, T2, tip, torque = inputs.T0, inputs.T1, inputs.T2, inputs.tip_force, inputs.hub_torque
            f8 = _FLOAT64
            if (T0.dtype is f8 and T1.dtype is f8 and T2.dtype is f8 and tip.dtype is f8 and torque.dtype is f8
                    and T0.shape == T1.shape == T2.shape == self._node_shape and tip.shape == torque.shape == (3,)
                    and _minimum(T0) > 0.0
                    and math.isfinite(_add(np.concatenate((T0, T1, T2, tip, torque))))):
                return
        except (AttributeError, TypeError, ValueError):     # not float arrays, or not 1-D: the general test
            pass
        try:
            T0, T1, T2, tip, torque = (np.asarray(x, dtype=float) for x in (inputs.T0, inputs.T1, inputs.T2,
                                                                          inputs.tip_force, inputs.hub_torque))
            if (T0.shape == T1.shape == T2.shape == (self.n_nodes,) and tip.shape == torque.shape == (3,)
                    and T0.min() > 0.0
                    and math.isfinite(T0.sum() + T1.sum() + T2.sum() + tip.sum() + torque.sum())):
                return
        except (TypeError, ValueError):
            pass
        for name in ("T0", "T1", "T2"):
            arr = np.asarray(getattr(inputs, name), dtype=float)
            if arr.shape != (self.n_nodes,):
                raise ValueError(f"{name} must have {self.n_nodes} nodal values, got shape {arr.shape}")
            bad = np.flatnonzero(~np.isfinite(arr))
            if bad.size:
                raise ValueError(f"{name}[{bad[0] + 1}] is {arr[bad[0]]}")
            if name == "T0" and np.any(arr <= 0):
                k = int(np.flatnonzero(arr <= 0)[0])
                raise ValueError(f"T0[{k + 1}] must be > 0 K, got {arr[k]}")
        for name in ("tip_force", "hub_torque"):
            arr = np.asarray(getattr(inputs, name), dtype=float)
            if arr.shape != (3,):           # the compiled kernel reads three components, whatever it is given
                raise ValueError(f"{name} must have 3 components (global x, y, z), got shape {arr.shape}")
            bad = np.flatnonzero(~np.isfinite(arr))
            if bad.size:
                raise ValueError(f"{name}[{bad[0] + 1}] is {arr[bad[0]]}")

    # ---- initial state

    def advance(self, state: StructuralState, t_end: float, inputs: StructuralInputs, *,
                max_attempts: int | None = None) -> StructuralState:
        """Integrate from state.alpha.t to t_end with sub-steps of at most solver.time_step.

        ``max_attempts`` bounds the step attempts (accepted and rejected) of this call: past it
        ``StructuralWorkBudgetError`` is raised, so that a caller (the FMU's fmi2DoStep) cannot hang.
        """
        self.check_inputs(inputs)
        if not math.isfinite(t_end) or t_end < state.alpha.t:
            raise ValueError(f"cannot advance from t={state.alpha.t} to t={t_end}")
        self.problem.inputs = inputs
        h = self.config.time_step
        if t_end - state.alpha.t <= 1e-14 * max(1.0, abs(t_end)):
            return dataclasses.replace(state, newton_iterations=0, rejected_steps=0, newton_failures=0, steps=0)
        adaptive = self.config.step_tolerance > 0.0
        # the lever arms weight the local error and, with it, Newton's increment test (generalized_alpha):
        # adaptive steps are accurate to solver.step_tolerance, four orders above what the weighted test
        # leaves.  Fixed steps are the verification mode (momentum to 1e-8 over 100 s, tests/
        # test_boom_dynamics.py) and keep the unweighted test: weighted, the steady-spin run's |H - H0| / |H0|
        # rose from 1.3e-9 to 9.5e-9
        try:
            h_min = h * (H_MIN_FRACTION_ADAPTIVE if adaptive else H_MIN_FRACTION)
            tolerance = self.config.step_tolerance if adaptive else None
            if self.stepper is not None:       # the counters as the kernel's list (no AdvanceStats: ~2 us)
                stepper = self.stepper
                alpha, c, _ = stepper.advance_counts(state.alpha, t_end, h, h_min, tolerance, max_attempts)
                k = stepper.k
                counts = (int(c[k.ST_ITERATIONS]), int(c[k.ST_REJECTED]), int(c[k.ST_ERROR_REJECTED]),
                          int(c[k.ST_STEPS]))
            else:
                alpha, stats = self.integrator.advance(self.problem, state.alpha, t_end, h, h_min=h_min,
                                                       tolerance=tolerance,
                                                       error_scale=self.error_scale if adaptive else None,
                                                       max_attempts=max_attempts)
                counts = stats.newton_iterations, stats.rejected, stats.error_rejected, stats.steps
        except WorkBudgetExceeded as exc:
            raise StructuralWorkBudgetError(f"structural solver stopped: {exc}") from exc
        except NewtonFailure as exc:
            raise StructuralSolverError(f"structural solver failed: {exc}") from exc
        # one reduction: a finite sum means finite entries; a non-finite one (nan, inf or an overflow of finite
        # values) takes the entry-wise test
        if not math.isfinite(_add(alpha.q)) and not np.isfinite(alpha.q).all():
            raise StructuralSolverError(f"structural solution is not finite at t={alpha.t}")
        iterations, rejected, error_rejected, steps = counts
        return StructuralState(alpha, iterations, rejected, rejected - error_rejected, steps)

    def error_scale(self, t):
        """Lever arm [m] that turns each coordinate's error into a material-point displacement.

        A material point sits at r + y r_y + z r_z and along the element at N(xi) e with the slope shape
        function l xi (1 - xi)^2 <= 4 l / 27, so: positions 1, r_x 4 l(t)/27, r_y and r_z the section's
        half-size (the stiff cross-section modes then count only by what they move a point of the wall);
        hub: the axis points 1, the directions u and v the hub radius (a point on its rim).
        """
        if self._error_scale_parts is None:       # the fixed lever arms, and where the slopes r_x sit
            n, c = self.config.elements, self.config
            half = c.radius if c.section == "tube" else 0.5 * max(c.width, c.height)
            fixed = np.tile(np.repeat([1.0, 0.0, half, half], 3), n + 1)
            slope = np.tile(np.repeat([0.0, 1.0, 0.0, 0.0], 3), n + 1)
            if self.hub_free:
                fixed = np.concatenate([np.repeat([1.0, 1.0, c.hub_radius, c.hub_radius], 3), fixed])
                slope = np.concatenate([np.zeros(12), slope])
            self._error_scale_parts = (fixed, slope)
        fixed, slope = self._error_scale_parts
        l = self.length(t)[0] / self.config.elements
        return fixed + (4.0 * l / 27.0) * slope

    # ---- outputs


# the structure's public names, the configuration's (structural_config) re-exported: callers import them from here
__all__ = ["BoomStructure", "StructuralConfig", "StructuralInputs", "StructuralState", "StructuralSolverError",
           "StructuralWorkBudgetError", "load_kernels", "_BoomProblem", "_CompiledPath"]
