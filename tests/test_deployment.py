"""Length programme of the boom (paper section 4, Fig. 5; section 3 extrusion)."""
import numpy as np
import pytest

from fmus.structural.deployment import DeploymentProfile


def test_paper_trapezoid_reaches_final_length_at_39_s():
    """Fig. 5: a = 0.1 m/s2 for 2 s, v = 0.2 m/s to 37 s, -0.1 m/s2 to 39 s; L from 0.1 m to 7.5 m.

    Exact: L(2) = 0.1 + 0.5*0.1*4 = 0.3 m; L(37) = 0.3 + 0.2*35 = 7.3 m; L(39) = 7.5 m.
    """
    p = DeploymentProfile(0.1, speed=0.2, final_length=7.5, acceleration=0.1)
    assert p.stop_time == pytest.approx(39.0, rel=1e-12)
    assert p(2.0) == pytest.approx((0.3, 0.2, 0.0), abs=1e-12)
    assert p(37.0)[0] == pytest.approx(7.3, abs=1e-12)
    assert p(38.0) == pytest.approx((7.45, 0.1, -0.1), abs=1e-12)
    assert p(50.0) == (7.5, 0.0, 0.0)


def test_rates_are_derivatives_of_the_length():
    """L_dot and L_ddot agree with central differences of L away from the phase switches (rel 1e-6)."""
    p = DeploymentProfile(0.1, speed=0.2, final_length=7.5, acceleration=0.1)
    dt = 1e-4
    for t in (1.0, 10.0, 38.0):
        L_p, L_m = p(t + dt)[0], p(t - dt)[0]
        _, L_d, L_dd = p(t)
        assert (L_p - L_m) / (2 * dt) == pytest.approx(L_d, rel=1e-6)
        assert (L_p - 2 * p(t)[0] + L_m) / dt**2 == pytest.approx(L_dd, abs=1e-5)


def test_constant_speed_extrusion_and_retraction():
    """No acceleration: speed from t = 0 (section 3: 1.8 m at 0.1 m/s); retraction down to the final length."""
    p = DeploymentProfile(1.8, speed=0.1, final_length=100.0)
    assert p(0.0) == (1.8, 0.1, 0.0)
    assert p(10.0) == pytest.approx((2.8, 0.1, 0.0))
    r = DeploymentProfile(7.5, speed=-0.2, final_length=0.5, acceleration=0.1)
    assert r.stop_time == pytest.approx(2.0 + 33.0 + 2.0)
    assert r(100.0) == (0.5, 0.0, 0.0)
    assert r(10.0)[1] == pytest.approx(-0.2)


def test_triangular_profile_when_cruise_speed_is_not_reached():
    """Distance 0.1 m at a = 0.1 m/s2 with v = 1 m/s: t_ramp = 1 s, stop at 2 s, peak speed 0.1 m/s."""
    p = DeploymentProfile(1.0, speed=1.0, final_length=1.1, acceleration=0.1)
    assert p.stop_time == pytest.approx(2.0)
    assert p(1.0) == pytest.approx((1.05, 0.1, 0.1))
    assert p(2.0 + 1e-9) == (1.1, 0.0, 0.0)
    assert p(2.0)[:2] == pytest.approx((1.1, 0.0), abs=1e-12)


@pytest.mark.parametrize("kwargs, key", [
    (dict(initial_length=-1.0), "boom.initial_length"),
    (dict(initial_length=1.0, speed=0.1, final_length=0.5), "deployment.final_length"),
    (dict(initial_length=1.0, speed=float("nan")), "deployment.speed"),
    (dict(initial_length=1.0, acceleration=-1.0), "deployment.acceleration"),
])
def test_bad_programme_names_the_key(kwargs, key):
    with pytest.raises(ValueError, match=key.replace(".", r"\.")):
        DeploymentProfile(**kwargs)


def test_fixed_length_is_not_moving():
    p = DeploymentProfile(7.5)
    assert not p.moving and p(3.0) == (7.5, 0.0, 0.0)
