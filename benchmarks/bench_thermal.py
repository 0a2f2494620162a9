"""Cost of the thermal kernel (fmus/thermal/tube_heat.py): per sub-step and per advance, n = 10..160.

Run:  python benchmarks/bench_thermal.py   (from the repository root)

Prints two tables:
1. the linear solve alone (tridiagonal LAPACK gtsv, scipy solve_banded, dense numpy solve) per node count,
   which is why the kernel uses gtsv;
2. the kernel: mean wall time per accepted Wilson sub-step (fixed steps, no control), per advance of
   0.01 s (a coupled run's communication step: one sub-step plus the call overhead) and per advance of
   1 s with the default step control (tolerance 0.05 K), on a boom deploying at 0.2 m/s under
   beta = 80 deg sunlight, after a 5 s warm-up.  Best of REPEATS runs (shared, noisy machine: compare
   ratios within one run).
"""
from __future__ import annotations

import math
import sys
import time
from pathlib import Path

import numpy as np
import scipy.linalg as sla
from scipy.linalg import lapack

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from fmus.thermal.tube_heat import ThermalConfig, ThermalInputs, TubeHeat  # noqa: E402

REPEATS = 15  # best of: the machine is shared and noisy


def best_of(fn, number):
    """Best mean time per call [s] over REPEATS runs of `number` calls."""
    best = math.inf
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        best = min(best, (time.perf_counter() - t0) / number)
    return best


def solver_table(sizes):
    print("Linear solve of one tridiagonal system, 2 right-hand sides [us]")
    print(f"{'nodes':>6} {'gtsv':>8} {'banded':>8} {'dense':>8}")
    rng = np.random.default_rng(0)
    for N in sizes:
        d = 4.0 + rng.random(N)
        lo, up = rng.random(N - 1), rng.random(N - 1)
        b = rng.random((N, 2))
        ab = np.zeros((3, N))
        ab[0, 1:], ab[1], ab[2, :-1] = up, d, lo
        t_gtsv = best_of(lambda: lapack.dgtsv(lo, d, up, b), 2000)
        t_band = best_of(lambda: sla.solve_banded((1, 1), ab, b, check_finite=False), 2000)
        t_dense = best_of(lambda: np.linalg.solve(np.diag(d) + np.diag(lo, -1) + np.diag(up, 1), b), 500)
        print(f"{N:>6} {t_gtsv * 1e6:8.1f} {t_band * 1e6:8.1f} {t_dense * 1e6:8.1f}")


def kernel_table(elements):
    print("\nThermal kernel [ms]: per sub-step (fixed), per advance of 0.01 s, per advance of 1 s (controlled)")
    print(f"{'n':>4} {'substep':>9} {'adv 0.01s':>10} {'adv 1s':>8} {'substeps/1s':>12}")
    for n in elements:
        rz = np.tile([0.0, 0.0, 1.0], (n + 1, 1))
        rate = 0.2
        # fixed sub-steps of 0.01 s, many per advance: the per-sub-step cost
        fixed = TubeHeat(ThermalConfig(elements=n, incidence=math.radians(80), max_time_step=0.01,
                                       temperature_tolerance=math.inf))
        warm = fixed.advance(fixed.initial_state(), 5.0, ThermalInputs(rz, 0.1, rate))
        L = warm.boom_length
        out = {}

        def many():
            out["s"] = fixed.advance(warm, warm.t + 1.0, ThermalInputs(rz, L, rate))

        t_many = best_of(many, 1)
        per_substep = t_many / out["s"].substeps
        # one communication step of 0.01 s (default config, as the FMU would run it)
        model = TubeHeat(ThermalConfig(elements=n, incidence=math.radians(80)))
        state = model.advance(model.initial_state(), 5.0, ThermalInputs(rz, 0.1, rate))
        L = state.boom_length
        t_comm = best_of(lambda: model.advance(state, state.t + 0.01, ThermalInputs(rz, L, rate)), 200)

        def one_second():
            out["c"] = model.advance(state, state.t + 1.0, ThermalInputs(rz, L, rate))

        t_sec = best_of(one_second, 5)
        print(f"{n:>4} {per_substep * 1e3:9.3f} {t_comm * 1e3:10.3f} {t_sec * 1e3:8.2f} {out['c'].substeps:>12}")


if __name__ == "__main__":
    solver_table([11, 21, 41, 81, 161])
    kernel_table([10, 20, 40, 80, 160])
