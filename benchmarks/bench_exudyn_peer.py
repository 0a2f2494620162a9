"""Exudyn peer benchmark: the Table-1 cantilever free vibration, boomsim side by side with Exudyn.

Case (paper Table 1 tube, section 3 "Fig. 4" cantilever without heating): a 7.5 m tube, mid-wall radius
R = 9.53e-3 m, wall h = 2.03e-4 m (thin-wall A = 2 pi R h, I = pi R^3 h), E = 152.18 GPa, nu = 0.3,
rho = 8026 kg/m3, root clamped, 1.5 kg tip point mass, no gravity, 10 elements.  Initial condition: the
static shape under the tip force that gives a 1 cm tip deflection in z, released from rest.  Output: the
tip z deflection over 30 s.

Codes compared in one run:
  boomsim   fmus.structural.assembly.BoomStructure (24-coordinate ANCF element, Python/numpy/scipy)
  cable     Exudyn ObjectANCFCable (3D cable element, 6 coordinates per node, no shear; C++ core)
  beam      Exudyn ObjectANCFBeam (shear-deformable 3D beam, NodePointSlope23 nodes; C++ core)
All three use generalized-alpha with rho_inf = 0.8 and fixed steps.

Accuracy is the maximum tip deflection error over the run, sampled every OUTPUT_INTERVAL, divided by the
1 cm amplitude, measured against
  * the common reference: the closed-form Euler-Bernoulli modal solution of the cantilever with a tip
    mass (frequency equation 1 + cos(bL) cosh(bL) + mu bL (cos(bL) sinh(bL) - sin(bL) cosh(bL)) = 0,
    mu = m_tip / (rho A L); the static tip-load shape expanded in the mass-orthogonal modes), and
  * each code family's own converged run (same mesh, finest step), which isolates the time error.
"Equal accuracy" is the cheapest run of each code whose error is below ACCURACY_TARGET, among the steps
of each mesh from the finest up to the first one that misses it (see ``cheapest``).

Run:  /tmp/venv/bin/python benchmarks/bench_exudyn_peer.py            (full, 4-8 min on 2 cores)
      /tmp/venv/bin/python benchmarks/bench_exudyn_peer.py --quick    (slow runs shortened, times scaled)
A last section times both Exudyn elements with full Newton instead of Exudyn's default modified Newton.
Timings are wall times (time.perf_counter) and process CPU times of the time integration only (the
static pre-solve and model build are reported separately); fast cases are the best of 3.  Shared
machines are noisy: compare the ratios printed by one run, not absolute numbers across runs.
"""
from __future__ import annotations

import argparse
import datetime
import os
import platform
import sys
import time
import warnings
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import brentq

# ---- Table 1 tube and the section-3 cantilever
RADIUS = 9.53e-3            # m, mid-wall radius R
THICKNESS = 2.03e-4         # m, wall h
YOUNGS_MODULUS = 152.18e9   # Pa
POISSON_RATIO = 0.3
DENSITY = 8026.0            # kg/m3
LENGTH = 7.5                # m
TIP_MASS = 1.5              # kg
TIP_DEFLECTION = 0.01       # m, initial static tip deflection in z (the amplitude)
AREA = 2.0 * np.pi * RADIUS * THICKNESS          # m2, thin wall (the brief's A)
SECOND_MOMENT = np.pi * RADIUS**3 * THICKNESS    # m4, thin wall (the brief's I)
ELEMENTS = 10
T_END = 30.0                # s
SPECTRAL_RADIUS = 0.8       # generalized-alpha rho_inf, the same for all codes

# ---- benchmark settings
OUTPUT_INTERVAL = 0.05      # s, tip samples for the error; 210 per first period (10.5 s), so the max is seen
ACCURACY_TARGET = 0.01      # max tip error / amplitude for "equal accuracy" (the brief's 1 %)
N_MODES = 40                # closed-form modes; the tip series is converged to ~1e-14 m by then
FAST_CASE_WALL = 3.0        # s; runs faster than this are repeated and the best of 3 is kept
REPEATS = 3
QUICK_WINDOW = 3.0          # s of simulated time for shortened runs (--quick); times are scaled by T/window
STEP_LADDER = (1e-3, 2e-3, 5e-3, 1e-2, 2.5e-2, 5e-2, 0.1, 0.2, 0.5)  # s; each divides or is a multiple of 0.05
EXUDYN_REFERENCE_STEP = 1e-4  # s, converged reference of the Exudyn families (time error ~ 1e-6 of amplitude)
# boomsim costs ~1 ms per step, so dt = 1e-4 (300 000 steps, ~5 min) would take half the budget: its own
# reference is its finest full-length run (dt = 1e-3), whose time error is estimated by Richardson
# extrapolation from the 1e-2 run (printed; ~1e-6 of the amplitude, far below the 1 % target).
BOOMSIM_LADDER = (1e-3, 1e-2, 2.5e-2, 5e-2, 0.1, 0.2, 0.5)
# Both ANCF beams have linear r_y, r_z, i.e. piecewise-constant curvature: a tip-loaded cantilever is
# 1/(4 n^2) too stiff (0.25 % at n = 10), so neither reaches 1 % over 30 s against the closed form at 10
# elements (first-mode phase error ~ 17.9 rad * 0.12 %); finer meshes are run at the coarser steps.
REFINED_MESHES = {"beam": (20, 40), "boomsim": (20,), "boomsim-cl": ()}
BOOMSIM_CODES = {"boomsim": "continuum", "boomsim-cl": "centreline"}    # code name -> boom.bending_strain
REFINED_MIN_STEP = {"beam": 1e-2, "boomsim": 2.5e-2}   # s, finest step run on the refined meshes
# Exudyn's default Newton goal (relative 1e-8, absolute 1e-10) is below the round-off floor of this model
# (residual ~1e-8 N, from EA = 1.9e6 N times round-off, against a 6e-3 N tip force): the solver stalls in the
# first step.  An absolute 1e-8 still stalls at dt = 1e-4 (t = 2.22 s); 1e-7 converges at every step tried,
# and moves the dt = 1e-3 tip history by < 1e-6 of the amplitude against 1e-8 (measured, both elements).
EXUDYN_NEWTON_RTOL = 1e-6
EXUDYN_NEWTON_ATOL = 1e-7
# boomsim: hub_radius = 0 puts the root on the axis of the clamped hub (held at its reference placement)
BOOMSIM_HUB_RADIUS = 0.0


# =====================================================================================================
# Closed-form reference (Euler-Bernoulli cantilever with a tip mass)
# =====================================================================================================
def frequency_equation(bL, mu):
    """Cantilever-with-tip-mass frequency equation divided by cosh(bL) (bounded for large bL)."""
    c, s = np.cos(bL), np.sin(bL)
    return 1.0 / np.cosh(bL) + c + mu * bL * (c * np.tanh(bL) - s)


def frequency_parameters(n_modes=N_MODES, EI=YOUNGS_MODULUS * SECOND_MOMENT, rhoA=DENSITY * AREA):
    """First n_modes roots beta_i L of the frequency equation and omega_i [rad/s]."""
    mu = TIP_MASS / (rhoA * LENGTH)
    grid = np.linspace(1e-3, np.pi * (n_modes + 2), 200 * (n_modes + 2))
    f = frequency_equation(grid, mu)
    idx = np.flatnonzero(np.sign(f[:-1]) != np.sign(f[1:]))[:n_modes]
    bL = np.array([brentq(frequency_equation, grid[i], grid[i + 1], args=(mu,), xtol=1e-14) for i in idx])
    return bL, (bL / LENGTH) ** 2 * np.sqrt(EI / rhoA)


def mode_shape(bL, x):
    """phi = cosh bx - cos bx - sigma (sinh bx - sin bx), sigma = (cosh bL + cos bL)/(sinh bL + sin bL).

    Written with exponentials scaled by exp(-bL) so that high modes do not cancel catastrophically:
    cosh bx - sigma sinh bx = (1 - sigma)/2 e^{bx} + (1 + sigma)/2 e^{-bx}, and
    1 - sigma = 2 e^{-bL} (sin bL - cos bL - e^{-bL}) / (1 - e^{-2bL} + 2 e^{-bL} sin bL).
    """
    b = bL / LENGTH
    em = np.exp(-bL)
    den = 1.0 - em**2 + 2.0 * em * np.sin(bL)
    num = np.sin(bL) - np.cos(bL) - em
    sigma = 1.0 - 2.0 * em * num / den
    bx = b * np.asarray(x)
    return num / den * np.exp(bx - bL) + 0.5 * (1.0 + sigma) * np.exp(-bx) - np.cos(bx) + sigma * np.sin(bx)


class ModalReference:
    """Tip history w(L, t) = sum_i a_i phi_i(L) cos(omega_i t) of the linear Euler-Bernoulli cantilever.

    Initial shape w0(x) = delta x^2 (3L - x) / (2 L^3) (static tip load), at rest.  The modal coordinates
    a_i = (int rho A phi_i w0 dx + m_tip phi_i(L) delta) / (int rho A phi_i^2 dx + m_tip phi_i(L)^2) follow
    from the orthogonality of the modes under the mass with the tip point mass; the integrals use
    composite Gauss-Legendre quadrature (400 x 64 points, exact to round-off for these smooth functions).
    """

    def __init__(self, EI=YOUNGS_MODULUS * SECOND_MOMENT, rhoA=DENSITY * AREA, n_modes=N_MODES):
        self.bL, self.omega = frequency_parameters(n_modes, EI, rhoA)
        xg, wg = np.polynomial.legendre.leggauss(64)
        edges = np.linspace(0.0, LENGTH, 401)
        half = 0.5 * np.diff(edges)
        X = (half[:, None] * xg + 0.5 * (edges[1:] + edges[:-1])[:, None]).ravel()
        W = (half[:, None] * wg).ravel()
        w0 = TIP_DEFLECTION * X**2 * (3.0 * LENGTH - X) / (2.0 * LENGTH**3)
        amps = []
        for bL in self.bL:
            p, pL = mode_shape(bL, X), mode_shape(bL, LENGTH)
            mass = rhoA * np.sum(W * p * p) + TIP_MASS * pL**2
            amps.append((rhoA * np.sum(W * p * w0) + TIP_MASS * pL * TIP_DEFLECTION) / mass * pL)
        self.tip_amplitudes = np.array(amps)       # a_i phi_i(L) [m]

    def __call__(self, t):
        t = np.asarray(t, dtype=float)
        return np.cos(np.multiply.outer(t, self.omega)) @ self.tip_amplitudes


# =====================================================================================================
# Runs
# =====================================================================================================
@dataclass
class Run:
    """One simulated tip history and its cost."""

    code: str
    elements: int
    dt: float
    t_end: float
    t: np.ndarray = field(repr=False)
    z: np.ndarray = field(repr=False)
    wall: float                 # s, time integration only (best of the repeats)
    cpu: float                  # s, process CPU time of the same run
    setup: float                # s, build + static pre-solve + initial state
    steps: int
    newton: int = -1            # Newton iterations (all steps)
    jacobians: int = -1         # Jacobian evaluations (Exudyn); rejected steps (boomsim)
    repeats: int = 1
    note: str = ""
    is_reference: bool = False  # this run is its family's own reference
    err_own: float = np.nan     # max |z - z_own_ref| / amplitude
    err_exact: float = np.nan   # max |z - z_closed_form| / amplitude

    @property
    def scale(self):
        """Factor from the simulated window to the full T_END."""
        return T_END / self.t_end


def _output_interval(dt):
    return max(dt, OUTPUT_INTERVAL)


def _timed(fn, repeat):
    """Call fn() -> (result, wall, cpu); repeat when fast and keep the best wall time."""
    best = fn()
    n = 1
    if repeat and best[1] < FAST_CASE_WALL:
        for _ in range(REPEATS - 1):
            r = fn()
            n += 1
            if r[1] < best[1]:
                best = r
    return best, n


# ---- Exudyn --------------------------------------------------------------------------------------------
def exudyn_run_once(element, n_el, dt, t_end, modified_newton=True):
    """Build the Exudyn model, pre-solve the 1 cm static shape, release it and integrate to t_end.

    Returns ((t, z, setup, steps, newton_iterations, jacobians), wall, cpu).
    """
    import exudyn as exu
    from exudyn.itemInterface import (CoordinateConstraint, LoadForceVector, MarkerNodeCoordinate,
                                      MarkerNodePosition, NodePointGround, NodePointSlope1, NodePointSlope23,
                                      ObjectANCFBeam, ObjectANCFCable, ObjectMassPoint, SensorNode)

    t_setup = time.perf_counter()
    SC = exu.SystemContainer()
    mbs = SC.AddSystem()
    le = LENGTH / n_el
    ground = mbs.AddNode(NodePointGround(referenceCoordinates=[0.0, 0.0, 0.0]))
    m_ground = mbs.AddMarker(MarkerNodeCoordinate(nodeNumber=ground, coordinate=0))
    nodes = []
    if element == "cable":
        for k in range(n_el + 1):
            nodes.append(mbs.AddNode(NodePointSlope1(referenceCoordinates=[k * le, 0, 0, 1, 0, 0])))
        for k in range(n_el):
            mbs.AddObject(ObjectANCFCable(nodeNumbers=[nodes[k], nodes[k + 1]], length=le,
                                          massPerLength=DENSITY * AREA,
                                          bendingStiffness=YOUNGS_MODULUS * SECOND_MOMENT,
                                          axialStiffness=YOUNGS_MODULUS * AREA))
        clamped = 6      # position and axial slope of the root node
    else:
        G = YOUNGS_MODULUS / (2.0 * (1.0 + POISSON_RATIO))
        J = 2.0 * SECOND_MOMENT      # polar moment = Bredt torsion constant 2 pi R^3 h of the closed tube
        section = exu.BeamSection()
        # [EA, GA_y, GA_z, GJ, EI_y, EI_z]; no shear correction factor (the boomsim element has none either)
        section.stiffnessMatrix = np.diag([YOUNGS_MODULUS * AREA, G * AREA, G * AREA, G * J,
                                           YOUNGS_MODULUS * SECOND_MOMENT, YOUNGS_MODULUS * SECOND_MOMENT])
        section.inertia = DENSITY * np.diag([J, SECOND_MOMENT, SECOND_MOMENT])
        section.massPerLength = DENSITY * AREA
        for k in range(n_el + 1):
            nodes.append(mbs.AddNode(NodePointSlope23(referenceCoordinates=[k * le, 0, 0, 0, 1, 0, 0, 0, 1])))
        for k in range(n_el):
            mbs.AddObject(ObjectANCFBeam(nodeNumbers=[nodes[k], nodes[k + 1]], length=le, sectionData=section))
        clamped = 9      # position and both cross-section slopes of the root node
    for i in range(clamped):
        m = mbs.AddMarker(MarkerNodeCoordinate(nodeNumber=nodes[0], coordinate=i))
        mbs.AddObject(CoordinateConstraint(markerNumbers=[m_ground, m]))
    mbs.AddObject(ObjectMassPoint(mass=TIP_MASS, nodeNumber=nodes[-1]))
    m_tip = mbs.AddMarker(MarkerNodePosition(nodeNumber=nodes[-1]))
    force = 3.0 * YOUNGS_MODULUS * SECOND_MOMENT * TIP_DEFLECTION / LENGTH**3     # linear estimate [N]
    load = mbs.AddLoad(LoadForceVector(markerNumber=m_tip, loadVector=[0.0, 0.0, force]))
    sensor = mbs.AddSensor(SensorNode(nodeNumber=nodes[-1], outputVariableType=exu.OutputVariableType.Displacement,
                                      storeInternal=True, writeToFile=False))
    mbs.Assemble()

    ss = exu.SimulationSettings()
    ss.solution.file.write = False
    ss.solution.sensors.writePeriod = _output_interval(dt)
    ss.timeIntegration.verboseMode = 0
    ss.staticSolver.verboseMode = 0
    ss.timeIntegration.numberOfSteps = int(round(t_end / dt))
    ss.timeIntegration.endTime = t_end
    ss.timeIntegration.generalizedAlpha.spectralRadius = SPECTRAL_RADIUS
    ss.timeIntegration.adaptiveStep = False
    ss.timeIntegration.newton.relativeTolerance = EXUDYN_NEWTON_RTOL
    ss.timeIntegration.newton.absoluteTolerance = EXUDYN_NEWTON_ATOL
    ss.timeIntegration.newton.useModifiedNewton = modified_newton   # Exudyn's default is True

    exu.SetWriteToConsole(False)      # ObjectANCFBeam warns about its singular mass matrix (see README)
    try:
        uz = 0.0
        for _ in range(4):            # secant on the (almost linear) force-deflection map
            mbs.SolveStatic(ss)
            uz = mbs.GetNodeOutput(nodes[-1], exu.OutputVariableType.Displacement)[2]
            if abs(uz - TIP_DEFLECTION) < 1e-12 * TIP_DEFLECTION:
                break
            force *= TIP_DEFLECTION / uz
            mbs.SetLoadParameter(load, "loadVector", [0.0, 0.0, force])
        q0 = mbs.systemData.GetODE2Coordinates()
        mbs.systemData.SetODE2Coordinates(q0, configuration=exu.ConfigurationType.Initial)
        mbs.SetLoadParameter(load, "loadVector", [0.0, 0.0, 0.0])
        setup = time.perf_counter() - t_setup
        w0, c0 = time.perf_counter(), time.process_time()
        mbs.SolveDynamic(ss)
        wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    finally:
        exu.SetWriteToConsole(True)
    data = mbs.GetSensorStoredData(sensor)
    it = mbs.sys["dynamicSolver"].it
    return ((data[:, 0].copy(), data[:, 3].copy(), setup, int(it.currentStepIndex) - 1, int(it.newtonStepsCount),
             int(it.newtonJacobiCount)), wall, cpu)


def exudyn_mass_rank(element, n_el=ELEMENTS):
    """(rank, size) of the unconstrained Exudyn mass matrix: ObjectANCFBeam's is rank-deficient (README)."""
    import exudyn as exu
    from exudyn.itemInterface import NodePointSlope1, NodePointSlope23, ObjectANCFBeam, ObjectANCFCable
    SC = exu.SystemContainer()
    mbs = SC.AddSystem()
    le = LENGTH / n_el
    if element == "cable":
        nodes = [mbs.AddNode(NodePointSlope1(referenceCoordinates=[k * le, 0, 0, 1, 0, 0])) for k in range(n_el + 1)]
        for k in range(n_el):
            mbs.AddObject(ObjectANCFCable(nodeNumbers=[nodes[k], nodes[k + 1]], length=le, massPerLength=DENSITY * AREA,
                                          bendingStiffness=YOUNGS_MODULUS * SECOND_MOMENT,
                                          axialStiffness=YOUNGS_MODULUS * AREA))
    else:
        section = exu.BeamSection()
        section.inertia = DENSITY * np.diag([2.0 * SECOND_MOMENT, SECOND_MOMENT, SECOND_MOMENT])
        section.massPerLength = DENSITY * AREA
        section.stiffnessMatrix = np.eye(6)
        nodes = [mbs.AddNode(NodePointSlope23(referenceCoordinates=[k * le, 0, 0, 0, 1, 0, 0, 0, 1]))
                 for k in range(n_el + 1)]
        for k in range(n_el):
            mbs.AddObject(ObjectANCFBeam(nodeNumbers=[nodes[k], nodes[k + 1]], length=le, sectionData=section))
    mbs.Assemble()
    M = np.asarray(exu.solver.ComputeLinearizedSystem(mbs, exu.SimulationSettings())[0])
    ev = np.linalg.eigvalsh(0.5 * (M + M.T))
    return int(np.sum(ev > 1e-10 * ev.max())), M.shape[0]


# ---- boomsim ---------------------------------------------------------------------------------------------
_BOOMSIM_OUTPUT_COST = []    # s per outputs() call, for the report


def boomsim_run_once(n_el, dt, t_end, bending_strain="continuum"):
    """boomsim's structural kernel on the same case; ((t, z, setup, steps, newton_iterations, rejected), wall, cpu).

    bending_strain: "continuum" (the paper's strain, code name "boomsim") or "centreline" ("boomsim-cl")."""
    from fmus.structural.assembly import BoomStructure, StructuralConfig, StructuralInputs

    t_setup = time.perf_counter()
    config = StructuralConfig(elements=n_el, initial_length=LENGTH, deployment=False, hub="clamped",
                              hub_radius=BOOMSIM_HUB_RADIUS, tip_mass=TIP_MASS, initial_tip_deflection=TIP_DEFLECTION,
                              thermal_loads=False, spin_rate=0.0, time_step=dt, step_tolerance=0.0,
                              spectral_radius=SPECTRAL_RADIUS, bending_strain=bending_strain,
                              radius=RADIUS, thickness=THICKNESS, youngs_modulus=YOUNGS_MODULUS,
                              poisson_ratio=POISSON_RATIO, density=DENSITY)
    model = BoomStructure(config)
    state = model.initial_state()
    n = n_el + 1
    inputs = StructuralInputs(T0=np.full(n, 290.0), T1=np.zeros(n), T2=np.zeros(n))
    setup = time.perf_counter() - t_setup
    out = _output_interval(dt)
    n_out = int(round(t_end / out))
    t = out * np.arange(n_out + 1)
    z = np.empty(n_out + 1)
    z[0] = model.outputs(state)["tip_deflection_z"]
    steps = newton = rejected = 0
    wall = cpu = out_wall = 0.0
    for k in range(1, n_out + 1):
        # only advance() is timed: outputs() evaluates every output (energies, constraint residual, ...) at
        # ~4 ms a call, which would be charged to the integrator at the coarse steps (one call per step)
        w0, c0 = time.perf_counter(), time.process_time()
        state = model.advance(state, t[k], inputs)
        wall += time.perf_counter() - w0
        cpu += time.process_time() - c0
        steps += state.steps
        newton += state.newton_iterations
        rejected += state.rejected_steps
        w0 = time.perf_counter()
        z[k] = model.outputs(state)["tip_deflection_z"]
        out_wall += time.perf_counter() - w0
    _BOOMSIM_OUTPUT_COST.append(out_wall / n_out)
    return (t, z, setup, steps, newton, rejected), wall, cpu


def make_run(code, n_el, dt, t_end, repeat=True, note=""):
    """Run one case (best of REPEATS if fast) and wrap it in a Run."""
    if code in BOOMSIM_CODES:
        fn = lambda: boomsim_run_once(n_el, dt, t_end, BOOMSIM_CODES[code])   # noqa: E731
    else:
        fn = lambda: exudyn_run_once(code, n_el, dt, t_end)     # noqa: E731
    try:
        ((t, z, setup, steps, newton, jac), wall, cpu), n = _timed(fn, repeat)
    except Exception as exc:    # a failed solve is a result too: report it, keep benchmarking
        print(f"  {code:8s} n={n_el:3d} dt={dt:<7g} FAILED: {type(exc).__name__}: {exc}", flush=True)
        return None
    r = Run(code, n_el, dt, t_end, t, z, wall, cpu, setup, steps, newton, jac, n, note)
    print(f"  {code:8s} n={n_el:3d} dt={dt:<7g} T={t_end:g} s  wall={wall:8.3f} s  cpu={cpu:8.3f} s"
          f"  ({n}x, setup {setup:.3f} s)", flush=True)
    return r


def max_error(run, reference):
    """max_k |z(t_k) - z_ref(t_k)| / amplitude; reference is a callable or a Run sampled on a finer grid."""
    if isinstance(reference, Run):
        zr = np.interp(run.t, reference.t, reference.z)
        if run.t[-1] > reference.t[-1] + 1e-9:
            return np.nan
    else:
        zr = reference(run.t)
    return float(np.max(np.abs(run.z - zr)) / TIP_DEFLECTION)


# =====================================================================================================
# Report
# =====================================================================================================
def period_error(run, T1):
    """First-mode period from the tip zero crossings (linear interpolation), relative to T1; nan if < 3."""
    z, t = run.z, run.t
    i = np.flatnonzero(np.sign(z[:-1]) != np.sign(z[1:]))
    if i.size < 3:
        return np.nan
    tc = t[i] - z[i] * (t[i + 1] - t[i]) / (z[i + 1] - z[i])
    return float(2.0 * (tc[-1] - tc[0]) / (tc.size - 1) / T1 - 1.0)


def fmt_e(x, spec=".2e"):
    return "n/a" if not np.isfinite(x) else format(x, spec)


def print_table(runs, T1):
    print("| code | elements | dt [s] | simulated [s] | steps | Newton it. | Jacobians / rejected | wall [s] | cpu [s] "
          "| wall, 30 s [s] | err vs own ref | err vs closed form | period - T_1 (rel.) |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r in runs:
        scaled = r.wall * r.scale
        tag = "" if r.scale == 1.0 else " (scaled)"
        print(f"| {r.code} | {r.elements} | {r.dt:g} | {r.t_end:g} | {r.steps} | {r.newton} | {r.jacobians} "
              f"| {r.wall:.3f} | {r.cpu:.3f} | {scaled:.3f}{tag} | {'(own ref)' if r.is_reference else fmt_e(r.err_own)} "
              f"| {fmt_e(r.err_exact)} "
              f"| {fmt_e(period_error(r, T1), '+.2e')} |")


def cheapest(runs, attr, code, elements=None):
    """Cheapest run of a code meeting the target, counting per mesh only the steps up to the first failure.

    Walking each mesh's ladder from the finest step up and stopping at the first step that misses the
    target keeps out a coarse step whose errors happen to cancel (a time-step phase lag against a
    spatial phase lead), which would not be "equal accuracy" at any other end time.  Only the runs over
    the code's longest simulated window count (in --quick the boomsim runs shortened to 3 s do not).
    """
    ok = []
    mine = [r for r in runs if r.code == code and (elements is None or r.elements == elements)]
    if not mine:
        return None
    longest = max(r.t_end for r in mine)
    mine = [r for r in mine if r.t_end == longest]
    for n_el in sorted({r.elements for r in mine}):
        for r in sorted((r for r in mine if r.elements == n_el), key=lambda r: r.dt):
            if r.is_reference and attr == "err_own":
                continue
            e = getattr(r, attr)
            if not (np.isfinite(e) and e < ACCURACY_TARGET):
                break
            ok.append(r)
    return min(ok, key=lambda r: r.wall * r.scale) if ok else None


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0],
                                epilog="example: /tmp/venv/bin/python benchmarks/bench_exudyn_peer.py --quick")
    p.add_argument("--quick", action="store_true",
                   help=f"shorten the slow runs (all ObjectANCFBeam runs with its reference, boomsim at dt < 1e-2) to "
                        f"{QUICK_WINDOW:g} s of simulated time and scale their times by {T_END:g}/{QUICK_WINDOW:g}")
    p.add_argument("--skip-boomsim", action="store_true", help="Exudyn side only")
    args = p.parse_args(argv)
    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    warnings.simplefilter("ignore", DeprecationWarning)
    import exudyn as exu

    print("# Exudyn peer benchmark: Table-1 cantilever free vibration (10 elements, 1.5 kg tip mass, 1 cm, 30 s)")
    print(f"date {datetime.datetime.now().isoformat(timespec='seconds')}, nproc {os.cpu_count()}, "
          f"{platform.processor() or platform.machine()}, python {platform.python_version()}, "
          f"numpy {np.__version__}, exudyn {exu.__version__}, load average {os.getloadavg()[0]:.2f}")
    print(f"mode: {'QUICK (slow runs over ' + str(QUICK_WINDOW) + ' s, times scaled)' if args.quick else 'full'}")

    # ---- common reference
    ref = ModalReference()
    mu = TIP_MASS / (DENSITY * AREA * LENGTH)
    print("\n## Closed form (Euler-Bernoulli, thin-wall A and I)")
    print(f"mu = m_tip/(rho A L) = {mu:.6f}; beta_1 L = {ref.bL[0]:.8f}; omega_1 = {ref.omega[0]:.8f} rad/s; "
          f"T_1 = {2 * np.pi / ref.omega[0]:.6f} s")
    print(f"omega_2..4 = {', '.join(f'{w:.4f}' for w in ref.omega[1:4])} rad/s; tip modal amplitudes / delta: "
          f"{', '.join(f'{a / TIP_DEFLECTION:.3e}' for a in ref.tip_amplitudes[:4])}; "
          f"sum - 1 = {ref.tip_amplitudes.sum() / TIP_DEFLECTION - 1:.1e}")
    I_annulus = SECOND_MOMENT * (1.0 + THICKNESS**2 / (4.0 * RADIUS**2))
    d_omega = np.sqrt(I_annulus / SECOND_MOMENT) - 1.0
    print(f"note: boomsim's TubeSection uses the exact annulus I = pi R^3 h (1 + h^2/4R^2): omega_1 higher by "
          f"{d_omega:.2e}, i.e. a phase drift of {d_omega * ref.omega[0] * T_END:.1e} rad "
          f"(~{d_omega * ref.omega[0] * T_END:.1e} of the amplitude) by 30 s against this closed form")
    for element in ("cable", "beam"):
        rank, size = exudyn_mass_rank(element)
        print(f"Exudyn {element} (10 elements, unconstrained) mass matrix rank {rank} of {size}")

    quick = args.quick
    window = QUICK_WINDOW if quick else T_END
    runs = []
    print("\n## Runs (integration only; best of 3 when faster than 3 s)")
    # ---- Exudyn cable
    cable_ref = make_run("cable", ELEMENTS, EXUDYN_REFERENCE_STEP, T_END, repeat=False)
    for dt in STEP_LADDER:
        r = make_run("cable", ELEMENTS, dt, T_END)
        if r:
            runs.append(r)
    # ---- Exudyn beam (all runs shortened in quick mode)
    beam_ref = make_run("beam", ELEMENTS, EXUDYN_REFERENCE_STEP, window, repeat=False)
    for n_el in (ELEMENTS,) + REFINED_MESHES["beam"]:
        for dt in STEP_LADDER:
            if n_el == ELEMENTS or dt >= REFINED_MIN_STEP["beam"]:
                r = make_run("beam", n_el, dt, window)
                if r:
                    runs.append(r)
    # ---- boomsim, with the paper's bending strain and with the centreline one
    boom_refs = {}
    if not args.skip_boomsim:
        from fmus.structural.assembly import StructuralConfig
        print(f"  boomsim StructuralConfig defaults used as-is: root_joint={getattr(StructuralConfig, 'root_joint', 'n/a')!r}, "
              f"newton_tolerance={StructuralConfig.newton_tolerance:g}; hub='clamped', hub_radius={BOOMSIM_HUB_RADIUS:g}; "
              f"codes {', '.join(f'{c} = bending_strain {b!r}' for c, b in BOOMSIM_CODES.items())}")
        for code in BOOMSIM_CODES:
            for n_el in (ELEMENTS,) + REFINED_MESHES[code]:
                for dt in BOOMSIM_LADDER:
                    if n_el == ELEMENTS or dt >= REFINED_MIN_STEP["boomsim"]:
                        r = make_run(code, n_el, dt, window if (quick and dt < 1e-2) else T_END)
                        if r:
                            runs.append(r)
            full = [r for r in runs if r.code == code and r.t_end == T_END and r.elements == ELEMENTS]
            if full:
                boom_refs[code] = min(full, key=lambda r: r.dt)
                boom_refs[code].is_reference = True

    # ---- errors
    for r in runs:
        r.err_exact = max_error(r, ref)
        own = {"cable": cable_ref, "beam": beam_ref, **boom_refs}.get(r.code) if r.elements == ELEMENTS else None
        if own is not None and own is not r:
            r.err_own = max_error(r, own)
    print("\n## Work-precision (error = max |z - z_ref| / 1 cm at 0.05 s samples over the simulated window)")
    print_table(runs, 2.0 * np.pi / ref.omega[0])
    for name, rr in (("cable", cable_ref), ("beam", beam_ref)):
        if rr is not None:
            print(f"own reference {name}: dt={rr.dt:g} s over {rr.t_end:g} s, wall {rr.wall:.2f} s; "
                  f"its error vs closed form {fmt_e(max_error(rr, ref))}")
    for code, boom_ref in boom_refs.items():
        coarse = [r for r in runs if r.code == code and r.t_end == T_END and r.elements == ELEMENTS
                  and np.isclose(r.dt, 10 * boom_ref.dt)]
        print(f"own reference {code}: its finest full-length run, dt={boom_ref.dt:g} s (dt = 1e-4 would take "
              f"~{boom_ref.wall * boom_ref.dt / 1e-4:.0f} s)", end="")
        # second order: e(h) ~ |z(10 h) - z(h)| / (10^2 - 1)
        print(f"; Richardson estimate of its own time error |z({10 * boom_ref.dt:g}) - z({boom_ref.dt:g})|/99 = "
              f"{coarse[0].err_own / 99:.1e}" if coarse else "")
    for code in ("cable", "beam", *BOOMSIM_CODES):
        pts = [(r.dt, r.err_own) for r in runs if r.code == code and r.elements == ELEMENTS and r.dt <= 2.5e-2
               and r.t_end == T_END and np.isfinite(r.err_own) and r.err_own > 0]
        if len(pts) >= 2:
            d, e = np.log(np.array(pts)).T
            print(f"observed time order of {code} (error vs own reference, dt <= 2.5e-2 s): "
                  f"{np.polyfit(d, e, 1)[0]:.2f}")
    if _BOOMSIM_OUTPUT_COST:
        print(f"note: boomsim wall/cpu time only the advance() calls; its outputs() took "
              f"{1e3 * np.median(_BOOMSIM_OUTPUT_COST):.1f} ms per call (median), not counted")
    if quick:
        print(f"QUICK: ObjectANCFBeam runs (and boomsim at dt < 1e-2) cover {QUICK_WINDOW:g} s only; their errors "
              f"are over that window (the phase error grows ~linearly in time) and 'wall, 30 s' is scaled")

    # ---- equal accuracy
    print(f"\n## Equal accuracy (cheapest run with max error < {ACCURACY_TARGET:.0%} of the amplitude)")
    print("| criterion | code | elements | dt [s] | wall, 30 s [s] | cpu, 30 s [s] | error |")
    print("|---|---|---:|---:|---:|---:|---:|")
    picks = {}
    for attr, label in (("err_exact", "vs closed form"), ("err_own", "vs own reference (10 el.)")):
        for code in (*BOOMSIM_CODES, "cable", "beam"):
            r = cheapest(runs, attr, code, None if attr == "err_exact" else ELEMENTS)
            picks[(attr, code)] = r
            if r is None:
                print(f"| {label} | {code} | - | - | not reached | - | - |")
            else:
                print(f"| {label} | {code} | {r.elements} | {r.dt:g} | {r.wall * r.scale:.3f} "
                      f"| {r.cpu * r.scale:.3f} | {getattr(r, attr):.2e} |")
    print("\n## Ratios (boomsim / peer; < 1 means boomsim is faster)")
    for code in BOOMSIM_CODES:
        for attr, label in (("err_exact", "equal accuracy vs closed form"), ("err_own", "equal accuracy vs own ref")):
            b = picks.get((attr, code))
            for peer in ("cable", "beam"):
                o = picks.get((attr, peer))
                if b and o:
                    print(f"- {label}: {code}/{peer} wall {b.wall * b.scale / (o.wall * o.scale):.3g}, "
                          f"cpu {b.cpu * b.scale / (o.cpu * o.scale):.3g}")
    at = {c: next((r for r in runs if r.code == c and r.elements == ELEMENTS and r.dt == 1e-3), None)
          for c in (*BOOMSIM_CODES, "cable", "beam")}
    for code in BOOMSIM_CODES:
        for peer in ("cable", "beam"):
            if at[code] and at[peer]:
                b, o = at[code], at[peer]
                print(f"- same step dt = 1e-3 s, 10 elements: {code}/{peer} wall "
                      f"{b.wall * b.scale / (o.wall * o.scale):.3g}, cpu {b.cpu * b.scale / (o.cpu * o.scale):.3g}")
    print(f"\n## Exudyn with full Newton (useModifiedNewton = False), dt = 1e-3 s, 10 elements, "
          f"{QUICK_WINDOW:g} s scaled to {T_END:g} s")
    print("(the default modified Newton above keeps one Jacobian for the whole run; this is the other setting)")
    for element in ("cable", "beam"):
        (res, wall, cpu) = exudyn_run_once(element, ELEMENTS, 1e-3, QUICK_WINDOW, modified_newton=False)
        print(f"- {element}: wall {wall * T_END / QUICK_WINDOW:.2f} s, cpu {cpu * T_END / QUICK_WINDOW:.2f} s "
              f"({res[4]} Newton iterations, {res[5]} Jacobians in {QUICK_WINDOW:g} s)")


if __name__ == "__main__":
    main()
