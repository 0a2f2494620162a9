"""``boomsim sweep``: run a scene over a grid of settings, each point in its own process.

A sweep is the cartesian product of ``--vary KEY=V1,V2,...`` lists applied to one scene.  Layout::

    DIR/runs/<key=value,key=value>/results.csv, run.json    one folder per grid point
    DIR/sweep.csv                                           one row of scalar summaries per point
    DIR/sweep.png                                           summary plot (matplotlib, imported lazily)

Every grid point runs in a fresh interpreter (``python -m orchestrator run``): pythonfmu FMUs live inside the
host interpreter and carry process-exit bugs (see `orchestrator.master`), so two runs never share a process.
Points run on local cores (a thread per job, each waiting on its subprocess) or, with ``scheduler``, as tasks
on a Dask distributed cluster whose workers see the same file system (each task again starts a subprocess).

A point is skipped when its folder holds a run.json with status ``completed`` whose resolved scene values
equal the point's: re-running an interrupted sweep only runs what is missing or changed.

Summaries per run (`summarize`): peak |tip_deflection_z| and |tip_deflection_y| [m], the final spin rate
[rpm] when the structural FMU outputs one (the project FMU does not: then the final hub attitude angle
[deg]), the flutter growth rate [1/s] (`growth_rate`), wall time [s] and status.
"""
from __future__ import annotations

import csv
import itertools
import json
import math
import os
import re
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterable, NamedTuple, Sequence

import numpy as np

from .errors import InputError
from .scene import Scene, default_scene, load_scene, parse_override

REPO_ROOT = Path(__file__).resolve().parents[1]
# Growth-rate estimator (see `growth_rate`):
MIN_ENVELOPE_PEAKS = 4        # fewer half-cycle peaks than this: no rate (NaN); 4 peaks = 1.5 periods
DEPLOYMENT_RATE_TOL = 1e-9    # m/s: |boom_length_rate| below this counts as "deployment stopped"
PEAK_FLOOR_REL = 1e-6         # peaks smaller than this fraction of the largest are noise, not the envelope
SPIN_COLUMNS = ("hub_spin_rate_rpm", "spin_rate_rpm", "hub_spin_rate")   # first present is reported [rpm]
NAME_UNSAFE = re.compile(r"[^A-Za-z0-9._=+,\-]")   # characters replaced in run-folder names
SUMMARY_FIELDS = ("peak_tip_z", "peak_tip_y", "final_spin_rate_rpm", "final_hub_attitude_deg",
                  "growth_rate", "growth_period", "growth_peaks", "wall_time", "status", "run")


# --------------------------------------------------------------------------------------------------
# Grid
# --------------------------------------------------------------------------------------------------
class Point(NamedTuple):
    """One grid point: the (key, value) settings, its folder name and its resolved scene."""

    settings: tuple[tuple[str, Any], ...]
    name: str
    scene: Scene


def parse_vary(text: str) -> tuple[str, list[Any]]:
    """Split ``KEY=V1,V2,...``; each value is read as a TOML literal, else kept as a bare string.

    Raises
    ------
    InputError
        No ``=``, no key, or an empty value list (the message names the argument).
    """
    key, sep, raw = text.partition("=")
    key = key.strip()
    items = [v.strip() for v in raw.split(",")] if sep else []
    if not sep or "." not in key or not items or any(v == "" for v in items):
        raise InputError(f"--vary {text!r}: expected SECTION.KEY=V1,V2,... (e.g. boom.elements=2,4,8)")
    values = [parse_override(f"{key}={v}")[1] for v in items]
    return key, values


def format_value(value: Any) -> str:
    """Folder-name spelling of one value: ``repr`` for floats (round-trips), ``str`` otherwise."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    return str(value)


def point_name(settings: Iterable[tuple[str, Any]]) -> str:
    """``key=value,key=value`` in the order given, with path separators and odd characters as ``_``."""
    text = ",".join(f"{k}={format_value(v)}" for k, v in settings)
    return NAME_UNSAFE.sub("_", text) or "base"


def expand_grid(scene: Scene, varies: Sequence[tuple[str, Sequence[Any]]]) -> list[Point]:
    """The cartesian product of the varied values (first key slowest), each point's scene validated.

    Parameters
    ----------
    scene : Scene
        The base scene.
    varies : sequence of (key, values)
        From `parse_vary`; a key may appear once.

    Raises
    ------
    InputError
        A repeated key, or a point whose scene is invalid (unknown key, wrong type, impossible value); the
        message names the ``--vary`` key and value.  Nothing is run before every point has been checked.
    """
    keys = [k for k, _ in varies]
    for k in keys:
        if keys.count(k) > 1:
            raise InputError(f"--vary {k}: the key is given more than once")
    canonical = []
    for key, values in varies:          # one key at a time first: the message names the culprit value
        vs = []
        for v in values:
            try:
                vs.append(scene.with_overrides([(key, v)])[key])   # the schema's type: 60 -> 60.0
            except InputError as exc:
                if "unknown" in str(exc):
                    raise InputError(f"--vary {key}: {exc}") from None
                raise InputError(f"--vary {key}={format_value(v)}: {exc}") from None
        canonical.append(vs)
    points, names = [], set()
    for combo in itertools.product(*canonical):
        settings = tuple(zip(keys, combo))
        try:
            s = scene.with_overrides(list(settings))
        except InputError as exc:     # a combination that is invalid only together
            raise InputError(f"--vary point {point_name(settings)}: {exc}") from None
        name = point_name(settings)
        if name in names:
            raise InputError(f"--vary: two grid points share the folder name '{name}' (repeated value?)")
        names.add(name)
        points.append(Point(settings, name, s))
    return points


# --------------------------------------------------------------------------------------------------
# Running one point
# --------------------------------------------------------------------------------------------------
def _normalized(values) -> Any:
    """Scene values as they read back from run.json (JSON round trip)."""
    return json.loads(json.dumps(values, allow_nan=True))


def is_finished(point: Point, run_dir: Path) -> bool:
    """True if ``run_dir/run.json`` says completed for exactly this point's resolved scene."""
    path = Path(run_dir) / "run.json"
    if not path.is_file() or not (Path(run_dir) / "results.csv").is_file():
        return False
    try:
        info = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    if info.get("status") != "completed":
        return False
    return info.get("scene", {}).get("values") == _normalized(point.scene.sections())


def run_command(point: Point, run_dir: Path) -> list[str]:
    """The ``python -m orchestrator run`` command line that runs one point.

    Every scene value the point sets explicitly is passed as ``--set`` (as a TOML literal), so the
    subprocess rebuilds exactly ``point.scene`` from its source file.
    """
    scene = point.scene
    src = scene.source
    cmd = [sys.executable, "-m", "orchestrator", "run"]
    if src is None:
        raise InputError("the sweep's base scene has no source file")
    cmd.append(src)
    for key in sorted(scene.explicit):
        cmd += ["--set", f"{key}={_toml_literal(scene[key])}"]
    cmd += ["--out", str(run_dir), "--quiet"]
    return cmd


def _toml_literal(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        if math.isnan(value):
            return "nan"
        return repr(value)
    if isinstance(value, int):
        return str(value)
    return json.dumps(str(value))       # a TOML basic string


def run_point_subprocess(cmd: list[str], run_dir: str, env_extra: dict | None = None) -> dict:
    """Run one point's command; return ``{"rc", "stderr", "wall"}``.  Picklable (Dask tasks call it)."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO_ROOT)] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p])
    env.update(env_extra or {})
    Path(run_dir).mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, stdin=subprocess.DEVNULL)
    return {"rc": proc.returncode, "stderr": proc.stderr.strip(), "wall": time.perf_counter() - t0}


def _run_status(run_dir: Path, outcome: dict | None) -> str:
    """Status from run.json (authoritative: an exit-time crash after a completed run is still completed)."""
    try:
        info = json.loads((run_dir / "run.json").read_text(encoding="utf-8"))
        return info.get("status", "unknown")
    except (OSError, ValueError):
        return "failed" if outcome is None or outcome["rc"] != 0 else "unknown"


@dataclass
class PointResult:
    """What happened to one grid point."""

    point: Point
    run_dir: Path
    status: str          # completed | failed | interrupted | ...
    skipped: bool        # True: found finished, not run again
    message: str = ""    # last stderr line of a failed run


def run_points(points: Sequence[Point], out_dir: str | os.PathLike, *, jobs: int | None = None,
               scheduler: str | None = None, log: Callable[[str], None] | None = None) -> list[PointResult]:
    """Run every point not already finished, each in its own process; return one result per point.

    Parameters
    ----------
    points : sequence of Point
        From `expand_grid` (or any list of points with distinct names).
    out_dir : path
        The sweep folder; point ``p`` runs in ``out_dir/runs/<p.name>``.
    jobs : int, optional
        Concurrent local runs (default: ``os.cpu_count()``); ignored with ``scheduler``.
    scheduler : str, optional
        Address of a Dask distributed scheduler (``tcp://host:8786``); its workers must see ``out_dir``
        and this repository at the same paths.
    log : callable(str), optional
        Called with one line per finished or skipped point.
    """
    out = Path(out_dir).resolve()
    results: dict[str, PointResult] = {}
    todo = []
    for p in points:
        d = out / "runs" / p.name
        if is_finished(p, d):
            results[p.name] = PointResult(p, d, "completed", True)
            if log:
                log(f"skip {p.name}: completed")
        else:
            todo.append((p, d, run_command(p, d)))
    total, done = len(todo), [0]

    def finish(p, d, outcome):
        status = _run_status(d, outcome)
        lines = [ln for ln in (outcome or {}).get("stderr", "").splitlines() if ln.strip()]
        msg = lines[-1] if lines and status != "completed" else ""
        results[p.name] = PointResult(p, d, status, False, msg)
        done[0] += 1
        if log:
            wall = (outcome or {}).get("wall", float("nan"))
            log(f"[{done[0]}/{total}] {p.name}: {status} ({wall:.1f} s){': ' + msg if msg else ''}")

    if todo and scheduler:
        try:
            from dask.distributed import Client, as_completed as dask_completed
        except ImportError:
            raise InputError("--scheduler needs dask: pip install 'boomsim[dask]'") from None
        with Client(scheduler) as client:
            futures = {client.submit(run_point_subprocess, cmd, str(d), pure=False, key=f"boomsim-{p.name}-{time.time_ns()}"): (p, d)
                       for p, d, cmd in todo}
            for fut in dask_completed(futures):
                p, d = futures[fut]
                try:
                    outcome = fut.result()
                except Exception as exc:          # the task itself failed (worker lost, ...)
                    outcome = {"rc": -1, "stderr": f"dask task failed: {type(exc).__name__}: {exc}", "wall": float("nan")}
                finish(p, d, outcome)
    elif todo:
        workers = max(1, jobs or os.cpu_count() or 1)
        with ThreadPoolExecutor(max_workers=workers) as pool:
            futures = {pool.submit(run_point_subprocess, cmd, str(d)): (p, d) for p, d, cmd in todo}
            for fut in as_completed(futures):
                p, d = futures[fut]
                finish(p, d, fut.result())
    return [results[p.name] for p in points]


# --------------------------------------------------------------------------------------------------
# Summaries
# --------------------------------------------------------------------------------------------------
class GrowthFit(NamedTuple):
    """Exponential envelope fit of an oscillation: rate [1/s], period [s], peaks used, fit window start [s]."""

    rate: float
    period: float
    peaks: int
    t_start: float


def _dominant_period(t: np.ndarray, x: np.ndarray) -> float:
    """Period [s] of the largest interior spectral peak of dx/dt (Hann window, zero padded).

    Differentiating weights the spectrum by frequency, which flattens the 1/f spectrum of a slow drift
    (a thermal step response); taking a local maximum (not the low-frequency edge) then ignores what is
    left of the drift.  The peak frequency is refined by a parabola through the three bins around it.
    """
    dt = t[1] - t[0]
    y = np.diff(x) / dt
    y = y - y.mean()
    n = len(y)
    nfft = 1 << int(math.ceil(math.log2(8 * n)))        # zero padding: fine frequency grid
    spec = np.abs(np.fft.rfft(y * np.hanning(n), nfft))
    df = 1.0 / (nfft * dt)
    lo = max(1, int(math.ceil(1.5 / (t[-1] - t[0]) / df)))   # at least 1.5 cycles in the window
    interior = np.nonzero((spec[1:-1] > spec[:-2]) & (spec[1:-1] >= spec[2:]))[0] + 1
    interior = interior[interior >= lo]
    if len(interior) == 0:
        return float("nan")
    k = int(interior[np.argmax(spec[interior])])
    a, b, c = spec[k - 1], spec[k], spec[k + 1]
    den = a - 2.0 * b + c
    shift = 0.5 * (a - c) / den if den < 0 else 0.0
    f = (k + shift) * df
    return 1.0 / f if f > 0 else float("nan")


def growth_rate(t, x, t_start: float = 0.0) -> GrowthFit:
    """Growth rate sigma [1/s] of the oscillation of ``x`` about its running mean, for t >= ``t_start``.

    Method: (1) resample x onto a uniform grid; (2) the dominant period P from the spectrum of the
    linearly detrended signal; (3) subtract the running mean over one period (a boxcar of P; only the part
    where the window fits is kept), which removes a slow drift such as the quasi-static thermal bending;
    (4) the envelope = the largest |oscillation| between consecutive zero crossings (half cycles), its time
    and value refined by a parabola through the three samples around it; (5) sigma = least-squares slope
    of log(envelope) against time.  Positive sigma: growing (flutter), negative: decaying.

    For a single mode x = m(t) + A exp(sigma t) sin(omega t + phi) the running mean is a linear
    time-invariant filter, which maps exp((sigma + i omega) t) to a multiple of itself: the residual keeps
    exactly sigma and omega, and the half-cycle maxima of |A exp(sigma t) sin(...)| lie on exp(sigma t)
    times a constant, so the fit is exact up to sampling and to the part of a slowly varying mean m that
    the twiced boxcar does not remove (its fourth derivative times O(P^4)).

    Parameters
    ----------
    t, x : array_like
        Times [s] (increasing) and signal (e.g. tip_deflection_z [m]).
    t_start : float
        Start of the fit window [s] (e.g. the time deployment stops).

    Returns
    -------
    GrowthFit
        ``rate`` is NaN when fewer than `MIN_ENVELOPE_PEAKS` half-cycle peaks are found.
    """
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    keep = (t >= t_start) & np.isfinite(x)
    t, x = t[keep], x[keep]
    nan = GrowthFit(float("nan"), float("nan"), 0, float(t_start))
    if len(t) < 8 or t[-1] <= t[0]:
        return nan
    dt = float(np.min(np.diff(t)))
    if dt <= 0:
        t, idx = np.unique(t, return_index=True)
        x = x[idx]
        dt = float(np.min(np.diff(t)))
    grid = np.arange(t[0], t[-1] + 0.5 * dt, dt)
    xs = np.interp(grid, t, x)
    period = _dominant_period(grid, xs)
    if not math.isfinite(period):
        return nan
    h = max(1, int(round(period / dt / 2.0)))
    w = 2 * h + 1                                          # odd boxcar ~ one period, centred
    if 2 * w >= len(xs) - 4:
        return GrowthFit(float("nan"), period, 0, float(t[0]))
    box = np.ones(w) / w
    b1 = np.convolve(xs, box, mode="valid")              # B x, centred at index i + h
    b2 = np.convolve(b1, box, mode="valid")              # B B x, centred at index i + 2h
    mean = 2.0 * b1[h:h + len(b2)] - b2                  # twicing 2B - B^2: exact for cubic trends
    tm = grid[2 * h:2 * h + len(b2)]
    osc = xs[2 * h:2 * h + len(b2)] - mean
    sign = np.signbit(osc)
    cross = np.nonzero(sign[1:] != sign[:-1])[0] + 1       # first index of each new half cycle
    peaks_t, peaks_a = [], []
    for a, b in zip(cross[:-1], cross[1:]):              # complete half cycles only
        seg = np.abs(osc[a:b])
        if len(seg) == 0:
            continue
        i = a + int(np.argmax(seg))
        ti, ai = tm[i], abs(osc[i])
        if 0 < i < len(osc) - 1:                           # parabola through log|osc| at i-1, i, i+1
            y0, y1, y2 = (math.log(max(abs(osc[j]), 1e-300)) for j in (i - 1, i, i + 1))
            den = y0 - 2.0 * y1 + y2
            if den < 0:
                d = 0.5 * (y0 - y2) / den
                if abs(d) <= 1.0:
                    ti = tm[i] + d * dt
                    ai = math.exp(y1 - 0.25 * (y0 - y2) * d)
        peaks_t.append(ti)
        peaks_a.append(ai)
    peaks_t, peaks_a = np.array(peaks_t), np.array(peaks_a)
    if len(peaks_a):
        ok = peaks_a > PEAK_FLOOR_REL * peaks_a.max()
        peaks_t, peaks_a = peaks_t[ok], peaks_a[ok]
    if len(peaks_a) < MIN_ENVELOPE_PEAKS:
        return GrowthFit(float("nan"), period, len(peaks_a), float(t[0]))
    slope = np.polyfit(peaks_t, np.log(peaks_a), 1)[0]
    return GrowthFit(float(slope), float(period), int(len(peaks_a)), float(t[0]))


def deployment_stop_time(res) -> float:
    """The time [s] after which the boom length no longer changes (0 if it never does / no column)."""
    try:
        rate = np.asarray(res["boom_length_rate"], dtype=float)
    except KeyError:
        return 0.0
    moving = np.nonzero(np.abs(rate) > DEPLOYMENT_RATE_TOL)[0]
    t = np.asarray(res["time"], dtype=float)
    if len(moving) == 0:
        return float(t[0]) if len(t) else 0.0
    last = moving[-1]
    return float(t[min(last + 1, len(t) - 1)])


def _col(res, name):
    try:
        return np.asarray(res[name], dtype=float)
    except KeyError:
        return None


def summarize(res) -> dict[str, Any]:
    """Scalar summaries of one run (a `Results` or any mapping of columns with an ``info`` attribute).

    Returns
    -------
    dict
        ``peak_tip_z``, ``peak_tip_y`` [m] (max |.| over the run), ``final_spin_rate_rpm`` (NaN unless a
        column of `SPIN_COLUMNS` exists), ``final_hub_attitude_deg``, ``growth_rate`` [1/s],
        ``growth_period`` [s] and ``growth_peaks`` (`growth_rate` of tip_deflection_z after deployment
        stops), ``wall_time`` [s] (run.json total), ``status``.
    """
    nan = float("nan")
    out: dict[str, Any] = {}
    z, y = _col(res, "tip_deflection_z"), _col(res, "tip_deflection_y")
    out["peak_tip_z"] = float(np.max(np.abs(z))) if z is not None and len(z) else nan
    out["peak_tip_y"] = float(np.max(np.abs(y))) if y is not None and len(y) else nan
    spin = next((c for c in SPIN_COLUMNS if _col(res, c) is not None), None)
    out["final_spin_rate_rpm"] = float(_col(res, spin)[-1]) if spin and len(res["time"]) else nan
    att = _col(res, "hub_attitude_angle")
    out["final_hub_attitude_deg"] = float(att[-1]) if att is not None and len(att) else nan
    if z is not None and len(z):
        fit = growth_rate(res["time"], z, deployment_stop_time(res))
        out["growth_rate"], out["growth_period"], out["growth_peaks"] = fit.rate, fit.period, fit.peaks
    else:
        out["growth_rate"], out["growth_period"], out["growth_peaks"] = nan, nan, 0
    info = getattr(res, "info", {}) or {}
    out["wall_time"] = float(info.get("wall_time", {}).get("total", nan) or nan)
    out["status"] = info.get("status", "unknown")
    return out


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


def write_csv(path: Path, header: Sequence[str], rows: Iterable[Sequence[Any]]) -> None:
    """A CSV with floats written to 10 significant digits (``nan`` for missing)."""
    def cell(v):
        if isinstance(v, float):
            return "nan" if math.isnan(v) else f"{v:.10g}"
        return v
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", encoding="utf-8", newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(header)
        for r in rows:
            w.writerow([cell(v) for v in r])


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


def base_scene(path: str | os.PathLike | None, overrides: Iterable[str] = ()) -> Scene:
    """The scene a sweep varies: a TOML file (with ``--set`` overrides), or the defaults if None."""
    if path is None:
        s = default_scene()
        return s.with_overrides(list(overrides))
    return load_scene(path, list(overrides))


def sweep(scene: Scene, varies: Sequence[tuple[str, Sequence[Any]]], out_dir: str | os.PathLike, *,
          jobs: int | None = None, scheduler: str | None = None, plot: bool = True,
          log: Callable[[str], None] | None = None) -> list[dict]:
    """Run the grid of ``varies`` over ``scene``; write runs/, sweep.csv and sweep.png.

    Parameters
    ----------
    scene : Scene
        Base scene (must come from a file: every point is re-loaded from it in its own process).
    varies : sequence of (key, values)
        The grid axes (`parse_vary`).
    out_dir : path
        The sweep folder.
    jobs, scheduler, log
        As in `run_points`.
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


# --------------------------------------------------------------------------------------------------
# Command line (``boomsim sweep`` and ``boomsim study``; registered by orchestrator.cli)
# --------------------------------------------------------------------------------------------------
SWEEP_EPILOG = """\
examples:
  boomsim sweep scenes/flutter_map.toml --vary heating.incidence_deg=60,70,80,-80 \\
      --vary hub.spin_rate_rpm=0,3 --out results/flutter_map
  boomsim sweep heated_cantilever --set run.end_time=30 --vary boom.tip_mass=0.5,1.5 --out results/tip --jobs 2
  boomsim sweep default --vary deployment.speed=0.1,0.2 --out results/speed --scheduler tcp://127.0.0.1:8786
"""
STUDY_EPILOG = """\
examples:
  boomsim study heated_cantilever --set run.end_time=30 --vary solver.time_step=0.01,0.005,0.0025 \\
      --vary run.coupling=jacobi,gauss-seidel,iterative --out results/study_hc
  boomsim study default --vary boom.elements=4,6,10 --reference boom.elements=10 --out results/study_mesh
"""


def add_subcommands(sub) -> None:
    """Add the ``sweep`` and ``study`` parsers to the boomsim subparsers ``sub``."""
    import argparse
    common = dict(formatter_class=argparse.RawDescriptionHelpFormatter)
    s = sub.add_parser("sweep", help="run a scene over a grid of settings", epilog=SWEEP_EPILOG,
                       description="Run the cartesian product of the --vary lists, each point in its own "
                       "process (finished points are skipped on a re-run); write DIR/runs/<key=value,...>/, "
                       "DIR/sweep.csv (summaries per run) and DIR/sweep.png.", **common)
    t = sub.add_parser("study", help="accuracy against wall time", epilog=STUDY_EPILOG,
                       description="Vary one setting at a time about a reference run (finest value per key, "
                       "or --reference); write DIR/study.csv, DIR/study.md and the work-precision plot "
                       "DIR/study.png.", **common)
    for p in (s, t):
        p.add_argument("scene", metavar="SCENE", help="scene TOML file, or the name of a shipped scene")
        p.add_argument("--vary", action="append", default=[], required=True, metavar="KEY=V1,V2,...",
                       help="a setting and its values (repeatable)")
        p.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.KEY=VALUE",
                       help="override a base-scene value for every run (repeatable)")
        p.add_argument("--out", required=True, metavar="DIR", help="output folder")
        p.add_argument("--jobs", type=int, metavar="N", help="concurrent local runs (default: all cores)")
        p.add_argument("--scheduler", metavar="ADDRESS", help="Dask distributed scheduler (tcp://host:port)")
        p.add_argument("--no-plot", action="store_true", help="skip the PNG")
        p.add_argument("--quiet", action="store_true", help="no line per finished run")
    t.add_argument("--reference", action="append", default=[], metavar="KEY=V",
                   help="reference value of a varied key (default: its finest value)")
    s.set_defaults(func=cmd_sweep)
    t.set_defaults(func=cmd_study)


def _cli_inputs(args):
    from .cli import _scene_path
    if args.jobs is not None and args.jobs < 1:
        raise InputError(f"--jobs must be >= 1, got {args.jobs}")
    scene = load_scene(_scene_path(args.scene), args.overrides)
    varies = [parse_vary(v) for v in args.vary]
    log = None if args.quiet else (lambda line: (sys.stderr.write(f"boomsim: {line}\n"), sys.stderr.flush()))
    return scene, varies, log


def cmd_sweep(args) -> int:
    """``boomsim sweep``: exit 0 when every point completed, 1 when some failed, 2 on bad input."""
    scene, varies, log = _cli_inputs(args)
    rows = sweep(scene, varies, args.out, jobs=args.jobs, scheduler=args.scheduler, plot=not args.no_plot, log=log)
    bad = [r for r in rows if r["status"] != "completed"]
    sys.stderr.write(f"boomsim: sweep of {len(rows)} runs -> {Path(args.out) / 'sweep.csv'}"
                     f"{f'; {len(bad)} not completed' if bad else ''}\n")
    return 1 if bad else 0


def cmd_study(args) -> int:
    """``boomsim study``: exit 0 when every run completed, 1 when some failed, 2 on bad input."""
    from .study import study
    scene, varies, log = _cli_inputs(args)
    reference = []
    for text in args.reference:
        name, sep, _ = text.partition("=")
        if not sep:
            raise InputError(f"--reference {text!r}: expected SECTION.KEY=VALUE")
        reference.append(parse_override(text))
    rows = study(scene, varies, args.out, reference=reference, jobs=args.jobs, scheduler=args.scheduler,
                 plot=not args.no_plot, log=log)
    bad = [r for r in rows if r["status"] != "completed"]
    sys.stderr.write(f"boomsim: study of {len(rows)} runs -> {Path(args.out) / 'study.md'}"
                     f"{f'; {len(bad)} not completed' if bad else ''}\n")
    return 1 if bad else 0
