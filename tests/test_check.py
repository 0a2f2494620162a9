"""``boomsim check``: FMU validation, interface differences by variable name, orchestrator vs libcosim.

- The default scene with ``boom.elements = 2`` passes: both FMUs validate with zero fmpy messages, the
  interface fits, and 10 Jacobi steps of 0.01 s give the same tip deflection in the orchestrator and in
  libcosim (expected: round-off only, tests/test_export.py; tolerance 1e-9 m, `check.AGREEMENT_TOL`).
  Exit 0.
- The same scene with ``heating.fmu`` = a toy thermal FMU (pythonfmu, built here with a module name unique
  to its source, tests/test_master.py) that lacks ``T2[3]``: the check names ``T2[3]`` and exits 1; the
  same toy without the omission has no interface difference (control: ``T2[3]`` is the only cause).
- A toy declaring ``T1[2]`` as an input instead of an output and ``rz[1,1]`` as Integer: both listed, by
  variable name, in one report (a run would stop at the first).
- Bad input exits 2 with one line naming the key.
"""
from __future__ import annotations

import re
from pathlib import Path

import pytest

pytest.importorskip("fmpy")
pytest.importorskip("pythonfmu")

import test_master as toy                          # noqa: E402  (toy FMU builder, same folder)
from orchestrator import check, cli, master        # noqa: E402
from orchestrator.scene import default_scene       # noqa: E402

ELEMENTS = 2


pytestmark = pytest.mark.usefixtures("private_cache")    # BOOMSIM_CACHE: the module's cache (conftest)


@pytest.mark.integration
def test_check_passes_on_the_default_scene(capsys):
    """Exit 0; the printed tip difference is <= 1e-9 m (module docstring)."""
    pytest.importorskip("libcosimpy")
    status = cli.main(["check", "default", "--set", f"boom.elements={ELEMENTS}"])
    out = capsys.readouterr().out
    print(out)
    assert status == 0, out
    assert "validate structural FMU BoomStructure.fmu: ok" in out and "validate thermal FMU BoomThermal.fmu: ok" in out
    assert "interface: ok" in out
    m = re.search(r"max \|d tip_deflection_z\| = (\S+) m, ok", out)
    assert m and float(m.group(1)) <= check.AGREEMENT_TOL, out
    assert out.strip().endswith("check: passed")


def test_check_names_the_missing_variable_of_a_swapped_thermal_fmu(tmp_path, capsys):
    """Toy thermal FMU without T2[3]: exit 1, the one interface difference names T2[3]; the complete toy
    (control) fits."""
    bad = toy.build_toy(tmp_path, "thermal", nodes=ELEMENTS + 1, skip={"T2[3]"})
    status = cli.main(["check", "default", "--set", f"boom.elements={ELEMENTS}", "--set", f"heating.fmu={bad}"])
    out = capsys.readouterr().out
    print(out)
    assert status == 1, out
    rows = out.splitlines()
    start = next(i for i, ln in enumerate(rows) if ln.startswith("interface"))
    lines = [ln.strip() for ln in rows[start + 1:] if ln.startswith("    ")]
    lines = lines[:next((i for i, ln in enumerate(rows[start + 1:]) if not ln.startswith("    ")), len(lines))]
    assert len(lines) == 1 and "T2[3]: missing, needed as output" in lines[0], out
    # the toy declares no ModelStructure/InitialUnknowns: fmpy rightly reports that too
    assert re.search(r"validate thermal FMU BoomToyThermal\w+\.fmu: \d+ message", out), out
    assert "interface (replaced: heating.fmu = " in out and "run: skipped" in out
    assert out.strip().endswith("check: FAILED")

    good = toy.build_toy(tmp_path, "thermal", nodes=ELEMENTS + 1)
    scene = default_scene().with_overrides([("boom.elements", ELEMENTS), ("heating.fmu", str(good))])
    fmus = master.resolve_fmus(scene)
    parts = {r: master.Participant(r, p, k) for r, (p, k) in fmus.items()}
    assert check.interface_differences(scene, parts) == []


def test_interface_lists_every_difference_by_name(tmp_path):
    """Two faults in one toy (wrong causality of T1[2], Integer rz[1,1]): both reported, each by name;
    the master's own plan_connections stops at the first."""
    bad = toy.build_toy(tmp_path, "thermal", nodes=ELEMENTS + 1, causality={"T1[2]": "input"},
                        types={"rz[1,1]": "Integer"})
    scene = default_scene().with_overrides([("boom.elements", ELEMENTS), ("heating.fmu", str(bad))])
    fmus = master.resolve_fmus(scene)
    parts = {r: master.Participant(r, Path(p), k) for r, (p, k) in fmus.items()}
    diffs = check.interface_differences(scene, parts)
    assert len(diffs) == 2, diffs
    assert "T1[2]: causality 'input', expected 'output'" in diffs[0]
    assert "rz[1,1]: type Integer, expected Real" in diffs[1]
    with pytest.raises(master.InterfaceError):
        master.plan_connections(scene, parts)


def test_check_bad_input_exits_2(capsys):
    """Unknown key, impossible value, --steps 0: exit 2 with one line naming the key (no FMU is run)."""
    assert cli.main(["check", "default", "--set", "boom.elemnts=2"]) == 2
    assert "boom.elemnts" in capsys.readouterr().err
    assert cli.main(["check", "default", "--set", "boom.radius=-1"]) == 2
    assert "boom.radius" in capsys.readouterr().err
    assert cli.main(["check", "default", "--set", f"boom.elements={ELEMENTS}", "--steps", "0"]) == 2
    assert "--steps" in capsys.readouterr().err
