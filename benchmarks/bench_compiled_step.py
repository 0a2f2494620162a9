"""Per sub-step cost of the structural advance: the whole advance compiled (step_nb) against the integrator's
Python loop on the compiled kernels and on numpy, on the section-4 run, and its growth with the element count.

    .venv/bin/python benchmarks/bench_compiled_step.py                    # 10 elements, 10 s, 3 rounds
    .venv/bin/python benchmarks/bench_compiled_step.py --elements 5,10,20,40,80 --seconds 2 --rounds 2 --paths whole,loop

The section-4 deployment (free hub at 3 rpm, heated with the temperature ramp of tests/test_compiled_kernels.py,
adaptive 1e-6 m, h <= 0.04 s, communication step 0.04 s) is advanced ``--seconds`` on each path, the paths
alternating within a round.  ``whole``: BoomStructure.advance as production runs it (compiled_advance ->
step_nb.advance, one compiled call per communication step); ``loop``: GeneralizedAlpha.advance's Python loop
over the same compiled kernels (the stepper removed); ``numpy``: BOOMSIM_NUMBA=0's path (BoomStructure(compiled=
False)).  Every path takes the same steps (tests/test_compiled_advance.py), so the figure is CPU time
(time.thread_time, a shared machine's waiting does not count) per accepted sub-step, advance calls only (no
outputs).  Prints figures, asserts nothing; compare ratios within one run.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np                                                                  # noqa: E402

from fmus.structural.assembly import BoomStructure, StructuralConfig, StructuralInputs   # noqa: E402

SPIN_3RPM = 3.0 * 2.0 * np.pi / 60.0
H = 0.04


def model_for(path, n):
    cfg = StructuralConfig(hub="free", spin_rate=SPIN_3RPM, thermal_loads=True, elements=n)
    if path == "numpy":
        return BoomStructure(cfg, compiled=False)
    model = BoomStructure(cfg)
    if model.stepper is None:
        raise SystemExit(f"the compiled stepper did not load: {model.kernel_status.message}")
    if path == "loop":
        model.stepper = None
    return model


def run(model, seconds):
    """(CPU seconds in advance, accepted sub-steps, Newton iterations) over ``seconds`` of the run."""
    n = model.config.elements
    state = model.initial_state()
    cpu, steps, iterations = 0.0, 0, 0
    for k in range(1, int(round(seconds / H)) + 1):
        t = k * H
        ramp = min(t, 1.0)
        inputs = StructuralInputs(T0=np.full(n + 1, 290.0 + 10.0 * ramp), T1=np.linspace(0.0, 5.0, n + 1) * ramp,
                                  T2=np.zeros(n + 1))
        t0 = time.thread_time()
        state = model.advance(state, t, inputs)
        cpu += time.thread_time() - t0
        steps += state.steps
        iterations += state.newton_iterations
    return cpu, steps, iterations


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--elements", default="10", help="comma-separated element counts (default 10)")
    p.add_argument("--seconds", type=float, default=10.0, help="simulated time per run [s] (default 10)")
    p.add_argument("--rounds", type=int, default=3, help="alternating rounds (default 3)")
    p.add_argument("--paths", default="whole,loop,numpy", help="comma-separated: whole, loop, numpy")
    args = p.parse_args(argv)
    paths = args.paths.split(",")
    print(f"section-4 run, {args.seconds:g} s, H = {H} s; CPU time per accepted sub-step [us]")
    print("| elements | path | sub-steps | Newton it. / sub-step | rounds [us / sub-step] | best | vs whole |")
    print("|---:|---|---:|---:|---|---:|---:|")
    for n in (int(x) for x in args.elements.split(",")):
        models = {path: model_for(path, n) for path in paths}
        per = {path: [] for path in paths}
        counts = {}
        for _ in range(args.rounds):
            for path in paths:
                cpu, steps, iterations = run(models[path], args.seconds)
                per[path].append(1e6 * cpu / steps)
                counts[path] = (steps, iterations)
        best_whole = min(per["whole"]) if "whole" in per else None
        for path in paths:
            steps, iterations = counts[path]
            best = min(per[path])
            ratio = f"{best / best_whole:.2f}" if best_whole else "-"
            print(f"| {n} | {path} | {steps} | {iterations / steps:.2f} | "
                  f"{' / '.join(f'{x:.0f}' for x in per[path])} | {best:.0f} | {ratio} |")
        sys.stdout.flush()


if __name__ == "__main__":
    main()
