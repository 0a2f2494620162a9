"""Benchmark of the generalized-alpha solver on a boom-sized surrogate problem (prints figures, asserts nothing).

Run:  cd /work/main && /tmp/venv/bin/python benchmarks/bench_generalized_alpha.py [--steps 10000]

The surrogate has the structure and the scales of the paper's spacecraft at 10 elements: a free rigid hub
(12 natural coordinates, 500 kg, 6 rigid-body constraints, fmus/structural/rigid_hub.py), 11 ANCF-type nodes
(12 coordinates each) joined to the hub by the 6 joint constraints of Eq. (30), the consistent ANCF mass
matrix of the 24-coordinate element (THEORY_NOTES (b)) for the tube of THEORY_NOTES (f) and a 1.5 kg tip mass.
Its stiffness is a *linear* stand-in (axial EA, Hermite bending EI in two planes, and the cross-section
gradient stiffness E A l of the continuum element), so the element evaluation costs next to nothing and the
timings isolate the solver: residual assembly, sparse LU, solves, convergence logic.  The mass and
stiffness ranges (1e-9 kg m^2 gradient inertia next to a 500 kg hub; 2e6 N/m axial next to 2e2 N/m bending)
are the ones the real boom has.  Wall times depend on the machine and its load: compare ratios within a run.
"""
import argparse
import time

import numpy as np
import scipy.sparse as sp

from fmus.structural import rigid_hub as rh
from fmus.structural import generalized_alpha as ga_mod
from fmus.structural.generalized_alpha import GeneralizedAlpha

# tube of THEORY_NOTES (f) and the hub of section 4
E, RHO = 1.52e11, 8030.0                 # Young's modulus [Pa] and density [kg/m3] giving EI = 84 N m2, rho A = 0.0976 kg/m
AREA, INERTIA = 1.2155e-5, 5.520e-10     # [m2], [m4]
HUB_MASS, HUB_RADIUS, HUB_HEIGHT, TIP_MASS = 500.0, 1.5, 2.0, 1.5
LENGTH, ELEMENTS = 7.5, 10


def hermite_mass(l):
    """4 x 4 consistent mass integrals of (N1, N2, N5, N6) over xi in [0, 1] (THEORY_NOTES (b))."""
    return np.array([[13 / 35, 11 * l / 210, 9 / 70, -13 * l / 420],
                     [11 * l / 210, l * l / 105, 13 * l / 420, -l * l / 140],
                     [9 / 70, 13 * l / 420, 13 / 35, -11 * l / 210],
                     [-13 * l / 420, -l * l / 140, -11 * l / 210, l * l / 105]])


def element_matrices(l):
    """(M_e, K_e) 24 x 24 of the surrogate element, nodal order [r, r_x, r_y, r_z] x 2 nodes."""
    I3 = np.eye(3)
    # centreline: Hermite functions act on the (r, r_x) pairs of both nodes -> indices 0..5 and 12..17
    cen = [0, 1, 2, 3, 4, 5, 12, 13, 14, 15, 16, 17]
    M = np.zeros((24, 24))
    M[np.ix_(cen, cen)] = RHO * AREA * l * np.kron(hermite_mass(l), I3)
    lin = np.array([[1 / 3, 1 / 6], [1 / 6, 1 / 3]])
    for g in (6, 9):                       # r_y and r_z pairs
        idx = [g, g + 1, g + 2, g + 12, g + 13, g + 14]
        M[np.ix_(idx, idx)] += RHO * INERTIA * l * np.kron(lin, I3)
    K = np.zeros((24, 24))
    # axial stretch of the chord along X: EA/l
    bx = np.zeros(24)
    bx[12], bx[0] = 1.0 / l, -1.0 / l
    K += E * AREA * l * np.outer(bx, bx)
    # Hermite bending in the X-Y and X-Z planes (deflection component c, slope = c-component of r_x)
    kb = E * INERTIA / l**3 * np.array([[12, 6 * l, -12, 6 * l], [6 * l, 4 * l * l, -6 * l, 2 * l * l],
                                        [-12, -6 * l, 12, -6 * l], [6 * l, 2 * l * l, -6 * l, 4 * l * l]])
    for c in (1, 2):
        idx = [c, 3 + c, 12 + c, 15 + c]
        K[np.ix_(idx, idx)] += kb
    # cross-section gradients: transverse normal/shear strains of the continuum element, stiffness ~ E A l
    for g in (6, 9):
        idx = [g, g + 1, g + 2, g + 12, g + 13, g + 14]
        K[np.ix_(idx, idx)] += E * AREA * l * np.kron(lin, I3)
    return M, K


class SurrogateBoom:
    """Free hub + 10-element boom surrogate as a DAEProblem (see module docstring)."""

    def __init__(self, elements=ELEMENTS):
        n_nodes = elements + 1
        self.n_coords = 12 + 12 * n_nodes
        self.n_constraints = 12
        l = LENGTH / elements
        Me, Ke = element_matrices(l)
        n = self.n_coords
        M = np.zeros((n, n))
        K = np.zeros((n, n))
        M[:12, :12] = rh.mass_matrix(HUB_MASS, HUB_RADIUS)
        for e in range(elements):
            s = slice(12 + 12 * e, 12 + 12 * e + 24)
            M[s, s] += Me
            K[s, s] += Ke
        tip = 12 + 12 * elements
        M[tip:tip + 3, tip:tip + 3] += TIP_MASS * np.eye(3)
        self.M = sp.csr_matrix(M)
        self.K = sp.csr_matrix(K)
        self.zero = sp.csr_matrix((n, n))
        qh = rh.initial_hub_coordinates(HUB_HEIGHT)
        q = np.zeros(n)
        q[:12] = qh
        for k in range(n_nodes):
            q[12 + 12 * k:24 + 12 * k] = np.concatenate([[HUB_RADIUS + k * l, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
        self.q_ref = q
        self.f_ref = self.K @ q
        self.tip = tip

    def mass(self, t):
        return self.M

    def forces(self, q, v, t, jacobian):
        f = self.K @ q - self.f_ref
        return (f, self.K, self.zero) if jacobian else (f, None, None)

    def constraints(self, q, t, lam=None):
        Pr, Jr, Hr = rh.rigid_body_constraints(q[:12], HUB_HEIGHT, None if lam is None else lam[:6])
        Pj, Jh, Jn, Hj = rh.joint_constraints(q[:12], q[12:24], HUB_RADIUS, None if lam is None else lam[6:])
        # the sparsity pattern is fixed: fill a preallocated CSR matrix in place instead of building one
        # (constructing scipy sparse matrices costs ~0.1 ms per call, more than the rest of an iteration)
        if not hasattr(self, "_J"):
            n = self.n_coords
            dense = np.zeros((12, n))
            dense[:, :24] = 1.0
            self._J = sp.csr_matrix(dense)                 # rows 0-5: hub columns only, stored as explicit zeros
            dense_h = np.zeros((n, n))
            dense_h[:24, :24] = 1.0
            self._H = sp.csr_matrix(dense_h)
        Jd = np.zeros((12, 24))
        Jd[:6, :12] = Jr
        Jd[6:, :12] = Jh
        Jd[6:, 12:] = Jn
        J = self._J.copy()
        J.data[:] = Jd.ravel()
        H = None
        if lam is not None:
            Hd = Hj.copy()
            Hd[:12, :12] += Hr
            H = self._H.copy()
            H.data[:] = Hd.ravel()
        return np.concatenate([Pr, Pj]), J, H

    def constraint_velocity_rhs(self, q, t):
        return np.zeros(12)

    def constraint_acceleration_rhs(self, q, v, t):
        return -np.concatenate([rh.rigid_body_velocity_terms(q[:12], v[:12], HUB_HEIGHT),
                                rh.joint_velocity_terms(q[:12], q[12:24], v[:12], v[12:24], HUB_RADIUS)])


def callback_time(stats):
    """Wall time spent inside the problem's callbacks [s]."""
    return stats.time_residual + stats.time_jacobian


def run(problem, solver, steps, h, label):
    """Initialise with a 1 cm/s transverse tip velocity and integrate `steps` steps; print the figures."""
    v0 = np.zeros(problem.n_coords)
    v0[problem.tip + 2] = 0.01
    st = solver.initialize(problem, 0.0, problem.q_ref, v0, h_start=h)
    t0 = time.perf_counter()
    st, stats = solver.advance(problem, st, steps * h, h)
    wall = time.perf_counter() - t0
    overhead = wall - callback_time(stats) - stats.time_factorization
    print(f"{label}: {stats.steps} steps in {wall:.2f} s ({1e3 * wall / stats.steps:.3f} ms/step), "
          f"{stats.newton_iterations / stats.steps:.2f} iterations/step, {stats.factorizations} factorisations, "
          f"rejected {stats.rejected}, max|Phi| {stats.max_constraint_norm:.1e}")
    print(f"    callbacks {callback_time(stats):.2f} s; solver overhead {1e3 * overhead / stats.newton_iterations:.3f} "
          f"ms/iteration (of which LU solves {1e3 * stats.time_solve / stats.newton_iterations:.3f}); "
          f"factorisation {1e3 * stats.time_factorization / max(stats.factorizations, 1):.3f} ms each")
    return st, stats


def conditioning(problem, h):
    """Condition numbers of the iteration matrix: unscaled, beta h^2 scaled, scaled + equilibrated."""
    out = []
    for scaled in (False, True):
        solver = GeneralizedAlpha(0.8, scaled=scaled)
        st = solver.initialize(problem, 0.0, problem.q_ref, np.zeros(problem.n_coords))
        A = solver.iteration_matrix(problem, st, h)
        out.append(np.linalg.cond(A.toarray()))
        if scaled:
            n = problem.n_coords
            fac = ga_mod._Factorization(A[:n, :n], A[n:, :n], equilibrate=True)
            out.append(np.linalg.cond(fac.A.toarray()))
    return out


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=10000)
    parser.add_argument("--h", type=float, default=1e-3)
    args = parser.parse_args()
    problem = SurrogateBoom()
    print(f"surrogate boom: {problem.n_coords} coordinates, {problem.n_constraints} constraints, "
          f"nnz(M) = {problem.M.nnz}, nnz(K) = {problem.K.nnz}, h = {args.h} s")
    run(problem, GeneralizedAlpha(0.8), args.steps, args.h, "modified Newton, force_tol 1e-8")
    run(problem, GeneralizedAlpha(0.8, force_tol=1e-6), args.steps, args.h, "modified Newton, force_tol 1e-6")
    run(problem, GeneralizedAlpha(0.8, modified_newton=False), max(args.steps // 10, 100), args.h,
        "full Newton (factorises every iteration)")
    print("condition numbers of the iteration matrix (unscaled / scaled / scaled + equilibrated):")
    for h in (1e-2, 1e-3, 1e-4, 1e-5):
        c = conditioning(problem, h)
        print(f"    h = {h:.0e}: {c[0]:.2e} / {c[1]:.2e} / {c[2]:.2e}")


if __name__ == "__main__":
    main()
