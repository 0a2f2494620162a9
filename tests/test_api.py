"""`orchestrator.simulate`, the Python entry point (issue 15, item 4).

A short run of the project FMUs (heated cantilever, 2 elements, 0.2 s in steps of 0.05 s) through the API,
checked against the same run through ``boomsim run`` (expected: the same numbers, since both call
`orchestrator.master.run` on the same scene; results.csv holds them to 17 significant digits); and bad
keys, which must raise the InputError whose text the command line prints.
"""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from orchestrator import cli, simulate
from orchestrator.api import resolve_scene
from orchestrator.errors import InputError
from orchestrator.results import Results
from orchestrator.scene import load_scene

pytestmark = pytest.mark.usefixtures("private_cache")    # BOOMSIM_CACHE: the module's cache (conftest)

REPO = Path(__file__).resolve().parents[1]
SCENE = "heated_cantilever"                               # a shipped scene, by name
SHORT = {"boom.elements": 2, "run.end_time": 0.2, "run.communication_step": 0.05}
SHORT_KW = {k.replace(".", "__"): v for k, v in SHORT.items()}


@pytest.fixture(scope="module")
def short_run(shared_cache, tmp_path_factory):
    """One API run in memory, started from an empty working folder (to see that nothing is written)."""
    cwd = tmp_path_factory.mktemp("cwd")
    old, env = os.getcwd(), os.environ.get("BOOMSIM_CACHE")
    os.environ["BOOMSIM_CACHE"] = str(shared_cache)
    os.chdir(cwd)
    try:
        res = simulate(SCENE, heating__incidence_deg=60, **SHORT_KW)
    finally:
        os.chdir(old)
        if env is None:
            del os.environ["BOOMSIM_CACHE"]
        else:
            os.environ["BOOMSIM_CACHE"] = env
    return res, cwd


def test_simulate_returns_columns_by_name_and_writes_nothing(short_run):
    res, cwd = short_run
    assert isinstance(res, Results) and res.status == "completed"
    assert list(cwd.iterdir()) == []                                   # out=None: no file anywhere here
    assert res.out_dir is None
    t = res["time"]
    assert isinstance(t, np.ndarray) and t[0] == 0.0 and t[-1] == pytest.approx(0.2, abs=1e-12)
    assert len(t) == 5                                                 # 0, 0.05, ..., 0.2
    for col in ("tip_deflection_z", "T1[3]", "boom_length"):          # 2 elements: nodes 1..3
        assert res[col].shape == t.shape and np.all(np.isfinite(res[col]))
    assert res.info["scene"]["values"]["heating"]["incidence_deg"] == 60.0
    assert res.info["scene"]["values"]["boom"]["elements"] == 2


def test_simulate_is_the_run_the_cli_makes(short_run, shared_cache, tmp_path):
    """The same scene and overrides through ``boomsim run``: the same columns and numbers."""
    res, _ = short_run
    out = tmp_path / "cli"
    args = ["--set", "heating.incidence_deg=60"] + [a for k, v in SHORT.items() for a in ("--set", f"{k}={v}")]
    env = dict(os.environ, BOOMSIM_CACHE=str(shared_cache), PYTHONPATH=str(REPO))
    proc = subprocess.run([sys.executable, "-m", "orchestrator", "run", SCENE, *args, "--out", str(out), "--quiet"],
                          env=env, capture_output=True, text=True, timeout=300, cwd=REPO)
    assert proc.returncode == 0, proc.stderr
    disk = Results.load(out)
    assert disk.columns == res.columns
    np.testing.assert_array_equal(disk.data, res.data)


def test_out_writes_the_run_folder(shared_cache, tmp_path):
    """``out=`` streams results.csv and run.json there; a dict of overrides is the same as keywords."""
    res = simulate(SCENE, {"heating.incidence_deg": 80.0}, out=tmp_path / "run", **SHORT_KW)
    assert (tmp_path / "run" / "results.csv").is_file() and (tmp_path / "run" / "run.json").is_file()
    back = Results.load(tmp_path / "run")
    assert back.columns == res.columns and back.status == "completed"
    np.testing.assert_array_equal(back.data, res.data)


def test_to_pandas(short_run):
    pd = pytest.importorskip("pandas")
    res, _ = short_run
    df = res.to_pandas()
    assert isinstance(df, pd.DataFrame) and list(df.columns) == res.columns and len(df) == len(res.time)
    np.testing.assert_array_equal(df["tip_deflection_z"].to_numpy(), res["tip_deflection_z"])


def test_scene_forms_agree():
    """A shipped name, a path and a Scene; a dict, (key, value) pairs, "k=v" strings and keywords."""
    path = REPO / "scenes" / f"{SCENE}.toml"
    ref = load_scene(path, [(k, v) for k, v in SHORT.items()])
    forms = [resolve_scene(SCENE, SHORT), resolve_scene(path, list(SHORT.items())),
             resolve_scene(load_scene(path), [f"{k}={v}" for k, v in SHORT.items()]),
             resolve_scene(SCENE, **SHORT_KW), resolve_scene(SCENE, {"boom.elements": 2}, run__end_time=0.2,
                                                            run__communication_step=0.05)]
    for s in forms:
        assert s.sections() == ref.sections() and s.explicit == ref.explicit


def _cli_error(capsys, *sets) -> str:
    rc = cli.main(["run", SCENE, *[a for s in sets for a in ("--set", s)]])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and err.startswith("boomsim: error: ")
    return err.removeprefix("boomsim: error: ")


@pytest.mark.parametrize("setting, keyword", [
    ("heating.incidense_deg=60", {"heating__incidense_deg": 60}),      # unknown key (did you mean)
    ("heat.incidence_deg=60", {"heat__incidence_deg": 60}),            # unknown section
    ("boom.elements=0", {"boom__elements": 0}),                        # outside its range
    ("boom.elements=2.5", {"boom__elements": 2.5}),                    # wrong type
    ("run.coupling=implicit", {"run__coupling": "implicit"}),          # not one of the choices
])
def test_bad_keys_raise_the_cli_error(capsys, setting, keyword):
    expected = _cli_error(capsys, setting)
    with pytest.raises(InputError) as exc:
        simulate(SCENE, **keyword)
    assert " ".join(str(exc.value).split()) == expected


def test_bad_calls_name_the_problem(tmp_path):
    with pytest.raises(InputError, match=r"keyword 'elements' is not SECTION__KEY"):
        simulate(SCENE, elements=2)
    with pytest.raises(InputError, match=r"boom\.elements is given more than once"):
        simulate(SCENE, {"boom.elements": 2}, boom__elements=4)
    with pytest.raises(InputError, match=r"cannot read scene"):
        simulate(tmp_path / "missing.toml")
    with pytest.raises(InputError, match=r"scene must be a Scene"):
        simulate(42)
