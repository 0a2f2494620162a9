"""``boomsim``: run scenes, plot results, build and inspect FMUs.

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

PROG = "boomsim"
SCENES_DIR = Path(__file__).resolve().parents[1] / "scenes"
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


class _Parser(argparse.ArgumentParser):
    """argparse that reports a usage error in one line (exit 2), like every other bad input."""

    def error(self, message):
        self.exit(2, f"{PROG}: error: {message} (see '{self.prog} --help')\n")


def _parser() -> argparse.ArgumentParser:
    p = _Parser(prog=PROG, description="Thermally induced dynamics of a spacecraft with a deploying "
                "flexible boom (Shen, Li, Liu, Hu), co-simulated as FMI 2.0 FMUs.",
                epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True

    r = sub.add_parser("run", help="run a scene", epilog=EPILOG,
                       formatter_class=argparse.RawDescriptionHelpFormatter,
                       description="Run a scene: build the FMUs it needs (cached), co-simulate, write "
                       "DIR/results.csv (flushed as it goes) and DIR/run.json.")
    r.add_argument("scene", metavar="SCENE", help="scene TOML file, or the name of a shipped scene")
    r.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override a scene value (repeatable), e.g. --set boom.tip_mass=2.0")
    r.add_argument("--out", metavar="DIR", help="output folder (default: results/<scene name>)")
    r.add_argument("--quiet", action="store_true", help="no progress bar even on a terminal")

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
    from .sweep import add_subcommands          # boomsim sweep, boomsim study
    add_subcommands(sub)
    from . import check, export                 # boomsim check, boomsim export
    export.add_subcommand(sub)
    check.add_subcommand(sub)
    return p


def _scene_path(text: str) -> Path:
    p = Path(text)
    if not p.exists() and not p.suffix and (SCENES_DIR / f"{text}.toml").is_file():
        return SCENES_DIR / f"{text}.toml"
    return p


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


def cmd_run(args) -> int:
    from . import master
    from .scene import load_scene
    scene = load_scene(_scene_path(args.scene), args.overrides)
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


def main(argv=None) -> int:
    """Entry point of ``boomsim`` and ``python -m orchestrator``; returns the exit status."""
    try:
        args = _parser().parse_args(argv)
    except SystemExit as exc:          # --help (0) or a usage error (2)
        return exc.code if isinstance(exc.code, int) else 2
    command = {"run": cmd_run, "plot": cmd_plot, "build": cmd_build, "inspect": cmd_inspect}.get(args.command) or args.func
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
