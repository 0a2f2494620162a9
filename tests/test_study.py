"""``boomsim study``: reference selection, one-at-a-time plan, error measures on known data, CLI run.

The end-to-end study uses the project FMUs at boom.elements = 2 on the heated cantilever shortened to
0.3 s (communication step 0.05 s), each run in its own process.
"""
from __future__ import annotations

import csv
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from orchestrator import study
from orchestrator.errors import InputError
from orchestrator.results import Results
from orchestrator.scene import load_scene

REPO = Path(__file__).resolve().parents[1]
SCENE = REPO / "scenes" / "heated_cantilever.toml"
TINY = ["boom.elements=2", "run.end_time=0.3", "run.communication_step=0.05"]


def test_finest_value_rules():
    """Smallest steps/tolerances, most elements, iterative coupling, rho_inf = 1; unknown keys need --reference."""
    assert study.finest_value("solver.time_step", [0.01, 0.0025, 0.005]) == 0.0025
    assert study.finest_value("run.communication_step", [0.05, 0.01]) == 0.01
    assert study.finest_value("boom.elements", [2, 8, 4]) == 8
    assert study.finest_value("run.coupling", ["jacobi", "iterative", "gauss-seidel"]) == "iterative"
    assert study.finest_value("run.coupling", ["jacobi", "gauss-seidel"]) == "gauss-seidel"
    assert study.finest_value("solver.spectral_radius", [0.5, 1.0, 0.8]) == 1.0
    with pytest.raises(InputError, match=r"--vary boom\.tip_mass: no finest value .* --reference boom\.tip_mass=V"):
        study.finest_value("boom.tip_mass", [1.0, 2.0])


def test_plan_is_one_at_a_time_about_the_reference():
    """Two keys with 3 and 2 values: 1 reference + 2 + 1 other runs, each differing from the reference in
    exactly one key; --reference replaces the finest value (and is added when not among the values)."""
    base = load_scene(SCENE, TINY)
    ref, others = study.plan_study(base, [("solver.time_step", [0.05, 0.025, 0.0125]),
                                          ("run.coupling", ["jacobi", "iterative"])])
    assert ref.settings == (("solver.time_step", 0.0125), ("run.coupling", "iterative"))
    assert [(k, v) for k, v, _ in others] == [("solver.time_step", 0.05), ("solver.time_step", 0.025),
                                              ("run.coupling", "jacobi")]
    for k, v, p in others:
        diff = [kk for (kk, vv), (_, rv) in zip(p.settings, ref.settings) if vv != rv]
        assert diff == [k] and p.scene[k] == v
    ref2, others2 = study.plan_study(base, [("boom.tip_mass", [1.0, 2.0])], [("boom.tip_mass", 1.5)])
    assert ref2.scene["boom.tip_mass"] == 1.5 and [v for _, v, _ in others2] == [1.0, 2.0]
    with pytest.raises(InputError, match=r"--reference run\.coupling: not a --vary key"):
        study.plan_study(base, [("solver.time_step", [0.05])], [("run.coupling", "iterative")])
    with pytest.raises(InputError, match=r"--vary boom\.elements=0: boom\.elements must be in \[1, 200\]"):
        study.plan_study(base, [("boom.elements", [2, 0])])


def test_compare_known_data():
    """Reference on t = 0, 0.1, ..., 1 (2 elements: tip T1 is T1[3]); run on t = 0, 0.2, ..., 0.8 (4 elements:
    tip T1 is T1[5]).  All run columns are linear in t, so interpolation onto the reference grid is exact
    and the expected numbers are exact, over the common span t <= 0.8:
      tip z: ref t, run 1.1 t              -> max |diff| = 0.1 * 0.8 = 0.08 m; / ref peak 1.0 = 0.08
      tip y: ref 0 (peak below the floor)  -> relative NaN; absolute max |run y| = |-0.002 * 0.8| = 0.0016 m
      hub attitude: ref 2 deg, run 2 + 0.5 t -> 0.4 deg
      T1 tip: ref T1[3] = 1 + t, run T1[5] = 1.25 + t (T1[3] = 7 is a mid node, ignored) -> 0.25 K
    Tolerance 1e-12 (round-off of the interpolation only)."""
    tr = np.linspace(0.0, 1.0, 11)
    ref = Results(["time", "tip_deflection_z", "tip_deflection_y", "hub_attitude_angle", "T1[1]", "T1[2]", "T1[3]"],
                  np.column_stack([tr, tr, 0 * tr, 2 + 0 * tr, 0 * tr, 0 * tr, 1 + tr]))
    t = np.linspace(0.0, 0.8, 5)
    run = Results(["time", "tip_deflection_z", "tip_deflection_y", "hub_attitude_angle"] +
                  [f"T1[{k}]" for k in range(1, 6)],
                  np.column_stack([t, 1.1 * t, -0.002 * t, 2 + 0.5 * t, 0 * t, 0 * t, 7 + 0 * t, 0 * t, 1.25 + t]))
    e = study.compare(run, ref)
    assert e["abs_tip_z"] == pytest.approx(0.08, abs=1e-12) and e["err_tip_z"] == pytest.approx(0.08, abs=1e-12)
    assert math.isnan(e["err_tip_y"]) and e["abs_tip_y"] == pytest.approx(0.0016, abs=1e-12)
    assert e["err_hub_attitude"] == pytest.approx(0.4, abs=1e-12)
    assert e["err_T1_tip"] == pytest.approx(0.25, abs=1e-12)
    same = study.compare(ref, ref)
    assert same["err_tip_z"] == 0.0 and same["err_hub_attitude"] == 0.0 and same["err_T1_tip"] == 0.0


def test_envelope_error_separates_amplitude_from_phase():
    """A chirp z = a(t) sin(phi(t)) (40 Hz falling to 20 Hz) sampled every 1 ms over 0-4 s with a growing
    amplitude a(t) = 1 + t; a run with the phase shifted by pi and the same amplitude: the pointwise error
    is ~2 a, so err_tip_z = 2 a_max / a_max = 2, while the running-peak amplitude measure sees only the growth
    of a over the shift (half a period: <= 0.025 s x da/dt = 0.025, i.e. 0.005 of a_max = 5) plus the
    sampling of the peaks (1 - cos(pi f dt) <= 0.8 %): asserted below 0.03.  With 10 % more amplitude
    instead it is 0.1 a_max / a_max = 0.1 (tolerance 0.01, the sampling)."""
    t = np.arange(0.0, 4.0 + 1e-12, 1e-3)
    phi = 2 * np.pi * (40.0 * t - 2.5 * t**2)
    a = 1.0 + t
    cols = ["time", "tip_deflection_z", "tip_deflection_y"]
    ref = Results(cols, np.column_stack([t, a * np.sin(phi), 0 * t]))
    shifted = Results(cols, np.column_stack([t, a * np.sin(phi + np.pi), 0 * t]))
    bigger = Results(cols, np.column_stack([t, 1.1 * a * np.sin(phi), 0 * t]))
    e = study.compare(shifted, ref)
    assert e["err_tip_z"] == pytest.approx(2.0, abs=0.02)
    assert e["err_tip_z_envelope"] < 0.03
    assert study.compare(bigger, ref)["err_tip_z_envelope"] == pytest.approx(0.1, abs=0.01)


def test_compare_without_temperatures_is_nan():
    """Heating off (no T1 columns) or no hub column: those measures are NaN, the others still computed."""
    t = np.linspace(0.0, 1.0, 3)
    a = Results(["time", "tip_deflection_z", "tip_deflection_y"], np.column_stack([t, t, t]))
    b = Results(["time", "tip_deflection_z", "tip_deflection_y"], np.column_stack([t, 2 * t, t]))
    e = study.compare(b, a)
    assert e["err_tip_z"] == pytest.approx(1.0) and e["err_tip_y"] == 0.0
    assert math.isnan(e["err_T1_tip"]) and math.isnan(e["err_hub_attitude"])


def test_cli_study_end_to_end(tmp_path):
    """A tiny study through the CLI: solver.time_step 0.05/0.025 x run.coupling jacobi/iterative gives the
    reference (0.025, iterative) and 2 other runs.  Exit 0; study.csv (3 rows, reference first with zero
    error against itself, exactly), study.md (a table row per run), study.png; the two other runs differ
    from the reference (error > 0, since Jacobi lags one step and the step is halved)."""
    cache = tmp_path / "cache"
    env = dict(os.environ, BOOMSIM_CACHE=str(cache), PYTHONPATH=str(REPO))
    out = tmp_path / "st"
    r = subprocess.run([sys.executable, "-m", "orchestrator", "study", SCENE, *sum((["--set", s] for s in TINY), []),
                        "--vary", "solver.time_step=0.05,0.025", "--vary", "run.coupling=jacobi,iterative",
                        "--out", out, "--jobs", "2"], env=env, cwd=REPO, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    with open(out / "study.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert [(row["key"], row["reference"]) for row in rows] == [("reference", "True"), ("solver.time_step", "False"),
                                                              ("run.coupling", "False")]
    assert all(row["status"] == "completed" for row in rows)
    assert float(rows[0]["err_tip_z"]) == 0.0 and float(rows[0]["err_T1_tip"]) == 0.0
    assert float(rows[1]["err_tip_z"]) > 0.0 and float(rows[2]["err_tip_z"]) > 0.0
    assert all(float(row["wall_time"]) > 0 for row in rows)
    md = (out / "study.md").read_text()
    assert md.count("\n| ") == 4 and "**reference**" in md          # header + 3 runs
    assert (out / "study.png").stat().st_size > 0


def test_cli_study_bad_key_exits_2(tmp_path):
    """A key with no finest rule and no --reference: exit 2, one line naming it, nothing run."""
    env = dict(os.environ, PYTHONPATH=str(REPO))
    r = subprocess.run([sys.executable, "-m", "orchestrator", "study", SCENE, "--vary", "boom.tip_mass=1,2",
                        "--out", tmp_path / "x"], env=env, cwd=REPO, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [
        "boomsim: error: --vary boom.tip_mass: no finest value is known for this key; give --reference boom.tip_mass=V"]
    assert not (tmp_path / "x" / "runs").exists()


def test_compare_against_shipped_reference_data(tmp_path):
    """A reference in the shipped format (docs/reference/fig7b_reference.csv: tip-only ``T1_tip``, every 0.01 s
    over 0-2 s) read by `study.load_reference_data`, against a shorter run every 0.04 s with a 4-element mesh
    (tip T1 is T1[5]).  Closed form: the run's tip z is t^2 sampled every h = 0.04 s, so its linear interpolant
    at t is too high by (t - a)(a + h - t), at most h^2 / 4 = 4e-4 m at the interval midpoints, which lie on the
    0.01 s reference grid; the reference peak over its whole span is 2^2 = 4 m -> err_tip_z = 1e-4, and the same
    for the running peak (t^2 is increasing).  Only the common span t <= 1.6 s counts (beyond it the run, held
    at its last value, would be 4 - 2.56 m off): tip y is 0.1 t in the reference, 0.1 t + 0.01 in the run ->
    0.01 m / reference peak 0.2 m = 0.05; hub attitude 0 vs 0.002 t deg -> 0.0032 deg; T1_tip = t vs
    T1[5] = t + 0.5 (T1[3] = 99, a mid node, ignored) -> 0.5 K.  Tolerance 1e-12 (round-off)."""
    tr = np.round(np.arange(0.0, 2.0 + 1e-9, 0.01), 10)
    cols = ["time", "boom_length", "tip_deflection_y", "tip_deflection_z", "hub_attitude_angle", "T1_tip", "T1_mid"]
    path = tmp_path / "reference.csv"
    np.savetxt(path, np.column_stack([tr, 1 + 0 * tr, 0.1 * tr, tr**2, 0 * tr, tr, 0 * tr]), delimiter=",",
               header=",".join(cols), comments="", fmt="%.12g")
    ref = study.load_reference_data(path)
    assert ref.columns == cols and len(ref.time) == 201
    t = np.round(np.arange(0.0, 1.6 + 1e-9, 0.04), 10)
    run = Results(["time", "tip_deflection_z", "tip_deflection_y", "hub_attitude_angle"] +
                  [f"T1[{k}]" for k in range(1, 6)],
                  np.column_stack([t, t**2, 0.1 * t + 0.01, 0.002 * t, 0 * t, 0 * t, 99 + 0 * t, 0 * t, t + 0.5]))
    e = study.compare(run, ref)
    assert e["abs_tip_z"] == pytest.approx(4e-4, abs=1e-12)
    assert e["err_tip_z"] == pytest.approx(1e-4, abs=1e-12)
    assert e["err_tip_z_envelope"] == pytest.approx(1e-4, abs=1e-12)
    assert e["abs_tip_y"] == pytest.approx(0.01, abs=1e-12) and e["err_tip_y"] == pytest.approx(0.05, abs=1e-12)
    assert e["err_hub_attitude"] == pytest.approx(0.0032, abs=1e-12)
    assert e["err_T1_tip"] == pytest.approx(0.5, abs=1e-12)


def test_study_against_given_reference_data(tmp_path, monkeypatch):
    """``study(reference_results=...)`` measures every run, the centre included, against the given columns.
    A tiny study (solver.time_step 0.05 / 0.025, centre 0.025) is run, then re-read (finished runs are reused)
    with the centre run's own results as the given reference: the errors must equal the first study's
    exactly (the same arrays are compared), the centre row is keyed ``centre`` and is zero against itself."""
    monkeypatch.setenv("BOOMSIM_CACHE", str(tmp_path / "cache"))
    scene = load_scene(SCENE, TINY)
    varies = [("solver.time_step", [0.05, 0.025])]
    first = study.study(scene, varies, tmp_path / "st", jobs=2, plot=False)
    assert [r["status"] for r in first] == ["completed", "completed"]
    centre = Results.load(tmp_path / "st" / first[0]["run"])
    second = study.study(scene, varies, tmp_path / "st", jobs=2, plot=False, reference_results=centre)
    assert [r["key"] for r in second] == ["centre", "solver.time_step"]
    assert second[0]["err_tip_z"] == 0.0 and second[0]["err_T1_tip"] == 0.0
    assert first[1]["err_tip_z"] > 0.0
    for f in study.ERROR_FIELDS:
        assert second[1][f] == first[1][f] or (math.isnan(second[1][f]) and math.isnan(first[1][f])), f
    assert "**centre**" in (tmp_path / "st" / "study.md").read_text()


def test_cli_study_against_reference_data(tmp_path):
    """``boomsim study --reference-data CSV`` measures every run against the file's columns.  The file here is
    a constant tip z = 1 m (tip y = 0) on the runs' own 0.05 s grid over 0-0.3 s, so no interpolation enters:
    each row's err_tip_z must be max_t |z_run(t) - 1| / 1, computed from that run's results.csv, to the 10
    significant digits study.csv holds (batch.write_csv: relative 1e-9), and the centre row is keyed ``centre``."""
    ref = tmp_path / "ref.csv"
    t = np.round(np.arange(0.0, 0.3 + 1e-9, 0.05), 10)
    np.savetxt(ref, np.column_stack([t, 1.0 + 0 * t, 0 * t]), delimiter=",", comments="", fmt="%.12g",
               header="time,tip_deflection_z,tip_deflection_y")
    env = dict(os.environ, BOOMSIM_CACHE=str(tmp_path / "cache"), PYTHONPATH=str(REPO))
    out = tmp_path / "st"
    r = subprocess.run([sys.executable, "-m", "orchestrator", "study", SCENE, *sum((["--set", s] for s in TINY), []),
                        "--vary", "solver.time_step=0.05,0.025", "--reference-data", ref, "--out", out, "--jobs", "2",
                        "--no-plot"], env=env, cwd=REPO, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    with open(out / "study.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert [row["key"] for row in rows] == ["centre", "solver.time_step"]
    for row in rows:
        res = Results.load(out / row["run"])
        assert np.array_equal(np.asarray(res["time"]), t)
        expected = float(np.max(np.abs(np.asarray(res["tip_deflection_z"]) - 1.0)))
        assert float(row["err_tip_z"]) == pytest.approx(expected, rel=1e-9)


@pytest.mark.parametrize("content, needle", [
    (None, "cannot read"),
    ("time,foo\n0,1\n0.05,2\n", "none of the compared columns (tip_deflection_z, tip_deflection_y, hub_attitude_angle)"),
])
def test_cli_study_bad_reference_data_exits_2(tmp_path, content, needle):
    """A missing or unusable --reference-data file: exit 2, one line naming the file and the fault, nothing run."""
    ref = tmp_path / "ref.csv"
    if content is not None:
        ref.write_text(content)
    env = dict(os.environ, PYTHONPATH=str(REPO))
    r = subprocess.run([sys.executable, "-m", "orchestrator", "study", SCENE, "--vary", "solver.time_step=0.05,0.025",
                        "--reference-data", ref, "--out", tmp_path / "x"], env=env, cwd=REPO, capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and str(ref) in lines[0] and needle in lines[0], r.stderr
    assert "Traceback" not in r.stderr
    assert not (tmp_path / "x" / "runs").exists()
