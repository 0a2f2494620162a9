"""The Table-1 cantilever of bench_exudyn_peer.py at its equal-accuracy setting (20 elements, fixed 0.1 s steps,
30 s): boomsim's CPU time per step, best of ``--repeats`` runs in one process.

    .venv/bin/python benchmarks/bench_cantilever_step.py [--repo DIR] [--repeats 7]

``--repo``: the checkout whose boomsim and bench_exudyn_peer.py are imported (default this one), so that two
checkouts can be run alternately (separate ``BOOMSIM_CACHE``).  Only ``advance`` is timed (bench_exudyn_peer.
boomsim_run_once).  Prints figures, asserts nothing.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--repo", default=str(Path(__file__).resolve().parents[1]))
    p.add_argument("--repeats", type=int, default=7)
    p.add_argument("--elements", type=int, default=20)
    p.add_argument("--dt", type=float, default=0.1)
    args = p.parse_args(argv)
    sys.path.insert(0, args.repo)
    sys.path.insert(0, str(Path(args.repo) / "benchmarks"))
    import bench_exudyn_peer as peer
    best = float("inf")
    for _ in range(args.repeats):
        (_, _, _, steps, newton, _), _, cpu = peer.boomsim_run_once(args.elements, args.dt, peer.T_END)
        best = min(best, cpu)
    print(f"{args.repo}: cantilever {args.elements} el., dt {args.dt:g} s, {peer.T_END:g} s: {steps} steps, {newton} "
          f"Newton it.; best CPU {1e3 * best:.1f} ms = {1e6 * best / steps:.0f} us per step")


if __name__ == "__main__":
    main()
