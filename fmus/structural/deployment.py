"""Boom length programme L(t): trapezoidal deployment, constant-speed extrusion, retraction, fixed.

The paper (section 4, Fig. 5) deploys with a constant acceleration a up to a cruise speed v, cruises, then
decelerates at -a so that the boom stops exactly at the final length.  With no acceleration (a = 0) the boom
moves at v from t = 0 and stops abruptly at the final length, as in the section-3 extrusion.  A negative speed
retracts the boom down to the final length.  Speed 0 (or final length == initial length) is a fixed boom.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class DeploymentProfile:
    """Length programme of the boom.

    Parameters
    ----------
    initial_length : float
        L(0) [m], > 0.
    speed : float
        Cruise speed v [m/s]; negative retracts, 0 holds the length.
    final_length : float
        Length at which the motion stops [m], > 0.
    acceleration : float
        Magnitude of the ramp acceleration [m/s2]; 0 means the speed is reached instantly.
    """

    initial_length: float
    speed: float = 0.0
    final_length: float | None = None
    acceleration: float = 0.0

    def __post_init__(self):
        if not np.isfinite(self.initial_length) or self.initial_length <= 0.0:
            raise ValueError(f"boom.initial_length must be > 0 m, got {self.initial_length!r}")
        if not np.isfinite(self.speed):
            raise ValueError(f"deployment.speed must be finite, got {self.speed!r}")
        if self.acceleration < 0.0 or not np.isfinite(self.acceleration):
            raise ValueError(f"deployment.acceleration must be >= 0 m/s2, got {self.acceleration!r}")
        final = self.final_length
        if final is None:
            object.__setattr__(self, "final_length", float(self.initial_length))
            final = self.initial_length
        if not np.isfinite(final) or final <= 0.0:
            raise ValueError(f"deployment.final_length must be > 0 m, got {final!r}")
        travel = final - self.initial_length
        if self.speed != 0.0 and travel != 0.0 and np.sign(travel) != np.sign(self.speed):
            raise ValueError(
                f"deployment.final_length={final} cannot be reached from boom.initial_length="
                f"{self.initial_length} with deployment.speed={self.speed}")

    @property
    def moving(self) -> bool:
        """True when the length changes at some time (moving-mesh terms are needed)."""
        return self.speed != 0.0 and self.final_length != self.initial_length

    def _phases(self):
        """Ramp time, cruise end time and stop time of the programme [s]."""
        v = abs(self.speed)
        dist = abs(self.final_length - self.initial_length)
        a = self.acceleration
        if a == 0.0:
            return 0.0, dist / v, dist / v, v
        t_ramp = v / a
        if a * t_ramp**2 >= dist:           # triangular profile: never reaches the cruise speed
            t_ramp = np.sqrt(dist / a)
            return t_ramp, t_ramp, 2.0 * t_ramp, a * t_ramp
        t_cruise_end = t_ramp + (dist - a * t_ramp**2) / v
        return t_ramp, t_cruise_end, t_cruise_end + t_ramp, v

    def __call__(self, t: float) -> tuple[float, float, float]:
        """Return (L, L_dot, L_ddot) at time t [m, m/s, m/s2]."""
        L0 = self.initial_length
        if not self.moving or t <= 0.0:
            rate = 0.0
            if self.moving and t == 0.0 and self.acceleration == 0.0:
                rate = self.speed           # the extrusion runs from t = 0
            acc = self.acceleration * np.sign(self.speed) if self.moving and t == 0.0 else 0.0
            return float(L0), float(rate), float(acc)
        s = np.sign(self.speed)
        a = self.acceleration
        t1, t2, t3, v = self._phases()
        if t >= t3:
            return float(self.final_length), 0.0, 0.0
        if t < t1:
            return float(L0 + s * 0.5 * a * t**2), float(s * a * t), float(s * a)
        d1 = 0.5 * a * t1**2
        if t < t2:
            return float(L0 + s * (d1 + v * (t - t1))), float(s * v), 0.0
        tau = t - t2
        d2 = d1 + v * (t2 - t1)
        return float(L0 + s * (d2 + v * tau - 0.5 * a * tau**2)), float(s * (v - a * tau)), float(-s * a)

    @property
    def stop_time(self) -> float:
        """Time at which the boom reaches its final length [s] (0 for a fixed boom)."""
        return self._phases()[2] if self.moving else 0.0
