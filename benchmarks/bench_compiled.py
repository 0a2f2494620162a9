"""The compiled structural kernel (beam_kernels_nb, numba) against the numpy reference: prints, asserts nothing.

1. Problem-side calls of one Newton iteration (forces, mass_product, constraint_residual; and the three fused as
   newton_residual) and of one iteration matrix (saddle_values), numpy vs compiled, us per call, at 5/10/20/40/80 elements: the heated section-4
   boom (free hub, 3 rpm, deploying at t = 3 s), random state.  CPU time of the process (time.process_time:
   on a shared machine the wall clock also counts the time other processes hold the core), best of 5
   repeats, numpy and compiled alternated in each repeat.
2. The 10-element section-4 run (0-10 s, no heat, free hub at 3 rpm, adaptive steps, the bench_section4
   settings), both ways, alternated twice in this process: wall and CPU time per accepted sub-step, and the CPU
   time spent in the problem-side calls (timed by wrapping them on the problem instance: ~0.5 us per call
   added to both).
3. (``fmu``) The structural FMU as build_fmus.py builds it (10 elements), hosted by fmpy in a fresh process:
   instantiate + exitInitializationMode + one doStep with an empty BOOMSIM_CACHE (the first-ever run on a
   machine: it compiles), then again in a new process with that cache (warm), and once with BOOMSIM_NUMBA=0;
   prints the times, the FMU's log lines and whether the instance runs the compiled path (its Python object,
   found with gc: pythonfmu runs the slave in the host's interpreter).

    .venv/bin/python benchmarks/bench_compiled.py            # 1 and 2, ~1-2 min; BOOMSIM_CACHE as for any run
    .venv/bin/python benchmarks/bench_compiled.py fmu        # 3, ~1 min (builds the FMU into a temporary folder)

Timings depend on the machine and its load: compare the ratios within one run.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from fmus.structural import assembly                                                   # noqa: E402
from fmus.structural.assembly import BoomStructure, StructuralConfig, StructuralInputs   # noqa: E402

SPIN_3RPM = 3.0 * 2.0 * np.pi / 60.0
CALLS = ("forces", "mass_product", "constraint_residual", "saddle_values")


def _state(model, rng):
    q = model.initial_state().alpha.q
    return q + 1e-4 * rng.standard_normal(q.size)


def per_call(n, repeats=5):
    cfg = StructuralConfig(elements=n, hub="free", spin_rate=SPIN_3RPM, thermal_loads=True)
    models = {"numpy": BoomStructure(cfg, compiled=False), "compiled": BoomStructure(cfg, compiled=True)}
    rng = np.random.default_rng(0)
    q = _state(models["numpy"], rng)
    v, a = rng.standard_normal(q.size), rng.standard_normal(q.size)
    lam = rng.standard_normal(models["numpy"].n_constraints)
    inputs = StructuralInputs(T0=np.full(n + 1, 300.0), T1=np.linspace(0.0, 5.0, n + 1), T2=np.zeros(n + 1))
    t = 3.0
    calls = {
        "forces": lambda p: p.forces(q, v, t, False),
        "mass_product": lambda p: p.mass_product(a, t),
        "constraint_residual": lambda p: p.constraint_residual(q, t, lam),
        "saddle_values": lambda p: p.saddle_values(q, v, lam, t, 1e3, 1.0, 1.0),
        "newton_residual": lambda p: p.newton_residual(q, v, a, lam, t),
    }
    best = {(name, way): np.inf for name in calls for way in models}
    for m in models.values():
        m.problem.inputs = inputs
    for _ in range(repeats):
        for name, call in calls.items():
            for way, m in models.items():
                p = m.problem
                call(p)
                reps = max(20, int(20000 / n)) if name != "saddle_values" else max(10, int(2000 / n))
                t0 = time.process_time()
                for _ in range(reps):
                    call(p)
                best[name, way] = min(best[name, way], (time.process_time() - t0) / reps)
    return best


def _timed_problem(problem, totals):
    """Wrap the problem's Newton-side calls on the instance, adding their wall time to ``totals``."""
    perf = time.process_time
    for name in CALLS:
        inner = getattr(problem, name)

        def timed(*args, _inner=inner, _name=name):
            t0 = perf()
            try:
                return _inner(*args)
            finally:
                totals[_name] += perf() - t0
        setattr(problem, name, timed)


def run(compiled, t_end=10.0, output_step=0.04):
    cfg = StructuralConfig(hub="free", spin_rate=SPIN_3RPM, thermal_loads=False, time_step=0.01)
    model = BoomStructure(cfg, compiled=compiled)
    totals = dict.fromkeys(CALLS, 0.0)
    state = model.initial_state()
    _timed_problem(model.problem, totals)
    n = cfg.elements
    inputs = StructuralInputs(T0=np.full(n + 1, 290.0), T1=np.zeros(n + 1), T2=np.zeros(n + 1))
    steps = iters = 0
    t0, c0 = time.perf_counter(), time.process_time()
    for k in range(1, int(round(t_end / output_step)) + 1):
        state = model.advance(state, k * output_step, inputs)
        steps += state.steps
        iters += state.newton_iterations
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    tip = model.outputs(state)["tip_deflection_z"]
    return wall, cpu, steps, iters, totals, tip


FMU_HOST = r'''
import gc, json, sys, time
from ctypes import byref
t_start = time.perf_counter()
from fmpy import read_model_description, extract
from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE, defaultCallbacks
from fmpy.logging import addLoggerProxy
path = sys.argv[1]
md = read_model_description(path)
folder = str(extract(path))
messages = []
cb = fmi2CallbackFunctions()
cb.logger = fmi2CallbackLoggerTYPE(lambda env, inst, status, cat, msg: messages.append((int(status), msg.decode())))
cb.allocateMemory, cb.freeMemory = defaultCallbacks.allocateMemory, defaultCallbacks.freeMemory
addLoggerProxy(byref(cb))
t0 = time.perf_counter()
fmu = FMU2Slave(guid=md.guid, unzipDirectory=folder, modelIdentifier=md.coSimulation.modelIdentifier,
                instanceName="bench")
fmu.instantiate(callbacks=cb, loggingOn=True)
fmu.setupExperiment(startTime=0.0)
fmu.enterInitializationMode()
t1 = time.perf_counter()
fmu.exitInitializationMode()
t2 = time.perf_counter()
fmu.doStep(currentCommunicationPoint=0.0, communicationStepSize=0.04)
t3 = time.perf_counter()
slave = next(o for o in gc.get_objects() if type(o).__name__ == "BoomStructureFmu")
print(json.dumps({"instantiate": t1 - t0, "initialize": t2 - t1, "first_step": t3 - t2, "process": t3 - t_start,
                  "compiled": bool(slave.model.problem.compiled), "log": messages}))
fmu.terminate()
fmu.freeInstance()
'''


def fmu_section():
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
    import build_fmus
    with tempfile.TemporaryDirectory(prefix="bench-compiled-") as tmp:
        t0 = time.perf_counter()
        path = build_fmus.build_all(elements=10, out_dir=Path(tmp) / "fmus", only=["BoomStructure"])["BoomStructure"]
        print(f"built {path.name} in {time.perf_counter() - t0:.1f} s")
        cache = Path(tmp) / "cache"
        for label, extra in (("first-ever (empty BOOMSIM_CACHE)", {}), ("warm (cache from the run above)", {}),
                             ("warm, second time", {}), ("BOOMSIM_NUMBA=0", {"BOOMSIM_NUMBA": "0"})):
            env = dict(os.environ, BOOMSIM_CACHE=str(cache), **extra)
            if not extra:
                env.pop("BOOMSIM_NUMBA", None)
            done = subprocess.run([sys.executable, "-c", FMU_HOST, str(path)], capture_output=True, text=True,
                                  env=env, timeout=900)
            if done.returncode != 0:
                print(f"  {label}: failed\n{done.stderr}")
                continue
            r = json.loads(done.stdout.strip().splitlines()[-1])
            print(f"  {label}: instantiate {r['instantiate']:.2f} s, exitInitializationMode {r['initialize']:.2f} s "
                  f"(model + kernel load), first doStep {r['first_step']:.3f} s, whole host process "
                  f"{r['process']:.2f} s; compiled path: {r['compiled']}")
            for status, msg in r["log"]:
                print(f"      log [{status}] {msg}")


def main():
    if sys.argv[1:] == ["fmu"]:
        fmu_section()
        return
    status = assembly.load_kernels(announce=lambda line: print(line, flush=True))
    print(status.message, flush=True)
    if status.module is None:
        return
    print("\n1. problem-side calls, CPU us per call (numpy / compiled = ratio); heated section-4 boom at t = 3 s")
    print(f"{'n':>4}  " + "  ".join(f"{c:>28}" for c in CALLS) + f"  {'iteration (f+Ma+Phi)':>28}"
          f"  {'fused newton_residual':>28}")
    for n in (5, 10, 20, 40, 80):
        b = per_call(n)
        cells = []
        for c in CALLS:
            cells.append(f"{1e6 * b[c, 'numpy']:8.1f} / {1e6 * b[c, 'compiled']:7.1f} = {b[c, 'numpy'] / b[c, 'compiled']:5.1f}x")
        it = {w: sum(b[c, w] for c in CALLS[:3]) for w in ("numpy", "compiled")}
        cells.append(f"{1e6 * it['numpy']:8.1f} / {1e6 * it['compiled']:7.1f} = {it['numpy'] / it['compiled']:5.1f}x")
        fu = "newton_residual"
        cells.append(f"{1e6 * b[fu, 'numpy']:8.1f} / {1e6 * b[fu, 'compiled']:7.1f} = "
                     f"{b[fu, 'numpy'] / b[fu, 'compiled']:5.1f}x")
        print(f"{n:>4}  " + "  ".join(f"{x:>28}" for x in cells), flush=True)

    print("\n2. section 4, 10 elements, 0-10 s, no heat, free hub 3 rpm, adaptive 1e-6 m, h <= 0.01 s")
    for rep in range(2):
        for compiled in (False, True):
            wall, cpu, steps, iters, totals, tip = run(compiled)
            side = sum(totals.values())
            split = ", ".join(f"{c} {1e6 * totals[c] / steps:.0f}" for c in CALLS)
            print(f"  {'compiled' if compiled else 'numpy   '} run {rep + 1}: wall {wall:.2f} s, CPU {cpu:.2f} s, "
                  f"{steps} steps, {iters} Newton iterations; CPU {1e6 * cpu / steps:.0f} us/step, of which "
                  f"problem side {1e6 * side / steps:.0f} us/step ({split}); tip z at 10 s {tip:.9e} m", flush=True)


if __name__ == "__main__":
    main()
