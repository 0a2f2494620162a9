"""Integrator-side cost per sub-step of the 10-element section-4 run, numpy reference against compiled kernels.

    .venv/bin/python benchmarks/bench_integrator_section4.py [--seconds 10] [--rounds 3] [--kernels]

The section-4 deployment (free hub, 3 rpm, no heat, 10 elements, adaptive 1e-6 m, h <= 0.01 s,
communication step 0.04 s) is advanced ``--seconds`` with the integrator's numpy path (the reference and
fallback) and with its compiled kernels (fmus/structural/saddle_lu_nb.py), alternating, ``--rounds`` times.
Every problem callback (forces, saddle_values, mass_product, constraint_residual, rotation, ...) is timed
by a wrapper; the integrator side is the rest of ``advance`` (LU, solves, Newton bookkeeping, predictor,
controller).  ``--kernels`` also times one factorisation and one solve of the real iteration matrix
(t = 0.5 s, N = 158) on both paths (wall time of 300 repetitions each).  Times are the process's CPU time (time.thread_time: a shared machine's waiting does not count).  Prints
figures, asserts nothing; compare ratios within one run.
"""
import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np                                                      # noqa: E402

from fmus.structural.assembly import BoomStructure, StructuralConfig    # noqa: E402

SPIN_3RPM = 3.0 * 2.0 * np.pi / 60.0
CALLBACKS = ("forces", "saddle_values", "mass_product", "constraint_residual", "constraints",
             "mass", "rotation", "constraint_velocity_rhs", "constraint_acceleration_rhs")


def _wrap(fn, box):
    """fn, with box[0] summing its time and box[1] counting its calls."""
    def wrapped(*args, **kw):
        t0 = time.thread_time()
        try:
            return fn(*args, **kw)
        finally:
            box[0] += time.thread_time() - t0
            box[1] += 1
    return wrapped


def timed_problem(problem, box, names=CALLBACKS):
    """Wrap the problem's callbacks (instance attributes shadow the methods) so that box[0] sums their time."""
    for name in names:
        fn = getattr(problem, name, None)
        if fn is not None:
            setattr(problem, name, _wrap(fn, box))


def wrapper_overhead(calls=200000):
    """CPU time a wrapped call costs outside its own timer (it lands on the integrator side) [s per call]."""
    box = [0.0, 0]
    w = _wrap(lambda: None, box)
    t0 = time.thread_time()
    for _ in range(calls):
        w()
    return (time.thread_time() - t0 - box[0]) / calls


def run(compiled, seconds):
    cfg = StructuralConfig(hub="free", spin_rate=SPIN_3RPM, thermal_loads=False, time_step=0.01)
    b = BoomStructure(cfg)
    if not compiled:
        b.integrator.kernels = None
    elif b.integrator.kernels is None:
        raise SystemExit("the compiled kernels are not available (numba missing or BOOMSIM_NUMBA=0)")
    st = b.initial_state()
    inp = b._neutral_inputs()
    box = [0.0, 0]
    timed_problem(b.problem, box)
    timed_problem(b, box, ("error_scale",))      # the lever arms advance asks BoomStructure for
    steps = iters = facs = 0
    total = 0.0
    tip = 0.0
    t = 0.0
    h_comm = 0.04
    for k in range(1, int(round(seconds / h_comm)) + 1):
        c0 = b.integrator._counters["factorizations"]
        t0 = time.thread_time()
        st = b.advance(st, k * h_comm, inp)
        total += time.thread_time() - t0
        steps += st.steps
        iters += st.newton_iterations
        facs += b.integrator._counters["factorizations"] - c0
        tip = max(tip, abs(b.outputs(st)["tip_deflection_z"]))
    return dict(steps=steps, iters=iters, facs=facs, total=total, problem=box[0], calls=box[1], tip=tip)


def kernels_alone(reps=300):
    """Wall time of one factorisation and one solve on both paths, the matrix of the run at t = 0.5 s."""
    from fmus.structural import saddle_solvers as ss
    cfg = StructuralConfig(hub="free", spin_rate=SPIN_3RPM, thermal_loads=False, time_step=0.01)
    b = BoomStructure(cfg)
    st = b.advance(b.initial_state(), 0.5, b._neutral_inputs())
    a, ga, lay = st.alpha, b.integrator, b.problem.saddle_layout
    h = 0.01
    values, diag_S = b.problem.saddle_values(a.q, a.v, a.lam, a.t, (1 - ga.alpha_m) / (1 - ga.alpha_f), ga.gamma * h,
                                             ga.beta * h * h)
    rhs = np.random.default_rng(0).normal(size=lay.n + lay.m)
    out = {}
    for label, kn in (("numpy", None), ("compiled", ga.kernels)):
        def factor():
            return ss._BandedFactorization(lay, values, diag_S, True, kn)
        fac = factor()
        fac.solve(rhs)
        t0 = time.perf_counter()
        for _ in range(reps):
            factor()
        tf = (time.perf_counter() - t0) / reps
        t0 = time.perf_counter()
        for _ in range(reps):
            fac.solve(rhs)
        ts = (time.perf_counter() - t0) / reps
        out[label] = fac.solve(rhs)
        print(f"{label:8s}: factorisation {1e6 * tf:.0f} us, solve {1e6 * ts:.1f} us (N = {lay.n + lay.m}, "
              f"half-bandwidths {lay.kl}, {lay.ku})")
    d = np.abs(out["numpy"] - out["compiled"]).max() / np.abs(out["numpy"]).max()
    print(f"solutions differ by {d:.1e} relative")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--kernels", action="store_true")
    args = ap.parse_args()
    if args.kernels:
        for _ in range(2):
            kernels_alone()
    run(True, 0.2)                        # load and warm the kernels outside the timing
    over = wrapper_overhead()
    print(f"timing wrapper: {1e6 * over:.2f} us per wrapped call outside its timer, subtracted from the "
          f"integrator side")
    rows = {False: [], True: []}
    for r in range(args.rounds):
        for compiled in (False, True):
            res = run(compiled, args.seconds)
            rows[compiled].append(res)
            side = res["total"] - res["problem"] - res["calls"] * over
            res["side"] = side
            print(f"round {r + 1} {'compiled' if compiled else 'numpy   '}: {res['steps']} sub-steps, "
                  f"{res['iters']} Newton iterations, {res['facs']} LU; per sub-step: total "
                  f"{1e6 * res['total'] / res['steps']:.0f} us, problem {1e6 * res['problem'] / res['steps']:.0f} us,"
                  f" integrator {1e6 * side / res['steps']:.0f} us; peak |tip z| {res['tip']:.12e} m", flush=True)
    med = {c: np.median([x["side"] / x["steps"] for x in rows[c]]) for c in rows}
    tot = {c: np.median([x["total"] / x["steps"] for x in rows[c]]) for c in rows}
    print(f"median integrator side per sub-step: numpy {1e6 * med[False]:.0f} us, compiled {1e6 * med[True]:.0f} us"
          f" (x{med[False] / med[True]:.1f}); total per sub-step numpy {1e6 * tot[False]:.0f} us, compiled "
          f"{1e6 * tot[True]:.0f} us")


if __name__ == "__main__":
    main()
