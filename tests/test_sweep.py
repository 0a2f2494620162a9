"""``boomsim sweep``: grid expansion and naming, bad --vary, skip-finished, summaries, CLI, Dask.

End-to-end runs use the project FMUs at boom.elements = 2 on the heated cantilever shortened to 0.3 s
(communication step 0.05 s): about 1 s per run, each in its own process as the sweep runs them.
"""
from __future__ import annotations

import csv
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from orchestrator import batch, signals, sweep
from orchestrator.errors import InputError
from orchestrator.results import Results
from orchestrator.scene import load_scene

REPO = Path(__file__).resolve().parents[1]
SCENE = REPO / "scenes" / "heated_cantilever.toml"
TINY = ["boom.elements=2", "run.end_time=0.3", "run.communication_step=0.05"]


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    """A private FMU cache, built once for 2 elements (so concurrent runs do not all build)."""
    d = tmp_path_factory.mktemp("sweepcache")
    env = dict(os.environ, BOOMSIM_CACHE=str(d), PYTHONPATH=str(REPO))
    subprocess.run([sys.executable, "-m", "orchestrator", "build", "--elements", "2"], env=env, check=True,
                   capture_output=True, timeout=300)
    return d


@pytest.fixture
def env(cache, monkeypatch):
    monkeypatch.setenv("BOOMSIM_CACHE", str(cache))
    return dict(os.environ, BOOMSIM_CACHE=str(cache), PYTHONPATH=str(REPO))


def boomsim(*args, env, timeout=300):
    return subprocess.run([sys.executable, "-m", "orchestrator", *map(str, args)], env=env, cwd=REPO,
                          capture_output=True, text=True, timeout=timeout)


def tiny_scene():
    return load_scene(SCENE, TINY)


# --------------------------------------------------------------------------------------------------
# Grid
# --------------------------------------------------------------------------------------------------
def test_parse_vary_reads_toml_literals_and_bare_strings():
    """KEY=V1,V2: numbers as TOML literals, words as bare strings, order kept."""
    assert batch.parse_vary("heating.incidence_deg=60,-80, 70.5") == ("heating.incidence_deg", [60, -80, 70.5])
    assert batch.parse_vary("run.coupling=jacobi,iterative") == ("run.coupling", ["jacobi", "iterative"])
    for bad in ("heating.incidence_deg", "=1,2", "incidence=1", "run.coupling=jacobi,,iterative"):
        with pytest.raises(InputError, match="--vary"):
            batch.parse_vary(bad)


def test_grid_is_the_cartesian_product_first_key_slowest():
    """2 x 3 values give 6 points in row-major order; names spell key=value (schema type: 60 -> 60.0)
    in --vary order; each point's scene carries its values and the base scene's other values."""
    base = tiny_scene()
    pts = batch.expand_grid(base, [("heating.incidence_deg", [60, -80]),
                                   ("run.coupling", ["jacobi", "gauss-seidel", "iterative"])])
    assert len(pts) == 6
    assert [p.settings for p in pts[:3]] == [(("heating.incidence_deg", 60.0), ("run.coupling", c))
                                             for c in ("jacobi", "gauss-seidel", "iterative")]
    assert pts[3].name == "heating.incidence_deg=-80.0,run.coupling=jacobi"
    assert pts[5].scene["heating.incidence_deg"] == -80.0 and pts[5].scene["run.coupling"] == "iterative"
    assert all(p.scene["boom.elements"] == 2 and p.scene["run.end_time"] == 0.3 for p in pts)
    assert len({p.name for p in pts}) == 6


def test_point_names_are_filesystem_safe():
    """A path value cannot create sub-folders: separators and odd characters become '_'."""
    assert batch.point_name([("heating.fmu", "/a b/X.fmu"), ("run.end_time", 1e-05)]) == \
        "heating.fmu=_a_b_X.fmu,run.end_time=1e-05"


@pytest.mark.parametrize("varies, pattern", [
    ([("heating.incidense_deg", [60])], r"--vary heating\.incidense_deg: unknown key .*did you mean 'heating\.incidence_deg'"),
    ([("boom.elements", [2, 0])], r"--vary boom\.elements=0: boom\.elements must be in \[1, 200\], got 0"),
    ([("run.coupling", ["jacobi", "gauss"])], r"--vary run\.coupling=gauss: run\.coupling must be one of"),
    ([("boom.elements", [2]), ("boom.elements", [3])], r"--vary boom\.elements: the key is given more than once"),
    ([("heating.incidence_deg", [60, 60.0])], r"share the folder name"),
    ([("run.communication_step", [0.05, 1.0])], r"--vary run\.communication_step=1\.0: run\.communication_step must be <= run\.end_time"),
])
def test_bad_vary_names_key_and_value(varies, pattern):
    """Every bad key or value is an InputError naming the --vary key (and value)."""
    with pytest.raises(InputError, match=pattern):
        batch.expand_grid(tiny_scene(), varies)


# --------------------------------------------------------------------------------------------------
# Summaries on synthetic data
# --------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("sigma", [0.02, -0.03, 0.005])
def test_growth_rate_recovers_exponential_sinusoid(sigma):
    """x = slow thermal drift + 1e-3 exp(sigma t) sin(2 pi t / 10.5 + 0.3), 0..150 s sampled at 0.01 s.

    Expected: sigma (the running mean is linear time-invariant, so the oscillation keeps its
    exp((sigma + i omega) t) form; see `growth_rate`).  Tolerance 2 % of |sigma| (the brief).  The drift
    0.05 (1 - exp(-t/20)) is 50x the initial amplitude: a plain one-period boxcar leaves m'' P^2/24 ~
    0.6 of the amplitude and misses by ~3 %; the twiced boxcar brings it to < 0.1 % (measured 0.01-0.06 %).
    Without drift the rate is exact to 1e-13 (measured).  Period: 10.5 s within 0.2 %.
    """
    t = np.arange(0.0, 150.0 + 1e-9, 0.01)
    x = 0.05 * (1.0 - np.exp(-t / 20.0)) + 1e-3 * np.exp(sigma * t) * np.sin(2 * np.pi * t / 10.5 + 0.3)
    fit = signals.growth_rate(t, x)
    assert abs(fit.rate - sigma) <= 0.02 * abs(sigma), fit
    assert abs(fit.period - 10.5) <= 0.002 * 10.5, fit         # parabola-refined spectral peak
    assert fit.peaks >= 20


def test_growth_rate_uses_only_the_window_after_t_start():
    """Before t = 40 s the signal grows at 0.1 /s, after it decays at -0.02 /s (continuous amplitude):
    with t_start = 40 the estimator must return -0.02 within 2 %."""
    t = np.arange(0.0, 160.0 + 1e-9, 0.01)
    amp = np.where(t < 40.0, np.exp(0.1 * (t - 40.0)), np.exp(-0.02 * (t - 40.0)))
    x = amp * np.sin(2 * np.pi * t / 8.0)
    fit = signals.growth_rate(t, x, t_start=40.0)
    assert abs(fit.rate + 0.02) <= 0.02 * 0.02, fit


def test_growth_rate_is_nan_without_oscillation():
    """A monotone drift has fewer than MIN_ENVELOPE_PEAKS half cycles: the rate is NaN, not a number."""
    t = np.arange(0.0, 50.0, 0.01)
    assert math.isnan(signals.growth_rate(t, 0.05 * (1.0 - np.exp(-t / 20.0))).rate)


def test_summarize_synthetic_run():
    """Peaks are max |.| of the columns, the final attitude is the last sample, and the growth fit starts
    where boom_length_rate becomes zero (39 s): before it the amplitude is constant, after it it grows at
    0.01 /s (expected rate 0.01 within 2 %)."""
    t = np.arange(0.0, 200.0 + 1e-9, 0.01)
    rate = np.where(t < 39.0, 0.2, 0.0)
    amp = np.where(t < 39.0, 1.0, np.exp(0.01 * (t - 39.0))) * 2e-3
    z = 0.01 + amp * np.sin(2 * np.pi * t / 10.0)
    y = -3e-4 * np.sin(t)
    att = 0.001 * t
    res = Results(["time", "boom_length_rate", "tip_deflection_z", "tip_deflection_y", "hub_attitude_angle"],
                  np.column_stack([t, rate, z, y, att]), {"status": "completed", "wall_time": {"total": 12.5}})
    assert signals.deployment_stop_time(res) == pytest.approx(39.0, abs=0.011)     # one sample
    s = signals.summarize(res)
    assert s["peak_tip_z"] == np.max(np.abs(z)) and s["peak_tip_y"] == np.max(np.abs(y))
    assert s["final_hub_attitude_deg"] == att[-1] and math.isnan(s["final_spin_rate_rpm"])
    assert abs(s["growth_rate"] - 0.01) <= 0.02 * 0.01, s
    assert s["wall_time"] == 12.5 and s["status"] == "completed"


# --------------------------------------------------------------------------------------------------
# Runs
# --------------------------------------------------------------------------------------------------
def _rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_cli_sweep_end_to_end_then_rerun_skips_everything(tmp_path, env):
    """A 2 x 2 sweep through the CLI: exit 0, one folder per point with results.csv and run.json
    (completed), sweep.csv with one row per point, sweep.png.  A second identical invocation runs
    nothing: no run.json is rewritten (mtimes equal) and it reports 4 skips.  Changing the base scene
    (--set run.end_time) invalidates the points: they run again."""
    out = tmp_path / "sw"
    args = ["sweep", SCENE, *sum((["--set", s] for s in TINY), []), "--vary", "heating.incidence_deg=60,80",
            "--vary", "run.coupling=jacobi,gauss-seidel", "--out", out, "--jobs", "2"]
    r = boomsim(*args, env=env)
    assert r.returncode == 0, r.stderr
    rows = _rows(out / "sweep.csv")
    assert [(float(row["heating.incidence_deg"]), row["run.coupling"]) for row in rows] == \
        [(60.0, "jacobi"), (60.0, "gauss-seidel"), (80.0, "jacobi"), (80.0, "gauss-seidel")]
    assert all(row["status"] == "completed" and float(row["peak_tip_z"]) > 0 for row in rows)
    assert (out / "sweep.png").stat().st_size > 0
    runs = sorted((out / "runs").iterdir())
    assert len(runs) == 4 and all((d / "results.csv").is_file() for d in runs)
    stamps = {d.name: (d / "run.json").stat().st_mtime_ns for d in runs}

    r2 = boomsim(*args, env=env)
    assert r2.returncode == 0, r2.stderr
    assert r2.stderr.count(": completed\n") == 4 and r2.stderr.count("skip ") == 4
    assert {d.name: (d / "run.json").stat().st_mtime_ns for d in runs} == stamps

    args3 = [a if a != "run.end_time=0.3" else "run.end_time=0.2" for a in args]
    r3 = boomsim(*args3, env=env)
    assert r3.returncode == 0 and "skip " not in r3.stderr, r3.stderr
    info = json.loads((runs[0] / "run.json").read_text())
    assert info["scene"]["values"]["run"]["end_time"] == 0.2


def test_failed_or_changed_point_is_not_skipped(tmp_path, env):
    """is_finished: True only for status completed AND equal resolved scene."""
    pts = batch.expand_grid(tiny_scene(), [("heating.incidence_deg", [70])])
    res = batch.run_points(pts, tmp_path, jobs=1)
    d = res[0].run_dir
    assert res[0].status == "completed" and not res[0].skipped
    assert batch.is_finished(pts[0], d)
    other = batch.expand_grid(load_scene(SCENE, TINY + ["boom.tip_mass=1.0"]), [("heating.incidence_deg", [70])])
    assert other[0].name == pts[0].name and not batch.is_finished(other[0], d)
    info = json.loads((d / "run.json").read_text())
    info["status"] = "interrupted"
    (d / "run.json").write_text(json.dumps(info))
    assert not batch.is_finished(pts[0], d)
    again = batch.run_points(pts, tmp_path, jobs=1)
    assert again[0].status == "completed" and not again[0].skipped


@pytest.mark.parametrize("vary, pattern", [
    ("heating.incidense_deg=60,80", r"^boomsim: error: --vary heating\.incidense_deg: unknown key"),
    ("boom.elements=2,0", r"^boomsim: error: --vary boom\.elements=0: boom\.elements must be in \[1, 200\], got 0$"),
    ("boom.elements", r"^boomsim: error: --vary 'boom\.elements': expected SECTION\.KEY=V1,V2"),
])
def test_cli_bad_vary_exits_2_with_one_line_before_running(tmp_path, env, vary, pattern):
    """Exit 2, exactly one stderr line naming the key (and value); no run folder was created."""
    r = boomsim("sweep", SCENE, *sum((["--set", s] for s in TINY), []), "--vary", "heating.incidence_deg=60",
                "--vary", vary, "--out", tmp_path / "bad", env=env, timeout=60)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and __import__("re").match(pattern, lines[0]), r.stderr
    assert not (tmp_path / "bad" / "runs").exists()


def test_dask_local_cluster(tmp_path, env):
    """The same runner on a local Dask cluster (2 worker processes): both points complete, each in its
    own subprocess, with the same folder layout and sweep.csv as a local sweep."""
    distributed = pytest.importorskip("dask.distributed")
    with distributed.LocalCluster(processes=True, n_workers=2, threads_per_worker=1,
                                  dashboard_address=None) as cluster:
        rows = sweep.sweep(tiny_scene(), [("heating.incidence_deg", [60, 80])], tmp_path,
                           scheduler=cluster.scheduler_address, plot=False)
    assert [r["status"] for r in rows] == ["completed", "completed"]
    assert len(_rows(tmp_path / "sweep.csv")) == 2
    assert all((tmp_path / r["run"] / "results.csv").is_file() for r in rows)
