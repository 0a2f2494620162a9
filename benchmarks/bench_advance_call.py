"""One compiled structural advance call (step_nb.advance) repeated from the same state: its in-kernel cost per
sub-step at chosen moments of the section-4 run, robust against a shared machine's noise.

    .venv/bin/python benchmarks/bench_advance_call.py                         # t = 5, 20, 60 s; 10 elements
    .venv/bin/python benchmarks/bench_advance_call.py --times 5,60 --elements 20 --repeats 300

The section-4 deployment (free hub at 3 rpm, heated with the temperature ramp of bench_compiled_step.py,
adaptive 1e-6 m, h <= 0.04 s, communication step 0.04 s) runs up to each chosen communication step; there the
packed arguments of its step_nb.advance call (state, modified-Newton LU, time buffers) are kept, and the call is
repeated ``--repeats`` times from copies of them (the copies outside the clock), so every repeat does the same
sub-steps, Newton iterations and matrix builds.  The figure is the best repeat's wall time (perf_counter) per
sub-step: the machine's noise only ever adds.  ``dispatch``: the same call with a work budget of 0 attempts,
i.e. numba's argument unboxing and the call's set-up without a step.  t = 5 s is the start-ringing phase
(~16 sub-steps per communication step, a third of them building the iteration matrix), t = 60 s the deployed
boom (2 sub-steps, no builds).  Prints figures, asserts nothing; compare figures of one run (or alternate two
checkouts, ``BOOMSIM_JIT_CACHE`` separate).
"""
from __future__ import annotations

import argparse
import sys
import time
import types
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np                                                                  # noqa: E402

from fmus.structural.assembly import BoomStructure, StructuralConfig, StructuralInputs   # noqa: E402

SPIN_3RPM = 3.0 * 2.0 * np.pi / 60.0
H = 0.04


def _copy(args):
    """Fresh copies of the packed arguments (arrays and tuples of arrays, nested; scalars as they are)."""
    out = []
    for x in args:
        if isinstance(x, np.ndarray):
            out.append(x.copy())
        elif isinstance(x, tuple):
            out.append(tuple(_copy(x)))
        else:
            out.append(x)
    return out


def inputs_at(n, t):
    ramp = min(t, 1.0)
    return StructuralInputs(T0=np.full(n + 1, 290.0 + 10.0 * ramp), T1=np.linspace(0.0, 5.0, n + 1) * ramp,
                            T2=np.zeros(n + 1))


def captured_calls(n, times):
    """{t: packed arguments of the step_nb.advance call that ends at t} along one section-4 run."""
    model = BoomStructure(StructuralConfig(hub="free", spin_rate=SPIN_3RPM, thermal_loads=True, elements=n))
    if model.stepper is None:
        raise SystemExit(f"the compiled stepper did not load: {model.kernel_status.message}")
    stepper = model.stepper
    kernel = stepper.k
    wanted = {int(round(t / H)) for t in times}
    calls = {}
    state = model.initial_state()
    for k in range(1, max(wanted) + 1):
        t = k * H
        if k in wanted:
            grabbed = {}

            def grab(*args, _grabbed=grabbed):      # advance_outputs: advance's arguments and the outputs' array
                _grabbed["args"] = _copy(args[:-1])
                return kernel.advance_outputs(*args)

            stepper.k = types.SimpleNamespace(**{a: getattr(kernel, a) for a in dir(kernel) if not a.startswith("__")})
            stepper.k.advance_outputs = grab
            try:
                state = model.advance(state, t, inputs_at(n, t))
            finally:
                stepper.k = kernel
            calls[round(t, 9)] = grabbed["args"]
        else:
            state = model.advance(state, t, inputs_at(n, t))
    return kernel, calls


def best_call(kernel, args, repeats, max_attempts=None):
    """(best wall seconds, the stats of that repeat) of kernel.advance(*args) from fresh copies."""
    best, stats = np.inf, None
    for _ in range(repeats):
        a = _copy(args)
        if max_attempts is not None:
            a[15] = max_attempts
        t0 = time.perf_counter()
        kernel.advance(*a)
        dt = time.perf_counter() - t0
        if dt < best:
            best, stats = dt, a[-1]
    return best, stats


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--times", default="5,20,60", help="comma-separated end times of the calls [s] (multiples of 0.04)")
    p.add_argument("--elements", type=int, default=10)
    p.add_argument("--repeats", type=int, default=200)
    args = p.parse_args(argv)
    times = [float(x) for x in args.times.split(",")]
    kernel, calls = captured_calls(args.elements, times)
    print(f"section-4 run, {args.elements} elements; step_nb.advance repeated {args.repeats}x from the same state, "
          f"best wall time")
    print("| call ending at t [s] | sub-steps | Newton it. | matrix builds | best call [us] | per sub-step [us] |")
    print("|---:|---:|---:|---:|---:|---:|")
    k = kernel
    for t, a in sorted(calls.items()):
        best, st = best_call(kernel, a, args.repeats)
        steps = int(st[k.ST_STEPS])
        print(f"| {t:g} | {steps} | {int(st[k.ST_ITERATIONS])} | {int(st[k.ST_FACTORIZATIONS])} | {1e6 * best:.1f} | "
              f"{1e6 * best / steps:.1f} |")
    first = calls[min(calls)]
    best, st = best_call(kernel, first, args.repeats, max_attempts=0)
    assert int(st[k.ST_STATUS]) == k.BUDGET
    print(f"dispatch (the call with a budget of 0 attempts: argument unboxing and set-up): {1e6 * best:.1f} us")


if __name__ == "__main__":
    main()
