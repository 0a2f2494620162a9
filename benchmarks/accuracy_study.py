"""Accuracy against wall time for the Fig. 4 heated cantilever and the Fig. 7(b) deployment; writes docs/accuracy.md.

    python benchmarks/accuracy_study.py [--jobs N] [--out results/accuracy]

Three parts, all through the `boomsim study` / `boomsim sweep` runner (one process per run, finished runs
reused on a re-run, so an interrupted regeneration loses nothing):

1. study of scenes/heated_cantilever.toml over a 30 s window (Fig. 4 runs 300 s: shortened for the budget);
2. study of scenes/default.toml (Fig. 7b) over 40 s (deployment ends at 39 s; the paper runs 100 s);
3. flutter growth rate of the heated cantilever over 150 s (about 14 bending periods) against the coupling
   scheme and the generalized-alpha spectral radius, at the default steps (a sweep, no reference).

Each study varies one setting at a time about the reference (finest values):
solver.time_step 0.01/0.005/0.0025 s, run.communication_step 0.04/0.02/0.01 s, boom.elements 4/6/10,
run.coupling jacobi/gauss-seidel/iterative, solver.spectral_radius 0.6/0.8/1.0.  The structural step is at
most the communication step, so the time-step line holds H = 0.01 s and sub-steps it.

Wall times are measured on whatever machine runs this (2 shared cores when docs/accuracy.md was written):
compare them as ratios within one run of this script.  About 20 min on 2 cores.
"""
from __future__ import annotations

import argparse
import math
import shutil
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from orchestrator import study as st      # noqa: E402
from orchestrator import sweep as sw      # noqa: E402
from orchestrator.scene import load_scene  # noqa: E402

VARIES = [("solver.step_tolerance", [0.0, 1e-5, 1e-6, 1e-7, 1e-8]),
          ("solver.time_step", [0.01, 0.005, 0.0025]),
          ("run.communication_step", [0.04, 0.02, 0.01]),
          ("boom.elements", [4, 6, 10]),
          ("run.coupling", ["jacobi", "gauss-seidel", "iterative"]),
          ("run.input_hold", ["constant", "midpoint"]),
          ("solver.spectral_radius", [0.6, 0.8, 0.9])]
# rho_inf = 0.8 in the reference, not 1: with adaptive steps rho_inf = 1 leaves the stiff cross-section modes
# undamped and the error control then holds the step at ~1e-4 s for the whole run (measured: 56 000 steps
# for the first 10 s of the deployment at 1e-6 m against 4 000 with 0.8); the spectral-radius line shows
# what the damping changes.
REFERENCE = [("solver.spectral_radius", 0.8)]
CASES = [("heated_cantilever", "Fig. 4 heated cantilever (clamped, beta = 80 deg)", ["run.end_time=30"]),
         ("default", "Fig. 7(b) deployment (free hub, 3 rpm, beta = 80 deg)", ["run.end_time=40"])]
GROWTH_WINDOW = ["run.end_time=150"]
GROWTH_POINTS = [("run.coupling", "jacobi"), ("run.coupling", "gauss-seidel"), ("run.coupling", "iterative"),
                 ("solver.spectral_radius", 0.6), ("solver.spectral_radius", 1.0),
                 ("solver.step_tolerance", 0.0), ("solver.step_tolerance", 1e-8)]
RECOMMEND_TOL = 1e-2      # a setting is "good enough" when its max tip error is below 1 % of the peak
DEFAULTS = {"solver.step_tolerance": 1e-6, "solver.time_step": 0.01, "run.communication_step": 0.01,
            "boom.elements": 10, "run.coupling": "gauss-seidel", "run.input_hold": "constant",
            "solver.spectral_radius": 0.8}


def _g(v, fmt="{:.3g}"):
    if isinstance(v, float):
        return "–" if math.isnan(v) else fmt.format(v)
    return str(v)


def _tip(r):
    return st._tip_error(r)


def cost_per_digit(rows, key):
    """Wall-time factor for 10x less tip error along one line: 10**(-1/slope) of log(err) vs log(wall)."""
    pts = [(r["wall_time"], _tip(r)) for r in rows if r["key"] == key and not r["reference"]]
    pts = [(w, e) for w, e in pts if math.isfinite(w) and math.isfinite(e) and e > 0 and w > 0]
    if len(pts) < 2:
        return float("nan"), float("nan")
    import numpy as np
    lw, le = np.log10([p[0] for p in pts]), np.log10([p[1] for p in pts])
    if np.ptp(lw) < 0.05:
        return float("nan"), float("nan")
    slope = np.polyfit(lw, le, 1)[0]
    order = float("nan")
    return (10.0 ** (-1.0 / slope) if slope < 0 else float("inf")), order


def section(rows, title, case):
    ref = rows[0]
    lines = [f"### {title}", "", f"Reference run: `{ref['value']}`, wall time {_g(ref['wall_time'])} s.  "
             f"Base scene `scenes/{case}.toml` with {', '.join(f'`{o}`' for o in dict(CASES_BY_NAME)[case])}.", "",
             "| setting | value | wall [s] | err tip z [-] | err tip z amplitude [-] | err tip y [-] | "
             "err hub att. [deg] | err T1 tip [K] |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rows[1:]:
        mark = " (default)" if DEFAULTS.get(r["key"]) == r["value"] else ""
        lines.append(f"| {r['key']} | {_g(r['value'])}{mark} | {_g(r['wall_time'])} | {_g(r['err_tip_z'])} | "
                     f"{_g(r['err_tip_z_envelope'])} | {_g(r['err_tip_y'])} | {_g(r['err_hub_attitude'])} | "
                     f"{_g(r['err_T1_tip'])} |")
    lines.append("")
    # which error dominates at the defaults (each default value against the reference, others at reference)
    at_default = [(r["key"], _tip(r)) for r in rows[1:] if DEFAULTS.get(r["key"]) == r["value"]]
    at_default = [(k, e) for k, e in at_default if math.isfinite(e)]
    if at_default:
        at_default.sort(key=lambda p: -p[1])
        lines.append("Tip error of each default setting alone (others at the reference), largest first: " +
                     ", ".join(f"{k} {e:.2g}" for k, e in at_default) + ".")
    costs = []
    for key, _ in VARIES:
        f, _o = cost_per_digit(rows, key)
        if math.isfinite(f):
            costs.append(f"{key} x{f:.3g}")
        elif f == float("inf"):
            costs.append(f"{key}: error does not fall with cost")
    if costs:
        lines.append("Wall-time factor for one more digit (10x smaller tip error), log-log fit along each line: " +
                     "; ".join(costs) + ".")
    rec = []
    for key, values in VARIES:
        ok = [r for r in rows[1:] if r["key"] == key and math.isfinite(_tip(r)) and _tip(r) < RECOMMEND_TOL]
        if ok:
            cheapest = min(ok, key=lambda r: r["wall_time"])
            rec.append(f"{key} = {_g(cheapest['value'])}")
        else:
            rec.append(f"{key} = {_g(ref['value'].split(key + '=')[1].split(',')[0])} (reference; no coarser value "
                       f"reaches {RECOMMEND_TOL:g})")
    lines.append(f"Cheapest value per setting with tip error < {RECOMMEND_TOL:g}: " + "; ".join(rec) + ".")
    amp = []
    for key, values in VARIES:
        ok = [r for r in rows[1:] if r["key"] == key and math.isfinite(r["err_tip_z_envelope"])
              and r["err_tip_z_envelope"] < RECOMMEND_TOL]
        amp.append(f"{key} = {_g(min(ok, key=lambda r: r['wall_time'])['value'])}" if ok else
                   f"{key}: none coarser than the reference")
    lines.append(f"Cheapest value per setting with tip-z amplitude error < {RECOMMEND_TOL:g}: " + "; ".join(amp) + ".")
    lines.append("")
    return lines


CASES_BY_NAME = [(c, o) for c, _, o in CASES]

# Written by hand from the run of 2026-12-14 (2 shared cores); the tables above it are regenerated.
FINDINGS = """## Findings (hand-written from the 2026-12-14 run; the tables are regenerated, this text is not)

**Fig. 4 heated cantilever (30 s).**  The mesh dominates by far: 4 and 6 elements differ from 10 by 9 % and
4 % of the tip-z peak (T1 at the tip by 0.014 and 0.002 K).  Everything else is below 0.2 %: the
communication step (coupling lag of the held inputs) gives 1.5e-3 at H = 0.04 s and 5e-4 at 0.02 s, first
order in H (ratio 3.0 = (1 - 1/4)/(1/2 - 1/4) for p = 1 against the H = 0.01 reference); Jacobi costs 1e-3
against iterative, Gauss-Seidel 2e-5 (so at H = 0.01 s iterating buys nothing visible); the structural step
gives 3.9e-4 (h = 0.01) and 1.3e-4 (h = 0.005) against h = 0.0025, a ratio of 3.0, i.e. the error behaves as
first order in h here, not the second order of generalized-alpha alone (not resolved: the thermal load is
held over each communication step, which fixes H, so the h line should not see it; worth a look).
The spectral radius changes the tip by 1e-7 (0.8) and 5e-7 (0.6): numerical damping is irrelevant for the
10.5 s bending mode at h = 0.0025 s.  Extra digits: in time step or communication step each costs roughly
the inverse of the error ratio (first order: ~10x wall time per digit); in the mesh it is what the
element count costs (10 elements is not converged: 6 -> 10 still changes the tip by 4 %).
Hub attitude errors are 0 (clamped hub) and tip y is 0 (in-plane bending), so those columns are empty.

**Fig. 7(b) deployment (40 s).**  The reference (h = 0.0025, rho_inf = 1) is not a trustworthy reference for
this case: with rho_inf = 1 (no numerical dissipation) the structural solver diverges (Newton) at t = 8.92 s
with h = 0.01 and at t = 16.8 s with h = 0.005, so the time-step line has no completed run, and the runs
at rho_inf = 0.8 and 0.6 differ from it, *and from each other*, by ~50-96 % of the tip-z peak (0.053 m at
t = 39 s).  So while the boom deploys, tip z depends on the numerical damping of the high-frequency content
(what is excited as the boom lengthens), not on the physical 0.1-1 Hz bending alone: the Fig. 7(b) tip-z
curve is reproducible only for a fixed rho_inf and h.  Against this reference: the coupling lag is small
(Gauss-Seidel 1.4 %, Jacobi 0.6 %, H = 0.02/0.04 s 4.4/6.5 %) and the mesh large (6 elements 66 %,
4 elements 92 %).  Tip y (1e-3..1.5e-2 relative), hub attitude (< 0.06 deg) and T1 at the tip (< 0.02 K)
are far less sensitive.  This needs a follow-up (a deploying run at rho_inf = 0.8 with h = 0.01/0.005/0.0025
to separate h from rho_inf) before quoting digits for Fig. 7(b).

**Flutter growth rate (150 s).**  All five rows agree to 3-4 digits: sigma = 1.002-1.003e-3 /s, period
10.50 s, peak tip z 0.0766 m.  At H = h = 0.01 s neither the coupling lag (Jacobi, Gauss-Seidel, iterative)
nor the numerical damping (rho_inf 0.6 to 1.0) changes the flutter growth rate measurably: the growth is
the physical thermal-lag mechanism (T1 lag ~21 s against the 10.5 s bending period), not a numerical
artefact of the coupling or of the integrator, for this fixed-length cantilever.

**Cost of a digit.**  Both time discretisations behave as first order here (error ratio 3.0 per halving
against the finest run), so one more digit needs ~10x the steps.  The measured loop time grows much less than
the step count: for the cantilever (re-run on a quiet machine) h = 0.01 -> 0.0025 s is 4x the structural
steps but 10.3 -> 18.3 s, and H = 0.04 -> 0.01 s is 9.7 -> 18.3 s; the mesh 4 -> 10 elements costs ~1.3x.
So at these sizes a digit in time costs ~2-3x wall time, while the mesh error (the largest) is cheap to
reduce.  The deployment study's wall times were taken while other jobs loaded the 2 cores (up to 4 runs at a
time): compare only within that table, and not the "wall-time factor" fits.

**Recommended defaults.**  Keep rho_inf = 0.8 (free in accuracy for the cantilever, and rho_inf = 1 is not robust
while deploying), H = h = 0.01 s with Gauss-Seidel (coupling lag < 1e-3 of the peak; iterative only for
H > 0.01 s), and spend the budget on elements: the mesh is the dominant error in both cases.
"""


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--jobs", type=int, default=None)
    ap.add_argument("--out", default=str(REPO / "results" / "accuracy"))
    ap.add_argument("--doc", default=str(REPO / "docs" / "accuracy.md"))
    args = ap.parse_args(argv)
    out = Path(args.out)
    figs = REPO / "docs" / "figures"
    figs.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    log = lambda line: print(f"[{time.perf_counter() - t0:7.1f} s] {line}", flush=True)   # noqa: E731
    doc = ["# Accuracy against wall time", "",
           "Generated by `python benchmarks/accuracy_study.py` (do not edit by hand: rerun it).  Method: "
           "`boomsim study` (orchestrator/study.py) varies one setting at a time about a reference run of "
           "finest settings; errors are max differences over the run, on the reference time grid: tip "
           "deflection relative to the reference peak, hub attitude [deg], T1 at the tip node [K].  The "
           "mesh line compares tip quantities only (node numbering differs), and its reference is 10 elements, "
           "so it measures the change from n to 10 elements, not the distance to the converged mesh.", "",
           "Windows are shortened for the budget (Fig. 4: 30 s of 300 s; Fig. 7b: 40 s of 100 s; the growth "
           "part: 150 s).  Wall time = the co-simulation loop of the run (run.json `wall_time.loop`), measured on 2 "
           "shared cores with two runs at a time while other work ran: it is noisy, use it as a rough ratio.", ""]
    for case, title, overrides in CASES:
        scene = load_scene(REPO / "scenes" / f"{case}.toml", overrides)
        d = out / case
        rows = st.study(scene, VARIES, d, reference=REFERENCE, jobs=args.jobs, log=log)
        shutil.copy(d / "study.png", figs / f"accuracy_{case}.png")
        doc += section(rows, title, case)
        doc += [f"![work-precision {case}](figures/accuracy_{case}.png)", ""]
    # flutter growth rate against coupling and numerical damping (default steps, 150 s)
    scene = load_scene(REPO / "scenes" / "heated_cantilever.toml", GROWTH_WINDOW)
    points = []
    for key, value in GROWTH_POINTS:
        points += sw.expand_grid(scene, [(key, [value])])
    res = sw.run_points(points, out / "growth", jobs=args.jobs, log=log)
    doc += ["### Flutter growth rate of the heated cantilever (150 s, default steps H = h = 0.01 s)", "",
            "Growth rate sigma of the tip-z oscillation about its running mean (`orchestrator.sweep.growth_rate`: "
            "twiced one-period boxcar mean removed, half-cycle envelope peaks, least-squares slope of their log).  "
            "Each row changes one setting from the scene (gauss-seidel, rho_inf = 0.8).", "",
            "| setting | value | growth rate [1/s] | period [s] | peaks | peak tip z [m] | wall [s] |",
            "|---|---|---|---|---|---|---|"]
    from orchestrator.results import Results
    for (key, value), pr in zip(GROWTH_POINTS, res):
        s = sw.summarize(Results.load(pr.run_dir))
        doc.append(f"| {key} | {value} | {_g(s['growth_rate'], '{:.4g}')} | {_g(s['growth_period'], '{:.4g}')} | "
                   f"{s['growth_peaks']} | {_g(s['peak_tip_z'], '{:.4g}')} | {_g(s['wall_time'])} |")
    doc.append("")
    doc += FINDINGS.splitlines() + [""]
    Path(args.doc).write_text("\n".join(doc) + "\n", encoding="utf-8")
    log(f"wrote {args.doc}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
