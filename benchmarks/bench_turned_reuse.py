"""Modified Newton's reused LU turned per node against turned with the hub alone: counts and CPU, alternated.

    .venv/bin/python benchmarks/bench_turned_reuse.py [--cases cantilever,headline] [--rounds 2]

``hub`` is the rule before issue 13's per-node turn: every rotating triple turned with the hub frame (none for a
clamped hub); ``node`` the shipped one (`_BoomProblem.rotating_groups`: the hub's triples with the hub frame, each
node's four vectors with that node's triad).  ``hub`` is made by setting every triple's group to the hub's, in the
problem's array that the compiled stepper reads too.  Each run is a child process (fresh interpreter, warm kernel
cache), ``hub`` and ``node`` alternating:

* ``cantilever``: the Table-1 cantilever of bench_exudyn_peer.py (fixed steps, 30 s; 20 elements at 0.1 s is its
  equal-accuracy case), CPU of ``advance`` only, Newton iterations and matrix builds from the compiled stepper;
* ``headline``: `python -m orchestrator run scenes/default.toml --set boom.elements=10 --set
  solver.step_tolerance=1e-6` (100 s), run.json's structural and thermal do_step times and iterations.

Prints figures, asserts nothing (docs/performance.md has the reading).
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
CANTILEVER = ((20, 0.1), (10, 0.1), (20, 0.05), (10, 1e-3))


def _hub_only():
    """Patch BoomStructure so that every rotating triple turns with the hub frame (the former rule)."""
    from fmus.structural import assembly
    init = assembly.BoomStructure.__init__

    def patched(self, *args, **kwargs):
        init(self, *args, **kwargs)
        self.problem.rotating_groups[:] = 0
    assembly.BoomStructure.__init__ = patched


def _child(mode, case):
    sys.path.insert(0, str(REPO))
    sys.path.insert(0, str(REPO / "benchmarks"))
    if mode == "hub":
        _hub_only()
    if case == "headline":
        from orchestrator import cli
        with tempfile.TemporaryDirectory() as out:
            cli.main(["run", "scenes/default.toml", "--set", "boom.elements=10", "--set",
                      "solver.step_tolerance=1e-6", "--quiet", "--out", out])
            d = json.loads((Path(out) / "run.json").read_text())
        w = d["wall_time"]
        return {"structural": w["do_step"]["structural"], "thermal": w["do_step"]["thermal"], "loop": w["loop"],
                "iterations": d["newton"]["total"]}
    import bench_exudyn_peer as peer
    from fmus.structural import assembly
    builds = []
    advance = assembly.BoomStructure.advance

    def counted(self, *args, **kwargs):
        if self.stepper is None:
            raise SystemExit(f"the compiled stepper did not load: {self.kernel_status.message}")
        state = advance(self, *args, **kwargs)
        builds.append(self.stepper.stats[self.stepper.k.ST_FACTORIZATIONS])
        return state
    assembly.BoomStructure.advance = counted
    out = {}
    for n_el, dt in CANTILEVER:
        builds.clear()
        (_, z, _, steps, newton, _), _, cpu = peer.boomsim_run_once(n_el, dt, peer.T_END)
        out[f"{n_el}/{dt:g}"] = {"steps": steps, "iterations": newton, "builds": int(sum(builds)), "cpu": cpu,
                                 "z": [float(x) for x in z]}
    return out


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--cases", default="cantilever,headline")
    p.add_argument("--rounds", type=int, default=2)
    p.add_argument("--child", nargs=2, metavar=("MODE", "CASE"), help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.child:
        print(json.dumps(_child(*args.child)))
        return
    for case in args.cases.split(","):
        runs = {"hub": [], "node": []}
        for _ in range(args.rounds):
            for mode in ("hub", "node"):
                done = subprocess.run([sys.executable, __file__, "--child", mode, case], cwd=REPO,
                                      capture_output=True, text=True, check=True)
                runs[mode].append(json.loads(done.stdout.strip().splitlines()[-1]))
        if case == "headline":
            print("headline (10 elements, 1e-6 m, 100 s): per run structural / thermal do_step [s], their ratio")
            for mode, rs in runs.items():
                print(f"  {mode:4s} iterations {rs[0]['iterations']}; " + "; ".join(
                    f"{r['structural']:.2f} / {r['thermal']:.3f} ({r['structural'] / r['thermal']:.1f})" for r in rs))
            continue
        print("cantilever (Table 1, 30 s): steps, Newton iterations, builds, iterations + 10 builds, "
              "us per step (best of the rounds), tip z |node - hub| / peak")
        for key in runs["hub"][0]:
            line = f"  {key:9s}"
            for mode in ("hub", "node"):
                r = runs[mode][0][key]
                best = min(x[key]["cpu"] for x in runs[mode])
                line += (f" | {mode}: {r['steps']:5d} {r['iterations']:6d} {r['builds']:4d} "
                         f"{r['iterations'] + 10 * r['builds']:6d} {1e6 * best / r['steps']:5.0f} us")
            za, zb = runs["hub"][0][key]["z"], runs["node"][0][key]["z"]
            peak = max(abs(x) for x in za)
            line += f" | dz {max(abs(a - b) for a, b in zip(za, zb)) / peak:.1e}"
            print(line)


if __name__ == "__main__":
    main()
