"""Accuracy against wall time for the Fig. 4 heated cantilever and the Fig. 7(b) deployment; writes docs/accuracy.md.

    python benchmarks/accuracy_study.py [--jobs N] [--out results/accuracy]

Three parts, all through the `boomsim study` / `boomsim sweep` runner (one process per run, finished runs
reused on a re-run, so an interrupted regeneration loses nothing):

1. study of scenes/heated_cantilever.toml over a 30 s window (Fig. 4 runs 300 s: shortened for the budget);
2. study of scenes/default.toml (Fig. 7b) over 40 s (deployment ends at 39 s; the paper runs 100 s);
3. flutter growth rate of the heated cantilever over 150 s (about 14 bending periods) against the coupling
   scheme and the generalized-alpha spectral radius, at the default steps (a sweep, no reference).

Each study varies one setting at a time about the reference (finest values):
solver.step_tolerance 0/1e-5/1e-6/1e-7/1e-8 m, solver.time_step 0.01/0.005/0.0025 s,
run.communication_step 0.04/0.02/0.01 s, run.input_hold constant/midpoint, boom.elements 4/6/10,
run.coupling jacobi/gauss-seidel/iterative, solver.spectral_radius 0.6/0.8/0.9.  The structural step is at
most the communication step, so the time-step line holds H = 0.01 s and sub-steps it; the scenes'
H = h_max = 0.04 s (both together) is compared directly in the findings.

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
from orchestrator import batch, signals   # noqa: E402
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
DEFAULTS = {"solver.step_tolerance": 1e-6, "solver.time_step": 0.04, "run.communication_step": 0.04,
            "boom.elements": 10, "run.coupling": "gauss-seidel", "run.input_hold": "midpoint",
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
    def cheapest(key, error):
        """The fastest non-reference run of ``key`` whose error(row) is below RECOMMEND_TOL, or None."""
        ok = [r for r in rows[1:] if r["key"] == key and math.isfinite(error(r)) and error(r) < RECOMMEND_TOL]
        return min(ok, key=lambda r: r["wall_time"]) if ok else None

    rec, amp = [], []
    for key, _ in VARIES:
        best = cheapest(key, _tip)
        rec.append(f"{key} = {_g(best['value'])}" if best else
                   f"{key} = {_g(ref['value'].split(key + '=')[1].split(',')[0])} (reference; no coarser value "
                   f"reaches {RECOMMEND_TOL:g})")
        best = cheapest(key, lambda r: r["err_tip_z_envelope"])
        amp.append(f"{key} = {_g(best['value'])}" if best else f"{key}: none coarser than the reference")
    lines.append(f"Cheapest value per setting with tip error < {RECOMMEND_TOL:g}: " + "; ".join(rec) + ".")
    lines.append(f"Cheapest value per setting with tip-z amplitude error < {RECOMMEND_TOL:g}: " + "; ".join(amp) + ".")
    lines.append("")
    return lines


CASES_BY_NAME = [(c, o) for c, _, o in CASES]

# Written by hand from the run of 2026-12-15 (2 shared cores); the tables above it are regenerated.
FINDINGS = """## Findings (hand-written from the 2026-12-15 runs; the tables are regenerated, this text is not)

**Since 2026-12-19 (issue 13) the default scene runs 15 elements at 1e-7 m**, chosen against the mesh- and
tolerance-converged Fig. 7(b) reference of `docs/reference/` (80 elements, 1e-8 m): 2.2 % in the running
amplitude and 2.8 % in the post-deployment mean of tip z, against 14.7 % and 3.2 % for the 10 elements and
1e-6 m these tables call the default; the sweep and the choice are in `docs/reference/README.md`.  The tables
here vary the settings about a 10-element reference, so they measure the time discretisation and the coupling,
not the distance to the converged mesh; they and this text are of 2026-12-15 (the numpy kernels) and were not
regenerated with the compiled ones, whose results agree with numpy's to round-off (tests/test_compiled_kernels.py,
tests/test_compiled_advance.py) and whose wall times are ~2-3x lower (`docs/performance.md`).

Tables regenerated 2026-12-15 04:42-04:49 UTC after the fourth speed-up round (`solver.force_tolerance` 1e-6,
Newton increments weighted by the lever arms; `docs/performance.md`): every error is unchanged to the digits
shown except the Newton-tolerance-level rows of Fig. 7(b) (time-step cap and coupling, now 0.9-1.5e-4 instead of
1.4-2.4e-4).  The wall times did not fall with the cheaper Newton: the machine ran ~35 % slower than for the
02:35 tables (`docs/performance.md`), so compare them within one table only; the "cheapest value" lines of
Fig. 4 swap between settings whose walls differ by less than that noise (Jacobi / Gauss-Seidel 5.4 / 5.6 s).

Since 2026-12-15 the structural steps are error-controlled (`solver.step_tolerance`, default 1e-6 m, steps up
to `solver.time_step`), and both studies use a reference at 1e-8 m with steps capped at 0.0025 s, iterative
coupling with the midpoint hold and rho_inf = 0.8 (rho_inf = 1 with adaptive steps keeps the undamped
cross-section modes alive and the steps near 1e-4 s; the spectral-radius line shows what damping changes).

**Fig. 4 heated cantilever (30 s).**  The mesh dominates by far: 4 and 6 elements differ from 10 by 9 % and
4 % of the tip-z peak (T1 at the tip by 0.014 and 0.002 K).  Everything else is below 1e-3: the held
exchange (`run.input_hold = constant`, the schema default and what every FMI master does) costs 5.1e-4 against the
midpoint hold at H = 0.01 s, while the midpoint hold at H = 0.04 s is at 3.0e-5 -- on this case the second-
order exchange allows 4x the communication step at a tenth of the coupling error; Gauss-Seidel vs iterative
5e-8, Jacobi 2e-6; the time-step cap 0.01/0.005 s against 0.0025 s 1.3e-4 (both runs settle at the same
error-limited steps below 0.005 s, hence equal); rho_inf 0.6/0.9 change the tip by 4e-7/1e-7; the step
tolerance does not bind at all for this fixed-length boom (1e-5 ... 1e-8 identical with the 0.0025 s cap).

**Fig. 7(b) deployment (40 s).**  The earlier finding (tip z depended by 50-96 % on rho_inf, and rho_inf = 1
diverged) is explained and gone: the 1 mm initial deflection of the 0.1 m stub rings at 410 rad/s, fixed
0.01 s steps (omega h = 4) did not resolve it and the numerical damping decided how much of it survived.
With error-controlled steps at 1e-8 m, rho_inf = 0.6 and 0.9 now differ from 0.8 by 1.1 % and 1.5 % of the
tip-z peak (0.048 m).  What remains is a *phase* error: the ringing accumulates ~10^3 rad of phase while the
boom deploys, and the pointwise tip-z error behaves as 2 |sin(dphi/2)| with dphi ~ tol^(2/3) (second order):
17 % at 1e-7, 73 % at 1e-6 (x4.3 = 10^(2/3) x 0.93), and at 1e-5 the phase has wrapped round (25 %, luck,
not accuracy); by the same law the 1e-8 reference itself is ~4 % from the exact phase.  The amplitude
measure (running peak) is within 12-21 % for 1e-5 ... 1e-7: it too moves with the phase, because the
vibration beats with the spin-driven and thermal response (the paper's "beat phenomenon" of Fig. 7b).  The
growth of the vibration amplitude with the length, which the paper describes, is right at the default: the
unheated deployment follows the adiabatic invariant within 1 % at 1e-6 m for rho_inf = 0.6 and 0.8, against
39 % of it with the old fixed 0.01 s steps (tests/test_boom_dynamics.py).  Tip y (<= 0.34 %), hub attitude
(<= 0.045 deg) and T1 at the tip (<= 0.004 K) move little with any setting except the mesh.  The mesh is the
largest error after the phase (6 elements: 71 % pointwise, 20 % amplitude); the coupling is negligible
(Gauss-Seidel 1.5e-4, Jacobi 1.4e-4, constant hold 3.4e-4); the communication step with the midpoint hold
gives 4.8 % / 6.7 % pointwise at H = 0.02 / 0.04 s but 0.5-0.7 % in amplitude (phase again).

**Flutter growth rate (150 s).**  All seven rows agree to 3 digits: sigma = 1.001-1.002e-3 /s (1.002-1.003e-3
with H = 0.01 s and the constant hold, the run of 2026-12-14), period 10.50 s, peak tip z 0.0766 m, with fixed or adaptive steps: at the scene's steps neither the coupling lag nor the
numerical damping (rho_inf 0.6 to 1.0) nor the step control changes the flutter growth rate measurably; the
growth is the physical thermal-lag mechanism (T1 lag ~21 s against the 10.5 s bending period).

**Cost of a digit.**  In the step tolerance: x2.76 wall time per 10x smaller Fig. 7(b) tip error (log-log fit
of the tolerance line, 04:42; x2.03 in the 02:35 tables, x2.25 before: the fit rides on wall times of runs two
at a time on a shared machine; 20.7 s at 1e-6 m to 40.8 s for the reference at 1e-8 m with its 0.0025 s cap
and iterative coupling); the steps grow as tol^(-1/3) while the phase error falls as tol^(2/3).  In the mesh:
4 -> 10 elements costs ~1.3-1.5x and is still the largest converging error.  The communication step costs little at
these sizes (the structural sub-steps dominate).  Wall times: 2 runs at a time on 2 shared cores, compare
within one table only.

**The communication step with the midpoint hold, directly (Fig. 7(b), 40 s, against the same reference).**
Scene settings otherwise (1e-6 m, Gauss-Seidel), each run alone on the machine, 2026-12-15:

| H = solver.time_step [s] | input hold | loop [s] | err tip z | err tip z amplitude | err tip y | err hub att. [deg] | err T1 tip [K] |
|---|---|---|---|---|---|---|---|
| 0.01 | constant (the former scene default) | 12.2 | 0.766 | 0.205 | 0.00253 | 0.0375 | 0.00295 |
| 0.02 | midpoint | 8.5 | 0.804 | 0.199 | 0.00268 | 0.0392 | 0.00312 |
| 0.04 | midpoint | 6.6 | 0.829 | 0.194 | 0.00280 | 0.0403 | 0.00337 |

With the midpoint hold the communication step (and the step cap with it) can go from 0.01 s to 0.04 s at no
visible cost in accuracy: every measure moves by less than the phase error of the step tolerance that all
three share, while the loop gets 1.8x cheaper.  (Fig. 4 above: midpoint at H = 0.04 s is 17x more
accurate than the constant hold at 0.01 s.)

**Recommended defaults (the scenes' defaults).**  `solver.step_tolerance = 1e-6` m (resolves the start
transient and the amplitude growth; for a pointwise Fig. 7(b) history to a few per cent use 1e-8 m, about
2x the time); `run.communication_step = solver.time_step = 0.04` s with `run.input_hold = "midpoint"`,
Gauss-Seidel, rho_inf = 0.8 -- set in every heated scene file (`scenes/default.toml`,
`heated_cantilever.toml`, `deploy_beta*.toml`).  The schema defaults stay at H = 0.01 s with the constant
hold: that is what any FMI master does with these FMUs (libcosim holds the latest values), so a scene that
says nothing reproduces them.  Spend the remaining budget on elements."""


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
           "shared cores with two runs at a time while other work ran: it is noisy, use it as a rough ratio.  "
           "`err tip z amplitude` compares running peaks max_{s<=t} |tip z(s)| (orchestrator/study.py), "
           "insensitive to a pure phase shift of a growing vibration.", ""]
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
        points += batch.expand_grid(scene, [(key, [value])])
    res = batch.run_points(points, out / "growth", jobs=args.jobs, log=log)
    doc += ["### Flutter growth rate of the heated cantilever (150 s, the scene's steps: H = h_max = 0.04 s, "
            "midpoint hold)", "",
            "Growth rate sigma of the tip-z oscillation about its running mean (`orchestrator.signals.growth_rate`: "
            "twiced one-period boxcar mean removed, half-cycle envelope peaks, least-squares slope of their log).  "
            "Each row changes one setting from the scene (gauss-seidel, rho_inf = 0.8).", "",
            "| setting | value | growth rate [1/s] | period [s] | peaks | peak tip z [m] | wall [s] |",
            "|---|---|---|---|---|---|---|"]
    from orchestrator.results import Results
    for (key, value), pr in zip(GROWTH_POINTS, res):
        s = signals.summarize(Results.load(pr.run_dir))
        doc.append(f"| {key} | {value} | {_g(s['growth_rate'], '{:.4g}')} | {_g(s['growth_period'], '{:.4g}')} | "
                   f"{s['growth_peaks']} | {_g(s['peak_tip_z'], '{:.4g}')} | {_g(s['wall_time'])} |")
    doc.append("")
    doc += FINDINGS.splitlines() + [""]
    Path(args.doc).write_text("\n".join(doc) + "\n", encoding="utf-8")
    log(f"wrote {args.doc}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
