"""The spacecraft as one constrained system: rigid hub + deploying ANCF boom + tip mass (Eq. 31).

Coordinates e (node-major, hub first so that the hub couples only to its neighbour, node 1):
    free hub          e = [q_hub (12), q_1, ..., q_{n+1}]  (12 each: r, r_x, r_y, r_z)
    clamped hub       e = [q_1, ..., q_{n+1}]               hub held at its reference placement
    spin-driven hub   e = [q_1, ..., q_{n+1}]               hub turned at a prescribed constant rate
Constraints: the six rigid-body constraints of the natural coordinates (free hub only) and the six of the
beam-hub joint, Eq. (30) (rheonomic for the spin-driven hub).

Residual (paper Eq. 31, with the tip mass and the external loads of the FMU):
    M(t) e_dd + C(t) e_d + K(t) e + Q(e, t) - Q_T(e, T) - F_ext + Phi_e^T lam = 0,   Phi(e, t) = 0
An effect that is switched off is not assembled: with a fixed length C = K = 0 and they are never built; with no
heating Q_T is never evaluated; a clamped or spin-driven hub has no hub coordinates.

Initial state [I]: the straight boom along the hub's u axis from its root R_bar u, deflected to the requested
tip deflection in the hub's z direction by a static pre-solve (a tip force found by secant iteration), so that
the start carries no spurious axial strain.  The deflected shape is at rest in space (the convention of the
section-3 reference model): nodes that move through it with the mesh get the velocity x_dot_k d(q_k)/dx.  An
initial spin rate turns everything rigidly about the hub axis through the hub centre (THEORY_NOTES (d)).

Compiled path: with numba, the Newton iteration's problem side (forces, M a, the constraint residual, the
iteration-matrix values) and the output energies run in beam_kernels_nb, loaded through jit_cache (one compile per
machine); the numpy methods here stay the reference and the fallback (BoomStructure(compiled=False), no numba,
BOOMSIM_NUMBA=0).  fmus/structural/README.md has the measured speeds.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg  # noqa: F401  (sp.linalg)

from fmus.structural import ancf_beam, beam_mesh, compiled_advance, jit_cache, rigid_hub, sections
from fmus.structural.deployment import DeploymentProfile
from fmus.structural.generalized_alpha import (AlphaState, GeneralizedAlpha, NewtonFailure, SaddleLayout,
                                               WorkBudgetExceeded)

HUB_MODES = ("clamped", "free", "spin-driven")
KERNEL_MODULE = "beam_kernels_nb"   # the compiled problem side, loaded through jit_cache (its group: step_nb,
                                    # the whole advance, and saddle_lu_nb)
ROOT_JOINTS = ("paper", "clamped-section")
SPIN_STARTS = ("rigid", "steady")
SECTIONS = ("tube", "rectangle")
STATIC_TOL = 1e-12          # relative force residual of the static pre-solve
STATIC_MAX_ITER = 30
DEFLECTION_SECANT_ITER = 8  # secant iterations on the tip force for the initial tip deflection
H_MIN_FRACTION = 1.0 / 1024.0  # smallest sub-step as a fraction of solver.time_step before giving up
H_MIN_FRACTION_ADAPTIVE = 2.0**-20   # the same with adaptive steps: the error control, not Newton, sets the
                                     # early steps (~1e-4 s for the 0.1 m start, whatever solver.time_step is)


def load_kernels(announce=None) -> jit_cache.Loaded:
    """The compiled structural kernel through jit_cache (once per process; ``announce(line)`` is told before a
    first-ever compile).  ``.module`` is None where numba cannot be used; ``.message`` says why or what happened."""
    return jit_cache.load(KERNEL_MODULE, announce=announce, expected_seconds=jit_cache.STRUCTURAL_COMPILE_SECONDS,
                          label=jit_cache.STRUCTURAL_LABEL, group=jit_cache.STRUCTURAL_GROUP)


class StructuralSolverError(RuntimeError):
    """The structural solver could not advance (Newton failed down to the smallest sub-step)."""


class StructuralWorkBudgetError(StructuralSolverError):
    """``advance`` used its ``max_attempts`` budget of step attempts before t_end (the state is not advanced)."""


@dataclass(frozen=True)
class StructuralConfig:
    """Every physical datum and solver setting of the structure, SI, paper defaults (Table 1, section 4)."""

    elements: int = 10
    initial_length: float = 0.1
    tip_mass: float = 1.5
    initial_tip_deflection: float = 1e-3
    section: str = "tube"
    radius: float = 9.53e-3
    thickness: float = 2.03e-4
    width: float = 0.154
    height: float = 9.52e-3
    youngs_modulus: float = 152.18e9
    poisson_ratio: float = 0.3
    density: float = 8026.0
    expansion_coefficient: float = 1.69e-5
    deployment: bool = True
    acceleration: float = 0.1
    speed: float = 0.2
    final_length: float = 7.5
    hub: str = "free"
    root_joint: str = "clamped-section"
    bending_strain: str = "continuum"  # eps_xx bending terms: "continuum" (paper Eq. 21) or "centreline"
    hub_mass: float = 500.0
    hub_radius: float = 1.5
    hub_height: float = 2.0
    spin_rate: float = 0.0
    thermal_loads: bool = True
    reference_temperature: float = 290.0
    time_step: float = 0.01
    spectral_radius: float = 0.8
    newton_tolerance: float = 1e-10
    force_tolerance: float = 1e-6     # Newton residual relative to the force level (GeneralizedAlpha.force_tol)
    max_newton_iterations: int = 15
    step_tolerance: float = 1e-6      # [m] local error per step (adaptive steps <= time_step); 0: fixed steps
    spin_start: str = "rigid"         # spinning start: "rigid" (the unstretched shape released at the spin) or
                                      # "steady" (the centrifugally stretched relative equilibrium)

    def __post_init__(self):
        def positive(key, value):
            if not (isinstance(value, (int, float)) and np.isfinite(value) and value > 0):
                raise ValueError(f"{key} must be > 0, got {value!r}")

        def non_negative(key, value):
            if not (isinstance(value, (int, float)) and np.isfinite(value) and value >= 0):
                raise ValueError(f"{key} must be >= 0, got {value!r}")

        if not isinstance(self.elements, (int, np.integer)) or self.elements < 1:
            raise ValueError(f"boom.elements must be an integer >= 1, got {self.elements!r}")
        if self.section not in SECTIONS:
            raise ValueError(f"boom.section must be one of {SECTIONS}, got {self.section!r}")
        if self.root_joint not in ROOT_JOINTS:
            raise ValueError(f"boom.root_joint must be one of {ROOT_JOINTS}, got {self.root_joint!r}")
        if self.bending_strain not in ancf_beam.BENDING_STRAINS:
            raise ValueError(f"boom.bending_strain must be one of {ancf_beam.BENDING_STRAINS}, "
                             f"got {self.bending_strain!r}")
        if self.hub not in HUB_MODES:
            raise ValueError(f"effects.hub must be one of {HUB_MODES}, got {self.hub!r}")
        if self.spin_start not in SPIN_STARTS:
            raise ValueError(f"hub.spin_start must be one of {SPIN_STARTS}, got {self.spin_start!r}")
        if self.spin_start == "steady" and self.initial_tip_deflection != 0.0:
            raise ValueError("hub.spin_start = 'steady' starts from the spinning equilibrium; it needs "
                             f"boom.initial_tip_deflection = 0, got {self.initial_tip_deflection!r}")
        for key, value in [("boom.initial_length", self.initial_length), ("boom.radius", self.radius),
                           ("boom.thickness", self.thickness), ("boom.width", self.width),
                           ("boom.height", self.height), ("boom.youngs_modulus", self.youngs_modulus),
                           ("boom.density", self.density), ("hub.mass", self.hub_mass),
                           ("hub.height", self.hub_height), ("solver.time_step", self.time_step),
                           ("solver.newton_tolerance", self.newton_tolerance),
                           ("solver.force_tolerance", self.force_tolerance),
                           ("heating.initial_temperature", self.reference_temperature)]:
            positive(key, value)
        for key, value in [("boom.tip_mass", self.tip_mass), ("hub.radius", self.hub_radius),
                           ("deployment.acceleration", self.acceleration),
                           ("boom.expansion_coefficient", self.expansion_coefficient)]:
            non_negative(key, value)
        if not np.isfinite(self.initial_tip_deflection):
            raise ValueError(f"boom.initial_tip_deflection must be finite, got {self.initial_tip_deflection!r}")
        if not np.isfinite(self.spin_rate):
            raise ValueError(f"hub.spin_rate_rpm must be finite, got {self.spin_rate!r}")
        if not (-1.0 < self.poisson_ratio < 0.5):
            raise ValueError(f"boom.poisson_ratio must be in (-1, 0.5), got {self.poisson_ratio!r}")
        if not (0.0 <= self.spectral_radius <= 1.0):
            raise ValueError(f"solver.spectral_radius must be in [0, 1], got {self.spectral_radius!r}")
        non_negative("solver.step_tolerance", self.step_tolerance)
        if self.max_newton_iterations < 1:
            raise ValueError(f"solver.max_newton_iterations must be >= 1, got {self.max_newton_iterations!r}")
        if self.hub == "free" and not self.hub_radius > 0.0:
            raise ValueError(f"hub.radius must be > 0 m for a free hub (its inertia), got {self.hub_radius!r}")
        if self.section == "tube" and self.thickness >= 2.0 * self.radius:
            raise ValueError(f"boom.thickness={self.thickness} must be < 2*boom.radius={2 * self.radius}")
        if self.deployment:
            positive("deployment.final_length", self.final_length)
            DeploymentProfile(self.initial_length, self.speed, self.final_length, self.acceleration)


@dataclass
class StructuralInputs:
    """Inputs held over one advance: nodal temperatures [K] and external loads [N], [N m] (global frame)."""

    T0: np.ndarray
    T1: np.ndarray
    T2: np.ndarray
    tip_force: np.ndarray = field(default_factory=lambda: np.zeros(3))
    hub_torque: np.ndarray = field(default_factory=lambda: np.zeros(3))


@dataclass
class StructuralState:
    """Whole solver state (picklable): the integrator state plus the counters of the last advance."""

    alpha: AlphaState
    newton_iterations: int = 0
    rejected_steps: int = 0
    newton_failures: int = 0          # the rejected steps whose Newton iteration failed (the rest: local error)
    steps: int = 0


class _TimeData(dict):
    """Time-dependent data of one instant: ``l`` and the scalar 8x8 inertia factors ``M8``, ``C8``, ``K8``
    (matrix = factor (x) I3; C8, K8 None for a fixed length).

    The sparse system matrices "M", "C", "K" and the expanded element matrices "M_e", "C_e", "K_e" are built
    on first access only: the Newton fast path (mass_product, forces, saddle_values) works on the 8x8 factors
    and needs none of them, and building them cost more than a Newton iteration while deploying.
    """

    def __init__(self, model, l, M8, C8, K8):
        super().__init__(l=l, M8=M8, C8=C8, K8=K8)
        self._model = model

    def __missing__(self, key):
        m = self._model
        if key in ("M_e", "C_e", "K_e") and self[key[0] + "8"] is not None:
            value = ancf_beam.expand_scalar(self[key[0] + "8"])
        elif key == "M":
            value = (m.assemble(self["M_e"]) + m.M_fixed).tocsc()
        elif key in ("C", "K") and self[key + "8"] is not None:
            value = m.assemble(self[key + "_e"])
        else:
            raise KeyError(key)
        self[key] = value
        return value


class _CompiledPath:
    """Constants and time-dependent buffers of the compiled problem path (beam_kernels_nb).

    ``at(t)`` gives (l, inertia on) and keeps the buffers A (row matrices at l), M8, KT (thermal matrix at l),
    C8, Kin (moving-mesh inertia factors) at that time: refreshed once per new time (a time step) or new
    temperatures (a communication step), not per Newton iteration.  They are functions of (t, temperatures)
    only, so they never steer a trajectory (a restored FMU state finds them recomputed on its first call).
    """

    def __init__(self, model: "BoomStructure", kernels):
        self.k = kernels
        c = model.config
        self.model = model
        self.n = c.elements
        self.off = model.beam_slice.start
        self.n_coords = model.n_coords
        self.tip0 = model.tip_slice.start
        self.tip_mass = float(c.tip_mass)
        self.hub_free = bool(model.hub_free)
        self.hub_mass = (np.ascontiguousarray(model._hub_mass, dtype=float) if model.hub_free
                         else np.zeros((12, 12)))
        self.thermal = bool(model.thermal)
        self.moving = bool(model.moving)
        d = model.elements.compiled_data()
        self.Ak, self.sgn, self.Kg_parts, self.K0_parts = d["Ak"], d["sgn"], d["Kg"], d["K0"]
        self.S_sec, self.l_power, self.Mxi = d["S_sec"], d["l_power"], d["Mxi"]
        self.phipsi, self.phiddot, self.psipsi = d["phipsi"], d["phiddot"], d["psipsi"]
        self.c = d["c"]
        self.thermal_data = (d["T_ref"], d["E_alpha"], d["xi_T"], d["w_T"], d["PTP"])
        self.F = np.zeros((8, 8))
        self.Kg, self.K0 = np.zeros(self.Kg_parts.shape[1:]), np.zeros(self.K0_parts.shape[1:])
        self.A = np.zeros(self.Ak.shape[1:])
        self.M8 = np.zeros((8, 8))
        self.T8 = np.zeros((3, self.n, 8, 8))          # KT, C8, Kin
        self.KT_parts = np.zeros((1, self.n, 8, 8))
        # the constraint form of BoomStructure._setup_constraint_form: H as COO triplets (90 of 8064 non-zero),
        # the Hessian basis at the structural non-zeros of lam . H_k, as (nh, m)
        H = model.constraint_form_H
        rows, cols = np.nonzero(H)
        self.H_rows, self.H_cols = rows.astype(np.int64), cols.astype(np.int64)
        self.H_vals = np.ascontiguousarray(H[rows, cols], dtype=float)
        self.form_b = np.ascontiguousarray(model.constraint_form_b, dtype=float)
        self.form_c = np.ascontiguousarray(model.constraint_form_c, dtype=float)
        self.hessian_nonzero = np.ascontiguousarray(model.constraint_hessian_basis[:, model.constraint_H_nonzero].T,
                                                    dtype=float)
        self.G_nonzero = np.ascontiguousarray(model.constraint_G_nonzero, dtype=np.int64)
        self.fixed_mass_values = np.ascontiguousarray(model.fixed_mass_values, dtype=float)
        self.slot = np.ascontiguousarray(model.saddle_slot, dtype=np.int64)
        self.diag_slots = np.ascontiguousarray(model.saddle_diag_slots, dtype=np.int64)
        self.nnz = int(model.saddle_nnz)
        self.width = int(model.constraint_width)
        self._key = None            # the temperature key KT_parts belong to
        self._state = None          # (l, l_dot, l_ddot) the buffers hold
        self._rows_l = None         # the length A holds (the tangent's row matrices, built only when needed)
        self._t = None              # (t, (l, inertia)) of the last call

    def thermal_parts(self, problem):
        """KT_parts for the problem's held temperatures (a new array whenever they changed)."""
        key = problem._temperature_key
        if key != self._key:
            inp = problem.inputs
            T_ref, E_alpha, xi_T, w_T, PTP = self.thermal_data
            parts = np.empty((PTP.shape[0], self.n, 8, 8))
            T0, T1, T2 = (np.ascontiguousarray(T, dtype=float) for T in (inp.T0, inp.T1, inp.T2))
            self.k.thermal_parts(T0, T1, T2, T_ref, E_alpha, xi_T, w_T, PTP, parts)
            self.KT_parts = parts
            self._state = None
            self._t = None
            self._key = key
        return self.KT_parts

    def at(self, t, problem):
        key = problem._temperature_key if self.thermal else None
        cached = self._t
        if cached is not None and (cached[0] == t or not self.moving) and key == self._key:
            return cached[1]
        if self.thermal:
            self.thermal_parts(problem)
        self._key = key
        L, L_d, L_dd = self.model.length(t)
        n = self.n
        l, l_d, l_dd = L / n, L_d / n, L_dd / n
        # as _BoomProblem._at: before a deployment's start and after its stop C = K = 0 are not assembled
        inertia = self.moving and not (l_d == 0.0 and l_dd == 0.0)
        if self._state != (l, l_d, l_dd):
            l = ancf_beam._check_length(l)
            self.k.update_time(self.Kg_parts, self.K0_parts, l, float(l_d / l), float(l_dd / l), inertia, self.S_sec,
                               self.l_power, self.Mxi, self.phipsi, self.phiddot, self.thermal, self.KT_parts,
                               self.Kg, self.K0, self.M8, self.T8, self.F)
            self._state = (l, l_d, l_dd)
        value = (float(l), inertia)
        self._t = (t, value)
        return value

    def energies(self, q, v, t, problem):
        """(kinetic energy of the boom without the tip mass, strain energy) at (q, v, t) [J]."""
        l, _ = self.at(t, problem)
        l_d = self._state[1]
        return self.k.boom_energies(q, v, self.off, self.n, l, self.rows(l), self.c, self.sgn, self.M8, self.F,
                                    self.psipsi, self.T8[1], float(l_d / l), self.moving and l_d != 0.0)

    def rows(self, l):
        """The row matrices A at l (for the tangent), rebuilt only when l changed since the last tangent."""
        if self._rows_l != l:
            self.k.update_rows(self.Ak, l, self.A)
            self._rows_l = l
        return self.A


class _BoomProblem:
    """The DAE of Eq. (31) in the protocol of generalized_alpha: mass, forces, constraints.

    Besides the protocol it offers the integrator's fast path (no scipy.sparse object per Newton iteration):
    ``mass_product`` (M a), ``constraint_residual`` (Phi, Phi_q^T lam), and ``saddle_values`` with
    ``saddle_layout`` (the iteration matrix as values on a fixed, banded-orderable pattern), and
    ``newton_residual`` (those three with the forces in one call).  Given ``kernels`` (beam_kernels_nb), these are
    bound to one compiled call each (``compiled`` is True); the numpy methods are the reference.
    """

    def __init__(self, model: "BoomStructure", kernels=None):
        self.m = model
        self.n_coords = model.n_coords
        self.n_constraints = model.n_constraints
        self.saddle_layout = model.saddle_layout
        # unknowns that are the components of one global 3-vector: every coordinate (Eq. 2, Eq. 4) and the
        # joint's position rows r_1 - (r_i + r_j)/2 - R u; the other constraints are scalar products
        N, r = model.n_coords, (6 if model.hub_free else 0)
        self.rotating_triples = np.concatenate([np.arange(N).reshape(-1, 3), N + r + np.arange(3)[None, :]])
        self._t_cache = None
        self._kt_parts = None      # (temperature key, (B0, B1, B2)): KT8(l) = l B0 + B1 + B2 / l
        self._kt_cache = None      # (l, KT8): the thermal matrix of the current temperatures at length l
        self._spin_cache = None
        self.inputs: StructuralInputs | None = None
        self.compiled = kernels is not None
        if self.compiled:
            # the per-Newton-iteration calls go to beam_kernels_nb (one compiled call each); the numpy methods
            # below stay the reference (and what runs with kernels=None)
            self._nb = _CompiledPath(model, kernels)
            self.forces = self._forces_compiled
            self.mass_product = self._mass_product_compiled
            self.constraint_residual = self._constraint_residual_compiled
            self.saddle_values = self._saddle_values_compiled

    # ---- inputs (held over a communication step) and what the Newton loop derives from them
    @property
    def inputs(self) -> StructuralInputs | None:
        return self._inputs

    @inputs.setter
    def inputs(self, inputs: StructuralInputs | None):
        """Set the held inputs; their temperature key and whether a hub torque acts are derived here, once
        per communication step, not in every residual evaluation (they cost ~30 us per residual there)."""
        self._inputs = inputs
        if inputs is None:
            self._temperature_key = None
            self._hub_torque_on = False
            return
        asf = np.asarray
        self._temperature_key = (asf(inputs.T0, dtype=float).tobytes(), asf(inputs.T1, dtype=float).tobytes(),
                                 asf(inputs.T2, dtype=float).tobytes())
        self._hub_torque_on = bool(asf(inputs.hub_torque).any())

    # ---- time-dependent data (length and the inertia matrices), cached per time
    def _at(self, t):
        if self._t_cache is not None and (self._t_cache[0] == t or not self.m.moving):
            return self._t_cache[1]
        m = self.m
        L, L_d, L_dd = m.length(t)
        n = m.config.elements
        l, l_d, l_dd = L / n, L_d / n, L_dd / n
        key = (l, l_d, l_dd)
        if self._t_cache is not None and self._t_cache[2] == key:
            # the same length, rate and acceleration (before or after the deployment): the same matrices
            self._t_cache = (t, self._t_cache[1], key)
            return self._t_cache[1]
        M8, C8, K8 = m.elements.inertia_matrices(l, l_d, l_dd, scalar=True)
        if not m.moving or (l_d == 0.0 and l_dd == 0.0):
            # fixed length, or a deployment before its start or after its stop: C and K vanish (Eqs. 18-19
            # are proportional to l_d and l_dd), so they are neither kept nor multiplied
            C8 = K8 = None
        data = _TimeData(m, l, M8, C8, K8)
        self._t_cache = (t, data, key)
        return data

    def mass(self, t):
        return self._at(t)["M"]

    def _scatter(self, v_e):
        """System vector (n_coords,) from element vectors (n, 24); hub entries 0."""
        m = self.m
        f = np.zeros(m.n_coords)
        fb = f[m.beam_slice].reshape(m.n_nodes, 12)      # a view into f
        fb[:-1] += v_e[:, :12]
        fb[1:] += v_e[:, 12:]
        return f

    def mass_product(self, a, t):
        """M(t) a; while deploying without assembling M (element products with the 8x8 factors, hub block
        and tip mass), since M changes every step."""
        m = self.m
        n = m.config.elements
        d = self._at(t)
        if d["C8"] is None:
            return d["M"] @ a           # length at rest: M is built once and kept; one sparse matvec is cheapest
        out = self._scatter((d["M8"] @ a[m.dofs].reshape(n, 8, 3)).reshape(n, 24))
        if m.hub_free:
            out[:12] += m._hub_mass @ a[:12]
        out[m.tip_slice] += m.config.tip_mass * a[m.tip_slice]
        return out

    def forces(self, q, v, t, jacobian):
        m = self.m
        n = m.config.elements
        d = self._at(t)
        q_e = q[m.dofs]
        inp = self.inputs
        # the thermal force -(KT8 (x) I3) q (Eq. 28, linear in q) rides along with the elastic one
        Q_e, dQ_e = m.elements.elastic_forces(q_e, d["l"], jacobian=jacobian,
                                              linear8=self._thermal_matrix(d["l"], -1) if m.thermal else None)
        if d["C8"] is not None:
            # moving-mesh inertia C v + K q element by element (8x8 factors), summed with Q before the scatter
            inert = d["C8"] @ v[m.dofs].reshape(n, 8, 3) + d["K8"] @ q_e.reshape(n, 8, 3)
            Q_e = Q_e + inert.reshape(n, 24)
        f = self._scatter(Q_e)
        f[m.tip_slice] -= inp.tip_force
        if m.hub_free and self._hub_torque_on:
            f[:12] -= rigid_hub.torque_generalized_force(q[:12], inp.hub_torque, m.config.hub_height)
        K_t = C_t = None
        if jacobian:
            K_t = m.assemble(dQ_e)
            if d["C8"] is not None:
                K_t = K_t + d["K"]
                C_t = d["C"]
            else:
                C_t = m.zero
        return f, K_t, C_t

    def _thermal_matrix(self, l, sign=1):
        """KT8 (sign 1) or -KT8 (sign -1, the residual's) of the current inputs at element length l, computed
        once per (temperatures, l): Q_T is linear in q (ancf_beam.thermal_matrix), and the temperatures are
        held over a communication step (their key is taken when the inputs are set; arrays changed in place
        afterwards need the inputs set again)."""
        inp = self.inputs
        if self._kt_parts is None or self._kt_parts[0] != self._temperature_key:
            self._kt_parts = (self._temperature_key, self.m.elements.thermal_matrix_parts(inp.T0, inp.T1, inp.T2))
            self._kt_cache = None
        if self._kt_cache is None or self._kt_cache[0] != l:
            KT8 = ancf_beam.thermal_matrix_at(self._kt_parts[1], l)
            self._kt_cache = (l, KT8, -KT8)
        return self._kt_cache[1] if sign > 0 else self._kt_cache[2]

    def saddle_values(self, q, v, lam, t, cM, cC, cK):
        """Values of [[S, Phi_q^T], [Phi_q, 0]], S = cM M + cC C + cK (K_t + H), on ``saddle_layout``, and
        the diagonal of S (generalized_alpha's fast path).

        The element blocks are cK dQ/dq (24 x 24) plus (cM M8 + cC C8 + cK (K8 - KT8)) (x) I3; one weighted
        bincount sums them with the hub, tip and constraint blocks into the fixed pattern.
        """
        m = self.m
        n = m.config.elements
        d = self._at(t)
        q_e = q[m.dofs]
        _, E = m.elements.elastic_forces(q_e, d["l"], jacobian=True)
        S8 = cM * d["M8"]
        if m.thermal:
            S8 = S8 - cK * self._thermal_matrix(d["l"])
        if d["C8"] is not None:
            S8 = S8 + cC * d["C8"] + cK * d["K8"]
        E *= cK
        E5 = E.reshape(n, 8, 3, 8, 3)
        for i in range(3):                   # + S8 (x) I3: three strided adds
            E5[:, :, i, :, i] += S8
        _, Jb, Hb = self.constraint_blocks(q, t, lam)
        Jv = Jb.ravel()[m.constraint_G_nonzero]
        w = np.concatenate([E.ravel(), cM * m.fixed_mass_values, cK * Hb.ravel()[m.constraint_H_nonzero], Jv, Jv])
        data = np.bincount(m.saddle_slot, weights=w, minlength=m.saddle_nnz)
        return data, data[m.saddle_diag_slots]

    # ---- the compiled path (kernels given): same signatures and results as the numpy methods above
    def _forces_compiled(self, q, v, t, jacobian):
        if jacobian:        # the sparse tangent: only the integrator's generic path asks for it
            return _BoomProblem.forces(self, q, v, t, True)
        nb, m = self._nb, self.m
        l, inertia = nb.at(t, self)
        f = nb.k.beam_forces(q, v, nb.off, l, nb.Kg, nb.K0, nb.thermal, inertia, nb.T8, nb.tip0,
                             self._inputs.tip_force, nb.n_coords)
        if m.hub_free and self._hub_torque_on:
            f[:12] -= rigid_hub.torque_generalized_force(q[:12], self._inputs.hub_torque, m.config.hub_height)
        return f, None, None

    def _mass_product_compiled(self, a, t):
        nb = self._nb
        nb.at(t, self)
        return nb.k.mass_product(a, nb.off, nb.n, nb.M8, nb.hub_free, nb.hub_mass, nb.tip0, nb.tip_mass,
                                 nb.n_coords)

    def _constraint_residual_compiled(self, q, t, lam):
        nb = self._nb
        qh = q if nb.hub_free else self._hub(q, t)[0]
        return nb.k.constraint_residual(q, qh, nb.off, lam, nb.H_rows, nb.H_cols, nb.H_vals, nb.form_b, nb.form_c,
                                        nb.width, nb.n_coords)

    def newton_residual(self, q, v, a, lam, t):
        """(f, Phi, Phi_q^T lam, M a): forces(q, v, t, False)[0], constraint_residual(q, t, lam) and
        mass_product(a, t) of one Newton iteration, as one compiled call on the compiled path (an optional
        fast path for the integrator: the three separate calls cost it three call overheads)."""
        if not self.compiled or (self.m.hub_free and self._hub_torque_on):
            f = self.forces(q, v, t, False)[0]
            Phi, cf = self.constraint_residual(q, t, lam)
            return f, Phi, cf, self.mass_product(a, t)
        nb = self._nb
        l, inertia = nb.at(t, self)
        qh = q if nb.hub_free else self._hub(q, t)[0]
        return nb.k.newton_residual(q, v, a, lam, qh, nb.off, l, nb.Kg, nb.K0, nb.thermal, inertia, nb.M8, nb.T8,
                                    nb.tip0, self._inputs.tip_force, nb.hub_free, nb.hub_mass, nb.tip_mass, nb.H_rows,
                                    nb.H_cols, nb.H_vals, nb.form_b, nb.form_c, nb.width, nb.n_coords)

    def _saddle_values_compiled(self, q, v, lam, t, cM, cC, cK):
        nb = self._nb
        l, inertia = nb.at(t, self)
        qh = q if nb.hub_free else self._hub(q, t)[0]
        return nb.k.saddle_values(q, nb.off, l, nb.Kg, nb.K0, nb.rows(l), nb.sgn, nb.thermal, inertia, nb.M8, nb.T8,
                                  float(cM), float(cC), float(cK), qh, nb.off, lam, nb.H_rows, nb.H_cols, nb.H_vals,
                                  nb.form_b, nb.hessian_nonzero, nb.width, nb.G_nonzero, nb.fixed_mass_values,
                                  nb.slot, nb.nnz, nb.diag_slots)

    def rotation(self, q, t):
        """Hub frame [u, v, (r_j - r_i)/L-bar] (3 x 3) at (q, t), or None for a clamped hub.

        generalized_alpha turns a reused iteration matrix with the hub (GeneralizedAlpha._rotation): the
        whole craft spins, and a one-step-old matrix is only a good one once turned.
        """
        m = self.m
        if m.config.hub == "clamped":
            return None
        return rigid_hub._hub_frame_kernel(self._hub(q, t)[0], m.config.hub_height)

    # ---- constraints
    def _hub(self, q, t):
        m = self.m
        if m.hub_free:
            return q[:12], None, None
        if m.config.hub == "spin-driven":
            if self._spin_cache is None or self._spin_cache[0] != t:
                self._spin_cache = (t, rigid_hub.prescribed_spin(t, m.config.spin_rate, m.config.hub_height))
            return self._spin_cache[1]
        return m.qh0, np.zeros(12), np.zeros(12)

    def constraint_blocks(self, q, t, lam=None):
        """(Phi, G, H): values, the dense Jacobian block G = dPhi/de[:w] and, with lam, the dense block H.

        Constraints touch only the hub and node 1, i.e. the leading w = 24 (free hub) or 12 coordinates.
        Every constraint is at most quadratic in x = [q_hub, q_1], Phi_k = 1/2 x.H_k x + b_k.x + c_k with
        constant H_k, b_k, c_k (BoomStructure._setup_constraint_form), so one matrix-vector product gives
        Phi_x = H x + b and Phi = 1/2 (Phi_x + b).x + c, and H = lam . H_k; no per-call validation or
        3-vector arithmetic in this hot path (6 calls per step).
        """
        m = self.m
        nb0 = m.beam_slice.start
        x = np.concatenate([self._hub(q, t)[0], q[nb0:nb0 + 12]])
        Gx = (m.constraint_form_H @ x).reshape(m.n_constraints, 24) + m.constraint_form_b
        Phi = 0.5 * ((Gx + m.constraint_form_b) @ x) + m.constraint_form_c
        w = m.constraint_width
        H = None if lam is None else (lam @ m.constraint_hessian_basis).reshape(w, w)
        return Phi, Gx[:, 24 - w:], H

    def constraints(self, q, t, lam=None):
        m = self.m
        Phi, G, H = self.constraint_blocks(q, t, lam)
        J = m.leading_block(G, rows=m.n_constraints)
        return Phi, J, (None if H is None else m.leading_block(H, rows=m.n_coords))

    def constraint_residual(self, q, t, lam):
        """(Phi, Phi_q^T lam): the constraint part of the Newton residual, with no sparse matrix built."""
        m = self.m
        Phi, G, _ = self.constraint_blocks(q, t)
        f = np.zeros(m.n_coords)
        f[:m.constraint_width] = lam @ G
        return Phi, f

    def constraint_velocity_rhs(self, q, t):
        m = self.m
        if m.config.hub != "spin-driven":
            return np.zeros(m.n_constraints)
        # Phi_joint(qh(t), q1): Phi_t = J_hub qh_dot
        qh, qh_d, _ = self._hub(q, t)
        nb0 = m.beam_slice.start
        _, Jh, _, _ = m.joint(qh, q[nb0:nb0 + 12])
        return -Jh @ qh_d

    def constraint_acceleration_rhs(self, q, v, t):
        """gamma with Phi_q a = gamma; all constraints are quadratic, so gamma = -(d/dt Phi_q) q_dot (...)."""
        m = self.m
        nb0 = m.beam_slice.start
        qh, qh_d, qh_dd = self._hub(q, t)
        if m.hub_free:
            qh_d = v[:12]
        q1, q1_d = q[nb0:nb0 + 12], v[nb0:nb0 + 12]
        gam = []
        if m.hub_free:
            gam.append(-rigid_hub.rigid_body_velocity_terms(qh, qh_d, m.config.hub_height))
        g = -m.joint_velocity_terms(qh, q1, qh_d, q1_d)
        if m.config.hub == "spin-driven":
            _, Jh, _, _ = m.joint(qh, q1)
            g = g - Jh @ qh_dd
        gam.append(g)
        return np.concatenate(gam)


class BoomStructure:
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
        # culprit of a failed test (and pass an overflowing sum of finite values)
        try:
            T0, T1, T2, tip, torque = (np.asarray(x, dtype=float) for x in (inputs.T0, inputs.T1, inputs.T2,
                                                                          inputs.tip_force, inputs.hub_torque))
            if (T0.shape == T1.shape == T2.shape == (self.n_nodes,) and T0.min() > 0.0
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
            bad = np.flatnonzero(~np.isfinite(arr))
            if bad.size:
                raise ValueError(f"{name}[{bad[0] + 1}] is {arr[bad[0]]}")

    # ---- initial state
    def _root_frame(self, qh):
        u, v = qh[6:9], qh[9:12]
        w = (qh[3:6] - qh[0:3]) / self.config.hub_height
        root = 0.5 * (qh[0:3] + qh[3:6]) + self.config.hub_radius * u
        return root, u, v, w

    def _joint_equilibrium(self, q, qh, l, load):
        """Newton on Q(q) + load(q) = -Phi_q^T lam with the real joint (Eq. 30) to the hub held at qh.

        ``load(q)`` returns (f, K_f): the extra generalised force on the beam coordinates [N] and its
        tangent (sparse or None).  Converged when the increment is at round-off; the residual test alone
        cannot be reached for the 1 cm elements of a short start (EA/l x eps x |q| ~ 1e-9 N > 1e-12 of the
        load), where it would run all STATIC_MAX_ITER iterations on round-off (measured: 5 iterations do).
        Returns the equilibrium q.
        """
        nb = q.size
        lam = np.zeros(self.n_joint)
        for _ in range(STATIC_MAX_ITER):
            Q_e, dQ_e = self.elements.elastic_forces(self.mesh.gather(q), l, jacobian=True)
            Phi, _, Jn, H = self.joint(qh, q[:12], lam=lam)
            f, K_f = load(q)
            r = self.mesh.scatter_vector(Q_e) + f
            r[:12] += Jn.T @ lam
            K = self.mesh.assemble_matrix(dQ_e)
            if K_f is not None:
                K = K + K_f
            K = K.tolil()
            K[:12, :12] = K[:12, :12] + H[12:, 12:]
            Jfull = sp.lil_matrix((self.n_joint, nb))
            Jfull[:, :12] = Jn
            A = sp.bmat([[K.tocsc(), Jfull.T.tocsc()], [Jfull.tocsc(), None]], format="csc")
            dx = sp.linalg.spsolve(A, -np.concatenate([r, Phi]))
            q = q + dx[:nb]
            lam = lam + dx[nb:]
            scale = max(np.abs(f).max(), 1e-300)
            dq = np.linalg.norm(dx[:nb])
            qn = 1.0 + np.linalg.norm(q)
            if dq <= 1e-14 * qn or (np.linalg.norm(r) <= STATIC_TOL * scale and dq < 1e-12 * qn):
                break
        return q

    def _static_deflection(self, qb_straight, qh, L, P_dir):
        """Static shape under a tip force along P_dir giving the requested tip deflection.

        Equilibrium Q(q) - F = -Phi_q^T lam with the real joint (Eq. 30) to the hub held at its start
        placement, so the root gradients r_y1, r_z1 stretch and shear as they will in the dynamics; the
        tip force is found by secant iteration on the tip deflection.
        """
        c = self.config
        target = c.initial_tip_deflection
        if target == 0.0:
            return qb_straight
        n = c.elements
        l = L / n
        nb = qb_straight.size
        tip = slice(12 * n, 12 * n + 3)

        def solve(P, q):
            f_ext = np.zeros(nb)
            f_ext[tip] = -P * P_dir
            q = self._joint_equilibrium(q, qh, l, lambda _: (f_ext, None))
            return q, float(P_dir @ (q[tip] - q[0:3]))

        EI = c.youngs_modulus * (self.section.I_yy if abs(P_dir[2]) >= abs(P_dir[1]) else self.section.I_zz)
        P0 = 3.0 * EI * target / L**3
        q1, d1 = solve(P0, qb_straight)
        P1 = P0 * target / d1
        q2, d2 = solve(P1, q1)
        for _ in range(DEFLECTION_SECANT_ITER):
            if abs(d2 - target) <= 1e-12 * abs(target):
                break
            P0, d1, P1 = P1, d2, P1 + (target - d2) * (P1 - P0) / (d2 - d1)
            q2, d2 = solve(P1, q2)
        return q2

    def _mass_centre(self, qb, qh, L):
        """Centre of mass [m] of hub (its axis midpoint), boom (exact mass quadrature) and tip mass."""
        c = self.config
        n = c.elements
        zero = np.zeros_like(qb)
        pos, _, mass = self.elements.material_points(self.mesh.gather(qb), self.mesh.gather(zero), L / n, 0.0)
        first = (mass[:, None] * pos).sum(axis=0) + c.tip_mass * qb[12 * n:12 * n + 3] \
            + c.hub_mass * 0.5 * (qh[0:3] + qh[3:6])
        return first / (mass.sum() + c.tip_mass + c.hub_mass)

    def _steady_spin_shape(self, qb, qh, L, omega, centre):
        """The boom's relative equilibrium when the craft spins steadily at omega [rad/s] about ``centre``.

        Every material point then moves on a circle, a = omega x (omega x (r - centre)), and since the ANCF
        shape functions reproduce translations, the generalised acceleration is that map applied to every
        coordinate triple (positions about ``centre``, gradients about the origin): a_c = W2 (q - q_c) with
        W2 = [omega x]^2.  The equilibrium Q(q) + M_b a_c(q) = -Phi_q^T lam (M_b: beam and tip mass; hub held
        at its start placement, as in ``_static_deflection``) is the centrifugally stretched boom, so the run
        starts on the steady spin instead of releasing it (solver.spin_start = "steady").
        """
        c = self.config
        n = c.elements
        l = L / n
        M8 = self.elements.inertia_matrices(l, 0.0, 0.0, scalar=True)[0]
        tip = np.arange(12 * n, 12 * n + 3)
        Mb = (self.mesh.assemble_matrix(ancf_beam.expand_scalar(M8))
              + sp.csr_matrix((np.full(3, c.tip_mass), (tip, tip)), shape=(qb.size, qb.size))).tocsr()
        W = np.array([[0.0, -omega[2], omega[1]], [omega[2], 0.0, -omega[0]], [-omega[1], omega[0], 0.0]])
        W2 = W @ W
        shift = np.zeros((n + 1, 4, 3))
        shift[:, 0] = centre                             # positions about the centre, gradients about 0
        shift = shift.ravel()
        K_W = sp.kron(sp.identity(4 * (n + 1)), sp.csr_matrix(W2))          # d a_c / dq
        K_f = (Mb @ K_W).tocsr()

        def load(q):
            return Mb @ ((q - shift).reshape(-1, 3) @ W2.T).ravel(), K_f

        return self._joint_equilibrium(qb, qh, l, load)

    def _frozen_shape_velocity(self, qb, L, L_d):
        """Nodal rates for a deflected shape at rest in space while the mesh moves (x_dot_k = (k-1) l_dot).

        The rate of node k is x_dot_k times the spatial x-derivative of its coordinates; the derivative of the
        interpolated field is taken by central differences across the node (mean of both sides).
        """
        n = self.config.elements
        l, l_d = L / n, L_d / n
        qd = np.zeros_like(qb)
        if l_d == 0.0:
            return qd
        dx = 1e-6 * l
        for k in range(1, n + 1):
            xk = k * l
            plus = _interpolate_field(qb, l, n, min(xk + dx, n * l))
            minus = _interpolate_field(qb, l, n, xk - dx)
            span = min(xk + dx, n * l) - (xk - dx)
            qd[12 * k:12 * k + 12] = k * l_d * (plus - minus) / span
        return qd

    def initial_state(self) -> StructuralState:
        """Consistent initial state at t = 0 (positions, velocities, accelerations, multipliers)."""
        c = self.config
        n = c.elements
        L, L_d, _ = self.length(0.0)
        qh = self.qh0.copy()
        root, u, v, w = self._root_frame(qh)
        qb = self.mesh.reference_configuration(L, root=root, axis=u, y_axis=v)
        qb = self._static_deflection(qb, qh, L, w)
        qd_b = self._frozen_shape_velocity(qb, L, L_d)
        q = np.zeros(self.n_coords)
        qd = np.zeros(self.n_coords)
        q[self.beam_slice] = qb
        qd[self.beam_slice] = qd_b
        if self.hub_free:
            q[:12] = qh
        spinning = c.spin_rate != 0.0 and c.hub != "clamped"
        steady = spinning and c.spin_start == "steady"
        omega = c.spin_rate * w
        if spinning:
            centre = 0.5 * (qh[0:3] + qh[3:6])
            if steady:
                # a free craft turns about its centre of mass (the hub centre for a driven hub)
                spin_centre = self._mass_centre(qb, qh, L) if self.hub_free else centre
                qb = self._steady_spin_shape(qb, qh, L, omega, spin_centre)
                q[self.beam_slice] = qb
            if self.hub_free:
                qd[:12] = rigid_hub.rigid_velocity(qh, omega, np.zeros(3))
            nodes = qb.reshape(n + 1, 4, 3)
            spin = np.empty_like(nodes)
            spin[:, 0] = np.cross(omega, nodes[:, 0] - centre)
            spin[:, 1:] = np.cross(omega, nodes[:, 1:])
            qd[self.beam_slice] += spin.ravel()
        self.problem.inputs = self._neutral_inputs()
        alpha = self.integrator.initialize(self.problem, 0.0, q, qd)
        if steady:
            # on the steady spin every coordinate triple's acceleration turns with the craft: da/dt = omega x a
            tri = self.problem.rotating_triples
            tri = tri[tri.max(axis=1) < self.n_coords]
            jerk = np.zeros(self.n_coords)
            jerk[tri] = np.cross(omega, alpha.a[tri])
            alpha = dataclasses.replace(alpha, jerk=jerk)
        return StructuralState(alpha=alpha)

    # ---- time stepping
    def advance(self, state: StructuralState, t_end: float, inputs: StructuralInputs, *,
                max_attempts: int | None = None) -> StructuralState:
        """Integrate from state.alpha.t to t_end with sub-steps of at most solver.time_step.

        ``max_attempts`` bounds the step attempts (accepted and rejected) of this call: past it
        ``StructuralWorkBudgetError`` is raised, so that a caller (the FMU's fmi2DoStep) cannot hang.
        """
        self.check_inputs(inputs)
        if not np.isfinite(t_end) or t_end < state.alpha.t:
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
            if self.stepper is not None:
                alpha, stats = self.stepper.advance(state.alpha, t_end, h, h_min=h_min, tolerance=tolerance,
                                                    max_attempts=max_attempts)
            else:
                alpha, stats = self.integrator.advance(self.problem, state.alpha, t_end, h, h_min=h_min,
                                                       tolerance=tolerance,
                                                       error_scale=self.error_scale if adaptive else None,
                                                       max_attempts=max_attempts)
        except WorkBudgetExceeded as exc:
            raise StructuralWorkBudgetError(f"structural solver stopped: {exc}") from exc
        except NewtonFailure as exc:
            raise StructuralSolverError(f"structural solver failed: {exc}") from exc
        if not np.all(np.isfinite(alpha.q)):
            raise StructuralSolverError(f"structural solution is not finite at t={alpha.t}")
        return StructuralState(alpha=alpha, newton_iterations=stats.newton_iterations,
                               rejected_steps=stats.rejected, newton_failures=stats.rejected - stats.error_rejected,
                               steps=stats.steps)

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
    def hub_coordinates(self, state):
        """(q_hub, q_hub_dot) at the state's time."""
        a = state.alpha
        if self.hub_free:
            return a.q[:12], a.v[:12]
        qh, qh_d, _ = self.problem._hub(a.q, a.t)
        return qh, qh_d

    def outputs(self, state: StructuralState) -> dict:
        """Named outputs of the state (see the module docstring of the FMU for the list)."""
        a = state.alpha
        nodes = a.q[self.beam_slice].reshape(self.config.elements + 1, 4, 3)
        scalars = self.stepper.outputs(a) if self.stepper is not None else self._scalar_outputs(state)
        return {
            "rz": nodes[:, 3].copy(),
            "tip_position": nodes[-1, 0].copy(),
            **scalars,
            "newton_iterations": int(state.newton_iterations),
            "rejected_steps": int(state.rejected_steps),
            "newton_failures": int(state.newton_failures),
            "structural_steps": int(state.steps),
            "step_size": float(a.h_last),
        }

    def _scalar_outputs(self, state: StructuralState) -> dict:
        """The scalar outputs that depend on the state (compiled: CompiledAdvance.outputs, step_nb.outputs)."""
        c = self.config
        a = state.alpha
        n = c.elements
        qb = a.q[self.beam_slice]
        nodes = qb.reshape(n + 1, 4, 3)
        qh, qh_d = self.hub_coordinates(state)
        A = rigid_hub._hub_frame_kernel(qh, c.hub_height)        # qh is the solver's: no validation
        d = A.T @ (nodes[-1, 0] - nodes[0, 0])
        L, L_d, _ = self.length(a.t)
        angle_unsigned, angle_planar = rigid_hub._attitude_kernel(A[:, 2])
        Phi = self.constraint_values(a.q, a.t)
        if self.problem.compiled:
            T_boom, U = self.problem._nb.energies(a.q, a.v, a.t, self.problem)
            T = self._kinetic_energy_rest(state, float(T_boom))
        else:
            T, U = self.kinetic_energy(state), float(self.elements.strain_energy(self.mesh.gather(qb), L / n))
        return {
            "tip_deflection_y": float(d[1]),
            "tip_deflection_z": float(d[2]),
            "hub_attitude_angle": float(angle_planar if c.spin_rate == 0.0 else angle_unsigned),
            # rate of turn about the hub axis: u_dot = omega x u, so u_dot . v = omega . (u x v) = omega . z_bar
            "hub_spin_rate": float(qh_d[6:9] @ qh[9:12]),
            "boom_length": float(L),
            "boom_length_rate": float(L_d),
            "kinetic_energy": T,
            "strain_energy": U,
            "constraint_residual": float(np.max(np.abs(Phi))),
        }

    def constraint_values(self, q, t):
        """Phi(q, t) of all constraints, without Jacobians (for the output residual)."""
        return self.problem.constraint_blocks(np.asarray(q, dtype=float), t)[0]

    def kinetic_energy(self, state) -> float:
        """Material kinetic energy of boom (including the mesh motion), tip mass and hub [J].

        Boom: T = 1/2 qd^T M qd + qd^T G1 q + 1/2 q^T G2 q with the element velocity matrices (scalar 8 x 8
        factors, so no quadrature at run time); equal to 1/2 int rho |N qd + N_dot q|^2 dV.
        """
        c = self.config
        a = state.alpha
        n = c.elements
        L, L_d, L_dd = self.length(a.t)
        l, l_d = L / n, L_d / n
        qb, vb = a.q[self.beam_slice], a.v[self.beam_slice]
        E = self.mesh.gather(qb).reshape(n, 8, 3)
        Ed = self.mesh.gather(vb).reshape(n, 8, 3)
        d = self.problem._at(a.t)            # the integrator's last time: cached
        # sum_n tr(Ed^T M8 Ed) as element-wise products of batched matmuls (a three-operand einsum is ~10x slower)
        T = 0.5 * float(np.sum(Ed * (d["M8"] @ Ed)))
        if self.moving and l_d != 0.0:
            G1 = 0.5 * d["C8"]                # G1 = C_e / 2 (exactly: C8 = 2 (l_dot/l) F phipsi)
            G2 = self.elements.velocity_matrices(l, l_d, scalar=True)[1]
            T += float(np.sum(Ed * (G1 @ E))) + 0.5 * float(np.sum(E * (G2 @ E)))
        return self._kinetic_energy_rest(state, T)

    def _kinetic_energy_rest(self, state, T):
        """T plus the kinetic energy of the tip mass and (free) hub [J]."""
        c = self.config
        n = c.elements
        vb = state.alpha.v[self.beam_slice]
        T += 0.5 * c.tip_mass * float(vb[12 * n:12 * n + 3] @ vb[12 * n:12 * n + 3])
        if self.hub_free:       # a clamped or spin-driven hub is driven, not part of the dynamic system
            qh, qh_d = self.hub_coordinates(state)
            T += 0.5 * float(qh_d @ self._hub_mass @ qh_d)
        return T

    def momentum(self, state):
        """(linear [kg m/s], angular about the origin [kg m2/s]) of hub, boom and tip mass."""
        c = self.config
        a = state.alpha
        n = c.elements
        L, L_d, _ = self.length(a.t)
        qb, vb = a.q[self.beam_slice], a.v[self.beam_slice]
        pos, vel, mass = self.elements.material_points(self.mesh.gather(qb), self.mesh.gather(vb), L / n, L_d / n)
        P = (mass[:, None] * vel).sum(axis=0)
        H = np.cross(pos, mass[:, None] * vel).sum(axis=0)
        rt, vt = qb[12 * n:12 * n + 3], vb[12 * n:12 * n + 3]
        P = P + c.tip_mass * vt
        H = H + c.tip_mass * np.cross(rt, vt)
        if self.hub_free:       # only a free hub is part of the dynamic system
            qh, qh_d = self.hub_coordinates(state)
            Ph, Hh = rigid_hub.momentum(qh, qh_d, c.hub_mass, c.hub_radius)
            P, H = P + Ph, H + Hh
        return P, H


def _hermite(xi, l):
    """Cubic Hermite functions N1, N2, N5, N6 of Eq. (6) and their xi-derivatives."""
    N = np.array([1 - 3 * xi**2 + 2 * xi**3, l * (xi - 2 * xi**2 + xi**3), 3 * xi**2 - 2 * xi**3, l * (-xi**2 + xi**3)])
    dN = np.array([-6 * xi + 6 * xi**2, l * (1 - 4 * xi + 3 * xi**2), 6 * xi - 6 * xi**2, l * (-2 * xi + 3 * xi**2)])
    return N, dN


def _interpolate_field(qb, l, n, x):
    """Nodal-type coordinates [r, r_x, r_y, r_z] of the ANCF field at axial position x (0 <= x <= n l)."""
    j = min(int(x // l), n - 1)
    xi = (x - j * l) / l
    a = qb[12 * j:12 * j + 12].reshape(4, 3)
    b = qb[12 * j + 12:12 * j + 24].reshape(4, 3)
    N, dN = _hermite(xi, l)
    r = N[0] * a[0] + N[1] * a[1] + N[2] * b[0] + N[3] * b[1]
    r_x = (dN[0] * a[0] + dN[1] * a[1] + dN[2] * b[0] + dN[3] * b[1]) / l
    r_y = (1 - xi) * a[2] + xi * b[2]
    r_z = (1 - xi) * a[3] + xi * b[3]
    return np.concatenate([r, r_x, r_y, r_z])
