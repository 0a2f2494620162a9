"""Master overhead of the orchestrator: how much of a run is spent outside the FMUs.

    python benchmarks/bench_orchestrator.py [--real] [--steps N]

1. Toy FMUs of the real interface size (10 elements: 33 rz, 33 temperatures, ~10 scalars) with trivial
   physics: the per-step cost of the master itself (set inputs, get outputs, bookkeeping, CSV row),
   for each coupling scheme.  These FMUs' do_step costs microseconds, so this is the master's floor.
2. --real: the project FMUs on scenes/default.toml for a short window; prints the run.json split
   (do_step per FMU, FMI get/set, state save/restore, master overhead and its fraction of the loop).

Machines are shared and noisy: compare the numbers within one run only.
"""
from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(REPO), str(REPO / "tests")]


def toy_overhead(steps: int) -> None:
    import os
    import test_master as toy
    from orchestrator import master
    from orchestrator.scene import load_scene
    saved = os.environ.get("BOOMSIM_CACHE")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        os.environ["BOOMSIM_CACHE"] = str(tmp / "cache")    # toys unpack into a throw-away cache
        s = toy.build_toy(tmp, "structure", nodes=11)
        t = toy.build_toy(tmp, "thermal", nodes=11)
        print(f"toy FMUs, 11 nodes, {steps} steps")
        print(f"{'scheme':<14}{'loop/step':>12}{'do_step':>12}{'get/set':>12}{'state':>12}{'master':>12}  [us/step]")
        for scheme in ("jacobi", "gauss-seidel", "iterative"):
            path = tmp / f"{scheme}.toml"
            path.write_text(f'[run]\nend_time = {steps * 0.01}\ncommunication_step = 0.01\ncoupling = "{scheme}"\n'
                            f'[boom]\nelements = 10\nfmu = "{s}"\n[heating]\nfmu = "{t}"\n')
            res = master.run(load_scene(path), tmp / scheme)
            w = res.info["wall_time"]
            us = 1e6 / steps
            print(f"{scheme:<14}{w['loop'] * us:12.1f}{sum(w['do_step'].values()) * us:12.1f}"
                  f"{w['fmi_get_set'] * us:12.1f}{sum(w['fmu_state'].values()) * us:12.1f}"
                  f"{w['master_overhead'] * us:12.1f}")
    if saved is None:
        os.environ.pop("BOOMSIM_CACHE", None)
    else:
        os.environ["BOOMSIM_CACHE"] = saved


def real_overhead(steps: int) -> None:
    from orchestrator import master
    from orchestrator.scene import load_scene
    print(f"\nproject FMUs, scenes/default.toml, {steps} steps of 0.01 s")
    print(f"{'scheme':<14}{'loop [s]':>10}{'structural':>12}{'thermal':>10}{'get/set':>10}{'state':>10}"
          f"{'master':>10}{'fraction':>10}")
    for scheme in ("gauss-seidel", "iterative"):
        scene = load_scene(REPO / "scenes" / "default.toml",
                           [f"run.end_time={steps * 0.01}", f"run.coupling={scheme}"])
        w = master.run(scene).info["wall_time"]
        print(f"{scheme:<14}{w['loop']:10.3f}{w['do_step']['structural']:12.3f}{w['do_step']['thermal']:10.3f}"
              f"{w['fmi_get_set']:10.4f}{sum(w['fmu_state'].values()):10.4f}{w['master_overhead']:10.4f}"
              f"{100 * w['master_overhead_fraction']:9.2f}%")


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--real", action="store_true", help="also time the project FMUs (builds them)")
    ap.add_argument("--real-steps", type=int, default=20)
    a = ap.parse_args()
    toy_overhead(a.steps)
    if a.real:
        real_overhead(a.real_steps)
