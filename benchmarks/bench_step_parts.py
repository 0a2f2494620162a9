"""What one structural sub-step of the compiled advance is made of: the pieces of step_nb timed one by one.

    .venv/bin/python benchmarks/bench_step_parts.py [--elements 10] [--repeats 3]

At a deploying, heated state of the section-4 run (free hub at 3 rpm, t = 0.5 s), each piece step_nb.advance repeats
is called in a compiled loop (no Python between the calls) and timed on the process's CPU clock (best of
``--repeats``, default 3): the residual (forces, constraint residual, M a and the residual test), an
iteration-matrix build (values and the equilibrated banded LU, and the values alone), the element kernels alone (the
elastic, thermal and moving-mesh forces of the residual, beam_kernels_nb.beam_forces_into; the element forces with
their 24x24 tangents, element_forces), a solve with and without the backward-error check. With the counts per
accepted sub-step of the 10 s section-4 run (benchmarks/bench_compiled_step.py prints them: 3.3 Newton iterations,
so 4.3 residuals and 3.3 solves, 0.33 builds, one checked solve per build), their sum estimates the sub-step. Prints
figures, asserts nothing.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np                                                                  # noqa: E402
from numba import njit                                                              # noqa: E402

from fmus.structural.assembly import BoomStructure, StructuralConfig, StructuralInputs   # noqa: E402

SPIN_3RPM = 3.0 * 2.0 * np.pi / 60.0
PER_SUB_STEP = {"residual": 4.3, "build": 0.33, "solve": 3.3, "check": 0.33}   # section-4, 10 elements, 10 s


def build_and_solve_loops(k):
    """Compiled loops over the step kernel module k (step_nb): ``builds(N, ...)`` calls ``_build`` N times (the
    sum of their infos), ``solves(N, ..., check)`` calls ``_solve`` N times, with ``check`` the backward-error
    check of every solve (the sum of the increments' norms)."""
    @njit
    def builds(N, ip, fp, arrays, held, tb, cache, cst, q, v, lam, t, h):
        l, inertia = k._at(ip, fp, arrays, held, tb, t)
        info = 0
        for _ in range(N):
            info += k._build(ip, fp, arrays, held, tb, cache, cst, q, v, lam, t, h, l, inertia)
        return info

    @njit
    def solves(N, arrays, cache, cst, R, dx, rot, scale, check):
        x = 0.0
        for _ in range(N):
            if check:
                cst[k.C_PENDING] = 1.0
            x += k._solve(arrays, cache, cst, R, dx, False, rot, scale, True)[1]
        return x
    return builds, solves


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--elements", type=int, default=10)
    p.add_argument("--repeats", type=int, default=3, help="timed repeats per piece, best kept (more on a busy machine)")
    args = p.parse_args(argv)
    n = args.elements
    model = BoomStructure(StructuralConfig(hub="free", spin_rate=SPIN_3RPM, thermal_loads=True, elements=n))
    if model.stepper is None:
        raise SystemExit(f"the compiled stepper did not load: {model.kernel_status.message}")
    inputs = StructuralInputs(T0=np.full(n + 1, 300.0), T1=np.linspace(0.0, 5.0, n + 1), T2=np.zeros(n + 1))
    state = model.advance(model.initial_state(), 0.5, inputs).alpha
    sa = model.stepper
    k, lu = sa.k, sa.k.lu
    ip, fp, arrays, tb, cache, cst = sa.ip, sa.fp, sa.model_arrays, sa.time_buffers, sa.cache, sa.cst
    held = sa._inputs()
    q, v, a, lam, t = state.q.copy(), state.v.copy(), state.a.copy(), state.lam.copy(), state.t

    builds, solves = build_and_solve_loops(k)

    @njit
    def residuals(N, ip, fp, arrays, held, tb, q, v, a, lam, t):
        l, inertia = k._at(ip, fp, arrays, held, tb, t)
        nc = q.size
        f, cf, Ma, Phi = np.empty(nc), np.empty(nc), np.empty(nc), np.empty(lam.size)
        work = k._residual_work(ip, lam.size)
        R = np.empty(nc + lam.size)
        floor = np.ones(nc)
        x = 0.0
        for _ in range(N):
            k._residual_parts(ip, fp, arrays, held, tb, q, v, a, lam, t, l, inertia, f, Phi, cf, Ma, work)
            x += lu.residual(Ma, f, cf, Phi, floor, R, 1e-6, 1e-6, 1.0)[2]
        return x

    @njit
    def values(N, ip, fp, arrays, held, tb, q, v, lam, t):
        l, inertia = k._at(ip, fp, arrays, held, tb, t)
        Kg, K0, M8, T8 = tb[0], tb[1], tb[2], tb[3]
        A = k._rows(arrays, tb, l)
        x = 0.0
        for _ in range(N):
            vals, diag = k.bk.saddle_values(q, ip[k.I_OFF], l, Kg, K0, A, arrays[15], True, inertia, M8, T8, 1.0,
                                            1e-3, 1e-6, q[:12], ip[k.I_OFF], lam, arrays[10], arrays[11],
                                            arrays[12], arrays[13], arrays[16], ip[k.I_WIDTH], arrays[17],
                                            arrays[18], arrays[19], ip[k.I_NNZ], arrays[20])
            x += diag[0]
        return x

    @njit
    def forces(N, ip, fp, arrays, held, tb, q, v, lam, t):
        l, inertia = k._at(ip, fp, arrays, held, tb, t)
        Kg, K0, T8 = tb[0], tb[1], tb[3]
        f = np.empty(q.size)
        n = ip[k.I_N]
        work = (np.empty((n, 8, 3)), np.empty((n, 28)), np.empty((n, 36)), np.empty((n, 8, 8)))
        x = 0.0
        for _ in range(N):
            k.bk.beam_forces_into(q, v, ip[k.I_OFF], l, Kg, K0, True, inertia, T8, ip[k.I_TIP0], held[1], f, work)
            x += f[-1]
        return x

    @njit
    def tangents(N, ip, fp, arrays, held, tb, q, v, lam, t):
        l, inertia = k._at(ip, fp, arrays, held, tb, t)
        Kg, K0 = tb[0], tb[1]
        A = k._rows(arrays, tb, l)
        x = 0.0
        for _ in range(N):
            x += k.bk.element_forces(q, ip[k.I_OFF], ip[k.I_N], l, Kg, K0, A, arrays[15], True)[1][0, 0, 0]
        return x

    def best(fn, *fn_args, N):
        fn(1, *fn_args)
        times = []
        for _ in range(args.repeats):
            t0 = time.process_time()
            fn(N, *fn_args)
            times.append((time.process_time() - t0) / N)
        return 1e6 * min(times)

    r = best(residuals, ip, fp, arrays, held, tb, q, v, a, lam, t, N=20000)
    b = best(builds, ip, fp, arrays, held, tb, cache, cst, q, v, lam, t, 1e-3, N=1000)
    sv = best(values, ip, fp, arrays, held, tb, q, v, lam, t, N=1000)
    ef = best(forces, ip, fp, arrays, held, tb, q, v, lam, t, N=20000)
    et = best(tangents, ip, fp, arrays, held, tb, q, v, lam, t, N=1000)
    R = np.random.default_rng(1).standard_normal(q.size + lam.size)
    dx = np.empty_like(R)
    no_rot = np.zeros((0, 3, 3))              # the solves are not turned (the rotations' argument: one per triple)
    s0 = best(solves, arrays, cache, cst, R, dx, no_rot, np.ones(q.size), False, N=20000)
    s1 = best(solves, arrays, cache, cst, R, dx, no_rot, np.ones(q.size), True, N=20000)
    c = PER_SUB_STEP
    total = c["residual"] * r + c["build"] * b + c["solve"] * s0 + c["check"] * (s1 - s0)
    print(f"{n} elements, N = {q.size + lam.size} unknowns; CPU us per call (best of {args.repeats}):")
    print(f"  residual (forces, constraints, M a, test) {r:7.1f}   x {c['residual']} per sub-step = {c['residual'] * r:6.1f}")
    print(f"  iteration matrix and LU                    {b:7.1f}   x {c['build']} = {c['build'] * b:6.1f}"
          f"   (values {sv:.1f}, equilibrated banded LU {b - sv:.1f})")
    print(f"    of which element forces (beam_forces_into) {ef:.1f}; element forces and tangents "
          f"(element_forces) {et:.1f}")
    print(f"  solve                                      {s0:7.1f}   x {c['solve']} = {c['solve'] * s0:6.1f}")
    print(f"  backward-error check of a solve            {s1 - s0:7.1f}   x {c['check']} = {c['check'] * (s1 - s0):6.1f}")
    print(f"  estimated sub-step                                      {total:6.1f} us")


if __name__ == "__main__":
    main()
