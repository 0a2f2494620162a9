"""The DAE of paper Eq. (31) in generalized_alpha's protocol: mass, forces, constraints, and the banded fast path.

Residual (with the tip mass and the external loads of the FMU):
    M(t) e_dd + C(t) e_d + K(t) e + Q(e, t) - Q_T(e, T) - F_ext + Phi_e^T lam = 0,   Phi(e, t) = 0
An effect that is switched off is not assembled: with a fixed length C = K = 0 and they are never built; with no
heating Q_T is never evaluated; a clamped or spin-driven hub has no hub coordinates.  The numpy methods are the
reference; given the compiled kernels (beam_kernels_nb) the Newton iteration's calls are bound to one compiled
call each (``_CompiledPath``).  The model (``assembly.BoomStructure``) owns the patterns and element data.
"""
from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from fmus.structural import ancf_beam, rigid_hub
from fmus.structural.structural_config import StructuralInputs

if TYPE_CHECKING:
    from fmus.structural.assembly import BoomStructure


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
        # the gradient's nonzero structure: constraint_residual_nz here and in the compiled advance (step_nb)
        self.constraint_nz = kernels.constraint_nonzeros(self.H_rows, self.H_cols, self.H_vals, self.form_b)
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
        # the frame each triple turns with (``frames``): 0 the hub's (its coordinates, the joint's rows), 1 + j
        # node j's triad [r_x, r_y, r_z] (its four vectors)
        off = model.beam_slice.start
        groups = np.zeros(len(self.rotating_triples), dtype=np.int64)
        groups[off // 3:N // 3] = 1 + np.arange(N // 3 - off // 3) // 4
        self.rotating_groups = groups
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
        # the key is read only by the thermal matrix (thermal models); count_nonzero is numpy's cheapest "any"
        # (no Python wrapper; nan counts as nonzero, as in any)
        if self.m.thermal:
            asf = np.asarray
            self._temperature_key = (asf(inputs.T0, dtype=float).tobytes(), asf(inputs.T1, dtype=float).tobytes(),
                                     asf(inputs.T2, dtype=float).tobytes())
        else:
            self._temperature_key = None
        self._hub_torque_on = np.count_nonzero(inputs.hub_torque) > 0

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
        Phi, f = np.empty(nb.form_b.shape[0]), np.empty(nb.n_coords)
        nb.k.constraint_residual_nz(q, qh, nb.off, lam, nb.constraint_nz, nb.form_c, nb.width, Phi, f)
        return Phi, f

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

    def frames(self, q, t):
        """(1 + nodes, 3, 3): the hub frame (``rotation``; the identity for a clamped hub), then every node's
        triad [r_x, r_y, r_z] at q, the frames of ``rotating_groups``.

        generalized_alpha turns a reused iteration matrix triple by triple with these frames
        (GeneralizedAlpha._rotation): the craft spins, and the boom's nodes turn with their elastic swing on top
        of it, which the stiff axial and cross-section rows of a one-step-old matrix see (docs/performance.md).
        """
        m = self.m
        nn = m.n_nodes
        F = np.empty((1 + nn, 3, 3))
        hub = self.rotation(q, t)
        F[0] = np.eye(3) if hub is None else hub
        F[1:] = q[m.beam_slice].reshape(nn, 4, 3)[:, 1:, :].transpose(0, 2, 1)
        return F

    def rotation(self, q, t):
        """Hub frame [u, v, (r_j - r_i)/L-bar] (3 x 3) at (q, t), or None for a clamped hub.

        The first of ``frames``.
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
