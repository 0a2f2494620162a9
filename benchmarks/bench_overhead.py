"""Everything a boomsim run costs outside the kernels' ``advance``: fixed (process start, imports, FMU load,
instantiation, initialisation, exit) and per communication step (the FMU wrappers' own ``do_step`` work, FMI
get/set, the master loop).

Each measurement is one child process that runs the CLI in-process (``orchestrator.cli.main(["run", scene,
"--out", ...])``, i.e. ``boomsim run``) with timing wrappers put around, after the FMUs are instantiated:

- the kernels' ``advance`` (``assembly.BoomStructure.advance``, ``tube_heat.TubeHeat.advance``) and their
  output methods (``BoomStructure.outputs``, ``TubeHeat.field_outputs``), found in ``sys.modules`` (the FMU's
  own copies of the kernel modules, loaded by pythonfmu into this interpreter);
- the FMU classes' Python entry points (``do_step``, ``get_real``, ``get_integer``, ``set_real`` of the
  per-FMU support module ``<script>_support``), so that the pythonfmu C++/ctypes layer is what remains of
  the host-side figure;
- the master's CSV writer (``results.Recorder.append``).

The timers read the thread's CPU time by default (``--clock cpu``: ``time.thread_time``), so that on a shared
machine the time other processes hold the core is charged to no part; ``--clock wall`` reads ``perf_counter``.
A timed call costs two clock reads (measured and printed: ~0.5 us each for ``thread_time`` on the 2-core VM,
~0.1 us for ``perf_counter``), ~20 timed calls per communication step; most of that lands in the part that
encloses the timed call (the master, or the host's do_step around the FMU's).  Per step:

- ``structural do_step`` = the host's ``fmi2DoStep`` time (run.json ``wall_time.do_step.structural``),
  split into the kernel's ``advance``, the kernel's ``outputs`` (refreshing the FMU's outputs), the rest of
  the Python ``do_step`` (fmu_support: state machine, work budget, input conversion, output copy), and the
  pythonfmu C++ + ctypes layer (the host's time minus the Python ``do_step``);
- the same for the thermal FMU;
- ``FMI get/set`` = run.json ``wall_time.fmi_get_set`` (the host's time inside fmi2Get/SetReal/Integer),
  of which the FMUs' Python ``get_*``/``set_real``;
- ``master`` = the loop minus the above (coupling arithmetic, run record, CSV rows), of which CSV rows.

Fixed costs: ``interpreter`` (``python -c pass``, measured separately), ``start + imports`` (spawn to the
child's import of the CLI and master modules done; includes this script's own few standard-library imports),
``setup`` (run.json, wall: FMU lookup, modelDescription, instantiation, start values, initialisation, opening
the files; split by wrapping ``master._prepare``, ``Participant.instantiate`` and fmpy's
``exitInitializationMode``), ``exit`` (from the child's ``main`` returning, i.e. its first atexit handler, to
the process end as the parent sees it: the other atexit handlers and ``cli.entry``'s ``os._exit``, or the
interpreter's teardown after ``gc.freeze()`` where it takes the ordinary exit), and ``process wall - run.json total`` (all of
the process outside ``master.run``).

Usage (BOOMSIM_CACHE and BOOMSIM_JIT_CACHE as for any run)::

    python benchmarks/bench_overhead.py                                   # this tree, 2 runs
    python benchmarks/bench_overhead.py --compare /tmp/overhead-base --pairs 3   # old tree vs this, alternating
    python benchmarks/bench_overhead.py --set run.coupling=jacobi --end-time 20
    python benchmarks/bench_overhead.py --calls --compare /tmp/overhead-base --pairs 3   # per FMU call, in-process

With ``--compare OLD``, children of OLD and of this tree run alternately (old, new, old, new, ...) after one
warm-up pair (which builds or loads the FMUs and the JIT cache), and the table gives each run and the
ratios old/new per pair.  Asserts nothing (shared, noisy machines: compare ratios within one run).
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SCENE = "scenes/default.toml"


# --------------------------------------------------------------------------------------------------
# The child: one instrumented run
# --------------------------------------------------------------------------------------------------
CLOCK = {"cpu": time.thread_time, "wall": time.perf_counter}   # thread_time: the run is one thread's work
_clock = time.thread_time              # the child's clock (--clock)


def _timer(acc: dict, key: str, fn):
    perf = _clock

    def timed(*args, **kwargs):
        c0 = perf()
        try:
            return fn(*args, **kwargs)
        finally:
            acc[key] = acc.get(key, 0.0) + (perf() - c0)
            acc[key + "#"] = acc.get(key + "#", 0) + 1
    timed.__wrapped_for_bench__ = fn
    return timed


def _wrap(acc: dict, key: str, cls, name: str) -> bool:
    fn = getattr(cls, name, None)
    if fn is None or hasattr(fn, "__wrapped_for_bench__"):
        return False
    setattr(cls, name, _timer(acc, key, fn))
    return True


def _instrument_fmus(acc: dict) -> None:
    """Wrap the kernels and the FMU entry points loaded so far (idempotent)."""
    mods = sys.modules
    kernel_targets = [("fmus.structural.assembly", "BoomStructure", "s", ("advance", "outputs")),
                      ("fmus.thermal.tube_heat", "TubeHeat", "t", ("advance", "field_outputs", "outputs"))]
    for mod, cls_name, tag, names in kernel_targets:
        cls = getattr(mods.get(mod), cls_name, None)
        if cls is not None:
            for name in names:
                _wrap(acc, f"{tag}.kernel.{name}", cls, name)
    for mod, tag in (("boom_structure_fmu_support", "s"), ("boom_thermal_fmu_support", "t")):
        base = getattr(mods.get(mod), "BoomFmuBase", None)
        if base is not None:
            for name in ("do_step", "get_real", "get_integer", "set_real"):
                _wrap(acc, f"{tag}.py.{name}", base, name)


def child(args) -> None:
    """One run as the program runs it: ``cli.entry`` where the tree has it (else ``SystemExit(cli.main())``,
    as its ``python -m orchestrator`` does); the figures are printed by an atexit handler, so that ``exit`` is
    what the program's own end costs after that."""
    import atexit
    t_main = time.time()
    tree = Path(args.tree).resolve()
    sys.path.insert(0, str(tree))
    os.chdir(tree)
    from orchestrator import cli, fmi_host, master, results   # noqa: F401  (the imports timed)
    from fmpy.fmi2 import FMU2Slave
    t_imported = time.time()
    assert Path(cli.__file__).resolve().is_relative_to(tree), cli.__file__

    global _clock
    _clock = CLOCK[args.clock]
    from orchestrator import coupling, run_record
    acc: dict = {}
    inst = fmi_host.Participant.instantiate

    def instantiate(self, cache):
        c0 = _clock()
        inst(self, cache)
        acc["setup.instantiate"] = acc.get("setup.instantiate", 0.0) + _clock() - c0
        _instrument_fmus(acc)
    fmi_host.Participant.instantiate = instantiate

    # the host's side on the same clock: its fmi2DoStep calls, its get/set calls, the loop
    exchange_init = coupling.Exchange.__init__

    def init(self, *a, **k):
        exchange_init(self, *a, **k)
        self.s_step = _timer(acc, "host.s.do_step", self.s_step)
        if self.heated:
            self.t_step = _timer(acc, "host.t.do_step", self.t_step)
        gathers = [self.get_s.__self__] + ([self.get_t.__self__] if self.heated else [])
        blocks = [self.t_in, self.s_in] if self.heated else []
        for g in gathers:               # this tree's _Gather.blocks, or the older _Gather.parts of (block, slice)
            blocks += list(getattr(g, "blocks", None) or [b for b, _ in g.parts])
        for b in blocks:
            b._get = _timer(acc, "host.getset", b._get)
            b._set = _timer(acc, "host.getset", b._set)
    coupling.Exchange.__init__ = init
    start_loop, end_loop = run_record.RunRecord.start_loop, run_record.RunRecord.end_loop

    def start(self):
        start_loop(self)
        acc["host.loop0"] = _clock()

    def end(self):
        end_loop(self)
        acc["host.loop"] = _clock() - acc["host.loop0"]
    run_record.RunRecord.start_loop, run_record.RunRecord.end_loop = start, end
    prep = master._prepare
    master._prepare = _timer(acc, "setup.prepare", prep)
    _wrap(acc, "setup.exit_init", FMU2Slave, "exitInitializationMode")
    _wrap(acc, "master.csv", results.Recorder, "append")
    for name in ("getFMUstate", "setFMUstate", "freeFMUstate"):
        _wrap(acc, "host.state", FMU2Slave, name)

    argv = ["run", args.scene, "--out", args.out, "--quiet"]
    for s in args.set or []:
        argv += ["--set", s]
    if args.end_time is not None:
        argv += ["--set", f"run.end_time={args.end_time}"]

    def report():
        t_done = time.time()
        info = json.loads((Path(args.out) / "run.json").read_text())
        print(json.dumps({"t_main": t_main, "t_imported": t_imported, "t_run": t_run, "t_done": t_done,
                          "wall_time": info["wall_time"], "steps": info["steps"]["done"], "acc": acc,
                          "tree": str(tree)}), flush=True)
    atexit.register(report)
    sys.argv = ["boomsim", *argv]
    t_run = time.time()
    if hasattr(cli, "entry"):
        cli.entry()
    raise SystemExit(cli.main(argv))


def kernel_outputs_split(seconds: float = 1.0) -> None:
    """What ``BoomStructure.outputs`` (the structural kernel's output method, called once per fmi2DoStep) spends
    its time on, hot (best of 5 x 3000 calls) on a 10-element state after ``seconds`` of the default scene."""
    import timeit
    sys.path.insert(0, str(ROOT))
    import numpy as np
    from fmus.structural import rigid_hub
    from fmus.structural.boom_structure_fmu import BoomStructureFmu
    fmu = BoomStructureFmu(instance_name="outputs", elements=10)
    fmu.setup_experiment(0.0)
    fmu.enter_initialization_mode()
    fmu.exit_initialization_mode()
    m, st = fmu.model, fmu.state
    for k in range(round(seconds / 0.04)):
        st = m.advance(st, 0.04 * (k + 1), fmu._kernel_inputs(fmu._input_arrays()))
    a, c = st.alpha, m.config
    qh, _ = m.hub_coordinates(st)
    parts = {"outputs() as a whole": lambda: m.outputs(st),
             "constraint_values": lambda: m.constraint_values(a.q, a.t),
             "max |Phi| of them": (lambda Phi: lambda: float(np.max(np.abs(Phi))))(m.constraint_values(a.q, a.t)),
             "energies (compiled)": lambda: m.problem._nb.energies(a.q, a.v, a.t, m.problem),
             "_kinetic_energy_rest": lambda: m._kinetic_energy_rest(st, 0.0),
             "hub frame": lambda: rigid_hub._hub_frame_kernel(qh, c.hub_height),
             "length(t)": lambda: m.length(a.t)}
    print(f"BoomStructure.outputs at t = {a.t:.2f} s, hot (best of 5 x 3000) [us]:")
    for name, fn in parts.items():
        try:
            print(f"  {name:24s} {min(timeit.repeat(fn, number=3000, repeat=5)) / 3000 * 1e6:7.1f}")
        except Exception as exc:         # the kernel's internals moved: say so, measure the rest
            print(f"  {name:24s} n/a ({type(exc).__name__}: {exc})")


CALLS_SCRIPT = r"""
import json, sys, time, timeit
sys.path.insert(0, TREE)
import numpy as np
from fmus.structural.boom_structure_fmu import BoomStructureFmu
from fmus.thermal.boom_thermal_fmu import BoomThermalFmu
H, N = 0.04, ELEMENTS
s, t = BoomStructureFmu(instance_name="s", elements=N), BoomThermalFmu(instance_name="t", elements=N)
by_name = lambda fmu: {v.name: vr for vr, v in fmu.vars.items()}
vs, vt = by_name(s), by_name(t)
temps = [f"T{j}[{k}]" for j in range(3) for k in range(1, N + 2)]
geometry = ["boom_length", "boom_length_rate"] + [f"rz[{k},{i}]" for k in range(1, N + 2) for i in range(1, 4)]
out_kind = lambda fmu, integer: [vr for vr, v in fmu.vars.items() if v.causality.name == "output"
                                 and (type(v).__name__ == "Integer") == integer]
s_real, s_int, t_real, t_int = out_kind(s, False), out_kind(s, True), out_kind(t, False), out_kind(t, True)
s_in, t_in = [vs[n] for n in temps], [vt[n] for n in geometry]
s_from = [s_real.index(vs[n]) for n in geometry]
t_from = [t_real.index(vt[n]) for n in temps]
for f in (s, t):
    f.setup_experiment(0.0)
    f.enter_initialization_mode()
t.set_real(t_in, [s.get_real(s_real)[i] for i in s_from])
s.exit_initialization_mode()
t.exit_initialization_mode()
time_now = 0.0
for k in range(STEPS):                  # Gauss-Seidel, as the master does it (constant hold)
    t.set_real(t_in, [s.get_real(s_real)[i] for i in s_from])
    assert t.do_step(time_now, H)
    s.set_real(s_in, [t.get_real(t_real)[i] for i in t_from])
    assert s.do_step(time_now, H)
    time_now += H
yt, ys = [t.get_real(t_real)[i] for i in t_from], [s.get_real(s_real)[i] for i in s_from]
def best(fn, number=2000):
    return min(timeit.repeat(fn, number=number, repeat=7)) / number * 1e6
r = {}
r["structural set_real (33 temperatures)"] = best(lambda: s.set_real(s_in, yt))
r["structural get_real (all real outputs)"] = best(lambda: s.get_real(s_real))
r["structural get_integer"] = best(lambda: s.get_integer(s_int))
r["thermal set_real (35 geometry)"] = best(lambda: t.set_real(t_in, ys))
r["thermal get_real (all real outputs)"] = best(lambda: t.get_real(t_real))
r["thermal get_integer"] = best(lambda: t.get_integer(t_int))
r["structural _refresh_outputs (kernel outputs() included)"] = best(s._refresh_outputs)
r["thermal _refresh_outputs"] = best(t._refresh_outputs)
# do_step with the compiled advance replaced by a no-op (the state and its time unchanged): everything of one
# fmi2DoStep in Python but the kernel, its call and the unboxing of its arguments (with advance_outputs the
# compiled outputs() too: it runs inside that call)
k = s.model.stepper.k
name = "advance_outputs" if hasattr(k, "advance_outputs") else "advance"   # the call compiled_advance makes
real_advance = getattr(k, name)
setattr(k, name, lambda *args: None)
r["structural do_step, kernel call a no-op"] = best(lambda: s.do_step(time_now, H), 1000)
setattr(k, name, real_advance)
tk = t.model._kernel_advance
t.model._kernel_advance = lambda *args: 0           # the thermal state moves on in time, not in temperature
clock = [time_now]
def thermal_step():
    t.do_step(clock[0], H)
    clock[0] += H
r["thermal do_step, kernel call a no-op"] = best(thermal_step, 1000)
t.model._kernel_advance = tk
print(json.dumps(r))
"""

MASTER_SCRIPT = r"""
import json, sys, timeit
sys.path.insert(0, TREE)
import numpy as np
from orchestrator import coupling, master
from orchestrator.scene import find_scene, load_scene
captured = {}
gauss_seidel = coupling.SCHEMES["gauss-seidel"]
def capture(x, t, h):
    captured["x"] = x
    return gauss_seidel(x, t, h)
master.SCHEMES["gauss-seidel"] = capture
scene = load_scene(find_scene("scenes/default.toml"), [f"boom.elements={ELEMENTS}", "run.end_time=0.08"])
res = master.run(scene, None)
x = captured["x"]
noop = lambda *args: 0                  # every FMI call (do_step, get, set) returns at once
x.s_step = x.t_step = noop
for b in [x.t_in, x.s_in, *x.get_s.__self__.blocks, *x.get_t.__self__.blocks]:
    b._get = b._set = noop
rec, row = x.rec, np.empty(len(res.columns))
def body():                             # master.run's loop body but the CSV row
    extra = gauss_seidel(x, 0.04, 0.04)
    rec.step_done(1, 0.08, extra, x.newton_iterations(), x.constraint_residual())
    x.fill(row, 0.08, extra)
    rec.heartbeat()
fmt = (",".join(["%.17g"] * len(row)) + "\n").encode()
print(json.dumps({"master loop body, FMI calls no-ops (Gauss-Seidel, midpoint hold)":
                  min(timeit.repeat(body, number=5000, repeat=7)) / 5000 * 1e6,
                  "CSV row formatting (%.17g, the row as run)":
                  min(timeit.repeat(lambda: fmt % tuple(row.tolist()), number=2000, repeat=7)) / 2000 * 1e6}))
"""


def per_call(args) -> None:
    """``--calls``: each FMU entry point the master calls every step, in-process (no pythonfmu C++ layer), best of 7
    x 2000 calls on a state after ``--steps`` Gauss-Seidel steps, and the master's loop body with every FMI call a
    no-op (a 2-step run of the default scene through the tree's FMUs, ``BOOMSIM_CACHE`` as for any run) and its
    CSV row; old and new trees alternately, in children."""
    trees = [("old", Path(args.compare).resolve()), ("new", ROOT)] if args.compare else [("new", ROOT)]
    rows: dict[str, dict[str, list]] = {}
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    for i in range(args.pairs):
        for label, tree in trees:
            for template in (CALLS_SCRIPT, MASTER_SCRIPT):
                script = (template.replace("TREE", repr(str(tree))).replace("ELEMENTS", str(args.elements))
                          .replace("STEPS", str(args.steps)))
                done = subprocess.run([sys.executable, "-c", script], cwd=tree, env=env, capture_output=True,
                                      text=True)
                if done.returncode != 0:
                    raise SystemExit(f"{label} child failed:\n{done.stderr[-3000:]}")
                for name, us in json.loads(done.stdout.strip().splitlines()[-1]).items():
                    rows.setdefault(name, {}).setdefault(label, []).append(us)
    print(f"per call [us, wall, best of 7 x 2000 in-process, {args.elements} elements, after {args.steps} steps of "
          f"0.04 s]; {args.pairs} children per tree, alternating; {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; "
          f"load {os.getloadavg()[0]:.2f}")
    labels = [label for label, _ in trees]
    print("| call | " + " | ".join(labels) + (" | old/new |" if len(labels) == 2 else " |"))
    print("|---|" + "---|" * (len(labels) + (len(labels) == 2)))
    for name, by in rows.items():
        cells = [" / ".join(f"{v:.1f}" for v in by[label]) for label in labels]
        ratio = [f"{min(by['old']) / min(by['new']):.2f}"] if len(labels) == 2 else []
        print(f"| {name} | " + " | ".join(cells + ratio) + " |")


# --------------------------------------------------------------------------------------------------
# The parent: children, alternating, and the table
# --------------------------------------------------------------------------------------------------
def run_child(tree: Path, args, out: Path) -> dict:
    """One child run; ``args.plain``: the plain program (``python -m orchestrator run``, no timing wrappers)."""
    if args.plain:
        cmd = [sys.executable, "-m", "orchestrator", "run", args.scene, "--out", str(out), "--quiet"]
        if args.end_time is not None:
            cmd += ["--set", f"run.end_time={args.end_time}"]
    else:
        cmd = [sys.executable, str(Path(__file__).resolve()), "--child", "--tree", str(tree), "--out", str(out),
               "--scene", args.scene, "--clock", args.clock]
        if args.end_time is not None:
            cmd += ["--end-time", str(args.end_time)]
    for s in args.set or []:
        cmd += ["--set", s]
    env = dict(os.environ, PYTHONPATH=str(tree))
    with tempfile.TemporaryFile("w+") as so, tempfile.TemporaryFile("w+") as se:
        t_spawn = time.time()
        proc = subprocess.Popen(cmd, stdout=so, stderr=se, text=True, cwd=tree, env=env)
        _, status, usage = os.wait4(proc.pid, 0)
        t_end = time.time()
        so.seek(0)
        se.seek(0)
        stdout, stderr = so.read(), se.read()
    if status != 0:
        raise SystemExit(f"child failed ({status}):\n{stderr[-3000:]}")
    if args.plain:
        info = json.loads((out / "run.json").read_text())
        r = {"wall_time": info["wall_time"], "steps": info["steps"]["done"], "acc": {}}
    else:
        r = json.loads(stdout.strip().splitlines()[-1])
    r.update(t_spawn=t_spawn, t_end=t_end, cpu=usage.ru_utime + usage.ru_stime)
    return r


def interpreter_start(n: int = 5) -> float:
    best = []
    for _ in range(n):
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-c", "pass"], check=True)
        best.append(time.perf_counter() - t0)
    return statistics.median(best)


nan = float("nan")


def split(r: dict) -> dict:
    """Seconds per part of one child run."""
    w, a = r["wall_time"], r["acc"]
    ds, gs, loop = w["do_step"], w["fmi_get_set"], w["loop"]
    st = sum(w.get("fmu_state", {}).values())
    if "host.loop" in a:                # the host's side timed by the child on its own clock (--clock)
        ds = {"structural": a.get("host.s.do_step", 0.0), "thermal": a.get("host.t.do_step", 0.0)}
        gs, loop, st = a.get("host.getset", 0.0), a["host.loop"], a.get("host.state", 0.0)
    f = {}
    f["process wall"] = r["t_end"] - r["t_spawn"]
    f["child CPU"] = r["cpu"]
    plain = "t_done" not in r

    def g(key, default=0.0):            # a wrapped part's time (nan for a plain child: nothing was wrapped)
        return nan if plain else a.get(key, default)
    f["start + imports"] = nan if plain else r["t_imported"] - r["t_spawn"]
    f["CLI before master.run (scene)"] = nan if plain else r["t_done"] - r["t_imported"] - w["total"]
    f["setup (run.json)"] = w["setup"]
    f["  prepare (find FMUs, modelDescription)"] = g("setup.prepare", 0.0)
    f["  instantiate (unpack, import, load JIT)"] = g("setup.instantiate", 0.0)
    f["  structural exitInitializationMode"] = g("setup.exit_init", 0.0)
    f["after loop (finish, close)"] = max(0.0, w["total"] - w["setup"] - w["loop"])
    f["exit (atexit, shutdown)"] = nan if plain else r["t_end"] - r["t_done"]
    f["process wall - run.json total"] = f["process wall"] - w["total"]
    f["loop"] = loop
    for tag, role in (("s", "structural"), ("t", "thermal")):
        host = ds.get(role, 0.0)
        py = g(f"{tag}.py.do_step", 0.0)
        adv = g(f"{tag}.kernel.advance", 0.0)
        outs = g(f"{tag}.kernel.outputs", 0.0) + g(f"{tag}.kernel.field_outputs", 0.0)
        f[f"{role} do_step"] = host
        f[f"  {role} kernel advance"] = adv
        f[f"  {role} kernel outputs()"] = outs
        f[f"  {role} wrapper Python (fmu_support)"] = py - adv - outs
        f[f"  {role} pythonfmu C++ + ctypes"] = host - py
        f[f"  {role} do_step minus advance"] = host - adv
    py_gs = sum(g(f"{tag}.py.{n}") for tag in "st" for n in ("get_real", "get_integer", "set_real"))
    f["FMI get/set"] = gs
    f["  FMUs' Python get/set"] = py_gs
    f["  pythonfmu C++ + ctypes"] = gs - py_gs
    f["FMU state save/restore"] = st
    f["master"] = loop - sum(ds.values()) - gs - st
    f["  CSV rows"] = g("master.csv", 0.0)
    f["overhead per step (all but advance)"] = (loop - g("s.kernel.advance", 0.0)
                                                - g("t.kernel.advance", 0.0))
    return f


PER_STEP = ("loop", "structural do_step", "thermal do_step", "FMI get/set", "FMU state save/restore", "master",
            "overhead per step")


def _per_step(name: str) -> bool:
    return any(name.strip().startswith(p) for p in PER_STEP) or name.startswith("  ") and not name.startswith(
        "  prepare") and not name.startswith("  instantiate") and not name.startswith("  structural exitInit")


def clock_read_cost(clock) -> float:
    """Seconds per read of ``clock`` (best of 5 x 20000)."""
    import timeit
    return min(timeit.repeat(clock, number=20000, repeat=5)) / 20000


def table(runs: list[tuple[str, dict]], interp: float) -> str:
    steps = runs[0][1]["steps"]
    splits = [(label, split(r)) for label, r in runs]
    names = list(splits[0][1])
    head = "| part | " + " | ".join(f"{lb} [s]" for lb, _ in splits) + " | " + " | ".join(
        f"{lb} [us/step]" for lb, _ in splits) + " |"
    lines = [f"{steps} communication steps; interpreter start (python -c pass, median of 5) {interp:.3f} s", "",
             head, "|" + "---|" * (1 + 2 * len(splits))]
    for name in names:
        if all(f[name] != f[name] for _, f in splits):      # nan everywhere (plain children): no row
            continue
        secs = " | ".join(f"{f[name]:.3f}" for _, f in splits)
        per = " | ".join((f"{1e6 * f[name] / steps:.0f}" if _per_step(name) else "") for _, f in splits)
        lines.append(f"| {name} | {secs} | {per} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--tree", default=str(ROOT), help=argparse.SUPPRESS)
    ap.add_argument("--out", help=argparse.SUPPRESS)
    ap.add_argument("--scene", default=SCENE)
    ap.add_argument("--set", action="append", help="scene override KEY=V (repeatable)")
    ap.add_argument("--end-time", type=float, default=None, help="run.end_time [s] (default: the scene's)")
    ap.add_argument("--compare", metavar="OLD_TREE", help="a checkout of the old code, run alternately")
    ap.add_argument("--pairs", type=int, default=2, help="measured runs per tree (after one warm-up)")
    ap.add_argument("--clock", choices=sorted(CLOCK), default="cpu",
                    help="clock of the child's timers: cpu (the thread's CPU time, default: a shared machine's "
                         "preemption is not charged to whatever part was running) or wall (perf_counter)")
    ap.add_argument("--plain", action="store_true",
                    help="children are plain `python -m orchestrator run` (no timing wrappers): process wall, CPU "
                         "and run.json's split only")
    ap.add_argument("--new-first", action="store_true", help="alternate new, old, new, old, ... (order effects)")
    ap.add_argument("--kernel-outputs", action="store_true",
                    help="only: what the structural kernel's outputs() spends its time on, in this process")
    ap.add_argument("--calls", action="store_true",
                    help="only: the FMU entry points per call, in-process (with --compare: old and new alternately, "
                         "--pairs children each)")
    ap.add_argument("--elements", type=int, default=10, help="with --calls: boom elements (default 10)")
    ap.add_argument("--steps", type=int, default=250, help="with --calls: steps before measuring (default 250)")
    args = ap.parse_args(argv)
    if args.child:
        child(args)
    if args.kernel_outputs:
        kernel_outputs_split()
        return 0
    if args.calls:
        per_call(args)
        return 0
    trees = [("old", Path(args.compare).resolve()), ("new", ROOT)] if args.compare else [("new", ROOT)]
    if args.new_first:
        trees.reverse()
    with tempfile.TemporaryDirectory() as tmp:
        for label, tree in trees:          # warm-up: builds or loads the FMUs, fills the JIT cache
            run_child(tree, args, Path(tmp) / f"warm-{label}")
        runs = []
        for i in range(args.pairs):
            for label, tree in trees:
                runs.append((f"{label}{i + 1}", run_child(tree, args, Path(tmp) / f"{label}{i}")))
                print(f"# {label}{i + 1}: process wall {runs[-1][1]['t_end'] - runs[-1][1]['t_spawn']:.2f} s",
                      file=sys.stderr)
    interp = interpreter_start()
    timed = [sum(v for k, v in r["acc"].items() if k.endswith("#")) / max(1, r["steps"]) for _, r in runs]
    if not args.plain:
        print(f"timers: {min(timed):.0f}-{max(timed):.0f} timed calls per communication step, "
              f"{1e6 * clock_read_cost(CLOCK[args.clock]):.2f} us per read of the {args.clock} clock")
    print(f"scene {args.scene} {' '.join(args.set or [])} end_time {args.end_time or 'scene'}; "
          f"parts timed on the {'wall clock' if args.plain else args.clock + ' clock'} "
          f"(process wall, setup: wall; child CPU: os.wait4); "
          f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}; load {os.getloadavg()[0]:.2f}")
    print(table(runs, interp))
    if args.compare:
        print()
        print("ratio old/new per pair:")
        keys = ["process wall", "child CPU", "setup (run.json)", "loop", "structural do_step",
                "  structural do_step minus advance", "thermal do_step", "  thermal do_step minus advance",
                "FMI get/set", "master", "overhead per step (all but advance)"]
        for i in range(args.pairs):
            o, n = split(runs[2 * i][1]), split(runs[2 * i + 1][1])
            if args.new_first:
                o, n = n, o
            print(f"pair {i + 1}: " + "; ".join(f"{k.strip()} {o[k] / n[k]:.2f}" if n[k] > 0 else f"{k.strip()} -"
                                              for k in keys))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
