"""What BoomStructure reports of a state (its outputs, energies and momentum), as a mixin of BoomStructure.

The scalar outputs come from one compiled call (compiled_advance.CompiledAdvance.outputs, step_nb.outputs) when
the stepper runs, else from the numpy reference here (``_scalar_outputs``).
"""
from __future__ import annotations

import numpy as np

from fmus.structural import rigid_hub
from fmus.structural.structural_config import StructuralState


class OutputsMixin:
    """BoomStructure's outputs of a state (module docstring)."""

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
