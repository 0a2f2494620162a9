"""The converged Fig. 7(b) reference: make it, ship its histories, and measure a run against it.

    python benchmarks/fig7b_reference.py make --elements 40 --tolerance 1e-8 --out /tmp/ref/n40_tol1e-8
    python benchmarks/fig7b_reference.py extract /tmp/ref/n40_tol1e-8          # -> docs/reference/fig7b_reference.csv
    python benchmarks/fig7b_reference.py compare results/default [more runs ...]
    python benchmarks/fig7b_reference.py compare /tmp/ref/n40_tol1e-8 --reference /tmp/ref/n80_tol1e-8
    python benchmarks/fig7b_reference.py plot results/default                  # -> docs/figures/default_vs_reference.png

``make`` runs ``boomsim run scenes/default.toml`` at the reference settings: ``boom.elements`` and
``solver.step_tolerance`` as given, structural steps of at most 2.5 ms, communication step 0.01 s, iterative
coupling (converged at every communication step). ``extract`` keeps the columns a user compares with the
paper's Fig. 7(b) and Fig. 9 (tip deflections, hub attitude, spin rate, temperatures at the tip and mid-length
nodes) and writes them with the run's settings beside them (``.json``).

The measures (``measures``), each the run against the reference on the reference's time grid:

- ``amplitude``: max_t |E_run(t) - E_ref(t)| / max|z_ref| with the running peak E(t) = max_{s<=t} |tip z(s)|
  (orchestrator.study's envelope measure): the vibration amplitude a plot shows, blind to phase;
- ``mean_z``: |mean_run - mean_ref| / |mean_ref| of tip z over the post-deployment window [t_stop + 1 s, end]
  (the thermal bending the boom settles about, -53 mm);
- ``mean_y``: the same difference for tip y, divided by max|y_ref| instead: the in-plane swing (+-0.2 m) has a
  mean of only 8 mm, which depends on where the window cuts the last swing;
- ``post_std_z``: the same for the standard deviation of tip z about its mean in that window (the remaining
  vibration's size);
- ``pointwise_start``, ``pointwise_post``: max |z_run - z_ref| / max|z_ref| over the first 5 s (the stub's
  ringing at up to 410 rad/s) and over the post-deployment window: phase-sensitive, shown to say where they are
  ill-posed (compare two references with each other);
- ``attitude`` [deg], ``T1_tip`` [K]: max absolute differences.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from orchestrator.results import Results  # noqa: E402

REFERENCE_CSV = REPO / "docs" / "reference" / "fig7b_reference.csv"
FIGURE = REPO / "docs" / "figures" / "default_vs_reference.png"
REFERENCE_SETTINGS = ("solver.time_step=0.0025", "run.communication_step=0.01", "run.coupling=iterative")
DEPLOYMENT_STOP = 39.0      # s, Fig. 5 (scenes/default.toml: 0.1 m/s2 for 2 s, 0.2 m/s, -0.1 m/s2 from 37 s)
SETTLE = 1.0                # s after the stop before the post-deployment window opens
START_WINDOW = 5.0          # s: the 0.1 m stub's fast ringing
KEPT = ("time", "boom_length", "tip_deflection_y", "tip_deflection_z", "hub_attitude_angle", "hub_spin_rate_rpm")


def node_columns(columns):
    """(tip node, mid-length node) numbers of a run's T columns (nodes 1..n+1, n even or odd)."""
    nodes = sorted({int(c[3:-1]) for c in columns if c.startswith("T0[")})
    tip = nodes[-1]
    return tip, (tip + 1) // 2 if (tip - 1) % 2 == 0 else None


def load(path) -> dict[str, np.ndarray]:
    """A run folder (results.csv) or an extracted reference CSV, as columns with T*_tip / T*_mid names."""
    path = Path(path)
    if path.is_dir():
        res = Results.load(path)
        cols = {name: np.asarray(res[name], dtype=float) for name in KEPT if name in res.columns}
        tip, mid = node_columns(res.columns)
        for j in range(3):
            cols[f"T{j}_tip"] = np.asarray(res[f"T{j}[{tip}]"], dtype=float)
            if mid is not None:
                cols[f"T{j}_mid"] = np.asarray(res[f"T{j}[{mid}]"], dtype=float)
        return cols
    data = np.genfromtxt(path, delimiter=",", names=True, comments="#")
    return {name: np.asarray(data[name], dtype=float) for name in data.dtype.names}


def _pair(ref, run, name):
    """(reference, run interpolated onto the reference grid) over the common span."""
    t_ref, t = ref["time"], run["time"]
    span = (t_ref >= t[0] - 1e-9) & (t_ref <= t[-1] + 1e-9)
    return t_ref[span], ref[name][span], np.interp(t_ref[span], t, run[name])


def measures(run, ref) -> dict[str, float]:
    """The error measures of the module docstring, run against ref."""
    t, zr, z = _pair(ref, run, "tip_deflection_z")
    _, yr, y = _pair(ref, run, "tip_deflection_y")
    peak = np.max(np.abs(zr))
    post = t >= DEPLOYMENT_STOP + SETTLE
    start = t <= START_WINDOW
    env_r, env = np.maximum.accumulate(np.abs(zr)), np.maximum.accumulate(np.abs(z))
    out = {
        "amplitude": float(np.max(np.abs(env - env_r)) / peak),
        "mean_z": float(abs(z[post].mean() - zr[post].mean()) / abs(zr[post].mean())),
        "mean_y": float(abs(y[post].mean() - yr[post].mean()) / np.max(np.abs(yr))),
        "post_std_z": float(abs(z[post].std() - zr[post].std()) / zr[post].std()),
        "pointwise_start": float(np.max(np.abs(z[start] - zr[start])) / peak),
        "pointwise_post": float(np.max(np.abs(z[post] - zr[post])) / peak),
    }
    _, ar, a = _pair(ref, run, "hub_attitude_angle")
    out["attitude"] = float(np.max(np.abs(a - ar)))
    _, Tr, T = _pair(ref, run, "T1_tip")
    out["T1_tip"] = float(np.max(np.abs(T - Tr)))
    return out


def cmd_make(args):
    cmd = [sys.executable, "-m", "orchestrator", "run", str(REPO / "scenes" / "default.toml"),
           "--set", f"boom.elements={args.elements}", "--set", f"solver.step_tolerance={args.tolerance}"]
    for s in REFERENCE_SETTINGS:
        cmd += ["--set", s]
    cmd += ["--out", args.out]
    print(" ".join(cmd), flush=True)
    return subprocess.call(cmd, cwd=REPO)


def cmd_extract(args):
    run_dir = Path(args.run)
    cols = load(run_dir)
    info = json.loads((run_dir / "run.json").read_text())
    names = list(cols)
    target = Path(args.to)
    target.parent.mkdir(parents=True, exist_ok=True)
    np.savetxt(target, np.column_stack([cols[n] for n in names]), delimiter=",", header=",".join(names),
               comments="", fmt="%.10g")
    meta = {"made_by": f"python benchmarks/fig7b_reference.py extract {run_dir}", "run_status": info["status"],
            "settings": info["fmus"]["structural"]["start_values"],
            "communication_step": info["steps"]["communication_step"], "coupling": info["coupling"]["scheme"],
            "wall_time_total_s": info["wall_time"]["total"], "columns": names}
    target.with_suffix(".json").write_text(json.dumps(meta, indent=1) + "\n")
    print(f"wrote {target} ({len(cols['time'])} rows) and {target.with_suffix('.json').name}")
    return 0


def cmd_compare(args):
    ref = load(args.reference)
    keys = None
    for run in args.runs:
        m = measures(load(run), ref)
        if keys is None:
            keys = list(m)
            print(f"reference: {args.reference}")
            print(f"{'run':<40}" + "".join(f"{k:>16}" for k in keys))
        wall = ""
        info = Path(run) / "run.json"
        if info.is_file():
            wall = f"   wall {json.loads(info.read_text())['wall_time']['total']:.1f} s"
        print(f"{str(run)[-40:]:<40}" + "".join(f"{m[k]:>16.3g}" for k in keys) + wall)
    return 0


def cmd_plot(args):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ref, run = load(args.reference), load(args.run)
    fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    for ax, name, label in ((axes[0], "tip_deflection_z", "tip z [m]"), (axes[1], "tip_deflection_y", "tip y [m]"),
                            (axes[2], "T1_tip", "T1 at the tip [K]")):
        ax.plot(ref["time"], ref[name], lw=0.8, color="k", label="converged reference")
        ax.plot(run["time"], run[name], lw=0.8, color="tab:red", alpha=0.8, label=args.label)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].legend(loc="lower left", fontsize=8)
    axes[-1].set_xlabel("time [s]")
    m = measures(run, ref)
    axes[0].set_title(f"Fig. 7(b): {args.label} against the reference (amplitude {100 * m['amplitude']:.2g} %, "
                      f"post-deployment mean z {100 * m['mean_z']:.2g} %)", fontsize=9)
    fig.tight_layout()
    Path(args.to).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.to, dpi=110)
    print(f"wrote {args.to}")
    return 0


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = p.add_subparsers(dest="cmd", required=True)
    m = sub.add_parser("make")
    m.add_argument("--elements", type=int, default=40)
    m.add_argument("--tolerance", type=float, default=1e-8)
    m.add_argument("--out", required=True)
    e = sub.add_parser("extract")
    e.add_argument("run")
    e.add_argument("--to", default=str(REFERENCE_CSV))
    c = sub.add_parser("compare")
    c.add_argument("runs", nargs="+")
    c.add_argument("--reference", default=str(REFERENCE_CSV))
    pl = sub.add_parser("plot")
    pl.add_argument("run")
    pl.add_argument("--reference", default=str(REFERENCE_CSV))
    pl.add_argument("--label", default="default run")
    pl.add_argument("--to", default=str(FIGURE))
    args = p.parse_args(argv)
    return {"make": cmd_make, "extract": cmd_extract, "compare": cmd_compare, "plot": cmd_plot}[args.cmd](args)


if __name__ == "__main__":
    sys.exit(main())
