"""``boomsim sweep``: run a scene over a grid of settings, each point in its own process.

A sweep is the cartesian product of ``--vary KEY=V1,V2,...`` lists applied to one scene (the grid, the runner
and the resume rule are `orchestrator.batch`; the summaries are `orchestrator.signals.summarize`).  Layout::

    DIR/runs/<key=value,key=value>/results.csv, run.json    one folder per grid point
    DIR/sweep.csv                                           one row of scalar summaries per point
    DIR/sweep.png                                           summary plot (matplotlib, imported lazily)
"""
from __future__ import annotations

import os
from pathlib import Path
from typing import Any, Callable, Sequence

from .batch import PointResult, expand_grid, format_value, run_points, write_csv
from .errors import InputError
from .scene import Scene
from .signals import summarize

SUMMARY_FIELDS = ("peak_tip_z", "peak_tip_y", "final_spin_rate_rpm", "final_hub_attitude_deg",
                  "growth_rate", "growth_period", "growth_peaks", "wall_time", "status", "run")


def _load_summary(pr: PointResult) -> dict[str, Any]:
    from .results import Results
    nan = float("nan")
    row = {f: nan for f in SUMMARY_FIELDS}
    row["growth_peaks"] = 0
    try:
        res = Results.load(pr.run_dir)
        row.update(summarize(res))
    except (OSError, ValueError):
        pass
    row["status"] = pr.status
    row["run"] = str(Path("runs") / pr.point.name)
    return row


def write_sweep_csv(path: Path, keys: Sequence[str], results: Sequence[PointResult]) -> list[dict]:
    """``sweep.csv``: the varied values, then `SUMMARY_FIELDS`, one row per point; returns the rows."""
    rows = []
    for pr in results:
        row = dict(pr.point.settings)
        row.update(_load_summary(pr))
        rows.append(row)
    write_csv(path, [*keys, *SUMMARY_FIELDS], ([r[k] for k in [*keys, *SUMMARY_FIELDS]] for r in rows))
    return rows


def plot_sweep(path: Path, keys: Sequence[str], rows: Sequence[dict]) -> Path | None:
    """``sweep.png``: peak |tip z| and growth rate against the first varied key, one line per value
    combination of the others.  Returns the path (None when there is nothing to plot)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    if not rows or not keys:
        return None
    first, rest = keys[0], list(keys[1:])
    xs = list(dict.fromkeys(r[first] for r in rows))
    numeric = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in xs)
    pos = {v: (v if numeric else i) for i, v in enumerate(xs)}
    groups: dict[tuple, list[dict]] = {}
    for r in rows:
        groups.setdefault(tuple(r[k] for k in rest), []).append(r)
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    for combo, rs in groups.items():
        rs = sorted(rs, key=lambda r: pos[r[first]])
        label = ", ".join(f"{k}={format_value(v)}" for k, v in zip(rest, combo)) or None
        px = [pos[r[first]] for r in rs]
        line, = axes[0].plot(px, [r["peak_tip_z"] for r in rs], "o-", label=label)
        axes[1].plot(px, [r["growth_rate"] for r in rs], "o-", color=line.get_color(), label=label)
    axes[0].set_ylabel("peak |tip deflection z| [m]")
    axes[1].set_ylabel("flutter growth rate of tip z [1/s]")
    axes[1].axhline(0.0, color="0.6", lw=0.8)
    for ax in axes:
        ax.set_xlabel(first)
        if not numeric:
            ax.set_xticks(range(len(xs)), [format_value(v) for v in xs])
        ax.grid(alpha=0.3)
    if rest:
        axes[1].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def sweep(scene: Scene, varies: Sequence[tuple[str, Sequence[Any]]], out_dir: str | os.PathLike, *,
          jobs: int | None = None, scheduler: str | None = None, plot: bool = True,
          log: Callable[[str], None] | None = None) -> list[dict]:
    """Run the grid of ``varies`` over ``scene``; write runs/, sweep.csv and sweep.png.

    Parameters
    ----------
    scene : Scene
        Base scene (must come from a file: every point is re-loaded from it in its own process).
    varies : sequence of (key, values)
        The grid axes (`orchestrator.batch.parse_vary`).
    out_dir : path
        The sweep folder.
    jobs, scheduler, log
        As in `orchestrator.batch.run_points`.
    plot : bool
        Write ``sweep.png`` (needs matplotlib).

    Returns
    -------
    list of dict
        The sweep.csv rows (varied values and `SUMMARY_FIELDS`).

    Raises
    ------
    InputError
        A bad ``--vary`` key or value (before anything runs).
    """
    if scene.source is None:
        raise InputError("sweep: the base scene must be a scene file")
    points = expand_grid(scene, varies)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    results = run_points(points, out, jobs=jobs, scheduler=scheduler, log=log)
    keys = [k for k, _ in varies]
    rows = write_sweep_csv(out / "sweep.csv", keys, results)
    if plot:
        plot_sweep(out / "sweep.png", keys, rows)
    return rows

