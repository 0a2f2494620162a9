"""One Newton iteration's residual and one iteration-matrix build of the compiled structural step, piece by piece,
this checkout against an older one in the same process.

    .venv/bin/python benchmarks/bench_residual_parts.py [--old TREE] [--elements 10] [--rounds 7] [--time 0.5]

At the deploying, heated state of the section-4 run that benchmarks/bench_step_parts.py uses (free hub at 3 rpm, the
state at ``--time``), with the time buffers and the modified-Newton LU that state leaves, every piece below is called
in a compiled loop (no Python between calls) and timed on the process's CPU clock; ``--rounds`` rounds, the kernel
versions alternating within each round, best and median per call printed:

  residual      what step_nb._attempt evaluates per Newton iteration: step_nb._residual_parts (forces, hub torque,
                constraint residual, M a) and saddle_lu_nb.residual (R = [s r, Phi], the norms and the force-level
                test)
  parts         the pieces _residual_parts calls (whichever the version has): beam_forces_into, mass_product_into,
                constraint_residual_into (with _hub) and its nonzero-only twin constraint_residual_nz, _hub_torque,
                saddle_lu_nb.residual alone
  build         step_nb._build (values, equilibrated banded LU, frame); values = beam_kernels_nb.saddle_values as
                _build calls it, LU = saddle_lu_nb.factor_into on those values, pair matrices = pair_matrices at l,
                outside = build - values - LU (what the lead's issue-13 note called the build's overhead); the
                build's own overhead is build - (its parts called in sequence in one loop: pair matrices, values,
                LU, frame), the rest of "outside" is what the parts cost each other when they alternate (caches)

``--old TREE``: a checkout (e.g. ``git worktree add /tmp/old main``, or /work/main) whose fmus/structural
{beam_kernels_nb,saddle_lu_nb,step_nb}.py are loaded as a second content-hashed package (jit_cache's rule; its
first load compiles it, ~45 s, later loads come from numba's cache); both versions run on this checkout's packed
arrays (the layout only grows at its end, so an older step_nb reads what it knows).  The largest difference of the
residual vectors R and of the LU factors between the versions is printed (0: the same arithmetic in the same order).
Prints figures, asserts nothing.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import numpy as np                                                                  # noqa: E402
from numba import njit                                                              # noqa: E402

from fmus.structural import jit_cache                                                # noqa: E402
from fmus.structural.assembly import BoomStructure, StructuralConfig, StructuralInputs   # noqa: E402

SPIN_3RPM = 3.0 * 2.0 * np.pi / 60.0


def _load_tree(tree):
    """The step module of another checkout's structural kernel group (a content-hashed package of its own)."""
    loaded = jit_cache._import(jit_cache.STRUCTURAL_GROUP, None, None, "structural kernel of " + str(tree),
                               Path(tree) / "fmus" / "structural")
    module = loaded["step_nb"].module
    if module is None:
        raise SystemExit(loaded["step_nb"].message)
    return module


def _pieces(k):
    """{name: compiled loop(N, ip, fp, arrays, held, tb, cache, cst, q, v, a, lam, t, h, R) -> float} of step module
    k (the pieces its version has)."""
    bk, lu = k.bk, k.lu
    out = {}

    @njit
    def residual(N, ip, fp, arrays, held, tb, cache, cst, q, v, a, lam, t, h, R):
        l, inertia = k._at(ip, fp, arrays, held, tb, t)
        nc = q.size
        f, cf, Ma, Phi = np.empty(nc), np.empty(nc), np.empty(nc), np.empty(lam.size)
        work = k._residual_work(ip, lam.size)
        s = fp[k.F_BETA] * h * h
        x = 0.0
        for _ in range(N):
            k._residual_parts(ip, fp, arrays, held, tb, q, v, a, lam, t, l, inertia, f, Phi, cf, Ma, work)
            x += lu.residual(Ma, f, cf, Phi, cache[4], R, s, fp[k.F_FORCE_TOL], 1.0)[2]
        return x
    out["residual"] = residual

    @njit
    def forces(N, ip, fp, arrays, held, tb, cache, cst, q, v, a, lam, t, h, R):
        l, inertia = k._at(ip, fp, arrays, held, tb, t)
        f = np.empty(q.size)
        n = ip[k.I_N]
        work = (np.empty((n, 8, 3)), np.empty((n, 28)), np.empty((n, 36)), np.empty((n, 8, 8)))
        x = 0.0
        for _ in range(N):
            bk.beam_forces_into(q, v, ip[k.I_OFF], l, tb[0], tb[1], ip[k.I_THERMAL] != 0, inertia, tb[3],
                                ip[k.I_TIP0], held[1], f, work)
            x += f[-1]
        return x
    out["beam_forces_into"] = forces

    @njit
    def mass(N, ip, fp, arrays, held, tb, cache, cst, q, v, a, lam, t, h, R):
        Ma = np.empty(q.size)
        x = 0.0
        for _ in range(N):
            bk.mass_product_into(a, ip[k.I_OFF], ip[k.I_N], tb[2], ip[k.I_HUB] == k.HUB_FREE, arrays[8],
                                 ip[k.I_TIP0], fp[k.F_TIP_MASS], Ma)
            x += Ma[-1]
        return x
    out["mass_product_into"] = mass

    @njit
    def constraints(N, ip, fp, arrays, held, tb, cache, cst, q, v, a, lam, t, h, R):
        Phi, cf = np.empty(lam.size), np.empty(q.size)
        work = (np.empty(24), np.empty((lam.size, 24)))
        x = 0.0
        for _ in range(N):
            qh = k._hub(ip, fp, arrays, q, t)
            bk.constraint_residual_into(q, qh, ip[k.I_OFF], lam, arrays[10], arrays[11], arrays[12], arrays[13],
                                        arrays[14], ip[k.I_WIDTH], Phi, cf, work)
            x += Phi[0]
        return x
    out["constraint_residual_into"] = constraints

    if hasattr(bk, "constraint_residual_nz"):
        @njit
        def constraints_nz(N, ip, fp, arrays, held, tb, cache, cst, q, v, a, lam, t, h, R):
            Phi, cf = np.empty(lam.size), np.empty(q.size)
            x = 0.0
            for _ in range(N):
                qh = k._hub(ip, fp, arrays, q, t)
                bk.constraint_residual_nz(q, qh, ip[k.I_OFF], lam, arrays[k.M_CONSTRAINT_NZ], arrays[14],
                                          ip[k.I_WIDTH], Phi, cf)
                x += Phi[0]
            return x
        out["constraint_residual_nz"] = constraints_nz

    @njit
    def torque(N, ip, fp, arrays, held, tb, cache, cst, q, v, a, lam, t, h, R):
        f = np.zeros(q.size)
        x = 0.0
        for _ in range(N):
            k._hub_torque(q, held[2], fp[k.F_HEIGHT], f)
            x += f[0]
        return x
    out["_hub_torque"] = torque

    @njit
    def test(N, ip, fp, arrays, held, tb, cache, cst, q, v, a, lam, t, h, R):
        l, inertia = k._at(ip, fp, arrays, held, tb, t)
        nc = q.size
        f, cf, Ma, Phi = np.empty(nc), np.empty(nc), np.empty(nc), np.empty(lam.size)
        work = k._residual_work(ip, lam.size)
        k._residual_parts(ip, fp, arrays, held, tb, q, v, a, lam, t, l, inertia, f, Phi, cf, Ma, work)
        s = fp[k.F_BETA] * h * h
        x = 0.0
        for _ in range(N):
            x += lu.residual(Ma, f, cf, Phi, cache[4], R, s, fp[k.F_FORCE_TOL], 1.0)[2]
        return x
    out["saddle_lu_nb.residual"] = test

    @njit
    def build(N, ip, fp, arrays, held, tb, cache, cst, q, v, a, lam, t, h, R):
        l, inertia = k._at(ip, fp, arrays, held, tb, t)
        x = 0
        for _ in range(N):
            x += k._build(ip, fp, arrays, held, tb, cache, cst, q, v, lam, t, h, l, inertia)
        return float(x)
    out["build"] = build

    @njit
    def matrix_values(ip, fp, arrays, tb, q, lam, t, h, l, inertia, A, Pt):
        """bk.saddle_values at (q, lam, t) with step_nb._build's coefficients for the step h."""
        am, af, beta, gamma = fp[k.F_AM], fp[k.F_AF], fp[k.F_BETA], fp[k.F_GAMMA]
        s = beta * h * h
        cM = (1.0 - am) / (1.0 - af) / (beta * h * h) * s
        cC = gamma / (beta * h) * s
        off = ip[k.I_OFF]
        qh = k._hub(ip, fp, arrays, q, t)
        return bk.saddle_values(q, off, l, tb[0], tb[1], A, arrays[15], ip[k.I_THERMAL] != 0, inertia, tb[2], tb[3],
                                cM, cC, s, qh, off, lam, arrays[10], arrays[11], arrays[12], arrays[13], arrays[16],
                                ip[k.I_WIDTH], arrays[17], arrays[18], arrays[19], ip[k.I_NNZ], arrays[20], Pt)

    @njit
    def factor_values(fp, arrays, cache, vals, diag, h):
        """lu.factor_into of the values into the cache, as step_nb._build calls it."""
        LU, piv, d, fl, floor_unit, frame = cache
        s = fp[k.F_BETA] * h * h
        return lu.factor_into(vals, diag, arrays[21], True, k.ROUNDOFF_FACTOR * k.EPS / s, 1.0, fp[k.F_LINEAR_TOL],
                              LU, piv, d, fl, floor_unit)

    @njit
    def values(N, ip, fp, arrays, held, tb, cache, cst, q, v, a, lam, t, h, R):
        l, inertia = k._at(ip, fp, arrays, held, tb, t)
        A = k._rows(arrays, tb, l)
        Pt = np.empty((arrays[27].shape[1], arrays[27].shape[2]))
        bk.pair_matrices(arrays[27], l, Pt)
        x = 0.0
        for _ in range(N):
            vals, diag = matrix_values(ip, fp, arrays, tb, q, lam, t, h, l, inertia, A, Pt)
            x += diag[0]
        return x
    out["values"] = values

    @njit
    def factor(N, ip, fp, arrays, held, tb, cache, cst, q, v, a, lam, t, h, R):
        l, inertia = k._at(ip, fp, arrays, held, tb, t)
        A = k._rows(arrays, tb, l)
        Pt = np.empty((arrays[27].shape[1], arrays[27].shape[2]))
        bk.pair_matrices(arrays[27], l, Pt)
        vals, diag = matrix_values(ip, fp, arrays, tb, q, lam, t, h, l, inertia, A, Pt)
        x = 0
        for _ in range(N):
            x += factor_values(fp, arrays, cache, vals, diag, h)
        return float(x)
    out["LU"] = factor

    # the frames kept at a build: one hub frame (3, 3) before the per-node turn, every node's triad after
    frames = k._frames if hasattr(k, "_frames") else k._frame

    @njit
    def sequence(N, ip, fp, arrays, held, tb, cache, cst, q, v, a, lam, t, h, R):
        l, inertia = k._at(ip, fp, arrays, held, tb, t)
        A = k._rows(arrays, tb, l)
        Pt = np.empty((arrays[27].shape[1], arrays[27].shape[2]))
        frame = cache[5]
        x = 0
        for _ in range(N):
            bk.pair_matrices(arrays[27], l, Pt)
            vals, diag = matrix_values(ip, fp, arrays, tb, q, lam, t, h, l, inertia, A, Pt)
            x += factor_values(fp, arrays, cache, vals, diag, h)
            frames(ip, fp, arrays, q, t, frame)
        return float(x)
    out["pairs + values + LU + frame"] = sequence

    @njit
    def pairs(N, ip, fp, arrays, held, tb, cache, cst, q, v, a, lam, t, h, R):
        l, inertia = k._at(ip, fp, arrays, held, tb, t)
        Pt = np.empty((arrays[27].shape[1], arrays[27].shape[2]))
        x = 0.0
        for _ in range(N):
            bk.pair_matrices(arrays[27], l, Pt)
            x += Pt[0, 0]
        return x
    out["pair_matrices"] = pairs
    return out


PER_CALL = {"residual": 20000, "beam_forces_into": 20000, "mass_product_into": 50000,
            "constraint_residual_into": 50000, "constraint_residual_nz": 50000,
            "_hub_torque": 50000, "saddle_lu_nb.residual": 50000, "build": 1000, "pairs + values + LU + frame": 1000,
            "values": 1000, "LU": 1000,
            "pair_matrices": 5000}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--old", help="another checkout to time against (its fmus/structural kernel files)")
    p.add_argument("--elements", type=int, default=10)
    p.add_argument("--rounds", type=int, default=7, help="alternating rounds, best and median kept")
    p.add_argument("--time", type=float, default=0.5, help="the state of the section-4 run at this time [s]")
    args = p.parse_args(argv)
    n = args.elements
    model = BoomStructure(StructuralConfig(hub="free", spin_rate=SPIN_3RPM, thermal_loads=True, elements=n))
    if model.stepper is None:
        raise SystemExit(f"the compiled stepper did not load: {model.kernel_status.message}")
    inputs = StructuralInputs(T0=np.full(n + 1, 300.0), T1=np.linspace(0.0, 5.0, n + 1), T2=np.zeros(n + 1),
                              tip_force=np.array([0.0, 0.0, 0.02]), hub_torque=np.array([0.0, 0.0, 1e-3]))
    st = model.advance(model.initial_state(), args.time, inputs).alpha
    sa = model.stepper
    ip, fp, arrays, tb, cache, cst = sa.ip, sa.fp, sa.model_arrays, sa.time_buffers, sa.cache, sa.cst
    held = sa._inputs()
    q, v, a, lam, t, h = st.q.copy(), st.v.copy(), st.a.copy(), st.lam.copy(), st.t, st.h_last
    versions = {"new": sa.k}
    if args.old:
        versions = {"old": _load_tree(args.old), "new": sa.k}
    loops = {tag: _pieces(k) for tag, k in versions.items()}
    names = [name for name in PER_CALL if any(name in lp for lp in loops.values())]
    Rs = {tag: np.zeros(q.size + lam.size) for tag in versions}
    fargs = (ip, fp, arrays, held, tb, cache, cst, q, v, a, lam, t, h)
    for tag, lp in loops.items():
        for name, fn in lp.items():
            fn(1, *fargs, Rs[tag])
    # the residual vectors and LU factors of the versions at the same arguments
    res_vec = {}
    lu_of = {}
    for tag, lp in loops.items():
        lp["residual"](1, *fargs, Rs[tag])
        res_vec[tag] = Rs[tag].copy()
        lp["build"](1, *fargs, Rs[tag])
        lu_of[tag] = (cache[0].copy(), cache[1].copy())
    times = {}
    for _ in range(args.rounds):
        for name in names:
            for tag, lp in loops.items():
                if name not in lp:
                    continue
                N = max(10, PER_CALL[name] // max(1, n // 10))
                t0 = time.process_time()
                lp[name](N, *fargs, Rs[tag])
                times.setdefault((name, tag), []).append(1e6 * (time.process_time() - t0) / N)
    tags = list(versions)
    print(f"{n} elements, N = {q.size + lam.size} unknowns, state at t = {t:.3g} s (h = {h:.3g} s); CPU us per call, "
          f"best (median) of {args.rounds} rounds" + (f"; old = {args.old}, new = {REPO}" if args.old else ""))
    head = "| piece | " + " | ".join(tags) + (" | new/old |" if args.old else " |")
    print(head)
    print("|---|" + "---:|" * (len(tags) + (1 if args.old else 0)))

    def cell(name, tag):
        x = times.get((name, tag))
        return "-" if x is None else f"{min(x):.2f} ({np.median(x):.2f})"

    for name in names:
        row = f"| {name} | " + " | ".join(cell(name, tag) for tag in tags)
        if args.old and (name, "old") in times and (name, "new") in times:
            row += f" | {min(times[(name, 'new')]) / min(times[(name, 'old')]):.2f}"
        elif args.old:
            row += " | "
        print(row + " |")
    for tag in tags:
        b, vv, f, sq = (min(times[(x, tag)]) for x in ("build", "values", "LU", "pairs + values + LU + frame"))
        print(f"{tag}: build {b:.1f} = values {vv:.1f} + LU {f:.1f} + outside {b - vv - f:.1f} us; build - its parts "
              f"called in sequence {b - sq:.1f} us")
    if args.old:
        d_r = np.abs(res_vec["new"] - res_vec["old"]).max() / np.abs(res_vec["old"]).max()
        d_lu = np.abs(lu_of["new"][0] - lu_of["old"][0]).max() / np.abs(lu_of["old"][0]).max()
        same_piv = bool(np.array_equal(lu_of["new"][1], lu_of["old"][1]))
        print(f"largest difference new - old relative to the largest entry: residual R {d_r:.1e}, LU factors "
              f"{d_lu:.1e}; same pivots: {same_piv}")


if __name__ == "__main__":
    main()
