"""Heat conduction in the thin-walled boom tube on the moving (deploying) mesh, paper section 2.2.

Model (Shen, Li, Liu, Hu, Eqs. 32-43).  The tube wall temperature is
T = N_T [T0 + T1 sin(phi) + T2 cos(phi)] (Eq. 36) with linear axial shape functions on n elements of
equal length l(t) = L(t)/n; the +z side (phi = 90 deg) faces the sun.  Per element, divided by l:

    C_T dT0/dt + (K_x + K_c + K_r(T0)) T0 = R_T                          (37)
    C_T dT1/dt + (K_x + K_c + K_phi + 4 K_r(T0)) T1 = (pi/2) R_T          (41)
    C_T dT2/dt + (K_x + K_c + K_phi + 4 K_r(T0)) T2 = 0                   (42)

    C_T = rho c/6 [[2,1],[1,2]],  K_x = k_x/l^2 [[1,-1],[-1,1]]                                  (38)
    K_c = rho c/6 (l_dot/l) [[-(3n-3k+2), 3n-3k+2], [-(3n-3k+1), 3n-3k+1]]  (k = global left node)  (39)
    K_r = sigma eps/(2h) diag(T0_k^3, T0_k+1^3),  R_T = alpha_s/(2 pi h) [S_k, S_k+1]            (40)
    K_phi = k_phi/(6 R^2) [[2,1],[1,2]]                                                          (43)

K_c is re-derived here: material points move outward at dx/dt = L_dot = n l_dot, so
xi_dot = (l_dot/l)(n - k + 1 - xi), and rho c int w_i N_j' xi_dot dxi gives Eq. 39 exactly (tested against
quadrature).  It is the convection of material through the mesh; the tip node is a material point.
R_T uses the nodal S (lumped, like K_r), so a uniform field obeys sigma eps T0^4 = alpha_s S/pi.
T2 is integrated too (the paper leaves it at 0): it has no load, so a non-zero initial T2 decays.
Boundary conditions: T0 = root_temperature, T1 = T2 = 0 at node 1 (hub joint); the tip is insulated.

Solar load (Eq. 33).  S_k = -S0_vec . rz_k/|rz_k|, clamped at >= 0 (a section turned away from the sun is
not cooled by it), with S0_vec = solar_flux (sin(incidence), 0, -cos(incidence)).  The undeformed boom lies
along +X with r_z along +Z, so the straight boom gets S = S0 cos(beta).
Sign of the in-plane component (THEORY_NOTES (e), derived here).  A cantilever along +X deflecting by w(x)
in +Z has r_z = (-w', 0, 1), so S = S0 (cos(beta) + s_x sin(beta) w').  T1 follows S with the first-order
lag tau1 (Eq. 41 locally: tau1 dT1/dt + T1 = g S, g > 0) and the hot +z side bends the boom towards -z:
the thermal moment term in the energy is (EI alpha_T/R) int T1 w'' dx.  One mode w = q phi(x), clamped at
x = 0, and T1 = g S0 s_x sin(beta) phi'(x) p(t) with tau1 dp/dt + p = q give
    M q'' + K q + c p = 0,   c = (EI alpha_T/R) g S0 s_x sin(beta) int phi' phi'' dx
                               = (EI alpha_T/(2R)) g S0 s_x sin(beta) phi'(L)^2,
and the characteristic polynomial M tau s^3 + M s^2 + K tau s + (K + c) passes Routh-Hurwitz iff c < 0.
So the vibration grows (thermal flutter, energy fed through the T1 lag) iff s_x sin(beta) > 0: the default
orientation is s_x = +1, sunlight travelling from root to tip.  A positive `incidence` is that orientation,
a negative one the other (stable, thermally damped).  Growth rate ~ c tau1/(2M(1 + omega^2 tau1^2)):
about 1e-3 1/s for the 7.5 m tube with 1.5 kg tip mass at beta = 80 deg (tests/test_tube_heat.py).

Time integration (Wilson-theta, first-order form; THEORY_NOTES (e), checked).  The rate is assumed linear
over [t_n, t_n + theta h]; the equations are collocated at t_theta = t_n + theta h (with K_x, K_c at
l(t_theta)):  dT_theta = 2 (T_theta - T_n)/(theta h) - dT_n, solved by Newton with the exact radiation
tangent 2 C_T/(theta h) + K_x + K_c + 4 K_r(T0_theta) for T0, then linearly for T1 and T2 with 4 K_r at
T0_theta.  Back-interpolation: dT_n+1 = dT_n + (dT_theta - dT_n)/theta,
T_n+1 = T_n + h dT_n + h/(2 theta) (dT_theta - dT_n).  Second order; on dy/dt = -a y the amplification
matrix of (y, h dy/dt) has spectral radius < 1 for all a h when theta >= 1, tending to (theta-1)/theta.
It is NOT monotone for a h >~ 0.7 (theta = 1.4): the eigenvalues become complex, and from a consistent
rate the first large step overshoots (by ~150 % at a h = 6).  Hence the sub-step control below: each
sub-step is accepted only if, at every node and for T0, T1, T2, both |T_n+1 - T_n| and the departure from
the linear extrapolation |T_n+1 - T_n - h dT_n| stay within `temperature_tolerance`; otherwise it is
rejected and shortened; quiet steps grow again (at most x2) up to `max_time_step`.  The control is
absolute: near equilibrium steps grow with a h >> 1, where the decay *rate* is wrong (Wilson's physical
root gives +0.4 % at a h = 0.1, +3 % at 0.25, +29 % at 0.5) but the remaining deviation is below the
tolerance; keep max_time_step small when relaxation rates themselves are measured.  Rates are made
consistent with the equations at the start of the first advance and when the sun switches on (sub-steps
end exactly at `sun_on_time`); when the held inputs (L, L_dot, S) jump at the start of an advance, the rates
jump by C_T^-1 times the jump of the right-hand side (keeps second order under varying inputs; a full
re-initialisation at every advance would be unstable for a h > 2 theta/(theta - 1)).  A tiny remainder
(< TINY_STEP) is advanced with the rates (Euler).

Energy balance (tested).  With E' = int rho c A (T0 - T_root) dx over the current length (A = 2 pi R h),
the discrete equations give exactly dE'/dt = P_absorbed - P_radiated + P_root: material entering at the
root at T_root changes the stored energy by rho c A T_root L_dot, which the reference T_root removes.
Discretely E' = A l sum_j w_j rho c (T0_j - T_root) (w = trapezoid weights), P_absorbed = A l sum_j w_j
alpha_s S_j/(pi h) (= 2 R alpha_s S per metre), P_radiated = A l sum_j w_j sigma eps T0_j^4/h, and P_root =
A l r_1, the unbalanced residual of the Dirichlet row.

Coarse meshes (paper: l = 0.75 m >> boundary layers of 4 cm for T0 and 9 mm for T1).  The consistent
C_T and K_phi couple node 2 to the fixed root value: steady T1 at node 2 is ~1.25 T1_eq, and the error
alternates in sign with ratio ~ -0.27 per node (the discrete root boundary layer).  This is the paper's
formulation (Eqs. 38, 43), kept as is; refine near the root or use many elements if T1 there matters.

The assembled matrices are tridiagonal and solved with LAPACK gtsv (faster than dense or banded solvers
for n = 10..160, benchmarks/bench_thermal.py).

Compiled path.  ``TubeHeat.advance`` runs as one numba call per communication step (tube_heat_nb.py, loaded by
``load_kernel`` through jit_cache: 12x less time per step, docs/performance.md); ``advance_numpy`` here is its
reference and its fallback (numba missing or BOOMSIM_NUMBA=0), with the same decisions and round-off agreement
(tests/test_thermal_compiled.py).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.linalg import lapack

try:  # the structural jit_cache: in an FMU shipped as this package's own module (build_fmus.SHARED_SOURCES), so
    from fmus.thermal import jit_cache   # that two FMUs in one process do not share it; in the repository the source
except ImportError:
    try:
        from fmus.structural import jit_cache
    except Exception as _err:  # noqa: BLE001  (no loader at all: the numpy kernel, saying why)
        jit_cache, _JIT_CACHE_ERROR = None, f"{type(_err).__name__}: {_err}"

STEFAN_BOLTZMANN = 5.670374419e-8  # W/(m2 K4)

NEWTON_ATOL = 1e-9  # K; Newton stops when the T0 increment is below this (T0 ~ 300 K: 3e-12 relative)
NEWTON_MAX_ITER = 12  # quadratic convergence takes 2-4; more means the step is too long -> reject
NEWTON_MIN_FRACTION = 0.5  # damping: one Newton update may not lower a T0 below half its value (keeps T0 > 0)
STEADY_MAX_ITER = 60  # steady (quasi-steady model) Newton may start far from the solution
STEP_SAFETY = 0.9  # new step = SAFETY * step / error measure
STEP_GROW_MAX = 2.0  # a quiet step grows at most by this factor
STEP_SHRINK_MIN = 0.1  # a rejected step shrinks at most by this factor
NEWTON_FAIL_SHRINK = 0.5  # a sub-step whose Newton fails is retried with half the step
MIN_TIME_STEP = 1e-9  # s; a sub-step that still fails below this length raises ThermalSolverError
TINY_STEP = 1e-12  # s; remainders shorter than this are advanced with the rates (theta h would underflow)
LANDING_RTOL = 1e-9  # a remainder this much (relative) above max_time_step is still one sub-step: round-off of t
K_CACHE_SIZE = 8  # assembled K_x + K_c kept per model (a fixed length reuses them every communication step)
KERNEL_MODULE = "tube_heat_nb"   # the compiled advance (fmus/thermal/tube_heat_nb.py), loaded through jit_cache
KERNEL_LABEL = "thermal kernel"
KERNEL_COMPILE_SECONDS = 12.0    # first-ever compile of tube_heat_nb: 8.7-14 s measured (loaded 2-core machine)
# tube_heat_nb's par entries read here and its return codes (tests/test_thermal_compiled.py checks them)
_P_LOAD_ON, _P_NEXT, _Q_SUBSTEPS, _Q_REJECTED, _Q_CLAMPED = 6, 7, 13, 14, 15
_Q_FAIL_T, _Q_FAIL_ERR, _Q_FAIL_NEWTON, _Q_FAIL_T0MAX = 16, 17, 18, 19
_BUDGET, _BAD_RZ = 1, 3

# Scene keys (orchestrator/scene.py) named in error messages; fields without a scene key yet use this name.
SCENE_KEYS = {
    "elements": "boom.elements",
    "initial_length": "boom.initial_length",
    "radius": "boom.radius",
    "thickness": "boom.thickness",
    "density": "boom.density",
    "specific_heat": "boom.specific_heat",
    "conductivity_axial": "boom.conductivity_axial",
    "conductivity_circumferential": "boom.conductivity_circumferential",
    "absorptivity": "boom.absorptivity",
    "emissivity": "boom.emissivity",
    "solar_flux": "heating.solar_flux",
    "incidence": "heating.incidence_deg",
    "sun_on_time": "heating.sun_on_time",
    "initial_temperature": "heating.initial_temperature",
    "root_temperature": "heating.root_temperature",
    "initial_T1": "heating.initial_T1",
    "initial_T2": "heating.initial_T2",
    "theta": "solver.thermal_theta",
    "max_time_step": "solver.thermal_max_step",
    "temperature_tolerance": "solver.thermal_tolerance",
}


class ThermalSolverError(RuntimeError):
    """The thermal time integration failed (Newton did not converge even with tiny sub-steps)."""


class ThermalWorkBudgetError(ThermalSolverError):
    """``advance`` used its ``max_attempts`` budget of sub-step attempts before t_end (the state is not advanced)."""


def _bad(field_name, rule, value, unit=""):
    key = SCENE_KEYS.get(field_name, field_name)
    unit = f" {unit}" if unit else ""
    return ValueError(f"{key} must be {rule}{unit}, got {value!r}")


@dataclass(frozen=True)
class ThermalConfig:
    """Parameters of the tube heat model; defaults are the paper's (Table 1, section 4).

    Parameters
    ----------
    elements : int
        Number of elements n (n + 1 nodes), constant during deployment.
    initial_length : float
        Boom length at the initial state [m].
    radius, thickness : float
        Mid-wall radius R and wall thickness h [m].
    density, specific_heat : float
        rho [kg/m3] and c [J/(kg K)].
    conductivity_axial, conductivity_circumferential : float
        k_x and k_phi [W/(m K)].
    absorptivity, emissivity : float
        alpha_s and eps [-].
    solar_flux : float
        |S0| [W/m2].
    incidence : float
        Signed incidence beta from the -z section axis [rad]; positive: sunlight from root to tip (the
        thermal-flutter orientation, see the module docstring), negative: from tip to root.
    sun_on_time : float
        The sunlight switches on at this time [s] (S = 0 before).
    initial_temperature, root_temperature : float
        Initial T0 and the fixed root T0 [K].
    initial_T1, initial_T2 : float
        Uniform initial perturbation temperatures [K] (the root node stays 0).
    theta : float
        Wilson theta [-], >= 1.
    max_time_step : float
        Longest thermal sub-step [s].
    temperature_tolerance : float
        Largest change of T0, T1, T2 (and departure from linear extrapolation) per sub-step [K];
        math.inf disables the control (fixed sub-steps of max_time_step).
    """

    elements: int = 10
    initial_length: float = 0.1
    radius: float = 9.53e-3
    thickness: float = 2.03e-4
    density: float = 8026.0
    specific_heat: float = 502.0
    conductivity_axial: float = 16.6
    conductivity_circumferential: float = 16.6
    absorptivity: float = 0.5
    emissivity: float = 0.13
    solar_flux: float = 1350.0
    incidence: float = 0.0
    sun_on_time: float = 0.0
    initial_temperature: float = 290.0
    root_temperature: float = 290.0
    initial_T1: float = 0.0
    initial_T2: float = 0.0
    theta: float = 1.4
    max_time_step: float = 1.0
    temperature_tolerance: float = 0.05

    def __post_init__(self):
        if isinstance(self.elements, bool) or not isinstance(self.elements, (int, np.integer)) \
                or self.elements < 1:
            raise _bad("elements", "an integer >= 1", self.elements)
        positive = {"initial_length": "m", "radius": "m", "thickness": "m", "density": "kg/m3",
                    "specific_heat": "J/(kg K)", "initial_temperature": "K", "root_temperature": "K",
                    "max_time_step": "s"}
        for name, unit in positive.items():
            v = getattr(self, name)
            if not (isinstance(v, (int, float, np.floating, np.integer)) and math.isfinite(v) and v > 0):
                raise _bad(name, "> 0", v, unit)
        if self.thickness > 2.0 * self.radius:
            raise _bad("thickness", f"<= 2 * boom.radius = {2.0 * self.radius}", self.thickness, "m")
        for name, unit in {"conductivity_axial": "W/(m K)", "conductivity_circumferential": "W/(m K)",
                           "solar_flux": "W/m2"}.items():
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise _bad(name, ">= 0", v, unit)
        for name in ("absorptivity", "emissivity"):
            v = getattr(self, name)
            if not (math.isfinite(v) and 0.0 <= v <= 1.0):
                raise _bad(name, "in [0, 1]", v)
        if not (math.isfinite(self.incidence) and abs(self.incidence) <= math.pi):
            raise ValueError(f"{SCENE_KEYS['incidence']} must be in [-180, 180] deg, got "
                             f"{math.degrees(self.incidence) if math.isfinite(self.incidence) else self.incidence!r}"
                             f" deg (incidence = {self.incidence!r} rad)")
        for name, unit in {"sun_on_time": "s", "initial_T1": "K", "initial_T2": "K"}.items():
            v = getattr(self, name)
            if not math.isfinite(v):
                raise _bad(name, "finite", v, unit)
        if not (math.isfinite(self.theta) and self.theta >= 1.0):
            raise _bad("theta", ">= 1 (Wilson theta; < 1 is unstable)", self.theta)
        tol = self.temperature_tolerance
        if math.isnan(tol) or tol <= 0:
            raise _bad("temperature_tolerance", "> 0 (inf: no step control)", tol, "K")


@dataclass
class ThermalInputs:
    """Coupling inputs at the start of an advance.

    Attributes
    ----------
    rz : ndarray, shape (n+1, 3)
        Slope vectors r_z at the nodes, global frame [-].
    boom_length : float
        L at the start of the advance [m].
    boom_length_rate : float
        dL/dt, held over the advance [m/s].
    """

    rz: np.ndarray
    boom_length: float
    boom_length_rate: float


@dataclass
class ThermalState:
    """Complete thermal state; picklable (the FMU saves and restores it whole).

    Temperatures [K] and rates [K/s] are nodal arrays (n+1,).  `boom_length`, `boom_length_rate` and `S`
    are the inputs in effect at `t` (they define the output powers); `next_step` is the sub-step the
    controller proposes; `load_on` is the sun state of the last sub-step (None: rates not yet consistent).
    """

    t: float
    T0: np.ndarray
    T0_dot: np.ndarray
    T1: np.ndarray
    T1_dot: np.ndarray
    T2: np.ndarray
    T2_dot: np.ndarray
    boom_length: float
    boom_length_rate: float
    S: np.ndarray
    shadowed_nodes: int = 0
    substeps: int = 0
    rejected_substeps: int = 0
    next_step: float = 1.0
    load_on: bool | None = None


# --------------------------------------------------------------------------------------------------
# Element operators (paper symbols).  Each element equation is divided by l, as in the paper.

def capacitance_matrix(rho, c):
    """Element capacitance matrix C_T, Eq. (38).

    Parameters
    ----------
    rho : float
        Density [kg/m3].
    c : float
        Specific heat [J/(kg K)].

    Returns
    -------
    ndarray, shape (2, 2)
        [J/(m3 K)].
    """
    return rho * c / 6.0 * np.array([[2.0, 1.0], [1.0, 2.0]])


def conductance_axial(k_x, l):
    """Element axial conductance matrix K_x, Eq. (38).

    Parameters
    ----------
    k_x : float
        Axial conductivity [W/(m K)].
    l : float
        Current element length [m].

    Returns
    -------
    ndarray, shape (2, 2)
        [W/(m3 K)].
    """
    return k_x / l**2 * np.array([[1.0, -1.0], [-1.0, 1.0]])


def convection_matrix(rho, c, l, l_dot, k, n):
    """Element moving-mesh convection matrix K_c, Eq. (39) (non-symmetric).

    Parameters
    ----------
    rho, c : float
        Density [kg/m3] and specific heat [J/(kg K)].
    l, l_dot : float
        Element length [m] and its rate [m/s].
    k : int
        Global number of the element's left node, 1..n.
    n : int
        Number of elements.

    Returns
    -------
    ndarray, shape (2, 2)
        [W/(m3 K)].
    """
    p = 3 * n - 3 * k + 2
    m = 3 * n - 3 * k + 1
    return rho * c / 6.0 * (l_dot / l) * np.array([[-p, p], [-m, m]], dtype=float)


def conductance_circumferential(k_phi, R):
    """Element circumferential conductance matrix K_phi, Eq. (43).

    Parameters
    ----------
    k_phi : float
        Circumferential conductivity [W/(m K)].
    R : float
        Tube radius [m].

    Returns
    -------
    ndarray, shape (2, 2)
        [W/(m3 K)].
    """
    return k_phi / (6.0 * R**2) * np.array([[2.0, 1.0], [1.0, 2.0]])


def radiation_matrix(sigma, eps, h, T0_e):
    """Lumped element radiation matrix K_r(T0), Eq. (40); K_r @ T0 is the radiated heat.

    Parameters
    ----------
    sigma : float
        Stefan-Boltzmann constant [W/(m2 K4)].
    eps : float
        Emissivity [-].
    h : float
        Wall thickness [m].
    T0_e : array_like, shape (2,)
        Average temperatures of the element's nodes [K].

    Returns
    -------
    ndarray, shape (2, 2)
        [W/(m3 K)].
    """
    T0_e = np.asarray(T0_e, dtype=float)
    return sigma * eps / (2.0 * h) * np.diag(T0_e**3)


def heat_load(alpha_s, S_e, h):
    """Element solar heat load R_T, Eq. (40), with the nodal S of the element's two nodes.

    Parameters
    ----------
    alpha_s : float
        Absorptivity [-].
    S_e : array_like, shape (2,)
        Projected solar flux at the element's nodes, Eq. (33) [W/m2].
    h : float
        Wall thickness [m].

    Returns
    -------
    ndarray, shape (2,)
        [W/m3].
    """
    return alpha_s / (2.0 * math.pi * h) * np.asarray(S_e, dtype=float)


def solar_vector(solar_flux, incidence):
    """Sun flux vector S0 in the global frame [W/m2] for a signed incidence [rad] (module docstring)."""
    return solar_flux * np.array([math.sin(incidence), 0.0, -math.cos(incidence)])


# --------------------------------------------------------------------------------------------------
# Tridiagonal helpers: a matrix is (lower (n,), diagonal (n+1,), upper (n,)).

def _tri_mv(lo, d, up, x):
    """Tridiagonal matrix times vector, (n+1, m) block, or (m, n+1) rows with `_tri_mv_rows`."""
    if x.ndim == 1:
        y = d * x
        y[1:] += lo * x[:-1]
        y[:-1] += up * x[1:]
    else:
        y = d[:, None] * x
        y[1:] += lo[:, None] * x[:-1]
        y[:-1] += up[:, None] * x[1:]
    return y


def _tri_mv_rows(lo, d, up, X):
    """Tridiagonal matrix times each row of an (m, n+1) block (same arithmetic as `_tri_mv`)."""
    Y = d * X
    Y[:, 1:] += lo * X[:, :-1]
    Y[:, :-1] += up * X[:, 1:]
    return Y


def _tri_solve(lo, d, up, b):
    """Solve the tridiagonal system; None if singular."""
    x, info = lapack.dgtsv(lo, d, up, b)[3:]
    if info != 0:
        return None
    return x


@dataclass(frozen=True)
class _NoKernel:
    """What ``load_kernel`` reports when jit_cache itself could not be imported (the fields of jit_cache.Loaded)."""

    module: None = None
    compiled_now: bool = False
    seconds: float = 0.0
    message: str = ""


def load_kernel(announce=None):
    """The compiled thermal kernel (``tube_heat_nb``) through jit_cache: once per process, compiled once per machine.

    ``announce(line)`` is told before a first-ever compile ("compiling the thermal kernel, once per machine: ~N s").
    Returns jit_cache's ``Loaded``: ``.module`` is None where numba cannot be used (missing, BOOMSIM_NUMBA=0, or the
    kernel failed to load) and ``.message`` says why; TubeHeat then runs the numpy code at its own speed.
    """
    if jit_cache is None:
        return _NoKernel(message=f"the kernel loader fmus.thermal.jit_cache is not importable ({_JIT_CACHE_ERROR}); "
                                 f"the numpy kernels are used")
    return jit_cache.load(KERNEL_MODULE, announce=announce, expected_seconds=KERNEL_COMPILE_SECONDS,
                          label=KERNEL_LABEL, folder=Path(__file__).resolve().parent)


class TubeHeat:
    """Full thermal model: Eqs. (37), (41), (42) integrated by Wilson-theta with adaptive sub-steps.

    Parameters
    ----------
    config : ThermalConfig
    compiled : bool or None
        None (default): ``advance`` runs as one numba-compiled call (``tube_heat_nb``) when ``load_kernel`` finds
        it, else the numpy code here; False: always numpy; True: compiled, or RuntimeError saying why not.
        Both take the same decisions and agree to round-off (tests/test_thermal_compiled.py).
    """

    def __init__(self, config: ThermalConfig, *, compiled: bool | None = None):
        if not isinstance(config, ThermalConfig):
            raise TypeError(f"config must be a ThermalConfig, got {type(config).__name__}")
        self.config = cfg = config
        n = self.n = cfg.elements
        self.n_nodes = n + 1
        rho_c = self._rho_c = cfg.density * cfg.specific_heat
        R, h = cfg.radius, cfg.thickness
        w = np.ones(n + 1)
        w[0] = w[-1] = 0.5
        self._w = w  # trapezoid weights: 1^T C = rho c w
        self._area = 2.0 * math.pi * R * h
        # Constant assembled parts (element matrices summed into the tridiagonal pattern).
        self._C = (np.full(n, rho_c / 6.0), 4.0 * rho_c / 6.0 * w, np.full(n, rho_c / 6.0))
        kp = cfg.conductivity_circumferential / (6.0 * R**2)
        self._Kphi = (np.full(n, kp), 4.0 * kp * w, np.full(n, kp))
        self._Kx_unit = (np.full(n, -cfg.conductivity_axial), 2.0 * cfg.conductivity_axial * w,
                         np.full(n, -cfg.conductivity_axial))  # times 1/l^2
        k = np.arange(1, n + 1)
        p = (3 * n - 3 * k + 2).astype(float)
        m = (3 * n - 3 * k + 1).astype(float)
        d_c = np.zeros(n + 1)
        d_c[:-1] -= p
        d_c[1:] += m
        self._Kc_unit = (-m * rho_c / 6.0, d_c * rho_c / 6.0, p * rho_c / 6.0)  # times l_dot/l
        self._rad = STEFAN_BOLTZMANN * cfg.emissivity / h * w  # K_r(T0) T0 = rad * T0^4
        self._rad4 = 4.0 * self._rad  # 4 K_r: radiation tangent (Eq. 37) and T1 sink (Eq. 41)
        self._rad6 = 6.0 * self._rad  # second derivative of the radiation / T^2: Newton's convergence test
        self._load = cfg.absorptivity / (math.pi * h) * w  # R_T = load * S
        self._S0 = solar_vector(cfg.solar_flux, cfg.incidence)
        self._no_root = np.ones(n + 1)
        self._no_root[0] = 0.0
        # C_T with the Dirichlet row 1 (rate 0 at the root): the system of the consistent rates and rate jumps.
        cl, cd, cu = (a.copy() for a in self._C)
        cl[0] = cu[0] = 0.0
        cd[0] = 1.0
        self._C_root = (cl, cd, cu)
        self._zeros = np.zeros(n + 1)  # shared, never written
        self._K_cache: dict[tuple[float, float], tuple] = {}
        self._rz_shape = (n + 1, 3)
        self._S0_tuple = tuple(float(v) for v in self._S0)
        # the compiled advance: resolved at the first advance (subclasses with their own advance never load it)
        self._kernel_status = None
        self._kernel_advance = None
        if compiled is False:
            self._kernel_status = _NoKernel(message="the numpy kernels were asked for (compiled=False)")
        elif compiled:
            if self.kernel_status.module is None:
                raise RuntimeError(f"compiled thermal kernel requested, but {self._kernel_status.message}")

    def __getstate__(self):
        # picklable as before the compiled path: the kernel module is not; a copy resolves it again on first use
        state = dict(self.__dict__)
        if state["_kernel_advance"] is not None:
            state.update(_kernel_status=None, _kernel_advance=None)
            state.pop("_ops", None)
        return state

    @property
    def kernel_status(self):
        """jit_cache's report on the compiled kernel (``.module`` None: the numpy code runs); loads it if needed."""
        if self._kernel_status is None:
            self._kernel_status = load_kernel()
            if self._kernel_status.module is not None:
                self._kernel_advance = self._kernel_status.module.advance
                self._ops = self._compiled_operators(self._kernel_status.module)
        return self._kernel_status

    @property
    def compiled(self) -> bool:
        """True if ``advance`` runs the compiled kernel."""
        return self.kernel_status.module is not None

    def _compiled_operators(self, nb):
        """The constant operators packed as the compiled kernel's ``ops`` rows (tube_heat_nb.OP_*)."""
        n = self.n
        ops = np.zeros((nb.N_OPS, n + 1))
        rows = ((nb.OP_CL, nb.OP_CD, nb.OP_CU, self._C), (nb.OP_PL, nb.OP_PD, nb.OP_PU, self._Kphi),
                (nb.OP_XL, nb.OP_XD, nb.OP_XU, self._Kx_unit), (nb.OP_VL, nb.OP_VD, nb.OP_VU, self._Kc_unit),
                (nb.OP_RL, nb.OP_RD, nb.OP_RU, self._C_root))
        for lo, d, up, (a_lo, a_d, a_up) in rows:
            ops[lo, :n], ops[d], ops[up, :n] = a_lo, a_d, a_up
        ops[nb.OP_RAD], ops[nb.OP_RAD4], ops[nb.OP_RAD6] = self._rad, self._rad4, self._rad6
        ops[nb.OP_LOAD] = self._load
        return ops

    # ---------------------------------------------------------------- assembled operators
    def _K_lin(self, l, l_dot):
        """K_x + K_c assembled (tridiagonal) for element length l and rate l_dot; cached, do not modify."""
        key = (l, l_dot)
        K = self._K_cache.get(key)
        if K is None:
            a, b = 1.0 / l**2, l_dot / l
            xl, xd, xu = self._Kx_unit
            cl, cd, cu = self._Kc_unit
            K = (a * xl + b * cl, a * xd + b * cd, a * xu + b * cu)
            if len(self._K_cache) >= K_CACHE_SIZE:   # lengths change every step while deploying
                self._K_cache.clear()
            self._K_cache[key] = K
        return K

    def global_matrices(self, length, length_rate, T0):
        """Dense assembled matrices of Eqs. (37)-(43), built from the element functions (no BCs).

        Parameters
        ----------
        length, length_rate : float
            L [m] and dL/dt [m/s].
        T0 : array_like, shape (n+1,)
            Average temperatures for K_r [K].

        Returns
        -------
        dict
            "C_T", "K_x", "K_c", "K_phi", "K_r" as (n+1, n+1) arrays and "R_T_per_S" (n+1,): R_T for S = 1.
        """
        cfg, n = self.config, self.n
        l, l_dot = length / n, length_rate / n
        T0 = np.asarray(T0, dtype=float)
        out = {name: np.zeros((n + 1, n + 1)) for name in ("C_T", "K_x", "K_c", "K_phi", "K_r")}
        out["R_T_per_S"] = np.zeros(n + 1)
        for k in range(1, n + 1):
            s = slice(k - 1, k + 1)
            out["C_T"][s, s] += capacitance_matrix(cfg.density, cfg.specific_heat)
            out["K_x"][s, s] += conductance_axial(cfg.conductivity_axial, l)
            out["K_c"][s, s] += convection_matrix(cfg.density, cfg.specific_heat, l, l_dot, k, n)
            out["K_phi"][s, s] += conductance_circumferential(cfg.conductivity_circumferential, cfg.radius)
            out["K_r"][s, s] += radiation_matrix(STEFAN_BOLTZMANN, cfg.emissivity, cfg.thickness, T0[s])
            out["R_T_per_S"][s] += heat_load(cfg.absorptivity, np.ones(2), cfg.thickness)
        return out

    def average_residual(self, T0, T0_dot, length, length_rate, S):
        """Residual of Eq. (37) without boundary conditions, C_T dT0 + (K_x + K_c + K_r(T0)) T0 - R_T [W/m3].

        Parameters
        ----------
        T0, T0_dot : array_like, shape (n+1,)
            [K], [K/s].
        length, length_rate : float
            [m], [m/s].
        S : array_like, shape (n+1,)
            Nodal projected solar flux [W/m2].
        """
        T0 = np.asarray(T0, dtype=float)
        lo, d, up = self._K_lin(length / self.n, length_rate / self.n)
        return (_tri_mv(*self._C, np.asarray(T0_dot, dtype=float)) + _tri_mv(lo, d, up, T0)
                + self._rad * T0**4 - self._load * np.asarray(S, dtype=float))

    def average_tangent(self, T0, length, length_rate):
        """d/dT0 of (K_x + K_c + K_r(T0)) T0, dense (n+1, n+1): K_x + K_c + 4 K_r(T0) [W/(m3 K)]."""
        lo, d, up = self._K_lin(length / self.n, length_rate / self.n)
        d = d + 4.0 * self._rad * np.asarray(T0, dtype=float)**3
        return np.diag(d) + np.diag(lo, -1) + np.diag(up, 1)

    # ---------------------------------------------------------------- inputs and load
    def _check_rz(self, rz):
        rz = np.asarray(rz, dtype=float)
        if rz.shape != (self.n_nodes, 3):
            raise ValueError(f"rz must have shape ({self.n_nodes}, 3), got {rz.shape}")
        if not np.isfinite(rz).all():
            k, i = np.argwhere(~np.isfinite(rz))[0]
            raise ValueError(f"rz[{k},{i}] is {rz[k, i]}")
        norm = np.sqrt(np.einsum("ij,ij->i", rz, rz))
        if norm.min() == 0.0:
            raise ValueError(f"rz[{int(np.argmax(norm == 0))}] has zero length")
        return rz, norm

    def _raw_load(self, rz):
        """Clamped S per node from the slopes, ignoring the sun switch; (S, clamped count)."""
        rz, norm = self._check_rz(rz)
        S = -(rz @ self._S0) / norm
        clamped = S < 0.0
        count = int(np.count_nonzero(clamped))
        if count:
            S[clamped] = 0.0
        return S, count

    def solar_load(self, rz, t):
        """Projected solar flux per node, Eq. (33), clamped at >= 0.

        Parameters
        ----------
        rz : array_like, shape (n+1, 3)
            Slope vectors r_z at the nodes, global frame.
        t : float
            Time [s]; before `sun_on_time` the load is zero.

        Returns
        -------
        S : ndarray, shape (n+1,)
            [W/m2].
        clamped : int
            Number of nodes turned away from the sun (S < 0 clamped to 0); 0 before sun-on.
        """
        S, clamped = self._raw_load(rz)
        if t < self.config.sun_on_time:
            return np.zeros_like(S), 0
        return S, clamped

    def _check_inputs(self, inputs):
        L, Ld = inputs.boom_length, inputs.boom_length_rate
        if not (isinstance(L, (int, float, np.floating, np.integer)) and math.isfinite(L) and L > 0):
            raise ValueError(f"boom_length must be > 0 m, got {L!r}")
        if not (isinstance(Ld, (int, float, np.floating, np.integer)) and math.isfinite(Ld)):
            raise ValueError(f"boom_length_rate must be finite, got {Ld!r}")
        return float(L), float(Ld)

    # ---------------------------------------------------------------- state
    def initial_state(self) -> ThermalState:
        """Uniform T0 = initial_temperature (root node: root_temperature), uniform T1, T2 (root: 0), rates 0."""
        cfg, N = self.config, self.n_nodes
        T0 = np.full(N, float(cfg.initial_temperature))
        T0[0] = cfg.root_temperature
        T1 = np.full(N, float(cfg.initial_T1))
        T1[0] = 0.0
        T2 = np.full(N, float(cfg.initial_T2))
        T2[0] = 0.0
        z = np.zeros(N)
        return ThermalState(t=0.0, T0=T0, T0_dot=z.copy(), T1=T1, T1_dot=z.copy(), T2=T2, T2_dot=z.copy(),
                            boom_length=float(cfg.initial_length), boom_length_rate=0.0, S=z.copy(),
                            next_step=float(cfg.max_time_step))

    def _consistent_rates(self, T0, T1, T2, l, l_dot, S):
        """Rates that satisfy Eqs. (37), (41), (42) at the current state (root rates 0)."""
        lo, d, up = self._K_lin(l, l_dot)
        R = self._load * S
        r0 = R - _tri_mv(lo, d, up, T0) - self._rad * T0**4
        d1 = d + self._Kphi[1] + 4.0 * self._rad * T0**3
        K1 = (lo + self._Kphi[0], d1, up + self._Kphi[2])
        r12 = np.column_stack((0.5 * math.pi * R, np.zeros_like(R))) - _tri_mv(*K1, np.column_stack((T1, T2)))
        rhs = np.column_stack((r0, r12))
        rhs[0] = 0.0
        x = _tri_solve(*self._C_root, rhs)
        return x[:, 0], x[:, 1], x[:, 2]

    def _rate_jump(self, X, old, new):
        """Jump of the consistent rates when the inputs jump at a communication point.

        X: (3, n+1) rows T0, T1, T2.  old, new: (l, l_dot, R_T).  Returns dX (3, n+1) = C_T^-1 [dR - dK T] for
        Eqs. (37), (41), (42) with dK = (K_x + K_c)(new) - (K_x + K_c)(old) (K_r, K_phi do not depend on the
        inputs); root column 0.
        """
        lo_o, d_o, up_o = self._K_lin(old[0], old[1])
        lo_n, d_n, up_n = self._K_lin(new[0], new[1])
        dR = new[2] - old[2]
        rhs = np.zeros(X.shape)
        rhs[0] = dR
        rhs[1] = 0.5 * math.pi * dR
        rhs -= _tri_mv_rows(lo_n - lo_o, d_n - d_o, up_n - up_o, X)
        rhs[:, 0] = 0.0
        return _tri_solve(*self._C_root, rhs.T).T

    def _substep(self, X, Xd, h, l_theta, l_dot, R):
        """One Wilson-theta sub-step of length h; (X, Xd) at t+h, or None if it failed.

        X, Xd: (3, n+1) rows T0, T1, T2 and their rates.  R is the assembled load R_T [W/m3] held over the
        sub-step; K_x, K_c are taken at l(t_theta).
        """
        th = self.config.theta
        a = 2.0 / (th * h)
        lo, d, up = self._K_lin(l_theta, l_dot)
        Cl, Cd, Cu = self._C
        rad, rad4 = self._rad, self._rad4
        T0, T0d = X[0], Xd[0]
        CXd = _tri_mv_rows(Cl, Cd, Cu, Xd)  # C dT_n for all three fields
        # Linear part of the tangent with the Dirichlet row 1 (its increment is 0, so zeroing row 2's
        # coefficient of it changes nothing and decouples row 1 for the pivoting solver).
        aCd = a * Cd
        aCl = aCu = a * Cl  # C_T is symmetric: its lower and upper diagonals are the same array of values
        Jl = aCl + lo
        Jd_lin = aCd + d
        Ju = aCu + up
        Jl[0] = Ju[0] = 0.0
        # G(D) = C (a D - dT_n) + (K_x + K_c)(T_n + D) + K_r(T) T - R_T, D = T0_theta - T0_n:
        # G = J_lin D + base + rad T^4 with base = (K_x + K_c) T_n - C dT_n - R_T.
        base = _tri_mv(lo, d, up, T0) - CXd[0] - R
        D = (th * h) * T0d  # explicit predictor; Newton then needs one solve at small h
        D[0] = 0.0
        T = T0 + D
        if T.min() <= NEWTON_MIN_FRACTION * T0.min():
            D = np.zeros_like(T0)
            T = T0
        for _ in range(NEWTON_MAX_ITER):
            T3 = T * T * T
            G = _tri_mv(Jl, Jd_lin, Ju, D) + base + rad * (T3 * T)
            G[0] = 0.0
            Jd = Jd_lin + rad4 * T3
            Jd[0] = 1.0
            delta = _tri_solve(Jl, Jd, Ju, -G)
            if delta is None:
                return None
            dmax = np.abs(delta).max()
            if not math.isfinite(dmax):
                return None
            s = 1.0
            low = delta < (NEWTON_MIN_FRACTION - 1.0) * T
            if low.any():
                s = float(((NEWTON_MIN_FRACTION - 1.0) * T[low] / delta[low]).min())
                D = D + s * delta
            else:
                D = D + delta
            # Converged if this increment, or the residual it leaves (the quadratic Taylor term
            # 6 rad T^2 delta^2 of the radiation, divided by the diagonal), is below the tolerance.
            if s == 1.0 and (dmax <= NEWTON_ATOL
                             or (self._rad6 * (T * T) * (delta * delta) / Jd).max() <= 0.1 * NEWTON_ATOL):
                T = T0 + D
                break
            T = T0 + D
        else:
            return None
        # T1, T2 at t_theta: linear, with 4 K_r at the new T0 (= the radiation part of the T0 tangent).
        K1l = lo + self._Kphi[0]
        K1d = d + self._Kphi[1] + rad4 * (T * T * T)
        K1u = up + self._Kphi[2]
        rhs = CXd[1:] - _tri_mv_rows(K1l, K1d, K1u, X[1:])
        rhs[0] += 0.5 * math.pi * R
        rhs[:, 0] = 0.0
        Ad = aCd + K1d
        Ad[0] = 1.0
        Al = aCl + K1l
        Au = aCu + K1u
        Al[0] = Au[0] = 0.0
        D12 = _tri_solve(Al, Ad, Au, rhs.T)
        if D12 is None:
            return None
        # Back-interpolation from t_theta to t_n + h, all three fields at once.
        DX = np.empty_like(X)
        DX[0] = D
        DX[1:] = D12.T
        dd = a * DX - 2.0 * Xd  # dT_theta - dT_n
        X_new = X + h * Xd + (h / (2.0 * th)) * dd
        if not X_new[0].min() > 0.0 or not math.isfinite(X_new[1:].sum()):
            return None
        return X_new, Xd + dd / th

    def advance(self, state: ThermalState, t_end: float, inputs: ThermalInputs, *,
                max_attempts: int | None = None) -> ThermalState:
        """Integrate from state.t to t_end with the inputs held (L linear in t with the given rate).

        Runs the compiled kernel when ``kernel_status`` has one, else ``advance_numpy`` (the reference).

        Parameters
        ----------
        state : ThermalState
            Not modified.
        t_end : float
            End time [s], >= state.t.
        inputs : ThermalInputs
            rz, L and dL/dt at state.t.
        max_attempts : int, optional
            Work budget: the most sub-step attempts (accepted and rejected) this call may make, so that a caller
            (the FMU's fmi2DoStep) cannot hang; None: no limit.

        Returns
        -------
        ThermalState
            A new state at exactly t_end.

        Raises
        ------
        ValueError
            Invalid inputs (named) or t_end < state.t.
        ThermalSolverError
            Newton failed even with sub-steps below MIN_TIME_STEP.
        ThermalWorkBudgetError
            ``max_attempts`` sub-step attempts did not reach t_end.
        """
        if self._kernel_status is None:
            self.kernel_status   # noqa: B018  (resolves the kernel once)
        if self._kernel_advance is None:
            return self.advance_numpy(state, t_end, inputs, max_attempts=max_attempts)
        return self._advance_compiled(state, t_end, inputs, max_attempts)

    @staticmethod
    def _check_span(t0, t_end, L0, Ld):
        if not math.isfinite(t_end) or t_end < t0:
            raise ValueError(f"t_end must be finite and >= state.t = {t0}, got {t_end!r}")
        if L0 + Ld * (t_end - t0) <= 0.0:
            raise ValueError(f"boom_length + boom_length_rate * (t_end - t) must be > 0 m, got "
                             f"{L0 + Ld * (t_end - t0)!r} (boom_length={L0}, boom_length_rate={Ld})")

    def _advance_compiled(self, state, t_end, inputs, max_attempts):
        """``advance`` as one call of tube_heat_nb.advance; same checks, errors and result as ``advance_numpy``."""
        L0, Ld = self._check_inputs(inputs)
        rz = inputs.rz
        if type(rz) is not np.ndarray or rz.dtype != np.float64 or rz.shape != self._rz_shape \
                or not rz.flags.c_contiguous:
            rz = np.ascontiguousarray(rz, dtype=float)
            if rz.shape != self._rz_shape:
                self._check_rz(rz)                 # raises, naming the shape
        t0 = float(state.t)
        if not (math.isfinite(t_end) and t_end >= t0 and L0 + Ld * (t_end - t0) > 0.0):
            self._check_rz(rz)                     # a bad rz is reported first, as by advance_numpy
            self._check_span(t0, t_end, L0, Ld)
        cfg = self.config
        buf = np.empty((7, self.n + 1))            # tube_heat_nb.B_*: X, Xd, S in; the new state out
        buf[0], buf[1], buf[2] = state.T0, state.T1, state.T2
        buf[3], buf[4], buf[5] = state.T0_dot, state.T1_dot, state.T2_dot
        buf[6] = state.S
        load_on = state.load_on
        par = np.array((t0, t_end, L0, Ld, state.boom_length, state.boom_length_rate,
                        -1.0 if load_on is None else float(load_on), state.next_step,
                        -1.0 if max_attempts is None else max_attempts, cfg.theta, cfg.temperature_tolerance,
                        cfg.sun_on_time, cfg.max_time_step, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, *self._S0_tuple))
        status = self._kernel_advance(self._ops, buf, rz, par)
        if status != 0:
            self._compiled_failure(status, par, rz, t_end, max_attempts, L0, Ld, state)
        flag = par[_P_LOAD_ON]
        sun_end = t_end >= cfg.sun_on_time
        return ThermalState(t=float(t_end), T0=buf[0], T0_dot=buf[3], T1=buf[1], T1_dot=buf[4], T2=buf[2],
                            T2_dot=buf[5], boom_length=L0 + Ld * (t_end - t0), boom_length_rate=Ld, S=buf[6],
                            shadowed_nodes=int(par[_Q_CLAMPED]) if sun_end else 0, substeps=int(par[_Q_SUBSTEPS]),
                            rejected_substeps=int(par[_Q_REJECTED]), next_step=float(par[_P_NEXT]),
                            load_on=None if flag < 0 else bool(flag))

    def _compiled_failure(self, status, par, rz, t_end, max_attempts, L0, Ld, state):
        """Raise what advance_numpy raises for the kernel's status (tube_heat_nb: BUDGET, SOLVER_FAILED, BAD_RZ)."""
        if status == _BAD_RZ:
            self._check_rz(rz)
            raise RuntimeError(f"the compiled thermal kernel refused rz that the numpy check accepts: {rz!r}")
        t = float(par[_Q_FAIL_T])
        if status == _BUDGET:
            raise ThermalWorkBudgetError(f"thermal solver stopped after {max_attempts} sub-step attempts "
                                         f"(the work budget of one call) at t = {t:.9g} s, "
                                         f"{t_end - t:.3g} s short of t_end")
        err, newton, t0_max = float(par[_Q_FAIL_ERR]), par[_Q_FAIL_NEWTON] != 0.0, float(par[_Q_FAIL_T0MAX])
        raise ThermalSolverError(
            f"thermal sub-step fell below {MIN_TIME_STEP} s at t = {t} s "
            f"({'Newton did not converge' if newton else f'change {err * self.config.temperature_tolerance:.3g} K'}); "
            f"boom_length={L0}, boom_length_rate={Ld}, max T0 = {t0_max:.6g} K")

    def advance_numpy(self, state: ThermalState, t_end: float, inputs: ThermalInputs, *,
                      max_attempts: int | None = None) -> ThermalState:
        """``advance`` in numpy: the reference of the compiled kernel and its fallback (same parameters)."""
        cfg = self.config
        L0, Ld = self._check_inputs(inputs)
        S_in, clamped = self._raw_load(inputs.rz)
        t0 = float(state.t)
        self._check_span(t0, t_end, L0, Ld)
        n, th, tol, t_on = self.n, cfg.theta, cfg.temperature_tolerance, cfg.sun_on_time
        zeros = self._zeros
        R_in = self._load * S_in
        # Rows T0, T1, T2 (and their rates): the three fields share every operator but the T0 Newton solve.
        X = np.array((state.T0, state.T1, state.T2), dtype=float)
        Xd = np.array((state.T0_dot, state.T1_dot, state.T2_dot), dtype=float)
        load_on = state.load_on
        h_next = min(float(state.next_step), cfg.max_time_step)
        t = t0
        substeps = rejected = 0
        l_dot = Ld / n
        if load_on is not None and (t0 >= t_on) == load_on:
            # Inputs are held over an advance, so they jump at communication points: the rates jump with
            # them (C_T^-1 times the jump of the right-hand side), else Wilson carries an O(1) rate error
            # (first-order accuracy under continuously varying inputs; energy balance off by ~dt).
            R_old = self._load * state.S
            R_new = R_in if load_on else zeros
            if Ld != state.boom_length_rate or L0 != state.boom_length or (R_new != R_old).any():
                Xd = Xd + self._rate_jump(X, (state.boom_length / n, state.boom_length_rate / n, R_old),
                                          (L0 / n, l_dot, R_new))
        while t < t_end:
            sun = t >= t_on
            S = S_in if sun else zeros
            R = R_in if sun else zeros
            if load_on is None or sun != load_on:
                Xd = np.array(self._consistent_rates(X[0], X[1], X[2], (L0 + Ld * (t - t0)) / n, l_dot, S))
                rate = np.abs(Xd).max()
                if rate > 0.0:
                    h_next = min(h_next, STEP_SAFETY * tol / rate)
                load_on = sun
            t_stop = t_on if t < t_on < t_end else t_end
            remaining = t_stop - t
            if remaining < TINY_STEP:
                X = X + remaining * Xd
                t = t_stop
                continue
            while True:
                hmax = min(h_next, cfg.max_time_step)
                if remaining <= hmax * (1.0 + LANDING_RTOL):
                    h, landing = remaining, True
                elif remaining < 2.0 * hmax:
                    h, landing = 0.5 * remaining, False
                else:
                    h, landing = hmax, False
                if max_attempts is not None and substeps + rejected >= max_attempts:
                    raise ThermalWorkBudgetError(f"thermal solver stopped after {max_attempts} sub-step attempts "
                                                 f"(the work budget of one call) at t = {t:.9g} s, "
                                                 f"{t_end - t:.3g} s short of t_end")
                l_theta = (L0 + Ld * (t + th * h - t0)) / n
                result = self._substep(X, Xd, h, l_theta, l_dot, R) if l_theta > 0 else None
                if result is None:
                    err = math.inf
                    h_next = NEWTON_FAIL_SHRINK * h
                else:
                    X_new, Xd_new = result
                    step = X_new - X
                    err = max(np.abs(step).max(), np.abs(step - h * Xd).max()) / tol
                    if err <= 1.0:
                        h_next = h * min(STEP_GROW_MAX, STEP_SAFETY / err) if err > 0 else h * STEP_GROW_MAX
                        if h < hmax:  # shortened to land: it says nothing against the step it replaced
                            h_next = max(h_next, hmax)
                        break
                    h_next = h * max(STEP_SHRINK_MIN, STEP_SAFETY / err)
                rejected += 1
                if h_next < MIN_TIME_STEP:
                    raise ThermalSolverError(
                        f"thermal sub-step fell below {MIN_TIME_STEP} s at t = {t} s "
                        f"({'Newton did not converge' if result is None else f'change {err * tol:.3g} K'}); "
                        f"boom_length={L0}, boom_length_rate={Ld}, max T0 = {X[0].max():.6g} K")
            X, Xd = X_new, Xd_new
            t = t_stop if landing else t + h
            substeps += 1
        S_end = S_in if t_end >= t_on else zeros
        return ThermalState(t=float(t_end), T0=X[0].copy(), T0_dot=Xd[0].copy(), T1=X[1].copy(),
                            T1_dot=Xd[1].copy(), T2=X[2].copy(), T2_dot=Xd[2].copy(),
                            boom_length=L0 + Ld * (t_end - t0), boom_length_rate=Ld, S=S_end.copy(),
                            shadowed_nodes=clamped if t_end >= t_on else 0, substeps=substeps,
                            rejected_substeps=rejected, next_step=h_next, load_on=load_on)

    # ---------------------------------------------------------------- outputs
    def field_outputs(self, state: ThermalState) -> dict:
        """The fields part of `outputs` (what the FMUs publish), without copies and without the powers.

        Returns
        -------
        dict
            "T0", "T1", "T2": nodal (n+1,) [K], the state's own arrays (read only); "shadowed_nodes",
            "substeps" as in `outputs`.
        """
        return {"T0": state.T0, "T1": state.T1, "T2": state.T2,
                "shadowed_nodes": int(state.shadowed_nodes), "substeps": int(state.substeps)}

    def outputs(self, state: ThermalState) -> dict:
        """Outputs at state.t.

        Returns
        -------
        dict
            "T0", "T1", "T2": nodal (n+1,) [K]; "shadowed_nodes": nodes clamped to S = 0 in the last advance;
            "substeps": accepted sub-steps in the last advance; "absorbed_power", "radiated_power": totals
            over the boom [W]; "root_heat_flow": heat entering the boom through the root [W];
            "stored_energy": int rho c A (T0 - root_temperature) dx [J] (module docstring: energy balance).
        """
        T0 = state.T0
        Al = self._area * state.boom_length / self.n
        r = self.average_residual(T0, state.T0_dot, state.boom_length, state.boom_length_rate, state.S)
        return {
            **{k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in self.field_outputs(state).items()},
            "absorbed_power": float(Al * np.dot(self._load, state.S)),
            "radiated_power": float(Al * np.dot(self._rad, T0**4)),
            "root_heat_flow": float(Al * r[0]),
            "stored_energy": float(Al * self._rho_c * np.dot(self._w, T0 - self.config.root_temperature)),
        }
