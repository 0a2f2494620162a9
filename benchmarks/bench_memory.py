"""Memory of a run against its length (issue 16): a 1e5 s run at a 0.01 s communication step must hold the
same memory as a 100 s run.

Each case runs in a fresh process (``python benchmarks/bench_memory.py`` spawns itself with ``--child``): the
default scene at a small mesh, ``run.communication_step = 0.01`` s, every step recorded (``run.output_step =
0``), results written to a temporary folder. The run is stopped after a fixed number of communication steps
(``--steps``, through the progress callback), the same for both lengths: so the 1e5 s run (1e7 steps planned)
does not have to finish, and what is compared is the memory a run holds for the same work, with the planned
length as the only difference. Printed per case: steps planned and done, wall time, VmRSS after the first step
and after the last, and the peak (ru_maxrss). Before issue 16 the master built the whole step list and
preallocated every result row: issue 16 measured 1.6 GB at 2e4 s and 3.9 GB at 1e5 s within 10 s.

    .venv/bin/python benchmarks/bench_memory.py                      # 2 elements, 2000 steps each
    .venv/bin/python benchmarks/bench_memory.py --elements 10 --steps 500
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def _vmrss_mib() -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


def child(end_time: float, steps: int, elements: int) -> dict:
    sys.path.insert(0, str(REPO))
    from orchestrator import master
    from orchestrator.scene import load_scene

    scene = load_scene(REPO / "scenes" / "default.toml",
                       [f"boom.elements={elements}", f"run.end_time={end_time}", "run.communication_step=0.01",
                        "solver.time_step=0.01", "run.output_step=0.0"])
    seen = {"n": 0, "first": None, "t": 0.0}

    def progress(t, end):
        seen["n"] += 1
        seen["t"] = t
        if seen["n"] == 1:
            seen["first"] = _vmrss_mib()
        if seen["n"] >= steps:
            raise KeyboardInterrupt        # stop here: the run.json says "interrupted", the rows are on disk

    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        try:
            master.run(scene, Path(tmp) / "out", progress=progress)
        except KeyboardInterrupt:
            pass
        wall = time.perf_counter() - t0
        last = _vmrss_mib()
        rows = sum(1 for _ in open(Path(tmp) / "out" / "results.csv")) - 1
    count = getattr(master, "_step_count", None)                   # absent before issue 16: build the list
    planned = count(end_time, 0.01) if count else len(master._steps(end_time, 0.01))
    return {"end_time": end_time, "planned": planned, "done": seen["n"],
            "time_reached": seen["t"], "rows_on_disk": rows, "wall_s": wall, "rss_first_mib": seen["first"],
            "rss_last_mib": last, "peak_rss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=2000, help="communication steps run in each case")
    ap.add_argument("--elements", type=int, default=2)
    ap.add_argument("--lengths", type=float, nargs="+", default=[100.0, 1e5, 100.0, 1e5],
                    help="run.end_time of each case, in order (default alternates 100 and 1e5 s twice)")
    ap.add_argument("--child", type=float, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child is not None:
        print(json.dumps(child(args.child, args.steps, args.elements)))
        sys.stdout.flush()
        os._exit(0)                        # pythonfmu's exit-time heap bug (orchestrator.master) cannot bite
    cache = os.environ.get("BOOMSIM_CACHE")
    print(f"boom.elements = {args.elements}, communication step 0.01 s, {args.steps} steps per case, "
          f"BOOMSIM_CACHE = {cache or '~/.cache/boomsim'}")
    print(f"{'end_time [s]':>12} {'planned':>10} {'done':>6} {'rows':>6} {'wall [s]':>9} "
          f"{'RSS 1st [MiB]':>14} {'RSS last [MiB]':>15} {'peak [MiB]':>11}")
    for end_time in args.lengths:                  # alternated: the second pair shows the noise
        out = subprocess.run([sys.executable, __file__, "--child", repr(end_time), "--steps", str(args.steps),
                              "--elements", str(args.elements)], capture_output=True, text=True, check=True)
        r = json.loads(out.stdout.strip().splitlines()[-1])
        print(f"{r['end_time']:>12g} {r['planned']:>10d} {r['done']:>6d} {r['rows_on_disk']:>6d} "
              f"{r['wall_s']:>9.1f} {r['rss_first_mib']:>14.1f} {r['rss_last_mib']:>15.1f} "
              f"{r['peak_rss_mib']:>11.1f}", flush=True)


if __name__ == "__main__":
    main()
