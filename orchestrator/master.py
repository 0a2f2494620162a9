"""The co-simulation master: loads the FMUs of a scene, couples them, records the run.

`run` is the driver, as FMPy's ``simulate_fmu`` is over ``simulateCS``: `_prepare` (locate/build the FMUs,
check the coupling interface, plan run.json), `_initialise`, then one ``step = coupling.SCHEMES[run.coupling]``
per communication point, recorded by a `run_record.RunRecord`.  The layers under it:

- ``fmi_host``: one loaded FMU (`Participant`), the vectorised get/set buffers, the shared log dispatch and
  the pythonfmu exit-time workaround (`_release_pythonfmu_state`);
- ``coupling``: the `Exchange` (latest outputs, index maps, input hold) and the step functions
  ``step_jacobi``, ``step_gauss_seidel``, ``step_iterative`` (and ``step_alone`` without a thermal FMU);
- ``run_record``: run.json in the making, ``timed(role)`` around every FMI step/state call, the status,
  the ``--out`` folder and the streaming recorder.

Names that used to live here (`Participant`, `_LIBRARIES`, `_release_pythonfmu_state`, ...) are re-exported.

The master knows the FMUs only through their modelDescription.  The coupling interface (FMU contract):

    structural  inputs  T0[k], T1[k], T2[k]                 <- thermal outputs          (heating != off)
    thermal     inputs  rz[k,i]                             <- structural outputs       (heating = coupled)
                        boom_length, boom_length_rate       <- structural outputs       (heating != off)

with k = 1..n+1 nodes (n = boom.elements) and i = 1..3.  Every connection is checked before the run
(the variable exists, has the right causality, is Real), so a replaced FMU (``heating.fmu``, ``boom.fmu``)
that does not fit is an `InterfaceError` naming the variable.  For ``heating = "prescribed"`` the
thermal inputs are optional (connected if declared); ``"one-way"`` leaves ``rz`` unconnected, so the
thermal FMU keeps its start (undeformed) values.

Coupling schemes over one communication step [t_n, t_n + H], inputs held constant over the step:

- ``jacobi``: both FMUs step from the outputs at t_n (each sees the other one step late).
- ``gauss-seidel``: the thermal FMU steps with rz(t_n), then the structure with T(t_n+1).  This is
  the order of the paper's per-step loop (solar load from the current r_z, then Eq. 31 with the new T).
- ``iterative``: the Gauss-Seidel pass is repeated from saved FMU states: the thermal FMU is re-stepped
  with the newest rz(t_n+1) and, while the temperatures it returns changed by ``run.coupling_tolerance``
  [K] or more, the structure is re-stepped with them, up to ``run.coupling_max_iterations`` structural
  passes.  The converged step solves the implicit (fixed-point) coupling.  Steps that hit the limit are
  counted in run.json and warned about; the last iterate is kept.

Input hold (``run.input_hold``).  ``constant`` (default): each FMU holds the latest value it was given over
the step, as above; every scheme is then first order in H.  ``midpoint``: the value held is the one at the
middle of the step, so the exchanged load is integrated to second order (the trapezoidal rule for a
linear dependence): where the step-end value is already known it is interpolated, (u_n + u_{n+1})/2
(Gauss-Seidel's temperatures, every iterate of ``iterative``), otherwise extrapolated from the last two
communication points, u_n + (u_n - u_{n-1})/2 (Jacobi both ways, the first thermal pass).  The first step
has no history and holds u_0.  Measured on the toy FMUs (tests/test_master.py): second order for all three
schemes.

Recorded coupling columns (heating on): ``coupling_residual`` [K] = max over exchanged temperatures of
|T at the step end - T the structure held over the step| (Jacobi: the lag; Gauss-Seidel: 0;
iterative: the last iterate change, i.e. the convergence measure); ``coupling_residual_rz`` [1] =
max |rz at the step end - rz the thermal FMU held| (0 for iterative); ``coupling_iterations``.
"""
from __future__ import annotations

import math
import os
import platform
import re
import time
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import fmu_cache
from .coupling import SCHEMES, STRUCTURAL, THERMAL, Exchange, step_alone
from .errors import InputError, InterfaceError, SimulationError  # noqa: F401  (re-exported)
from .fmi_host import (LOG_KEEP, STATUS_NAMES, Participant, _Block, _callbacks, _close,  # noqa: F401
                       _dispatch_log, _exception_text, _fmi_function, _Gather, _LEAKED, _LIBRARIES,
                       _LOG_SINKS, _release_pythonfmu_state, keep_library)
from .results import OutputError, Results  # noqa: F401  (re-exported)
from .run_record import RUN_JSON_INTERVAL, RunRecord, _now  # noqa: F401
from .scene import Scene

_RZ = re.compile(r"^rz\[(\d+),(\d+)\]$")
_NODE = re.compile(r"^(T[012])\[(\d+)\]$")


# --------------------------------------------------------------------------------------------------
# Planning: which FMUs, which connections
# --------------------------------------------------------------------------------------------------
@dataclass
class Plan:
    """What `run` will do: the FMU files per role and the variable names exchanged."""

    fmus: dict[str, tuple[Path, str]]                      # role -> (path, scene key)
    s_to_t: list[str] = field(default_factory=list)        # structural outputs -> thermal inputs
    t_to_s: list[str] = field(default_factory=list)        # thermal outputs -> structural inputs


def resolve_fmus(scene: Scene, cache: Path | None = None) -> dict[str, tuple[Path, str]]:
    """The FMU file per role for a scene, building project FMUs into the cache when needed."""
    heating = scene["effects.heating"]
    wanted: dict[str, tuple[str, str]] = {}
    if scene["boom.fmu"]:
        wanted[STRUCTURAL] = (scene["boom.fmu"], "boom.fmu")
    else:
        wanted[STRUCTURAL] = ("BoomStructure", "boom.fmu")
    if heating != "off":
        choice = scene["heating.fmu"] or ("BoomThermalPrescribed" if heating == "prescribed" else "BoomThermal")
        wanted[THERMAL] = (choice, "heating.fmu")
    names = [v for v, _ in wanted.values() if v in fmu_cache.BUILT_FMUS]
    for v, key in wanted.values():
        if v not in fmu_cache.BUILT_FMUS and not (v.endswith(".fmu") or os.sep in v or "/" in v):
            raise InputError(f"{key}: '{v}' is neither an FMU path nor one of {', '.join(fmu_cache.BUILT_FMUS)}")
    built = fmu_cache.built_fmus(names, scene["boom.elements"], cache) if names else {}
    damaged = [n for n, path in built.items() if not zipfile.is_zipfile(path)]
    if damaged:                              # a cached build cut short or overwritten: remove it, build it again
        for n in damaged:
            built[n].unlink(missing_ok=True)
        built.update(fmu_cache.built_fmus(damaged, scene["boom.elements"], cache))
    return {role: (built.get(v, Path(v)), key) for role, (v, key) in wanted.items()}


def plan_connections(scene: Scene, parts: dict[str, Participant]) -> Plan:
    """Check the coupling interface of the loaded FMUs and list the exchanged variables.

    Raises
    ------
    InterfaceError
        A variable the scene's coupling needs is missing, has the wrong causality or is not Real; or
        the FMUs are built for another node count than ``boom.elements + 1``.
    """
    nodes = scene["boom.elements"] + 1
    s = parts[STRUCTURAL]
    plan = Plan({r: (p.path, p.key) for r, p in parts.items()})
    rz_nodes = sorted({int(m.group(1)) for name in s.vars if (m := _RZ.match(name))})
    if rz_nodes and rz_nodes[-1] != nodes:
        raise InterfaceError(f"boom.elements = {scene['boom.elements']} but the {s.label} has "
                             f"{rz_nodes[-1]} nodes (rz[k,i], k = 1..{rz_nodes[-1]}): choose boom.elements = "
                             f"{rz_nodes[-1] - 1} or another FMU")
    if THERMAL not in parts:
        return plan
    th = parts[THERMAL]
    heating = scene["effects.heating"]
    extra = sorted((int(m.group(2)), n) for n in th.vars if (m := _NODE.match(n)) and int(m.group(2)) > nodes)
    if extra:
        raise InterfaceError(f"{th.label} has '{extra[0][1]}': it is built for more nodes than "
                             f"boom.elements + 1 = {nodes}")
    temps = [f"T{j}[{k}]" for j in range(3) for k in range(1, nodes + 1)]
    for name in temps:
        th.require(name, "output", f"temperatures for the structure, heating = '{heating}'")
        s.require(name, "input", f"temperatures from the thermal FMU, heating = '{heating}'")
        plan.t_to_s.append(name)
    geometry = ["boom_length", "boom_length_rate"]
    rz = [f"rz[{k},{i}]" for k in range(1, nodes + 1) for i in range(1, 4)]
    if heating == "coupled":
        inputs, optional = geometry + rz, []
    elif heating == "one-way":
        inputs, optional = geometry, []
    else:                                   # prescribed: whatever the FMU takes
        inputs, optional = [], geometry + rz
    for name in inputs:
        th.require(name, "input", f"heating = '{heating}'")
        s.require(name, "output", f"input of the thermal FMU, heating = '{heating}'")
        plan.s_to_t.append(name)
    for name in optional:
        if th.has(name, "input"):
            s.require(name, "output", f"input of the thermal FMU, heating = '{heating}'")
            plan.s_to_t.append(name)
    return plan


def _columns(parts: dict[str, Participant]) -> tuple[list[str], dict[str, list]]:
    """CSV column names (role prefix only on a clash) and the recorded outputs per role."""
    outs = {r: p.outputs() for r, p in parts.items()}
    count: dict[str, int] = {}
    for vs in outs.values():
        for v in vs:
            count[v.name] = count.get(v.name, 0) + 1
    cols = ["time"]
    for r, vs in outs.items():
        cols += [f"{r}.{v.name}" if count[v.name] > 1 else v.name for v in vs]
    return cols, outs


# --------------------------------------------------------------------------------------------------
# The run
# --------------------------------------------------------------------------------------------------
def _schedule(end_time: float, h: float):
    """(n whole steps, t(i), whether a clipped last step follows): the arithmetic of `_steps`, without a list."""
    n = int(math.floor(end_time / h + 1e-9))
    h_ns = round(h * 1e9)
    if h_ns > 0 and h_ns / 1e9 == h:
        def time_of(i):
            return (i * h_ns) / 1e9
    else:
        def time_of(i):
            return i * h
    return n, time_of, end_time - time_of(n) > 1e-9 * end_time


def _step_count(end_time: float, h: float) -> int:
    """Number of communication steps of `_steps` (without building it)."""
    n, _, tail = _schedule(end_time, h)
    return n + int(tail)


def _iter_steps(end_time: float, h: float):
    """Yield (t_n, H_n, t_{n+1}) of `_steps` one at a time (the last t_{n+1} is end_time): the run streams its
    schedule, so its memory does not grow with the number of steps."""
    n, time_of, tail = _schedule(end_time, h)
    t = time_of(0)
    for i in range(n):
        t1 = time_of(i + 1)
        yield t, t1 - t, (end_time if i == n - 1 and not tail else t1)
        t = t1
    if tail:
        yield t, end_time - t, end_time


def _steps(end_time: float, h: float) -> list[tuple[float, float]]:
    """Communication intervals (t_n, H_n), the last one clipped; no accumulated round-off.

    When H is a whole number of nanoseconds (any step typed in decimal up to 9 places), t_n = (n H_ns) / 1e9:
    the correctly rounded time, which is what a master with integer time (libcosim: nanoseconds) passes to
    fmi2DoStep, so both hosts give the FMUs bit-identical times (n H in floating point differs from it in the
    last bit for some n, e.g. 3 x 0.01 = 0.030000000000000002); otherwise t_n = n H.

    H_n = t_{n+1} - t_n in floating point (exact by Sterbenz's lemma), not H: then t_n + H_n == t_{n+1}, so an
    FMU's own end time t + H lands on the next communication point, and it is what libcosim passes
    (``to_double_duration(d, t)`` is defined so that t + d is preserved): e.g. H_3 = 0.009999999999999998 for
    H = 0.01.  Passing H itself made the two hosts' results differ by ~1e-13 K from step 3 on.
    """
    return [(t, dt) for t, dt, _ in _iter_steps(end_time, h)]


@dataclass
class _Job:
    """A checked scene, before any FMU is instantiated: the FMUs, their connections, the run.json plan."""

    parts: dict
    plan: Plan
    start: dict
    columns: list
    outs: dict
    info: dict
    n_steps: int
    stride: int


def _prepare(scene: Scene, cache: Path | None) -> _Job:
    """Locate (build) the FMUs, read their modelDescriptions, check the coupling interface, plan run.json."""
    scheme = scene["run.coupling"]
    H, end_time = scene["run.communication_step"], scene["run.end_time"]
    fmus = resolve_fmus(scene, cache)
    parts = {role: Participant(role, path, key) for role, (path, key) in fmus.items()}
    plan = plan_connections(scene, parts)
    if scheme == "iterative":
        for p in parts.values():
            if not p.md.coSimulation.canGetAndSetFMUstate:
                raise InputError(f"run.coupling = 'iterative' needs FMU state save/restore, which the "
                                 f"{p.label} does not support")
    start = scene.start_values({r: p.md for r, p in parts.items()})
    columns, outs = _columns(parts)
    heated = THERMAL in parts
    if heated:
        columns += ["coupling_residual", "coupling_residual_rz", "coupling_iterations"]
    n_steps = _step_count(end_time, H)
    stride = max(1, round(scene["run.output_step"] / H)) if scene["run.output_step"] > 0 else 1
    info = {
        "status": "running", "error": None, "started": _now(), "finished": None,
        "scene": {"name": scene.name, "source": scene.source, "values": scene.sections(),
                  "explicit": sorted(scene.explicit),
                  "ignored": scene.ignored_keys({r: p.md for r, p in parts.items()})},
        "fmus": {r: dict(p.info(), start_values=start[r]) for r, p in parts.items()},
        "connections": {"structural->thermal": plan.s_to_t, "thermal->structural": plan.t_to_s},
        "coupling": {"scheme": scheme if heated else None, "tolerance": scene["run.coupling_tolerance"],
                     "max_iterations": scene["run.coupling_max_iterations"], "iterations_total": 0,
                     "iterations_max": 0, "nonconverged_steps": 0, "residual_max": 0.0,
                     "residual_rz_max": 0.0},
        "steps": {"planned": n_steps, "done": 0, "communication_step": H, "time_reached": 0.0,
                  "output_stride": stride},
        "newton": None, "constraint_residual_max": None,
        "wall_time": {}, "warnings": [], "fmu_log": {},
        "host": {"python": platform.python_version(), "platform": platform.platform()},
    }
    return _Job(parts, plan, start, columns, outs, info, n_steps, stride)


def _initialise(scene: Scene, job: _Job, rec: RunRecord, cache: Path | None) -> Exchange:
    """Instantiate, set parameters, initialise: the structure first, so that the thermal FMU can be given
    the actual rz(0) before it leaves initialization mode.  Returns the exchange at t = 0."""
    current = rec.current
    for role, p in job.parts.items():
        current["role"] = role
        try:
            p.instantiate(cache)
        except InputError:
            raise
        except Exception as exc:
            raise InputError(f"{p.label} cannot be instantiated ({exc}): {p.reason()}") from None
        p.fmu.setupExperiment(startTime=0.0, stopTime=scene["run.end_time"])
        p.apply(job.start[role])
        p.fmu.enterInitializationMode()
    s = job.parts[STRUCTURAL]
    current["role"], current["phase"] = STRUCTURAL, "exitInitializationMode"
    s.fmu.exitInitializationMode()
    s.initialized = True
    x = Exchange(job.parts, job.plan, job.outs, scene, rec)
    x.initialise_thermal()
    return x


def run(scene: Scene, out_dir: str | os.PathLike | None = None, *, progress=None,
        cache: str | os.PathLike | None = None) -> Results:
    """Run a scene: build/load the FMUs, couple them, record every communication point.

    Parameters
    ----------
    scene : Scene
        From `orchestrator.scene.load_scene`.
    out_dir : path, optional
        Folder for ``results.csv`` and ``run.json``; None keeps the results in memory only.
    progress : callable(t, end_time), optional
        Called after every communication step with the time reached [s] (progress bars, or tests
        that look at the files mid-run).
    cache : path, optional
        Cache root for built and unpacked FMUs (default ``$BOOMSIM_CACHE`` or ``~/.cache/boomsim``).

    Returns
    -------
    Results
        The recorded columns; ``results.info`` is the run.json content.

    Raises
    ------
    InputError
        Bad scene or FMU (nothing is run).
    SimulationError
        An FMU failed mid-run; ``exc.results`` holds what was computed, and the files are kept.
    """
    wall0 = time.perf_counter()
    out = Path(out_dir) if out_dir is not None else None
    cache = Path(cache) if cache is not None else None
    H, end_time = scene["run.communication_step"], scene["run.end_time"]
    job = _prepare(scene, cache)
    rec = RunRecord(job.info, job.parts, job.columns, out, wall0)
    try:
        x = _initialise(scene, job, rec, cache)
        rec.open()                          # the scene and both FMUs are good: only now is --out touched
        step = SCHEMES[scene["run.coupling"]] if x.heated else step_alone
        row = np.empty(len(job.columns))    # one CSV row, filled in place
        rec.append(x.fill(row, 0.0, (0.0, 0.0, 0.0)))
        rec.start_loop()
        for n, (t, h, t_next) in enumerate(_iter_steps(end_time, H)):
            rec.current["time"] = t
            extra = step(x, t, h)           # one communication step: set inputs -> do_step -> get outputs
            rec.step_done(n, t_next, extra, x.newton_iterations(), x.constraint_residual())
            if (n + 1) % job.stride == 0 or n == job.n_steps - 1:
                rec.append(x.fill(row, t_next, extra))
            if progress is not None:
                progress(t_next, end_time)
            rec.heartbeat()
        rec.end_loop()
    except BaseException as exc:
        rec.failed(exc)                     # ends the run (files, FMUs) and raises the error to show
    _close(job.parts)
    bad = job.info["coupling"]["nonconverged_steps"]
    if bad:
        rec.warn(f"iterative coupling did not converge to run.coupling_tolerance = {x.tol} K within "
                 f"run.coupling_max_iterations = {x.kmax} in {bad} of {job.n_steps} steps "
                 f"(largest residual {job.info['coupling']['residual_max']:.3g} K)")
    return rec.finish("completed")
