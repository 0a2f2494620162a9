"""The record of one run: the run.json content (``info``), wall time by role, the status, and the files.

`RunRecord` owns what `orchestrator.master.run` used to keep in a dozen local variables and nested
functions: the timers (``timed(role)`` around every FMI call that steps or saves/restores an FMU, so the
rest of the loop is the master's own overhead), the per-step statistics (coupling residuals, Newton
iterations, constraint residual), the ``--out`` folder with its lock (`RunFolder`) and the streaming
`Recorder`, and the way a run ends (completed, failed, interrupted), which always writes run.json and
never masks the error being handled.
"""
from __future__ import annotations

import datetime as _dt
import time
import traceback
import warnings
from pathlib import Path

import numpy as np

from .errors import InputError, SimulationError
from .fmi_host import _close
from .results import OutputError, Recorder, Results, RunFolder, write_json

RUN_JSON_INTERVAL = 30.0   # s of wall time between run.json progress updates
_perf = time.perf_counter


def _now() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


class _Timer:
    """Context manager adding the wall time of its block to ``acc[key]``; marks ``role`` as being called."""

    __slots__ = ("acc", "key", "current", "role", "c0")

    def __init__(self, acc: dict, key: str, current: dict):
        self.acc, self.key, self.current, self.role, self.c0 = acc, key, current, key, 0.0

    def __enter__(self):
        self.current["role"] = self.role
        self.c0 = _perf()
        return self

    def __exit__(self, *exc):
        self.acc[self.key] += _perf() - self.c0
        return False


class RunRecord:
    """run.json of one run in the making, and the output files.

    Parameters
    ----------
    info : dict
        The run.json content planned so far (``status`` "running"); completed by `finish`.
    parts : dict
        role -> `Participant`: the FMUs timed, and closed at the end.
    columns : list of str
        The results.csv columns.
    out : Path or None
        The ``--out`` folder (None: results in memory only).
    wall0 : float
        ``time.perf_counter()`` at the start of the run.
    """

    def __init__(self, info: dict, parts: dict, columns: list[str], out: Path | None, wall0: float):
        self.info, self.parts, self.columns, self.out, self.wall0 = info, parts, columns, out, wall0
        self.folder = RunFolder(out) if out is not None else None
        if self.folder is not None:
            self.folder.check()             # a file or an impossible place: refused before any FMU starts
        self.recorder = None                # created once the FMUs are initialised (`open`)
        self.json_path = None
        self.current = {"role": next(iter(parts)), "phase": "instantiate", "time": 0.0}   # who is being called
        self.do_step = {r: 0.0 for r in parts}
        self.fmu_state = {r: 0.0 for r in parts}
        self.getset = [0.0]                 # accumulated by the get/set buffers (fmi_host._Block)
        self._timers = {("do_step", r): _Timer(self.do_step, r, self.current) for r in parts}
        self._timers.update({("fmu_state", r): _Timer(self.fmu_state, r, self.current) for r in parts})
        self.newton = {"sum": 0, "max": 0, "steps": 0}
        self.cres_max = None                # max |constraint_residual|, when the structure outputs it
        self.clock = {"setup": None, "loop0": None, "loop": 0.0}   # perf_counter marks of the phases
        self._last_json = 0.0

    def timed(self, role: str, what: str = "do_step") -> _Timer:
        """``with rec.timed(role):`` around an FMI call of ``role``: time to ``wall_time.do_step[role]``
        (``what="fmu_state"``: to ``wall_time.fmu_state[role]``), and the role named if the call fails."""
        return self._timers[what, role]

    # -- phases ---------------------------------------------------------------------------------
    def open(self) -> None:
        """After both FMUs are initialised: lock the folder, keep earlier results, start the files."""
        columns = self.columns
        if self.folder is None:
            self.recorder = Recorder(columns)
        else:
            out, folder = self.out, self.folder
            folder.open()
            try:
                self.recorder = Recorder(columns, out)
                self.json_path = out / "run.json"
                self.info["previous_results_kept"] = folder.kept_previous
                write_json(self.json_path, self.info)
            except OSError as exc:
                folder.close()
                raise OutputError(f"{out / 'run.json'}: cannot write ({exc.strerror or exc})") from None
            except BaseException:
                folder.close()
                raise
        self.clock["setup"] = time.perf_counter() - self.wall0

    def start_loop(self) -> None:
        self._last_json = time.perf_counter()
        self.getset[0] = 0.0                # count the loop's get/set only
        self.clock["loop0"] = time.perf_counter()

    def end_loop(self) -> None:
        self.clock["loop"] = time.perf_counter() - self.clock["loop0"]

    # -- per step -------------------------------------------------------------------------------
    def step_done(self, n: int, t_next: float, extra, newton_it, cres) -> None:
        """Statistics of step n (0-based) reaching t_next: coupling ``extra`` = (residual, residual_rz,
        iterations) or (), the structure's Newton iterations and constraint residual (None if absent)."""
        info = self.info
        if extra:
            coupling = info["coupling"]
            res, res_rz, k = extra
            coupling["iterations_total"] += k
            if k > coupling["iterations_max"]:
                coupling["iterations_max"] = k
            if res > coupling["residual_max"]:
                coupling["residual_max"] = res
            if res_rz > coupling["residual_rz_max"]:
                coupling["residual_rz_max"] = res_rz
        if newton_it is not None:
            it = int(newton_it)
            newton = self.newton
            newton["sum"] += it
            if it > newton["max"]:
                newton["max"] = it
            newton["steps"] += 1
        if cres is not None:
            cres = abs(float(cres))
            if cres > self.cres_max:
                self.cres_max = cres
        steps = info["steps"]
        steps["done"] = n + 1
        steps["time_reached"] = t_next

    def append(self, row: np.ndarray) -> None:
        self.recorder.append(row)

    def heartbeat(self) -> None:
        """Rewrite run.json now and then during the loop (every `RUN_JSON_INTERVAL` s of wall time)."""
        if self.json_path is not None and _perf() - self._last_json > RUN_JSON_INTERVAL:
            write_json(self.json_path, dict(self.info, wall_time={"loop": time.perf_counter() - self.clock["loop0"]}))
            self._last_json = time.perf_counter()

    def warn(self, msg: str) -> None:
        self.info["warnings"].append(msg)
        warnings.warn(msg, RuntimeWarning, stacklevel=3)

    # -- the end --------------------------------------------------------------------------------
    def finish(self, status: str, error=None):
        """Complete run.json (status, error, wall time by role, statistics), close the files: the `Results`."""
        now = time.perf_counter()
        info, clock = self.info, self.clock
        if clock["loop0"] is not None and not clock["loop"]:
            clock["loop"] = now - clock["loop0"]
        loop = clock["loop"]
        fmu_time = sum(self.do_step.values()) + sum(self.fmu_state.values()) + self.getset[0]
        info["status"], info["error"], info["finished"] = status, error, _now()
        info["wall_time"] = {
            "total": now - self.wall0, "setup": clock["setup"], "loop": loop,
            "do_step": dict(self.do_step), "fmu_state": dict(self.fmu_state), "fmi_get_set": self.getset[0],
            "master_overhead": max(0.0, loop - fmu_time),
            "master_overhead_fraction": (max(0.0, loop - fmu_time) / loop) if loop > 0 else None,
        }
        newton = self.newton
        if newton["steps"]:
            info["newton"] = {"total": newton["sum"], "max": newton["max"], "mean": newton["sum"] / newton["steps"]}
        if self.cres_max is not None:
            info["constraint_residual_max"] = self.cres_max
        info["fmu_log"] = {r: p.messages(1)[-20:] for r, p in self.parts.items()}
        if self.recorder is None:           # failed before the output was opened: nothing was written
            return Results(self.columns, np.empty((0, len(self.columns))), info, None)
        self.recorder.close()
        try:
            if self.json_path is not None:
                write_json(self.json_path, info)
        except OSError as exc:
            raise OutputError(f"{self.json_path}: cannot write ({exc.strerror or exc})") from None
        finally:
            if self.folder is not None:
                self.folder.close()
        return self.recorder.results(info, self.out)

    def end(self, status: str, error):
        """`finish` on a failure path: never masks the error being handled; closes the FMUs and the folder."""
        try:
            return self.finish(status, error)
        except OutputError:
            return None
        finally:
            _close(self.parts)
            if self.folder is not None:
                self.folder.close()

    def failed(self, exc: BaseException) -> None:
        """End the run for an exception raised inside it, and raise the error the caller should see."""
        from fmpy.fmi1 import FMICallException
        t, role = self.current["time"], self.current["role"]
        if isinstance(exc, FMICallException):
            self._fmi_failed(exc)
        if isinstance(exc, KeyboardInterrupt):
            # the rows so far ride on the exception (as on SimulationError): without --out they exist nowhere else
            exc.results = self.end("interrupted", {"time": t, "role": None, "message": "interrupted"})
            raise exc
        self.end("failed", {"time": t, "role": role, "message": f"{type(exc).__name__}: {exc}",
                            "traceback": traceback.format_exc()})
        raise exc

    def _fmi_failed(self, exc) -> None:
        """An FMI call returned fmi2Error/fmi2Fatal: InputError while initialising, else SimulationError."""
        p = self.parts[self.current["role"]]
        p.last_status = max(p.last_status, int(exc.status))
        reason, t = p.reason(), self.current["time"]
        if self.clock["setup"] is None:
            # Failure while initialising: the FMU rejected its parameters (kernels raise ValueError
            # naming the scene key).  That is bad input, not a mid-run failure; --out was not touched.
            self.end("failed", {"time": 0.0, "role": p.role, "function": exc.function, "message": reason,
                                "fmu_log": p.messages(1)[-20:]})
            if reason.startswith("ValueError"):
                raise InputError(f"{p.label} rejected the scene: {reason.split(': ', 1)[-1]}") from None
            raise SimulationError(f"{p.label} failed to initialise ({exc.function}): {reason}",
                                  time=0.0, role=p.role, fmu_log=p.messages(1)) from None
        if reason.startswith("KeyboardInterrupt"):      # Ctrl-C landed inside the FMU's Python code
            stop = KeyboardInterrupt()
            stop.results = self.end("interrupted", {"time": t, "role": p.role, "message": "interrupted"})
            raise stop from None
        msg = f"{p.label} failed at t = {t:.6g} s ({exc.function}): {reason}"
        res = self.end("failed", {"time": t, "role": p.role, "function": exc.function,
                                  "message": reason, "fmu_log": p.messages(1)[-20:]})
        raise SimulationError(msg, time=t, role=p.role, fmu_log=p.messages(1), results=res) from None
