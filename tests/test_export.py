"""``boomsim export``: SSP 1.0 package and OSP system structure of a scene, checked by schema and by libcosim.

Problem: ``scenes/default.toml`` (free hub at 3 rpm, deployment, beta = 80 deg, coupled heating) with
``boom.elements = 2``, ``run.end_time = 0.5`` s, ``run.communication_step = 0.01`` s, and two non-default
values (``boom.tip_mass = 2.0`` kg, ``heating.solar_flux = 1400`` W/m2) so that a parameter binding that did
not reach an FMU would show.

Expected:
- the ``SystemStructure.ssd`` validates against the normative SSP 1.0 XSD (shipped by fmpy 0.3.32, identical
  to pyssp-standard 0.9.1's), and a deliberately broken copy does not (the validator discriminates);
- it declares every exchanged variable: for n = 2, 9 temperatures T0/T1/T2[1..3] thermal -> structure and
  9 rz[k,i] + boom_length + boom_length_rate structure -> thermal, 20 connections;
- libcosim, loading ``OspSystemStructure.xml`` and the ``.ssp``, has the exported parameter values and gives
  the tip deflection of ``boomsim run`` with ``run.coupling = "jacobi"`` (libcosim's fixed-step algorithm is
  Jacobi: same FMUs, inputs and call order), to 1e-9 m over the 50 steps.  The only difference in arithmetic
  is the communication-point time (integer ns in libcosim vs n * H); see tests/test_libcosim.py.
  Discrimination: the orchestrator's Gauss-Seidel run differs from its Jacobi run by more than 1e-9 m.

Every FMU runs in a child process (`orchestrator.check.run_child`, which leaves with os._exit; docs/fmus.md).
"""
from __future__ import annotations

import zipfile
from pathlib import Path

import pytest

pytest.importorskip("fmpy")
pytest.importorskip("pythonfmu")

from orchestrator import cli                                  # noqa: E402
from orchestrator.check import run_child, scene_spec          # noqa: E402
from orchestrator.errors import InterfaceError                # noqa: E402
from orchestrator.export import OSP_FILE, SSD_FILE, export, validate_ssd   # noqa: E402
from orchestrator.scene import load_scene                     # noqa: E402

REPO = Path(__file__).resolve().parents[1]
ELEMENTS = 2
STEPS = 50                   # run.end_time / H
H = 0.01                     # s
TIP_TOL = 1e-9               # m, the acceptance tolerance (deflections are ~1e-3 m)
OVERRIDES = [f"boom.elements={ELEMENTS}", f"run.end_time={STEPS * H}", f"run.communication_step={H}",
             "run.coupling=jacobi", "run.input_hold=constant", "boom.tip_mass=2.0", "heating.solar_flux=1400.0"]


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("cache")


@pytest.fixture(scope="module")
def exported(tmp_path_factory, cache):
    scene = load_scene(REPO / "scenes" / "default.toml", OVERRIDES)
    return scene, export(scene, tmp_path_factory.mktemp("export"), cache=cache)


def test_ssd_validates_and_lists_every_connection(exported, tmp_path):
    """Schema validity, a negative control, and the 20 connections / start values (module docstring)."""
    scene, ex = exported
    assert validate_ssd(ex.ssp) == []
    with zipfile.ZipFile(ex.ssp) as zf:
        names = set(zf.namelist())
        ssd = zf.read(SSD_FILE).decode()
    assert names == {SSD_FILE, "resources/BoomStructure.fmu", "resources/BoomThermal.fmu"}
    # negative control: a Connection without its required endConnector attribute must be rejected
    broken = tmp_path / "broken.ssp"
    with zipfile.ZipFile(broken, "w") as zf:
        zf.writestr(SSD_FILE, ssd.replace(' endConnector="T0[1]"', "", 1))
    assert validate_ssd(broken), "the validator must reject a Connection without endConnector"

    nodes = ELEMENTS + 1
    temps = {f"T{j}[{k}]" for j in range(3) for k in range(1, nodes + 1)}
    rz = {f"rz[{k},{i}]" for k in range(1, nodes + 1) for i in range(1, 4)}
    t_to_s = {out for a, out, b, inp in ex.connections if (a, b) == ("thermal", "structural") and out == inp}
    s_to_t = {out for a, out, b, inp in ex.connections if (a, b) == ("structural", "thermal") and out == inp}
    assert len(ex.connections) == 20 and t_to_s == temps and s_to_t == rz | {"boom_length", "boom_length_rate"}
    from fmpy.ssp.ssd import read_ssd
    sys_ = read_ssd(str(ex.ssp)).system
    assert len(sys_.connections) == 20
    assert ex.start_values["structural"]["boom.tip_mass"] == 2.0
    assert ex.start_values["thermal"]["heating.solar_flux"] == 1400.0
    assert 'name="boom.tip_mass">' in ssd and '<ssv:Real value="2.0" />' in ssd
    osp = ex.osp.read_text()
    assert ex.osp.name == OSP_FILE and "<BaseStepSize>0.01</BaseStepSize>" in osp and "<EndTime>0.5</EndTime>" in osp
    assert osp.count("<VariableConnection>") == 20
    assert all(p.parent == ex.osp.parent and p.is_file() for p in ex.fmus.values())


@pytest.mark.integration
def test_libcosim_runs_the_export_like_boomsim_run_jacobi(exported, cache):
    """OSP file and SSP package in libcosim vs the orchestrator's Jacobi run: tip deflection to 1e-9 m
    (module docstring), libcosim's parameter values equal the exported ones exactly, 50 steps of 1e7 ns."""
    pytest.importorskip("libcosimpy")
    scene, ex = exported
    cols = ["tip_deflection_z"]
    jac = run_child("orchestrator", {"scene": scene_spec(scene), "columns": cols, "cache": str(cache)})
    gs = run_child("orchestrator", {"scene": scene_spec(scene.with_overrides(["run.coupling=gauss-seidel"])),
                                    "columns": cols, "cache": str(cache)})
    ref = jac["columns"]["tip_deflection_z"][1:]
    gap = max(abs(a - b) for a, b in zip(gs["columns"]["tip_deflection_z"][1:], ref))
    read = [["structural", "tip_deflection_z"], ["structural", "boom.tip_mass"], ["thermal", "heating.solar_flux"],
            ["thermal", "heating.incidence_deg"], ["structural", "hub.spin_rate_rpm"]]
    errs = {}
    for kind, path in (("osp", ex.osp), ("ssp", ex.ssp)):
        lc = run_child("libcosim", {"kind": kind, "path": str(path), "steps": STEPS, "read": read,
                                    "read_integer": [["structural", "boom.elements"]]})
        v = lc["values"]
        assert lc["time_ns"] == [n * 10_000_000 for n in range(1, STEPS + 1)], kind   # BaseStepSize / annotation
        assert v["structural.boom.tip_mass"][-1] == 2.0 and v["thermal.heating.solar_flux"][-1] == 1400.0, kind
        assert v["thermal.heating.incidence_deg"][-1] == 80.0 and v["structural.hub.spin_rate_rpm"][-1] == 3.0, kind
        assert v["structural.boom.elements"][-1] == ELEMENTS, kind
        errs[kind] = max(abs(a - b) for a, b in zip(v["structural.tip_deflection_z"], ref))
    print(f"max |libcosim - jacobi| tip_deflection_z: {errs}; |gauss-seidel - jacobi| = {gap:.3e} m")
    assert errs["osp"] <= TIP_TOL and errs["ssp"] <= TIP_TOL, errs
    assert gap > TIP_TOL, f"Jacobi and Gauss-Seidel differ by only {gap:.3e} m: the comparison cannot resolve the scheme"


def test_cli_export_writes_both_files_and_rejects_bad_input(tmp_path, cache, monkeypatch, capsys):
    """``boomsim export`` exit 0 with both files; bad input (an unknown key, a mismatched FMU) exit 2 with
    one line naming the key or variable, and nothing written."""
    monkeypatch.setenv("BOOMSIM_CACHE", str(cache))
    out = tmp_path / "ex"
    assert cli.main(["export", "default", "--set", f"boom.elements={ELEMENTS}", "--out", str(out)]) == 0
    assert (out / "default.ssp").is_file() and (out / OSP_FILE).is_file()
    assert validate_ssd(out / "default.ssp") == []
    assert cli.main(["export", "default", "--set", "boom.tip_mas=2", "--out", str(tmp_path / "bad")]) == 2
    assert "boom.tip_mas" in capsys.readouterr().err
    # the 2-element structure with a thermal FMU built for 5 nodes: InterfaceError naming the variable
    from orchestrator import fmu_cache
    th4 = fmu_cache.built_fmus(["BoomThermal"], 4, cache)["BoomThermal"]
    with pytest.raises(InterfaceError, match=r"T0\[5\]|T\d\[[45]\]"):
        export(load_scene(REPO / "scenes" / "default.toml", [f"boom.elements={ELEMENTS}", f"heating.fmu={th4}"]),
               tmp_path / "mismatch", cache=cache)
    assert not (tmp_path / "mismatch").exists()
