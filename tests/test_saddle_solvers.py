"""The compiled banded LU and the compiled generalized-alpha step (fmus/structural/saddle_lu_nb.py, loaded by
saddle_solvers.kernels()) against their references: LAPACK's dgbtrf/dgbtrs through scipy (the numpy path of
saddle_solvers._BandedFactorization) and the numpy Newton step (GeneralizedAlpha._step_numpy).

The compiled LU is the same algorithm as LAPACK's unblocked banded LU (dgbtf2, which scipy's dgbtrf runs for
half-bandwidths below its block size), so the pivots must be LAPACK's and the solutions agree to round-off:
1e-12 relative (norm-wise, max |x - x_ref| / max |x_ref|) is ~1e4 eps, far below any effect on a Newton
iteration and far above the ~1e-14 the two differ by (a different summation order inside BLAS)."""
import os
from pathlib import Path

import numpy as np
import pytest

from fmus.structural import saddle_solvers as ss
from fmus.structural.assembly import BoomStructure, StructuralConfig
from fmus.structural.generalized_alpha import GeneralizedAlpha, NewtonFailure

KN = ss.kernels()
needs_numba = pytest.mark.skipif(KN is None, reason="numba kernels not available (numba missing or BOOMSIM_NUMBA=0)")
SPIN_3RPM = 3.0 * 2.0 * np.pi / 60.0
ROOT = Path(__file__).resolve().parents[1]


def _rel(x, ref):
    return float(np.abs(x - ref).max() / np.abs(ref).max())


def _boom_matrices():
    """(layout, values, diag_S) of the real boom's iteration matrix: section 4 (free hub, 3 rpm, deploying)
    at t = 0.3 s, and a clamped section-3-like beam, each for h = 1e-2 and 1e-4 s."""
    out = []
    for cfg in (StructuralConfig(hub="free", spin_rate=SPIN_3RPM, thermal_loads=False, time_step=0.01),
                StructuralConfig(hub="clamped", thermal_loads=False, time_step=0.01, elements=6,
                                 bending_strain="centreline")):
        model = BoomStructure(cfg)
        state = model.advance(model.initial_state(), 0.3, model._neutral_inputs())
        a = state.alpha
        ga = model.integrator
        for h in (1e-2, 1e-4):
            s = ga.beta * h * h
            cM = (1.0 - ga.alpha_m) / (1.0 - ga.alpha_f)
            values, diag_S = model.problem.saddle_values(a.q, a.v, a.lam, a.t, cM, ga.gamma * h, s)
            out.append((model.problem.saddle_layout, values, diag_S))
    return out


@needs_numba
def test_compiled_banded_lu_matches_lapack_on_the_boom_saddle_matrices():
    """Same equilibration (bit for bit: the same operations), same pivots as LAPACK, factors and solutions
    to 1e-12 relative, and the compiled solve's backward error below saddle_solvers' 1e-11 check."""
    rng = np.random.default_rng(7)
    for layout, values, diag_S in _boom_matrices():
        ref = ss._BandedFactorization(layout, values, diag_S, True)
        fac = ss._BandedFactorization(layout, values, diag_S, True, KN)
        assert np.array_equal(fac.d, ref.d)
        assert fac.fl[0] == ref.normA
        assert np.array_equal(fac.piv[:fac.piv.size // 2], ref.piv)
        # LAPACK's (ldab, N) Fortran array is the compiled (N, ldab) C array
        assert _rel(fac.lu, ref.lu.T) <= 1e-12
        for _ in range(3):
            b = rng.normal(size=layout.n + layout.m)
            x = fac.solve(b)
            x_ref = ref.solve(b)
            assert _rel(x, x_ref) <= 1e-12
            A = ref.A.toarray()                           # equilibrated, banded order
            be = b[layout.order] * ref.dp
            y = x[layout.order] / ref.dp
            assert np.abs(be - A @ y).max() / (ref.normA * np.abs(y).max() + np.abs(be).max()) <= 1e-11


def _random_banded_layout(rng, N, kl, ku, m=0):
    """A random matrix with half-bandwidths (kl, ku), its diagonal small when both are > 0 (partial pivoting
    must swap; a triangular one gets a dominant diagonal instead, or it would be near singular): a SaddleLayout with
    n = N - m coordinates, in the identity order, and its values."""
    rows, cols = [], []
    for i in range(N):
        for j in range(max(0, i - kl), min(N, i + ku + 1)):
            rows.append(i)
            cols.append(j)
    rows, cols = np.array(rows), np.array(cols)
    values = rng.normal(size=rows.size)
    if kl > 0 and ku > 0:
        values[rows == cols] *= 1e-3
    else:                             # random triangular matrices are exponentially ill-conditioned
        values[rows == cols] += 4.0 * np.sign(values[rows == cols])
    layout = ss.SaddleLayout(rows, cols, N - m, m, order=np.arange(N))
    return layout, values


@needs_numba
@pytest.mark.parametrize("N, kl, ku", [(40, 3, 5), (60, 7, 2), (25, 0, 4), (30, 4, 0)])
def test_compiled_lu_pivots_like_lapack_on_random_banded_matrices(N, kl, ku):
    """Without equilibration, on matrices whose small diagonal forces row interchanges: the same pivots as
    LAPACK's dgbtrf, and solutions equal to LAPACK's and to a dense solve (numpy's getrf) to 1e-12 relative
    (measured <= 7e-15; the matrices' condition numbers, 1e3-3e5, are checked below 1e8 so that a 1e-12
    agreement is a statement about the LU, not luck)."""
    rng = np.random.default_rng(N + kl)
    layout, values = _random_banded_layout(rng, N, kl, ku)
    diag = np.zeros(N)
    ref = ss._BandedFactorization(layout, values, diag, equilibrate=False)
    fac = ss._BandedFactorization(layout, values, diag, equilibrate=False, kernels=KN)
    assert np.array_equal(fac.piv[:fac.piv.size // 2], ref.piv)
    if kl > 0 and ku > 0:
        assert np.any(fac.piv[:N] != np.arange(N))           # pivoting happened
    A = np.zeros((N, N))
    A[layout.rows, layout.cols] = values
    assert np.linalg.cond(A) < 1e8
    b = rng.normal(size=N)
    x = fac.solve(b)
    assert _rel(x, ref.solve(b)) <= 1e-12
    assert _rel(x, np.linalg.solve(A, b)) <= 1e-12


@needs_numba
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_compiled_lu_skips_only_zeros_on_a_block_tridiagonal_saddle_pattern(seed):
    """The compiled LU stops each column's elimination at the band's profile (saddle_lu_nb._gbtf2:
    multipliers to the last row that can hold an entry, the update to the pivot row's last entry).  On a
    block-tridiagonal pattern (blocks of 4, the band's half-widths 7 about half zeros) with constraint rows
    whose zero diagonals force interchanges across blocks, the skipped work must be exactly the zeros: the
    pivots are LAPACK's and the factors and solutions agree with LAPACK's dgbtrf/dgbtrs (scipy) and a dense
    solve to 1e-12 relative (the module docstring's round-off margin)."""
    rng = np.random.default_rng(seed)
    nb, b, m = 8, 4, 3
    n = nb * b
    rows, cols = [], []
    for I in range(nb):
        for J in range(max(0, I - 1), min(nb, I + 2)):
            for i in range(b):
                for j in range(b):
                    rows.append(I * b + i)
                    cols.append(J * b + j)
    for k in range(m):                      # constraint k couples to block k's coordinates, both ways
        for j in range(b):
            rows += [n + k, k * b + j]
            cols += [k * b + j, n + k]
    rows, cols = np.array(rows), np.array(cols)
    values = rng.normal(size=rows.size)
    values[rows == cols] *= 1e-2            # small diagonals: partial pivoting swaps rows
    # the constraints next to the coordinates they couple (a banded order, as the boom's layout has)
    order = np.concatenate([np.r_[np.arange(k * b, (k + 1) * b), n + k] for k in range(m)] +
                           [np.arange(m * b, n)])
    N = n + m
    for k in range(m):                      # the constraint rows' zero diagonals are in the pattern
        rows, cols, values = np.r_[rows, n + k], np.r_[cols, n + k], np.r_[values, 0.0]
    layout = ss.SaddleLayout(rows, cols, n, m, order=order)
    packed = layout.packed(KN)
    last_row, row_last = KN._profile(packed)
    assert np.any(last_row - np.arange(N) < layout.kl) and np.any(row_last - np.arange(N) < layout.ku)
    diag = np.zeros(n)
    ref = ss._BandedFactorization(layout, values, diag, equilibrate=False)
    fac = ss._BandedFactorization(layout, values, diag, equilibrate=False, kernels=KN)
    assert np.array_equal(fac.piv[:N], ref.piv)
    assert np.any(fac.piv[:N] != np.arange(N))       # pivoting happened
    assert _rel(fac.lu, ref.lu.T) <= 1e-12
    A = np.zeros((N, N))
    A[layout.rows, layout.cols] = values
    assert np.linalg.cond(A) < 1e8
    for _ in range(3):
        rhs = rng.normal(size=N)
        x = fac.solve(rhs)
        assert _rel(x, ref.solve(rhs)) <= 1e-12
        assert _rel(x, np.linalg.solve(A, rhs)) <= 1e-12


@pytest.mark.parametrize("compiled", [False, True])
def test_singular_iteration_matrix_raises_newton_failure(compiled):
    """An exactly zero column (a coordinate with no mass, stiffness or constraint) gives LAPACK's info > 0
    in both LUs: NewtonFailure with reason "singular matrix", as the numpy path has always done."""
    if compiled and KN is None:
        pytest.skip("numba kernels not available")
    rng = np.random.default_rng(1)
    layout, values = _random_banded_layout(rng, 12, 2, 2)
    values[layout.cols == 5] = 0.0
    with pytest.raises(NewtonFailure, match="singular") as exc:
        ss._BandedFactorization(layout, values, np.zeros(12), equilibrate=False, kernels=KN if compiled else None)
    assert exc.value.reason == "singular matrix"


@needs_numba
def test_compiled_solve_refines_a_sloppy_factorisation_and_fails_a_bad_one():
    """The backward-error check of _SolveCheck, compiled: factors perturbed by 1e-9 relative give a first
    solve above the 1e-11 backward-error tolerance; one refinement step brings it to round-off (checked
    against the exact solve to 1e-12 relative) and every later solve of that factorisation is checked and
    refined too.  Factors off by 10 % cannot be refined to 1e-11 in one step: NewtonFailure "ill-conditioned"."""
    layout, values, diag_S = _boom_matrices()[0]
    exact = ss._BandedFactorization(layout, values, diag_S, True, KN)
    rng = np.random.default_rng(2)
    sloppy = ss._BandedFactorization(layout, values, diag_S, True, KN)
    sloppy.lu = sloppy.lu * (1.0 + 1e-9 * rng.standard_normal(sloppy.lu.shape))
    for _ in range(3):
        b = rng.normal(size=layout.n + layout.m)
        assert _rel(sloppy.solve(b), exact.solve(b)) <= 1e-12
        assert sloppy._check.always and not sloppy._check.pending
    bad = ss._BandedFactorization(layout, values, diag_S, True, KN)
    bad.lu = bad.lu * (1.0 + 0.1 * rng.standard_normal(bad.lu.shape))
    with pytest.raises(NewtonFailure, match="inaccurate"):
        bad.solve(rng.normal(size=layout.n + layout.m))


@needs_numba
def test_compiled_turned_solve_is_the_turned_matrix_solve():
    """solve_turned(b, tri, rot) = Q A^-1 Q^T b with a different rotation per triple (GeneralizedAlpha._solve on
    the numpy path), and its dnorm the weighted max of the coordinates' part: against the numpy reference to
    1e-12 relative."""
    layout, values, diag_S = _boom_matrices()[0]
    model = BoomStructure(StructuralConfig(hub="free", spin_rate=SPIN_3RPM, thermal_loads=False))
    tri = np.ascontiguousarray(model.problem.rotating_triples, dtype=np.int64)
    ref = ss._BandedFactorization(layout, values, diag_S, True)
    fac = ss._BandedFactorization(layout, values, diag_S, True, KN)
    rot = np.empty((len(tri), 3, 3))
    for k, a in enumerate(np.linspace(0.05, 0.6, len(tri))):      # every triple turned by its own rotation
        c, s = np.cos(a), np.sin(a)
        rot[k] = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ np.array([[1.0, 0.0, 0.0], [0.0, c, -s],
                                                                                    [0.0, s, c]])

    class P:
        rotating_triples = tri

    rng = np.random.default_rng(5)
    b = rng.normal(size=layout.n + layout.m)
    scale = rng.uniform(0.1, 2.0, size=layout.n)
    x_ref = GeneralizedAlpha._solve(P, ref, b, None, rot)
    x, dnorm = fac.solve_turned(b, None, tri, rot, scale)
    assert _rel(x, x_ref) <= 1e-12
    assert dnorm == pytest.approx(np.abs(x[:layout.n] * scale).max(), rel=1e-15)


_SECTION4_SCRIPT = """
import json, sys
import numpy as np
from fmus.structural.assembly import BoomStructure, StructuralConfig
cfg = StructuralConfig(hub="free", spin_rate=3.0 * 2.0 * np.pi / 60.0, thermal_loads=False, time_step=0.01)
model = BoomStructure(cfg)
state = model.initial_state()
inputs = model._neutral_inputs()
out = []
for k in range(1, 251):
    state = model.advance(state, 0.04 * k, inputs)
    out.append(model.outputs(state)["tip_deflection_z"])
print(json.dumps({"kernels": model.integrator.kernels is not None, "tip": out}))
"""


def _section4_tip(run_python, numba_on):
    return run_python(_SECTION4_SCRIPT, dict(os.environ, BOOMSIM_NUMBA="1" if numba_on else "0"), cwd=ROOT)


@needs_numba
def test_section4_trajectory_compiled_and_fallback_agree_to_1e_9_of_the_peak(run_python):
    """The 10 s section-4 run (free hub, 3 rpm, deploying from 0.1 m, no heat, 10 elements, adaptive 1e-6 m,
    h <= 0.01 s, output every 0.04 s) with the compiled kernels and with BOOMSIM_NUMBA=0 (every numba kernel
    off: the numpy fallback, which reports no kernels loaded): the tip deflection z agrees at every output to
    1e-9 of its peak (the issue's criterion; the two differ by LU round-off, which the Newton tolerance 1e-10
    relative and the adaptive step control then carry; measured 2.5e-11 of the 9.2 mm peak).  Two processes,
    ~15 s."""
    on, off = _section4_tip(run_python, True), _section4_tip(run_python, False)
    assert on["kernels"] and not off["kernels"]
    a, b = np.array(on["tip"]), np.array(off["tip"])
    peak = np.abs(b).max()
    assert peak > 1e-3                                    # the 1 mm start deflection rings and grows
    assert np.abs(a - b).max() <= 1e-9 * peak
