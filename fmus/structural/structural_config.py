"""What the structure is made of and what it carries between calls: its configuration (every physical datum and
solver setting, validated), the inputs held over one advance, the state, and the solver's errors.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from fmus.structural import ancf_beam
from fmus.structural.deployment import DeploymentProfile
from fmus.structural.generalized_alpha import AlphaState

HUB_MODES = ("clamped", "free", "spin-driven")
ROOT_JOINTS = ("paper", "clamped-section")
SPIN_STARTS = ("rigid", "steady")
SECTIONS = ("tube", "rectangle")


class StructuralSolverError(RuntimeError):
    """The structural solver could not advance (Newton failed down to the smallest sub-step)."""


class StructuralWorkBudgetError(StructuralSolverError):
    """``advance`` used its ``max_attempts`` budget of step attempts before t_end (the state is not advanced)."""


@dataclass(frozen=True)
class StructuralConfig:
    """Every physical datum and solver setting of the structure, SI, paper defaults (Table 1, section 4)."""

    elements: int = 10
    initial_length: float = 0.1
    tip_mass: float = 1.5
    initial_tip_deflection: float = 1e-3
    section: str = "tube"
    radius: float = 9.53e-3
    thickness: float = 2.03e-4
    width: float = 0.154
    height: float = 9.52e-3
    youngs_modulus: float = 152.18e9
    poisson_ratio: float = 0.3
    density: float = 8026.0
    expansion_coefficient: float = 1.69e-5
    deployment: bool = True
    acceleration: float = 0.1
    speed: float = 0.2
    final_length: float = 7.5
    hub: str = "free"
    root_joint: str = "clamped-section"
    bending_strain: str = "continuum"  # eps_xx bending terms: "continuum" (paper Eq. 21) or "centreline"
    hub_mass: float = 500.0
    hub_radius: float = 1.5
    hub_height: float = 2.0
    spin_rate: float = 0.0
    thermal_loads: bool = True
    reference_temperature: float = 290.0
    time_step: float = 0.01
    spectral_radius: float = 0.8
    newton_tolerance: float = 1e-10
    force_tolerance: float = 1e-6     # Newton residual relative to the force level (GeneralizedAlpha.force_tol)
    max_newton_iterations: int = 15
    step_tolerance: float = 1e-6      # [m] local error per step (adaptive steps <= time_step); 0: fixed steps
    spin_start: str = "rigid"         # spinning start: "rigid" (the unstretched shape released at the spin) or
                                      # "steady" (the centrifugally stretched relative equilibrium)

    def __post_init__(self):
        def positive(key, value):
            if not (isinstance(value, (int, float)) and np.isfinite(value) and value > 0):
                raise ValueError(f"{key} must be > 0, got {value!r}")

        def non_negative(key, value):
            if not (isinstance(value, (int, float)) and np.isfinite(value) and value >= 0):
                raise ValueError(f"{key} must be >= 0, got {value!r}")

        if not isinstance(self.elements, (int, np.integer)) or self.elements < 1:
            raise ValueError(f"boom.elements must be an integer >= 1, got {self.elements!r}")
        if self.section not in SECTIONS:
            raise ValueError(f"boom.section must be one of {SECTIONS}, got {self.section!r}")
        if self.root_joint not in ROOT_JOINTS:
            raise ValueError(f"boom.root_joint must be one of {ROOT_JOINTS}, got {self.root_joint!r}")
        if self.bending_strain not in ancf_beam.BENDING_STRAINS:
            raise ValueError(f"boom.bending_strain must be one of {ancf_beam.BENDING_STRAINS}, "
                             f"got {self.bending_strain!r}")
        if self.hub not in HUB_MODES:
            raise ValueError(f"effects.hub must be one of {HUB_MODES}, got {self.hub!r}")
        if self.spin_start not in SPIN_STARTS:
            raise ValueError(f"hub.spin_start must be one of {SPIN_STARTS}, got {self.spin_start!r}")
        if self.spin_start == "steady" and self.initial_tip_deflection != 0.0:
            raise ValueError("hub.spin_start = 'steady' starts from the spinning equilibrium; it needs "
                             f"boom.initial_tip_deflection = 0, got {self.initial_tip_deflection!r}")
        for key, value in [("boom.initial_length", self.initial_length), ("boom.radius", self.radius),
                           ("boom.thickness", self.thickness), ("boom.width", self.width),
                           ("boom.height", self.height), ("boom.youngs_modulus", self.youngs_modulus),
                           ("boom.density", self.density), ("hub.mass", self.hub_mass),
                           ("hub.height", self.hub_height), ("solver.time_step", self.time_step),
                           ("solver.newton_tolerance", self.newton_tolerance),
                           ("solver.force_tolerance", self.force_tolerance),
                           ("heating.initial_temperature", self.reference_temperature)]:
            positive(key, value)
        for key, value in [("boom.tip_mass", self.tip_mass), ("hub.radius", self.hub_radius),
                           ("deployment.acceleration", self.acceleration),
                           ("boom.expansion_coefficient", self.expansion_coefficient)]:
            non_negative(key, value)
        if not np.isfinite(self.initial_tip_deflection):
            raise ValueError(f"boom.initial_tip_deflection must be finite, got {self.initial_tip_deflection!r}")
        if not np.isfinite(self.spin_rate):
            raise ValueError(f"hub.spin_rate_rpm must be finite, got {self.spin_rate!r}")
        if not (-1.0 < self.poisson_ratio < 0.5):
            raise ValueError(f"boom.poisson_ratio must be in (-1, 0.5), got {self.poisson_ratio!r}")
        if not (0.0 <= self.spectral_radius <= 1.0):
            raise ValueError(f"solver.spectral_radius must be in [0, 1], got {self.spectral_radius!r}")
        non_negative("solver.step_tolerance", self.step_tolerance)
        if self.max_newton_iterations < 1:
            raise ValueError(f"solver.max_newton_iterations must be >= 1, got {self.max_newton_iterations!r}")
        if self.hub == "free" and not self.hub_radius > 0.0:
            raise ValueError(f"hub.radius must be > 0 m for a free hub (its inertia), got {self.hub_radius!r}")
        if self.section == "tube" and self.thickness > 2.0 * self.radius:
            raise ValueError(f"boom.thickness={self.thickness} must be <= 2*boom.radius={2 * self.radius}")
        if self.deployment:
            positive("deployment.final_length", self.final_length)
            DeploymentProfile(self.initial_length, self.speed, self.final_length, self.acceleration)


@dataclass
class StructuralInputs:
    """Inputs held over one advance: nodal temperatures [K] and external loads [N], [N m] (global frame)."""

    T0: np.ndarray
    T1: np.ndarray
    T2: np.ndarray
    tip_force: np.ndarray = field(default_factory=lambda: np.zeros(3))
    hub_torque: np.ndarray = field(default_factory=lambda: np.zeros(3))


@dataclass
class StructuralState:
    """Whole solver state (picklable): the integrator state plus the counters of the last advance."""

    alpha: AlphaState
    newton_iterations: int = 0
    rejected_steps: int = 0
    newton_failures: int = 0          # the rejected steps whose Newton iteration failed (the rest: local error)
    steps: int = 0
