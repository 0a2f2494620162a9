"""The thermal advance per communication step, numpy (TubeHeat.advance_numpy) against compiled (tube_heat_nb), and
the first-ever compile of the thermal kernel.

    python benchmarks/bench_thermal_compiled.py [--rounds 5] [--steps 2500] [--elements 10] [--profile]

The workload is the headline scene's thermal side (scenes/default.toml): sun at 80 deg, H = 0.04 s, the Fig. 5
deployment 0.1 -> 7.5 m then fixed length, slopes that vibrate as the structural FMU's do.  Rounds alternate
numpy and compiled on the same prebuilt inputs, so that the ratio of each round is measured under the same load.
The compile and the warm load are timed in fresh interpreters with an empty (then warm) BOOMSIM_JIT_CACHE.
``--profile`` prints instead where the numpy path's time goes (cProfile, one round).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from fmus.structural.deployment import DeploymentProfile                  # noqa: E402
from fmus.thermal.tube_heat import ThermalConfig, ThermalInputs, TubeHeat  # noqa: E402

H = 0.04
FIG5 = DeploymentProfile(0.1, speed=0.2, final_length=7.5, acceleration=0.1)   # the headline deployment (Fig. 5)


def headline_inputs(steps, n):
    x = np.linspace(0.0, 1.0, n + 1)
    out = []
    for k in range(steps):
        t = k * H
        slope = 2e-3 * math.sin(4.4 * t) * x * (2.0 - x) + 1e-3 * math.sin(410.0 * t) * math.exp(-t) * x
        rz = np.zeros((n + 1, 3))
        rz[:, 0], rz[:, 2] = -slope, 1.0
        out.append(ThermalInputs(rz, *FIG5(t)[:2]))
    return out


def per_step(model, inputs):
    """Seconds per communication step over the whole input sequence, and the accepted sub-steps."""
    state = model.initial_state()
    sub = 0
    start = time.perf_counter()
    for k, inp in enumerate(inputs):
        state = model.advance(state, (k + 1) * H, inp, max_attempts=100000)
        sub += state.substeps
    return (time.perf_counter() - start) / len(inputs), sub


LOAD_SCRIPT = textwrap.dedent(f'''
    import json, sys, time
    sys.path.insert(0, {str(REPO)!r})
    start = time.perf_counter()
    from fmus.thermal import tube_heat
    loaded = tube_heat.load_kernel()
    print(json.dumps({{"compiled_now": loaded.compiled_now, "seconds": loaded.seconds,
                      "wall": time.perf_counter() - start, "message": loaded.message}}))
''')


def compile_times():
    """(first-ever load, warm load) in fresh interpreters on an empty, then warm, jit cache."""
    with tempfile.TemporaryDirectory(prefix="boomsim_jit_bench_") as tmp:
        env = dict(os.environ, BOOMSIM_JIT_CACHE=tmp)
        env.pop("BOOMSIM_NUMBA", None)
        runs = []
        for _ in range(2):
            done = subprocess.run([sys.executable, "-c", LOAD_SCRIPT], capture_output=True, text=True, env=env,
                                  check=True)
            runs.append(json.loads(done.stdout.strip().splitlines()[-1]))
    return runs


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--steps", type=int, default=2500, help="communication steps per round (2500: 100 s)")
    parser.add_argument("--elements", type=int, default=10)
    parser.add_argument("--profile", action="store_true", help="cProfile the numpy path (one round) and stop")
    args = parser.parse_args(argv)
    if args.profile:
        import cProfile
        import pstats
        model = TubeHeat(ThermalConfig(elements=args.elements, incidence=math.radians(80.0)), compiled=False)
        inputs = headline_inputs(args.steps, args.elements)
        seconds, _ = per_step(model, inputs)
        print(f"numpy, unprofiled: {seconds * 1e6:.1f} us per communication step")
        profiler = cProfile.Profile()
        profiler.runcall(per_step, model, inputs)
        pstats.Stats(profiler).sort_stats("cumulative").print_stats(14)
        return 0

    first, warm = compile_times()
    if first["message"].startswith(("numba", "BOOMSIM_NUMBA", "the compiled")):
        print(f"no compiled kernel: {first['message']}")
        return 1
    print(f"first-ever load (compile): {first['seconds']:.1f} s (compiled now: {first['compiled_now']}); "
          f"warm load: {warm['seconds']:.2f} s (import of tube_heat included: {warm['wall']:.2f} s)")

    cfg = ThermalConfig(elements=args.elements, incidence=math.radians(80.0))
    numpy_model, compiled_model = TubeHeat(cfg, compiled=False), TubeHeat(cfg, compiled=True)
    inputs = headline_inputs(args.steps, args.elements)
    per_step(compiled_model, inputs[:50])          # first calls outside the timing
    print(f"{args.elements} elements, {args.steps} communication steps of {H} s per round, alternating")
    ratios, t_np, t_nb = [], [], []
    for r in range(args.rounds):
        a, sub_a = per_step(numpy_model, inputs)
        b, sub_b = per_step(compiled_model, inputs)
        assert sub_a == sub_b, (sub_a, sub_b)
        t_np.append(a)
        t_nb.append(b)
        ratios.append(a / b)
        print(f"  round {r + 1}: numpy {a * 1e6:7.1f} us/step, compiled {b * 1e6:6.1f} us/step, ratio {a / b:5.1f}"
              f"  ({sub_a / args.steps:.2f} sub-steps per step)")
    print(f"median: numpy {np.median(t_np) * 1e6:.1f} us/step, compiled {np.median(t_nb) * 1e6:.1f} us/step, "
          f"ratio {np.median(ratios):.1f} (range {min(ratios):.1f}-{max(ratios):.1f}); per 100 s run: "
          f"{np.median(t_np) * 2500:.2f} s vs {np.median(t_nb) * 2500:.3f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
