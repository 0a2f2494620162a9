"""The compiled structural kernel (fmus/structural/beam_kernels_nb.py) against the numpy reference it replaces.

Reference throughout: the numpy implementation in ancf_beam.py (AncfBeamElements.elastic_forces, thermal_matrix,
inertia_matrices) and assembly.py (_BoomProblem with kernels=None, i.e. BoomStructure(compiled=False), the path
BOOMSIM_NUMBA=0 selects).  The two evaluate the same sums in a different order (BLAS products, the reduced
28 x 36 elastic map), so they agree to round-off, not bit for bit: the tolerance 1e-12 relative (to the largest
entry of the reference quantity) leaves ~1e3-1e4 ulps for the summation order and is far below anything a
Newton iteration or a trajectory can see (the integrator's residual test is 1e-6 of the force level).
"""
from __future__ import annotations

import dataclasses
import os
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from fmus.structural import assembly, jit_cache                                   # noqa: E402
from fmus.structural.assembly import BoomStructure, StructuralConfig, StructuralInputs   # noqa: E402

REL_TOL = 1e-12                 # compiled vs numpy, relative to the largest entry of the numpy value
TRAJECTORY_TOL = 1e-9           # 10 s trajectory, relative to the peak tip deflection (issue 13)
SPIN_3RPM = 3.0 * 2.0 * np.pi / 60.0
CASES = [(section, strain) for section in ("tube", "rectangle") for strain in ("continuum", "centreline")]


@pytest.fixture(scope="module")
def kernels():
    if os.environ.get(jit_cache.DISABLE_VARIABLE, "1").strip() == "0":
        pytest.skip(f"{jit_cache.DISABLE_VARIABLE}=0: the suite runs on the numpy kernels")
    loaded = assembly.load_kernels()
    if loaded.module is None:       # numba is a dependency: not having it here is a broken environment
        pytest.fail(f"the compiled kernel did not load: {loaded.message}")
    return loaded.module


def _rel(a, b):
    return float(np.max(np.abs(np.asarray(a) - np.asarray(b))) / np.max(np.abs(b)))


def _random_state(model, rng, amplitude):
    """The reference straight boom at the model's start length, every coordinate perturbed by ``amplitude``
    times a standard normal (positions scaled by the element length): strains of order amplitude."""
    L = model.length(0.0)[0]
    n = model.config.elements
    qb = model.mesh.reference_configuration(L)
    scale = np.tile(np.repeat([L / n, 1.0, 1.0, 1.0], 3), n + 1)
    qb = qb + amplitude * scale * rng.standard_normal(qb.size)
    q = np.zeros(model.n_coords)
    q[model.beam_slice] = qb
    if model.hub_free:
        q[:12] = model.qh0 + amplitude * rng.standard_normal(12)
    return q


@pytest.mark.parametrize("section, strain", CASES)
@pytest.mark.parametrize("l", [0.01, 0.75])
def test_element_forces_and_tangent_match_numpy(kernels, section, strain, l):
    """Q and dQ/dq of every element (Eqs. 26-27) at random states, both sections, both bending strains, at the
    section-4 start length (l = 0.01 m) and a deployed one; reference AncfBeamElements.elastic_forces."""
    cfg = StructuralConfig(elements=6, section=section, bending_strain=strain, initial_length=6 * l,
                           deployment=False, hub="clamped")
    model = BoomStructure(cfg, compiled=False)
    el = model.elements
    d = el.compiled_data()
    n = cfg.elements
    rng = np.random.default_rng(11)
    Kg, K0, M8, T8 = np.zeros((28, 36)), np.zeros(36), np.zeros((8, 8)), np.zeros((3, n, 8, 8))
    kernels.update_time(d["Kg"], d["K0"], l, 0.0, 0.0, False, d["S_sec"], d["l_power"], d["Mxi"], d["phipsi"],
                        d["phiddot"], False, np.zeros((1, n, 8, 8)), Kg, K0, M8, T8, np.zeros((8, 8)))
    A = np.zeros(d["Ak"].shape[1:])
    kernels.update_rows(d["Ak"], l, A)
    for amplitude in (1e-3, 3e-2):
        qb = _random_state(model, rng, amplitude)[model.beam_slice]
        Q_ref, K_ref = el.elastic_forces(model.mesh.gather(qb), l, jacobian=True)
        Q, K = kernels.element_forces(qb, 0, n, l, Kg, K0, A, d["sgn"], True)
        assert _rel(Q, Q_ref) < REL_TOL, (amplitude, _rel(Q, Q_ref))
        assert _rel(K, K_ref) < REL_TOL, (amplitude, _rel(K, K_ref))


@pytest.mark.parametrize("signs", ["positive", "mixed"])
def test_tangent_sum_matches_numpy_for_either_sign_pattern(kernels, signs):
    """The tangent sum l sum_r sgn_r Z_r Z_r^T + K8 (x) I3 (Eq. 27's dQ/dq) of beam_kernels_nb._tangents, which
    takes the product Z^T Z when every sgn_r = +1 (all shipped sections) and the signed product otherwise; the
    "mixed" signs (an indefinite section stiffness, which no shipped material gives) exercise the second branch.
    Reference: the numpy expression of AncfBeamElements.elastic_forces' tangent on the same random A_r, E, K8."""
    rng = np.random.default_rng(3)
    n, rows, l = 4, 42, 0.3
    A = rng.standard_normal((rows, 8, 8))
    A = (A + A.transpose(0, 2, 1)).reshape(rows, 64)
    E = rng.standard_normal((n, 8, 3))
    E[:, 0] = 0.0                                   # positions from the left node, as _local_nodes gives
    sgn = np.ones(rows) if signs == "positive" else np.where(rng.random(rows) < 0.3, -1.0, 1.0)
    K8 = rng.standard_normal((n, 8, 8))
    K8 = K8 + K8.transpose(0, 2, 1)
    Z = (A.reshape(-1, 8) @ E).reshape(n, rows, 24)
    K_ref = (l * Z.transpose(0, 2, 1)) @ (Z * sgn[:, None])
    K_ref.reshape(n, 8, 3, 8, 3)[:, :, range(3), :, range(3)] += K8
    K = kernels._tangents(E, A, sgn, l, K8)
    assert _rel(K, K_ref) < REL_TOL


def _problem_pair(cfg):
    """(compiled problem, numpy problem) of one configuration, with the same random inputs held."""
    compiled, reference = BoomStructure(cfg, compiled=True), BoomStructure(cfg, compiled=False)
    assert compiled.problem.compiled and not reference.problem.compiled
    n = cfg.elements
    rng = np.random.default_rng(5)
    inputs = StructuralInputs(T0=295.0 + 20.0 * rng.random(n + 1), T1=10.0 * rng.standard_normal(n + 1),
                              T2=5.0 * rng.standard_normal(n + 1), tip_force=rng.standard_normal(3),
                              hub_torque=rng.standard_normal(3) if cfg.hub == "free" else np.zeros(3))
    compiled.problem.inputs = inputs
    reference.problem.inputs = inputs
    return compiled, reference, rng


PROBLEM_CASES = [
    # (section, strain, hub, deployment, t): moving length while accelerating (t = 1 s) and at constant speed
    # (t = 5 s), a fixed length, and the three hub modes
    ("tube", "continuum", "free", True, 1.0),
    ("tube", "centreline", "free", True, 5.0),
    ("rectangle", "continuum", "clamped", True, 1.0),
    ("rectangle", "centreline", "spin-driven", False, 2.0),
    ("tube", "continuum", "clamped", False, 0.5),
]


@pytest.mark.parametrize("section, strain, hub, deployment, t", PROBLEM_CASES)
def test_problem_side_matches_numpy(kernels, section, strain, hub, deployment, t):
    """forces, mass_product, constraint_residual and saddle_values of _BoomProblem (the calls the Newton iteration
    makes) with thermal loads Q_T (Eq. 28), tip force and hub torque, at random states and multipliers;
    reference: the same problem on the numpy path (compiled=False)."""
    cfg = StructuralConfig(elements=7, section=section, bending_strain=strain, hub=hub, deployment=deployment,
                           spin_rate=SPIN_3RPM, thermal_loads=True)
    compiled, reference, rng = _problem_pair(cfg)
    pc, pn = compiled.problem, reference.problem
    if deployment:
        assert pc._nb.at(t, pc)[1], "the moving-mesh inertia terms must be on at this time"
    for amplitude in (1e-3, 2e-2):
        q = _random_state(reference, rng, amplitude)
        v = rng.standard_normal(q.size)
        a = 100.0 * rng.standard_normal(q.size)
        lam = 1e3 * rng.standard_normal(reference.n_constraints)
        f, _, _ = pc.forces(q, v, t, False)
        f_ref, _, _ = pn.forces(q, v, t, False)
        assert _rel(f, f_ref) < REL_TOL
        assert _rel(pc.mass_product(a, t), pn.mass_product(a, t)) < REL_TOL
        Phi, cf = pc.constraint_residual(q, t, lam)
        Phi_ref, cf_ref = pn.constraint_residual(q, t, lam)
        assert _rel(cf, cf_ref) < REL_TOL
        # Phi = 1/2 x.H x + b.x + c is small against its terms (|c| ~ hub size): measured against those terms
        terms = np.max(np.abs(reference.constraint_form_c)) + np.max(np.abs(q[:24]))
        assert np.max(np.abs(Phi - Phi_ref)) < REL_TOL * terms
        # the fused call of the three (an optional fast path) returns the same arrays, on both paths
        for p, ref in ((pc, (f, Phi, cf, pc.mass_product(a, t))), (pn, (f_ref, Phi_ref, cf_ref, pn.mass_product(a, t)))):
            for x, y in zip(p.newton_residual(q, v, a, lam, t), ref):
                np.testing.assert_array_equal(x, y)
        cM, cC, cK = 1.3e3, 0.7, 0.9
        S, diag = pc.saddle_values(q, v, lam, t, cM, cC, cK)
        S_ref, diag_ref = pn.saddle_values(q, v, lam, t, cM, cC, cK)
        assert _rel(S, S_ref) < REL_TOL
        assert _rel(diag, diag_ref) < REL_TOL
        # the compiled step's route to the same values: the Gauss-Newton blocks from the pair matrices at l
        S_pairs, diag_pairs = _saddle_values_pairs(pc, q, lam, t, cM, cC, cK)
        assert _rel(S_pairs, S_ref) < REL_TOL
        assert _rel(diag_pairs, diag_ref) < REL_TOL


def _saddle_values_pairs(problem, q, lam, t, cM, cC, cK):
    """beam_kernels_nb.saddle_values with the pair matrices (step_nb._build's call) on a compiled _BoomProblem."""
    nb = problem._nb
    k = nb.k
    l, inertia = nb.at(t, problem)
    qh = q if nb.hub_free else problem._hub(q, t)[0]
    parts = k.pair_parts(nb.Ak, nb.sgn)
    Pt = np.empty(parts.shape[1:])
    k.pair_matrices(parts, l, Pt)
    return k.saddle_values(q, nb.off, l, nb.Kg, nb.K0, nb.rows(l), nb.sgn, nb.thermal, inertia, nb.M8, nb.T8,
                           float(cM), float(cC), float(cK), qh, nb.off, lam, nb.H_rows, nb.H_cols, nb.H_vals,
                           nb.form_b, nb.hessian_nonzero, nb.width, nb.G_nonzero, nb.fixed_mass_values, nb.slot,
                           nb.nnz, nb.diag_slots, Pt)


@pytest.mark.parametrize("signs", ["positive", "mixed"])
def test_pair_matrices_match_the_row_matrices(kernels, signs):
    """pair_parts / pair_matrices: Pt[d - 1, 7 p + c - 1] = sum_r sgn_r A_r[a, c] A_r[b, d] for the blocks p = (a <= b)
    at a length l, with A_r = A_0 + A_1 / l + A_2 / l^2 from random parts and either sign pattern; reference: the
    sum written out with numpy on the row matrices at l."""
    rng = np.random.default_rng(11)
    rows, l = 42, 0.37
    Ak = rng.standard_normal((3, rows, 64))
    sgn = np.ones(rows) if signs == "positive" else np.where(rng.random(rows) < 0.3, -1.0, 1.0)
    A = (Ak[0] + Ak[1] / l + Ak[2] / l ** 2).reshape(rows, 8, 8)
    Pt = np.empty((7, 252))
    kernels.pair_matrices(kernels.pair_parts(Ak, sgn), l, Pt)
    pairs = [(a, b) for a in range(8) for b in range(a, 8)]
    assert kernels.PAIRS.tolist() == [list(p) for p in pairs]
    ref = np.empty((7, 252))
    for p, (a, b) in enumerate(pairs):
        ref[:, 7 * p:7 * p + 7] = np.einsum("r,rc,rd->dc", sgn, A[:, a, 1:], A[:, b, 1:])
    assert _rel(Pt, ref) < REL_TOL


@pytest.mark.parametrize("section, strain, hub, deployment, t", PROBLEM_CASES)
def test_compiled_step_residual_is_the_per_call_kernels(kernels, section, strain, hub, deployment, t):
    """step_nb._residual_parts (the compiled advance's residual: forces, hub torque, constraints on the gradient's
    nonzeros only, M a) at random states, multipliers and inputs (tip force, hub torque): bit for bit the per-call
    kernels beam_forces_into, constraint_residual_into (dense) and mass_product_into, which the integrator's Python
    loop calls and test_problem_side_matches_numpy compares with numpy; on a free hub the hub rows (the torque:
    step_nb._hub_torque against rigid_hub's numpy torque_generalized_force) to REL_TOL of the forces."""
    cfg = StructuralConfig(elements=7, section=section, bending_strain=strain, hub=hub, deployment=deployment,
                           spin_rate=SPIN_3RPM, thermal_loads=True)
    compiled, reference, rng = _problem_pair(cfg)
    sa = compiled.stepper
    assert sa is not None
    k = sa.k
    pc = compiled.problem
    held = sa._inputs()
    ip, fp, arrays, tb = sa.ip, sa.fp, sa.model_arrays, sa.time_buffers
    torque_on = bool(held[3][0] != 0.0)
    assert torque_on == (hub == "free")         # _problem_pair holds a random hub torque on a free hub
    for amplitude in (1e-3, 2e-2):
        q = _random_state(reference, rng, amplitude)
        v = rng.standard_normal(q.size)
        a = 100.0 * rng.standard_normal(q.size)
        lam = 1e3 * rng.standard_normal(reference.n_constraints)
        l, inertia = k._at(ip, fp, arrays, held, tb, t)
        nc, m = q.size, lam.size
        f, cf, Ma, Phi = np.empty(nc), np.empty(nc), np.empty(nc), np.empty(m)
        k._residual_parts(ip, fp, arrays, held, tb, q, v, a, lam, t, l, inertia, f, Phi, cf, Ma,
                          k._residual_work(ip, m))
        f_ref = pc.forces(q, v, t, False)[0]        # beam_forces, then rigid_hub's numpy torque on a free hub
        if torque_on:
            assert np.any(f_ref[:12] != 0.0)
            assert _rel(f, f_ref) < REL_TOL
            np.testing.assert_array_equal(f[12:], f_ref[12:])
        else:
            np.testing.assert_array_equal(f, f_ref)
        Phi_ref, cf_ref = pc.constraint_residual(q, t, lam)
        np.testing.assert_array_equal(Phi, Phi_ref)
        np.testing.assert_array_equal(cf, cf_ref)
        np.testing.assert_array_equal(Ma, pc.mass_product(a, t))


def test_newton_residual_test_is_the_formula(kernels):
    """saddle_lu_nb.residual (R = [s r, Phi], ||Phi||, F, res, ||r||) against its docstring's formula written in
    numpy on random vectors (the same operations: equal bit for bit), with and without the floor (res = 0), and a
    nan in any of the three force vectors reaching F and the test as numpy's max gives it."""
    from fmus.structural import saddle_lu_nb as lu
    rng = np.random.default_rng(3)
    n, m = 40, 7
    Ma, f, cf = (rng.standard_normal(n) * 10.0 ** rng.integers(-3, 3, n) for _ in range(3))
    Phi = rng.standard_normal(m)
    floor = rng.random(n)
    s, force_tol, qscale = 3e-7, 1e-6, 1.7
    for floor_unit in (floor, np.zeros(0)):
        R = np.empty(n + m)
        phi, F, res, rmax = lu.residual(Ma, f, cf, Phi, floor_unit, R, s, force_tol, qscale)
        r = Ma + f + cf
        F_ref = np.max(np.abs(Ma)) + np.max(np.abs(f)) + np.max(np.abs(cf))
        np.testing.assert_array_equal(R, np.concatenate([s * r, Phi]))
        assert (phi, F, rmax) == (np.max(np.abs(Phi)), F_ref, np.max(np.abs(r)))
        res_ref = np.max(np.abs(r / (force_tol * F_ref + qscale * floor_unit))) if floor_unit.size else 0.0
        assert res == res_ref
    for x in (Ma, f, cf):
        y = x.copy()
        x[5] = np.nan
        phi, F, res, rmax = lu.residual(Ma, f, cf, Phi, floor, np.empty(n + m), s, force_tol, qscale)
        assert np.isnan(F) and np.isnan(res) and np.isnan(rmax) and not np.isnan(phi)
        x[:] = y


@pytest.mark.parametrize("section, strain, hub, deployment, t", PROBLEM_CASES[:3])
def test_outputs_match_numpy(kernels, section, strain, hub, deployment, t):
    """BoomStructure.outputs on the compiled path (kinetic energy with the moving-mesh terms, strain energy) against
    the numpy path (kinetic_energy, AncfBeamElements.strain_energy) at a random state; every other output equal."""
    cfg = StructuralConfig(elements=7, section=section, bending_strain=strain, hub=hub, deployment=deployment,
                           spin_rate=SPIN_3RPM, thermal_loads=True)
    compiled, reference, rng = _problem_pair(cfg)
    inputs = reference.problem.inputs
    start = reference.initial_state()
    reference.problem.inputs = inputs
    q = _random_state(reference, rng, 1e-2)
    state = dataclasses.replace(start, alpha=dataclasses.replace(start.alpha, t=t, q=q, v=rng.standard_normal(q.size)))
    out, out_ref = compiled.outputs(state), reference.outputs(state)
    assert out.keys() == out_ref.keys()
    for key in out:
        if key in ("kinetic_energy", "strain_energy"):
            assert abs(out[key] - out_ref[key]) <= REL_TOL * abs(out_ref[key]), key
        else:
            np.testing.assert_array_equal(out[key], out_ref[key], err_msg=key)


def test_thermal_matrix_follows_the_inputs_and_the_length(kernels):
    """The compiled path's buffers are refreshed when the temperatures change (new inputs) and at every new
    length: forces at a second set of temperatures and a later time match the numpy reference."""
    cfg = StructuralConfig(elements=5, hub="clamped", thermal_loads=True)
    compiled, reference, rng = _problem_pair(cfg)
    q = _random_state(reference, rng, 1e-3)
    v = np.zeros_like(q)
    for t in (0.5, 0.5, 3.0):
        new = StructuralInputs(T0=300.0 + 30.0 * rng.random(6), T1=20.0 * rng.random(6), T2=np.zeros(6))
        compiled.problem.inputs = new
        reference.problem.inputs = new
        f = compiled.problem.forces(q, v, t, False)[0]
        f_ref = reference.problem.forces(q, v, t, False)[0]
        assert _rel(f, f_ref) < REL_TOL


def _section4_history(model, t_end=10.0, output_step=0.04):
    """Tip deflections (hub frame, Eq. 44) every output_step of the heated section-4 deployment (free hub, 3 rpm):
    the temperatures ramp up over the first second, as a thermal FMU's would."""
    n = model.config.elements
    state = model.initial_state()
    tips, t = [], 0.0
    for k in range(1, int(round(t_end / output_step)) + 1):
        t = k * output_step
        ramp = min(t, 1.0)
        inputs = StructuralInputs(T0=np.full(n + 1, 290.0 + 10.0 * ramp), T1=np.linspace(0.0, 5.0, n + 1) * ramp,
                                  T2=np.zeros(n + 1))
        state = model.advance(state, t, inputs)
        out = model.outputs(state)
        tips.append((out["tip_deflection_y"], out["tip_deflection_z"]))
    return np.array(tips)


def test_section4_trajectory_matches_the_numpy_path(kernels, monkeypatch):
    """10 s of the section-4 deployment (10 elements, free hub at 3 rpm, adaptive steps) with thermal loads: the
    tip deflection history on the compiled path within 1e-9 of its peak of the BOOMSIM_NUMBA=0 path's
    (reference: that numpy run; measured difference 2.7e-11 of the peak)."""
    cfg = StructuralConfig(hub="free", spin_rate=SPIN_3RPM, thermal_loads=True)
    compiled = BoomStructure(cfg)
    assert compiled.problem.compiled, compiled.kernel_status.message
    tips = _section4_history(compiled)
    monkeypatch.setenv(jit_cache.DISABLE_VARIABLE, "0")
    monkeypatch.setattr(jit_cache, "_LOADED", {})
    reference = BoomStructure(cfg)
    assert not reference.problem.compiled
    assert "BOOMSIM_NUMBA=0" in reference.kernel_status.message
    tips_ref = _section4_history(reference)
    peak = np.max(np.abs(tips_ref))
    assert peak > 1e-3          # the history is not trivially zero (1 mm start deflection, then vibration)
    assert np.max(np.abs(tips - tips_ref)) <= TRAJECTORY_TOL * peak


FALLBACK_SCRIPT = r'''
import json, sys
sys.modules["numba"] = None          # import numba now raises ImportError, as on a machine without it
sys.path.insert(0, REPO)
import numpy as np
from fmus.structural.assembly import BoomStructure, StructuralConfig, StructuralInputs
from fmus.structural.boom_structure_fmu import BoomStructureFmu
model = BoomStructure(StructuralConfig(elements=3))
state = model.advance(model.initial_state(), 0.05, model._neutral_inputs())
fmu = BoomStructureFmu(instance_name="fallback", elements=3)
fmu.setup_experiment(0.0)                # the FMI 2.0 life cycle the FMU base class enforces
fmu.enter_initialization_mode()
fmu.exit_initialization_mode()
fmu.do_step(0.0, 0.02)
print(json.dumps({"compiled": model.problem.compiled, "message": model.kernel_status.message,
                  "t": state.alpha.t, "steps": state.steps,
                  "log": [[int(m.status), m.msg] for m in fmu.log_queue]}))
'''


def test_fallback_without_numba_runs_numpy_and_says_why(tmp_path, run_python):
    """With numba unimportable (sys.modules["numba"] = None in a fresh interpreter) the structure runs on the numpy
    kernels, its kernel_status says why, and the FMU logs exactly one warning saying so."""
    script = FALLBACK_SCRIPT.replace("REPO)", repr(str(REPO)) + ")")
    env = dict(os.environ, BOOMSIM_CACHE=str(tmp_path / "cache"))
    env.pop(jit_cache.DISABLE_VARIABLE, None)
    report = run_python(script, env, timeout=600)
    assert report["compiled"] is False
    assert "numba is not importable" in report["message"] and "numpy kernels are used" in report["message"]
    assert report["t"] == pytest.approx(0.05) and report["steps"] >= 1
    warnings = [msg for status, msg in report["log"] if status == 1]      # fmi2Warning
    assert len(warnings) == 1 and "numba is not importable" in warnings[0], report["log"]
    assert not (tmp_path / "cache" / "jit").exists()      # nothing was copied or compiled


def test_first_load_announces_the_compile_once(tmp_path, run_python):
    """An empty cache compiles, and says so first in one line naming the structural kernel and the expected
    time; the next process finds the cached copy and announces nothing (jit_cache's content-hashed copy)."""
    script = textwrap.dedent(f'''
        import json, sys
        sys.path.insert(0, {str(REPO)!r})
        from fmus.structural import assembly
        lines = []
        loaded = assembly.load_kernels(announce=lines.append)
        assembly.load_kernels(announce=lines.append)        # the same process: kept, not announced again
        print(json.dumps({{"lines": lines, "module": loaded.module is not None, "compiled": loaded.compiled_now,
                          "message": loaded.message}}))
    ''')
    env = dict(os.environ, BOOMSIM_CACHE=str(tmp_path / "cache"))
    env.pop(jit_cache.DISABLE_VARIABLE, None)
    env.pop("BOOMSIM_JIT_CACHE", None)       # the session's shared compiled cache (conftest) would be warm
    first, second = (run_python(script, env) for _ in range(2))
    assert first["module"] and first["compiled"]
    assert len(first["lines"]) == 1
    assert first["lines"][0].startswith("compiling the structural kernel, once per machine: ~")
    assert second["module"] and not second["compiled"] and second["lines"] == []
    assert "loaded the compiled structural kernel" in second["message"]


def test_cli_says_it_compiles_while_it_compiles(tmp_path, kernels, shared_cache, monkeypatch):
    """`boomsim run` with a kernel not yet compiled on this machine prints one stderr line saying so,
    "boomsim: compiling the thermal kernel, once per machine: ~N s", while the compile runs (read from the pipe
    before numba has cached the kernel's entry point), and nothing else; the next run compiles nothing and prints
    nothing.  To keep the test cheap only the thermal kernel (~10 s) is compiled: the fresh BOOMSIM_JIT_CACHE gets
    a copy of the structural kernels the session has compiled already (numba's cache index holds the source's time
    stamp and size, which the copy keeps, so the copy loads warm; asserted below by the absence of its line)."""
    import shutil
    import subprocess
    fresh = tmp_path / "jit"
    structural = jit_cache._package_path(*jit_cache._sources(jit_cache.STRUCTURAL_GROUP, jit_cache.HERE))
    assert jit_cache._has_index(structural, jit_cache.STRUCTURAL_GROUP)      # the `kernels` fixture compiled it
    shutil.copytree(structural.parent, fresh / "jit" / structural.parent.name)
    monkeypatch.setenv("BOOMSIM_JIT_CACHE", str(fresh))
    thermal = jit_cache._package_path(*jit_cache._sources(("tube_heat_nb",), REPO / "fmus" / "thermal"))
    assert not thermal.exists()
    env = dict(os.environ, PYTHONPATH=str(REPO), BOOMSIM_CACHE=str(shared_cache), BOOMSIM_JIT_CACHE=str(fresh))
    env.pop(jit_cache.DISABLE_VARIABLE, None)
    cmd = [sys.executable, "-m", "orchestrator", "run", "default", "--set", "boom.elements=2", "--set",
           "run.end_time=0.08", "--quiet"]
    proc = subprocess.Popen([*cmd, "--out", str(tmp_path / "first")], env=env, stderr=subprocess.PIPE, text=True)
    try:
        first = proc.stderr.readline()
        entry_cached = list((thermal / "__pycache__").glob("tube_heat_nb.advance-*.nbi"))
        running = proc.poll() is None
        rest = proc.stderr.read()
        assert proc.wait(timeout=900) == 0, first + rest
    finally:
        if proc.poll() is None:
            proc.kill()
    assert first.rstrip("\n").startswith("boomsim: compiling the thermal kernel, once per machine: ~"), first + rest
    assert first.rstrip("\n").endswith(" s")
    assert running and not entry_cached         # said while compiling, not after
    assert rest == ""                           # one line, and no structural line: its copied cache loaded warm
    assert list((thermal / "__pycache__").glob("tube_heat_nb.advance-*.nbi"))
    again = subprocess.run([*cmd, "--out", str(tmp_path / "second")], env=env, capture_output=True, text=True,
                           timeout=600)
    assert again.returncode == 0 and again.stderr == "", again.stderr


def test_pending_says_what_load_would_announce(tmp_path, kernels, monkeypatch):
    """jit_cache.pending (what the FMUs log in fmi2EnterInitializationMode): the line load() would announce for a
    cold cache, nothing for a warm one, for a group loaded in this process, or with BOOMSIM_NUMBA=0; it imports
    nothing and writes nothing."""
    args = dict(expected_seconds=jit_cache.STRUCTURAL_COMPILE_SECONDS, label=jit_cache.STRUCTURAL_LABEL,
                group=jit_cache.STRUCTURAL_GROUP)
    thermal = dict(expected_seconds=12.0, label="thermal kernel", folder=REPO / "fmus" / "thermal")
    monkeypatch.delenv(jit_cache.DISABLE_VARIABLE, raising=False)
    assert jit_cache.pending(assembly.KERNEL_MODULE, **args) is None      # loaded in this process (`kernels`)
    structural = jit_cache._package_path(*jit_cache._sources(jit_cache.STRUCTURAL_GROUP, jit_cache.HERE))
    assert jit_cache._has_index(structural, jit_cache.STRUCTURAL_GROUP)   # the cache copy `kernels` loaded
    monkeypatch.setattr(jit_cache, "_LOADED", {})                         # as in a new process:
    assert jit_cache.pending(assembly.KERNEL_MODULE, **args) is None      # the warm copy announces nothing
    monkeypatch.setenv("BOOMSIM_JIT_CACHE", str(tmp_path))                # an empty cache:
    assert jit_cache.pending(assembly.KERNEL_MODULE, **args) == (
        f"compiling the structural kernel, once per machine: ~{jit_cache.STRUCTURAL_COMPILE_SECONDS:.0f} s")
    assert jit_cache.pending("tube_heat_nb", **thermal) == "compiling the thermal kernel, once per machine: ~12 s"
    assert list(tmp_path.iterdir()) == []                                 # nothing written
    monkeypatch.setenv(jit_cache.DISABLE_VARIABLE, "0")
    assert jit_cache.pending(assembly.KERNEL_MODULE, **args) is None
