"""ANCF beam element: timings and the accuracy studies quoted in the docstrings.

Run from the repository root:

    python benchmarks/bench_element.py            # everything (~1-2 min)
    python benchmarks/bench_element.py timing     # one section: timing | locking | rotation | modes

Sections
--------
timing    elastic force (+ tangent), thermal force and inertia matrices for n = 10, 20, 40 elements,
          median of repeated calls; also the ratio tangent/force (compare ratios: machines are noisy).
locking   small tip load on the clamped Table-1 tube, 10 elements, l/R = 1 ... 100, for the three shear
          rules and the full 3D law; ratio to the Timoshenko reference (see tests/test_beam_statics.py).
rotation  half-circle thermal arc and the P L^2/EI = 10 elastica: tip error / L vs n, per shear rule.
modes     first three x-z bending frequencies vs the exact Euler-Bernoulli values, n = 5 ... 80.
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from fmus.structural.ancf_beam import AncfBeamElements, BeamMaterial  # noqa: E402
from fmus.structural.beam_mesh import BeamMesh, solve_static  # noqa: E402
from fmus.structural.sections import RectangleSection, TubeSection  # noqa: E402

TUBE = TubeSection(9.53e-3, 2.03e-4)
STEEL = BeamMaterial(152.18e9, 0.3, 8026.0, 1.69e-5)
RECT = RectangleSection.from_area_and_inertia(1.4661e-3, 1.1073e-8)
ALU = BeamMaterial(68.335e9, 0.3, 2738.6)


def _median_time(f, repeat=7, number=200):
    """Median over `repeat` runs of the mean time of `number` calls [s]."""
    f()
    runs = []
    for _ in range(repeat):
        t = time.perf_counter()
        for _ in range(number):
            f()
        runs.append((time.perf_counter() - t) / number)
    return float(np.median(runs))


def timing():
    print("== timing (median of 7 x 200 calls) [ms]")
    print(f"{'n':>4} {'Q':>8} {'Q+dQ':>8} {'Q_T+dQ_T':>9} {'M,C,K':>8} {'assemble':>9} {'(Q+dQ)/Q':>9}")
    rng = np.random.default_rng(0)
    for n in (10, 20, 40):
        el = AncfBeamElements(n, TUBE, STEEL)
        mesh = BeamMesh(el)
        L = 7.5
        q = mesh.reference_configuration(L) + 1e-3 * rng.standard_normal(mesh.n_coords)
        qe, l = mesh.gather(q), L / n
        T = (np.full(n + 1, 300.0), np.full(n + 1, 5.0), np.zeros(n + 1))
        t_q = _median_time(lambda: el.elastic_forces(qe, l, jacobian=False))
        t_k = _median_time(lambda: el.elastic_forces(qe, l))
        t_t = _median_time(lambda: el.thermal_forces(qe, l, *T))
        t_m = _median_time(lambda: el.inertia_matrices(l, 0.2 / n, 0.0))
        K = el.elastic_forces(qe, l)[1]
        t_a = _median_time(lambda: mesh.assemble_matrix(K))
        print(f"{n:4d} {1e3 * t_q:8.3f} {1e3 * t_k:8.3f} {1e3 * t_t:9.3f} {1e3 * t_m:8.3f} "
              f"{1e3 * t_a:9.3f} {t_k / t_q:9.2f}")


def _tip_ratio(el, L, P_scale=1e-6):
    """Tip z-deflection under a small tip load / Timoshenko reference P L^3/(3EI) + P L/(k G A)."""
    mesh = BeamMesh(el)
    mat, sec = el.material, el.section
    EI = mat.youngs_modulus * sec.I_yy
    P = P_scale * EI / L**2
    f = np.zeros(mesh.n_coords)
    f[-10] = P
    q = solve_static(mesh, L, mesh.reference_configuration(L), range(12), f)
    delta = q[-10]
    ref = P * L**3 / (3 * EI) + P * L / (mat.shear_correction * mat.shear_modulus * sec.A)
    return delta / ref, delta / (P * L**3 / (3 * EI))


def locking():
    n = 10
    ratios = [1, 2, 5, 10, 20, 40, 80, 100]
    print("== tip load, Table-1 tube, 10 elements: delta / (P L^3/(3EI) + P L/(G A))")
    print("   (constant-curvature elements predict 1 - 1/(4 n^2) = %.4f on the bending part)"
          % (1 - 1 / (4 * n * n)))
    print(f"{'l/R':>16}" + "".join(f"{r:>9}" for r in ratios))
    cases = [("reduced (L3)", dict()), ("full (Gauss)", dict(shear_integration="full")),
             ("gauss2", dict(shear_integration="gauss2")),
             ("full3d law", dict(elasticity="full3d"))]
    for name, kw in cases:
        el = AncfBeamElements(n, TUBE, STEEL, **kw)
        row = [_tip_ratio(el, r * TUBE.radius * n)[0] for r in ratios]
        print(f"{name:>16}" + "".join(f"{v:9.4f}" for v in row))
    el = AncfBeamElements(n, TUBE, STEEL)
    row = [_tip_ratio(el, r * TUBE.radius * n)[1] for r in ratios]
    print(f"{'vs EB (reduced)':>16}" + "".join(f"{v:9.4f}" for v in row))


def rotation():
    from test_beam_statics import arc_tip, elastica_tip, tube_curvature_per_T1  # the references
    L = 7.5
    EI = STEEL.youngs_modulus * TUBE.I_yy
    P = 10.0 * EI / L**2
    ex_e = elastica_tip(10.0) * L
    print("== large rotation, Table-1 tube: |tip - exact| / L   (and solve time)")
    for shear in ("reduced", "full"):
        for n in (10, 20, 40):
            el = AncfBeamElements(n, TUBE, STEEL, shear_integration=shear)
            mesh = BeamMesh(el)
            q0 = mesh.reference_configuration(L)
            out = []
            for kL in (np.pi / 2, np.pi):          # 8 initial load steps, halved on failure
                kappa = kL / L
                T1 = kappa / tube_curvature_per_T1()
                T = (np.full(n + 1, 290.0), np.full(n + 1, T1), np.zeros(n + 1))
                t = time.perf_counter()
                q = solve_static(mesh, L, q0, range(12), T=T, load_steps=8)
                out.append((np.linalg.norm(q[-12:-9] - arc_tip(kappa, L)) / L, time.perf_counter() - t))
            f = np.zeros(mesh.n_coords)
            f[-10] = -P
            t = time.perf_counter()
            q = solve_static(mesh, L, q0, range(12), f, load_steps=2)
            out.append((np.linalg.norm(q[-12:-9] - ex_e) / L, time.perf_counter() - t))
            print(f"{shear:>8} n={n:3d}  arc kL=pi/2 {out[0][0]:.2e} ({out[0][1]:.2f}s)  "
                  f"arc kL=pi {out[1][0]:.2e} ({out[1][1]:.2f}s)  elastica {out[2][0]:.2e} ({out[2][1]:.2f}s)")


def modes():
    from test_beam_frequencies import bending_frequencies, exact_frequencies, rotary_inertia_correction
    cases = [("Table-1 tube, 7.5 m, 1.5 kg tip", TUBE, STEEL, 7.5, 1.5),
             ("section-3 rectangle, 1.8 m", RECT, ALU, 1.8, 0.0)]
    for name, sec, mat, L, m_tip in cases:
        EI, rhoA = mat.youngs_modulus * sec.I_yy, mat.density * sec.A
        ex = exact_frequencies(EI, rhoA, L, m_tip, 3)
        rayleigh = ex * (1.0 + rotary_inertia_correction(EI, rhoA, mat.density * sec.I_yy, L, m_tip, ex))
        print(f"== {name}: exact omega = {np.array2string(ex, precision=5)} rad/s; relative error")
        for strain in ("continuum", "centreline"):
            print(f"   bending_strain = {strain!r}" + ("  (and against the Rayleigh beam, EB + rotary inertia)"
                                                      if strain == "centreline" else ""))
            for n in (5, 10, 20, 40, 80):
                el = AncfBeamElements(n, sec, mat, bending_strain=strain)
                w = bending_frequencies(el, L, m_tip, 3)
                extra = "   |" + "  ".join(f"{e:+.2e}" for e in w / rayleigh - 1) if strain == "centreline" else ""
                print(f"   n={n:3d}  " + "  ".join(f"{e:+.2e}" for e in w / ex - 1) + extra)


if __name__ == "__main__":
    sections = {"timing": timing, "locking": locking, "rotation": rotation, "modes": modes}
    chosen = sys.argv[1:] or list(sections)
    for name in chosen:
        sections[name]()
