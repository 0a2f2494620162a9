"""BoomStructure.check_inputs: its fast path (float64 arrays, one sum) lets through exactly what the general test
lets through, and every bad value is named (the messages the FMU's fmi2DoStep and the CLI pass on).

Reference: the general test's messages, written out here; the inputs that must pass are taken through both paths
(float64 arrays: the fast path; lists, int arrays, big-endian float64: the general one)."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from fmus.structural.assembly import BoomStructure, StructuralConfig, StructuralInputs   # noqa: E402

N = 3


@pytest.fixture(scope="module")
def model():
    return BoomStructure(StructuralConfig(elements=N - 1, thermal_loads=True), compiled=False)


def _good(**kw):
    x = dict(T0=np.full(N, 290.0), T1=np.zeros(N), T2=np.zeros(N), tip_force=np.zeros(3), hub_torque=np.zeros(3))
    x.update(kw)
    return StructuralInputs(**x)


@pytest.mark.parametrize("inputs", [
    _good(),
    _good(T0=[290.0] * N, T1=[0] * N, T2=(0.0,) * N, tip_force=[0, 0, 1], hub_torque=(0, 0, 0)),     # sequences
    _good(T0=np.full(N, 290, dtype=np.int64)),                                                       # ints
    _good(T0=np.full(N, 290.0, dtype=">f8"), T1=np.ones(N, dtype=np.float32)),                      # other dtypes
    _good(T1=np.full(N, 1e308), T2=np.full(N, 1e308)),              # a sum that overflows, of finite values
])
def test_good_inputs_pass(model, inputs):
    # the overflowing case: the fast path's one sum overflows (numpy warns of it) and the per-array test passes it
    with np.errstate(over="ignore"):
        model.check_inputs(inputs)


@pytest.mark.parametrize("kw, message", [
    (dict(T0=np.array([290.0, np.nan, 290.0])), "T0[2] is nan"),
    (dict(T1=np.array([0.0, 0.0, np.inf])), "T1[3] is inf"),
    (dict(T2=np.array([-np.inf, 0.0, 0.0])), "T2[1] is -inf"),
    (dict(T0=np.array([290.0, 0.0, 290.0])), "T0[2] must be > 0 K, got 0.0"),
    (dict(T0=np.array([290.0, 290.0, -1.0])), "T0[3] must be > 0 K, got -1.0"),
    (dict(T1=np.zeros(N + 1)), f"T1 must have {N} nodal values, got shape ({N + 1},)"),
    (dict(T0=np.full((1, N), 290.0)), f"T0 must have {N} nodal values, got shape (1, {N})"),
    (dict(tip_force=np.array([0.0, np.nan, 0.0])), "tip_force[2] is nan"),
    (dict(hub_torque=[0.0, 0.0, float("inf")]), "hub_torque[3] is inf"),
    (dict(T1=[0.0, float("nan"), 0.0]), "T1[2] is nan"),
    # before: a (2,) force ran (the compiled kernel read a third component past its end), (1, 3) failed in numba
    (dict(tip_force=np.zeros(2)), "tip_force must have 3 components (global x, y, z), got shape (2,)"),
    (dict(hub_torque=np.zeros((1, 3))), "hub_torque must have 3 components (global x, y, z), got shape (1, 3)"),
])
def test_bad_inputs_are_named(model, kw, message):
    with pytest.raises(ValueError) as err:
        model.check_inputs(_good(**kw))
    assert str(err.value) == message
