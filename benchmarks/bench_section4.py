"""The section-4 deployment (0-100 s, no heat, free hub, 3 rpm, 10 elements) at the default adaptive steps and
at fixed 0.01 s steps: wall time, steps, Newton iterations, LU per step (issue target: under 20 s).

    /tmp/venv/bin/python benchmarks/bench_section4.py        # ~25 s; prints, asserts nothing
"""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_structure import SPIN_3RPM, _timed_run                    # noqa: E402
from fmus.structural.assembly import StructuralConfig               # noqa: E402


def main():
    for label, kw in (("adaptive 1e-6 m, h <= 0.01 s", {}), ("fixed 0.01 s", {"step_tolerance": 0.0})):
        cfg = StructuralConfig(hub="free", spin_rate=SPIN_3RPM, thermal_loads=False, time_step=0.01, **kw)
        wall, cpu, steps, iters, rej, facs, _, _ = _timed_run(cfg, 100.0, 0.01)
        print(f"section 4, 100 s, {label}: wall {wall:.1f} s, cpu {cpu:.1f} s, steps {steps}, Newton iterations "
              f"{iters}, rejected {rej}, LU/step {facs / steps:.3f}, ms/step {1e3 * wall / steps:.3f}, "
              f"ms/iteration {1e3 * wall / iters:.3f}", flush=True)


if __name__ == "__main__":
    main()
