"""Exceptions of the orchestrator.

Two families, because the CLI treats them differently:

- `InputError` (a `ValueError`): the user's scene, override or FMU choice is wrong.  The message is one
  line that names the offending scene key or FMU variable.  `boomsim` exits 2 with that line.
- `SimulationError`: an FMU failed while the run was going.  The results computed so far are kept; the
  exception carries the failure time, the FMU role and its log.  `boomsim` exits 1.
- `BuildError`: building the project FMUs failed (a bug in the sources, not in the scene).  Exit 1.
"""
from __future__ import annotations


class InputError(ValueError):
    """Bad user input: unknown key, wrong type, impossible value, missing or mismatched FMU."""


class SceneError(InputError):
    """A scene key is unknown, has the wrong type or an impossible value."""


class InterfaceError(InputError):
    """An FMU does not offer what the coupling needs (variable missing, wrong causality or type)."""


class SimulationError(RuntimeError):
    """An FMU call failed mid-run.

    Attributes
    ----------
    time : float
        Communication point at which the failing step started [s].
    role : str
        "structural" or "thermal".
    fmu_log : list[str]
        Messages the FMU logged before failing (its own account of why).
    results : object
        The partial `orchestrator.results.Results` (what was computed before the failure).
    """

    def __init__(self, message: str, *, time: float, role: str, fmu_log=(), results=None):
        super().__init__(message)
        self.time = time
        self.role = role
        self.fmu_log = list(fmu_log)
        self.results = results


class BuildError(RuntimeError):
    """build_fmus could not build an FMU; ``log`` holds the build's own output."""

    def __init__(self, message: str, log: str = ""):
        super().__init__(message)
        self.log = log
