"""Accuracy against wall time for the Fig. 7(b) deployment and the Fig. 4 heated cantilever; writes docs/accuracy.md.

    python benchmarks/accuracy_study.py [--jobs N] [--out results/accuracy]

Every run goes through the `boomsim study` / `boomsim sweep` runner (orchestrator/study.py, orchestrator/batch.py:
one process per run, finished runs reused on a re-run, so an interrupted regeneration loses nothing).  Each
study is one-at-a-time about the **scene defaults** (the centre, read from the scene file, so "(default)" in the
tables is the scene's value, not a hand-kept list), and every run, the centre included, is measured against a
**converged reference** made at settings far finer than any row:

1. Fig. 7(b) (scenes/default.toml, the whole 100 s): against the shipped reference of docs/reference/
   (80 elements, 1e-8 m, h <= 2.5 ms, H = 0.01 s, iterative coupling), compared on its 0.01 s grid, with the
   well-posed measures of benchmarks/fig7b_reference.py (running amplitude, post-deployment mean and standard
   deviation of tip z) next to the pointwise errors; plus a mesh line at 1e-8 m (the mesh error without most
   of the step-tolerance error);
2. Fig. 4 (scenes/heated_cantilever.toml, the whole 300 s): against a reference run the study makes
   (`FIG4_REFERENCE`: 40 elements, 1e-8 m, h <= 2.5 ms, H = 0.01 s, iterative), and the same settings at 20
   elements to show how far the reference itself is from mesh convergence;
3. the flutter growth rate of the heated cantilever over 150 s against the coupling, the numerical damping,
   the step control and the mesh (a sweep, no reference: the rows are compared with each other).

Wall times are each run's co-simulation loop (run.json ``wall_time.loop``), on whatever machine runs this;
with ``--jobs 1`` (the default) also each run's CPU time, which the figures use.  The script records the load
average while it runs and writes it into the document.  About 14 min with ``--jobs 2`` and 16 min with
``--jobs 1`` on 2 shared cores at load 3-4 (2026-12-20).
"""
from __future__ import annotations

import argparse
import datetime as _dt
import json
import math
import os
import resource
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "benchmarks"))

import fig7b_reference as f7                # noqa: E402
from orchestrator import batch, signals     # noqa: E402
from orchestrator import study as st        # noqa: E402
from orchestrator.results import Results    # noqa: E402
from orchestrator.scene import load_scene   # noqa: E402

KEYS = ("boom.elements", "solver.step_tolerance", "solver.time_step", "run.communication_step", "run.coupling",
        "run.input_hold", "solver.spectral_radius")
STEPS_ETC = [("solver.step_tolerance", [0.0, 1e-5, 1e-6, 1e-7, 1e-8]),     # 0: fixed steps of solver.time_step
             ("solver.time_step", [0.01, 0.02, 0.04]),                    # the cap of the adaptive steps
             ("run.communication_step", [0.01, 0.02, 0.04]),              # the sub-steps are at most H
             ("run.coupling", ["jacobi", "gauss-seidel", "iterative"]),
             ("run.input_hold", ["constant", "midpoint"]),
             ("solver.spectral_radius", [0.6, 0.8, 0.9])]
FIG7B_LINES = [("boom.elements", [4, 6, 10, 15, 20, 30])] + STEPS_ETC
FIG7B_MESH_AT = 1e-8                          # m: the second mesh line's step tolerance
FIG7B_MESH_LINE = [6, 10, 15, 20, 30]
FIG4_LINES = [("boom.elements", [4, 6, 10, 15, 20])] + STEPS_ETC
FIG4_REFERENCE = [("boom.elements", 40), ("solver.step_tolerance", 1e-8), ("solver.time_step", 0.0025),
                  ("run.communication_step", 0.01), ("run.coupling", "iterative"), ("run.input_hold", "midpoint"),
                  ("solver.spectral_radius", 0.8)]
FIG4_REFERENCE_CHECK = 20                     # elements: the reference settings at a coarser mesh
TARGET = 0.05                                 # issue 13: the default within 5 % in amplitude and post-deployment mean
GROWTH_WINDOW = ["run.end_time=150"]
GROWTH_POINTS = [("run.coupling", "jacobi"), ("run.coupling", "gauss-seidel"), ("run.coupling", "iterative"),
                 ("solver.spectral_radius", 0.6), ("solver.spectral_radius", 1.0),
                 ("solver.step_tolerance", 0.0), ("solver.step_tolerance", 1e-8), ("boom.elements", 20)]


# Hand-written from the runs of 2026-12-20 (two passes, 00:44 and 01:18 UTC, identical results: the runs are
# deterministic), so a rerun reproduces its numbers; check them against the tables after any code change.
READING_7B = """**Reading (hand-written 2026-12-20 from these runs; the tables and bullets above are generated, this
paragraph is not).**  The scene defaults meet issue 13's target as measured (running amplitude and
post-deployment mean within 5 %), but the amplitude figure is not robust: at the same 15 elements a tighter
tolerance (1e-8 m) puts it at 8 %, and the 1e-8 m mesh line, which has most of the step-tolerance error
removed, puts the 15-element mesh itself at 8 % in the amplitude and 3.2 % in the mean.  At 1e-7 m the
tolerance's error partly cancels the mesh's: every run's post-deployment mean of tip z lies on the same side of
the reference's (checked by hand, signed differences +0.7 % to +9.6 %), and loosening the tolerance at 15
elements moves it towards the reference (3.2, 2.8, 1.1 % at 1e-8, 1e-7, 1e-6 m).  Within 5 % in both measures
without that cancellation takes 20 elements at 1e-8 m (amplitude 4.8 %, borderline) or 30 elements at 1e-8 m
(2.1 % and 1.2 %), several times the default's loop.  The mean converges roughly as 1/n at 1e-8 m (5.1, 3.2, 2.2,
1.2 % at 10, 15, 20, 30 elements) down to the reference's own ~1 %.  Choosing other defaults is not part of this
regeneration."""


def _g(v, fmt="{:.3g}"):
    if isinstance(v, float):
        return "–" if math.isnan(v) else fmt.format(v)
    return str(v)


def _pct(v):
    return "–" if not isinstance(v, float) or math.isnan(v) else f"{100 * v:.3g} %"


class LoadLog:
    """Per run this script actually ran (not reused): the 1-min load average at its end and, with one job at a
    time, the CPU time (user + system) of its process -- the growth of getrusage(RUSAGE_CHILDREN) from the
    previous run's end, exact when runs are sequential, and far less sensitive to the other work on a shared
    machine than the wall time.  Kept in ``OUT/loads.json`` so that a re-run reusing the runs reports them."""

    def __init__(self, path: Path, jobs: int):
        self.path = Path(path)
        self.jobs = jobs
        self.data = json.loads(self.path.read_text()) if self.path.is_file() else {}
        self._last = self._children_cpu()

    @staticmethod
    def _children_cpu():
        ru = resource.getrusage(resource.RUSAGE_CHILDREN)
        return ru.ru_utime + ru.ru_stime

    def logger(self, part, log):
        def on_line(line):
            log(line)
            if line.startswith("[") and "] " in line:
                name = line.split("] ", 1)[1].split(": ")[0]
                now = self._children_cpu()
                cpu = now - self._last if self.jobs == 1 else None
                self._last = now
                self.data[f"{part}/{name}"] = [_dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
                                               os.getloadavg()[0], cpu]
                self.path.parent.mkdir(parents=True, exist_ok=True)
                self.path.write_text(json.dumps(self.data, indent=1) + "\n")
        return on_line

    def cpu(self, part, name):
        v = self.data.get(f"{part}/{name}")
        return float(v[2]) if v and len(v) > 2 and v[2] is not None else float("nan")

    def text(self):
        if not self.data:
            return "not recorded"
        la = np.array([v[1] for v in self.data.values()])
        return (f"1-min load average at the end of each of the {len(la)} runs {la.min():.1f} to {la.max():.1f} "
                f"(median {np.median(la):.1f})")


def _time_span(run_dirs):
    """(first start, last finish, sum of the runs' total wall) from the runs' run.json."""
    starts, ends, total = [], [], 0.0
    for d in run_dirs:
        try:
            info = json.loads((Path(d) / "run.json").read_text())
        except (OSError, ValueError):
            continue
        starts.append(_dt.datetime.fromisoformat(info["started"]))
        ends.append(_dt.datetime.fromisoformat(info["finished"]))
        total += float((info.get("wall_time") or {}).get("total") or 0.0)
    return (min(starts), max(ends), total) if starts else (None, None, 0.0)


def _cost(r):
    """CPU time of the run when recorded (one job at a time), else its loop wall time."""
    return r["cpu"] if math.isfinite(r.get("cpu", float("nan"))) else r["wall_time"]


def _loop_wall(res):
    w = ((res.info or {}).get("wall_time") or {})
    return float(w.get("loop") or w.get("total") or float("nan"))


def _fallback_runs(run_dirs):
    """Runs whose structural FMU logged a message (the numba fallback logs one warning; a compiled run none)."""
    bad = []
    for d in run_dirs:
        try:
            info = json.loads((Path(d) / "run.json").read_text())
        except (OSError, ValueError):
            continue
        if (info.get("fmu_log") or {}).get("structural"):
            bad.append(str(d))
    return bad


def centre_of(scene, lines):
    """The scene's own value of every varied key: the centre of the one-at-a-time design."""
    return [(k, scene[k]) for k, _ in lines]


def fig7b_rows(study_rows, out_dir, loads):
    """The study rows with the well-posed measures of fig7b_reference.measures and the CPU time added (NaN for a
    failed run or one whose CPU time was not recorded)."""
    ref_cols = f7.load(f7.REFERENCE_CSV)
    rows = []
    for r in study_rows:
        r = dict(r)
        d = Path(out_dir) / r["run"]
        if r["status"] == "completed":
            r.update(f7.measures(f7.load(d), ref_cols))
        else:
            r.update({k: float("nan") for k in ("amplitude", "mean_z", "mean_y", "post_std_z", "pointwise_start",
                                                "pointwise_post", "attitude", "T1_tip")})
        r["dir"] = d
        r["cpu"] = loads.cpu("fig7b", d.name)
        rows.append(r)
    return rows


def _lines_with_centre(rows, lines, scene):
    """Per varied key, its rows in the order of the values given, the centre row inserted at the scene's value."""
    centre = rows[0]
    out = []
    for key, values in lines:
        by_value = {r["value"]: r for r in rows[1:] if r["key"] == key}
        for v in values:
            v = scene.with_overrides([(key, v)])[key]
            if v == scene[key]:
                out.append((key, v, centre, True))
            elif v in by_value:
                out.append((key, v, by_value[v], False))
    return out


def fig7b_table(entries, extra_head=""):
    lines = ["| setting | value | CPU [s] | loop [s] | amplitude | mean z | post std z | pointwise 0-5 s "
             "| pointwise 40-100 s | pointwise 0-100 s | tip y | hub att. [deg] | T1 tip [K] |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for key, v, r, is_default in entries:
        mark = " (default)" if is_default else ""
        bold = (lambda s: f"**{s}**") if is_default else (lambda s: s)
        lines.append(f"| {key}{extra_head} | {_g(v)}{mark} | {_g(r['cpu'])} | {_g(r['wall_time'])} | "
                     f"{bold(_pct(r['amplitude']))} | "
                     f"{bold(_pct(r['mean_z']))} | {_pct(r['post_std_z'])} | {_pct(r['pointwise_start'])} | "
                     f"{_pct(r['pointwise_post'])} | {_pct(r['err_tip_z'])} | {_pct(r['err_tip_y'])} | "
                     f"{_g(r['attitude'])} | {_g(r['T1_tip'])} |"
                     + ("" if r["status"] == "completed" else f" {r['status']}"))
    return lines


def fig4_table(entries, ref_growth):
    lines = ["| setting | value | CPU [s] | loop [s] | err tip z | err tip z amplitude | err T1 tip [K] "
             "| growth rate [1/s] | growth vs reference |", "|---|---|---|---|---|---|---|---|---|"]
    for key, v, r, is_default in entries:
        mark = " (default)" if is_default else ""
        gr = r["growth_rate"]
        rel = abs(gr / ref_growth - 1) if math.isfinite(gr) and math.isfinite(ref_growth) else float("nan")
        lines.append(f"| {key} | {_g(v)}{mark} | {_g(r['cpu'])} | {_g(r['wall_time'])} | {_g(r['err_tip_z'])} | "
                     f"{_g(r['err_tip_z_envelope'])} | {_g(r['err_T1_tip'])} | {_g(gr, '{:.4g}')} | {_pct(rel)} |"
                     + ("" if r["status"] == "completed" else f" {r['status']}"))
    return lines


def plot_lines(path, panels, groups, centre, title):
    """Work-precision figure: one panel per (measure, label), one line per varied key through the centre."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, len(panels), figsize=(5.2 * len(panels), 4.6), squeeze=False)
    for ax, (measure, label, target) in zip(axes[0], panels):
        for gi, (name, entries, style) in enumerate(groups):
            pts = [(_cost(r), r[measure], v) for _, v, r, _ in entries]
            pts = [p for p in pts if math.isfinite(p[0]) and math.isfinite(p[1]) and p[1] > 0]
            if not pts:
                continue
            ln, = ax.plot([p[0] for p in pts], [p[1] for p in pts], style, label=name, ms=4)
            for w, e, v in pts:
                ax.annotate(batch.format_value(v), (w, e), fontsize=6.5, xytext=(3, 2), textcoords="offset points",
                            color=ln.get_color())
        if math.isfinite(_cost(centre)) and math.isfinite(centre[measure]) and centre[measure] > 0:
            ax.plot([_cost(centre)], [centre[measure]], "k*", ms=13, zorder=5, label="scene defaults")
        if target:
            ax.axhline(target, color="0.4", ls=":", lw=1, label=f"{100 * target:g} % (issue 13)")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("CPU time of the run [s]" if math.isfinite(centre.get("cpu", float("nan")))
                      else "wall time of the run's loop [s]")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3, which="both")
    axes[0][0].legend(fontsize=6.5, loc="best")
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _spread(entries, measure, centre, skip=("boom.elements", "solver.step_tolerance")):
    """Largest |row - centre| of ``measure`` over the lines not in ``skip`` (NaN when none)."""
    d = [abs(r[measure] - centre[measure]) for k, _, r, is_c in entries
         if k not in skip and not is_c and math.isfinite(r[measure])]
    return max(d) if d else float("nan")


def fig7b_reading(scene, centre, entries, entries8):
    """Generated statements about the Fig. 7(b) tables (numbers from this run)."""
    tol = scene["solver.step_tolerance"]
    at7 = {v: r for k, v, r, _ in entries if k == "boom.elements"}
    at8 = {v: r for _, v, r, _ in entries8}
    both = [n for n in sorted(set(at7) | set(at8))]
    lines = ["**Mesh and step tolerance together** (the two mesh lines side by side):", "",
             f"| elements | amplitude at {tol:g} m | amplitude at {FIG7B_MESH_AT:g} m | mean z at {tol:g} m | "
             f"mean z at {FIG7B_MESH_AT:g} m | CPU at {tol:g} / {FIG7B_MESH_AT:g} m [s] |", "|---|---|---|---|---|---|"]
    cell = lambda d, n, m: _pct(d[n][m]) if n in d else "–"          # noqa: E731
    for n in both:
        mark = " (default)" if n == scene["boom.elements"] else ""
        lines.append(f"| {n}{mark} | {cell(at7, n, 'amplitude')} | {cell(at8, n, 'amplitude')} | "
                     f"{cell(at7, n, 'mean_z')} | {cell(at8, n, 'mean_z')} | "
                     f"{_g(_cost(at7[n])) if n in at7 else '–'} / {_g(_cost(at8[n])) if n in at8 else '–'} |")
    tl = [(v, r) for k, v, r, _ in entries if k == "solver.step_tolerance" and v > 0]
    h04 = [r["pointwise_start"] for k, v, r, _ in entries
           if math.isfinite(r["pointwise_start"]) and r["amplitude"] < 0.1
           and (k != "run.communication_step" or v == scene["run.communication_step"])]
    h04 += [r["pointwise_start"] for _, v, r, _ in entries8 if v >= scene["boom.elements"]]
    h01 = [r["pointwise_start"] for k, v, r, _ in entries if k == "run.communication_step" and v < 0.02]
    near = [r["pointwise_post"] for r in [e[2] for e in entries] + [e[2] for e in entries8]
            if r["mean_z"] < 0.035 and r["amplitude"] < 0.1]
    fine = [n for n in both if n >= scene["boom.elements"]]

    def monotone(d, m):
        vals = [d[n][m] for n in sorted(d)]
        return all(b < a for a, b in zip(vals, vals[1:]))
    mono8 = [m for m in ("amplitude", "mean_z") if monotone(at8, m)]
    mono7 = [m for m in ("amplitude", "mean_z") if monotone(at7, m)]
    say = lambda ms: " and ".join({"amplitude": "the amplitude", "mean_z": "the mean"}[m] for m in ms) or "neither"  # noqa: E731
    lines += ["",
              f"- *Mesh.* Falling monotonically with the element count: at {FIG7B_MESH_AT:g} m {say(mono8)}, at "
              f"{tol:g} m {say(mono7)} (at {scene['boom.elements']} elements the amplitude is "
              f"{_pct(centre['amplitude'])} at {tol:g} m against {cell(at8, scene['boom.elements'], 'amplitude')} at "
              f"{FIG7B_MESH_AT:g} m).",
              f"- *Step tolerance at {scene['boom.elements']} elements:* amplitude "
              + ", ".join(f"{v:g} m {_pct(r['amplitude'])}" for v, r in tl) + "; mean z "
              + ", ".join(f"{v:g} m {_pct(r['mean_z'])}" for v, r in tl) + ".",
              f"- *Everything else* (time-step cap, communication step, coupling, input hold, rho_inf) moves the "
              f"amplitude by at most {100 * _spread(entries, 'amplitude', centre):.2g} and the mean by at most "
              f"{100 * _spread(entries, 'mean_z', centre):.2g} percentage points from the defaults.",
              f"- *Pointwise.* Over 0-5 s every run recorded at H = {scene['run.communication_step']:g} s with an "
              f"amplitude error below 10 % is {_pct(min(h04))} to {_pct(max(h04))} off: the 0.04 s recording of the "
              "65 Hz ringing interpolated onto the reference's 0.01 s grid, the same whatever the mesh or tolerance; "
              f"recorded every 0.01 s the same run is {_pct(min(h01)) if h01 else '–'} off, so the start ringing "
              "itself is computed accurately and the start measure is ill-conditioned only through the recording.  "
              "After the deployment the phase the vibration accumulated shows: among the runs within 3.5 % in the "
              f"mean and 10 % in the amplitude, the pointwise 40-100 s error ranges from {_pct(min(near))} to "
              f"{_pct(max(near))} and does not follow the mesh convergence of the well-posed measures (n = "
              + "/".join(str(n) for n in fine) + f": {'/'.join(cell(at7, n, 'pointwise_post') for n in fine)} at "
              f"{tol:g} m, {'/'.join(cell(at8, n, 'pointwise_post') for n in fine)} at {FIG7B_MESH_AT:g} m): this is "
              "the ill-conditioned measure.", ""]
    return lines


def part_fig7b(out, jobs, log, loads, figs):
    scene = load_scene(REPO / "scenes" / "default.toml")
    ref_data = st.load_reference_data(f7.REFERENCE_CSV)
    ref_meta = json.loads(f7.REFERENCE_CSV.with_suffix(".json").read_text())
    log = loads.logger("fig7b", log)
    d1 = out / "default"
    rows = fig7b_rows(st.study(scene, FIG7B_LINES, d1, reference=centre_of(scene, FIG7B_LINES), jobs=jobs, log=log,
                               reference_results=ref_data), d1, loads)
    scene8 = load_scene(REPO / "scenes" / "default.toml", [f"solver.step_tolerance={FIG7B_MESH_AT!r}"])
    d2 = out / "default_mesh_tol1e-8"
    mesh_line = [("boom.elements", FIG7B_MESH_LINE)]
    rows8 = fig7b_rows(st.study(scene8, mesh_line, d2, reference=[("boom.elements", scene["boom.elements"])],
                                jobs=jobs, log=log, reference_results=ref_data), d2, loads)
    entries = _lines_with_centre(rows, FIG7B_LINES, scene)
    entries8 = [(k, v, r, False) for k, v, r, _ in _lines_with_centre(rows8, mesh_line, scene8)]
    centre = rows[0]
    plot_lines(figs / "accuracy_default.png",
               [("amplitude", "running amplitude of tip z, error / peak", TARGET),
                ("mean_z", "post-deployment mean of tip z, relative error", TARGET),
                ("pointwise_post", "pointwise tip z 40-100 s, error / peak", None)],
               [(key, [e for e in entries if e[0] == key], "o-") for key, _ in FIG7B_LINES]
               + [(f"boom.elements at {FIG7B_MESH_AT:g} m", entries8, "s--")],
               centre, "Fig. 7(b), 0-100 s, one setting at a time from the scene defaults, against the converged "
                       "reference (docs/reference/: 80 elements, 1e-8 m)")
    every = [r for r in rows + rows8 if r["status"] == "completed"]
    ok = [r for r in every if r["amplitude"] < TARGET and r["mean_z"] < TARGET]

    in_mesh_line = {id(r) for r in rows8}

    def name(r):
        if r is centre:
            return "the scene defaults"
        if r is rows8[0]:
            return f"boom.elements = {scene['boom.elements']} at {FIG7B_MESH_AT:g} m"
        return f"{r['key']} = {_g(r['value'])}" + (f" at {FIG7B_MESH_AT:g} m" if id(r) in in_mesh_line else "")

    H = [e for e in entries if e[0] == "run.communication_step"]
    start = {v: r["pointwise_start"] for _, v, r, _ in H}
    mesh_mean = ", ".join(f"{v}: {_pct(r['mean_z'])}" for _, v, r, _ in entries8)
    mesh_amp = ", ".join(f"{v}: {_pct(r['amplitude'])}" for _, v, r, _ in entries8)
    mesh7 = [e for e in entries if e[0] == "boom.elements"]
    lines = [
        "## Fig. 7(b): deployment, free hub, 3 rpm, beta = 80 deg (scenes/default.toml, 0-100 s)", "",
        f"**Reference:** the shipped converged run `docs/reference/fig7b_reference.csv` "
        f"({ref_meta['settings']['boom.elements']} elements, step tolerance {ref_meta['settings']['solver.step_tolerance']:g} m, "
        f"h <= {ref_meta['settings']['solver.time_step']:g} s, H = {ref_meta['communication_step']:g} s, "
        f"{ref_meta['coupling']} coupling; `{ref_meta['made_by']}`), every run interpolated onto its 0.01 s grid over "
        "the whole 100 s.  Not re-made here: it is the reference the scene defaults were chosen against "
        "(docs/reference/README.md, the README), so these are the same measures on the same data; remaking it "
        "costs 232 s at 80 elements on the compiled path (docs/performance.md, which also shows the compiled "
        "run reproduces the shipped numpy-made file to 1.5e-8 in the running amplitude), i.e. a sizeable share "
        "of this script's budget for an identical file.  How far the reference itself is from convergence "
        "(docs/reference/README.md): n = 40 vs 80 differ by 1.1 % in the amplitude and 0.70 % in the mean, "
        "1e-8 vs 1e-9 m by 1.9 % and 0.09 %: **differences below ~2 % (amplitude) and ~1 % (mean) are not "
        "resolved by this reference.**", "",
        "**Measures** (benchmarks/fig7b_reference.py `measures`): *amplitude* = max_t |E_run - E_ref| / max|z_ref| "
        "with the running peak E(t) = max_{s<=t} |tip z(s)|; *mean z* = |mean_run - mean_ref| / |mean_ref| of tip z "
        f"over the post-deployment window [{f7.DEPLOYMENT_STOP + f7.SETTLE:g} s, 100 s] (the thermal bending the "
        "boom settles about, -53.5 mm); *post std z*: the same for the standard deviation about that mean (the "
        "size of the remaining vibration); *pointwise*: max |z_run - z_ref| / max|z_ref| over 0-5 s, 40-100 s and "
        "the whole run; *tip y*: pointwise, over the reference's peak |y|; hub attitude and T1 at the tip: max "
        "absolute differences.  **Amplitude and mean z are the well-posed measures** (the issue-13 target: "
        f"within {100 * TARGET:g} %, in bold).  The pointwise ones are shown to say where they are ill-conditioned: "
        "over 0-5 s the 0.1 m stub rings at up to 410 rad/s (65 Hz) and accumulates hundreds of radians of "
        "phase, which a run at H = 0.04 s records only every 0.04 s (2.6 samples a period), so the pointwise "
        "start error there measures the phase and the recording, not the vibration's size "
        + (f"(the communication-step line: {', '.join(f'H = {v:g} s: {_pct(e)}' for v, e in start.items())})" if start else "")
        + "; after the deployment the first mode sweeps down to ~0.1 Hz and a small frequency error becomes "
        "a phase shift of the late swing, which the pointwise 40-100 s error counts at up to twice the "
        "amplitude.", "",
        f"**Scene defaults** ({scene['boom.elements']} elements, {scene['solver.step_tolerance']:g} m, "
        f"H = h_max = {scene['run.communication_step']:g} s, {scene['run.coupling']}, {scene['run.input_hold']} hold, "
        f"rho_inf = {scene['solver.spectral_radius']:g}): running amplitude **{_pct(centre['amplitude'])}**, "
        f"post-deployment mean of tip z **{_pct(centre['mean_z'])}**, post std {_pct(centre['post_std_z'])}, "
        f"pointwise {_pct(centre['pointwise_start'])} (0-5 s) / {_pct(centre['pointwise_post'])} (40-100 s), "
        f"T1 at the tip {_g(centre['T1_tip'])} K, hub attitude {_g(centre['attitude'])} deg; loop "
        f"{_g(centre['wall_time'])} s, CPU {_g(centre['cpu'])} s.  "
        + (f"Within {100 * TARGET:g} % in both well-posed measures (cheapest first, CPU time): "
           + "; ".join(f"{name(r)} ({_g(_cost(r))} s)" for r in sorted(ok, key=_cost))
           + "." if ok else f"No run of this study is within {100 * TARGET:g} % in both."), "",
        f"**Mesh.**  At the scene's {scene['solver.step_tolerance']:g} m (first line below) the mesh line measures the "
        "distance of n elements to the converged answer together with that tolerance's own error; at "
        f"{FIG7B_MESH_AT:g} m (the second table) mostly the mesh's: mean z {mesh_mean}; amplitude {mesh_amp}.", "",
    ]
    lines += fig7b_table(entries)
    lines += ["", f"The mesh line again at solver.step_tolerance = {FIG7B_MESH_AT:g} m (the other settings the scene's):", ""]
    lines += fig7b_table(entries8, extra_head=f" at {FIG7B_MESH_AT:g} m")
    lines += ["", "![work-precision Fig. 7(b)](figures/accuracy_default.png)", ""]
    lines += fig7b_reading(scene, centre, entries, entries8)
    twin = [r for k, v, r, _ in entries if k == "solver.step_tolerance" and v == FIG7B_MESH_AT]
    if twin and rows8[0]["status"] == "completed":
        lines += [f"Repeatability of the costs: the same run ({scene['boom.elements']} elements at {FIG7B_MESH_AT:g} m, the rest "
                  f"the scene's) is in both studies, with identical results, loops of {_g(twin[0]['wall_time'])} s "
                  f"and {_g(rows8[0]['wall_time'])} s, CPU {_g(twin[0]['cpu'])} s and {_g(rows8[0]['cpu'])} s.", ""]
    lines += READING_7B.splitlines() + [""]
    lines += ["",
              "The default run against the reference, as a history: `docs/figures/default_vs_reference.png` "
              "(docs/reference/README.md).", ""]
    fb = [r["dir"] for r in rows + rows8]
    return lines, rows + rows8, fb, entries


def part_fig4(out, jobs, log, loads, figs):
    scene = load_scene(REPO / "scenes" / "heated_cantilever.toml")
    log = loads.logger("fig4", log)
    ref_points = [batch.expand_grid(scene, [(k, [v if k != "boom.elements" else n]) for k, v in FIG4_REFERENCE])[0]
                  for n in (dict(FIG4_REFERENCE)["boom.elements"], FIG4_REFERENCE_CHECK)]
    ref_res = batch.run_points(ref_points, out / "heated_cantilever_reference", jobs=jobs, log=log)
    if ref_res[0].status != "completed":
        raise SystemExit(f"the Fig. 4 reference run failed: {ref_res[0].message}")
    ref = ref_res[0].load()
    check = st.compare(ref_res[1].load(), ref) if ref_res[1].status == "completed" else {}
    ref_growth = signals.summarize(ref)["growth_rate"]
    check_growth = signals.summarize(ref_res[1].load())["growth_rate"] if check else float("nan")
    d = out / "heated_cantilever"
    rows = st.study(scene, FIG4_LINES, d, reference=centre_of(scene, FIG4_LINES), jobs=jobs, log=log,
                    reference_results=ref)
    for r in rows:
        r["cpu"] = loads.cpu("fig4", Path(r["run"]).name)
    entries = _lines_with_centre(rows, FIG4_LINES, scene)
    centre = rows[0]
    plot_lines(figs / "accuracy_heated_cantilever.png",
               [("err_tip_z", "pointwise tip z, max error / peak", None),
                ("err_T1_tip", "T1 at the tip, max error [K]", None)],
               [(key, [e for e in entries if e[0] == key], "o-") for key, _ in FIG4_LINES],
               centre, f"Fig. 4 heated cantilever, 0-300 s, one setting at a time from the scene defaults, against "
                       f"{dict(FIG4_REFERENCE)['boom.elements']} elements at 1e-8 m, h <= 2.5 ms, H = 0.01 s, iterative")
    rs = ", ".join(f"`{k}={batch.format_value(v)}`" for k, v in FIG4_REFERENCE)
    lines = [
        "## Fig. 4: heated cantilever, clamped, beta = 80 deg (scenes/heated_cantilever.toml, 0-300 s)", "",
        f"**Reference:** a run this script makes, {rs} (loop {_g(_loop_wall(ref))} s, CPU {_g(loads.cpu('fig4', ref_points[0].name))} s).  The same settings at "
        f"{FIG4_REFERENCE_CHECK} elements differ from it by {_g(check.get('err_tip_z', float('nan')))} of the tip-z "
        f"peak pointwise, {_g(check.get('err_tip_z_envelope', float('nan')))} in the running amplitude and "
        f"{_g(check.get('err_T1_tip', float('nan')))} K in T1 at the tip (growth rate {_g(check_growth, '{:.4g}')} "
        f"against {_g(ref_growth, '{:.4g}')} /s), which bounds what this reference resolves in the mesh "
        f"(the scene runs {scene['boom.elements']}).  No fast transient here: the boom starts straight and the "
        "thermal shock drives a ~10.5 s bending oscillation, so the pointwise tip error is well-posed; the "
        "growth rate (`orchestrator.signals.growth_rate`) is the flutter measure.", "",
        f"**Scene defaults** ({scene['boom.elements']} elements, {scene['solver.step_tolerance']:g} m (the schema's), "
        f"H = h_max = {scene['run.communication_step']:g} s, {scene['run.coupling']}, {scene['run.input_hold']} "
        f"hold): tip z {_g(centre['err_tip_z'])} of the peak pointwise, {_g(centre['err_tip_z_envelope'])} in the "
        f"running amplitude, T1 at the tip {_g(centre['err_T1_tip'])} K; loop {_g(centre['wall_time'])} s, CPU "
        f"{_g(centre['cpu'])} s.", "",
    ]
    lines += fig4_table(entries, ref_growth)
    mesh = [(v, r) for k, v, r, _ in entries if k == "boom.elements"]
    lines += ["", f"- *Mesh:* tip z pointwise " + ", ".join(f"n = {v}: {_g(r['err_tip_z'])}" for v, r in mesh)
              + "; growth rate " + ", ".join(f"{v}: {_pct(abs(r['growth_rate'] / ref_growth - 1))}" for v, r in mesh)
              + " from the reference's.",
              f"- *Everything else* (step tolerance, time-step cap, communication step, coupling, input hold, rho_inf) "
              f"moves the pointwise tip error by at most {_g(_spread(entries, 'err_tip_z', centre, ('boom.elements',)))} "
              f"and T1 at the tip by at most {_g(_spread(entries, 'err_T1_tip', centre, ('boom.elements',)))} K from "
              "the defaults: on this case the mesh is the only setting that matters at the scene's steps.",
              "", "![work-precision Fig. 4](figures/accuracy_heated_cantilever.png)", ""]
    fb = [d / r["run"] for r in rows] + [p.run_dir for p in ref_res]
    return lines, rows, fb, entries


def part_growth(out, jobs, log, loads):
    scene = load_scene(REPO / "scenes" / "heated_cantilever.toml", GROWTH_WINDOW)
    log = loads.logger("growth", log)
    points = []
    for key, value in GROWTH_POINTS:
        points += batch.expand_grid(scene, [(key, [value])])
    res = batch.run_points(points, out / "growth", jobs=jobs, log=log)
    lines = ["## Flutter growth rate of the heated cantilever (150 s, the scene's steps: H = h_max = 0.04 s, "
             "midpoint hold)", "",
             "Growth rate sigma of the tip-z oscillation about its running mean (`orchestrator.signals.growth_rate`: "
             "twice a one-period boxcar mean removed, half-cycle envelope peaks, least-squares slope of their log).  "
             f"Each row changes one setting from the scene ({scene['run.coupling']}, rho_inf = "
             f"{scene['solver.spectral_radius']:g}, {scene['solver.step_tolerance']:g} m, {scene['boom.elements']} "
             "elements); wall = the whole process (run.json `wall_time.total`).", "",
             "| setting | value | growth rate [1/s] | period [s] | peaks | peak tip z [m] | CPU [s] | wall [s] |",
             "|---|---|---|---|---|---|---|---|"]
    rates = []
    for (key, value), pr in zip(GROWTH_POINTS, res):
        s = signals.summarize(Results.load(pr.run_dir))
        rates.append(s["growth_rate"])
        lines.append(f"| {key} | {value} | {_g(s['growth_rate'], '{:.4g}')} | {_g(s['growth_period'], '{:.4g}')} | "
                     f"{s['growth_peaks']} | {_g(s['peak_tip_z'], '{:.4g}')} | {_g(loads.cpu('growth', pr.point.name))} | "
                     f"{_g(s['wall_time'])} |")
    same_mesh = [r for (k, _), r in zip(GROWTH_POINTS, rates) if k != "boom.elements" and math.isfinite(r)]
    other_mesh = [(v, r) for (k, v), r in zip(GROWTH_POINTS, rates) if k == "boom.elements"]
    if same_mesh:
        lines += ["", f"At the scene's {scene['boom.elements']} elements sigma spans {_g(min(same_mesh), '{:.4g}')} to "
                      f"{_g(max(same_mesh), '{:.4g}')} /s ({_pct((max(same_mesh) - min(same_mesh)) / abs(np.mean(same_mesh)))} "
                      "of the mean) over coupling, damping and step control; "
                  + "; ".join(f"{v} elements: {_g(r, '{:.4g}')} /s" for v, r in other_mesh) + "."]
    lines.append("")
    return lines, [pr.run_dir for pr in res]


def steps_section(e7, e4):
    """What the heated scene files' steps (H = h_max = 0.04 s, midpoint hold, Gauss-Seidel) cost in accuracy."""
    def pick(entries, key, value):
        return next((r for k, v, r, _ in entries if k == key and v == value), None)
    lines = ["## Recommended defaults: the steps and coupling of the heated scene files", "",
             "Every heated scene file sets H = h_max = 0.04 s with the midpoint hold and Gauss-Seidel coupling "
             "(tests/test_scene.py checks it).  Against the converged references above, the finer choices "
             "change (percentage points of each measure):", "",
             "| case | setting | Fig. 7(b): amplitude / mean z [pp]; Fig. 4: tip z [pp] / T1 tip [K] "
             "| CPU: finer / scene [s] |", "|---|---|---|---|"]
    worst = {}
    for key, finer in (("run.communication_step", 0.01), ("solver.time_step", 0.01), ("run.input_hold", "constant"),
                       ("run.coupling", "iterative"), ("run.coupling", "jacobi")):
        for case, entries, (m1, m2), s2 in (("Fig. 7(b)", e7, ("amplitude", "mean_z"), 100),
                                            ("Fig. 4", e4, ("err_tip_z", "err_T1_tip"), 1)):
            r, c = pick(entries, key, finer), next((e[2] for e in entries if e[3]), None)
            if r is None or c is None:
                continue
            d1, d2 = 100 * (r[m1] - c[m1]), s2 * (r[m2] - c[m2])
            worst[case] = max(worst.get(case, 0.0), abs(d1))
            lines.append(f"| {case} | {key} = {finer} | {d1:+.2g} / {d2:+.2g}" + (" K" if s2 == 1 else "")
                         + f" | {_g(_cost(r))} / {_g(_cost(c))} |")
    mesh = []
    for case, entries, m1 in (("Fig. 7(b)", e7, "amplitude"), ("Fig. 4", e4, "err_tip_z")):
        c = next((e[2] for e in entries if e[3]), None)
        r = pick(entries, "boom.elements", 20)
        if c is not None and r is not None and case in worst:
            mesh.append(f"{case}: at most {worst[case]:.2g} pp here, {100 * abs(r[m1] - c[m1]):.2g} pp from the "
                        "scene's mesh to 20 elements")
    lines += ["", "(`constant` and `jacobi` are the cheaper choices, listed for what they cost.)  Largest change in "
              "the first measure: " + "; ".join(mesh) + ".", ""]
    return lines


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--jobs", type=int, default=1,
                    help="concurrent runs (default 1: only then is each run's CPU time recorded)")
    ap.add_argument("--out", default=str(REPO / "results" / "accuracy"))
    ap.add_argument("--doc", default=str(REPO / "docs" / "accuracy.md"))
    args = ap.parse_args(argv)
    out = Path(args.out)
    figs = REPO / "docs" / "figures"
    figs.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    log = lambda line: print(f"[{time.perf_counter() - t0:7.1f} s] {line}", flush=True)   # noqa: E731
    loads = LoadLog(out / "loads.json", args.jobs)
    p7, rows7, fb7, e7 = part_fig7b(out, args.jobs, log, loads, figs)
    p4, rows4, fb4, e4 = part_fig4(out, args.jobs, log, loads, figs)
    pg, fbg = part_growth(out, args.jobs, log, loads)
    # repeatability: the default scene once more
    scene = load_scene(REPO / "scenes" / "default.toml")
    alone = batch.run_points(batch.expand_grid(scene, [("boom.elements", [scene["boom.elements"]])]),
                             out / "default_alone", jobs=1, log=loads.logger("alone", log))[0]
    alone_wall = _loop_wall(alone.load()) if alone.status == "completed" else float("nan")
    dirs = fb7 + fb4 + fbg + [alone.run_dir]
    fallback = _fallback_runs(dirs)
    first, last, run_total = _time_span(dirs)
    numba_env = os.environ.get("BOOMSIM_NUMBA", "")
    doc = ["# Accuracy against wall time", "",
           "Generated by `python benchmarks/accuracy_study.py` (do not edit by hand: rerun it; every number below "
           "is computed by the script from the runs it lists).  Method: `boomsim study` (orchestrator/study.py) "
           "varies one setting at a time about the **scene defaults** (the centre, read from the scene file), and "
           "every run, the centre included, is measured against a **converged reference** far finer than any row "
           "(`study(..., reference_results=...)`), so each line is a distance to the converged answer, not to a "
           "neighbour.  Both cases run their whole window (Fig. 7(b) 100 s, Fig. 4 300 s).", "",
           "**Cost columns.**  *CPU* = the CPU time (user + system) of the run's whole process, interpreter start "
           "and FMU instantiation (~1 s) included, recorded only when the runs go one at a time (`--jobs 1`: the "
           "growth of getrusage(RUSAGE_CHILDREN) over the run); *loop* = the wall time of its co-simulation loop "
           "(run.json `wall_time.loop`).  The figures and the orderings use CPU time when it is recorded: on a "
           "shared machine the wall time moves with the other work, the CPU time much less.  All on the compiled "
           "path (numba: the structural and thermal advances; "
           + ("no run's structural FMU logged the fallback warning" if not fallback else
              f"**{len(fallback)} runs logged a structural message (numpy fallback?): {', '.join(fallback[:5])}**")
           + (f"; BOOMSIM_NUMBA={numba_env}" if numba_env else "") + ").  "
           f"The {len(dirs)} runs ran {first:%Y-%m-%d %H:%M}-{last:%H:%M} UTC (whole-process walls summing to "
           f"{run_total / 60:.0f} min) with `--jobs {args.jobs}` on a machine of {os.cpu_count()} cores **shared with "
           f"other work** (other sessions' builds, tests and benchmarks ran throughout); {loads.text()}.  "
           "Compare costs within one table as rough ratios only.  Repeatability: the default scene run once more "
           f"at the end: CPU {_g(loads.cpu('alone', alone.point.name))} s, loop {_g(alone_wall)} s, against "
           f"{_g(rows7[0]['cpu'])} s and {_g(rows7[0]['wall_time'])} s for the same run inside the Fig. 7(b) study.", ""]
    doc += p7 + p4 + pg + steps_section(e7, e4)
    Path(args.doc).write_text("\n".join(doc) + "\n", encoding="utf-8")
    log(f"wrote {args.doc}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
