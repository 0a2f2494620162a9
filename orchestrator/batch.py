"""The batch runner shared by ``boomsim sweep`` and ``boomsim study``: grid points, one process per run, resume.

A batch is a list of `Point` s (settings, folder name, resolved scene), usually the cartesian product of
``--vary KEY=V1,V2,...`` lists (`expand_grid`).  `run_points` runs each in ``DIR/runs/<key=value,...>/`` (results.csv, run.json).

Every point runs in a fresh interpreter (``python -m orchestrator run``): pythonfmu FMUs live inside the
host interpreter and carry process-exit bugs (see `orchestrator.master`), so two runs never share a process.
Points run on local cores (a thread per job, each waiting on its subprocess) or, with ``scheduler``, as tasks
on a Dask distributed cluster whose workers see the same file system (each task again starts a subprocess).

A point is skipped when its folder holds a run.json with status ``completed`` whose resolved scene values
equal the point's (`is_finished`): re-running an interrupted batch only runs what is missing or changed.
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

from .errors import InputError
from .scene import Scene, parse_override

REPO_ROOT = Path(__file__).resolve().parents[1]
NAME_UNSAFE = re.compile(r"[^A-Za-z0-9._=+,\-]")   # characters replaced in run-folder names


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

    def load(self):
        """The run's `Results` (None when its folder holds no readable results.csv)."""
        from .results import Results
        try:
            return Results.load(self.run_dir)
        except (OSError, ValueError):
            return None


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
# Tables
# --------------------------------------------------------------------------------------------------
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

