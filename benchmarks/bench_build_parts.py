"""One iteration-matrix build of the compiled structural step and one solve with it, split into its parts.

    .venv/bin/python benchmarks/bench_build_parts.py [--scene section4|cantilever] [--elements 10,20,40]
                                                     [--repeats 7] [--old-lu FILE] [--old-bk FILE]

At a real state (``section4``: the deploying, heated section-4 run, free hub at 3 rpm, at t = 5 s in the start
ringing, h = its last accepted sub-step; ``cantilever``: benchmarks/bench_exudyn_peer.py's Table-1 cantilever,
clamped, fixed 0.1 s steps, at t = 1 s), the pieces of step_nb._build and of a solve are called in compiled
loops and timed on the process's CPU clock, best of ``--repeats``:

  values     beam_kernels_nb.saddle_values as _build calls it (with pair_matrices at l): the element tangents,
             mass, inertia and constraint blocks summed into the saddle pattern's values
  scale      saddle_lu_nb.scale_into: the symmetric equilibration, the scatter into the band, the CSR copy for
             the backward-error check
  LU         saddle_lu_nb.factor_into minus scale (the banded LU with partial pivoting, _gbtf2)
  build      step_nb._build (all of the above and the frame)
  solve      step_nb._solve without / with the backward-error check

``--old-lu`` / ``--old-bk``: another version of saddle_lu_nb.py / beam_kernels_nb.py (e.g. ``git show
main:fmus/structural/saddle_lu_nb.py > /tmp/lu_old.py``): its factor_into / saddle_values / checked solve are timed
alternately with this checkout's on the same arguments, and the largest difference of the results is printed.  Prints
figures, asserts nothing.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import numpy as np                                                                  # noqa: E402
from numba import njit                                                              # noqa: E402

from fmus.structural.assembly import BoomStructure, StructuralConfig, StructuralInputs   # noqa: E402

sys.path.insert(0, str(REPO / "benchmarks"))
import bench_kernels_ab                                                             # noqa: E402
import bench_step_parts                                                             # noqa: E402

SPIN_3RPM = 3.0 * 2.0 * np.pi / 60.0


def _module(path, prefix):
    """Import the file at ``path`` as a module of a content-hashed name (a copy in the cache folder)."""
    folder = Path(os.environ.get("BOOMSIM_CACHE", Path.home() / ".cache" / "boomsim")) / "bench_build_parts"
    folder.mkdir(parents=True, exist_ok=True)
    return bench_kernels_ab._module(path, folder, prefix)


def scene_state(scene, n):
    """(model, alpha state, h) of the scene at its sampling time."""
    if scene == "section4":
        model = BoomStructure(StructuralConfig(hub="free", spin_rate=SPIN_3RPM, thermal_loads=True, elements=n))
        state = model.initial_state()
        for k in range(1, 126):                  # to t = 5 s in communication steps of 0.04 s
            t = 0.04 * k
            ramp = min(t, 1.0)
            inputs = StructuralInputs(T0=np.full(n + 1, 290.0 + 10.0 * ramp),
                                      T1=np.linspace(0.0, 5.0, n + 1) * ramp, T2=np.zeros(n + 1))
            state = model.advance(state, t, inputs)
        return model, state.alpha, state.alpha.h_last
    import bench_exudyn_peer as peer
    config = StructuralConfig(elements=n, initial_length=peer.LENGTH, deployment=False, hub="clamped",
                              hub_radius=peer.BOOMSIM_HUB_RADIUS, tip_mass=peer.TIP_MASS,
                              initial_tip_deflection=peer.TIP_DEFLECTION, thermal_loads=False, spin_rate=0.0,
                              time_step=0.1, step_tolerance=0.0, spectral_radius=peer.SPECTRAL_RADIUS,
                              radius=peer.RADIUS, thickness=peer.THICKNESS, youngs_modulus=peer.YOUNGS_MODULUS,
                              poisson_ratio=peer.POISSON_RATIO, density=peer.DENSITY)
    model = BoomStructure(config)
    inputs = StructuralInputs(T0=np.full(n + 1, 290.0), T1=np.zeros(n + 1), T2=np.zeros(n + 1))
    state = model.initial_state()
    for k in range(1, 11):
        state = model.advance(state, 0.1 * k, inputs)
    return model, state.alpha, 0.1


def _loops(k, lu_mod, bk_mod, arrays):
    """Compiled loops over the pieces, with the given saddle_lu / beam_kernels modules for factor and values (the
    values as step_nb._build forms them: from the pair matrices at l where the module has them)."""
    pairs = hasattr(bk_mod, "pair_parts")
    parts = bk_mod.pair_parts(arrays[7], arrays[15]) if pairs else np.zeros((1, 7, 252))

    @njit
    def values(N, ip, fp, arrays, held, tb, q, lam, t, h):
        l, inertia = k._at(ip, fp, arrays, held, tb, t)
        Kg, K0, M8, T8 = tb[0], tb[1], tb[2], tb[3]
        A = k._rows(arrays, tb, l)
        qh = k._hub(ip, fp, arrays, q, t)
        am, af, beta, gamma = fp[k.F_AM], fp[k.F_AF], fp[k.F_BETA], fp[k.F_GAMMA]
        s = beta * h * h
        cM = (1.0 - am) / (1.0 - af) / (beta * h * h) * s
        cC = gamma / (beta * h) * s
        off = ip[k.I_OFF]
        x = 0.0
        vals = np.empty(0)
        diag = np.empty(0)
        Pt = np.empty((7, 252))
        for _ in range(N):
            if pairs:
                bk_mod.pair_matrices(parts, l, Pt)
                vals, diag = bk_mod.saddle_values(q, off, l, Kg, K0, A, arrays[15], ip[k.I_THERMAL] != 0, inertia,
                                                  M8, T8, cM, cC, s, qh, off, lam, arrays[10], arrays[11],
                                                  arrays[12], arrays[13], arrays[16], ip[k.I_WIDTH], arrays[17],
                                                  arrays[18], arrays[19], ip[k.I_NNZ], arrays[20], Pt)
            else:
                vals, diag = bk_mod.saddle_values(q, off, l, Kg, K0, A, arrays[15], ip[k.I_THERMAL] != 0, inertia,
                                                  M8, T8, cM, cC, s, qh, off, lam, arrays[10], arrays[11],
                                                  arrays[12], arrays[13], arrays[16], ip[k.I_WIDTH], arrays[17],
                                                  arrays[18], arrays[19], ip[k.I_NNZ], arrays[20])
            x += diag[0]
        return x, vals, diag

    @njit
    def scale(N, fp, lay, cache, vals, diag, h):
        LU, piv, d, fl, floor_unit, frame = cache
        beta = fp[k.F_BETA]
        coef = k.ROUNDOFF_FACTOR * k.EPS / (beta * h * h)
        x = 0.0
        for _ in range(N):
            lu_mod.scale_into(vals, diag, lay, True, coef, 1.0, fp[k.F_LINEAR_TOL], LU, d, fl, floor_unit)
            x += fl[0]
        return x

    @njit
    def factor(N, fp, lay, cache, vals, diag, h):
        LU, piv, d, fl, floor_unit, frame = cache
        beta = fp[k.F_BETA]
        coef = k.ROUNDOFF_FACTOR * k.EPS / (beta * h * h)
        x = 0
        for _ in range(N):
            x += lu_mod.factor_into(vals, diag, lay, True, coef, 1.0, fp[k.F_LINEAR_TOL], LU, piv, d, fl,
                                    floor_unit)
        return x

    return values, scale, factor


def _checked_solves(lu_mod):
    """A compiled loop of lu_mod.solve with the backward-error check (flags CHECK), for the old/new comparison."""

    # the rotations argument (unused without TURN): one per triple since the per-node turn, one (3, 3) before it
    rot0 = np.zeros((0, 3, 3)) if "(k, 3, 3)" in (lu_mod.solve.__doc__ or "") else np.eye(3)

    @njit
    def fn(N, LU, piv, lay, fl, R, x, tri, n):
        s = 0.0
        rot = rot0
        scale = np.ones(n)
        for _ in range(N):
            s += lu_mod.solve(LU, piv, lay, fl, R, x, tri, rot, scale, lu_mod.CHECK)[1]
        return s

    return fn


def _best(fn, args, N, repeats):
    fn(1, *args)
    times = []
    for _ in range(repeats):
        t0 = time.process_time()
        fn(N, *args)
        times.append((time.process_time() - t0) / N)
    return 1e6 * min(times)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--scene", choices=("section4", "cantilever"), default="section4")
    p.add_argument("--elements", default="10,20,40")
    p.add_argument("--repeats", type=int, default=7)
    p.add_argument("--old-lu", help="another saddle_lu_nb.py to time factor_into against")
    p.add_argument("--old-bk", help="another beam_kernels_nb.py to time saddle_values against")
    args = p.parse_args(argv)
    print(f"scene {args.scene}; CPU us per call, best of {args.repeats}")
    print("| elements | N | kl, ku | values | scale | LU | build | solve | checked solve |")
    print("|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    ab_rows = []
    for n in [int(x) for x in args.elements.split(",")]:
        model, st, h = scene_state(args.scene, n)
        sa = model.stepper
        if sa is None:
            raise SystemExit(f"the compiled stepper did not load: {model.kernel_status.message}")
        k = sa.k
        ip, fp, arrays, tb, cache, cst = sa.ip, sa.fp, sa.model_arrays, sa.time_buffers, sa.cache, sa.cst
        held = sa._inputs()
        lay = arrays[21]
        q, v, lam, t = st.q.copy(), st.v.copy(), st.lam.copy(), st.t
        values, scale, factor = _loops(k, k.lu, k.bk, arrays)
        builds, solves = bench_step_parts.build_and_solve_loops(k)

        Nb = max(50, 20000 // n)
        _, vals, diag = values(1, ip, fp, arrays, held, tb, q, lam, t, h)
        tv = _best(values, (ip, fp, arrays, held, tb, q, lam, t, h), Nb, args.repeats)
        ts = _best(scale, (fp, lay, cache, vals, diag, h), 4 * Nb, args.repeats)
        tf = _best(factor, (fp, lay, cache, vals, diag, h), Nb, args.repeats)
        tb_ = _best(builds, (ip, fp, arrays, held, tb, cache, cst, q, v, lam, t, h), Nb, args.repeats)
        R = np.random.default_rng(1).standard_normal(q.size + lam.size)
        dx = np.empty_like(R)
        no_rot = np.zeros((0, 3, 3))          # the solves are not turned
        t0 = _best(solves, (arrays, cache, cst, R, dx, no_rot, np.ones(q.size), False), 10 * Nb, args.repeats)
        t1 = _best(solves, (arrays, cache, cst, R, dx, no_rot, np.ones(q.size), True), 10 * Nb, args.repeats)
        print(f"| {n} | {q.size + lam.size} | {lay[k.lu.H_KL]}, {lay[k.lu.H_KU]} | {tv:.1f} | {ts:.1f} | "
              f"{tf - ts:.1f} | "
              f"{tb_:.1f} | {t0:.1f} | {t1:.1f} |")
        if args.old_lu or args.old_bk:
            lu_old = _module(args.old_lu, "lu_") if args.old_lu else k.lu
            bk_old = _module(args.old_bk, "bk_") if args.old_bk else k.bk
            v_old, s_old, f_old = _loops(k, lu_old, bk_old, arrays)
            res = {}
            outs = {}
            for tag, (vf, ff) in (("old", (v_old, f_old)), ("new", (values, factor))):
                outs[tag] = vf(1, ip, fp, arrays, held, tb, q, lam, t, h)[1:]
                ff(1, fp, lay, cache, *outs[tag], h)
            for _ in range(args.repeats):
                for tag, (vf, ff) in (("old", (v_old, f_old)), ("new", (values, factor))):
                    res.setdefault(("values", tag), []).append(
                        _best(vf, (ip, fp, arrays, held, tb, q, lam, t, h), Nb, 1))
                    res.setdefault(("factor", tag), []).append(
                        _best(ff, (fp, lay, cache, vals, diag, h), Nb, 1))
            lus = {}
            for tag, mod in (("old", lu_old), ("new", k.lu)):
                lus[tag] = mod.factor(vals, diag, lay, True, 1e-15, 1.0, 1e-10)
            checked = {tag: _checked_solves(mod) for tag, mod in (("old", lu_old), ("new", k.lu))}
            x = {tag: np.empty_like(R) for tag in checked}
            for _ in range(args.repeats):
                for tag, fn in checked.items():
                    f = lus[tag]
                    res.setdefault(("checked solve", tag), []).append(
                        _best(fn, (f[0], f[1], lay, f[3], R, x[tag], arrays[22], q.size), 10 * Nb, 1))
            dv = np.abs(outs["old"][0] - outs["new"][0]).max() / np.abs(outs["old"][0]).max()
            dl = np.abs(lus["old"][0] - lus["new"][0]).max() / np.abs(lus["old"][0]).max()
            same_piv = bool(np.array_equal(lus["old"][1][:q.size + lam.size], lus["new"][1][:q.size + lam.size]))
            ab_rows.append((n, res, dv, dl, same_piv))
    for n, res, dv, dl, same_piv in ab_rows:
        print(f"{n} elements, old/new alternating ({args.repeats} rounds), best (median) CPU us per call:")
        for part in ("values", "factor", "checked solve"):
            o, w = res[(part, "old")], res[(part, "new")]
            print(f"  {part:7s} old {min(o):7.1f} ({np.median(o):6.1f})  new {min(w):7.1f} ({np.median(w):6.1f})"
                  f"  new/old {min(w) / min(o):.2f}")
        print(f"  largest difference new - old relative to the largest entry: values {dv:.1e}, LU factors {dl:.1e}; "
              f"same pivots: {same_piv}")


if __name__ == "__main__":
    main()
