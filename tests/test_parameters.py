"""The one table of parameters, fmus/parameters.toml (issue 15), walked row by row.

Every row's default is inside its own range; every parameter of every built FMU has a row (and the row names
exactly the FMUs that declare it, with unit, min and max in the modelDescription); every scene key reaches its
kernel field (set through the scene as ``--set`` strings, sent to the FMU by ``Scene.start_values`` against the
built FMUs' modelDescriptions, set through the FMU's fmi2Set* entry points, read back from the FMU and from the
kernel config it builds); every range is refused at the scene and at the FMU in the same words, naming the key.
``boom.poisson_ratio = -0.2`` is decided the same way at both (accepted: -1 < nu < 0.5 is the range of an
isotropic elastic material, see its row) and a run with it goes through the CLI.
"""
from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
from fmpy import read_model_description

from fmus import fmu_support, parameter_table
from fmus.structural.boom_structure_fmu import BoomStructureFmu
from fmus.thermal.boom_thermal_fmu import BoomThermalFmu
from fmus.thermal.boom_thermal_prescribed_fmu import BoomThermalPrescribedFmu
from fmus.thermal.boom_thermal_quasisteady_fmu import BoomThermalQuasiSteadyFmu
from orchestrator import cli, fmu_cache
from orchestrator.scene import SCHEMA, SceneError, default_scene

REPO = Path(__file__).resolve().parents[1]
ROWS = parameter_table.ROWS
ELEMENTS = 2
CLASSES = {c.MODEL_NAME: c for c in (BoomStructureFmu, BoomThermalFmu, BoomThermalQuasiSteadyFmu,
                                     BoomThermalPrescribedFmu)}


@pytest.fixture(scope="module")
def built(shared_cache):
    return fmu_cache.built_fmus(list(CLASSES), ELEMENTS, shared_cache)


@pytest.fixture(scope="module")
def descriptions(built):
    return {name: read_model_description(str(path)) for name, path in built.items()}


def _instance(model: str):
    return CLASSES[model](instance_name="t", resources=None, elements=ELEMENTS)


def _fmi_set(fmu, md, name, value):
    """Set one variable through the FMU's fmi2Set* entry point, by its value reference in the modelDescription."""
    var = next(v for v in md.modelVariables if v.name == name)
    setter = {"Real": fmu.set_real, "Integer": fmu.set_integer, "Boolean": fmu.set_boolean,
              "String": fmu.set_string}[var.type]
    setter([var.valueReference], [value])


def test_every_row_has_a_default_inside_its_own_range():
    assert len(ROWS) == 47
    for key, row in ROWS.items():
        assert isinstance(row.default, row.python_type) and not (row.type != "bool" and isinstance(row.default,
                                                                                                    bool)), key
        assert row.admits(row.default) and row.problem(row.default) is None, key
        if row.choices:
            assert row.type == "str" and row.default in row.choices, key
        if row.minimum is not None and row.maximum is not None:
            assert row.minimum < row.maximum, key
        assert row.fields and set(row.fields) <= set(CLASSES), key
        assert row.convert is None or row.convert in fmu_support.CONVERSIONS, key
        assert row.description, key
        section, name = key.split(".")
        assert SCHEMA[section][name].default == row.default, key     # the scene reads the same row
    # the scene keeps only the keys the master alone owns
    own = {f"{s}.{k}" for s, keys in SCHEMA.items() for k in keys} - set(ROWS)
    assert own == {f"run.{k}" for k in SCHEMA["run"]} | {"boom.fmu", "heating.fmu"}


def test_every_fmu_parameter_has_a_row(descriptions):
    """Both ways: every parameter of every built FMU is a row that names that FMU, and every FMU a row names
    declares it; Reals carry the row's unit, min, max and nominal (Integers min and max), and every unit is
    declared in <UnitDefinitions>."""
    declared = {}
    for model, md in descriptions.items():
        units = {u.name for u in md.unitDefinitions}
        for v in md.modelVariables:
            if v.type == "Real" and v.unit:
                assert v.unit in units, (model, v.name, v.unit)
            if v.causality != "parameter":
                continue
            assert v.name in ROWS, (model, v.name)
            row = ROWS[v.name]
            declared.setdefault(v.name, set()).add(model)
            assert v.type == parameter_table.FMI_TYPES[row.type], (model, v.name)
            if v.type == "Real":
                assert (v.unit or "-") == row.unit, (model, v.name, v.unit)
                assert (None if v.nominal is None else float(v.nominal)) == row.nominal, (model, v.name)
            if v.type in ("Real", "Integer"):
                for got, want in ((v.min, row.minimum), (v.max, row.maximum)):
                    assert (None if got is None else float(got)) == want, (model, v.name, got, want)
    assert declared == {key: set(row.fields) for key, row in ROWS.items()}


def _other_value(row):
    """An admissible value different from the default, consistent with the kernels' cross-field rules."""
    if row.key == "boom.elements":
        return ELEMENTS                                     # the build's count (the default is 10)
    if row.type == "bool":
        return not row.default
    if row.type == "str":
        return next(c for c in row.choices if c != row.default)
    if row.type == "int":
        return row.default + 1
    if row.key == "boom.initial_tip_deflection":
        return 0.0                                          # hub.spin_start = "steady" (the other choice) needs it
    value = 1.0 if row.default == 0.0 else row.default * 1.01
    assert row.admits(value) and value != row.default, row.key
    return value


def test_every_scene_key_reaches_its_kernel_field(descriptions):
    """All rows at once at a non-default value, as ``--set`` strings: the scene accepts them, start_values sends
    each to the FMUs whose modelDescription declares it, the FMU takes it through fmi2Set*, reports it back
    (its parameter value) and passes it, converted, to the kernel config field its row names."""
    values = {key: _other_value(row) for key, row in ROWS.items()}
    literal = {True: "true", False: "false"}
    overrides = [f"{k}={literal[v] if isinstance(v, bool) else repr(v)}" for k, v in values.items()]
    scene = default_scene().with_overrides(overrides)
    reached = set()
    for thermal in ("BoomThermal", "BoomThermalQuasiSteady", "BoomThermalPrescribed"):
        roles = {"structural": "BoomStructure", "thermal": thermal}
        starts = scene.start_values({role: descriptions[m] for role, m in roles.items()})
        for role, model in roles.items():
            fmu, md = _instance(model), descriptions[model]
            for name, value in starts[role].items():
                if name in ROWS:
                    _fmi_set(fmu, md, name, value)
            config = fmu.CONFIG_TYPE(**fmu.config_kwargs(dict(fmu._par)))     # what _make_model builds
            for key, row in ROWS.items():
                if model not in row.fields:
                    continue
                assert fmu._par[key] == values[key], (model, key)
                convert = fmu_support.CONVERSIONS[row.convert] if row.convert else (lambda v: v)
                assert getattr(config, row.fields[model]) == convert(values[key]), (model, key)
                assert getattr(config, row.fields[model]) != convert(row.default) or key == "boom.elements", key
                reached.add((key, model))
    assert reached == {(key, model) for key, row in ROWS.items() for model in row.fields}


def _refused_values(row):
    """Values just outside each bound (and NaN, inf for finite floats; an unknown word for choices)."""
    if row.choices:
        return [row.choices[0] + "x"]
    if row.type == "bool":
        return []
    out = []
    for bound, outward, is_open in ((row.minimum, -1, row.min_open), (row.maximum, +1, row.max_open)):
        if bound is None:
            continue
        if row.type == "int":
            out.append(int(bound) + outward)
        else:
            out.append(float(bound) if is_open else bound + outward * max(1e-9, abs(bound) * 1e-6))
    if row.type == "float":
        out.append(math.nan)
        if row.finite:
            out.append(math.inf)
    return out


def test_every_range_is_refused_at_the_scene_and_at_the_fmu_in_the_same_words():
    checked = 0
    for key, row in ROWS.items():
        for value in _refused_values(row):
            message = row.problem(value)
            assert message and message.startswith(f"{key} must be "), (key, value)
            with pytest.raises(SceneError) as scene_err:
                default_scene().with_overrides([(key, value)])
            assert str(scene_err.value).startswith(message), (key, value, str(scene_err.value))
            for model in row.fields:
                fmu = _instance(model)
                p = next(p for p in fmu.PARAMETERS if p.name == key)
                with pytest.raises(ValueError) as fmu_err:
                    fmu._set_parameter(p, value)            # the setter behind fmi2Set*
                assert str(fmu_err.value) == message, (model, key, value)
                checked += 1
    assert checked > 100


def test_poisson_ratio_minus_0_2_is_decided_the_same_at_the_scene_and_the_fmu(shared_cache, tmp_path):
    """-1 < nu < 0.5 (exclusive) at both; -0.2 (an auxetic material) is accepted by the scene, by the FMU's setter
    and by the structural kernel it builds (before issue 15 BeamMaterial refused nu < 0 deep inside), and a
    short run through the CLI finishes. -1 and 0.5 are refused at both in the same words."""
    row = ROWS["boom.poisson_ratio"]
    assert (row.minimum, row.maximum, row.min_open, row.max_open) == (-1.0, 0.5, True, True)
    assert default_scene().with_overrides(["boom.poisson_ratio=-0.2"])["boom.poisson_ratio"] == -0.2
    fmu = _instance("BoomStructure")
    p = next(p for p in fmu.PARAMETERS if p.name == "boom.poisson_ratio")
    fmu._set_parameter(p, -0.2)
    fmu._ensure_model()                                     # builds assembly.BoomStructure (BeamMaterial inside)
    assert fmu.model.config.poisson_ratio == -0.2
    for bad in (-1.0, 0.5):
        with pytest.raises(SceneError, match=r"^boom\.poisson_ratio must be in \(-1, 0\.5\), got "):
            default_scene().with_overrides([("boom.poisson_ratio", bad)])
        with pytest.raises(ValueError, match=r"^boom\.poisson_ratio must be in \(-1, 0\.5\), got "):
            _instance("BoomStructure")._set_parameter(p, bad)
    env = dict(os.environ, BOOMSIM_CACHE=str(shared_cache))
    proc = subprocess.run([sys.executable, "-m", "orchestrator", "run", str(REPO / "scenes" / "default.toml"),
                           "--set", "boom.poisson_ratio=-0.2", "--set", f"boom.elements={ELEMENTS}",
                           "--set", "run.end_time=0.04", "--quiet", "--out", str(tmp_path / "o")],
                          capture_output=True, text=True, cwd=REPO, env=env, timeout=600)
    assert proc.returncode == 0, proc.stderr
    last = (tmp_path / "o" / "results.csv").read_text().splitlines()[-1].split(",")
    assert float(last[0]) == pytest.approx(0.04) and all(math.isfinite(float(x)) for x in last), last


def test_inspect_shows_units_and_ranges_from_the_model_description(built, capsys):
    """`boomsim inspect` prints each variable's unit and [min, max] from the modelDescription attributes
    (the description's own '[W/m2]' suffix is not what is checked: the attribute text follows the start)."""
    assert cli.main(["inspect", str(built["BoomThermal"])]) == 0
    out = capsys.readouterr().out
    line = next(ln for ln in out.splitlines() if ln.strip().startswith("heating.solar_flux "))
    assert "= 1350 W/m2 in [0.0, 100000.0]" in line, line
    line = next(ln for ln in out.splitlines() if ln.strip().startswith("T0[1..3] "))
    assert "Real     K  " in line, line


def test_negative_poisson_ratio_widens_the_section_under_tension():
    """The kernel's answer for nu = -0.2 (now admitted) against the closed form of uniaxial stress: tip axial load
    P on the 2.5 m tube with the sliding clamp gives eps_xx = P / (E A) and eps_yy = eps_zz = -nu eps_xx, here
    +0.2 eps_xx (an auxetic section widens). Same setup and tolerance (1e-5 relative, the O(eps) geometric
    nonlinearity at eps ~ 1e-6) as test_beam_statics.test_axial_load_gives_EA_and_the_poisson_contraction."""
    import numpy as np
    from test_beam_statics import STEEL, TUBE, _sliding_clamp, _tip_load
    from fmus.structural.ancf_beam import AncfBeamElements, BeamMaterial
    from fmus.structural.beam_mesh import BeamMesh, solve_static
    auxetic = BeamMaterial(STEEL.youngs_modulus, -0.2, STEEL.density, STEEL.expansion_coefficient)
    L, n = 2.5, 10
    mesh = BeamMesh(AncfBeamElements(n, TUBE, auxetic))
    EA = auxetic.youngs_modulus * TUBE.A
    P = 1e-6 * EA
    q = solve_static(mesh, L, mesh.reference_configuration(L), _sliding_clamp(), _tip_load(mesh, L, P, 0))
    qq = q.reshape(-1, 4, 3)
    eps = P / EA
    assert qq[-1, 0, 0] - L == pytest.approx(L * (np.sqrt(1 + 2 * eps) - 1), rel=1e-5)
    for k in (2, 3):                                     # r_y, r_z: |r|^2 = 1 + 2 eps (Green-Lagrange)
        assert np.allclose(0.5 * (np.sum(qq[:, k] ** 2, axis=1) - 1), 0.2 * eps, rtol=1e-5, atol=0)
