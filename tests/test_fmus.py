"""Integration tests of the FMU packaging: build, validate, run alone, couple, roll back, fail safely.

The FMUs are built once per session into a temporary folder. Every FMU is *run* in a fresh interpreter
(``python -P`` from a temporary working directory, no PYTHONPATH). So the kernels the FMUs execute are the
copies shipped inside them, never the repository's modules that other tests import into this process.
The checks below assert this directly (module ``__file__`` paths).
"""
from __future__ import annotations

import dataclasses
import importlib
import json
import math
import os
import re
import shutil
import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path

import numpy as np
import pytest

import fmpy                                     # noqa: E402  (a core dependency: missing fails)
import pythonfmu                                # noqa: E402,F401
from fmpy import read_model_description            # noqa: E402
from fmpy.validation import validate_fmu           # noqa: E402

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))
import build_fmus                                  # noqa: E402
from fmus import fmu_support                       # noqa: E402

pytestmark = pytest.mark.integration

THERMAL = ("BoomThermal", "BoomThermalQuasiSteady", "BoomThermalPrescribed")
WRAPPERS = {
    "BoomStructure": ("fmus.structural.boom_structure_fmu", "BoomStructureFmu"),
    "BoomThermal": ("fmus.thermal.boom_thermal_fmu", "BoomThermalFmu"),
    "BoomThermalQuasiSteady": ("fmus.thermal.boom_thermal_quasisteady_fmu", "BoomThermalQuasiSteadyFmu"),
    "BoomThermalPrescribed": ("fmus.thermal.boom_thermal_prescribed_fmu", "BoomThermalPrescribedFmu"),
}


def _wrapper(name):
    """The wrapper class of an FMU, imported from the repository, or the reason it cannot be imported."""
    module, cls = WRAPPERS[name]
    try:
        return getattr(importlib.import_module(module), cls), None
    except Exception as err:  # a kernel that has not landed yet, or is broken
        return None, f"{module}: {type(err).__name__}: {err}"


AVAILABLE = {name: _wrapper(name) for name in WRAPPERS}


def need(*names):
    """Fail (not skip: a wrapper or kernel that does not import is a defect) unless these FMUs' wrappers import."""
    missing = [AVAILABLE[n][1] for n in names if AVAILABLE[n][0] is None]
    if missing:
        pytest.fail("; ".join(missing))


@pytest.fixture(scope="session")
def built(tmp_path_factory):
    """All FMUs whose wrapper imports, 10 elements, built once (the others fail through need())."""
    names = [n for n in WRAPPERS if AVAILABLE[n][0] is not None]
    if not names:
        pytest.fail("no FMU wrapper imports")
    return build_fmus.build_all(elements=10, out_dir=tmp_path_factory.mktemp("fmus10"), only=names)


# ---------------------------------------------------------------------------------------------- host process
HOST_PRELUDE = r'''
import json, math, os, sys
from ctypes import byref
nan, inf = float("nan"), float("inf")
import numpy as np
from fmpy import read_model_description, extract
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, defaultCallbacks
from fmpy.logging import addLoggerProxy


class Host:
    """One FMU instance driven through fmpy's FMI 2.0 C API, with its log messages captured."""

    def __init__(self, path, instance="inst"):
        self.md = read_model_description(path)
        self.dir = str(extract(path))
        self.var = {v.name: v for v in self.md.modelVariables}
        self.messages = []
        cb = fmi2CallbackFunctions()
        cb.logger = fmi2CallbackLoggerTYPE(self._log)
        cb.allocateMemory = defaultCallbacks.allocateMemory
        cb.freeMemory = defaultCallbacks.freeMemory
        addLoggerProxy(byref(cb))
        self.callbacks = cb
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self.dir,
                             modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=instance)
        self.fmu.instantiate(callbacks=cb, loggingOn=True)

    def _log(self, env, instance, status, category, message):
        self.messages.append((int(status), message.decode("utf-8", "replace")))

    def set(self, values):
        for name, value in values.items():
            v = self.var[name]
            {"Real": self.fmu.setReal, "Integer": self.fmu.setInteger, "Boolean": self.fmu.setBoolean,
             "String": self.fmu.setString}[v.type]([v.valueReference], [value])

    def get(self, names):
        out = []
        for name in names:
            v = self.var[name]
            out.append({"Real": self.fmu.getReal, "Integer": self.fmu.getInteger,
                        "Boolean": self.fmu.getBoolean, "String": self.fmu.getString}[v.type](
                            [v.valueReference])[0])
        return out

    def names(self, base):
        return [n for n in self.var if n == base or n.startswith(base + "[")]

    def init(self, params=None, inputs=None):
        self.fmu.setupExperiment(startTime=0.0)
        self.fmu.enterInitializationMode()
        self.set(params or {})
        self.set(inputs or {})
        self.fmu.exitInitializationMode()

    def outputs(self):
        names = [v.name for v in self.md.modelVariables if v.causality == "output"]
        return dict(zip(names, self.get(names)))

    def free(self):
        self.fmu.freeInstance()


def expect_failure(call, *args):
    """Run an FMI call that must fail; return its status (fmpy raises FMICallException for status > warning)."""
    try:
        call(*args)
    except FMICallException as err:
        return err.status
    return 0
'''


#: Appended to every host script. pythonfmu 0.7.0 releases its static interpreter state twice at process exit
#: (C++ exit handlers, then the library destructor: a use-after-free seen with valgrind). When an FMU's last
#: instance was freed, the corrupted heap can abort the process after everything has run (measured: 5 of 12
#: runs of the simulate_fmu test). The documented workaround (docs/fmus.md) is to leave with os._exit once all
#: output is flushed. Every FMI call and every check happens before it.
HOST_EXIT = "\nsys.stdout.flush()\nsys.stderr.flush()\nos._exit(0)\n"


def run_host(code: str, workdir: Path, timeout: float = 180.0):
    """Run ``code`` (after HOST_PRELUDE) in a fresh interpreter; return the JSON object it prints last."""
    workdir.mkdir(parents=True, exist_ok=True)
    script = workdir / "host.py"
    script.write_text(HOST_PRELUDE + textwrap.dedent(code) + HOST_EXIT, encoding="utf-8")
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME", "PYTHONSTARTUP")}
    proc = subprocess.run([sys.executable, "-P", str(script)], cwd=workdir, env=env, capture_output=True,
                          text=True, timeout=timeout)
    assert proc.returncode == 0, f"host process failed (exit {proc.returncode}):\n{proc.stdout}\n{proc.stderr}"
    return json.loads(proc.stdout.strip().splitlines()[-1])


def model_description(path):
    return read_model_description(str(path))


# ---------------------------------------------------------------------------------------------- packaging
def test_build_layout(built):
    """Each FMU ships its script and a support module under names unique to it, its kernel package without an
    ``fmus/__init__.py`` (namespace package), a requirements.txt with numpy and scipy, and the build record
    (element count, source hash of the current sources, SHA-256 of each shipped kernel file)."""
    need(*WRAPPERS)
    top_level = {}
    digest = build_fmus.source_hash()
    for name, path in built.items():
        script, sub = build_fmus.FMUS[name]
        stem = Path(script).stem
        with zipfile.ZipFile(path) as zf:
            files = set(zf.namelist())
            requirements = zf.read("resources/requirements.txt").decode()
        info = build_fmus.fmu_build_info(path)
        assert f"resources/{stem}.py" in files
        assert f"resources/{stem}_support.py" in files
        assert "resources/fmus/__init__.py" not in files
        shipped = sorted(f.split("/")[-1] for f in files if f.startswith(f"resources/fmus/{sub}/")
                         and "/__pycache__/" not in f)
        assert shipped == sorted(f.name for f in build_fmus.kernel_files(sub))
        # bytecode for the target Python beside every shipped module, checked against the source's hash
        # (build_fmus._bytecode): a host that unzips to a new folder does not compile the sources again
        tag = sys.implementation.cache_tag
        for module in [f"resources/{stem}.py", *(f"resources/fmus/{sub}/{f}" for f in shipped)]:
            folder, base = module.rsplit("/", 1)
            pyc = f"{folder}/__pycache__/{base[:-3]}.{tag}.pyc"
            assert pyc in files, pyc
            with zipfile.ZipFile(path) as zf:
                flags = int.from_bytes(zf.read(pyc)[4:8], "little")
            assert flags == 0b11, (pyc, flags)        # PEP 552: hash-based (bit 0), checked (bit 1)
        assert not any(f.startswith("resources/fmus/") and not f.startswith(f"resources/fmus/{sub}/")
                       for f in files), "an FMU ships only its own kernel subpackage"
        assert {"numpy", "scipy"} <= {re.split(r"[<>=!~ ]", line)[0] for line in requirements.split()}
        assert info["elements"] == 10 and info["source_hash"] == digest and info["model"] == name
        assert set(info["kernel_files"]) == set(shipped)
        top_level[name] = {f.split("/")[1] for f in files if f.count("/") == 1 and f.endswith(".py")}
    names = list(top_level)
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            assert not top_level[a] & top_level[b], f"{a} and {b} share top-level modules"


def test_validate_fmu_reports_nothing(built):
    """fmpy.validate_fmu (XML schema, variable names, ModelStructure, start values) finds no problem."""
    for name, path in built.items():
        assert validate_fmu(str(path)) == [], name


def test_model_structure_declares_no_feedthrough(built):
    """<Outputs>: every output, dependencies empty (no direct feedthrough in co-simulation).
    <InitialUnknowns>: every output, depending on all parameters and on no input."""
    for name, path in built.items():
        md = model_description(path)
        outputs = [v for v in md.modelVariables if v.causality == "output"]
        parameters = [v for v in md.modelVariables if v.causality == "parameter"]
        assert [u.variable for u in md.outputs] == outputs
        assert all(u.dependencies == [] for u in md.outputs)
        assert [u.variable for u in md.initialUnknowns] == outputs
        assert all(u.dependencies == parameters for u in md.initialUnknowns)
        assert md.coSimulation.canGetAndSetFMUstate and md.coSimulation.canSerializeFMUstate


#: Paper values the FMU defaults must carry: Table 1, section 3 (rectangle), section 4 (spacecraft).
PAPER_DEFAULTS = {
    "boom.radius": 9.53e-3, "boom.thickness": 2.03e-4, "boom.youngs_modulus": 152.18e9,
    "boom.poisson_ratio": 0.3, "boom.density": 8026.0, "boom.specific_heat": 502.0,
    "boom.conductivity_axial": 16.6, "boom.conductivity_circumferential": 16.6, "boom.absorptivity": 0.5,
    "boom.expansion_coefficient": 1.69e-5, "boom.emissivity": 0.13, "heating.solar_flux": 1350.0,
    "boom.width": 0.154, "boom.height": 9.52e-3,
    "boom.initial_length": 0.1, "boom.initial_tip_deflection": 1e-3, "boom.tip_mass": 1.5,
    "heating.initial_temperature": 290.0, "heating.root_temperature": 290.0,
    "deployment.acceleration": 0.1, "deployment.speed": 0.2, "deployment.final_length": 7.5,
    "hub.mass": 500.0, "hub.radius": 1.5, "hub.height": 2.0, "hub.spin_rate_rpm": 0.0,
    "heating.incidence_deg": 0.0, "effects.hub": "free", "effects.heating": "coupled",
    "effects.deployment": True, "boom.section": "tube", "solver.time_step": 0.01, "solver.spectral_radius": 0.8,
}


def _start(v):
    if v.type == "Real":
        return float(v.start)
    if v.type == "Integer":
        return int(v.start)
    if v.type == "Boolean":
        return v.start in (True, "true", "1", 1)
    return v.start


def test_parameters_defaults_and_units(built):
    """Every parameter is a catalogue scene key, causality parameter, variability fixed, whose description
    ends with its unit in brackets; defaults are the paper's (PAPER_DEFAULTS); boom.elements equals the built
    count; every other variable's description also ends with [unit]."""
    for name, path in built.items():
        md = model_description(path)
        for v in md.modelVariables:
            assert re.search(r"\[[^\[\]]+\]$", v.description or ""), (name, v.name, v.description)
            if v.causality != "parameter":
                continue
            entry = fmu_support.CATALOGUE[v.name]
            assert v.variability == "fixed"
            assert v.description.endswith(f"[{entry.unit}]")
            expected = 10 if v.name == "boom.elements" else entry.default
            assert _start(v) == expected, (name, v.name)
            if v.name in PAPER_DEFAULTS:
                assert _start(v) == PAPER_DEFAULTS[v.name], (name, v.name)
        by_name = {v.name: v for v in md.modelVariables}
        assert by_name["boom.elements"].type == "Integer"


def test_value_references_follow_the_declared_order(built):
    """Value references run 0, 1, ... through the parameters (table order), then the inputs, then the outputs,
    node arrays node-major: the order the orchestrator resolves once from the modelDescription."""
    for name, path in built.items():
        cls = AVAILABLE[name][0]
        expected = [p.name for p in cls.PARAMETERS]
        for spec in (*cls.INPUTS, *cls.OUTPUTS):
            shape = fmu_support.SHAPES[spec.shape](10)
            expected += [spec.name + sub for _, sub in fmu_support._labels(shape)]
        md = model_description(path)
        assert [v.name for v in md.modelVariables] == expected
        assert [v.valueReference for v in md.modelVariables] == list(range(len(expected)))


def test_thermal_fmus_share_the_thermal_interface(built):
    """Every alternative thermal FMU has exactly BoomThermal's inputs and outputs (names, types, order, starts)."""
    need(*THERMAL)
    thermal = list(THERMAL)

    def interface(path):
        return [(v.name, v.type, v.causality, v.start) for v in model_description(path).modelVariables
                if v.causality in ("input", "output")]

    reference = interface(built["BoomThermal"])
    for name in thermal:
        assert interface(built[name]) == reference, name


def test_parameters_route_to_kernel_config_fields():
    """Each wrapper routes every parameter it registers to a field of its kernel's config. The config fields it
    leaves unrouted are exactly the ones it declares in NOT_EXPOSED (with the reason in the wrapper). Where the
    kernel has a default, the FMU default (converted to kernel units) equals it, so the FMU and the kernel tests
    describe the same case."""
    need(*WRAPPERS)
    checked = 0
    for name in WRAPPERS:
        cls = AVAILABLE[name][0]
        fields = {f.name: f for f in dataclasses.fields(cls.CONFIG_TYPE)}
        routed = {p.field: p for p in cls.PARAMETERS if p.field is not None}
        assert set(routed) <= set(fields), (name, set(routed) - set(fields))
        assert set(fields) - set(routed) == set(cls.NOT_EXPOSED), (name, set(fields) - set(routed))
        for fname, p in routed.items():
            default = fields[fname].default
            if default is dataclasses.MISSING:
                continue
            value = p.to_kernel(p.default) if p.to_kernel else p.default
            assert value == default, (name, p.name, value, default)
            checked += 1
    assert checked > 0


def test_docs_name_every_variable(built):
    """docs/fmus.md documents every parameter, input and output base name of every FMU."""
    text = (REPO / "docs" / "fmus.md").read_text(encoding="utf-8")
    for name, path in built.items():
        assert f"`{name}" in text or name in text
        for v in model_description(path).modelVariables:
            base = v.name.split("[")[0]
            assert f"`{base}" in text, (name, base)


# ---------------------------------------------------------------------------------------------- running
def test_each_fmu_runs_alone_in_simulate_fmu(built, tmp_path):
    """fmpy.simulate_fmu (validation on) runs each FMU alone for 2 communication steps of 0.01 s; every output is
    finite at every step, and the node arrays have n + 1 = 11 entries.

    BoomStructure runs with deployment.acceleration = 0.2 m/s2, and its length outputs must follow the ramp of
    Fig. 5 exactly (closed form, t below v/a = 1 s): L = L0 + a t^2/2 and dL/dt = a t, to 1e-12 relative
    (rounding only). The initial tip deflection equals boom.initial_tip_deflection to 1e-9 relative, the tolerance
    of the kernel's static pre-solve (measured: 4e-13). The hub attitude starts at 0 deg."""
    starts = {name: ({"deployment.acceleration": 0.2} if name == "BoomStructure" else {}) for name in built}
    result = run_host(f'''
        from fmpy import simulate_fmu
        out = {{}}
        starts = {starts!r}
        for name, path in {json.dumps({k: str(v) for k, v in built.items()})}.items():
            r = simulate_fmu(path, stop_time=0.02, output_interval=0.01, start_values=starts[name])
            out[name] = {{"names": list(r.dtype.names), "rows": len(r),
                         "finite": bool(all(np.all(np.isfinite(r[c])) for c in r.dtype.names)),
                         "columns": {{c: r[c].tolist() for c in ("time", "boom_length", "boom_length_rate",
                                                                "tip_deflection_z", "hub_attitude_angle")
                                     if c in r.dtype.names}}}}
        print(json.dumps(out))
    ''', tmp_path)
    for name in built:
        r = result[name]
        assert r["finite"] and r["rows"] == 3, (name, r)
        nodes = [c for c in r["names"] if c.startswith(("T0[", "rz["))]
        assert len(nodes) == (33 if name == "BoomStructure" else 11), (name, nodes)
    if "BoomStructure" in result:
        c = {k: np.array(v) for k, v in result["BoomStructure"]["columns"].items()}
        a, L0 = 0.2, 0.1
        np.testing.assert_allclose(c["boom_length"], L0 + 0.5 * a * c["time"] ** 2, rtol=1e-12)
        np.testing.assert_allclose(c["boom_length_rate"], a * c["time"], rtol=1e-12, atol=1e-15)
        assert c["tip_deflection_z"][0] == pytest.approx(1e-3, rel=1e-9)
        assert c["hub_attitude_angle"][0] == 0.0


COUPLED_HOST = '''
    paths = {paths}
    s = Host(paths["BoomStructure"], "structure")
    th = Host(paths["BoomThermal"], "thermal")
    qs = Host(paths["BoomThermalQuasiSteady"], "quasisteady")
    for h in (s, th, qs):
        h.init()
    n1 = 11
    rz_names = s.names("rz")
    T_names = {{k: s.names(k) for k in ("T0", "T1", "T2")}}
    steps, dt, t = 3, 0.01, 0.0
    history = []
    for _ in range(steps):
        # structure -> thermal: slope vectors, length and rate at the current time
        rz = s.get(rz_names)
        L, L_d = s.get(["boom_length", "boom_length_rate"])
        for h in (th, qs):
            h.set(dict(zip(rz_names, rz)))
            h.set({{"boom_length": L, "boom_length_rate": L_d}})
        # thermal -> structure: nodal temperatures at the current time
        s.set({{n: v for k in T_names for n, v in zip(T_names[k], th.get(th.names(k)))}})
        history.append({{"rz": rz, "L": L, "L_d": L_d,
                         "T": {{k: th.get(th.names(k)) for k in T_names}}}})
        for h in (s, th, qs):
            h.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=dt)
        t += dt
    final = {{"rz": s.get(rz_names), "T0": th.get(th.names("T0")), "T1": th.get(th.names("T1")),
              "attitude_deg": s.get(["hub_attitude_angle"])[0], "tip_z": s.get(["tip_deflection_z"])[0],
              "qs_T0": qs.get(qs.names("T0"))}}

    # the same exchange with the kernels called directly (the copies these FMUs shipped, already imported)
    import fmus, fmus.thermal.tube_heat as tube_heat, fmus.structural.assembly as assembly
    model_s = assembly.BoomStructure(assembly.StructuralConfig())
    model_t = tube_heat.TubeHeat(tube_heat.ThermalConfig(**{{**{thermal_defaults}}}))
    xs, xt = model_s.initial_state(), model_t.initial_state()
    t = 0.0
    for rec in history:
        ins = assembly.StructuralInputs(*(np.array(rec["T"][k]) for k in ("T0", "T1", "T2")),
                                        tip_force=np.zeros(3), hub_torque=np.zeros(3))
        int_ = tube_heat.ThermalInputs(rz=np.array(rec["rz"]).reshape(n1, 3), boom_length=rec["L"],
                                       boom_length_rate=rec["L_d"])
        xs, xt = model_s.advance(xs, t + dt, ins), model_t.advance(xt, t + dt, int_)
        t += dt
    out_s, out_t = model_s.outputs(xs), model_t.outputs(xt)
    direct = {{"rz": out_s["rz"].ravel().tolist(), "T0": out_t["T0"].tolist(), "T1": out_t["T1"].tolist(),
               "attitude_deg": math.degrees(out_s["hub_attitude_angle"]),
               "tip_z": out_s["tip_deflection_z"]}}
    modules = {{m: sys.modules[m].__file__ for m in ("fmus.structural.assembly", "fmus.thermal.tube_heat",
                                                   "boom_structure_fmu", "boom_thermal_fmu",
                                                   "boom_thermal_quasisteady_fmu")}}
    print(json.dumps({{"final": final, "direct": direct, "modules": modules,
                       "fmus_path": list(fmus.__path__),
                       "dirs": {{"s": s.dir, "th": th.dir, "qs": qs.dir}}}}))
'''


def test_structure_and_thermal_fmus_couple_in_one_process(built, tmp_path):
    """BoomStructure, BoomThermal and BoomThermalQuasiSteady are loaded in one fmpy process and exchange
    rz, L, dL/dt and T0, T1, T2 by hand for 3 steps of 0.01 s.

    Checks: (i) ``fmus`` is one namespace package spanning the FMUs' resources, and each kernel and each wrapper
    module was imported from the FMU that ships it; (ii) the FMUs' outputs equal, bit for bit, those of the same
    exchange done by calling the kernels directly with default configs. That equality is the exact answer for a
    wrapper that only moves numbers; the hub attitude differs only by the wrapper's rad -> deg factor."""
    need("BoomStructure", "BoomThermal", "BoomThermalQuasiSteady")
    thermal_cls = AVAILABLE["BoomThermal"][0]
    defaults = {p.field: (p.to_kernel(p.default) if p.to_kernel else p.default)
                for p in thermal_cls.PARAMETERS if p.field}
    code = COUPLED_HOST.format(paths=json.dumps({k: str(v) for k, v in built.items()}),
                               thermal_defaults=repr(defaults))
    r = run_host(code, tmp_path)
    dirs, mods = r["dirs"], r["modules"]
    assert mods["fmus.structural.assembly"].startswith(dirs["s"])
    assert mods["boom_structure_fmu"].startswith(dirs["s"])
    assert mods["boom_thermal_fmu"].startswith(dirs["th"])
    assert mods["boom_thermal_quasisteady_fmu"].startswith(dirs["qs"])
    # both thermal FMUs ship fmus.thermal; the first one loaded provides it
    assert mods["fmus.thermal.tube_heat"].startswith(dirs["th"])
    assert {str(Path(d) / "resources" / "fmus") for d in dirs.values()} <= set(r["fmus_path"])
    final, direct = r["final"], r["direct"]
    for key in ("rz", "T0", "T1", "tip_z"):
        assert np.array_equal(final[key], direct[key]), key
    assert final["attitude_deg"] == pytest.approx(direct["attitude_deg"], rel=1e-15, abs=1e-300)
    assert np.all(np.isfinite(final["qs_T0"]))
    assert np.ptp(final["T0"]) > 0 or np.ptp(final["T1"]) > 0, "the exchange must move some temperature"


ROLLBACK_HOST = '''
    name, path = {name!r}, {path!r}
    inputs_x, inputs_y, params, dt, k = {inputs_x}, {inputs_y}, {params}, {dt}, {k}
    watch = {watch}

    def run(h, t, k, inputs):
        h.set(inputs)
        for _ in range(k):
            h.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=dt)
            t += dt
        return t, h.get(watch)

    a = Host(path, "a")
    a.init(params)
    t, _ = run(a, 0.0, k, {{}})
    saved = a.fmu.getFMUstate()
    at_save = a.get(watch)
    saved_inputs = a.get(list(inputs_x))
    blob = a.fmu.serializeFMUstate(saved)
    _, first = run(a, t, k, inputs_x)                   # A: forward from the saved point
    a.set(inputs_y)                                      # disturb the inputs, then roll back
    a.fmu.setFMUstate(saved)
    restored_inputs = a.get(list(inputs_x))
    restored_out = a.get(watch)
    _, again = run(a, t, k, inputs_x)                   # B: same inputs again
    a.fmu.setFMUstate(a.fmu.deSerializeFMUstate(blob))
    _, deser = run(a, t, k, inputs_x)                   # C: from the serialized bytes
    b = Host(path, "b")                                  # D: a fresh instance of the same FMU
    b.init(params)
    b.fmu.setFMUstate(b.fmu.deSerializeFMUstate(blob))
    _, fresh = run(b, t, k, inputs_x)
    print(json.dumps({{"at_save": at_save, "first": first, "again": again, "deser": deser, "fresh": fresh,
                       "saved_inputs": saved_inputs, "restored_inputs": restored_inputs,
                       "restored_out": restored_out, "bytes": len(blob)}}))
'''

ROLLBACK_CASES = {
    # thermal: tilt every slope vector by 30 deg about the x axis in the second half (changes S)
    "thermal": dict(
        inputs_x={f"rz[{k},{i}]": v for k in range(1, 12)
                  for i, v in zip((1, 2, 3), (0.0, math.sin(math.pi / 6), math.cos(math.pi / 6)))},
        inputs_y={f"rz[{k},2]": 0.9 for k in range(1, 12)},
        params={"boom.initial_length": 7.5}, dt=0.1, k=3,
        watch=[f"T0[{k}]" for k in range(1, 12)] + [f"T1[{k}]" for k in range(1, 12)]),
    # prescribed: the published temperatures do not change in time, so turn five slope vectors away from the sun
    # in the second half; shadowed_nodes then changes (5) and must roll back with the state
    "BoomThermalPrescribed": dict(
        inputs_x={f"rz[{k},3]": -1.0 for k in range(7, 12)},
        inputs_y={f"rz[{k},3]": 0.5 for k in range(7, 12)},
        params={"boom.initial_length": 7.5, "heating.prescribed_T0": 300.0}, dt=0.1, k=3,
        watch=[f"T0[{k}]" for k in range(1, 12)] + ["shadowed_nodes"]),
    "BoomStructure": dict(
        inputs_x={f"T1[{k}]": 5.0 for k in range(1, 12)},
        inputs_y={f"T1[{k}]": -3.0 for k in range(1, 12)},
        params={}, dt=0.01, k=1,
        watch=[f"rz[{k},{i}]" for k in range(1, 12) for i in (1, 2, 3)]
        + ["tip_deflection_z", "boom_length", "hub_attitude_angle", "kinetic_energy"]),
}


@pytest.mark.parametrize("name", list(WRAPPERS))
def test_state_rollback_and_serialization(built, tmp_path, name):
    """Step k times, save the FMU state, step k more (A); restore, step again (B); restore from the serialized
    bytes (C); restore the bytes into a fresh instance (D); k = 3 (thermal, 0.1 s) or 1 (structure, 0.01 s). A, B, C and D must be identical (same operations on
    the same whole solver state), the restore must bring back the saved inputs and outputs, and A must differ
    from the saved outputs (so the rollback test is not vacuous)."""
    need(name)
    case = ROLLBACK_CASES.get(name, ROLLBACK_CASES["thermal"])
    r = run_host(ROLLBACK_HOST.format(name=name, path=str(built[name]), **{k: repr(v) for k, v in case.items()}),
                 tmp_path)
    assert r["first"] == r["again"] == r["deser"] == r["fresh"]
    assert r["restored_inputs"] == r["saved_inputs"]
    assert r["restored_out"] == r["at_save"]
    assert np.max(np.abs(np.subtract(r["first"], r["at_save"]))) > 0.0


BAD_VALUES_HOST = '''
    path = {path!r}
    cases = {cases}
    report = {{}}
    for label, (phase, kind, values) in cases.items():
        h = Host(path, label)
        h.fmu.setupExperiment(startTime=0.0)
        h.fmu.enterInitializationMode()
        status = 0
        if phase == "set":
            status = expect_failure(h.set, values)
        else:
            h.set(values)
            status = expect_failure(h.fmu.exitInitializationMode)
        report[label] = {{"status": status, "log": [m for s, m in h.messages if s >= 3]}}
        h.free()
    # one instance that fails 20 times, then garbage collection, then it is used normally (this crashed
    # before the wrapper balanced pythonfmu's reference drop on exceptions; see fmus/fmu_support.py)
    import gc
    rep = Host(path, "repeat")
    rep.fmu.setupExperiment(startTime=0.0)
    rep.fmu.enterInitializationMode()
    slave = next(o for o in gc.get_objects()
                 if type(o).__name__.endswith("Fmu") and getattr(o, "instance_name", None) == "repeat")
    refs = lambda: [sys.getrefcount(x) for x in (type(slave), slave, slave.log_queue)]
    before = refs()
    statuses = [expect_failure(rep.set, {{{first_input!r}: nan}}) for _ in range(20)]
    after = refs()
    del slave
    gc.collect()
    rep.fmu.exitInitializationMode()
    rep.fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=0.01)
    report["repeat"] = {{"statuses": statuses, "refs_before": before, "refs_after": after,
                         "finite": bool(np.all(np.isfinite([v for v in rep.outputs().values()])))}}
    rep.free()
    gc.collect()
    # the process lives on: a new instance of the same FMU initialises and steps normally
    ok = Host(path, "after")
    ok.init()
    ok.fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=0.01)
    report["after"] = {{"finite": bool(np.all(np.isfinite([v for v in ok.outputs().values()])))}}
    print(json.dumps(report))
'''


def _bad_cases(name):
    first_input = "rz[2,3]" if name in THERMAL else "T0[3]"
    real_parameter = "heating.solar_flux" if name in THERMAL else "boom.radius"
    cases = {
        "nan_input": ("set", "Real", {first_input: float("nan")}),
        # refused by the setter since issue 15 (the range is in fmus/parameters.toml), before: at exit
        "negative_length": ("set", "Real", {"boom.initial_length": -1.0}),
        "infinite_parameter": ("set", "Real", {real_parameter: float("inf")}),
        "wrong_elements": ("set", "Integer", {"boom.elements": 7}),
    }
    if name == "BoomStructure":
        cases["unknown_hub"] = ("set", "String", {"effects.hub": "wobbly"})
        cases["unknown_spin_start"] = ("set", "String", {"hub.spin_start": "wobbly"})
        cases["unknown_bending_strain"] = ("set", "String", {"boom.bending_strain": "elastic-line"})
        # the steady-spin start has no tip deflection: rejected when the model is built, naming both keys
        cases["steady_spin_with_deflection"] = ("exit", "String", {"hub.spin_start": "steady"})
    expected = {
        "nan_input": (first_input, "nan"),
        "negative_length": ("boom.initial_length", "-1"),
        "infinite_parameter": (real_parameter, "inf"),
        "wrong_elements": ("boom.elements", "7"),
        "unknown_hub": ("effects.hub", "wobbly"),
        "unknown_spin_start": ("hub.spin_start", "wobbly"),
        "unknown_bending_strain": ("boom.bending_strain", "elastic-line"),
        "steady_spin_with_deflection": ("boom.initial_tip_deflection", "0.001"),
    }
    return cases, expected


@pytest.mark.parametrize("name", list(WRAPPERS))
def test_bad_values_fail_the_call_and_the_host_survives(built, tmp_path, name):
    """A NaN input, a negative length, an infinite parameter, a wrong element count and (structure) an unknown
    hub mode, spin start or bending strain, or a steady-spin start with the default 1 mm tip deflection, each make the FMI call fail: fmpy raises FMICallException with status fmi2Fatal (4). With
    pythonfmu 0.7.0 that is the status of any Python exception; fmi2Error (3) is not reachable from Python.
    The logged message names the variable and the value. An instance that failed 20 times still works after
    a garbage collection, the reference counts of its class, itself and its log queue are unchanged (pythonfmu
    drops one each per exception unless the wrapper compensates), and a new instance in the same process
    initialises and steps normally."""
    need(name)
    cases, expected = _bad_cases(name)
    first_input = next(iter(cases["nan_input"][2]))
    code = BAD_VALUES_HOST.format(path=str(built[name]), cases=repr(cases), first_input=first_input)
    r = run_host(code, tmp_path)
    for label in cases:
        status, log = r[label]["status"], " ".join(r[label]["log"])
        assert status in (3, 4), (label, r[label])
        variable, value = expected[label]
        assert variable in log and value in log, (label, log)
    assert r["repeat"]["statuses"] == [4] * 20 and r["repeat"]["finite"]
    assert r["repeat"]["refs_after"] == r["repeat"]["refs_before"]
    assert r["after"]["finite"]


def test_five_element_build_has_six_nodes(tmp_path):
    """Built for n = 5, every node array has 6 nodes (T0[1..6], rz[1..6,1..3]), boom.elements starts at 5, the
    FMUs validate, and BoomThermal runs a step publishing T0[6]."""
    need("BoomStructure", "BoomThermal")
    names = ["BoomStructure", "BoomThermal"]
    paths = build_fmus.build_all(elements=5, out_dir=tmp_path / "fmus5", only=names)
    for name, path in paths.items():
        assert validate_fmu(str(path)) == [], name
        md = model_description(path)
        by_name = {v.name: v for v in md.modelVariables}
        assert int(by_name["boom.elements"].start) == 5
        for base in ("T0", "T1", "T2"):
            assert [n for n in by_name if n.startswith(base + "[")] == [f"{base}[{k}]" for k in range(1, 7)]
        assert [n for n in by_name if n.startswith("rz[")] == \
            [f"rz[{k},{i}]" for k in range(1, 7) for i in range(1, 4)]
    if "BoomThermal" in paths:
        r = run_host(f'''
            from fmpy import simulate_fmu
            res = simulate_fmu({str(paths["BoomThermal"])!r}, stop_time=0.01, output_interval=0.01)
            print(json.dumps({{"names": list(res.dtype.names), "T0_6": float(res["T0[6]"][-1])}}))
        ''', tmp_path / "host")
        assert "T0[7]" not in r["names"] and math.isfinite(r["T0_6"])


C_HOST = Path(__file__).parent / "c_host" / "boom_thermal_host.c"   # the generic host of test_c_host.py


def test_non_python_host_loads_the_fmu(built, tmp_path):
    """docs/fmus.md, 'non-Python host': a C program (no Python in it) dlopens BoomThermal's binary with
    libpython preloaded and PYTHONHOME/PYTHONPATH pointing at an interpreter with numpy and scipy. After
    10 steps of 0.1 s at L = 7.5 m, its tip T0 must equal, bit for bit, fmpy's for the same calls."""
    need("BoomThermal")
    import sysconfig
    cc = shutil.which("cc") or shutil.which("gcc")
    libpython = Path(sysconfig.get_config_var("LIBDIR") or "") / (sysconfig.get_config_var("LDLIBRARY") or "")
    if cc is None or not libpython.name.endswith(".so") or not libpython.is_file():
        pytest.skip("needs a C compiler and a shared libpython")
    fmu = built["BoomThermal"]
    unzipped = tmp_path / "BoomThermal"
    with zipfile.ZipFile(fmu) as zf:
        zf.extractall(unzipped)
    md = model_description(fmu)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    headers = Path(fmpy.__file__).parent / "c-code"
    subprocess.run([cc, "-I", str(headers), str(C_HOST), "-ldl", "-o", str(tmp_path / "host")],
                   check=True, capture_output=True, timeout=60)
    site = [p for p in sys.path if p.endswith("site-packages")]
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTHON")}
    env.update(LD_PRELOAD=str(libpython), PYTHONHOME=sys.base_prefix, PYTHONPATH=os.pathsep.join(site))
    proc = subprocess.run([str(tmp_path / "host"), str(unzipped / "binaries" / "linux64" / "BoomThermal.so"),
                           (unzipped / "resources").as_uri(), md.guid, "10", "0.1",
                           f"set:{vr['boom.initial_length']}=7.5", f"get:{vr['T0[11]']}"],
                          env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    c_tip = float(proc.stdout.strip())
    r = run_host(f'''
        h = Host({str(fmu)!r})
        h.init({{"boom.initial_length": 7.5}})
        t = 0.0
        for _ in range(10):
            h.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=0.1)
            t += 0.1
        print(json.dumps({{"tip": h.get(["T0[11]"])[0]}}))
    ''', tmp_path / "fmpy")
    assert c_tip == r["tip"]
    assert c_tip != 290.0, "the tip must have heated"


def test_thermal_fmu_alone_matches_the_far_field_closed_form(built, tmp_path):
    """BoomThermal alone, L = 7.5 m (boom.initial_length), beta = 60 deg (heating.incidence_deg), straight boom.

    Far from the root (the tip node is 7.5 m away; the diffusion length over 2 s is ~3 mm), the field is uniform
    along x, so conduction and K_c vanish. Eqs. (37), (41), summed over a uniform field, reduce to the ODEs
        rho c dT0/dt = alpha_s S/(pi h) - sigma eps T0^4/h
        rho c dT1/dt = alpha_s S/(2 h) - (k_phi/R^2 + 4 sigma eps T0^3/h) T1,    S = S0 cos(beta),
    which scipy integrates to 1e-12 here. Measured agreement of the FMU's tip node: 3.8e-6 relative on the
    increments T0 - 290 K and T1 (Wilson-theta, sub-step control at 0.05 K). Tolerance 1e-4: a wrapper mistake
    (degrees passed as radians, a parameter not routed, a wrong node) changes them by more than 1e-2.
    Also: the root node stays at heating.root_temperature, and the boom_length input follows boom.initial_length
    when the host does not set it."""
    need("BoomThermal")
    from scipy.integrate import solve_ivp
    r = run_host(f'''
        h = Host({str(built["BoomThermal"])!r})
        h.init({{"boom.initial_length": 7.5, "heating.incidence_deg": 60.0}})
        length_input = h.get(["boom_length"])[0]
        t, rows = 0.0, []
        for _ in range(20):
            h.fmu.doStep(currentCommunicationPoint=t, communicationStepSize=0.1)
            t += 0.1
            rows.append([t] + h.get(["T0[11]", "T1[11]", "T0[1]", "T1[1]"]))
        print(json.dumps({{"rows": rows, "length_input": length_input}}))
    ''', tmp_path)
    rows = np.array(r["rows"])
    sigma, eps, alpha, S0, h, rho_c, k_phi, R = 5.670374419e-8, 0.13, 0.5, 1350.0, 2.03e-4, 8026.0 * 502.0, 16.6, 9.53e-3
    S = S0 * math.cos(math.radians(60.0))

    def rates(t, y):
        T0, T1 = y
        return [(alpha * S / (math.pi * h) - sigma * eps * T0**4 / h) / rho_c,
                (alpha * S / (2 * h) - (k_phi / R**2 + 4 * sigma * eps * T0**3 / h) * T1) / rho_c]

    ref = solve_ivp(rates, (0.0, rows[-1, 0]), [290.0, 0.0], t_eval=rows[:, 0], rtol=1e-12, atol=1e-12).y
    np.testing.assert_allclose(rows[:, 1] - 290.0, ref[0] - 290.0, rtol=1e-4)
    np.testing.assert_allclose(rows[:, 2], ref[1], rtol=1e-4)
    assert np.all(rows[:, 3] == 290.0) and np.all(rows[:, 4] == 0.0)
    assert r["length_input"] == 7.5


def test_structure_fmu_converts_the_spin_rate(built, tmp_path):
    """hub.spin_rate_rpm = 3 rpm must reach the kernel as Omega = 3 * 2 pi/60 rad/s. At t = 0, the whole
    spacecraft turns rigidly about the hub axis, so the kinetic energy is (1/2) I Omega^2 with
    I = m_hub R_hub^2/2 (Eq. 29: m R^2/4 on each of u and v) + m_tip (R_hub + L0)^2
    + rho A ((R_hub + L0)^3 - R_hub^3)/3 (A = 2 pi R h), that is 27.9489 J. Neglected: the section's own
    rotary inertia and the 1 mm tip deflection, together below 1e-7 of I (measured agreement 5e-8).
    Tolerance 1e-6; passing rpm as rad/s would give 91 times the energy."""
    need("BoomStructure")
    r = run_host(f'''
        h = Host({str(built["BoomStructure"])!r})
        h.init({{"hub.spin_rate_rpm": 3.0}})
        print(json.dumps({{"ke": h.get(["kinetic_energy"])[0]}}))
    ''', tmp_path)
    omega = 3.0 * 2.0 * math.pi / 60.0
    rho_a = 8026.0 * 2.0 * math.pi * 9.53e-3 * 2.03e-4
    inertia = 500.0 * 1.5**2 / 2.0 + 1.5 * 1.6**2 + rho_a * (1.6**3 - 1.5**3) / 3.0
    assert r["ke"] == pytest.approx(0.5 * inertia * omega**2, rel=1e-6)


def test_alternative_thermal_fmus_alone(built, tmp_path):
    """The two alternative thermal FMUs, one step of 0.5 s each, straight boom, L = 7.5 m, beta = 0.

    BoomThermalQuasiSteady: steady Eqs. (37), (41). Far from the root, a uniform field solves them exactly:
    the radiative equilibrium sigma eps T0^4 = alpha_s S0/pi (413.2 K) and
    T1 = alpha_s S0/(2h) / (k_phi/R^2 + 4 sigma eps T0^3/h) (8.6 K). The root condition disturbs node k by
    about r^(k-1) of the far-field value, where r is the decay ratio of the tridiagonal stencil. For T0 the
    stencil is K_x against the lumped radiation, |r| < 1e-2, so the tip node (k = 11) is exact to the Newton
    tolerance: 1e-9 relative. For T1 the consistent K_phi = k_phi/(6R^2)[[2,1],[1,2]] couples neighbours with
    1/4 of its diagonal: with 4K_r the diagonal/off-diagonal ratio is 4.34, so |r| = 0.244 and
    |r|^10 = 7e-7 (measured 1.5e-6 with the reflection at the free tip). Tolerance 1e-5 relative.
    The root node keeps 290 K.
    BoomThermalPrescribed with heating.prescribed_T0 = 300 K and prescribed_T1 = 5 K: T0 = 300, T1 = 5 at
    nodes 2..n+1, (290, 0) at the root, and T2 = 0, exactly."""
    need("BoomThermalQuasiSteady", "BoomThermalPrescribed")
    r = run_host(f'''
        out = {{}}
        for name, params in (("BoomThermalQuasiSteady", {{"boom.initial_length": 7.5}}),
                             ("BoomThermalPrescribed", {{"boom.initial_length": 7.5, "heating.prescribed_T0": 300.0,
                                                         "heating.prescribed_T1": 5.0}})):
            h = Host({json.dumps({k: str(v) for k, v in built.items()})}[name], name)
            h.init(params)
            h.fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=0.5)
            out[name] = {{k: h.get(h.names(k)) for k in ("T0", "T1", "T2")}}
        print(json.dumps(out))
    ''', tmp_path)
    sigma, eps, alpha, S0, h, k_phi, R = 5.670374419e-8, 0.13, 0.5, 1350.0, 2.03e-4, 16.6, 9.53e-3
    T_eq = (alpha * S0 / (math.pi * sigma * eps)) ** 0.25
    T1_eq = alpha * S0 / (2 * h) / (k_phi / R**2 + 4 * sigma * eps * T_eq**3 / h)
    qs = r["BoomThermalQuasiSteady"]
    assert qs["T0"][-1] == pytest.approx(T_eq, rel=1e-9)
    assert qs["T1"][-1] == pytest.approx(T1_eq, rel=1e-5)
    assert qs["T0"][0] == 290.0 and qs["T1"][0] == 0.0 and qs["T2"] == [0.0] * 11
    pr = r["BoomThermalPrescribed"]
    assert pr["T0"] == [290.0] + [300.0] * 10
    assert pr["T1"] == [0.0] + [5.0] * 10
    assert pr["T2"] == [0.0] * 11


def test_solver_failure_is_a_discard_that_keeps_the_state(built, tmp_path):
    """A solver failure is a step that cannot be done, not a bad value. BoomThermalQuasiSteady with
    boom.emissivity = 0 and boom.conductivity_axial = 0 has no heat sink, so its steady Newton system is singular
    and the kernel raises ThermalSolverError. fmi2DoStep must then return fmi2Discard (2) and log (status error)
    why and at which time. fmi2LastSuccessfulTime must be the start of the step, and the outputs must still be
    those of the initial state (T0 = 290 K everywhere)."""
    need("BoomThermalQuasiSteady")
    r = run_host(f'''
        from fmpy.fmi2 import fmi2LastSuccessfulTime
        h = Host({str(built["BoomThermalQuasiSteady"])!r})
        h.init({{"boom.emissivity": 0.0, "boom.conductivity_axial": 0.0}})
        status = expect_failure(h.fmu.doStep, 0.0, 0.1)
        print(json.dumps({{"status": status, "last": h.fmu.getRealStatus(fmi2LastSuccessfulTime),
                           "T0": h.get(h.names("T0")), "log": [m for s, m in h.messages if s == 3]}}))
    ''', tmp_path, timeout=60)
    assert r["status"] == 2
    assert r["last"] == 0.0
    assert r["T0"] == [290.0] * 11
    assert any("state stays at t = 0 s" in m and "heat sink" in m for m in r["log"]), r["log"]


def test_thermal_fmus_share_fmus_thermal_safely(built, tmp_path):
    """BoomThermal and BoomThermalQuasiSteady both ship fmus.thermal, and the copy imported first is used.

    (i) BoomThermal is loaded and stepped (it imports fmus.thermal.tube_heat only), then its extraction folder
    is deleted, as fmpy.simulate_fmu does. A QuasiSteady FMU loaded afterwards must still import
    fmus.thermal.alternatives, from its own copy, and step. (ii) A second QuasiSteady build, from sources whose
    tube_heat.py differs by one comment line, is then loaded in the same process. It runs the wrapper and the
    kernel imported first, so it must log two warnings: one that the wrapper comes from another build, and one
    naming tube_heat.py. The QuasiSteady FMU built from the same sources as BoomThermal must log none."""
    need("BoomThermal", "BoomThermalQuasiSteady")
    copy = tmp_path / "repo"
    shutil.copytree(REPO / "fmus", copy / "fmus", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy2(REPO / "build_fmus.py", copy / "build_fmus.py")
    with open(copy / "fmus" / "thermal" / "tube_heat.py", "a", encoding="utf-8") as f:
        f.write("\n# a different build\n")
    subprocess.run([sys.executable, str(copy / "build_fmus.py"), "--only", "BoomThermalQuasiSteady",
                    "--out", str(tmp_path / "other")], check=True, capture_output=True, timeout=120)
    r = run_host(f'''
        import shutil
        first = Host({str(built["BoomThermal"])!r}, "first")
        first.init()
        first.fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=0.1)
        shutil.rmtree(first.dir)
        report = {{}}
        for label, path in (("same", {str(built["BoomThermalQuasiSteady"])!r}),
                            ("other", {str(tmp_path / "other" / "BoomThermalQuasiSteady.fmu")!r})):
            h = Host(path, label)
            h.init()
            h.fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=0.1)
            report[label] = {{"warnings": [m for s, m in h.messages if s == 1], "T0_tip": h.get(["T0[11]"])[0]}}
        report["alternatives"] = sys.modules["fmus.thermal.alternatives"].__file__
        print(json.dumps(report))
    ''', tmp_path / "host")
    assert r["same"]["warnings"] == []
    wrapper_warning, kernel_warning = r["other"]["warnings"]
    assert "another build of this FMU" in wrapper_warning
    assert "tube_heat.py differ" in kernel_warning
    assert r["alternatives"].endswith("resources/fmus/thermal/alternatives.py")
    assert math.isfinite(r["same"]["T0_tip"]) and math.isfinite(r["other"]["T0_tip"])
