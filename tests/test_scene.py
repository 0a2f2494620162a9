"""Scene loading and validation: every error names the key; the shipped scenes encode the paper's cases.

Reference values are the paper's (Shen, Li, Liu, Hu): Table 1 (tube data), section 3 (moving beam:
A = 1.4661e-3 m2, I = 1.1073e-8 m4, E = 68.335 GPa, rho = 2738.6 kg/m3, 1.8 m, 0.1 m/s, 5 mm;
Fig. 4 cantilever: 7.5 m, 1.5 kg tip, 290 K) and section 4 (hub 2 m / 1.5 m / 500 kg; boom 0.1 m,
1 mm, 1.5 kg; Fig. 5 profile 0.1 m/s2, 0.2 m/s, 7.5 m).
"""
from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from types import SimpleNamespace

import pytest

from orchestrator.errors import InputError, InterfaceError, SceneError
from orchestrator.scene import SCHEMA, default_scene, load_scene, parse_override

SCENES = Path(__file__).resolve().parents[1] / "scenes"


def scene_from(tmp_path, text, name="case", overrides=()):
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    return load_scene(path, overrides)


def test_defaults_are_the_papers():
    """Defaults = Table 1 and section 4 of the paper (values copied from the paper, see module doc)."""
    s = default_scene()
    table1 = {"boom.radius": 9.53e-3, "boom.thickness": 2.03e-4, "boom.youngs_modulus": 152.18e9,
              "boom.poisson_ratio": 0.3, "boom.density": 8026.0, "boom.specific_heat": 502.0,
              "boom.conductivity_axial": 16.6, "boom.conductivity_circumferential": 16.6,
              "boom.absorptivity": 0.5, "boom.expansion_coefficient": 1.69e-5, "boom.emissivity": 0.13,
              "heating.solar_flux": 1350.0}
    section4 = {"hub.height": 2.0, "hub.radius": 1.5, "hub.mass": 500.0, "boom.initial_length": 0.1,
                "boom.initial_tip_deflection": 1e-3, "heating.initial_temperature": 290.0,
                "boom.tip_mass": 1.5, "deployment.acceleration": 0.1, "deployment.speed": 0.2,
                "deployment.final_length": 7.5, "boom.elements": 10, "heating.root_temperature": 290.0}
    for key, value in {**table1, **section4}.items():
        assert s[key] == value, key
    # The rectangle defaults reproduce the section-3 A and I to 1e-4 relative (4-digit dimensions).
    w, h = s["boom.width"], s["boom.height"]
    assert w * h == pytest.approx(1.4661e-3, rel=1e-4)
    assert w * h**3 / 12 == pytest.approx(1.1073e-8, rel=1e-4)


# the steps of every heated scene file (docs/accuracy.md, "Recommended defaults")
HEATED_SCENE_STEPS = {"run.communication_step": 0.04, "solver.time_step": 0.04, "run.input_hold": "midpoint"}


def test_default_toml_is_the_default_scene_at_3_rpm_and_80_deg():
    """scenes/default.toml (Fig. 7b) is the default scene with hub.spin_rate_rpm = 3 and
    heating.incidence_deg = 80 (the schema defaults are the first section-4 case, 0 rpm and 0 deg), with
    the steps docs/accuracy.md recommends for heated scenes: H = h_max = 0.04 s with the midpoint hold (the
    schema keeps 0.01 s and the constant hold of a plain FMI master), and with the mesh and tolerance chosen
    against the converged reference (docs/reference/README.md: 15 elements, 1e-7 m; the schema keeps the cheaper
    10 elements and 1e-6 m)."""
    s, d = load_scene(SCENES / "default.toml"), default_scene()
    assert dict(s.values) == dict(d.values, **{"hub.spin_rate_rpm": 3.0, "heating.incidence_deg": 80.0},
                                  **HEATED_SCENE_STEPS, **{"boom.elements": 15, "solver.step_tolerance": 1e-7})
    assert s.name == "default" and s.explicit


def test_si_conversions():
    """3 rpm = 2 pi 3 / 60 rad/s; 80 deg = 80 pi / 180 rad (exact formulas, 1e-15 relative)."""
    s = load_scene(SCENES / "default.toml")
    assert s.spin_rate == pytest.approx(2 * math.pi * 3 / 60, rel=1e-15)
    assert s.incidence == pytest.approx(80 * math.pi / 180, rel=1e-15)


@pytest.mark.parametrize("text, pattern", [
    ("[boon]\nelements = 3", r"unknown section 'boon' in case.toml; did you mean 'boom'\?"),
    ("[boom]\ntip_mas = 3.0", r"unknown key 'boom.tip_mas' in case.toml; did you mean 'boom.tip_mass'\?"),
    ("[boom]\nspin_rate_rpm = 3.0", r"unknown key 'boom.spin_rate_rpm'.*did you mean 'hub.spin_rate_rpm'\?"),
    ("end_time = 3.0", r"unknown top-level key 'end_time'.*did you mean 'run.end_time'\?"),
    ("[run]\nend_time = 3.0\n[run2]\nx = 1", r"unknown section 'run2'"),
])
def test_unknown_names_are_errors_with_suggestions(tmp_path, text, pattern):
    """Unknown section/key: SceneError naming it, with a did-you-mean."""
    with pytest.raises(SceneError, match=pattern):
        scene_from(tmp_path, text)


@pytest.mark.parametrize("text, pattern", [
    ("[boom]\nelements = 10.5", r"boom.elements: expected an integer, got 10.5 \(float\)"),
    ("[boom]\nelements = true", r"boom.elements: expected an integer, got True \(bool\)"),
    ('[boom]\ntip_mass = "heavy"', r"boom.tip_mass: expected a float \[kg\], got 'heavy' \(str\)"),
    ("[boom]\ntip_mass = true", r"boom.tip_mass: expected a float \[kg\], got True \(bool\)"),
    ('[effects]\ndeployment = "yes"', r"effects.deployment: expected a boolean, got 'yes' \(str\)"),
    ("[effects]\nhub = 1", r"effects.hub: expected a string, got 1 \(int\)"),
    ("[hub]\nmass = [1, 2]", r"hub.mass: expected a float \[kg\], got \[1, 2\] \(array\)"),
])
def test_wrong_types_name_key_expected_type_and_value(tmp_path, text, pattern):
    """Wrong type: SceneError naming the key, the expected type (with unit) and the value given."""
    with pytest.raises(SceneError, match=pattern):
        scene_from(tmp_path, text)


@pytest.mark.parametrize("text, pattern", [
    ("[boom]\ninitial_length = -1.0", r"boom.initial_length must be > 0 m, got -1.0"),
    ("[run]\nend_time = 0.0", r"run.end_time must be > 0 s, got 0.0"),
    ("[run]\nend_time = 1.0\ncommunication_step = 2.0", r"run.communication_step must be <= run.end_time"),
    ('[effects]\nhub = "fre"', r'effects.hub must be one of "clamped", "free", "spin-driven", got "fre"; '
                               r"did you mean 'free'\?"),
    ('[run]\ncoupling = "gauss_seidel"', r"run.coupling must be one of .*did you mean 'gauss-seidel'\?"),
    ("[boom]\npoisson_ratio = 0.5", r"boom.poisson_ratio must be in \(-1, 0.5\), got 0.5"),
    ("[boom]\nabsorptivity = 1.5", r"boom.absorptivity must be in \[0, 1\], got 1.5"),
    ("[boom]\nelements = 0", r"boom.elements must be in \[1, 200\], got 0"),
    ("[boom]\nelements = 100000", r"boom.elements must be in \[1, 200\], got 100000"),
    ("[hub]\nmass = 1e-12", r"hub.mass must be >= 1 kg, got 1e-12"),
    ("[heating]\nsolar_flux = 1e9", r"heating.solar_flux must be in \[0, 100000\], got 1000000000.0"),
    ("[run]\nend_time = 1e308", r"run.end_time / run.communication_step = 1e\+308 s / 0.01 s is inf "
                                r"communication steps, more than the 10000000"),
    ("[run]\ncommunication_step = 1e-9", r"is 1e\+11 communication steps, more than the 10000000"),
    ("[run]\ncommunication_step = 2000.0\nend_time = 4000.0",
     r"run.communication_step = 2000.0 s needs more than 100000 steps of solver.time_step = 0.01 s"),
    ("[run]\noutput_step = 0.015", r"run.output_step must be a whole multiple of run.communication_step"),
    ("[deployment]\nfinal_length = 0.05", r"deployment.final_length = 0.05 m cannot be reached"),
    ("[boom]\nthickness = 0.05", r"boom.thickness must be <= 2 \* boom.radius"),
    ("[run]\nend_time = inf", r"run.end_time must be > 0 s, got inf"),
    ("[solver]\nspectral_radius = 1.2", r"solver.spectral_radius must be in \[0, 1\], got 1.2"),
])
def test_impossible_values_name_the_key(tmp_path, text, pattern):
    """Impossible values: SceneError naming the key and the rule."""
    with pytest.raises(SceneError, match=pattern):
        scene_from(tmp_path, text)


def test_unreachable_length_is_fine_without_deployment(tmp_path):
    """deployment.* only matter with effects.deployment = true: a retracting target is accepted then."""
    s = scene_from(tmp_path, "[effects]\ndeployment = false\n[deployment]\nfinal_length = 0.05")
    assert s["deployment.final_length"] == 0.05


def test_overrides_are_typed_and_checked(tmp_path):
    """--set values are TOML literals (ints become floats for float keys), bare words are strings;
    overrides are explicit; errors name the key."""
    s = scene_from(tmp_path, "[boom]\ntip_mass = 1.0", overrides=[
        "boom.tip_mass=2", "effects.hub=clamped", "effects.deployment=false", 'run.coupling="jacobi"'])
    assert s["boom.tip_mass"] == 2.0 and isinstance(s["boom.tip_mass"], float)
    assert s["effects.hub"] == "clamped" and s["effects.deployment"] is False
    assert s["run.coupling"] == "jacobi"
    assert {"boom.tip_mass", "effects.hub", "effects.deployment", "run.coupling"} <= s.explicit
    with pytest.raises(SceneError, match=r"boom.tip_mass: expected a float \[kg\], got 'abc'"):
        scene_from(tmp_path, "", overrides=["boom.tip_mass=abc"])
    with pytest.raises(SceneError, match=r"unknown key 'boom.tipmass' in override; did you mean 'boom.tip_mass'"):
        scene_from(tmp_path, "", overrides=["boom.tipmass=1"])
    with pytest.raises(SceneError, match=r"expected section.key=value"):
        parse_override("boom.tip_mass")
    with pytest.raises(SceneError, match=r"run.end_time must be > 0 s, got -5.0"):
        default_scene().with_overrides([("run.end_time", -5.0)])


def test_scene_is_frozen():
    """Scene is a frozen dataclass and its values mapping is read-only."""
    s = default_scene()
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.name = "x"
    with pytest.raises(TypeError):
        s.values["boom.tip_mass"] = 3.0


def test_unknown_key_lookup_is_an_error():
    """scene['hub.spin_rate'] names the key and suggests hub.spin_rate_rpm."""
    with pytest.raises(SceneError, match=r"unknown key 'hub.spin_rate'.*did you mean 'hub.spin_rate_rpm'"):
        default_scene()["hub.spin_rate"]


def test_missing_file_and_bad_toml(tmp_path):
    """A missing scene file or invalid TOML is an InputError naming the file."""
    with pytest.raises(InputError, match=r"cannot read scene .*nope.toml"):
        load_scene(tmp_path / "nope.toml")
    with pytest.raises(InputError, match=r"case.toml: not valid TOML"):
        scene_from(tmp_path, "[run\nend_time = 1")


def test_fmu_paths_resolve_against_the_scene_folder(tmp_path, monkeypatch):
    """heating.fmu in a file is relative to the file's folder; in an override, to the current folder;
    a bare built-FMU name stays a name."""
    sub = tmp_path / "sub"
    sub.mkdir()
    s = scene_from(sub, '[heating]\nfmu = "my/Other.fmu"\n[boom]\nfmu = ""')
    assert s["heating.fmu"] == str((sub / "my" / "Other.fmu").resolve())
    assert s["boom.fmu"] == ""
    monkeypatch.chdir(tmp_path)
    s2 = s.with_overrides(["heating.fmu=x/Y.fmu"])
    assert s2["heating.fmu"] == str((tmp_path / "x" / "Y.fmu").resolve())
    assert s.with_overrides(["heating.fmu=BoomThermalQuasiSteady"])["heating.fmu"] == "BoomThermalQuasiSteady"


def _md(name, *variables):
    """A stand-in for fmpy's ModelDescription: only what start_values reads."""
    return SimpleNamespace(modelName=name, modelVariables=[
        SimpleNamespace(name=n, causality=c, variability=v, type=t, start=st) for n, c, v, t, st in variables])


def test_start_values_are_routed_by_the_model_descriptions(tmp_path):
    """Each key goes to every FMU declaring it (as parameter), converted to the declared type; master
    keys (run.*, *.fmu) never go; boom.elements goes only where declared; a constant must match."""
    s = scene_from(tmp_path, "[boom]\ntip_mass = 2\n[heating]\nsolar_flux = 1000")
    structural = _md("S", ("boom.tip_mass", "parameter", "fixed", "Real", "1.5"),
                     ("effects.heating", "parameter", "fixed", "String", "coupled"),
                     ("boom.radius", "parameter", "fixed", "Real", "0.00953"),
                     ("boom.elements", "parameter", "constant", "Integer", "10"),
                     ("rz[1,1]", "output", "continuous", "Real", None))
    thermal = _md("T", ("heating.solar_flux", "parameter", "fixed", "Real", "1350"),
                  ("boom.radius", "parameter", "fixed", "Real", "0.00953"))
    sv = s.start_values({"structural": structural, "thermal": thermal})
    assert sv["structural"] == {"boom.tip_mass": 2.0, "effects.heating": "coupled", "boom.radius": 9.53e-3}
    assert sv["thermal"] == {"heating.solar_flux": 1000.0, "boom.radius": 9.53e-3}
    with pytest.raises(InterfaceError, match=r"boom.elements = 6 but the structural FMU S fixes it to 10"):
        s.with_overrides(["boom.elements=5", "boom.elements=6"]).start_values({"structural": structural})
    candidates = s.start_values()
    assert "run.end_time" not in candidates["structural"] and "heating.fmu" not in candidates["thermal"]
    assert "boom.tip_mass" in candidates["structural"]


def test_explicit_keys_must_be_taken(tmp_path):
    """An explicit key no FMU declares is an error naming it; dormant keys (heating.* with heating
    off, the unused section shape) are not, and are reported by ignored_keys."""
    structural = _md("S", ("boom.tip_mass", "parameter", "fixed", "Real", "1.5"))
    s = scene_from(tmp_path, "[boom]\ntip_mass = 2.0\nyoungs_modulus = 7e10")
    with pytest.raises(SceneError, match=r"boom.youngs_modulus: no loaded FMU takes this key \[structural \(S\)\]"):
        s.start_values({"structural": structural})
    off = scene_from(tmp_path, '[effects]\nheating = "off"\n[heating]\nincidence_deg = 0.0\n'
                               '[boom]\ntip_mass = 2.0\nwidth = 0.1', name="off")
    assert off.start_values({"structural": structural})["structural"] == {"boom.tip_mass": 2.0}
    assert off.ignored_keys({"structural": structural}) == ["boom.width", "heating.incidence_deg"]


def test_type_mismatch_with_the_fmu_names_the_key(tmp_path):
    """The FMU declares boom.tip_mass Integer: the scene's float cannot go there (InterfaceError naming it)."""
    structural = _md("S", ("boom.tip_mass", "parameter", "fixed", "Integer", "1"))
    with pytest.raises(InterfaceError, match=r"boom.tip_mass: the scene gives 1.5 \(float\) .* declares it Integer"):
        default_scene().start_values({"structural": structural})


ALL_SCENES = sorted(p.name for p in SCENES.glob("*.toml"))


def test_every_paper_case_is_shipped():
    """The scenes the issue lists exist."""
    wanted = {"default", "moving_beam", "moving_beam_rotating", "heated_cantilever", "deploy_beta0_0rpm",
              "deploy_beta0_3rpm", "deploy_beta80_0rpm", "deploy_beta80_3rpm", "deploy_noheat_0rpm",
              "deploy_noheat_3rpm"}
    assert wanted <= {Path(n).stem for n in ALL_SCENES}


@pytest.mark.parametrize("name", ALL_SCENES)
def test_shipped_scenes_encode_their_case(name):
    """Each shipped scene loads and has its paper case's distinguishing values (section 3 / 4)."""
    s = load_scene(SCENES / name)
    stem = Path(name).stem
    heated = s["effects.heating"] != "off"
    steps = HEATED_SCENE_STEPS if heated else {"run.communication_step": 0.01, "solver.time_step": 0.01,
                                               "run.input_hold": "constant"}
    assert {k: s[k] for k in steps} == steps
    # the default scene's mesh and tolerance are chosen against the converged reference (docs/reference/README.md)
    assert (s["boom.elements"], s["solver.step_tolerance"]) == ((15, 1e-7) if stem == "default" else
                                                                (10, 1e-7) if stem.startswith("moving_beam") else
                                                                (10, 1e-6))
    if stem.startswith("moving_beam"):
        assert s["boom.section"] == "rectangle" and s["effects.heating"] == "off"
        assert s["boom.width"] * s["boom.height"] == pytest.approx(1.4661e-3, rel=1e-4)
        assert s["boom.width"] * s["boom.height"] ** 3 / 12 == pytest.approx(1.1073e-8, rel=1e-4)
        assert (s["boom.youngs_modulus"], s["boom.density"]) == (68.335e9, 2738.6)
        assert (s["boom.initial_length"], s["deployment.speed"], s["deployment.acceleration"]) == (1.8, 0.1, 0.0)
        assert s["deployment.final_length"] == pytest.approx(1.8 + 0.1 * s["run.end_time"])
        assert (s["boom.tip_mass"], s["boom.initial_tip_deflection"], s["run.end_time"]) == (0.0, 0.005, 10.0)
        assert s["boom.bending_strain"] == "centreline"      # 10 elements within 3 % (test_moving_beam)
        rotating = stem.endswith("rotating")
        assert s["effects.hub"] == ("spin-driven" if rotating else "clamped")
        assert s.spin_rate == pytest.approx(2.0 if rotating else 0.0, rel=1e-12)
    elif stem == "heated_cantilever":
        assert not s["effects.deployment"] and s["effects.hub"] == "clamped"
        assert (s["boom.initial_length"], s["boom.tip_mass"], s["heating.incidence_deg"]) == (7.5, 1.5, 80.0)
        assert s["effects.heating"] == "coupled" and s["run.end_time"] >= 200.0
    elif stem.startswith("deploy_"):
        _, heat, rpm = stem.split("_")
        assert s["effects.hub"] == "free" and s["effects.deployment"] and s["run.end_time"] == 100.0
        assert s["hub.spin_rate_rpm"] == float(rpm.removesuffix("rpm"))
        if heat == "noheat":
            assert s["effects.heating"] == "off"
        else:
            assert s["effects.heating"] == "coupled" and s["heating.incidence_deg"] == float(heat[4:])
        other = {k: v for k, v in s.values.items()
                 if k not in ("hub.spin_rate_rpm", "heating.incidence_deg", "effects.heating")
                 and not (heat != "noheat" and k in HEATED_SCENE_STEPS)}
        base = {k: v for k, v in default_scene().values.items() if k in other}
        assert other == base        # otherwise exactly the section-4 spacecraft


def test_schema_defaults_pass_their_own_checks():
    """Every default satisfies its key's rule and type (the schema is self-consistent)."""
    for section, keys in SCHEMA.items():
        for key, spec in keys.items():
            assert isinstance(spec.default, spec.type), f"{section}.{key}"
            assert spec.check is None or spec.check(spec.default), f"{section}.{key}"


def test_work_budget_limit_is_the_fmus_own(tmp_path):
    """The scene's per-communication-step work limit is the FMUs' (fmus/fmu_support.py refuses such a do_step
    with fmi2Discard): the orchestrator knows the FMUs only through their modelDescription, so it keeps its
    own copy of the number, and this test holds the two together.  Both draw the line at the same H / h:
    the scene check (H / h > limit) and the FMU's (_work_budget: ceil(H / h) > limit) accept H = limit * h
    and refuse the next step length up."""
    from fmus import fmu_support
    from orchestrator import scene as scene_module
    limit = fmu_support.MAX_WORK_PER_DO_STEP
    assert scene_module.MAX_WORK_PER_DO_STEP == limit
    h = 0.5                                     # s; limit * h and the next double up are exact binary values
    fmu = SimpleNamespace(_par={"solver.time_step": h})
    for H, refused in ((limit * h, False), (math.nextafter(limit * h, math.inf), True)):
        text = f"[run]\nend_time = {H!r}\ncommunication_step = {H!r}\n[solver]\ntime_step = {h!r}"
        if refused:
            with pytest.raises(SceneError, match=rf"needs more than {limit} steps of solver.time_step"):
                scene_from(tmp_path, text)
        else:
            assert scene_from(tmp_path, text)["run.communication_step"] == H
        key, step, needed, _ = fmu_support.BoomFmuBase._work_budget(fmu, H)
        assert (key, step) == ("solver.time_step", h) and (needed > limit) == refused, (H, needed)
