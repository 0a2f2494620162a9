"""The boomsim command line: exit codes, one-line errors, kept results, plots, inspect, progress bar.

Runs use the toy FMUs of test_master.py (first-order lags with closed-form co-simulation recurrences),
so no project kernel is needed.  Subprocess tests check what a user sees: exit status and stderr.
"""
from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import fmpy                                     # noqa: E402,F401  (core dependencies: missing fails)
import pythonfmu                                # noqa: E402,F401

import test_master as toy                       # noqa: E402  (toy FMU builders, same folder)
from orchestrator import cli                    # noqa: E402
from orchestrator.results import Results        # noqa: E402

REPO = Path(__file__).resolve().parents[1]


pytestmark = pytest.mark.usefixtures("private_cache")    # BOOMSIM_CACHE: the module's cache (conftest)


@pytest.fixture(scope="module")
def fmus(tmp_path_factory):
    d = tmp_path_factory.mktemp("clitoys")
    return {"s": toy.build_toy(d, "structure"), "t": toy.build_toy(d, "thermal"), "dir": d}


def scene_file(tmp_path, structure, thermal, end_time=1.0, name="toy", extra=""):
    path = tmp_path / f"{name}.toml"
    path.write_text(f"""
[run]
end_time = {end_time}
communication_step = 0.05
[boom]
elements = 2
fmu = "{structure}"
[heating]
fmu = "{thermal}"
{extra}
""")
    return path


def boomsim(*args, cwd=None, timeout=120, **kw):
    env = dict(os.environ, PYTHONPATH=str(REPO))
    return subprocess.run([sys.executable, "-m", "orchestrator", *map(str, args)], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=timeout, **kw)


def test_help_shows_real_invocations(capsys):
    """--help lists example invocations, and every scene file they name exists."""
    assert cli.main(["--help"]) == 0
    text = capsys.readouterr().out
    assert "boomsim run scenes/default.toml" in text and "boomsim inspect" in text
    named = re.findall(r"boomsim run (scenes/\S+\.toml)", text)
    assert named and all((REPO / p).is_file() for p in named)
    assert cli.main(["run", "--help"]) == 0
    assert "--set" in capsys.readouterr().out


@pytest.mark.parametrize("case, args, pattern", [
    ("unknown key", ["--set", "boom.tip_mas=1"], r"unknown key 'boom\.tip_mas'.*did you mean 'boom\.tip_mass'"),
    ("wrong type", ["--set", "boom.elements=2.5"], r"boom\.elements: expected an integer, got 2\.5"),
    ("impossible", ["--set", "run.end_time=-1"], r"run\.end_time must be > 0 s, got -1"),
    ("bad enum", ["--set", "effects.hub=fixed"], r"effects\.hub must be one of"),
    ("missing fmu", ["--set", "heating.fmu=nowhere/None.fmu"], r"heating\.fmu: no such FMU file"),
    ("not a key=value", ["--set", "boom.tip_mass"], r"expected section\.key=value"),
    ("key no FMU takes", ["--set", "boom.tip_mass=2"], r"boom\.tip_mass: no loaded FMU takes this key"),
])
def test_bad_input_exits_2_with_one_line(tmp_path, fmus, case, args, pattern):
    """Bad input: exit 2, exactly one stderr line 'boomsim: error: ...' naming the key, no traceback,
    and nothing run (no results folder)."""
    scene = scene_file(tmp_path, fmus["s"], fmus["t"])
    proc = boomsim("run", scene, "--out", tmp_path / "out", *args)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("boomsim: error: "), proc.stderr
    assert re.search(pattern, lines[0]), lines[0]
    assert "Traceback" not in proc.stderr
    assert not (tmp_path / "out").exists()


def test_mismatched_fmu_and_usage_errors_exit_2(tmp_path, fmus):
    """A swapped thermal FMU lacking rz[2,3] -> exit 2 naming it; a missing scene file and an unknown
    command too; all one line without traceback."""
    bad = toy.build_toy(fmus["dir"], "thermal", skip=["rz[2,3]"])
    runs = [boomsim("run", scene_file(tmp_path, fmus["s"], bad), "--out", tmp_path / "o"),
            boomsim("run", tmp_path / "absent.toml"),
            boomsim("frobnicate")]
    for proc, pattern in zip(runs, [r"has no variable 'rz\[2,3\]'", r"cannot read scene .*absent\.toml",
                                    r"invalid choice: 'frobnicate'"]):
        assert proc.returncode == 2
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and re.search(pattern, lines[0]), proc.stderr
        assert "Traceback" not in proc.stderr


def test_fmu_failure_mid_run_exits_1_and_keeps_results(tmp_path, fmus):
    """The toy structure fails in do_step at t = 0.5 s: exit 1; one line giving the time and the FMU's
    reason; results.csv keeps the 11 rows up to 0.5 s (Gauss-Seidel recurrence, 1e-14); run.json says
    failed at 0.5 s with the FMU's message."""
    failing = toy.build_toy(fmus["dir"], "structure", fail_at=0.5)
    out = tmp_path / "out"
    proc = boomsim("run", scene_file(tmp_path, failing, fmus["t"]), "--out", out)
    assert proc.returncode == 1
    line = proc.stderr.strip().splitlines()
    assert len(line) == 1 and "Traceback" not in proc.stderr
    assert "failed at t = 0.5 s" in line[0] and "toy Newton iteration diverged" in line[0]
    assert f"kept in {out}" in line[0]
    saved = Results.load(out)
    x, _ = toy.expected("gauss-seidel", 10, 0.05, toy.X0)
    assert len(saved.time) == 11
    assert np.max(np.abs(toy.node_columns(saved, "rz") - x)) < 1e-14
    info = json.loads((out / "run.json").read_text())
    assert info["status"] == "failed" and info["error"]["time"] == pytest.approx(0.5)
    assert "toy Newton iteration diverged" in info["error"]["message"]


def _wait_rows(csv_path: Path, rows: int, timeout: float = 60.0) -> None:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if csv_path.is_file() and csv_path.read_text().count("\n") >= rows + 1:
            return
        time.sleep(0.05)
    raise AssertionError(f"{csv_path} did not reach {rows} rows in {timeout} s")


@pytest.mark.parametrize("how", ["kill", "terminate"])
def test_killed_run_keeps_what_it_computed(tmp_path, fmus, how):
    """A slow toy run (20 ms per structural step) is killed (SIGKILL) or terminated (SIGTERM) after at
    least 15 rows: the CSV parses, every complete row equals the Gauss-Seidel recurrence (1e-14).  On
    SIGTERM the run also ends cleanly: exit 130 and run.json status "interrupted"."""
    slow = toy.build_toy(fmus["dir"], "structure", sleep=0.02)
    out = tmp_path / "out"
    env = dict(os.environ, PYTHONPATH=str(REPO))
    proc = subprocess.Popen([sys.executable, "-m", "orchestrator", "run",
                             str(scene_file(tmp_path, slow, fmus["t"], end_time=100.0)), "--out", str(out)],
                            env=env, stderr=subprocess.PIPE, text=True)
    try:
        _wait_rows(out / "results.csv", 15)
        proc.kill() if how == "kill" else proc.terminate()
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    saved = Results.load(out)
    n = len(saved.time) - 1                     # steps recorded after the t = 0 row
    assert 15 <= len(saved.time) and n < 2000
    x, _ = toy.expected("gauss-seidel", n, 0.05, toy.X0)
    assert np.max(np.abs(toy.node_columns(saved, "rz") - x)) < 1e-14
    info = json.loads((out / "run.json").read_text())
    if how == "kill":
        assert proc.returncode == -signal.SIGKILL and info["status"] == "running"
    else:
        assert proc.returncode == 130 and info["status"] == "interrupted", err
        assert info["steps"]["done"] == n


def test_run_writes_results_scene_name_quietly_without_matplotlib(tmp_path, fmus):
    """`boomsim run SCENE` writes results/<scene name>/ under the current folder; stderr is not a
    terminal, so nothing is printed; and running never imports matplotlib."""
    scene = scene_file(tmp_path, fmus["s"], fmus["t"], name="quiet_case")
    code = ("import sys; from orchestrator import cli; rc = cli.main(['run', sys.argv[1]]); "
            "print(rc, 'matplotlib' in sys.modules)")
    env = dict(os.environ, PYTHONPATH=str(REPO))
    proc = subprocess.run([sys.executable, "-c", code, str(scene)], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=120)
    assert proc.stdout.split() == ["0", "False"], proc.stderr
    assert proc.stderr == ""
    assert (tmp_path / "results" / "quiet_case" / "results.csv").is_file()
    assert json.loads((tmp_path / "results" / "quiet_case" / "run.json").read_text())["status"] == "completed"


def test_program_end_runs_atexit_and_flushes_output(tmp_path, fmus):
    """`boomsim` (cli.entry, also `python -m orchestrator`) ends without the interpreter's teardown, or, where
    CPython's atexit._run_exitfuncs is missing, with the ordinary exit after gc.freeze(): either way the exit
    status is main's, stdout arrives whole through a pipe, atexit handlers registered before the command run
    after it, and a run's files are complete. Three runs of the (pythonfmu) toy FMUs all exit 0: pythonfmu
    0.7.0's exit-time double free (docs/fmus.md) does not abort the process, which
    fmi_host._release_pythonfmu_state prevents (it aborted 5 of 12 plain fmpy scripts)."""
    env = dict(os.environ, PYTHONPATH=str(REPO))
    code = ("import atexit, sys; atexit.register(print, 'atexit ran'); sys.argv = ['boomsim'] + sys.argv[1:]; "
            "from orchestrator.cli import entry; entry(); print('not reached')")
    for variant in (code, "import atexit; del atexit._run_exitfuncs; " + code):
        proc = subprocess.run([sys.executable, "-c", variant, "inspect", str(fmus["t"])], env=env,
                              capture_output=True, text=True, timeout=120)
        assert proc.returncode == 0, proc.stderr
        assert "outputs (10):" in proc.stdout and proc.stdout.rstrip().endswith("atexit ran")
        assert "not reached" not in proc.stdout
    proc = subprocess.run([sys.executable, "-c", code, "inspect", str(tmp_path / "x.fmu")], env=env,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "x.fmu: no such FMU file" in proc.stderr
    assert proc.stdout.strip() == "atexit ran"
    scene = scene_file(tmp_path, fmus["s"], fmus["t"], name="ended")
    for i in range(3):
        proc = boomsim("run", scene, "--out", tmp_path / f"ended{i}")
        assert proc.returncode == 0, proc.stderr
        res = Results.load(tmp_path / f"ended{i}")
        assert len(res.time) == 21 and res.time[-1] == 1.0
        assert res.info["status"] == "completed"


def test_progress_bar_on_a_terminal(tmp_path, fmus):
    """With stderr on a pseudo-terminal, the run draws a progress bar that reaches 100 %."""
    import pty
    master_fd, slave_fd = pty.openpty()
    env = dict(os.environ, PYTHONPATH=str(REPO))
    proc = subprocess.Popen([sys.executable, "-m", "orchestrator", "run",
                             str(scene_file(tmp_path, fmus["s"], fmus["t"])), "--out", str(tmp_path / "o")],
                            env=env, stderr=slave_fd, stdout=subprocess.DEVNULL)
    os.close(slave_fd)
    chunks = []
    while True:
        try:
            data = os.read(master_fd, 4096)
        except OSError:           # EIO: the child closed the terminal
            break
        if not data:
            break
        chunks.append(data)
    os.close(master_fd)
    assert proc.wait(timeout=60) == 0
    text = b"".join(chunks).decode()
    assert "100.0%" in text and "#" * cli.BAR_WIDTH in text and "wrote" in text


def test_plot_writes_figures(tmp_path, fmus, capsys):
    """`boomsim plot DIR [DIR]` writes PNGs for the columns present (tip z-deflection, boom length,
    temperatures; no hub angle in the toys), overlaying two runs; a folder without results is exit 2."""
    pytest.importorskip("matplotlib")
    for name, flux in (("a", 1350.0), ("b", 2700.0)):
        scene = scene_file(tmp_path, fmus["s"], fmus["t"], name=name, extra=f"solar_flux = {flux}")
        assert cli.main(["run", str(scene), "--out", str(tmp_path / name)]) == 0
    assert cli.main(["plot", str(tmp_path / "a"), str(tmp_path / "b"), "--out", str(tmp_path / "png")]) == 0
    names = sorted(p.name for p in (tmp_path / "png").glob("*.png"))
    assert names == ["boom_length.png", "temperatures.png", "tip_deflection_z.png"]
    for p in (tmp_path / "png").glob("*.png"):
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size > 5000
    capsys.readouterr()
    assert cli.main(["plot", str(tmp_path / "nothing")]) == 2
    assert "no results.csv" in capsys.readouterr().err


def test_inspect_shows_the_interface(fmus, capsys, tmp_path):
    """`boomsim inspect FMU` lists inputs, outputs and parameters (node arrays collapsed, defaults
    shown); a missing file is exit 2."""
    assert cli.main(["inspect", str(fmus["t"])]) == 0
    out = capsys.readouterr().out
    assert "inputs (11):" in out and "outputs (10):" in out and "parameters (1):" in out
    assert re.search(r"rz\[1\.\.3,1\.\.3\]\s+Real", out)
    assert re.search(r"T1\[1\.\.3\]\s+Real", out)
    assert re.search(r"heating\.solar_flux\s+Real\s+= 1350", out)
    assert cli.main(["inspect", str(tmp_path / "x.fmu")]) == 2
    assert "x.fmu: no such FMU file" in capsys.readouterr().err


def test_build_rejects_bad_element_count(capsys):
    """`boomsim build --elements 0` is bad input: exit 2, one line naming --elements."""
    assert cli.main(["build", "--elements", "0"]) == 2
    assert capsys.readouterr().err.strip() == "boomsim: error: --elements must be >= 1, got 0"


@pytest.mark.integration
def test_build_writes_the_project_fmus(tmp_path, capsys):
    """`boomsim build --elements 2 --out DIR` builds the four project FMUs there and prints one line per FMU
    (a failing build fails this test: it is a defect, not a missing tool)."""
    from orchestrator import fmu_cache
    code = cli.main(["build", "--elements", "2", "--out", str(tmp_path)])
    assert code == 0, capsys.readouterr().err
    out = capsys.readouterr().out.splitlines()
    assert len(out) == len(fmu_cache.BUILT_FMUS)
    for name in fmu_cache.BUILT_FMUS:
        assert (tmp_path / f"{name}.fmu").is_file()
