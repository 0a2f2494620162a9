"""The FMUs in hosts with no Python in them, started with a clean environment (issue 14).

The C hosts in ``tests/c_host/`` are compiled with the machine's C compiler (``cc`` or ``gcc``; the tests skip,
naming it, when there is none) and run under ``env -i`` with only ``PATH`` (the system's, no venv, no pyenv
shims) and ``HOME``: no ``LD_PRELOAD``, no ``PYTHONHOME``, no ``PYTHONPATH``. The FMU binary loads libpython
itself (``build_fmus.py`` adds it as DT_NEEDED with its RUNPATH) and ``resources/<script>_boot.py`` puts the
build venv's standard library and site-packages on ``sys.path`` (``fmus/fmu_boot.py``).

1. ``boom_thermal_host.c`` (one FMU in-process) against fmpy driving the same unpacked FMU with the same calls,
   for BoomThermal (n = 2, L = 7.5 m, beta = 60 deg, every rz = (0, 0.6, 0.8), 10 steps of 0.1 s; tip T0, T1)
   and BoomStructure (n = 10, L(0) = 1 m, 0.01 m initial tip deflection, other parameters at their defaults,
   10 steps of 0.01 s; tip deflections and boom length). Expected: bit-identical (``==`` on 17-digit values). Same binary, same Python
   kernels, same calls: any difference would be a different interpreter, numpy or code path.
   Discrimination: the thermal run with straight rz differs; the tip has heated; the structural tip moved.
2. ``proxy_master.c``: a master that forks one process per FMU (proxy mode) and couples them with Jacobi,
   on scenes/heated_cantilever.toml cut to 20 s. Expected: the tip history of ``boomsim run`` with
   ``--set run.coupling=jacobi`` (the orchestrator's Jacobi in one Python process) to 1e-9 of the peak.
   The same FMUs, inputs and step times give the same floating-point operations; measured difference: 0.
   ``two_fmus_host.c``: both FMUs in one process without Python give what each gives alone.
3. The recorded Python or numpy made unavailable: ``fmi2Instantiate`` returns NULL (or the binary does not load)
   with a message naming what is missing and how to fix it, and the host exits normally with its own status.
"""
from __future__ import annotations

import csv
import json
import os
import shutil
import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path

import pytest

fmpy = pytest.importorskip("fmpy")
pytest.importorskip("pythonfmu")

from orchestrator import fmu_cache        # noqa: E402

HERE = Path(__file__).resolve().parent
REPO = HERE.parent
SINGLE = HERE / "c_host" / "boom_thermal_host.c"
PROXY = HERE / "c_host" / "proxy_master.c"
TWO = HERE / "c_host" / "two_fmus_host.c"
SCENE = REPO / "scenes" / "heated_cantilever.toml"
TIMEOUT = 300                              # s per child process
#: What a login shell gives: the system PATH (no venv, no pyenv shims) and HOME. Nothing Python-related.
CLEAN_ENV = {"PATH": "/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin",
             "HOME": os.environ.get("HOME", "/root")}

THERMAL = dict(elements=2, steps=10, dt=0.1, params={"boom.initial_length": 7.5, "heating.incidence_deg": 60.0},
               rz=(0.0, 0.6, 0.8), outputs=("T0[3]", "T1[3]"))
STRUCTURE = dict(elements=10, steps=10, dt=0.01,
                 params={"boom.initial_length": 1.0, "boom.initial_tip_deflection": 0.01},
                 outputs=("tip_deflection_z", "tip_deflection_y", "boom_length"))
PROXY_END = 20.0                           # s of the heated cantilever (the scene runs 300 s)


def _compile(cc, source, exe):
    headers = Path(fmpy.__file__).parent / "c-code"          # fmi2Functions.h etc., shipped by fmpy
    subprocess.run([cc, "-O2", "-ffp-contract=off", "-Wall", "-I", str(headers), str(source), "-ldl", "-o", str(exe)],
                   check=True, capture_output=True, timeout=120)
    return exe


@pytest.fixture(scope="module")
def hosts(tmp_path_factory):
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.skip("no C compiler: neither cc nor gcc is on PATH, so tests/c_host/*.c cannot be compiled")
    tmp = tmp_path_factory.mktemp("c_host")
    return {"single": _compile(cc, SINGLE, tmp / "boom_thermal_host"),
            "proxy": _compile(cc, PROXY, tmp / "proxy_master"), "two": _compile(cc, TWO, tmp / "two_fmus_host"),
            "tmp": tmp, "cache": tmp / "cache"}


def _unpacked(hosts, name, elements):
    fmu = fmu_cache.built_fmus([name], elements, hosts["cache"])[name]
    folder = hosts["tmp"] / f"{name}-{elements}"
    if not folder.is_dir():
        with zipfile.ZipFile(fmu) as zf:
            zf.extractall(folder)
    return fmu, folder, fmpy.read_model_description(str(fmu))


def _values(md, case, with_rz=True):
    vr = {v.name: v.valueReference for v in md.modelVariables}
    values = {vr[k]: v for k, v in case["params"].items()}
    if "rz" in case and with_rz:
        for k in range(1, case["elements"] + 2):
            for i, c in enumerate(case["rz"], start=1):
                values[vr[f"rz[{k},{i}]"]] = c
    return values


def _run_single(hosts, folder, md, case, env, with_rz=True):
    vr = {v.name: v.valueReference for v in md.modelVariables}
    args = [str(hosts["single"]), str(folder / "binaries" / "linux64" / f"{md.coSimulation.modelIdentifier}.so"),
            (folder / "resources").as_uri(), md.guid, str(case["steps"]), repr(case["dt"])]
    args += [f"set:{k}={v!r}" for k, v in _values(md, case, with_rz).items()]
    args += [f"get:{vr[n]}" for n in case["outputs"]]
    return subprocess.run(args, env=env, capture_output=True, text=True, timeout=TIMEOUT)


def _fmpy_run(hosts, folder, md, case, with_rz=True) -> list[float]:
    """The same calls through fmpy, in a child process that leaves with os._exit (docs/fmus.md)."""
    vr = {v.name: v.valueReference for v in md.modelVariables}
    script = hosts["tmp"] / f"fmpy_{md.modelName}_{int(with_rz)}.py"
    script.write_text(textwrap.dedent(f"""
        import json, os, sys
        from fmpy.fmi2 import FMU2Slave
        fmu = FMU2Slave(guid={md.guid!r}, unzipDirectory={str(folder)!r},
                        modelIdentifier={md.coSimulation.modelIdentifier!r}, instanceName="fmpy_host")
        fmu.instantiate()
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        values = {json.dumps({str(k): v for k, v in _values(md, case, with_rz).items()})}
        for k, v in values.items():
            fmu.setReal([int(k)], [v])
        fmu.exitInitializationMode()
        for i in range({case['steps']}):
            fmu.doStep(currentCommunicationPoint=i * {case['dt']!r}, communicationStepSize={case['dt']!r})
        print(json.dumps(fmu.getReal({[vr[n] for n in case['outputs']]!r})))
        sys.stdout.flush()
        os._exit(0)
    """))
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTHON")}
    proc = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=TIMEOUT, env=env)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_thermal_fmu_in_a_clean_c_host_equals_fmpy(hosts):
    """BoomThermal in the C host, env -i (module docstring, 1): tip T0, T1 == fmpy's."""
    _, folder, md = _unpacked(hosts, "BoomThermal", THERMAL["elements"])
    proc = _run_single(hosts, folder, md, THERMAL, CLEAN_ENV)
    assert proc.returncode == 0, f"C host exited {proc.returncode}:\n{proc.stderr[-3000:]}"
    c_out = [float(line) for line in proc.stdout.split()]
    ref = _fmpy_run(hosts, folder, md, THERMAL)
    straight = _fmpy_run(hosts, folder, md, THERMAL, with_rz=False)
    print(f"C host tip T0, T1 = {c_out}; fmpy = {ref}; fmpy straight boom = {straight}")
    assert c_out == ref                                   # bit-identical: same binary, calls and inputs
    assert c_out[0] > 290.0, "the tip must have heated (1 s of sunlight)"
    assert c_out[0] != straight[0], "the rz inputs set by the C host must change the solar load"


def test_structural_fmu_in_a_clean_c_host_equals_fmpy(hosts):
    """BoomStructure in the C host, env -i (module docstring, 1): tip deflections == fmpy's."""
    _, folder, md = _unpacked(hosts, "BoomStructure", STRUCTURE["elements"])
    proc = _run_single(hosts, folder, md, STRUCTURE, CLEAN_ENV)
    assert proc.returncode == 0, f"C host exited {proc.returncode}:\n{proc.stderr[-3000:]}"
    c_out = [float(line) for line in proc.stdout.split()]
    ref = _fmpy_run(hosts, folder, md, STRUCTURE)
    print(f"C host tip z, y, L = {c_out}; fmpy = {ref}")
    assert c_out == ref
    assert 1.0 <= c_out[2] < 1.01, "boom.initial_length set by the C host (then the deployment ramp starts)"
    assert c_out[0] != 0.0 and c_out[0] != 0.01, "the tip must have moved from its initial deflection"


def test_the_embedded_interpreter_uses_the_build_venv(hosts):
    """BOOMSIM_FMU_TRACE=1 (fmu_boot.py): in the clean C host, numpy comes from this venv's site-packages, the
    standard library from this interpreter's base prefix, although the first python3 on the system PATH may be
    another installation (measured here: Debian's /usr/bin/python3, which the embedded interpreter guesses)."""
    _, folder, md = _unpacked(hosts, "BoomThermal", THERMAL["elements"])
    proc = _run_single(hosts, folder, md, THERMAL, dict(CLEAN_ENV, BOOMSIM_FMU_TRACE="1"))
    assert proc.returncode == 0, proc.stderr[-3000:]
    import numpy
    print(proc.stderr)
    assert f"numpy {numpy.__version__} from {os.path.dirname(numpy.__file__)}" in proc.stderr
    assert "opened with RTLD_GLOBAL" in proc.stderr
    assert f"'{Path(sys.base_prefix) / 'lib' / f'python{sys.version_info[0]}.{sys.version_info[1]}'}'" in proc.stderr


def test_two_fmus_in_one_clean_c_process(hosts):
    """two_fmus_host.c: BoomThermal and BoomStructure instantiated in one process without Python (an in-process
    master), then each stepped 10 x 0.01 s at its defaults. The second FMU shares the interpreter the first one
    started. Expected: each output equals, bit for bit, the same FMU run alone in boom_thermal_host.c (the FMUs
    are not coupled here, so nothing may change between the two set-ups)."""
    units = [_unpacked(hosts, "BoomThermal", THERMAL["elements"]), _unpacked(hosts, "BoomStructure", 10)]
    outputs = ["T0[3]", "tip_deflection_z"]
    args = [str(hosts["two"]), "10", "0.01"]
    alone = []
    for (_, folder, md), name in zip(units, outputs):
        vr = {v.name: v.valueReference for v in md.modelVariables}[name]
        binary = folder / "binaries" / "linux64" / f"{md.coSimulation.modelIdentifier}.so"
        args += [str(binary), (folder / "resources").as_uri(), md.guid, str(vr)]
        single = _run_single(hosts, folder, md, dict(params={}, steps=10, dt=0.01, outputs=(name,)), CLEAN_ENV)
        assert single.returncode == 0, single.stderr[-3000:]
        alone.append(float(single.stdout))
    proc = subprocess.run(args, env=CLEAN_ENV, capture_output=True, text=True, timeout=TIMEOUT)
    assert proc.returncode == 0, f"two-FMU host exited {proc.returncode}:\n{proc.stderr[-3000:]}"
    together = [float(x) for x in proc.stdout.split()]
    print(f"in one process: {together}; each alone: {alone}")
    assert together == alone
    assert together[0] > 290.0 and together[1] != 0.0


# ------------------------------------------------------------------------------------------------ proxy mode
def _proxy_plan(hosts, path, end_time=PROXY_END, coupling="jacobi"):
    """The plan file for proxy_master.c: the orchestrator's own start values, connections and step times."""
    from orchestrator import master
    from orchestrator.scene import load_scene
    scene = load_scene(SCENE, [f"run.coupling={coupling}", f"run.end_time={end_time!r}"])
    fmus = master.resolve_fmus(scene, hosts["cache"])
    parts = {role: master.Participant(role, p, key) for role, (p, key) in fmus.items()}
    plan = master.plan_connections(scene, parts)
    start = scene.start_values({r: p.md for r, p in parts.items()})
    steps = master._steps(end_time, scene["run.communication_step"])
    h_ns = round(scene["run.communication_step"] * 1e9)
    assert all(t == (i * h_ns) / 1e9 for i, (t, _) in enumerate(steps)), "the C host's step times"
    nodes = scene["boom.elements"] + 1
    recorded = {master.STRUCTURAL: ["tip_deflection_z", "tip_deflection_y"],
                master.THERMAL: [f"T0[{nodes}]", f"T1[{nodes}]"]}
    lines = [f"steps {len(steps)} {h_ns}", f"stop {end_time!r}", f"hold {scene['run.input_hold']}"]
    for role, ins, outs in ((master.STRUCTURAL, plan.t_to_s, plan.s_to_t), (master.THERMAL, plan.s_to_t, plan.t_to_s)):
        p = parts[role]
        folder = fmu_cache.unpacked(p.path, hosts["cache"])
        lines.append(f"fmu {role} {folder / 'binaries' / 'linux64' / (p.md.coSimulation.modelIdentifier + '.so')} "
                     f"{(folder / 'resources').as_uri()} {p.md.guid}")
        for name, value in start[role].items():
            v = p.vars[name]
            code = {"Real": "R", "Integer": "I", "Boolean": "B", "String": "S"}[v.type]
            text = repr(float(value)) if code == "R" else str(int(value)) if code in "IB" else str(value)
            lines.append(f"{code} {v.valueReference} {text}")
        lines.append(f"in {len(ins)} " + " ".join(str(p.vars[n].valueReference) for n in ins))
        out = list(outs) + recorded[role]
        lines.append(f"out {len(outs)} {len(out)} " + " ".join(str(p.vars[n].valueReference) for n in out))
    path.write_text("\n".join(lines) + "\n")
    return path, recorded


def test_proxy_master_jacobi_equals_boomsim_run(hosts, tmp_path):
    """Module docstring, 2: heated cantilever, 20 s, Jacobi; proxy_master.c (one process per FMU, clean env)
    against ``boomsim run --set run.coupling=jacobi``. Tolerance 1e-9 of the peak tip deflection (the issue's);
    the tip temperatures are compared too."""
    plan, recorded = _proxy_plan(hosts, tmp_path / "plan.txt")
    proc = subprocess.run([str(hosts["proxy"]), str(plan)], env=CLEAN_ENV, capture_output=True, text=True,
                          timeout=TIMEOUT)
    assert proc.returncode == 0, f"proxy master exited {proc.returncode}:\n{proc.stderr[-3000:]}"
    c_rows = [[float(x) for x in line.split()] for line in proc.stdout.splitlines()]
    out = tmp_path / "run"
    env = dict(os.environ, BOOMSIM_CACHE=str(hosts["cache"]))
    run = subprocess.run([sys.executable, "-m", "orchestrator", "run", str(SCENE), "--set", "run.coupling=jacobi",
                          "--set", f"run.end_time={PROXY_END!r}", "--out", str(out)],
                         env=env, capture_output=True, text=True, timeout=TIMEOUT, cwd=REPO)
    assert run.returncode == 0, run.stderr[-3000:]
    with open(out / "results.csv", newline="") as f:
        ref = list(csv.DictReader(f))
    names = recorded["structural"] + recorded["thermal"]
    assert len(c_rows) == len(ref) == round(PROXY_END / 0.04) + 1
    times = [r[0] for r in c_rows]
    assert times == [float(r["time"]) for r in ref]
    tip_c = [r[1] for r in c_rows]
    tip_ref = [float(r["tip_deflection_z"]) for r in ref]
    peak = max(abs(x) for x in tip_ref)
    err = max(abs(a - b) for a, b in zip(tip_c, tip_ref))
    t_err = max(abs(r[1 + names.index(f"T0[11]")] - float(q["T0[11]"])) for r, q in zip(c_rows, ref))
    print(f"peak |tip z| = {peak:.6g} m; max |C - boomsim| = {err:.3g} m (tip z), {t_err:.3g} K (tip T0)")
    assert peak > 1e-3, "the thermal shock must bend the boom"
    assert err <= 1e-9 * peak
    assert t_err <= 1e-9 * max(float(q["T0[11]"]) for q in ref)


# ------------------------------------------------------------------------------------------------ failures
def _venv_without_numpy(tmp):
    venv = tmp / "venv-no-numpy"
    if not venv.is_dir():
        subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(venv)], check=True, timeout=120,
                       env={k: v for k, v in os.environ.items() if not k.startswith("PYTHON")})
    return venv


def test_numpy_missing_gives_null_and_a_message(hosts, tmp_path):
    """BOOMSIM_FMU_PYTHON names a venv of this Python without numpy: fmi2Instantiate returns NULL after an FMI log
    message that names numpy and the fix; the C host exits with its own status 3 (no signal). Through the
    proxy master too: the FMU process reports it, the master exits 3."""
    venv = _venv_without_numpy(tmp_path)
    _, folder, md = _unpacked(hosts, "BoomThermal", THERMAL["elements"])
    env = dict(CLEAN_ENV, BOOMSIM_FMU_PYTHON=str(venv))
    proc = _run_single(hosts, folder, md, THERMAL, env)
    print(proc.stderr)
    assert proc.returncode == 3, proc.stderr[-3000:]          # "fmi2Instantiate failed", not a crash (< 0)
    assert "fmi2Instantiate failed" in proc.stderr
    log = [line for line in proc.stderr.splitlines() if line.startswith("[c_host 4]")]
    assert log, "the reason must come through the FMI logger (status fatal)"
    assert "numpy cannot be imported" in proc.stderr and "pip install numpy scipy" in proc.stderr
    assert str(venv) in proc.stderr
    plan, _ = _proxy_plan(hosts, tmp_path / "plan.txt")
    proxy = subprocess.run([str(hosts["proxy"]), str(plan)], env=env, capture_output=True, text=True, timeout=TIMEOUT)
    print(proxy.stderr[-2000:])
    assert proxy.returncode == 3 and "fmi2Instantiate returned NULL" in proxy.stderr
    assert "numpy cannot be imported" in proxy.stderr


def test_recorded_python_gone_fails_cleanly(hosts, tmp_path):
    """An FMU whose recorded Python is not on this machine (as if built elsewhere): its record points at
    /nonexistent/python and its binary's RUNPATH at /nonexistent/python/lib. Either the dynamic loader finds
    no libpython3.X.so.1.0 at all (the host's dlopen error names it), or it finds another one on the system path
    (this machine: Debian's) and the FMU then returns NULL from fmi2Instantiate with a message naming the missing
    folder. In both cases the host exits with its own status, not a signal."""
    fmu, folder, md = _unpacked(hosts, "BoomThermal", THERMAL["elements"])
    moved = tmp_path / "moved"
    shutil.copytree(folder, moved)
    record_path = moved / "resources" / "boomsim_python.json"
    record = json.loads(record_path.read_text())
    gone = "/nonexistent/python"
    base, prefix = record["base_prefix"], record["prefix"]
    for key in ("prefix", "base_prefix", "stdlib_dir", "libdir"):
        record[key] = record[key].replace(prefix, gone).replace(base, gone)
    record["stdlib"] = [p.replace(base, gone) for p in record["stdlib"]]
    record["site"] = [gone + "/lib/site-packages"]
    record["executable"] = gone + "/bin/python3"
    record_path.write_text(json.dumps(record))
    binary = moved / "binaries" / "linux64" / f"{md.coSimulation.modelIdentifier}.so"
    import build_fmus
    subprocess.run([build_fmus._patchelf(), "--set-rpath", gone + "/lib", str(binary)], check=True)
    proc = _run_single(hosts, moved, md, THERMAL, CLEAN_ENV)
    print(proc.stderr[-3000:])
    soname = json.loads((folder / "resources" / "boomsim_python.json").read_text())["soname"]
    if proc.returncode == 2:                   # the binary did not load
        assert "dlopen" in proc.stderr and soname in proc.stderr
    else:
        assert proc.returncode == 3, proc.stderr[-3000:]
        assert "is gone from this machine" in proc.stderr and gone in proc.stderr
        assert "BOOMSIM_FMU_PYTHON" in proc.stderr


def test_boomsim_fmu_python_names_a_working_venv(hosts):
    """BOOMSIM_FMU_PYTHON = this venv's folder (the run-time override, derived from pyvenv.cfg rather than the
    record): the clean C host gives fmpy's tip temperatures bit for bit, and the trace shows the override used."""
    if sys.prefix == sys.base_prefix:
        pytest.skip("the tests do not run in a venv")
    _, folder, md = _unpacked(hosts, "BoomThermal", THERMAL["elements"])
    env = dict(CLEAN_ENV, BOOMSIM_FMU_PYTHON=sys.prefix, BOOMSIM_FMU_TRACE="1")
    proc = _run_single(hosts, folder, md, THERMAL, env)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert f"from $BOOMSIM_FMU_PYTHON={sys.prefix}" in proc.stderr
    assert [float(x) for x in proc.stdout.split()] == _fmpy_run(hosts, folder, md, THERMAL)


def test_build_refuses_a_python_without_numpy(tmp_path, capsys):
    """build_fmus.py --python VENV: a venv without numpy is refused before anything is built, naming numpy and
    the fix; this venv's folder is accepted and described like the default (same site-packages, same libpython)."""
    import build_fmus
    venv = _venv_without_numpy(tmp_path)
    with pytest.raises(ValueError, match=r"numpy and scipy not installed there .*pip install numpy scipy"):
        build_fmus.target_python(venv)
    with pytest.raises(SystemExit) as exit_info:
        build_fmus.main(["--python", str(venv), "--out", str(tmp_path / "never")])
    assert exit_info.value.code == 2 and "numpy" in capsys.readouterr().err
    assert not (tmp_path / "never").exists()
    default = build_fmus.target_python()
    named = build_fmus.target_python(Path(sys.prefix))
    for key in ("site", "stdlib", "libdir", "soname", "base_prefix", "version"):
        assert named[key] == default[key], key
    assert default["packages"]["numpy"] and default["soname"].startswith("libpython3")
