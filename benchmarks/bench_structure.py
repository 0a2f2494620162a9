"""Structural model: wall times and the long verification studies behind the dynamic tests (prints, asserts nothing).

Run from the repository root:
    /tmp/venv/bin/python benchmarks/bench_structure.py timing        # per step / per Newton iteration (~2 min)
    /tmp/venv/bin/python benchmarks/bench_structure.py moving-beam   # section-3 error vs n and dt, both strains (~17 min)
    /tmp/venv/bin/python benchmarks/bench_structure.py root-joint    # fixed-length period vs n, both joints
    /tmp/venv/bin/python benchmarks/bench_structure.py momentum      # free-hub momenta vs dt, perturbed start
    /tmp/venv/bin/python benchmarks/bench_structure.py all

Wall times depend on the machine and its load (the runs are single-threaded numpy/scipy): compare ratios
within one run.  The measured tables are collected in docs/structural_verification.md.
"""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from fmus.structural.assembly import BoomStructure, StructuralConfig, StructuralInputs, StructuralState  # noqa: E402
from tests.reference_models.moving_beam_modes import paper_section3_case, simulate  # noqa: E402
from tests.test_moving_beam import (MOVING_CASES, PERIOD_TIME_STEP, PERIOD_WINDOW,  # noqa: E402
                                    _euler_bernoulli_period, _first_period,
                                    _generalized_alpha_period_elongation, section3_config, tip_history)

SPIN_3RPM = 3.0 * 2.0 * np.pi / 60.0    # [rad/s]


def _inputs(n):
    return StructuralInputs(T0=np.full(n + 1, 290.0), T1=np.zeros(n + 1), T2=np.zeros(n + 1))


def _timed_run(cfg, t_end, output_step):
    """Advance to t_end in output_step chunks.

    Returns (wall [s], cpu [s], steps, Newton iterations, rejected steps, LU factorisations, model, state);
    cpu is this process's CPU time, less sensitive than the wall time to other load on a shared machine.
    """
    model = BoomStructure(cfg)
    state = model.initial_state()
    inputs = _inputs(cfg.elements)
    steps = iterations = rejected = 0
    fac0 = model.integrator._counters["factorizations"]
    start, cpu0 = time.perf_counter(), time.process_time()
    for t in np.arange(output_step, t_end + 1e-9, output_step):
        state = model.advance(state, t, inputs)
        model.outputs(state)
        steps += state.steps
        iterations += state.newton_iterations
        rejected += state.rejected_steps
    wall, cpu = time.perf_counter() - start, time.process_time() - cpu0
    factorizations = model.integrator._counters["factorizations"] - fac0
    return wall, cpu, steps, iterations, rejected, factorizations, model, state


def timing(output_step=0.1):
    """Wall time per step and per Newton iteration: fixed cantilever (n = 5 ... 80) and the section-4 run."""
    print(f"Wall time per step (outputs every {output_step} s included)")
    print(f"{'case':46s} {'steps':>6s} {'iter':>7s} {'rej':>4s} {'LU/step':>8s} {'wall [s]':>9s} {'ms/step':>8s} "
          f"{'ms/iter':>8s} {'cpu ms/step':>12s}")
    cases = []
    for n in (5, 10, 20, 40, 80):
        cfg = StructuralConfig(elements=n, initial_length=7.5, deployment=False, hub="clamped",
                               thermal_loads=False, time_step=0.01, step_tolerance=0.0)
        cases.append((f"fixed 7.5 m tube cantilever, clamped, n={n}, 2 s", cfg, 2.0))
    for n in (5, 20, 40, 80):
        cfg = StructuralConfig(elements=n, hub="free", spin_rate=SPIN_3RPM, thermal_loads=False, time_step=0.01,
                               step_tolerance=0.0)
        cases.append((f"section 4, free hub, 3 rpm, n={n}, 10 s, dt=0.01", cfg, 10.0))
    for dt in (0.01, 0.005):
        cfg = StructuralConfig(hub="free", spin_rate=SPIN_3RPM, thermal_loads=False, time_step=dt,
                               step_tolerance=0.0)
        cases.append((f"section 4, free hub, 3 rpm, n=10, 100 s, dt={dt}", cfg, 100.0))
    # the default: adaptive steps (local error 1e-6 m, h <= 0.01 s), which resolve the 0.1 m stub's ringing
    cfg = StructuralConfig(hub="free", spin_rate=SPIN_3RPM, thermal_loads=False, time_step=0.01)
    cases.append(("section 4, n=10, 100 s, adaptive 1e-6 m", cfg, 100.0))
    for label, cfg, t_end in cases:
        wall, cpu, steps, iters, rej, facs, model, state = _timed_run(cfg, t_end, output_step)
        print(f"{label:46s} {steps:6d} {iters:7d} {rej:4d} {facs / steps:8.3f} {wall:9.2f} {1e3 * wall / steps:8.3f} "
              f"{1e3 * wall / max(iters, 1):8.3f} {1e3 * cpu / steps:12.3f}", flush=True)
        if cfg.deployment:
            out = model.outputs(state)
            print(f"{'':46s} L = {out['boom_length']:.3f} m, tip y = {out['tip_deflection_y']:+.4f} m, "
                  f"tip z = {out['tip_deflection_z']:+.5f} m, residual {out['constraint_residual']:.1e} m")


def moving_beam(elements=(10, 20, 40), steps=(1.25e-3, 6.25e-4),
                centreline=((10, (1.25e-3, 6.25e-4, 3.125e-4)), (20, (6.25e-4,)))):
    """Section-3 tip-history error vs element count and time step; Richardson split at the finest pair.

    Then the same cases with boom.bending_strain = "centreline" at the (elements, steps) of ``centreline``."""
    times = np.arange(0.0, 10.0 + 1e-9, 0.01)
    print("Section-3 moving beam: max |z - z_ref| / max |z_ref| over 10 s (reference: 6 assumed modes)")
    runs = [("continuum", n, steps) for n in elements] + [("centreline", n, st) for n, st in centreline]
    for name, (model_kw, ref_kw) in MOVING_CASES.items():
        ref = simulate(paper_section3_case(**ref_kw), times, n_modes=6, in_plane=False)["tip_z"]
        amp = np.max(np.abs(ref))
        for strain, n, run_steps in runs:
            z = {}
            for dt in run_steps:
                start = time.perf_counter()
                z[dt] = tip_history(section3_config(n, dt, bending_strain=strain, **model_kw), times)
                wall = time.perf_counter() - start
                print(f"  {name:9s} {strain:10s} n={n:3d} dt={dt:.3e}: error {np.max(np.abs(z[dt] - ref)) / amp:7.2%}"
                      f"   ({wall:.0f} s)", flush=True)
            if strain != "continuum":
                continue
            if len(run_steps) >= 2:
                coarse, fine = run_steps[-2], run_steps[-1]
                r = (coarse / fine) ** 2
                z0 = (r * z[fine] - z[coarse]) / (r - 1.0)      # Richardson dt -> 0 (second order)
                print(f"  {name:9s} n={n:3d} spatial (dt -> 0) {np.max(np.abs(z0 - ref)) / amp:7.2%};"
                      f" time error at {coarse:.3e}: {np.max(np.abs(z[coarse] - z0)) / amp:.2%},"
                      f" at {fine:.3e}: {np.max(np.abs(z[fine] - z0)) / amp:.2%}")


def root_joint():
    """First period of the fixed 1.8 m section-3 beam vs n for both root joints (corrected for the
    generalized-alpha elongation), against the Euler-Bernoulli clamp."""
    period_exact = _euler_bernoulli_period(1.8)
    omega = 2.0 * np.pi / period_exact
    elongation = _generalized_alpha_period_elongation(0.8, omega * PERIOD_TIME_STEP)
    times = np.arange(0.0, PERIOD_WINDOW + 1e-9, 2e-3)
    print(f"Fixed 1.8 m beam: exact period {period_exact:.6f} s, generalized-alpha elongation {elongation:.2e}")
    for joint in ("clamped-section", "paper"):
        for n in (10, 20, 40, 80):
            z = tip_history(section3_config(n, PERIOD_TIME_STEP, root_joint=joint), times)
            period = _first_period(times, z, omega * np.array([1.0, 6.2669, 17.5475])) / (1.0 + elongation)
            print(f"  {joint:16s} n={n:3d}: period {period:.6f} s, error {period / period_exact - 1.0:+.3e}",
                  flush=True)


def momentum(t_end=100.0, perturbed_horizon=10.0):
    """Free hub spinning at 3 rpm with the fixed 7.5 m boom: momentum errors vs dt, standard and perturbed start.

    dH(t) = |H(t) - H(0)| / |H(0)|; "drift after 5 s" = max |H(t) - H(5 s)| / |H(0)| for t >= 5 s.  The
    perturbed start (GeneralizedAlpha.initialize(h_start=dt)) is a diagnostic: on the boom its first step is
    rejected and halved several times, which restarts the transient, so its numbers depend on where the
    advance calls split the run (measured: 1.4e-7 with 0.1 s calls, 2.0e-6 with 1 s calls at dt = 0.02).
    """
    print(f"Free hub, 3 rpm, fixed 7.5 m boom: |P - P0|/|P0| and |H - H0|/|H0| (standard start: {t_end:.0f} s)")
    for dt, perturbed in ((0.02, False), (0.01, False), (0.005, False), (0.02, True), (0.01, True)):
        horizon = perturbed_horizon if perturbed else t_end
        cfg = StructuralConfig(initial_length=7.5, deployment=False, hub="free", spin_rate=SPIN_3RPM,
                               thermal_loads=False, time_step=dt, step_tolerance=0.0)
        model = BoomStructure(cfg)
        state = model.initial_state()
        if perturbed:          # Arnold-Bruls perturbed start offered by GeneralizedAlpha.initialize
            state = StructuralState(alpha=model.integrator.initialize(model.problem, 0.0, state.alpha.q,
                                                                      state.alpha.v, h_start=dt))
        P0, H0 = model.momentum(state)
        inputs = _inputs(cfg.elements)
        start = time.perf_counter()
        H, dP, res, rejected = {}, 0.0, 0.0, 0
        for t in np.arange(1.0, horizon + 1e-9, 1.0):
            state = model.advance(state, t, inputs)
            rejected += state.rejected_steps
            p, H[round(t)] = model.momentum(state)
            dP = max(dP, np.linalg.norm(p - P0) / np.linalg.norm(P0))
            res = max(res, model.outputs(state)["constraint_residual"])
        scale = np.linalg.norm(H0)
        dH = {k: np.linalg.norm(v - H0) / scale for k, v in H.items()}
        drift = max(np.linalg.norm(v - H[5]) / scale for k, v in H.items() if k >= 5)
        label = "perturbed start" if perturbed else "standard start "
        print(f"  dt={dt:<6} {label}: dH(1 s) {dH[1]:.2e}, dH(5 s) {dH[5]:.2e}, dH({horizon:.0f} s) "
              f"{dH[round(horizon)]:.2e}, drift after 5 s {drift:.1e}, max dP {dP:.1e}, "
              f"max residual {res:.1e} m, rejected steps {rejected}   ({time.perf_counter() - start:.0f} s)", flush=True)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("study", nargs="?", default="timing",
                        choices=["timing", "moving-beam", "root-joint", "momentum", "all"])
    args = parser.parse_args(argv)
    studies = {"timing": timing, "moving-beam": moving_beam, "root-joint": root_joint, "momentum": momentum}
    for name, study in studies.items():
        if args.study in (name, "all"):
            study()
            print()


if __name__ == "__main__":
    main()
