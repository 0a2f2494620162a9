"""Two versions of the element kernels (fmus/structural/beam_kernels_nb.py) timed alternately in one process.

    git show c2fbbe6:fmus/structural/beam_kernels_nb.py > /tmp/bk_old.py
    .venv/bin/python benchmarks/bench_kernels_ab.py --old /tmp/bk_old.py [--elements 10] [--time 0.5] [--repeats 30]

At a deploying, heated state of the section-4 run (free hub at 3 rpm, the state at ``--time``; as
bench_step_parts.py), the residual's element forces (beam_forces_into), the element forces with their tangents
(element_forces) and the iteration-matrix values (saddle_values) of both files are called in compiled loops,
old and new alternating ``--repeats`` times, on the process's CPU clock; prints the best and the median per call
and the largest relative difference of the two results (round-off only if the math is the same).  Both files are
imported as plain modules from copies in $BOOMSIM_CACHE/bench_kernels_ab (numba's cache keeps them compiled
across runs).  ``--new`` defaults to this checkout's kernel file.  Prints figures, asserts nothing.
"""
from __future__ import annotations

import argparse
import hashlib
import importlib
import os
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import numpy as np                                                                  # noqa: E402
from numba import njit                                                              # noqa: E402

from fmus.structural.assembly import BoomStructure, StructuralConfig, StructuralInputs   # noqa: E402

SPIN_3RPM = 3.0 * 2.0 * np.pi / 60.0


def _module(path, folder, prefix="bk_"):
    """Import the kernel file at ``path`` as a module of its own name, ``prefix`` + a hash of its text (a copy in
    ``folder``, rewritten only if its text changed, so that numba's on-disk cache stays valid)."""
    text = Path(path).read_text()
    name = prefix + hashlib.sha1(text.encode()).hexdigest()[:12]
    target = folder / f"{name}.py"
    if not target.exists() or target.read_text() != text:
        target.write_text(text)
    if str(folder) not in sys.path:
        sys.path.insert(0, str(folder))
    return importlib.import_module(name)


def _loops(bk, n, q, v, lam, l, inertia, Kg, K0, M8, T8, A, arrays, held, off, tip0, width, nnz):
    @njit
    def forces(N, f, work):
        x = 0.0
        for _ in range(N):
            bk.beam_forces_into(q, v, off, l, Kg, K0, True, inertia, T8, tip0, held[1], f, work)
            x += f[-1]
        return x

    @njit
    def tangents(N):
        x = 0.0
        for _ in range(N):
            x += bk.element_forces(q, off, n, l, Kg, K0, A, arrays[15], True)[1][0, 0, 0]
        return x

    @njit
    def values(N):
        x = 0.0
        for _ in range(N):
            vals, diag = bk.saddle_values(q, off, l, Kg, K0, A, arrays[15], True, inertia, M8, T8, 1.0, 1e-3, 1e-6,
                                          q[:12], off, lam, arrays[10], arrays[11], arrays[12], arrays[13],
                                          arrays[16], width, arrays[17], arrays[18], arrays[19], nnz, arrays[20])
            x += diag[0]
        return x

    return forces, tangents, values


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--old", required=True, help="the kernel file to compare against")
    p.add_argument("--new", default=str(REPO / "fmus" / "structural" / "beam_kernels_nb.py"))
    p.add_argument("--elements", type=int, default=10)
    p.add_argument("--time", type=float, default=0.5, help="the state of the section-4 run at this time [s]")
    p.add_argument("--repeats", type=int, default=30)
    args = p.parse_args(argv)
    folder = Path(os.environ.get("BOOMSIM_CACHE", Path.home() / ".cache" / "boomsim")) / "bench_kernels_ab"
    folder.mkdir(parents=True, exist_ok=True)
    old, new = _module(args.old, folder), _module(args.new, folder)
    n = args.elements
    model = BoomStructure(StructuralConfig(hub="free", spin_rate=SPIN_3RPM, thermal_loads=True, elements=n))
    if model.stepper is None:
        raise SystemExit(f"the compiled stepper did not load: {model.kernel_status.message}")
    inputs = StructuralInputs(T0=np.full(n + 1, 300.0), T1=np.linspace(0.0, 5.0, n + 1), T2=np.zeros(n + 1))
    state = model.advance(model.initial_state(), args.time, inputs).alpha
    sa = model.stepper
    k = sa.k
    ip, fp, arrays, tb, held = sa.ip, sa.fp, sa.model_arrays, sa.time_buffers, sa._inputs()
    q, v, lam, t = state.q.copy(), state.v.copy(), state.lam.copy(), state.t
    l, inertia = k._at(ip, fp, arrays, held, tb, t)
    A = k._rows(arrays, tb, l)
    common = (n, q, v, lam, l, inertia, tb[0], tb[1], tb[2], tb[3], A, arrays, held, ip[k.I_OFF], ip[k.I_TIP0],
              ip[k.I_WIDTH], ip[k.I_NNZ])
    loops = {"old": _loops(old, *common), "new": _loops(new, *common)}
    work = (np.empty((n, 8, 3)), np.empty((n, 28)), np.empty((n, 36)), np.empty((n, 8, 8)))   # beam_forces_into's
    f = {tag: np.empty(q.size) for tag in loops}
    for tag, (fo, to, vo) in loops.items():
        fo(1, f[tag], work)
        to(1)
        vo(1)
    names = ("element forces (beam_forces_into)", "forces and tangents (element_forces)",
             "iteration-matrix values (saddle_values)")
    res = {}
    for _ in range(args.repeats):
        for i, N in enumerate((4000, 400, 400)):
            for tag in ("old", "new"):
                fn = loops[tag][i]
                extra = (f[tag], work) if i == 0 else ()
                t0 = time.process_time()
                fn(N, *extra)
                res.setdefault((i, tag), []).append(1e6 * (time.process_time() - t0) / N)
    K = {tag: m.element_forces(q, ip[k.I_OFF], n, l, tb[0], tb[1], A, arrays[15], True)[1]
         for tag, m in (("old", old), ("new", new))}
    diff = (np.abs(f["old"] - f["new"]).max() / np.abs(f["old"]).max(),
            np.abs(K["old"] - K["new"]).max() / np.abs(K["old"]).max())
    print(f"{n} elements, state at t = {args.time:g} s (moving mesh: {inertia}); old {args.old}, new {args.new}")
    print(f"CPU us per call, best (median) of {args.repeats} alternating repeats:")
    for i, name in enumerate(names):
        o, w = res[(i, "old")], res[(i, "new")]
        print(f"  {name:42s} old {min(o):7.1f} ({np.median(o):6.1f})   new {min(w):7.1f} ({np.median(w):6.1f})"
              f"   new/old {min(w) / min(o):.2f}")
    print(f"largest difference new - old, relative to the largest entry: forces {diff[0]:.1e}, tangents {diff[1]:.1e}")


if __name__ == "__main__":
    main()
