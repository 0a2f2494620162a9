"""Tests of the quasi-steady and prescribed thermal models (fmus/thermal/alternatives.py)."""
import math

import numpy as np
import pytest

from fmus.thermal.alternatives import PrescribedConfig, PrescribedHeat, QuasiSteadyHeat
from fmus.thermal.tube_heat import (STEFAN_BOLTZMANN, ThermalConfig, ThermalInputs, ThermalSolverError,
                                    TubeHeat)


def straight(n):
    return np.tile([0.0, 0.0, 1.0], (n + 1, 1))


def bent(n, L, tip_slope):
    """Slopes of a parabolic bend w' = tip_slope x/L (r_z = (-w', 0, 1)): S varies along the boom."""
    w = tip_slope * np.linspace(0.0, 1.0, n + 1)
    return np.column_stack((-w, np.zeros(n + 1), np.ones(n + 1)))


@pytest.mark.parametrize("beta_deg", [0.0, 80.0])
def test_quasi_steady_is_the_long_time_limit_of_the_full_model(beta_deg):
    """Fixed 7.5 m boom, n = 10, bent (S varies along the boom), root at 290 K: TubeHeat run for 40000 s
    (T0 relaxes with tau0 <= 1460 s, so the transient has decayed by e^-27) and QuasiSteadyHeat give the
    same T0 and T1: both satisfy the same discrete steady equations; agreement to 1e-6 K (Newton and
    time-stepping residues are ~1e-9 K)."""
    n, L = 10, 7.5
    cfg = ThermalConfig(elements=n, initial_length=L, incidence=math.radians(beta_deg), max_time_step=200.0,
                        temperature_tolerance=0.5)
    inputs = ThermalInputs(bent(n, L, 0.05), L, 0.0)
    full = TubeHeat(cfg)
    long = full.advance(full.initial_state(), 40000.0, inputs)
    qs = QuasiSteadyHeat(cfg)
    steady = qs.advance(qs.initial_state(), 40000.0, inputs)
    assert np.abs(long.T0 - steady.T0).max() < 1e-6
    assert np.abs(long.T1 - steady.T1).max() < 1e-6
    assert np.array_equal(steady.T2, np.zeros(n + 1))
    # and the steady state has no residual in Eq. (37) at the free nodes (relative to the load)
    r = qs.average_residual(steady.T0, np.zeros(n + 1), L, 0.0, steady.S)
    assert np.abs(r[1:]).max() < 1e-9 * np.abs(qs._load * steady.S).max()


def test_quasi_steady_without_conduction_is_the_local_radiative_equilibrium():
    """k_x = 0 and a fixed length: the T0 nodes are decoupled (K_r and R_T lumped), so every free node has
    T0_k = (alpha_s S_k/(pi sigma eps))^(1/4) with its own S_k (bent boom, S varies), to 1e-9 relative.
    T1 couples to its neighbours through the consistent K_phi even then; the perturbation of the root value
    T1 = 0 decays by rho = -(2 + 3b/a) + sqrt((2 + 3b/a)^2 - 1) ~ -0.27 per node (a = k_phi/R^2,
    b = 4 sigma eps T0^3/h), so on a uniform 40-element boom the middle node (rho^19 ~ 1e-11) has the local
    value T1 = alpha_s S/(2h)/(a + b) to 1e-9 relative."""
    n, L = 8, 3.0
    cfg = ThermalConfig(elements=n, initial_length=L, conductivity_axial=0.0, incidence=math.radians(30))
    qs = QuasiSteadyHeat(cfg)
    rz = bent(n, L, 0.3)
    S, _ = qs.solar_load(rz, 1.0)
    state = qs.advance(qs.initial_state(), 1.0, ThermalInputs(rz, L, 0.0))
    expected = (cfg.absorptivity * S / (math.pi * STEFAN_BOLTZMANN * cfg.emissivity)) ** 0.25
    assert np.allclose(state.T0[1:], expected[1:], rtol=1e-9)
    n = 40
    qs = QuasiSteadyHeat(ThermalConfig(elements=n, initial_length=L, conductivity_axial=0.0,
                                       incidence=math.radians(30)))
    uniform = qs.advance(qs.initial_state(), 1.0, ThermalInputs(straight(n), L, 0.0))
    S0 = cfg.solar_flux * math.cos(cfg.incidence)
    T0 = uniform.T0[20]
    sink = (cfg.conductivity_circumferential / cfg.radius**2
            + 4 * STEFAN_BOLTZMANN * cfg.emissivity * T0**3 / cfg.thickness)
    assert uniform.T1[20] == pytest.approx(cfg.absorptivity * S0 / (2 * cfg.thickness) / sink, rel=1e-9)


def test_quasi_steady_without_any_heat_sink_raises():
    """No radiation (eps = 0), no conduction (k_x = 0), no deployment: the steady Eq. (37) is singular."""
    cfg = ThermalConfig(elements=4, initial_length=1.0, emissivity=0.0, conductivity_axial=0.0)
    qs = QuasiSteadyHeat(cfg)
    with pytest.raises(ThermalSolverError, match="singular"):
        qs.advance(qs.initial_state(), 1.0, ThermalInputs(straight(4), 1.0, 0.0))


def test_prescribed_uniform_values_are_reproduced_exactly():
    """prescribed_T0 = 350 K, prescribed_T1 = 4 K: T0 = 350 K and T1 = 4 K at every node but the root
    (root_temperature and 0), T2 = 0, exactly, at every advance, whatever the load."""
    n = 5
    model = PrescribedHeat(PrescribedConfig(elements=n, prescribed_T0=350.0, prescribed_T1=4.0))
    state = model.initial_state()
    for t in (0.0, 1.0, 7.5):
        if t > 0:
            state = model.advance(state, t, ThermalInputs(bent(n, 2.0, 0.2), 2.0, 0.1))
        assert state.T0[0] == 290.0 and np.array_equal(state.T0[1:], np.full(n, 350.0))
        assert state.T1[0] == 0.0 and np.array_equal(state.T1[1:], np.full(n, 4.0))
        assert np.array_equal(state.T2, np.zeros(n + 1))
    out = model.outputs(state)
    assert out["radiated_power"] > 0 and out["substeps"] == 1


def test_prescribed_time_table_interpolates_linearly_and_holds_outside():
    """Table rows (t, T0, T1) = (0, 290, 0), (10, 310, 2), (20, 300, 5): the value at a row is the row,
    between rows the linear interpolant (t = 15: 305 K, 3.5 K), before/after the first/last row its value."""
    table = ((0.0, 290.0, 0.0), (10.0, 310.0, 2.0), (20.0, 300.0, 5.0))
    model = PrescribedHeat(PrescribedConfig(elements=3, prescribed_table=table, root_temperature=280.0))
    inputs = ThermalInputs(straight(3), 1.0, 0.0)
    state = model.initial_state()
    expected = {5.0: (300.0, 1.0), 10.0: (310.0, 2.0), 15.0: (305.0, 3.5), 25.0: (300.0, 5.0)}
    for t, (T0, T1) in expected.items():
        state = model.advance(state, t, inputs)
        assert state.T0[1:] == pytest.approx(T0, abs=1e-12) and state.T0[0] == 280.0
        assert state.T1[1:] == pytest.approx(T1, abs=1e-12) and state.T1[0] == 0.0


@pytest.mark.parametrize("kwargs, match", [
    (dict(prescribed_T0=-1.0), "heating.prescribed_T0"),
    (dict(prescribed_T1=math.nan), "heating.prescribed_T1"),
    (dict(prescribed_table=((0.0, 290.0, 0.0), (0.0, 300.0, 1.0))), "increase strictly"),
    (dict(prescribed_table=((0.0, 290.0),)), r"rows of \(t, T0, T1\)"),
    (dict(prescribed_table=((0.0, -5.0, 0.0),)), "T0 must be > 0"),
])
def test_prescribed_config_rejects_bad_values(kwargs, match):
    """Invalid prescribed values raise ValueError naming the scene key or the rule broken."""
    with pytest.raises(ValueError, match=match):
        PrescribedConfig(**kwargs)


def test_alternatives_share_the_full_model_interface():
    """Same constructor, initial_state, advance and outputs (same keys), and the same input validation."""
    n = 4
    inputs = ThermalInputs(straight(n), 1.0, 0.0)
    keys = set(TubeHeat(ThermalConfig(elements=n)).outputs(TubeHeat(ThermalConfig(elements=n)).initial_state()))
    for model in (QuasiSteadyHeat(ThermalConfig(elements=n)), PrescribedHeat(PrescribedConfig(elements=n))):
        assert model.n_nodes == n + 1
        state = model.advance(model.initial_state(), 2.0, inputs)
        assert state.t == 2.0 and set(model.outputs(state)) == keys
        with pytest.raises(ValueError, match="boom_length must be > 0"):
            model.advance(state, 3.0, ThermalInputs(straight(n), -1.0, 0.0))
        with pytest.raises(ValueError, match="t_end must be"):
            model.advance(state, 1.0, inputs)
    with pytest.raises(TypeError):
        PrescribedHeat(ThermalConfig())
