"""Misuse, as a careful user would try it (issue 16): every case is reproduced here, then must be handled.

CLI cases assert the exit code, ONE line on stderr naming the key, file or folder, no traceback, and that the
results of an earlier good run are intact. FMI cases drive the project FMUs through fmpy's low-level calls in a
separate host process (tests/test_fmus.run_host) and assert the returned status and the logged line. pythonfmu
0.7.0 reports a Python exception as fmi2Fatal (4): where it leaves no other way, Fatal with a clear message is
accepted; fmi2DoStep refusals are fmi2Discard (2), the instance stays usable; never fmi2OK.

The runs are short (2 elements, a few communication steps) and share one FMU cache (conftest.shared_cache).
"""
from __future__ import annotations

import fcntl
import json
import math
import os
import re
import resource
import shutil
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import pytest

from orchestrator import cli, fmu_cache
from orchestrator.scene import SCHEMA, SceneError, load_scene

REPO = Path(__file__).resolve().parents[1]
ELEMENTS = 2
COMPILE_NOTICE = re.compile(r"^boomsim: compiling the [\w -]+ kernel, once per machine: ~\d+ s$")
SHORT = ["--set", f"boom.elements={ELEMENTS}", "--set", "run.end_time=0.08", "--quiet"]   # 2 steps of 0.04 s


@pytest.fixture(scope="module")
def cache(shared_cache):
    """The four project FMUs for 2 elements, built (a failing build fails the module) and unpacked once."""
    fmu_cache.built_fmus(fmu_cache.BUILT_FMUS, ELEMENTS, shared_cache)
    return shared_cache


def boomsim(cache, *args, env=None, timeout=300, **kw):
    environment = dict(os.environ, PYTHONPATH=str(REPO), BOOMSIM_CACHE=str(cache))
    environment.update(env or {})
    return subprocess.run([sys.executable, "-m", "orchestrator", *map(str, args)], env=environment,
                          capture_output=True, text=True, timeout=timeout, **kw)


def one_line(proc, code, *needles):
    """The exit status is ``code`` and stderr is one line, without a traceback, containing every needle (besides
    the notice of a first-ever kernel compile, which a cold session JIT cache gives the first run: cli._notices)."""
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip() and not COMPILE_NOTICE.match(ln)]
    assert proc.returncode == code, (proc.returncode, proc.stderr[-3000:])
    assert "Traceback" not in proc.stderr, proc.stderr[-3000:]
    assert len(lines) == 1, proc.stderr[-3000:]
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])
    return lines[0]


@pytest.fixture(scope="module")
def good(cache, tmp_path_factory):
    """A completed short run of the default scene: its folder and the bytes of its two files."""
    out = tmp_path_factory.mktemp("good") / "run"
    proc = boomsim(cache, "run", "default", *SHORT, "--out", out)
    assert proc.returncode == 0, proc.stderr
    return {"dir": out, "csv": (out / "results.csv").read_bytes(), "json": (out / "run.json").read_bytes()}


def copy_of(good, tmp_path) -> Path:
    """A fresh copy of the good run's folder (each test damages its own)."""
    out = tmp_path / "run"
    shutil.copytree(good["dir"], out)
    return out


def intact(out: Path, good, name="results.csv", json_name="run.json"):
    assert (out / name).read_bytes() == good["csv"]
    assert (out / json_name).read_bytes() == good["json"]


# ------------------------------------------------------------------------------------------ 1. nothing lost
def test_rejected_value_leaves_the_earlier_results_untouched(cache, good, tmp_path):
    """`--set boom.initial_tip_deflection=1e308` into a folder with results: exit 2 naming the key; before, it
    truncated results.csv to its header. Now the scene check refuses it before anything runs."""
    out = copy_of(good, tmp_path)
    proc = boomsim(cache, "run", "default", *SHORT, "--set", "boom.initial_tip_deflection=1e308", "--out", out)
    one_line(proc, 2, "boom.initial_tip_deflection", "1e+308")
    intact(out, good)


def test_value_the_fmu_rejects_leaves_the_earlier_results_untouched(cache, good, tmp_path):
    """A value only the FMU can refuse (the steady spin start with the default 1 mm tip deflection, rejected at
    fmi2ExitInitializationMode): exit 2 naming the keys; --out is touched only after both FMUs are initialised."""
    out = copy_of(good, tmp_path)
    proc = boomsim(cache, "run", "default", *SHORT, "--set", "hub.spin_start=steady", "--out", out)
    one_line(proc, 2, "rejected the scene", "boom.initial_tip_deflection")
    intact(out, good)
    assert sorted(p.name for p in out.iterdir()) == sorted(p.name for p in good["dir"].iterdir())


def test_failure_mid_run_keeps_the_earlier_run_and_the_new_results(cache, good, tmp_path):
    """A structural work budget hit in the first step (solver.step_tolerance = 1e-12 m makes the adaptive steps
    collapse; 10100 attempts, ~12 s): exit 1, one line saying when and why and where the results are; the earlier completed run is
    kept as results.previous.csv / run.previous.json, the new one (its t = 0 row) as results.csv."""
    out = copy_of(good, tmp_path)
    proc = boomsim(cache, "run", "default", *SHORT, "--set", "solver.step_tolerance=1e-12", "--out", out)
    one_line(proc, 1, "structural FMU", "failed at t = 0 s", "Work budget: 10100 step attempts",
             f"results up to then kept in {out}", "results.previous.csv")
    intact(out, good, "results.previous.csv", "run.previous.json")
    rows = (out / "results.csv").read_text().splitlines()
    assert len(rows) == 2 and rows[1].startswith("0,")
    info = json.loads((out / "run.json").read_text())
    assert info["status"] == "failed" and "work budget" in info["error"]["message"]


def test_thermal_work_budget_ends_the_run_with_exit_1(cache, tmp_path):
    """A thermal do_step that would need more sub-steps than its budget (the largest accepted flux, 1e5 W/m2,
    with a 1e-9 K step tolerance): fmi2Discard, exit 1 naming the thermal FMU and the budget."""
    proc = boomsim(cache, "run", "default", *SHORT, "--set", "heating.solar_flux=1e5",
                   "--set", "solver.thermal_tolerance=1e-9", "--out", tmp_path / "t")
    one_line(proc, 1, "thermal FMU", "failed at t = 0 s", "stopped after 10100 sub-step attempts",
             "work budget")
    assert len((tmp_path / "t" / "results.csv").read_text().splitlines()) == 2


def test_a_second_run_into_a_locked_folder_exits_2(cache, good, tmp_path):
    """While a run holds the folder's lock, another run into it exits 2 naming the folder, and writes nothing."""
    out = copy_of(good, tmp_path)
    fd = os.open(out / ".boomsim-run.lock", os.O_RDWR | os.O_CREAT)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        proc = boomsim(cache, "run", "default", *SHORT, "--out", out)
    finally:
        os.close(fd)
    one_line(proc, 2, f"--out {out}", "another boomsim run is writing into this folder")
    intact(out, good)


def test_two_runs_started_together_do_not_mix_their_rows(cache, tmp_path):
    """Two real runs into one folder (before: both exit 0 and the CSV mixes rows of different lengths). The
    second, started while the first is running, exits 2; the first, then stopped by SIGTERM (so that it cannot
    end before the second has tried the lock, however fast the machine), leaves a consistent CSV."""
    out = tmp_path / "both"
    env = dict(os.environ, PYTHONPATH=str(REPO), BOOMSIM_CACHE=str(cache))
    first = subprocess.Popen([sys.executable, "-m", "orchestrator", "run", "default", "--set",
                              f"boom.elements={ELEMENTS}", "--set", "run.end_time=1000", "--quiet", "--out", str(out)],
                             env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.time() + 120
        while time.time() < deadline and first.poll() is None:
            if (out / "results.csv").is_file() and len((out / "results.csv").read_bytes().splitlines()) >= 3:
                break
            time.sleep(0.05)
        assert first.poll() is None, "the first run ended before the second could start: lengthen it"
        second = boomsim(cache, "run", "default", *SHORT, "--out", out)
        assert first.poll() is None, "the first run ended before the second returned"
    finally:
        first.send_signal(signal.SIGTERM)
        _, err = first.communicate(timeout=300)
    one_line(second, 2, "another boomsim run is writing into this folder")
    assert first.returncode == 130, err
    import csv
    with open(out / "results.csv", newline="") as f:
        rows = list(csv.reader(f))
    assert len(rows) > 3 and len({len(row) for row in rows}) == 1
    assert json.loads((out / "run.json").read_text())["status"] == "interrupted"


def test_export_refuses_a_folder_that_holds_files_unless_forced(cache, tmp_path):
    out = tmp_path / "ex"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    proc = boomsim(cache, "export", "default", "--set", f"boom.elements={ELEMENTS}", "--out", out)
    one_line(proc, 2, f"--out {out}", "not empty", "--force")
    assert sorted(p.name for p in out.iterdir()) == ["keep.txt"]
    proc = boomsim(cache, "export", "default", "--set", f"boom.elements={ELEMENTS}", "--out", out, "--force")
    assert proc.returncode == 0, proc.stderr
    assert (out / "default.ssp").is_file() and (out / "keep.txt").read_text() == "mine"


# ------------------------------------------------------------------------------------------- 2. no crash
def test_fmu_without_its_python_module_is_refused_not_a_segfault(cache, tmp_path):
    """A thermal FMU whose slave module is missing made pythonfmu's fmi2Instantiate crash the process
    (segmentation fault, empty stderr). Now: exit 2, one line naming heating.fmu, the file and the module."""
    src = fmu_cache.built_fmus(["BoomThermal"], ELEMENTS, cache)["BoomThermal"]
    broken = tmp_path / "NoModule.fmu"
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(broken, "w") as zout:
        for item in zin.infolist():
            if item.filename != "resources/boom_thermal_fmu.py":
                zout.writestr(item, zin.read(item))
    proc = boomsim(cache, "run", "default", *SHORT, "--set", f"heating.fmu={broken}", "--out", tmp_path / "o")
    one_line(proc, 2, "heating.fmu", str(broken), "boom_thermal_fmu", "missing")
    assert not (tmp_path / "o").exists()


def test_fmu_whose_module_fails_to_import_is_one_line(cache, tmp_path):
    """A slave module that raises on import: fmi2Instantiate returns NULL; exit 2 naming the FMU and the cause,
    and no fmi2Terminate on the NULL instance (that was the segmentation fault)."""
    src = fmu_cache.built_fmus(["BoomThermal"], ELEMENTS, cache)["BoomThermal"]
    broken = tmp_path / "BadImport.fmu"
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(broken, "w") as zout:
        for item in zin.infolist():
            data = zin.read(item)
            if item.filename == "resources/boom_thermal_fmu.py":
                data = b"import no_such_module_boomsim\n" + data
            zout.writestr(item, data)
    proc = boomsim(cache, "run", "default", *SHORT, "--set", f"heating.fmu={broken}", "--out", tmp_path / "o")
    one_line(proc, 2, "thermal FMU BadImport.fmu cannot be instantiated", "no_such_module_boomsim")


def test_damaged_cache_entry_is_unpacked_again(cache, tmp_path):
    """A file deleted from (or cut short in) the unpacked cache of an FMU: detected (size and CRC-32 against the
    zip) and unpacked again; the run succeeds."""
    src = fmu_cache.built_fmus(["BoomThermal"], ELEMENTS, cache)["BoomThermal"]
    entry = fmu_cache.unpacked(src, cache)
    (entry / "resources" / "boom_thermal_fmu.py").unlink()
    support = entry / "resources" / "boom_thermal_fmu_support.py"
    support.write_bytes(support.read_bytes()[:100])
    proc = boomsim(cache, "run", "default", *SHORT, "--out", tmp_path / "o")
    assert proc.returncode == 0, proc.stderr
    assert (entry / "resources" / "boom_thermal_fmu.py").is_file()
    assert fmu_cache._intact(entry, src)


def test_damaged_cached_build_is_built_again(cache, tmp_path):
    """A cached .fmu cut short (a full disk while it was copied, an editor): rebuilt, and the run succeeds."""
    path = fmu_cache.built_fmus(["BoomThermal"], ELEMENTS, cache)["BoomThermal"]
    path.write_bytes(path.read_bytes()[:1000])
    proc = boomsim(cache, "run", "default", *SHORT, "--out", tmp_path / "o")
    assert proc.returncode == 0, proc.stderr
    assert zipfile.is_zipfile(path)


# ------------------------------------------------------------------------------------------- 3. no hang
@pytest.mark.parametrize("overrides, needles", [
    (["heating.solar_flux=1e9"], ("heating.solar_flux must be in [0, 100000]",)),
    (["hub.mass=1e-12"], ("hub.mass must be >= 1 kg", "1e-12")),
    (["boom.elements=100000"], ("boom.elements must be in [1, 200]", "100000")),
    (["run.communication_step=1e-9"], ("run.communication_step", "1e+11 communication steps", "10000000")),
    (["run.end_time=1e308"], ("run.end_time", "inf communication steps")),
    (["run.end_time=4000", "run.communication_step=4000", "solver.time_step=0.01"],
     ("run.communication_step = 4000.0 s needs more than 100000 steps of solver.time_step = 0.01 s",)),
])
def test_values_that_hung_are_refused_up_front(tmp_path, capsys, monkeypatch, overrides, needles):
    """Each of these ran for minutes, built for minutes, or ended in a MemoryError or an OverflowError
    traceback. Refused by the scene check (in-process: no FMU is involved, and an exception would fail the
    test), exit 2, one line, nothing written."""
    monkeypatch.setenv("BOOMSIM_CACHE", str(tmp_path / "unused-cache"))
    args = ["run", "default", "--quiet", "--out", str(tmp_path / "o")]
    for item in overrides:
        args += ["--set", item]
    assert cli.main(args) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    for needle in needles:
        assert needle in err, (needle, err)
    assert not (tmp_path / "o").exists() and not (tmp_path / "unused-cache").exists()


def test_physical_ranges_agree_between_the_fmus_and_the_scene():
    """The FMU catalogue's minimum/maximum and the scene SCHEMA accept and refuse the same values: both are read
    from fmus/parameters.toml (issue 15; tests/test_parameters.py walks the whole table)."""
    from fmus import fmu_support
    bounded = {n: p for n, p in fmu_support.CATALOGUE.items() if p.minimum is not None or p.maximum is not None}
    assert {"hub.mass", "heating.solar_flux", "boom.elements", "boom.poisson_ratio"} <= set(bounded)
    for name, p in bounded.items():
        section, key = name.split(".")
        check = SCHEMA[section][key].check
        for bound, outside, is_open in ((p.minimum, -1, p.row.min_open), (p.maximum, +1, p.row.max_open)):
            if bound is None:
                continue
            step = 1 if isinstance(p.default, int) else max(1e-9, abs(bound) * 1e-9)
            assert check(type(p.default)(bound)) is not is_open, (name, bound)
            assert not check(type(p.default)(bound + outside * step)), (name, bound)
            assert check(type(p.default)(bound - outside * step)), (name, bound)


# ----------------------------------------------------------------------------- 5. bad input, bad environment
def test_binary_scene_file(cache, tmp_path):
    scene = tmp_path / "binary.toml"
    scene.write_bytes(b"\x89PNG\r\n\x1a\n\x00\x00\xff\xfe")
    one_line(boomsim(cache, "run", scene, "--out", tmp_path / "o"), 2, "binary.toml", "not a UTF-8 text file")


def test_scene_file_with_a_byte_order_mark_runs(cache, tmp_path):
    """A UTF-8 byte-order mark (some editors write one) is accepted: before, 'not valid TOML (line 1, column 1)'."""
    scene = tmp_path / "bom.toml"
    scene.write_bytes(b"\xef\xbb\xbf[run]\nend_time = 0.08\n[boom]\nelements = 2\n")
    proc = boomsim(cache, "run", scene, "--quiet", "--out", tmp_path / "o")
    assert proc.returncode == 0, proc.stderr
    assert len((tmp_path / "o" / "results.csv").read_text().splitlines()) == 10   # header, t = 0, 8 x 0.01 s


def test_out_onto_an_existing_file(cache, tmp_path):
    target = tmp_path / "a_file"
    target.write_text("precious")
    one_line(boomsim(cache, "run", "default", *SHORT, "--out", target), 2, f"--out {target}", "is a file")
    assert target.read_text() == "precious"


def test_out_in_an_impossible_place(cache, tmp_path):
    (tmp_path / "file").write_text("x")
    where = tmp_path / "file" / "sub"
    one_line(boomsim(cache, "run", "default", *SHORT, "--out", where), 2, f"--out {where}",
             f"{tmp_path / 'file'} is a file, not a folder")


def test_unwritable_cache(cache, tmp_path):
    """BOOMSIM_CACHE under a file (the tests run as root, so a permission bit would not stop them)."""
    (tmp_path / "file").write_text("x")
    bad = tmp_path / "file" / "cache"
    proc = boomsim(cache, "run", "default", *SHORT, "--out", tmp_path / "o", env={"BOOMSIM_CACHE": str(bad)})
    one_line(proc, 2, f"BOOMSIM_CACHE {bad}", "cannot write there")
    assert not (tmp_path / "o").exists()


def test_full_disk_mid_run(cache, good, tmp_path):
    """A write that fails mid-run (RLIMIT_FSIZE, which Python turns into OSError EFBIG 'File too large' like a
    full disk's ENOSPC): exit 2, one line naming results.csv; the earlier completed run is kept aside."""
    out = copy_of(good, tmp_path)
    limit = 20000    # bytes: run.json (~8 kB) fits; results.csv (~500 B a row, 51 rows) does not

    def small_files():
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))
    proc = boomsim(cache, "run", "default", "--set", f"boom.elements={ELEMENTS}", "--set", "run.end_time=2",
                   "--quiet", "--out", out, preexec_fn=small_files)
    one_line(proc, 2, str(out / "results.csv"), "cannot write", "File too large")
    intact(out, good, "results.previous.csv", "run.previous.json")
    assert json.loads((out / "run.json").read_text())["status"] == "failed"


@pytest.mark.parametrize("content, needle", [
    (b"", "empty file"),
    (b"time,tip_deflection_z\n", "no complete row to plot"),
    (b"time,tip_defl", "no complete row to plot"),          # cut inside the header
    (b"time,tip_deflection_z\n0,abc\n", "line 2: not a row of numbers"),
    (b"\xff\xfe\x00", "not UTF-8 text"),
])
def test_plot_says_what_is_wrong_with_the_csv(tmp_path, capsys, content, needle):
    pytest.importorskip("matplotlib", reason="boomsim plot needs the optional matplotlib")
    (tmp_path / "results.csv").write_bytes(content)
    assert cli.main(["plot", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "results.csv" in err and needle in err, err


# --------------------------------------------------------------------------------- 6. the FMI state machine
FMI_MISUSE = r'''
from fmpy.fmi2 import fmi2LastSuccessfulTime
report = {}

def errors(h):
    return [m for s, m in h.messages if s >= 3]

# fmi2DoStep straight after fmi2Instantiate (no initialisation): before, fmi2OK
h = Host(THERMAL, "no_init")
report["step_before_init"] = {"status": expect_failure(h.fmu.doStep, 0.0, 0.01), "log": errors(h)}
# ... and the instance is still usable: initialise it and step
h.init()
h.fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=0.01)
report["after_refusal"] = h.get(["T0[2]"])

# fmi2SetupExperiment(startTime = 5) is honoured: fmi2DoStep(5, 0.01) works (before, it failed) ...
h5 = Host(THERMAL, "start5")
h5.fmu.setupExperiment(startTime=5.0)
h5.fmu.enterInitializationMode()
h5.fmu.exitInitializationMode()
h5.fmu.doStep(currentCommunicationPoint=5.0, communicationStepSize=0.01)
report["start5"] = {"T0": h5.get(h5.names("T0")), "last": h5.fmu.getRealStatus(fmi2LastSuccessfulTime)}
# ... and a step from the wrong time is refused, naming the state's time
report["wrong_time"] = {"status": expect_failure(h5.fmu.doStep, 0.0, 0.01), "log": errors(h5)}
# and gives the same temperatures as an experiment started at 0 (the kernel starts at the experiment start)
h0 = Host(THERMAL, "start0")
h0.init()
h0.fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=0.01)
report["start0"] = h0.get(h0.names("T0"))

# fmi2DoStep after fmi2Terminate: before, fmi2OK
h0.fmu.terminate()
report["step_after_terminate"] = {"status": expect_failure(h0.fmu.doStep, 0.01, 0.01), "log": errors(h0)}
report["terminate_twice"] = {"status": expect_failure(h0.fmu.terminate), "log": errors(h0)[-1:]}

# fmi2SetReal on an output: before, "'NoneType' object is not callable"
w = Host(THERMAL, "write_output")
vr = w.var["T0[1]"].valueReference
report["set_output"] = {"status": expect_failure(w.fmu.setReal, [vr], [300.0]), "log": errors(w)}
# an unknown value reference: before, "KeyError(999999)"
u = Host(THERMAL, "unknown_vr")
report["unknown_set"] = {"status": expect_failure(u.fmu.setReal, [999999], [1.0]), "log": errors(u)}
report["unknown_get"] = {"status": expect_failure(u.fmu.getReal, [999999]), "log": errors(u)[-1:]}
# the life-cycle calls out of order
e = Host(THERMAL, "order")
e.fmu.enterInitializationMode()
report["enter_twice"] = {"status": expect_failure(e.fmu.enterInitializationMode), "log": errors(e)}
report["setup_in_init"] = {"status": expect_failure(e.fmu.setupExperiment, None, 0.0), "log": errors(e)[-1:]}
x = Host(THERMAL, "exit_first")
report["exit_without_enter"] = {"status": expect_failure(x.fmu.exitInitializationMode), "log": errors(x)}
# a physically meaningless flux is refused by name
f = Host(THERMAL, "flux")
vr = f.var["heating.solar_flux"].valueReference
report["flux"] = {"status": expect_failure(f.fmu.setReal, [vr], [1e9]), "log": errors(f)}

# one fmi2DoStep of 1e6 s on the structural FMU: before, it did not return
s = Host(STRUCTURE, "long_step")
s.init()
t0 = time.perf_counter()
report["long_step"] = {"status": expect_failure(s.fmu.doStep, 0.0, 1.0e6), "log": errors(s),
                       "seconds": time.perf_counter() - t0,
                       "last": s.fmu.getRealStatus(fmi2LastSuccessfulTime)}
s.fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=0.01)    # still usable
report["after_long_step"] = s.get(["boom_length"])
print(json.dumps(report))
'''


def test_fmi_misuse_through_fmpy_low_level_calls(cache, tmp_path):
    import test_fmus
    paths = fmu_cache.built_fmus(["BoomStructure", "BoomThermal"], ELEMENTS, cache)
    code = (f"import time\nTHERMAL, STRUCTURE = {str(paths['BoomThermal'])!r}, {str(paths['BoomStructure'])!r}\n"
            + FMI_MISUSE)
    r = test_fmus.run_host(code, tmp_path, timeout=240)

    def refused(case, status, *needles):
        assert r[case]["status"] == status, (case, r[case])
        text = " | ".join(r[case]["log"])
        for needle in needles:
            assert needle in text, (case, needle, text)

    refused("step_before_init", 2, "fmi2DoStep", "not allowed in state instantiated")
    assert math.isfinite(r["after_refusal"][0])
    assert r["start5"]["last"] == 5.01
    assert r["start5"]["T0"] == r["start0"]          # same physics, shifted in time
    refused("wrong_time", 2, "currentCommunicationPoint = 0.0 s", "the FMU state is at t = 5.01 s")
    refused("step_after_terminate", 2, "fmi2DoStep", "not allowed in state terminated")
    refused("terminate_twice", 4, "fmi2Terminate is not allowed in state terminated")
    refused("set_output", 4, "fmi2SetReal: T0[1]", "is an output and cannot be set")
    refused("unknown_set", 4, "fmi2SetReal: value reference 999999 does not exist")
    refused("unknown_get", 4, "fmi2GetReal: value reference 999999 does not exist")
    refused("enter_twice", 4, "fmi2EnterInitializationMode is not allowed in state initializationMode")
    refused("setup_in_init", 4, "fmi2SetupExperiment is not allowed in state initializationMode")
    refused("exit_without_enter", 4, "fmi2ExitInitializationMode is not allowed in state instantiated")
    refused("flux", 4, "heating.solar_flux must be in [0, 100000], got 1000000000.0")   # = the scene's words
    refused("long_step", 2, "would need at least 100000000 steps of solver.time_step = 0.01 s",
            "state stays at t = 0 s")
    assert r["long_step"]["seconds"] < 5.0 and r["long_step"]["last"] == 0.0
    assert math.isfinite(r["after_long_step"][0])


def test_short_runs_need_no_list_of_steps():
    """The step schedule is streamed: the count and the iterator agree with the list for awkward cases, and a
    1e7-step schedule is counted without being built."""
    from orchestrator import master
    for end, h in ((1.0, 0.01), (0.1, 0.03), (100.0, 0.04), (1e-3, 1e-4), (2.5, 1.0 / 3.0)):
        listed = master._steps(end, h)
        streamed = list(master._iter_steps(end, h))
        assert [(t, dt) for t, dt, _ in streamed] == listed
        assert [t1 for _, _, t1 in streamed] == [t for t, _ in listed[1:]] + [end]
        assert master._step_count(end, h) == len(listed)
    assert master._step_count(1e5, 0.01) == 10_000_000


def test_schema_refuses_before_any_fmu_is_loaded():
    """The same limits without a process: load_scene raises SceneError naming the key."""
    with pytest.raises(SceneError, match=r"hub.mass must be >= 1 kg"):
        load_scene(REPO / "scenes" / "default.toml", ["hub.mass=0.5"])
    assert load_scene(REPO / "scenes" / "default.toml", ["hub.mass=1.0", "heating.solar_flux=1e5"])
