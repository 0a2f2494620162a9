"""``boomsim``: the command line.  Every subcommand's parser and its ``cmd_*`` function live here.

Commands: ``run``, ``plot``, ``build``, ``inspect``, ``sweep``, ``study``, ``export``, ``check``.  This module is
the top of the orchestrator's import graph: it imports the library modules (`scene`, `master`, `batch`,
`sweep`, `study`, `export`, `check`, `plot`), none of which imports it (docs/architecture.md).

Exit status: 0 done; 1 an FMU failed mid-run (results so far kept); 2 bad input (unknown key, wrong
type, impossible value, missing or mismatched FMU), reported as one line naming the key or variable;
130 interrupted.
"""
from __future__ import annotations

import argparse
import os
import signal
import sys
import time
import warnings
from pathlib import Path

from .errors import BuildError, InputError, SimulationError
from .scene import Scene, find_scene, load_scene

PROG = "boomsim"
BAR_WIDTH = 30         # characters of the progress bar
BAR_INTERVAL = 0.2     # s of wall time between progress-bar redraws

EPILOG = """\
examples:
  boomsim run scenes/default.toml                       # Fig. 7b case -> results/default/
  boomsim run scenes/deploy_beta0_0rpm.toml --out results/b0
  boomsim run scenes/heated_cantilever.toml --set run.end_time=50 --set run.coupling=iterative
  boomsim run scenes/default.toml --set heating.fmu=path/to/Other.fmu   # swap the thermal FMU
  boomsim run default --set boom.elements=6              # shipped scene by name, 6-element FMUs
  boomsim plot results/default                          # PNGs in the style of Figs. 7-10
  boomsim plot results/deploy_noheat_0rpm results/deploy_beta0_0rpm results/deploy_beta80_0rpm
  boomsim build --elements 10 --out build/              # FMUs by hand (runs build them on demand)
  boomsim inspect build/BoomThermal.fmu                 # inputs, outputs, parameters
"""
SWEEP_EPILOG = """\
examples:
  boomsim sweep scenes/flutter_map.toml --vary heating.incidence_deg=60,70,80,-80 \\
      --vary hub.spin_rate_rpm=0,3 --out results/flutter_map
  boomsim sweep heated_cantilever --set run.end_time=30 --vary boom.tip_mass=0.5,1.5 --out results/tip --jobs 2
  boomsim sweep default --vary deployment.speed=0.1,0.2 --out results/speed --scheduler tcp://127.0.0.1:8786
"""
STUDY_EPILOG = """\
examples:
  boomsim study heated_cantilever --set run.end_time=30 --vary solver.time_step=0.01,0.005,0.0025 \\
      --vary run.coupling=jacobi,gauss-seidel,iterative --out results/study_hc
  boomsim study default --vary boom.elements=4,6,10 --reference boom.elements=10 --out results/study_mesh
  boomsim study default --vary boom.elements=10,15,20 --reference-data docs/reference/fig7b_reference.csv \\
      --out results/study_converged        # distances to the shipped converged reference (docs/accuracy.md)
"""
EXPORT_EPILOG = """\
examples:
  boomsim export scenes/default.toml --out export/          # export/default.ssp, export/OspSystemStructure.xml
  boomsim export default --set boom.elements=4 --out export4
"""
_RAW = dict(formatter_class=argparse.RawDescriptionHelpFormatter)
SCENE_HELP = "scene TOML file, or the name of a shipped scene"


# --------------------------------------------------------------------------------------------------
# Parsers
# --------------------------------------------------------------------------------------------------
class _Parser(argparse.ArgumentParser):
    """argparse that reports a usage error in one line (exit 2), like every other bad input."""

    def error(self, message):
        self.exit(2, f"{PROG}: error: {message} (see '{self.prog} --help')\n")


def _add_set(p, what: str = "override a scene value (repeatable), e.g. --set boom.tip_mass=2.0") -> None:
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.KEY=VALUE", help=what)


def _add_run(sub) -> None:
    r = sub.add_parser("run", help="run a scene", epilog=EPILOG, **_RAW,
                       description="Run a scene: build the FMUs it needs (cached), co-simulate, write "
                       "DIR/results.csv (flushed as it goes) and DIR/run.json.")
    r.add_argument("scene", metavar="SCENE", help=SCENE_HELP)
    _add_set(r)
    r.add_argument("--out", metavar="DIR", help="output folder (default: results/<scene name>)")
    r.add_argument("--quiet", action="store_true", help="no progress bar even on a terminal")


def _add_files(sub) -> None:
    """``plot``, ``build``, ``inspect``: commands on files rather than scenes."""
    pl = sub.add_parser("plot", help="plot results (PNG)",
                        description="PNG figures in the style of the paper's Figs. 7-10 (tip z/y "
                        "deflection, hub attitude angle, T0/T1 at some nodes) and Fig. 5 (length).")
    pl.add_argument("dirs", nargs="+", metavar="DIR", help="run folder(s); several are overlaid")
    pl.add_argument("--out", metavar="PNGDIR", help="folder for the PNGs (default: the first DIR)")
    pl.add_argument("--nodes", metavar="K", type=int, nargs="+", help="nodes for the temperature plot")

    b = sub.add_parser("build", help="build the project FMUs",
                       description="Build BoomStructure, BoomThermal, BoomThermalQuasiSteady and "
                       "BoomThermalPrescribed (runs build them on demand; this is for by hand).")
    b.add_argument("--elements", type=int, default=10, metavar="N", help="beam elements (default 10)")
    b.add_argument("--out", metavar="DIR", help="output folder (default: the FMU cache)")

    i = sub.add_parser("inspect", help="show an FMU's interface",
                       description="Inputs, outputs and parameters (with defaults and descriptions).")
    i.add_argument("fmu", metavar="FMU", help=".fmu file")


def _add_batch(sub) -> None:
    """``sweep`` and ``study`` (`orchestrator.batch` runs their points)."""
    s = sub.add_parser("sweep", help="run a scene over a grid of settings", epilog=SWEEP_EPILOG, **_RAW,
                       description="Run the cartesian product of the --vary lists, each point in its own "
                       "process (finished points are skipped on a re-run); write DIR/runs/<key=value,...>/, "
                       "DIR/sweep.csv (summaries per run) and DIR/sweep.png.")
    t = sub.add_parser("study", help="accuracy against wall time", epilog=STUDY_EPILOG, **_RAW,
                       description="Vary one setting at a time about a reference run (finest value per key, "
                       "or --reference); write DIR/study.csv, DIR/study.md and the work-precision plot "
                       "DIR/study.png.")
    for p in (s, t):
        p.add_argument("scene", metavar="SCENE", help=SCENE_HELP)
        p.add_argument("--vary", action="append", default=[], required=True, metavar="KEY=V1,V2,...",
                       help="a setting and its values (repeatable)")
        _add_set(p, "override a base-scene value for every run (repeatable)")
        p.add_argument("--out", required=True, metavar="DIR", help="output folder")
        p.add_argument("--jobs", type=int, metavar="N", help="concurrent local runs (default: all cores)")
        p.add_argument("--scheduler", metavar="ADDRESS", help="Dask distributed scheduler (tcp://host:port)")
        p.add_argument("--no-plot", action="store_true", help="skip the PNG")
        p.add_argument("--quiet", action="store_true", help="no line per finished run")
    t.add_argument("--reference", action="append", default=[], metavar="KEY=V",
                   help="reference value of a varied key (default: its finest value)")
    t.add_argument("--reference-data", metavar="CSV",
                   help="measure every run against this history instead of the reference run: a results.csv, "
                   "or a converged reference such as docs/reference/fig7b_reference.csv (first column time)")


def _add_ecosystem(sub) -> None:
    """``export`` and ``check`` (the scene as SSP / OSP, and its FMI checks)."""
    from .check import AGREEMENT_TOL, CHECK_STEPS
    e = sub.add_parser("export", help="write the scene as SSP 1.0 and OSP system structure",
                       epilog=EXPORT_EPILOG, **_RAW,
                       description="Write DIR/<scene>.ssp (SSP 1.0: SystemStructure.ssd + resources/*.fmu) "
                       "and DIR/OspSystemStructure.xml with the FMUs beside it: the same FMUs, start values "
                       "and connections as 'boomsim run' (libcosim's fixed-step algorithm = run.coupling jacobi).")
    e.add_argument("scene", metavar="SCENE", help=SCENE_HELP)
    _add_set(e, "override a scene value (repeatable)")
    e.add_argument("--out", metavar="DIR", help="output folder (default: export/<scene name>)")
    e.add_argument("--force", action="store_true", help="write into DIR even if it holds files (they are replaced)")

    c = sub.add_parser("check", help="validate a scene's FMUs, interface and libcosim agreement",
                       description="Validate every FMU of the scene (fmpy), check the coupling interface "
                       "(a swapped heating.fmu / boom.fmu: every difference by variable name), and run "
                       f"--steps communication steps in the orchestrator (jacobi) and in libcosim: the tip "
                       f"deflections must agree to {AGREEMENT_TOL:g} m.  Exit 0 if all hold, 1 if not, "
                       "2 for bad input.")
    c.add_argument("scene", metavar="SCENE", nargs="?", default="default",
                   help=f"{SCENE_HELP} (default: default)")
    _add_set(c, "override a scene value (repeatable), e.g. --set boom.elements=2")
    c.add_argument("--steps", type=int, default=CHECK_STEPS, metavar="N",
                   help=f"communication steps to run in each master (default {CHECK_STEPS})")


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog=PROG, description="Thermally induced dynamics of a spacecraft with a deploying "
                "flexible boom (Shen, Li, Liu, Hu), co-simulated as FMI 2.0 FMUs.", epilog=EPILOG, **_RAW)
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for add in (_add_run, _add_files, _add_batch, _add_ecosystem):
        add(sub)
    return p


def _scene(args) -> Scene:
    """The scene a command names (a file or a shipped name), with its ``--set`` overrides."""
    return load_scene(find_scene(args.scene), args.overrides)


# --------------------------------------------------------------------------------------------------
# Commands
# --------------------------------------------------------------------------------------------------
class _Progress:
    """A one-line progress bar on stderr (only drawn on a terminal)."""

    def __init__(self, label: str, enabled: bool):
        self.label, self.enabled = label, enabled
        self.t0 = time.perf_counter()
        self.last = 0.0

    def __call__(self, t: float, end: float) -> None:
        now = time.perf_counter()
        if not self.enabled or (now - self.last < BAR_INTERVAL and t < end):
            return
        self.last = now
        frac = min(1.0, t / end) if end > 0 else 1.0
        wall = now - self.t0
        eta = wall * (1.0 - frac) / frac if frac > 0 else float("nan")
        bar = "#" * int(BAR_WIDTH * frac)
        sys.stderr.write(f"\r{self.label} [{bar:<{BAR_WIDTH}}] {100 * frac:5.1f}%  t = {t:8.3f} s  "
                         f"wall {wall:6.1f} s  eta {eta:6.1f} s ")
        sys.stderr.flush()

    def done(self) -> None:
        if self.enabled:
            sys.stderr.write("\n")
            sys.stderr.flush()


class _Stop:
    """SIGTERM/SIGINT during a run: stop after the current step (a KeyboardInterrupt raised inside an
    FMU's Python code would look like an FMU failure); a second signal stops at once."""

    requested = None

    @classmethod
    def handler(cls, signum, frame):
        if cls.requested is not None:
            raise KeyboardInterrupt
        cls.requested = signal.Signals(signum).name

    @classmethod
    def check(cls):
        if cls.requested is not None:
            raise KeyboardInterrupt


class _notices:
    """``with _notices():`` the FMUs' announcements of a wait (a first-ever kernel compile) go to stderr as they
    arrive, one line each: "boomsim: compiling the structural kernel, once per machine: ~45 s"."""

    def __enter__(self):
        from . import fmi_host
        self.host, self.previous = fmi_host, fmi_host.NOTICE
        fmi_host.NOTICE = self.say
        return self

    @staticmethod
    def say(text: str) -> None:
        sys.stderr.write(f"{PROG}: {' '.join(text.split())}\n")
        sys.stderr.flush()

    def __exit__(self, *exc):
        self.host.NOTICE = self.previous
        return False


def cmd_run(args) -> int:
    from . import master
    scene = _scene(args)
    out = Path(args.out) if args.out else Path("results") / scene.name
    tty = sys.stderr.isatty() and not args.quiet
    bar = _Progress(scene.name, tty)

    def progress(t, end):
        _Stop.check()                 # run.json then says "interrupted"
        bar(t, end)

    _Stop.requested = None
    previous = {sig: signal.signal(sig, _Stop.handler) for sig in (signal.SIGTERM, signal.SIGINT)}
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", RuntimeWarning)
        try:
            with _notices():
                res = master.run(scene, out, progress=progress)
        finally:
            bar.done()
            for sig, h in previous.items():
                signal.signal(sig, h)
    for w in caught:
        sys.stderr.write(f"{PROG}: warning: {w.message}\n")
    if tty:
        wt = res.info.get("wall_time", {})
        frac = wt.get("master_overhead_fraction")
        over = f", master overhead {100 * frac:.1f} %" if frac is not None else ""
        sys.stderr.write(f"{PROG}: wrote {out / 'results.csv'} ({len(res.time)} rows x {len(res.columns)} "
                         f"columns) and run.json in {wt.get('total', 0.0):.1f} s{over}\n")
    return 0


def cmd_plot(args) -> int:
    from . import plot
    for d in args.dirs:
        if not (Path(d) / "results.csv").is_file():
            raise InputError(f"{d}: no results.csv (run a scene with --out {d} first)")
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        raise InputError("boomsim plot needs matplotlib: pip install matplotlib") from None
    paths = plot.plot_runs(args.dirs, args.out, nodes=args.nodes)
    for p in paths:
        print(p)
    return 0


def cmd_build(args) -> int:
    from . import fmu_cache
    if args.elements < 1:
        raise InputError(f"--elements must be >= 1, got {args.elements}")
    if args.out:
        build = fmu_cache.load_build_module()
        try:
            made = build.build_all(elements=args.elements, out_dir=Path(args.out))
        except Exception as exc:
            lines = [ln for ln in str(exc).splitlines() if ln.strip()]
            raise BuildError(f"building the FMUs failed: {lines[-1] if lines else type(exc).__name__}",
                             str(exc)) from None
    else:
        made = fmu_cache.built_fmus(fmu_cache.BUILT_FMUS, args.elements)
    for name, path in made.items():
        print(f"{name}: {path}")
    return 0


def _group(variables):
    """Collapse node arrays (T0[1..11], rz[1..11,1..3]) into one line each."""
    import re
    groups: dict[str, list] = {}
    order = []
    for v in variables:
        m = re.match(r"^([^\[]+)\[([\d,]+)\]$", v.name)
        base = m.group(1) if m else v.name
        if base not in groups:
            groups[base] = []
            order.append(base)
        groups[base].append((v, m.group(2) if m else None))
    lines = []
    for base in order:
        items = groups[base]
        v0 = items[0][0]
        if items[0][1] is None:
            name = base
        else:
            idx = [tuple(int(i) for i in ix.split(",")) for _, ix in items]
            ranges = [f"{min(c)}..{max(c)}" for c in zip(*idx)]
            name = f"{base}[{','.join(ranges)}]"
        starts = {v.start for v, _ in items}
        start = f" = {v0.start}" if v0.start is not None and len(starts) == 1 else ""
        if len(starts) > 1:
            start = " = (per entry)"
        unit = f" {v0.unit}" if getattr(v0, "unit", None) else ""          # modelDescription attributes
        lo, hi = getattr(v0, "min", None), getattr(v0, "max", None)
        span = f" in [{'' if lo is None else lo}, {'' if hi is None else hi}]" if lo is not None or hi is not None else ""
        desc = f"  {v0.description}" if v0.description else ""
        lines.append(f"    {name:<34} {v0.type:<8}{start}{unit}{span}{desc}")
    return lines


def cmd_inspect(args) -> int:
    from fmpy import read_model_description
    path = Path(args.fmu)
    if not path.is_file():
        raise InputError(f"{args.fmu}: no such FMU file")
    try:
        md = read_model_description(str(path), validate=False)
    except Exception as exc:
        raise InputError(f"{args.fmu}: not a valid FMU ({type(exc).__name__})") from None
    cs = md.coSimulation
    print(f"{path.name}: {md.modelName}  (FMI {md.fmiVersion}, {md.generationTool}, GUID {md.guid})")
    if md.description:
        print(f"  {md.description}")
    if cs is not None:
        print(f"  co-simulation: get/set state {'yes' if cs.canGetAndSetFMUstate else 'no'}, "
              f"serialize state {'yes' if cs.canSerializeFMUstate else 'no'}")
    for title, causality in (("inputs", ("input",)), ("outputs", ("output",)),
                             ("parameters", ("parameter", "calculatedParameter"))):
        vs = [v for v in md.modelVariables if v.causality in causality]
        print(f"  {title} ({len(vs)}):")
        for line in _group(vs):
            print(line)
    return 0


def _batch_inputs(args):
    from .batch import parse_vary
    if args.jobs is not None and args.jobs < 1:
        raise InputError(f"--jobs must be >= 1, got {args.jobs}")
    scene = _scene(args)
    varies = [parse_vary(v) for v in args.vary]
    log = None if args.quiet else (lambda line: (sys.stderr.write(f"{PROG}: {line}\n"), sys.stderr.flush()))
    return scene, varies, log


def _batch_done(rows, what: str, path: Path) -> int:
    bad = [r for r in rows if r["status"] != "completed"]
    sys.stderr.write(f"{PROG}: {what} of {len(rows)} runs -> {path}"
                     f"{f'; {len(bad)} not completed' if bad else ''}\n")
    return 1 if bad else 0


def cmd_sweep(args) -> int:
    """``boomsim sweep``: exit 0 when every point completed, 1 when some failed, 2 on bad input."""
    from .sweep import sweep
    scene, varies, log = _batch_inputs(args)
    rows = sweep(scene, varies, args.out, jobs=args.jobs, scheduler=args.scheduler, plot=not args.no_plot, log=log)
    return _batch_done(rows, "sweep", Path(args.out) / "sweep.csv")


def cmd_study(args) -> int:
    """``boomsim study``: exit 0 when every run completed, 1 when some failed, 2 on bad input."""
    from .scene import parse_override
    from .study import study
    scene, varies, log = _batch_inputs(args)
    reference = []
    for text in args.reference:
        name, sep, _ = text.partition("=")
        if not sep:
            raise InputError(f"--reference {text!r}: expected SECTION.KEY=VALUE")
        reference.append(parse_override(text))
    given = None
    if args.reference_data:
        from .study import COMPARED_COLUMNS, load_reference_data
        given = load_reference_data(args.reference_data)          # InputError names the file and the fault
        if not set(COMPARED_COLUMNS) & set(given.columns):
            raise InputError(f"--reference-data {args.reference_data}: none of the compared columns "
                             f"({', '.join(COMPARED_COLUMNS)}) is in it (its columns: "
                             f"{', '.join(given.columns[:8])}{', ...' if len(given.columns) > 8 else ''})")
    rows = study(scene, varies, args.out, reference=reference, jobs=args.jobs, scheduler=args.scheduler,
                 plot=not args.no_plot, log=log, reference_results=given)
    return _batch_done(rows, "study", Path(args.out) / "study.md")


def cmd_export(args) -> int:
    """``boomsim export``: print the files written; 0 on success (bad input raises InputError: exit 2)."""
    from .export import export
    scene = _scene(args)
    out = Path(args.out) if args.out else Path("export") / scene.name
    if out.exists() and not out.is_dir():
        raise InputError(f"--out {out}: is a file, not a folder")
    if out.is_dir() and any(out.iterdir()) and not args.force:
        raise InputError(f"--out {out}: the folder is not empty (an earlier export?); choose another folder, "
                         f"or add --force to replace its files")
    done = export(scene, out)
    print(f"{done.ssp}  (SSP 1.0, validated; {len(done.connections)} connections)")
    print(f"{done.osp}  (OSP libcosim; {', '.join(p.name for p in done.fmus.values())} beside it)")
    return 0


def cmd_check(args) -> int:
    """``boomsim check``: 0 if every check holds, 1 otherwise (bad input raises InputError: exit 2)."""
    from .check import check_scene
    scene = _scene(args)
    with _notices():
        rep = check_scene(scene, steps=args.steps, report=lambda line: print(line, flush=True))
    print("check: " + ("passed" if rep.ok else "FAILED"))
    return 0 if rep.ok else 1


COMMANDS = {"run": cmd_run, "plot": cmd_plot, "build": cmd_build, "inspect": cmd_inspect, "sweep": cmd_sweep,
            "study": cmd_study, "export": cmd_export, "check": cmd_check}


def main(argv=None) -> int:
    """Entry point of ``boomsim`` and ``python -m orchestrator``; returns the exit status."""
    try:
        args = _parser().parse_args(argv)
    except SystemExit as exc:          # --help (0) or a usage error (2)
        return exc.code if isinstance(exc.code, int) else 2
    command = COMMANDS[args.command]
    try:
        return command(args)
    except InputError as exc:
        sys.stderr.write(f"{PROG}: error: {' '.join(str(exc).split())}\n")
        return 2
    except BuildError as exc:
        sys.stderr.write(f"{PROG}: {' '.join(str(exc).split())}\n")
        return 1
    except SimulationError as exc:
        where = ""
        if exc.results is not None and exc.results.out_dir is not None:
            where = f"; results up to then kept in {exc.results.out_dir}"
            if exc.results.info.get("previous_results_kept"):
                where += " (the earlier completed run: results.previous.csv, run.previous.json)"
        sys.stderr.write(f"{PROG}: {' '.join(str(exc).split())}{where}\n")
        return 1
    except KeyboardInterrupt:
        sys.stderr.write(f"\n{PROG}: interrupted\n")
        return 130
    except BrokenPipeError:
        try:
            sys.stdout = open(os.devnull, "w")
        except OSError:
            pass
        return 1


def entry() -> None:
    """The ``boomsim`` program (console script and ``python -m orchestrator``): `main`, then the process ends.

    The end skips the interpreter's teardown, which after a run costs 0.2-0.4 s (freeing numba's, scipy's and the
    FMUs' modules object by object) and serves no purpose in a process that ends: the atexit handlers run in their
    order (among them the release of pythonfmu's state in `fmi_host`), stdout and stderr are flushed, and every
    file of the run was closed by the run itself; then ``os._exit``.  Running the handlers early takes CPython's
    ``atexit._run_exitfuncs`` (no public API does it).  Where that is missing, other threads are still alive, or
    flushing fails, the ordinary exit is taken after ``gc.freeze()``, which spares its garbage collections the
    modules.  From main's return to the process gone, a 0.1 s run of the 4-element heated cantilever: ordinary exit
    465 ms, with gc.freeze 81 ms, the handlers and os._exit 13 ms (median of 8 alternating).
    """
    import atexit
    import gc
    import threading
    code = main()
    run_handlers = getattr(atexit, "_run_exitfuncs", None)
    if run_handlers is None or threading.active_count() > 1:
        gc.freeze()
        raise SystemExit(code)
    run_handlers()
    try:
        sys.stdout.flush()
        sys.stderr.flush()
    except (OSError, ValueError):
        raise SystemExit(code) from None
    os._exit(code if isinstance(code, int) and 0 <= code <= 255 else 1)
