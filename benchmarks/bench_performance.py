"""What accuracy costs in time: wall time, its split and peak memory of boomsim runs.

Every measurement is one ``python -m orchestrator run`` in a child process; the numbers come from
the child's ``run.json`` (``wall_time.loop``, ``wall_time.do_step.structural``, ``.thermal``,
``wall_time.fmi_get_set``, ``wall_time.master_overhead``, ``master_overhead_fraction``) and the
child's peak resident set size from ``os.wait4`` (``ru_maxrss``, KiB on Linux, of that child alone).

FMUs are built and cached on the first run of a new element count, so every element count first
gets a ``WARMUP_END_TIME`` warm-up run whose time is not reported.

Usage::

    /tmp/venv/bin/python benchmarks/bench_performance.py --headline
    /tmp/venv/bin/python benchmarks/bench_performance.py --headline --repeat 5    # min / median / max of 5
    /tmp/venv/bin/python benchmarks/bench_performance.py --elements 5,10,20,40 --elements-end-time 5
    /tmp/venv/bin/python benchmarks/bench_performance.py --durations 5,10,20
    /tmp/venv/bin/python benchmarks/bench_performance.py --elements 80 --elements-end-time 2
    /tmp/venv/bin/python benchmarks/bench_performance.py --headline --set solver.step_tolerance=0   # fixed steps

``--set KEY=V`` (repeatable) passes scene overrides to every run.  The structural sub-steps of a run (the sum
of the ``structural_steps`` output: with the adaptive default they are more than the communication steps
while the short boom rings) are reported with the cost per sub-step.

Prints markdown tables. Asserts nothing about timing (shared, noisy machines: compare ratios
within one run).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
SCENE = "scenes/default.toml"
# Short warm-up run that triggers (and absorbs) the FMU build for a new element count.
WARMUP_END_TIME = 0.05          # s
# Default simulated time for the element-count sweep: long enough that the loop time dominates
# the per-step jitter, short enough that n = 40 stays within a minute.
ELEMENTS_END_TIME = 5.0         # s
HEADLINE_END_TIME = 100.0       # s, Fig. 7(b)
HEADLINE_TARGET = 10.0          # s wall, issue target
OVERHEAD_TARGET = 0.10          # fraction of loop time, issue target


EXTRA_SETTINGS: list[str] = []     # --set KEY=V, for every run


def _structural_steps(out: Path) -> float:
    """Sum of the structural_steps output over the run (NaN if the column is absent)."""
    from orchestrator.results import Results
    res = Results.load(out)
    for name in res.columns:
        if name.rpartition(".")[2] == "structural_steps":
            return float(np.sum(np.asarray(res[name], dtype=float)[1:]))
    return float("nan")


def run_scene(end_time: float, elements: int, out: Path) -> dict:
    """Run the default scene in a child process and return its measurements.

    Parameters
    ----------
    end_time : float
        Simulated time ``run.end_time`` [s].
    elements : int
        Beam elements ``boom.elements`` [-].
    out : Path
        Output folder for ``results.csv`` and ``run.json``.

    Returns
    -------
    dict
        ``child_wall`` [s] (process wall, including Python start-up and FMU setup), ``total``,
        ``setup``, ``loop``, ``structural``, ``thermal``, ``get_set``, ``overhead`` [s],
        ``overhead_fraction`` [-], ``maxrss_mib`` [MiB], ``steps`` [-], ``newton_total`` [-].
    """
    cmd = [sys.executable, "-m", "orchestrator", "run", SCENE,
           "--set", f"run.end_time={end_time}", "--set", f"boom.elements={elements}",
           "--out", str(out), "--quiet"]
    for kv in EXTRA_SETTINGS:
        cmd += ["--set", kv]
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    # wait4 gives the rusage of this child alone (RUSAGE_CHILDREN would be the max over all).
    _, status, ru = os.wait4(proc.pid, 0)
    child_wall = time.perf_counter() - t0
    proc.returncode = os.waitstatus_to_exitcode(status)
    err = proc.stderr.read().decode(errors="replace")
    proc.stdout.close()
    proc.stderr.close()
    if proc.returncode != 0:
        raise RuntimeError(f"run failed (n={elements}, T={end_time}): {err[-2000:]}")
    d = json.loads((out / "run.json").read_text())
    if d.get("status") != "completed":
        raise RuntimeError(f"run not completed (n={elements}, T={end_time}): {d.get('error')}")
    w = d["wall_time"]
    return dict(child_wall=child_wall, total=w["total"], setup=w["setup"], loop=w["loop"],
                structural=w["do_step"]["structural"], thermal=w["do_step"]["thermal"],
                get_set=w.get("fmi_get_set", float("nan")), overhead=w["master_overhead"],
                overhead_fraction=w["master_overhead_fraction"],
                maxrss_mib=ru.ru_maxrss / 1024.0, steps=d["steps"]["done"],
                newton_total=d.get("newton", {}).get("total", float("nan")),
                sub_steps=_structural_steps(out))


def warm_up(elements: int, tmp: Path) -> float:
    """Build/cache the FMUs for ``elements`` with a short run; return its child wall time [s]."""
    return run_scene(WARMUP_END_TIME, elements, tmp / f"warm_n{elements}")["child_wall"]


def loglog_slope(x, y) -> float:
    """Least-squares slope of log y against log x [-]."""
    return float(np.polyfit(np.log(np.asarray(x, float)), np.log(np.asarray(y, float)), 1)[0])


def _split_row(label: str, r: dict) -> str:
    loop = r["loop"]
    return (f"| {label} | {r['child_wall']:.2f} | {r['setup']:.2f} | {loop:.2f} | "
            f"{r['structural']:.2f} ({100 * r['structural'] / loop:.1f} %) | "
            f"{r['thermal']:.2f} ({100 * r['thermal'] / loop:.1f} %) | "
            f"{r['get_set']:.3f} ({100 * r['get_set'] / loop:.1f} %) | "
            f"{r['overhead']:.3f} ({100 * r['overhead_fraction']:.1f} %) | {r['maxrss_mib']:.0f} |")


SPLIT_HEADER = ("| run | child wall [s] | setup [s] | loop [s] | structural do_step [s] | "
                "thermal do_step [s] | FMI get/set [s] | master overhead [s] | peak RSS [MiB] |\n"
                "|---|---|---|---|---|---|---|---|---|")


def headline(tmp: Path, repeat: int = 1) -> None:
    warm_up(10, tmp)
    runs = [run_scene(HEADLINE_END_TIME, 10, tmp / f"headline_{i}") for i in range(repeat)]
    print(f"\n### Headline: default scene (Fig. 7b), 0-{HEADLINE_END_TIME:g} s, 10 elements\n")
    print(SPLIT_HEADER)
    for i, r in enumerate(runs):
        print(_split_row("headline" if repeat == 1 else f"headline {i + 1}/{repeat}", r))
    if repeat > 1:
        walls = sorted(r["child_wall"] for r in runs)
        print(f"\nchild wall over {repeat} runs: min {walls[0]:.2f} s, median {float(np.median(walls)):.2f} s, "
              f"max {walls[-1]:.2f} s (the spread is the machine's noise: same work, same Newton iterations "
              f"{sorted({r['newton_total'] for r in runs})}); the line below is the median run.")
    r = sorted(runs, key=lambda x: x["child_wall"])[(len(runs) - 1) // 2]
    fmi_master = (r["get_set"] + r["overhead"]) / r["loop"]
    print(f"\nchild wall {r['child_wall']:.1f} s vs target {HEADLINE_TARGET:g} s: "
          f"x{r['child_wall'] / HEADLINE_TARGET:.2f}; loop {r['loop']:.1f} s "
          f"(x{r['loop'] / HEADLINE_TARGET:.2f}).  master overhead {100 * r['overhead_fraction']:.1f} %"
          f" of loop, FMI get/set + master {100 * fmi_master:.1f} % (target < "
          f"{100 * OVERHEAD_TARGET:.0f} %).  steps {r['steps']}, Newton iterations "
          f"{r['newton_total']}, structural per communication step {1e3 * r['structural'] / r['steps']:.2f} ms; "
          f"structural sub-steps {r['sub_steps']:.0f}, {1e3 * r['structural'] / r['sub_steps']:.2f} ms each, "
          f"{r['newton_total'] / r['sub_steps']:.2f} Newton iterations each.")


def elements_sweep(counts, end_time: float, tmp: Path) -> None:
    rows = []
    for n in counts:
        wu = warm_up(n, tmp)
        r = run_scene(end_time, n, tmp / f"el_n{n}")
        rows.append((n, wu, r))
    print(f"\n### Cost against element count (default scene, 0-{end_time:g} s)\n")
    print("| n | warm-up child wall [s] | loop [s] | loop per sim. s [s/s] | loop per sim. s per "
          "element [s/s] | structural [s] | sub-steps | structural per sub-step [ms] | thermal [s] | "
          "FMI get/set [s] | master overhead | Newton it. per sub-step | peak RSS [MiB] |\n"
          "|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for n, wu, r in rows:
        per_s = r["loop"] / end_time
        print(f"| {n} | {wu:.1f} | {r['loop']:.2f} | {per_s:.3f} | {per_s / n:.4f} | "
              f"{r['structural']:.2f} | {r['sub_steps']:.0f} | {1e3 * r['structural'] / r['sub_steps']:.3f} | "
              f"{r['thermal']:.3f} | {r['get_set']:.3f} | "
              f"{100 * r['overhead_fraction']:.1f} % | {r['newton_total'] / r['sub_steps']:.2f} | "
              f"{r['maxrss_mib']:.0f} |")
    if len(rows) >= 2:
        ns = [n for n, _, _ in rows]
        print(f"\nslope of log cost vs log n (all n): loop {loglog_slope(ns, [r['loop'] for *_, r in rows]):.2f}, "
              f"structural {loglog_slope(ns, [r['structural'] for *_, r in rows]):.2f}, "
              f"thermal {loglog_slope(ns, [r['thermal'] for *_, r in rows]):.2f}")
        for i in range(len(rows) - 1):
            (n0, _, a), (n1, _, b) = rows[i], rows[i + 1]
            print(f"  local slope n={n0}->{n1}: loop {math.log(b['loop'] / a['loop']) / math.log(n1 / n0):.2f}, "
                  f"structural {math.log(b['structural'] / a['structural']) / math.log(n1 / n0):.2f}")


def durations_sweep(durations, tmp: Path, elements: int = 10) -> None:
    warm_up(elements, tmp)
    rows = [(T, run_scene(T, elements, tmp / f"dur_{T:g}")) for T in durations]
    print(f"\n### Cost against simulated time (default scene, {elements} elements)\n")
    print("| end time [s] | child wall [s] | loop [s] | loop per sim. s [s/s] | structural [s] | sub-steps | "
          "thermal [s] | master overhead | Newton it. per sub-step | peak RSS [MiB] |\n"
          "|---|---|---|---|---|---|---|---|---|---|")
    for T, r in rows:
        print(f"| {T:g} | {r['child_wall']:.2f} | {r['loop']:.2f} | {r['loop'] / T:.3f} | "
              f"{r['structural']:.2f} | {r['sub_steps']:.0f} | {r['thermal']:.3f} | "
              f"{100 * r['overhead_fraction']:.1f} % | "
              f"{r['newton_total'] / r['sub_steps']:.2f} | {r['maxrss_mib']:.0f} |")
    if len(rows) >= 2:
        print(f"\nslope of log loop vs log end_time: {loglog_slope([T for T, _ in rows], [r['loop'] for _, r in rows]):.2f}")


def _floats(text: str):
    return [float(v) for v in text.split(",") if v.strip()]


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--headline", action="store_true", help="the 100 s default scene")
    p.add_argument("--repeat", type=int, default=1, metavar="N",
                   help="run the headline N times and report min / median / max (default 1)")
    p.add_argument("--elements", metavar="N,N,...", help="element counts, e.g. 5,10,20,40,80")
    p.add_argument("--elements-end-time", type=float, default=ELEMENTS_END_TIME, metavar="T",
                   help=f"simulated time of the element sweep [s] (default {ELEMENTS_END_TIME:g})")
    p.add_argument("--durations", metavar="T,T,...", help="end times at 10 elements, e.g. 5,10,20,40")
    p.add_argument("--set", action="append", default=[], metavar="KEY=V", help="scene override for every run")
    args = p.parse_args(argv)
    EXTRA_SETTINGS[:] = args.set
    if not (args.headline or args.elements or args.durations):
        p.error("give at least one of --headline, --elements, --durations")
    print(f"nproc {os.cpu_count()}; load average {os.getloadavg()}; {time.strftime('%Y-%m-%d %H:%M')}; "
          f"overrides {args.set or 'none'}")
    with tempfile.TemporaryDirectory(prefix="boomsim_perf_") as d:
        tmp = Path(d)
        if args.headline:
            headline(tmp, max(1, args.repeat))
        if args.elements:
            elements_sweep([int(v) for v in _floats(args.elements)], args.elements_end_time, tmp)
        if args.durations:
            durations_sweep(_floats(args.durations), tmp)
    print(f"\nload average at end {os.getloadavg()}")


if __name__ == "__main__":
    main()
