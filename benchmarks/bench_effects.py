"""Time saved by switching an effect off instead of running it neutral (or on).

    python benchmarks/bench_effects.py [--end-time 5] [--elements 10] [--repeat 3]

Runs scenes/default.toml (free hub at 3 rpm, beta = 80 deg, deploying) for a short window with each
variant below, repeated and interleaved (variant order rotated every round so drift on a shared machine
hits all of them alike), after one warm-up run that builds/unpacks the FMUs.  Prints the median wall time
per variant (total, setup = FMU load + initialisation, loop, do_step per FMU) and the process CPU time,
then the ratios of the pairs.  "Same answer" pairs also print the largest tip_deflection_z difference,
which tests/test_effects.py asserts to be at solver tolerance.

Machines are shared and noisy: compare the ratios within one run only.  Nothing here asserts timing.
"""
from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(REPO)]

# Neutral heating: no absorbed sun and no emission to 0 K space, so T stays at T_ref = 290 K (Q_T = 0).
NEUTRAL = ["heating.solar_flux=0", "boom.emissivity=0", "heating.initial_temperature=290",
           "heating.root_temperature=290"]
VARIANTS = {
    "coupled, full":              ["effects.heating=coupled"],
    "coupled, neutral":           ["effects.heating=coupled"] + NEUTRAL,
    "heating off":                ["effects.heating=off"],
    "heating off, deploy off":    ["effects.heating=off", "effects.deployment=false"],
    "heating off, speed 0":       ["effects.heating=off", "effects.deployment=true", "deployment.speed=0"],
    "coupled full, deploy off":   ["effects.heating=coupled", "effects.deployment=false"],
}
# (numerator, denominator, same answer expected?)
PAIRS = [
    ("heating off", "coupled, neutral", True),
    ("heating off", "coupled, full", False),
    ("heating off, deploy off", "heating off, speed 0", True),
    ("heating off, deploy off", "heating off", False),
    ("coupled full, deploy off", "coupled, full", False),
]


def one_run(overrides, cache):
    from orchestrator.master import run
    from orchestrator.scene import load_scene
    cpu0, wall0 = time.process_time(), time.perf_counter()
    res = run(load_scene(str(REPO / "scenes" / "default.toml"), overrides=overrides), None, cache=cache)
    cpu, wall = time.process_time() - cpu0, time.perf_counter() - wall0
    w = res.info["wall_time"]
    return {"wall": wall, "cpu": cpu, "setup": w["setup"], "loop": w["loop"],
            "struct": w["do_step"].get("structural", 0.0), "thermal": w["do_step"].get("thermal", float("nan")),
            "z": np.asarray(res["tip_deflection_z"], dtype=float)}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--end-time", type=float, default=5.0, help="simulated time per run [s]")
    ap.add_argument("--elements", type=int, default=10)
    ap.add_argument("--repeat", type=int, default=3, help="runs per variant (median reported)")
    args = ap.parse_args(argv)
    base = [f"run.end_time={args.end_time}", f"boom.elements={args.elements}"]
    names = list(VARIANTS)
    samples = {k: [] for k in names}
    with tempfile.TemporaryDirectory() as tmp:
        cache = Path(tmp) / "cache"
        one_run(base + ["run.end_time=0.02"], cache)                 # warm-up: build and unpack both FMUs
        for r in range(args.repeat):
            for k in names[r % len(names):] + names[:r % len(names)]:
                samples[k].append(one_run(base + VARIANTS[k], cache))

    med = {k: {f: statistics.median(s[f] for s in samples[k]) for f in ("wall", "cpu", "setup", "loop",
                                                                       "struct", "thermal")} for k in names}
    print(f"default scene, {args.end_time:g} s simulated, {args.elements} elements, "
          f"median of {args.repeat} interleaved runs [s]")
    print(f"{'variant':<27}{'wall':>8}{'cpu':>8}{'setup':>8}{'loop':>8}{'do_step S':>10}{'do_step T':>10}")
    for k in names:
        m = med[k]
        print(f"{k:<27}{m['wall']:>8.2f}{m['cpu']:>8.2f}{m['setup']:>8.2f}{m['loop']:>8.2f}"
              f"{m['struct']:>10.2f}{m['thermal']:>10.2f}")
    print()
    print(f"{'ratio (time a / time b)':<52}{'wall':>7}{'cpu':>7}{'loop':>7}  max|dz| a-b [m]")
    for a, b, same in PAIRS:
        dz = float(np.max(np.abs(samples[a][0]["z"] - samples[b][0]["z"])))
        tag = "same answer" if same else "different physics"
        print(f"{a + ' / ' + b:<52}{med[a]['wall'] / med[b]['wall']:>7.2f}{med[a]['cpu'] / med[b]['cpu']:>7.2f}"
              f"{med[a]['loop'] / med[b]['loop']:>7.2f}  {dz:.2e} ({tag})")


if __name__ == "__main__":
    main()
