"""``boomsim study``: accuracy against wall time, every run compared with a reference run.

The study varies one setting at a time about a reference point (one-at-a-time design): the reference takes,
per ``--vary`` key, the value of finest resolution (`FINEST`: smallest time/communication step and
tolerances, most elements, ``iterative`` coupling, spectral radius 1 = no numerical damping) or the value
given by ``--reference KEY=V``; every other run changes exactly one key from the reference.  So each varied
key gives one line of the work-precision plot.  The runs use the batch runner (`orchestrator.batch`):
one process per run, finished runs skipped on a re-run, same ``runs/<key=value,...>`` layout.

Error measures of a run against the reference (`compare`), the run's columns linearly interpolated onto
the reference time grid (over the common time span):

- ``err_tip_z`` / ``err_tip_y`` [1]: max |tip_deflection(t) - reference(t)| / max |reference tip deflection|
  (NaN when the reference peak is below `TIP_PEAK_FLOOR`: a deflection that stays zero has no relative
  error; the absolute ``abs_tip_*`` [m] are written too);
- ``err_tip_z_envelope`` [1]: the same for the *amplitude* of tip z, the running peak
  E(t) = max_{s <= t} |tip z(s)| (run interpolated onto the reference grid): max |E_run - E_ref| / reference
  peak; never larger than ``err_tip_z``.  A phase shift moves E by at most the growth of the amplitude
  over the shift; a falling amplitude is not seen.  It separates amplitude
  from phase: while the boom deploys from 0.1 m its first mode sweeps from ~65 Hz to ~0.1 Hz, so a phase
  error of the early fast ringing (hundreds of radians accumulated) makes ``err_tip_z`` large even when the
  vibration amplitude -- what a plot of the run shows -- is right;
- ``err_hub_attitude`` [deg]: max |hub_attitude_angle - reference|;
- ``err_T1_tip`` [K]: max |T1 at the tip node - reference| (node n+1 of each run's own mesh: element
  counts differ, so only tip quantities are compared).

``wall_time`` [s] is run.json ``wall_time.loop``: the co-simulation loop, without interpreter start, FMU
build/unpack and instantiation (which do not depend on the accuracy settings); ``total`` if absent.

With ``reference_results`` (`study`) every run, the plan's reference point included, is measured against
given data instead, e.g. a converged reference shipped as a CSV (`load_reference_data`).

Interpolating a run recorded at a coarser communication step adds its linear-interpolation error
(about H^2/8 |x''|) to the measure: it is part of what that run delivers.
"""
from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from .batch import Point, expand_grid, format_value, point_name, run_points, write_csv
from .errors import InputError
from .scene import Scene
from .signals import summarize

# Per key: how to pick the finest value among those given ("min", "max", or a preference order).
FINEST: dict[str, Any] = {
    "solver.time_step": "min",
    "run.communication_step": "min",
    "run.output_step": "min",
    "boom.elements": "max",
    "run.coupling": ("iterative", "gauss-seidel", "jacobi"),
    "run.input_hold": ("midpoint", "constant"),     # midpoint: second order in the communication step
    "solver.spectral_radius": "max",           # rho_inf = 1: no numerical dissipation
    "run.coupling_tolerance": "min",
    "run.coupling_max_iterations": "max",
    "solver.newton_tolerance": "min",
    "solver.force_tolerance": "min",
    "solver.step_tolerance": "min>0",          # 0 means fixed steps, the coarsest choice
    "solver.max_newton_iterations": "max",
    "solver.thermal_max_step": "min",
    "solver.thermal_tolerance": "min",
    "solver.thermal_theta": "min",             # theta = 1: trapezoidal, second order
}
TIP_PEAK_FLOOR = 1e-9      # m: a reference tip peak below this is "no deflection" (relative error NaN)
STUDY_FIELDS = ("key", "value", "reference", "wall_time", "err_tip_z", "err_tip_y", "abs_tip_z", "abs_tip_y",
                "err_hub_attitude", "err_T1_tip", "growth_rate", "status", "run", "err_tip_z_envelope")
ERROR_FIELDS = ("err_tip_z", "err_tip_y", "abs_tip_z", "abs_tip_y", "err_hub_attitude", "err_T1_tip",
                "err_tip_z_envelope")


def finest_value(key: str, values: Sequence[Any]) -> Any:
    """The value of finest resolution among ``values`` by the rule `FINEST` has for ``key``.

    Raises
    ------
    InputError
        No rule for ``key`` (give ``--reference KEY=V``), or none of the values is in a preference order.
    """
    rule = FINEST.get(key)
    if rule is None:
        raise InputError(f"--vary {key}: no finest value is known for this key; give --reference {key}=V")
    if rule == "min":
        return min(values)
    if rule == "min>0":
        positive = [v for v in values if v > 0]
        return min(positive) if positive else max(values)
    if rule == "max":
        return max(values)
    ranked = [v for v in rule if v in values]
    if not ranked:
        raise InputError(f"--vary {key}: none of {list(values)} is one of {list(rule)}")
    return ranked[0]


def plan_study(scene: Scene, varies: Sequence[tuple[str, Sequence[Any]]],
               reference: Sequence[tuple[str, Any]] = ()) -> tuple[Point, list[tuple[str, Any, Point]]]:
    """The reference point and the one-at-a-time points ``(key, value, point)``.

    Every point's settings list every varied key (so folder names are comparable); the reference appears
    once (its own folder), not once per key.

    Raises
    ------
    InputError
        A bad key or value (naming it), a ``--reference`` key that is not varied, or an invalid point.
    """
    keys = [k for k, _ in varies]
    for k in keys:
        if keys.count(k) > 1:
            raise InputError(f"--vary {k}: the key is given more than once")
    ref_given = dict(reference)
    for k in ref_given:
        if k not in keys:
            raise InputError(f"--reference {k}: not a --vary key (vary it, or set it in the scene)")
    varies = [(k, list(vs) + ([ref_given[k]] if k in ref_given and ref_given[k] not in vs else []))
              for k, vs in varies]
    # validate each value alone (names the culprit) and take the schema's type (1 -> 1.0 for a float key)
    varies = [(k, [p.settings[0][1] for p in expand_grid(scene, [(k, vs)])]) for k, vs in varies]
    ref_given = {k: scene.with_overrides([(k, v)])[k] for k, v in ref_given.items()}
    ref = {k: (ref_given[k] if k in ref_given else finest_value(k, vs)) for k, vs in varies}

    def point(settings):
        try:
            s = scene.with_overrides(settings)
        except InputError as exc:
            raise InputError(f"--vary point {point_name(settings)}: {exc}") from None
        return Point(tuple(settings), point_name(settings), s)

    ref_point = point([(k, ref[k]) for k in keys])
    others = []
    for k, vs in varies:
        for v in vs:
            if v == ref[k]:
                continue
            others.append((k, v, point([(kk, v if kk == k else ref[kk]) for kk in keys])))
    return ref_point, others


def _on_reference_grid(t_ref, x_ref, t, x):
    """(reference, run) over the common time span on the reference grid, the run linearly interpolated onto
    it; None when either is missing or the spans do not overlap."""
    if x_ref is None or x is None or len(t) == 0 or len(t_ref) == 0:
        return None
    span = (t_ref >= t[0] - 1e-12) & (t_ref <= t[-1] + 1e-12)
    if not span.any():
        return None
    return x_ref[span], np.interp(t_ref[span], t, x)


def _max_abs_diff(pair) -> float:
    """max |run - reference| of an _on_reference_grid pair (NaN for None)."""
    if pair is None:
        return float("nan")
    return float(np.max(np.abs(pair[1] - pair[0])))


def _running_peak_diff(pair) -> float:
    """max_t |E_run(t) - E_ref(t)| with the running peak E(t) = max_{s <= t} |x(s)|, on the reference grid as
    for the pointwise measure, so that a coarser recording does not count as an amplitude error and the
    measure never exceeds the pointwise one (NaN for None)."""
    if pair is None:
        return float("nan")
    e_ref, e_run = (np.maximum.accumulate(np.abs(x)) for x in pair)
    return float(np.max(np.abs(e_run - e_ref)))


def _tip_T1_name(res) -> str | None:
    """``T1[n+1]``: the largest node index among the T1 columns (``T1_tip`` in reference data that keep the
    tip node only, docs/reference/fig7b_reference.csv)."""
    if "T1_tip" in res.columns:
        return "T1_tip"
    nodes = []
    for c in res.columns:
        if c.startswith("T1[") and c.endswith("]"):
            try:
                nodes.append(int(c[3:-1]))
            except ValueError:
                pass
    return f"T1[{max(nodes)}]" if nodes else None


#: The columns `compare` measures (a reference must hold at least one; a T1 column besides).
COMPARED_COLUMNS = ("tip_deflection_z", "tip_deflection_y", "hub_attitude_angle")


def load_reference_data(path: str | os.PathLike):
    """A reference history shipped as a CSV (first column ``time``, e.g. docs/reference/fig7b_reference.csv)
    as a `Results` for `compare` / ``study(reference_results=...)``."""
    from .results import Results, read_csv
    return Results(*read_csv(Path(path)))


def compare(run, ref) -> dict[str, float]:
    """Error measures of ``run`` against ``ref`` (two `Results`-like column mappings).

    Returns
    -------
    dict
        ``err_tip_z``, ``err_tip_y``, ``err_tip_z_envelope`` [1], ``abs_tip_z``, ``abs_tip_y`` [m],
        ``err_hub_attitude`` [deg], ``err_T1_tip`` [K]; see the module docstring.  A quantity missing from either run is NaN.
    """
    def col(res, name):
        try:
            return np.asarray(res[name], dtype=float)
        except KeyError:
            return None

    t_ref, t = col(ref, "time"), col(run, "time")
    out: dict[str, float] = {}
    for axis in ("z", "y"):
        name = f"tip_deflection_{axis}"
        xr = col(ref, name)
        pair = _on_reference_grid(t_ref, xr, t, col(run, name))
        diff = _max_abs_diff(pair)
        peak = float(np.max(np.abs(xr))) if xr is not None and len(xr) else float("nan")
        out[f"abs_tip_{axis}"] = diff
        out[f"err_tip_{axis}"] = diff / peak if peak > TIP_PEAK_FLOOR else float("nan")
        if axis == "z":
            env = _running_peak_diff(pair)
            out["err_tip_z_envelope"] = env / peak if peak > TIP_PEAK_FLOOR else float("nan")
    out["err_hub_attitude"] = _max_abs_diff(_on_reference_grid(t_ref, col(ref, "hub_attitude_angle"), t,
                                                               col(run, "hub_attitude_angle")))
    n_ref, n_run = _tip_T1_name(ref), _tip_T1_name(run)
    out["err_T1_tip"] = (_max_abs_diff(_on_reference_grid(t_ref, col(ref, n_ref), t, col(run, n_run)))
                         if n_ref and n_run else float("nan"))
    return out


def _fmt(v) -> str:
    if isinstance(v, float):
        if math.isnan(v):
            return "–"
        return f"{v:.3g}"
    return str(v)


def write_markdown(path: Path, rows: Sequence[dict], title: str) -> None:
    """``study.md``: one table, rows grouped by varied key, the reference first."""
    head = ["setting", "value", "wall [s]", "err tip z [-]", "err tip z amplitude [-]", "err tip y [-]",
            "err hub att. [deg]", "err T1 tip [K]", "growth [1/s]", "status"]
    lines = [f"# {title}", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        lines.append("| " + " | ".join([
            f"**{r['key']}**" if r["reference"] else r["key"], _fmt(r["value"]), _fmt(r["wall_time"]),
            _fmt(r["err_tip_z"]), _fmt(r["err_tip_z_envelope"]), _fmt(r["err_tip_y"]),
            _fmt(r["err_hub_attitude"]), _fmt(r["err_T1_tip"]),
            _fmt(r["growth_rate"]), r["status"]]) + " |")
    lines.append("")
    path.write_text("\n".join(lines), encoding="utf-8")


def plot_work_precision(path: Path, rows: Sequence[dict], title: str = "") -> Path | None:
    """``study.png``: error (max of the relative tip errors) against wall time, one line per varied key."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    ref = next((r for r in rows if r["reference"]), None)
    fig, ax = plt.subplots(figsize=(7.5, 5))
    plotted = False
    for key in dict.fromkeys(r["key"] for r in rows if not r["reference"]):
        rs = [r for r in rows if r["key"] == key and not r["reference"]]
        pts = sorted(((r["wall_time"], _tip_error(r), r["value"]) for r in rs), key=lambda p: p[0])
        pts = [p for p in pts if math.isfinite(p[0]) and math.isfinite(p[1]) and p[1] > 0]
        if not pts:
            continue
        line, = ax.plot([p[0] for p in pts], [p[1] for p in pts], "o-", label=key)
        for w, e, v in pts:
            ax.annotate(format_value(v), (w, e), fontsize=7, xytext=(3, 3), textcoords="offset points",
                        color=line.get_color())
        plotted = True
    if ref is not None and math.isfinite(ref["wall_time"]):
        ax.axvline(ref["wall_time"], color="0.5", ls="--", lw=0.8, label="reference wall time")
    if plotted:
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.legend(fontsize=8)
    ax.set_xlabel("wall time of the run [s]")
    ax.set_ylabel("max tip-deflection error / reference peak [-]")
    import textwrap
    ax.set_title("\n".join(textwrap.wrap(title, 90)), fontsize=8)
    ax.grid(alpha=0.3, which="both")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _tip_error(r) -> float:
    vals = [v for v in (r["err_tip_z"], r["err_tip_y"]) if isinstance(v, float) and math.isfinite(v)]
    return max(vals) if vals else float("nan")


def study(scene: Scene, varies: Sequence[tuple[str, Sequence[Any]]], out_dir: str | os.PathLike, *,
          reference: Sequence[tuple[str, Any]] = (), jobs: int | None = None, scheduler: str | None = None,
          plot: bool = True, log: Callable[[str], None] | None = None,
          reference_results=None) -> list[dict]:
    """Run the reference and the one-at-a-time points; write study.csv, study.md and study.png.

    Parameters
    ----------
    scene : Scene
        Base scene (from a file).
    varies : sequence of (key, values)
        The settings studied (`orchestrator.batch.parse_vary`).
    out_dir : path
        Study folder (``runs/`` as for a sweep).
    reference : sequence of (key, value)
        Reference values overriding `FINEST` (each key must be varied).
    jobs, scheduler, log
        As in `orchestrator.batch.run_points`.
    plot : bool
        Write ``study.png``.
    reference_results : Results-like, optional
        Measure every run against these columns (a converged reference made elsewhere, e.g.
        `load_reference_data` of a shipped file) instead of the reference run; the plan's reference point is
        then the centre of the one-at-a-time design, its row keyed ``centre`` and measured like the others.

    Returns
    -------
    list of dict
        The study.csv rows (`STUDY_FIELDS`), reference first.
    """
    if scene.source is None:
        raise InputError("study: the base scene must be a scene file")
    ref_point, others = plan_study(scene, varies, reference)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    results = run_points([ref_point] + [p for _, _, p in others], out, jobs=jobs, scheduler=scheduler,
                                log=log)
    by_name = {r.point.name: r for r in results}
    ref_pr = by_name[ref_point.name]
    ref_res = ref_pr.load() if ref_pr.status == "completed" else None
    if reference_results is not None:
        ref_res = reference_results
    nan = float("nan")
    rows = []
    centre = "reference" if reference_results is None else "centre"
    entries = [(centre, ", ".join(f"{k}={format_value(v)}" for k, v in ref_point.settings), ref_point,
                True)] + [(k, v, p, False) for k, v, p in others]
    for key, value, p, is_ref in entries:
        pr = by_name[p.name]
        res = pr.load()
        row = {"key": key, "value": value, "reference": is_ref, "status": pr.status,
               "run": str(Path("runs") / p.name)}
        summ = summarize(res) if res is not None else {}
        loop = ((res.info or {}).get("wall_time", {}) or {}).get("loop") if res is not None else None
        row["wall_time"] = float(loop) if loop else summ.get("wall_time", nan)
        row["growth_rate"] = summ.get("growth_rate", nan)
        errs = compare(res, ref_res) if (res is not None and ref_res is not None and pr.status == "completed") else {}
        for f in ERROR_FIELDS:
            row[f] = errs.get(f, nan)
        rows.append(row)
    write_csv(out / "study.csv", STUDY_FIELDS, ([r[f] for f in STUDY_FIELDS] for r in rows))
    title = f"{scene.name}: accuracy against wall time ({entries[0][0]} {entries[0][1]})"
    write_markdown(out / "study.md", rows, title)
    if plot:
        plot_work_precision(out / "study.png", rows, title)
    return rows
