"""The Python entry point: `simulate` runs a scene and returns its columns, as FMPy's ``simulate_fmu`` does.

    from orchestrator import simulate

    res = simulate("default", heating__incidence_deg=60, run__end_time=20)
    res["tip_deflection_z"]          # numpy array over res["time"]
    res.to_pandas()                  # a DataFrame (needs pandas)

It is the same run as ``boomsim run`` (`orchestrator.master.run` on a scene from `orchestrator.scene`) with
the same checks: a bad key or value raises the `InputError` whose text the command line prints.  Nothing
is written unless ``out`` names a folder.
"""
from __future__ import annotations

import os
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any, Callable, Iterable

from .errors import InputError
from .scene import Scene, find_scene, load_scene

if TYPE_CHECKING:
    from .results import Results

KEY_SEPARATOR = "__"     # keyword spelling of the dot in a scene key: heating__incidence_deg


def keyword_overrides(keywords: Mapping[str, Any]) -> list[tuple[str, Any]]:
    """``{"heating__incidence_deg": 60}`` -> ``[("heating.incidence_deg", 60)]``.

    Raises
    ------
    InputError
        A keyword without ``__`` (it names no section), naming the keyword.
    """
    out = []
    for word, value in keywords.items():
        section, sep, key = word.partition(KEY_SEPARATOR)
        if not sep or not section or not key:
            raise InputError(f"simulate(): keyword {word!r} is not SECTION{KEY_SEPARATOR}KEY "
                             f"(e.g. boom{KEY_SEPARATOR}elements=4 for the scene key boom.elements)")
        out.append((f"{section}.{key}", value))
    return out


def resolve_scene(scene: Scene | str | os.PathLike = "default",
                  overrides: Mapping[str, Any] | Iterable[str | tuple[str, Any]] | None = None,
                  **keywords: Any) -> Scene:
    """The validated scene `simulate` runs: ``scene`` with ``overrides`` and then ``keywords`` applied.

    Parameters are those of `simulate`.  Raises `InputError` (unknown key, wrong type, impossible value,
    a key given twice, a missing scene file), with the message ``boomsim run --set`` prints.
    """
    if isinstance(scene, Scene):
        base = scene
    elif isinstance(scene, (str, os.PathLike)):
        base = load_scene(find_scene(scene))
    else:
        raise InputError(f"simulate(): scene must be a Scene, a scene file or a shipped scene name, "
                         f"got {type(scene).__name__}")
    if overrides is None:
        pairs: list = []
    elif isinstance(overrides, Mapping):
        pairs = list(overrides.items())
    elif isinstance(overrides, (str, bytes)):
        raise InputError(f"simulate(): overrides must be a dict or a list, got the string {overrides!r}")
    else:
        pairs = list(overrides)
    pairs += keyword_overrides(keywords)
    names = [p.partition("=")[0].strip() if isinstance(p, str) else p[0] for p in pairs]
    for n in names:
        if names.count(n) > 1:
            raise InputError(f"simulate(): {n} is given more than once")
    return base.with_overrides(pairs) if pairs else base


def simulate(scene: Scene | str | os.PathLike = "default",
             overrides: Mapping[str, Any] | Iterable[str | tuple[str, Any]] | None = None, *,
             out: str | os.PathLike | None = None, progress: Callable[[float, float], None] | None = None,
             cache: str | os.PathLike | None = None, **keywords: Any) -> "Results":
    """Run a scene and return its results by column name.

    Parameters
    ----------
    scene : Scene, path or str
        A `Scene`, a scene TOML file, or the name of a shipped scene (``"default"``, ``"heated_cantilever"``:
        ``scenes/<name>.toml``).
    overrides : dict or list, optional
        Scene values to change: ``{"heating.incidence_deg": 60}``, or ``(key, value)`` pairs or
        ``"key=value"`` strings (as ``boomsim run --set``).
    out : path, optional
        Folder for ``results.csv`` (streamed as the run goes) and ``run.json``; by default nothing is
        written and the results stay in memory (8 bytes per recorded value): give ``out`` for long runs.
    progress : callable(t, end_time), optional
        Called after every communication step with the time reached [s].
    cache : path, optional
        Root of the FMU cache (default ``$BOOMSIM_CACHE`` or ``~/.cache/boomsim``).
    **keywords
        Scene values as keywords, the dot of the key written ``__``: ``heating__incidence_deg=60``,
        ``run__end_time=20.0``; applied after ``overrides``.

    Returns
    -------
    orchestrator.results.Results
        A read-only mapping column name -> numpy array (``res["tip_deflection_z"]``, ``res["T1[11]"]``,
        ``res.time``), ``res.columns``, ``res.info`` (the run.json content: scene values, FMUs, wall
        time), ``res.to_pandas()``.

    Raises
    ------
    InputError
        Bad scene, key or value, or an FMU that does not fit (nothing is run); the message is the one
        ``boomsim`` prints for the same input.
    SimulationError
        An FMU failed mid-run; ``exc.results`` holds the columns up to then.
    KeyboardInterrupt
        Ctrl-C (or ``progress`` raising it) mid-run; ``exc.results`` holds the columns up to then.
    """
    from . import master
    return master.run(resolve_scene(scene, overrides, **keywords), out, progress=progress, cache=cache)
