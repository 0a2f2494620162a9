"""Modified Newton's refresh rule, old against new in one process: GeneralizedAlpha._refresh_due with the build's
price (``refresh_cost`` = REFRESH_COST = 10 iterations) against ``refresh_cost`` = 0, which is the former rule
(refresh whenever more than REFRESH_ITERATIONS = 3 further iterations are predicted).

    .venv/bin/python benchmarks/bench_refresh_rule.py cantilever                 # dt 1e-3, 0.01, 0.05, 0.1; 10 el.
    .venv/bin/python benchmarks/bench_refresh_rule.py cantilever --elements 20 --dt 0.1 --repeats 15
    .venv/bin/python benchmarks/bench_refresh_rule.py headline                   # the coupled Fig. 7(b) scene

``cantilever``: the Table-1 cantilever of bench_exudyn_peer.py (clamped, 7.5 m, 1.5 kg tip, 1 cm deflection,
no heating) at fixed steps, 30 s of simulated time capped at 3000 steps; the compiled advance's Newton
iterations and matrix builds (exact), the best of ``--repeats`` whole runs per rule, the rules alternated, and
the largest tip-z difference between the two rules relative to the 1 cm amplitude.

``headline``: ``boomsim run scenes/default.toml --set boom.elements=10 --set solver.step_tolerance=1e-6`` in this
process; every ``--every``-th compiled advance call (one per communication step) is captured and replayed from
copies with each rule alternately, ``--repeats`` times; the figure is the sum of the best times per phase of
the run (the machine's noise only ever adds), with the iterations and builds per sub-step of the replays.
The captured calls carry the run's modified-Newton LU and refresh account, so a replay measures the rule's
decisions within each communication step, not the different LU a whole run with the other rule would hold.

Prints figures, asserts nothing.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
import types
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

import numpy as np                                                                  # noqa: E402

from bench_advance_call import _copy                                                 # noqa: E402

RULES = (("old (refresh_cost 0)", 0.0), ("new (refresh_cost 10)", 10.0))


def _kernel_wrapper(stepper, on_call):
    """Replace the stepper's kernel module by a namespace whose advance_outputs calls on_call(kernel, args)."""
    kernel = stepper.k
    ns = types.SimpleNamespace(**{a: getattr(kernel, a) for a in dir(kernel) if not a.startswith("__")})
    ns.advance_outputs = lambda *args: on_call(kernel, args)
    stepper.k = ns
    return kernel


def cantilever_run(n, dt, cost, steps):
    """(wall of the advance calls [s], Newton iterations, builds, tip z per step) with refresh_cost = cost."""
    import bench_exudyn_peer as b
    from fmus.structural.assembly import BoomStructure, StructuralConfig, StructuralInputs
    config = StructuralConfig(elements=n, initial_length=b.LENGTH, deployment=False, hub="clamped",
                              hub_radius=b.BOOMSIM_HUB_RADIUS, tip_mass=b.TIP_MASS,
                              initial_tip_deflection=b.TIP_DEFLECTION, thermal_loads=False, spin_rate=0.0,
                              time_step=dt, step_tolerance=0.0, spectral_radius=0.8, radius=b.RADIUS,
                              thickness=b.THICKNESS, youngs_modulus=b.YOUNGS_MODULUS, poisson_ratio=b.POISSON_RATIO,
                              density=b.DENSITY)
    model = BoomStructure(config)
    if model.stepper is None:
        raise SystemExit(f"the compiled stepper did not load: {model.kernel_status.message}")
    model.integrator.refresh_cost = cost
    model.stepper.fp[model.stepper.k.F_REFRESH_COST] = cost
    counts = np.zeros(2)

    def call(kernel, args):
        r = kernel.advance_outputs(*args)
        st = args[16]
        counts[:] += (st[kernel.ST_ITERATIONS], st[kernel.ST_FACTORIZATIONS])
        return r

    _kernel_wrapper(model.stepper, call)
    state = model.initial_state()
    inputs = StructuralInputs(T0=np.full(n + 1, 290.0), T1=np.zeros(n + 1), T2=np.zeros(n + 1))
    wall, z = 0.0, np.empty(steps)
    for j in range(1, steps + 1):
        t0 = time.perf_counter()
        state = model.advance(state, j * dt, inputs)
        wall += time.perf_counter() - t0
        z[j - 1] = model.outputs(state)["tip_deflection_z"]
    return wall, int(counts[0]), int(counts[1]), z


def cantilever(args):
    for dt in args.dt:
        steps = min(int(round(30.0 / dt)), 3000)
        best = {cost: np.inf for _, cost in RULES}
        for _ in range(args.repeats):
            for _, cost in RULES:
                best[cost] = min(best[cost], cantilever_run(args.elements, dt, cost, steps)[0])
        res = {cost: cantilever_run(args.elements, dt, cost, steps) for _, cost in RULES}
        dz = np.max(np.abs(res[0.0][3] - res[10.0][3])) / 0.01
        print(f"cantilever, {args.elements} elements, dt = {dt:g} s, {steps} steps (tip z old - new: {dz:.1e} of "
              "the amplitude)")
        for name, cost in RULES:
            _, its, builds, _ = res[cost]
            print(f"  {name:22s} {best[cost] / steps * 1e6:7.0f} us/step (best of {args.repeats})  iterations "
                  f"{its:6d}  builds {builds:5d}  its + 10 builds {its + 10 * builds:6d}")


def headline(args):
    from orchestrator import cli, fmi_host
    captured, seen, holder = [], [0], {}
    instantiate = fmi_host.Participant.instantiate

    def patched_instantiate(self, cache):
        instantiate(self, cache)
        mod = sys.modules.get("fmus.structural.assembly")
        if mod is None or "done" in holder:
            return
        real = mod.BoomStructure.advance

        def advance(model, *a, **kw):
            st = model.stepper
            if st is not None and not isinstance(st.k, types.SimpleNamespace):
                def call(kernel, cargs):
                    holder["kernel"] = kernel
                    seen[0] += 1
                    if seen[0] % args.every == 0:
                        captured.append((seen[0], _copy(cargs)))
                    return kernel.advance_outputs(*cargs)
                _kernel_wrapper(st, call)
            return real(model, *a, **kw)
        mod.BoomStructure.advance = advance
        holder["done"] = True

    fmi_host.Participant.instantiate = patched_instantiate
    os.chdir(ROOT)
    out = Path(args.out)
    cli.main(["run", "scenes/default.toml", "--set", f"boom.elements={args.elements}", "--set",
              f"solver.step_tolerance={args.tolerance}", "--quiet", "--out", str(out)])
    kernel = holder["kernel"]
    phases = [(0, 125), (125, 500), (500, 1000), (1000, 10 ** 9)]
    tot = {cost: np.zeros((len(phases), 4)) for _, cost in RULES}        # best time, sub-steps, its, builds
    for k, cargs in captured:
        ph = next(i for i, (a, b) in enumerate(phases) if a < k <= b)
        best, counts = {}, {}
        for _ in range(args.repeats):
            for _, cost in RULES:
                c = _copy(cargs)
                c[1][kernel.F_REFRESH_COST] = cost
                t0 = time.perf_counter()
                kernel.advance_outputs(*c)
                dt = time.perf_counter() - t0
                best[cost] = min(best.get(cost, np.inf), dt)
                st = c[16]
                counts[cost] = (st[kernel.ST_STEPS], st[kernel.ST_ITERATIONS], st[kernel.ST_FACTORIZATIONS])
        for _, cost in RULES:
            tot[cost][ph] += (best[cost], *counts[cost])
    print(f"headline scene ({args.elements} elements, {args.tolerance:g} m): {len(captured)} calls replayed (every "
          f"{args.every}th), best of {args.repeats}; per phase: sum of best times, iterations and builds per "
          "sub-step")
    for i, (a, b) in enumerate(phases):
        line = f"  comm steps {a}-{b if b < 10 ** 9 else 'end'}:"
        for name, cost in RULES:
            T, s, it, bu = tot[cost][i]
            if s:
                line += f"  {name.split()[0]} {T * 1e3:6.1f} ms, {it / s:.2f} its, {bu / s:.3f} builds"
        print(line)
    t_old, t_new = (tot[cost][:, 0].sum() for _, cost in RULES)
    print(f"  total: old {t_old * 1e3:.1f} ms, new {t_new * 1e3:.1f} ms ({(t_new / t_old - 1) * 100:+.1f} %)")


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="case", required=True)
    c = sub.add_parser("cantilever")
    c.add_argument("--elements", type=int, default=10)
    c.add_argument("--dt", type=float, nargs="+", default=[1e-3, 0.01, 0.05, 0.1])
    c.add_argument("--repeats", type=int, default=9)
    h = sub.add_parser("headline")
    h.add_argument("--elements", type=int, default=10)
    h.add_argument("--tolerance", type=float, default=1e-6)
    h.add_argument("--every", type=int, default=10)
    h.add_argument("--repeats", type=int, default=15)
    h.add_argument("--out", default="/tmp/boomsim-bench-refresh-rule")
    args = p.parse_args(argv)
    cantilever(args) if args.case == "cantilever" else headline(args)


if __name__ == "__main__":
    main()
