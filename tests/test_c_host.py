"""BoomThermal in a non-Python FMI host: ``tests/c_host/boom_thermal_host.c`` against fmpy.

The C host (no Python in it) is compiled with the machine's C compiler and run with exactly the set-up that
docs/fmus.md and docs/ecosystem.md tell users: ``LD_PRELOAD`` = the shared libpython of this interpreter,
``PYTHONHOME`` = its ``sys.base_prefix``, ``PYTHONPATH`` = the venv's site-packages (numpy, scipy).

Problem: BoomThermal built for 2 elements (3 nodes), ``boom.initial_length`` = 7.5 m,
``heating.incidence_deg`` = 60 deg, every section axis ``rz[k]`` tilted to (0, 0.6, 0.8) (a deformed boom,
set as held inputs in initialization mode), 10 steps of 0.1 s; outputs T0 and T1 at the tip (k = 3).

Expected: bit-identical to fmpy driving the same FMU with the same calls (same binary, same Python kernel,
same inputs, same t_i = i * 0.1): the comparison is ``==`` on the printed 17-digit values, which round-trip
the doubles.  Discrimination: the same fmpy run with the inputs ``rz`` left at their start values (straight
boom) must give a different tip temperature, so the C host's input setting is shown to take effect, and the
tip must have heated above the initial 290 K.
"""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
import textwrap
import zipfile
from pathlib import Path

import pytest

fmpy = pytest.importorskip("fmpy")
pytest.importorskip("pythonfmu")

from orchestrator import fmu_cache        # noqa: E402

HERE = Path(__file__).resolve().parent
SOURCE = HERE / "c_host" / "boom_thermal_host.c"
ELEMENTS = 2
STEPS, DT = 10, 0.1                        # s
PARAMS = {"boom.initial_length": 7.5, "heating.incidence_deg": 60.0}
RZ = (0.0, 0.6, 0.8)                       # tilted unit section axis, every node
OUTPUTS = ("T0[3]", "T1[3]")
TIMEOUT = 120                              # s per child process


def _libpython() -> Path | None:
    lib = Path(sysconfig.get_config_var("LIBDIR") or "") / (sysconfig.get_config_var("LDLIBRARY") or "")
    return lib if lib.name.endswith(".so") and lib.is_file() else None


@pytest.fixture(scope="module")
def setup(tmp_path_factory):
    """Compiled host, unpacked 2-element BoomThermal and its modelDescription."""
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        pytest.skip("no C compiler (cc/gcc)")
    if _libpython() is None:
        pytest.skip("this Python has no shared libpython (built without --enable-shared)")
    tmp = tmp_path_factory.mktemp("c_host")
    exe = tmp / "boom_thermal_host"
    headers = Path(fmpy.__file__).parent / "c-code"          # fmi2Functions.h etc., shipped by fmpy
    subprocess.run([cc, "-O0", "-Wall", "-I", str(headers), str(SOURCE), "-ldl", "-o", str(exe)],
                   check=True, capture_output=True, timeout=60)
    fmu = fmu_cache.built_fmus(["BoomThermal"], ELEMENTS, tmp / "cache")["BoomThermal"]
    unzipped = tmp / "BoomThermal"
    with zipfile.ZipFile(fmu) as zf:
        zf.extractall(unzipped)
    md = fmpy.read_model_description(str(fmu))
    return {"exe": exe, "dir": unzipped, "md": md, "tmp": tmp}


def _values(md, with_rz: bool) -> dict[int, float]:
    vr = {v.name: v.valueReference for v in md.modelVariables}
    values = {vr[k]: v for k, v in PARAMS.items()}
    if with_rz:
        for k in range(1, ELEMENTS + 2):
            for i, c in enumerate(RZ, start=1):
                values[vr[f"rz[{k},{i}]"]] = c
    return values


def _fmpy_run(setup, with_rz: bool) -> list[float]:
    """The same calls through fmpy, in a child process that leaves with os._exit (docs/fmus.md)."""
    md = setup["md"]
    vr = {v.name: v.valueReference for v in md.modelVariables}
    script = setup["tmp"] / f"fmpy_host_{int(with_rz)}.py"
    script.write_text(textwrap.dedent(f"""
        import json, os, sys
        from fmpy.fmi2 import FMU2Slave
        fmu = FMU2Slave(guid={md.guid!r}, unzipDirectory={str(setup['dir'])!r},
                        modelIdentifier={md.coSimulation.modelIdentifier!r}, instanceName="fmpy_host")
        fmu.instantiate()
        fmu.setupExperiment(startTime=0.0)
        fmu.enterInitializationMode()
        values = {json.dumps({str(k): v for k, v in _values(md, with_rz).items()})}
        for k, v in values.items():
            fmu.setReal([int(k)], [v])
        fmu.exitInitializationMode()
        for i in range({STEPS}):
            fmu.doStep(currentCommunicationPoint=i * {DT!r}, communicationStepSize={DT!r})
        out = fmu.getReal({[vr[n] for n in OUTPUTS]!r})
        print(json.dumps(out))
        sys.stdout.flush()
        os._exit(0)
    """))
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
    proc = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=TIMEOUT, env=env)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_c_host_equals_fmpy_bit_for_bit(setup):
    """C host vs fmpy, same calls (module docstring): tip T0 and T1 identical (==, 17-digit round trip)."""
    md = setup["md"]
    vr = {v.name: v.valueReference for v in md.modelVariables}
    site = [p for p in sys.path if p.endswith("site-packages") and Path(p).is_dir()]
    env = {k: v for k, v in os.environ.items() if not k.startswith("PYTHON")}
    env.update(LD_PRELOAD=str(_libpython()), PYTHONHOME=sys.base_prefix, PYTHONPATH=os.pathsep.join(site))
    args = [str(setup["exe"]), str(setup["dir"] / "binaries" / "linux64" / f"{md.coSimulation.modelIdentifier}.so"),
            (setup["dir"] / "resources").as_uri(), md.guid, str(STEPS), repr(DT)]
    args += [f"set:{k}={v!r}" for k, v in _values(md, True).items()]
    args += [f"get:{vr[n]}" for n in OUTPUTS]
    proc = subprocess.run(args, env=env, capture_output=True, text=True, timeout=TIMEOUT)
    assert proc.returncode == 0, f"C host exited {proc.returncode}:\n{proc.stderr[-3000:]}"
    c_out = [float(line) for line in proc.stdout.split()]
    ref = _fmpy_run(setup, with_rz=True)
    straight = _fmpy_run(setup, with_rz=False)
    print(f"C host tip T0, T1 = {c_out}; fmpy = {ref}; fmpy straight boom = {straight}")
    assert c_out == ref                                   # bit-identical: same binary, calls and inputs
    assert c_out[0] > 290.0, "the tip must have heated (1 s of sunlight)"
    assert c_out[0] != straight[0], "the rz inputs set by the C host must change the solar load"
