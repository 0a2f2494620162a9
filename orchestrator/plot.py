"""PNG figures of one or more runs, in the style of the paper's Figs. 5 and 7-10.

matplotlib (Agg backend) is imported here only, so running scenes does not need it.
A figure is drawn when at least one run has its columns; several runs are overlaid (e.g. Fig. 7:
no heating, beta = 0 and beta = 80 deg).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .errors import InputError
from .results import Results

DPI = 120
FIGSIZE = (7.0, 3.6)    # inches, one panel
# (file stem, column, y label, paper figure) of the single-panel figures
PANELS = [
    ("tip_deflection_z", "tip_deflection_z", "tip z-deflection [m]", "Fig. 7"),
    ("tip_deflection_y", "tip_deflection_y", "tip y-deflection [m]", "Fig. 8"),
    ("hub_attitude_angle", "hub_attitude_angle", "hub attitude angle [deg]", "Fig. 9"),
    ("boom_length", "boom_length", "boom length L [m]", "Fig. 5"),
]


def _label(res: Results, d: Path) -> str:
    return res.info.get("scene", {}).get("name") or d.name


def default_nodes(res: Results) -> list[int]:
    """Nodes shown in the temperature figure: 3 (the paper's inflection example), the middle, the tip."""
    n = sum(1 for c in res.columns if c.startswith("T0["))
    return sorted({k for k in (3, (n + 1) // 2 + 1, n) if 1 <= k <= n})


def plot_runs(dirs, out_dir=None, nodes=None) -> list[Path]:
    """Write the PNGs for the run folders ``dirs`` into ``out_dir`` (default: the first folder).

    Returns
    -------
    list of Path
        The files written.
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    dirs = [Path(d) for d in dirs]
    runs = [(Results.load(d), d) for d in dirs]
    for r, d in runs:
        if len(r.time) == 0:
            raise InputError(f"{d / 'results.csv'}: no complete row to plot (only the header"
                             f"{': the run was ' + r.status if r.status not in ('unknown', 'completed') else ''})")
    out = Path(out_dir) if out_dir is not None else dirs[0]
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for stem, column, ylabel, fig_ref in PANELS:
        have = [(r, d) for r, d in runs if column in r]
        if not have:
            continue
        fig, ax = plt.subplots(figsize=FIGSIZE)
        for r, d in have:
            ax.plot(r.time, r[column], lw=1.0, label=_label(r, d))
        ax.set_xlabel("time [s]")
        ax.set_ylabel(ylabel)
        ax.ticklabel_format(axis="y", useOffset=False)
        ax.set_title(f"{ylabel.split(' [')[0]} (cf. paper {fig_ref})", fontsize=10)
        ax.grid(True, lw=0.3)
        if len(have) > 1:
            ax.legend(fontsize=8)
        fig.tight_layout()
        path = out / f"{stem}.png"
        fig.savefig(path, dpi=DPI)
        plt.close(fig)
        written.append(path)
    have = [(r, d) for r, d in runs if "T0[1]" in r]
    if have:
        fig, axes = plt.subplots(2, 1, figsize=(FIGSIZE[0], 2 * FIGSIZE[1]), sharex=True)
        for r, d in have:
            ks = nodes or default_nodes(r)
            for k in ks:
                lab = f"{_label(r, d)} node {k}" if len(have) > 1 else f"node {k}"
                for ax, name in zip(axes, ("T0", "T1")):
                    col = f"{name}[{k}]"
                    if col in r:
                        ax.plot(r.time, r[col], lw=1.0, label=lab)
        axes[0].set_ylabel("average temperature T0 [K]")
        axes[1].set_ylabel("perturbation temperature T1 [K]")
        axes[1].set_xlabel("time [s]")
        axes[0].set_title("temperatures (cf. paper Fig. 10)", fontsize=10)
        for ax in axes:
            ax.ticklabel_format(axis="y", useOffset=False)
            ax.grid(True, lw=0.3)
            ax.legend(fontsize=8)
        fig.tight_layout()
        path = out / "temperatures.png"
        fig.savefig(path, dpi=DPI)
        plt.close(fig)
        written.append(path)
    if not written:
        cols = ", ".join(np.unique([c for r, _ in runs for c in r.columns])[:8])
        raise InputError(f"nothing to plot: no tip_deflection_z, hub_attitude_angle or T0[k] column "
                         f"(have {cols} ...)")
    return written
