"""The FMU base class's per-step fast paths (fmus/fmu_support.py), on the wrapper classes in this process.

The batched fmi2GetReal/SetReal, the output copy of `_refresh_outputs` and the input copy of `_input_arrays` take
shortcuts a host's every step goes through (issue 13, per-communication-step overhead). These tests hold that the
shortcuts keep the slow paths' behaviour: a non-finite value in a batch is refused naming its variable, a kernel
output of the wrong shape is refused naming the output, and a ``follows`` input (boom_length follows
boom.initial_length) falls back to its parameter again when a restored FMU state has it untouched.
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from pythonfmu import Fmi2Causality

from fmus.thermal.boom_thermal_fmu import BoomThermalFmu

N = 3          # elements: node arrays of 4


def initialised():
    fmu = BoomThermalFmu(instance_name="support", elements=N)
    fmu.setup_experiment(0.0)
    fmu.enter_initialization_mode()
    fmu.exit_initialization_mode()
    return fmu


def vrs_of(fmu, causality, prefix=""):
    return [vr for vr, v in fmu.vars.items() if v.causality == causality and v.name.startswith(prefix)]


def test_batch_set_with_one_nan_is_refused_by_name_and_changes_nothing():
    """A batch of finite inputs is one scatter; one NaN (or inf) among them goes the per-variable way, which
    refuses it by name; the inputs before it in the batch are written (pythonfmu's order), those after are not."""
    fmu = initialised()
    rz = vrs_of(fmu, Fmi2Causality.input, "rz[")
    fmu.set_real(rz, [0.5] * len(rz))
    assert fmu.get_real(rz) == [0.5] * len(rz)
    for bad in (math.nan, math.inf, -math.inf):
        values = [0.25] * len(rz)
        values[4] = bad
        with pytest.raises(ValueError, match=r"input rz\[2,2\] must be a finite number"):
            fmu.set_real(rz, values)
        assert fmu.get_real(rz)[5:] == [0.5] * (len(rz) - 5)
    # an overflowing sum of finite values is no reason to refuse: the per-variable path takes them
    big = [1e308] * len(rz)
    fmu.set_real(rz, big)
    assert fmu.get_real(rz) == big


def test_batch_get_repeats_and_other_lists():
    """The host's list is compared with the last one: a repeated list, a different list of the same kind and a
    tuple all read the current values."""
    fmu = initialised()
    outs = vrs_of(fmu, Fmi2Causality.output, "T0[")
    first = fmu.get_real(outs)
    assert fmu.get_real(list(outs)) == first
    assert fmu.get_real(outs[::-1]) == first[::-1]
    assert fmu.get_real(tuple(outs[:2])) == first[:2]
    assert fmu.get_real(np.array(outs[1:3])) == first[1:3]


def test_kernel_output_of_the_wrong_shape_is_named():
    """The scalar outputs are copied in one assignment and the node arrays without np.shape; a kernel output of
    the wrong shape still stops the step with the message naming it."""
    fmu = initialised()
    good = fmu.model.field_outputs
    fmu.model.field_outputs = lambda state: dict(good(state), T1=np.zeros(N))
    with pytest.raises(ValueError, match=r"kernel output 'T1' has shape \(3,\), expected \(4,\)"):
        fmu.do_step(0.0, 0.01)
    fmu.model.field_outputs = lambda state: dict(good(state), shadowed_nodes=np.array([1, 2]))
    with pytest.raises(ValueError, match=r"kernel output 'shadowed_nodes' has shape \(2,\), expected \(\)"):
        fmu._refresh_outputs()


def test_follows_input_returns_to_its_parameter_after_a_restore():
    """boom_length follows boom.initial_length until the host sets it; a restored FMU state saved before that
    makes it follow again (the all-set memo of _input_arrays is cleared by the restore)."""
    fmu = BoomThermalFmu(instance_name="follows", elements=N)
    initial = fmu._par["boom.initial_length"]
    fmu.setup_experiment(0.0)
    fmu.enter_initialization_mode()
    fmu.exit_initialization_mode()
    saved = fmu._get_fmu_state()
    assert float(fmu._input_arrays()["boom_length"]) == initial
    (length,) = [vr for vr, v in fmu.vars.items() if v.name == "boom_length"]
    fmu.set_real([length], [2.5])
    assert float(fmu._input_arrays()["boom_length"]) == 2.5
    assert float(fmu._input_arrays()["boom_length"]) == 2.5       # memo: all set
    fmu._set_fmu_state(saved)
    assert float(fmu._input_arrays()["boom_length"]) == initial
    arrays = fmu._input_arrays()
    arrays["rz"][...] = 7.0                                         # the kernel's copy, not the FMU's inputs
    assert fmu._input_arrays()["rz"].max() < 7.0
