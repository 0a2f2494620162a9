"""The Python around one compiled structural advance call, piece by piece, on the Table-1 cantilever.

    .venv/bin/python benchmarks/bench_advance_overhead.py [--repo DIR] [--elements 20] [--calls 300] [--repeats 7]

The equal-accuracy cantilever of bench_exudyn_peer.py (20 elements, fixed 0.1 s steps, one
``BoomStructure.advance`` call per step as ``bench_exudyn_peer.boomsim_run_once`` makes them).  ``--repo``: the
checkout whose boomsim is imported (default this one), so that two trees can be measured in turn
(``BOOMSIM_JIT_CACHE`` separate per tree).  Every figure is per call, the best of ``--repeats`` runs of
``--calls`` calls (the machine's noise only ever adds):

    call            BoomStructure.advance, a new StructuralInputs of new arrays per call (what the FMU passes:
                    fmi2DoStep copies its inputs), and the same object every call (bench_exudyn_peer);
    kernel          step_nb.advance_outputs as CompiledAdvance calls it (timed around the compiled call);
    dispatch        the same call with a work budget of 0 attempts: numba's type check and unboxing of the 18
                    arguments (tuples of ~30 arrays among them) and the call's set-up, no step;
    python          call - kernel in the same runs (new inputs): everything of the call but the compiled call;
    check_inputs, inputs setter
                    BoomStructure.check_inputs and BoomProblem.inputs = (new inputs each time);
    stepper python  CompiledAdvance's call as BoomStructure.advance makes it (advance_counts where the tree has
                    it, else advance) with the compiled call replaced by a Python no-op (packing the state and
                    inputs in, the counters and the AlphaState out);
    model python    BoomStructure.advance with the stepper replaced by a no-op returning a fixed result (checks,
                    inputs, the finiteness test, StructuralState).

Then each of the dispatch's 18 arguments alone passed to a trivial @njit function (less an int's call): what
its type check and unboxing cost, the tuples of arrays among them per array.  Prints figures, asserts nothing.
"""
from __future__ import annotations

import argparse
import sys
import time
import types
from pathlib import Path


def _parse(argv):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--repo", default=str(Path(__file__).resolve().parents[1]))
    p.add_argument("--elements", type=int, default=20)
    p.add_argument("--calls", type=int, default=300)
    p.add_argument("--repeats", type=int, default=7)
    return p.parse_args(argv)


def main(argv=None):
    args = _parse(argv)
    repo = Path(args.repo).resolve()
    sys.path.insert(0, str(repo / "benchmarks"))
    sys.path.insert(0, str(repo))
    import numpy as np
    import bench_exudyn_peer as peer
    from fmus.structural.assembly import BoomStructure, StructuralConfig, StructuralInputs

    n_el, dt, calls, repeats = args.elements, 0.1, args.calls, args.repeats
    config = StructuralConfig(elements=n_el, initial_length=peer.LENGTH, deployment=False, hub="clamped",
                              hub_radius=peer.BOOMSIM_HUB_RADIUS, tip_mass=peer.TIP_MASS,
                              initial_tip_deflection=peer.TIP_DEFLECTION, thermal_loads=False, spin_rate=0.0,
                              time_step=dt, step_tolerance=0.0, spectral_radius=peer.SPECTRAL_RADIUS,
                              radius=peer.RADIUS, thickness=peer.THICKNESS, youngs_modulus=peer.YOUNGS_MODULUS,
                              poisson_ratio=peer.POISSON_RATIO, density=peer.DENSITY)
    model = BoomStructure(config)
    stepper = model.stepper
    if stepper is None:
        raise SystemExit(f"the compiled stepper did not load: {model.kernel_status.message}")
    n = n_el + 1

    def fresh():
        # what fmi2DoStep hands the kernel: new arrays (a copy of the flat input storage) in a new object
        flat = np.concatenate([np.full(n, 290.0), np.zeros(2 * n + 6)])
        return StructuralInputs(T0=flat[:n], T1=flat[n:2 * n], T2=flat[2 * n:3 * n], tip_force=flat[3 * n:3 * n + 3],
                                hub_torque=flat[3 * n + 3:])

    same = fresh()
    inputs_pool = [fresh() for _ in range(calls)]

    def best(run):
        b = np.inf
        for _ in range(repeats):
            b = min(b, run())
        return b / calls

    kernel = stepper.k
    timed = {"t": 0.0}

    def timed_call(*a):
        t0 = time.perf_counter()
        kernel.advance_outputs(*a)
        timed["t"] += time.perf_counter() - t0

    wrapped = types.SimpleNamespace(**{a: getattr(kernel, a) for a in dir(kernel) if not a.startswith("__")})
    wrapped.advance_outputs = timed_call

    def run_calls(pool, with_kernel_clock=False):
        state = model.initial_state()
        model.reset_solver_cache()
        timed["t"] = 0.0
        stepper.k = wrapped if with_kernel_clock else kernel
        try:
            t0 = time.perf_counter()
            for k in range(calls):
                state = model.advance(state, dt * (k + 1), pool[k])
            return time.perf_counter() - t0
        finally:
            stepper.k = kernel

    call_fresh = best(lambda: run_calls(inputs_pool))
    call_same = best(lambda: run_calls([same] * calls))
    kern = py = np.inf              # the kernel's clock and the rest, from the same runs
    for _ in range(repeats):
        total = run_calls(inputs_pool, with_kernel_clock=True)
        kern = min(kern, timed["t"])
        py = min(py, total - timed["t"])
    kern /= calls
    py /= calls

    # dispatch: the captured arguments of one call, replayed with max_attempts = 0
    grabbed = {}

    def grab(*a):
        grabbed["args"] = [x.copy() if isinstance(x, np.ndarray) else
                           tuple(y.copy() if isinstance(y, np.ndarray) else y for y in x) if isinstance(x, tuple)
                           else x for x in a]
        kernel.advance_outputs(*a)

    wrapped.advance_outputs = grab
    stepper.k = wrapped
    state = model.initial_state()
    model.reset_solver_cache()
    state = model.advance(state, dt, same)
    stepper.k = kernel
    a = grabbed["args"]
    a[15] = 0
    disp = np.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(calls):
            kernel.advance_outputs(*a)
        disp = min(disp, time.perf_counter() - t0)
    disp /= calls
    assert int(a[16][kernel.ST_STATUS]) == kernel.BUDGET

    # what each argument's type check and unboxing costs: the argument alone passed to a trivial compiled function
    # (numba's dispatcher as for advance_outputs), less the same call with an int
    from numba import njit

    @njit
    def trivial(x):
        return 0

    def per_arg(x, reps=2000):
        trivial(x)
        b = np.inf
        for _ in range(repeats):
            t0 = time.perf_counter()
            for _ in range(reps):
                trivial(x)
            b = min(b, time.perf_counter() - t0)
        return b / reps

    names = ("ip", "fp", "model", "inputs", "time_buffers", "cache", "cst", "X", "lam", "jerk", "sv", "t_end", "h",
             "h_min", "tolerance", "max_attempts", "stats", "out")
    base = per_arg(0)
    unbox = [(name, len(x) if isinstance(x, tuple) else 1, per_arg(x) - base) for name, x in zip(names, a)]

    def loop(f):
        def run():
            t0 = time.perf_counter()
            for k in range(calls):
                f(inputs_pool[k])
            return time.perf_counter() - t0
        return best(run)

    check = loop(model.check_inputs)

    def set_inputs(inp):
        model.problem.inputs = inp
    setter = loop(set_inputs)

    # CompiledAdvance.advance with a no-op in place of the compiled call (the stats keep the last real call's)
    state = model.initial_state()
    model.reset_solver_cache()
    state = model.advance(state, dt, same)
    noop = types.SimpleNamespace(**{a: getattr(kernel, a) for a in dir(kernel) if not a.startswith("__")})
    noop.advance_outputs = lambda *a: None
    t_noop = best(lambda: _time_calls(lambda: None, calls))

    def stepper_run():
        stepper.k = noop
        try:
            model.problem.inputs = same
            alpha = state.alpha
            h_min = dt / 1024.0
            t0 = time.perf_counter()
            counts = getattr(stepper, "advance_counts", None)      # the call BoomStructure.advance makes
            for k in range(calls):
                if counts is None:
                    stepper.advance(alpha, alpha.t + dt, dt, h_min=h_min, tolerance=None, max_attempts=None)
                else:
                    counts(alpha, alpha.t + dt, dt, h_min, None, None)
            return time.perf_counter() - t0
        finally:
            stepper.k = kernel
    stepper_py = best(stepper_run) - t_noop

    # BoomStructure.advance with the stepper replaced by a no-op returning a fixed (alpha, stats)
    stepper.k = kernel
    alpha1, stats1 = stepper.advance(state.alpha, state.alpha.t + dt, dt, h_min=dt / 1024.0)
    counts1 = (alpha1, stepper.stats.tolist(), 0.0)
    # advance: the trees before the change; advance_counts: after it (BoomStructure.advance calls one of them)
    fake = types.SimpleNamespace(advance=lambda *a, **kw: (alpha1, stats1), advance_counts=lambda *a: counts1,
                                 reset=lambda: None, k=kernel)

    def model_run():
        model.stepper = fake
        try:
            t0 = time.perf_counter()
            for k in range(calls):
                model.advance(state, state.alpha.t + dt, inputs_pool[k])
            return time.perf_counter() - t0
        finally:
            model.stepper = stepper
    model_py = best(model_run) - t_noop

    print(f"Table-1 cantilever, {n_el} elements, fixed {dt} s steps; {repo}")
    print(f"best of {repeats} x {calls} calls, us per call")
    print("| piece | us per call |")
    print("|---|---:|")
    rows = [("call, new inputs each call (FMU-like)", call_fresh), ("call, the same inputs object", call_same),
            ("kernel (step_nb.advance_outputs)", kern), ("of it: dispatch (0-attempt call)", disp),
            ("python = call (new inputs) - kernel, same runs", py),
            ("BoomStructure.check_inputs", check), ("BoomProblem.inputs setter", setter),
            ("CompiledAdvance around the kernel (no-op kernel)", stepper_py),
            ("BoomStructure.advance around the stepper (no-op stepper)", model_py)]
    for name, v in rows:
        print(f"| {name} | {1e6 * v:.1f} |")
    print(f"\nthe dispatch's arguments one by one (each alone to a trivial compiled function, less an int's "
          f"{1e6 * base:.2f} us):")
    print("| argument | arrays | us |")
    print("|---|---:|---:|")
    for name, count, v in unbox:
        if count > 1 or v > 0.05:
            print(f"| {name} | {count} | {1e6 * v:.2f} |")
    print(f"| sum of all 18 | {sum(c for _, c, _ in unbox)} | {1e6 * sum(v for _, _, v in unbox):.2f} |")


def _time_calls(f, calls):
    t0 = time.perf_counter()
    for _ in range(calls):
        f()
    return time.perf_counter() - t0


if __name__ == "__main__":
    main()
