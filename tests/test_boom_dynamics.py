"""Dynamic verification of the assembled structural model (hub + deploying ANCF boom + tip mass, Eq. 31).

What is checked, each against a closed form or an independent computation named in the test:
  * generalized-alpha is second order in the step on the full boom (clamped and free spinning hub);
  * over 100 s of a free hub spinning at 3 rpm the constraints stay at round-off, linear momentum is
    conserved to the Newton tolerance and angular momentum to 1e-8 after an O(h^2) start-up offset;
  * the paper's section-4 hard start (0.1 m of 1 cm elements on a 500 kg hub) deploys to 7.5 m and the
    hub's spin rate follows the rigid-body angular-momentum balance, including the momentum that the
    deployed material brings in at the root;
  * a straight boom deploying rigidly stays straight and strain-free (no spurious moving-mesh forces), and
    under a programme acceleration carries exactly the quasi-static axial compression;
  * a uniform perturbation temperature T1 bends the clamped tube into the thermal arc.
Longer studies (time-step sweeps, wall times) are in benchmarks/bench_structure.py; the measured tables are
in docs/structural_verification.md.
"""
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from fmus.structural.assembly import BoomStructure, StructuralConfig, StructuralInputs

SPIN_3RPM = 3.0 * 2.0 * np.pi / 60.0        # paper section 4 [rad/s]
T_REF = 290.0                               # reference (initial) temperature [K]


def neutral_inputs(n, T1=0.0):
    """Inputs at the reference temperature, optionally with a uniform T1 [K]; no loads."""
    return StructuralInputs(T0=np.full(n + 1, T_REF), T1=np.full(n + 1, float(T1)), T2=np.zeros(n + 1))


def spin_rate(model, state):
    """Hub spin rate about Z [rad/s] from its natural coordinates: u_dot = Omega x u, so Omega_z = (u x u_dot)_z."""
    qh, qh_dot = model.hub_coordinates(state)
    return float(np.cross(qh[6:9], qh_dot[6:9])[2])


# ---------------------------------------------------------------------------------------------------------------
# 1. order of the time integration
ORDER_STEPS = (0.02, 0.01, 0.005, 0.0025)   # [s]; self-convergence: differences of successive halvings
ORDER_WINDOW = 2.0                          # [s], ~4 periods of the tip-mass mode
ORDER_OUTPUT = 0.02                         # [s], common output grid of all step sizes


def _order_history(hub, time_step):
    """Tip deflection z, tip velocity and hub attitude on the output grid, 1 m tube with a 1.5 kg tip mass."""
    cfg = StructuralConfig(elements=4, initial_length=1.0, tip_mass=1.5, initial_tip_deflection=0.01,
                           deployment=False, hub=hub, spin_rate=SPIN_3RPM if hub == "free" else 0.0,
                           thermal_loads=False, time_step=time_step, step_tolerance=0.0)   # fixed steps: order in h
    model = BoomStructure(cfg)
    state = model.initial_state()
    inputs = neutral_inputs(cfg.elements)
    z, v, att = [], [], []
    for t in np.arange(ORDER_OUTPUT, ORDER_WINDOW + 1e-9, ORDER_OUTPUT):
        state = model.advance(state, t, inputs)
        out = model.outputs(state)
        z.append(out["tip_deflection_z"])
        v.append(state.alpha.v[model.tip_slice].copy())
        att.append(out["hub_attitude_angle"])
    return np.array(z), np.array(v), np.array(att)


@pytest.mark.parametrize("hub", ["clamped", "free"])
def test_generalized_alpha_is_second_order_on_the_boom(hub):
    """Fixed 1 m Table-1 tube, 4 elements, 1.5 kg tip mass, 10 mm initial tip deflection, free vibration for
    2 s (clamped hub; or free 500 kg hub spinning at 3 rpm), rho_inf = 0.8, dt = 0.02 ... 0.0025 s.
    Expected: generalized-alpha is second order in q and v (Arnold & Bruls 2007; GeneralizedAlpha.order), so
    the differences d(h) = max_t |x_h - x_h/2| fall as h^2 (self-convergence: no reference needed, since
    x_h - x_h/2 = C h^2 (1 - 1/4) + O(h^3)).  Fitted slope of log d against log h within 2 +- 0.2 (the
    style guide's tolerance) for the tip deflection, the tip velocity and (free hub) the attitude angle.
    Measured: clamped 1.99 / 1.99 (tip z / tip velocity), free 1.99 / 1.98 / 1.99.
    The case is chosen smooth: with mu = m_tip / (rho A L) = 15 the initial tip-load shape is nearly the
    first mode (13 rad/s, omega h <= 0.26), the next bending mode (~450 rad/s) is barely excited.  The full
    coordinate vector is not in the asymptotic range: the cross-section gradients carry stiff modes
    (omega h >> 1) that generalized-alpha damps instead of resolving (their velocities do not converge)."""
    runs = [_order_history(hub, h) for h in ORDER_STEPS]
    quantities = {"tip z": 0, "tip velocity": 1} | ({"attitude": 2} if hub == "free" else {})
    h = np.array(ORDER_STEPS[:-1])
    for name, k in quantities.items():
        d = np.array([np.max(np.abs(a[k] - b[k])) for a, b in zip(runs[:-1], runs[1:])])
        slope = np.polyfit(np.log(h), np.log(d), 1)[0]
        assert abs(slope - 2.0) < 0.2, f"{hub} hub, {name}: observed order {slope:.2f}"


# ---------------------------------------------------------------------------------------------------------------
# 2. free hub spinning with a fixed 7.5 m boom: constraints and momenta over 100 s
LONG_RUN = 100.0            # [s]
STARTUP = 5.0               # [s] after which the O(h) start-up transient of generalized-alpha has died out


def _spinning_config(time_step):
    """Section-4 spacecraft with the boom held at 7.5 m, free hub, 3 rpm, no heat."""
    return StructuralConfig(initial_length=7.5, deployment=False, hub="free", spin_rate=SPIN_3RPM,
                            thermal_loads=False, time_step=time_step, step_tolerance=0.0)    # fixed steps


def _spinning_run(time_step, t_end, residual_every=0.1, momentum_every=1.0):
    """Constraint residuals (every residual_every) and (t, P, H) (every momentum_every) of the spinning run."""
    model = BoomStructure(_spinning_config(time_step))
    state = model.initial_state()
    inputs = neutral_inputs(model.config.elements)
    P0, H0 = model.momentum(state)
    per = int(round(momentum_every / residual_every))
    residuals, times, P, H = [], [0.0], [P0], [H0]
    for k, t in enumerate(np.arange(residual_every, t_end + 1e-9, residual_every), start=1):
        state = model.advance(state, t, inputs)
        residuals.append(model.outputs(state)["constraint_residual"])
        if k % per == 0:
            p, m = model.momentum(state)
            times.append(t)
            P.append(p)
            H.append(m)
    return dict(residual=np.array(residuals), t=np.array(times), P=np.array(P), H=np.array(H),
                q_max=float(np.max(np.abs(state.alpha.q))), tol=model.config.newton_tolerance)


@pytest.fixture(scope="module")
def spinning_run():
    """The 100 s free-hub run at the default dt = 0.01 s (10 000 steps; 20-40 s)."""
    return _spinning_run(0.01, LONG_RUN)


def test_constraint_residual_stays_at_solver_tolerance(spinning_run):
    """Free hub spinning at 3 rpm with the 7.5 m boom, 100 s at dt = 0.01 s, residual sampled every 0.1 s.
    Expected: every step ends with ||Phi||_inf <= newton_tolerance (1 + ||q||_inf) (the solver's constraint
    test, generalized_alpha.py), i.e. 1e-10 x 10.5 m ~ 1e-9 m; there is no drift because index-3
    generalized-alpha imposes Phi(q_n+1) = 0 itself, not its derivatives.  Assert max < 1e-9 m over the whole
    run and no growth (last 10 s not above 10x the first 10 s plus 1e-14 m).  Measured 1.3e-15 m (the
    quadratic constraints converge to round-off in the last Newton iteration)."""
    r = spinning_run["residual"]
    bound = spinning_run["tol"] * (1.0 + spinning_run["q_max"])
    assert bound < 1.1e-9
    assert np.max(r) < 1e-9
    assert np.max(r[-100:]) <= 10.0 * np.max(r[:100]) + 1e-14


def test_linear_momentum_is_conserved_to_newton_tolerance(spinning_run):
    """Same run.  Expected: exact conservation by the discrete equations.  Elastic forces and all
    constraints (rigid-body, Eq. 30, section clamp) are invariant under a common translation, so the
    translation vectors t_i satisfy t_i^T (Q + Phi_e^T lam) = 0 and hence t_i^T M a_n = 0 at every step;
    the recursion (1 - alpha_m) acc_n+1 + alpha_m acc_n = (1 - alpha_f) a_n+1 + alpha_f a_n started at
    acc_0 = a_0 keeps t_i^T M acc_n = 0, and v_n+1 = v_n + h ((1 - gamma) acc_n + gamma acc_n+1) conserves
    P = t^T M v (momentum() sums the exact mass quadrature).  What remains is the accepted Newton residual,
    accumulated over 10 000 steps.  Scale: |P0| = 5.448 kg m/s (the boom and tip mass, centre of mass
    9 m out, turned about the hub axis).  Assert max |P - P0| / |P0| < 1e-8; measured 1.7e-9 (3.3e-10 at
    dt = 0.02, 6.8e-9 at 0.005: it grows as the step shrinks, like the eps / h^2 residual floor, not like a
    truncation error); remeasured 8.5e-11 on 2026-12-15 04:00 (1.3e-10 with solver.force_tolerance = 1e-8)."""
    P, P0 = spinning_run["P"], spinning_run["P"][0]
    assert np.linalg.norm(P0) == pytest.approx(5.448, rel=1e-3)
    assert np.max(np.linalg.norm(P - P0, axis=1)) / np.linalg.norm(P0) < 1e-8


def test_angular_momentum_has_an_order_two_startup_offset_then_is_conserved(spinning_run):
    """Same run.  Generalized-alpha with rho_inf = 0.8 is not angular-momentum conserving by construction.
    Measured (benchmarks/bench_structure.py momentum): |H - H0| / |H0| = 2.33e-6, 5.83e-7, 1.45e-7 at
    dt = 0.02, 0.01, 0.005 s at t = 5 s, after which H changes by only 1.1e-8, 1.3e-9, 7e-9 up to 100 s.  So
    H does not drift: an offset ~0.059 (Omega h)^2 |H0| builds up during the first second, the time the
    O(h) start-up transient of generalized-alpha (acc_0 = a_0; generalized_alpha.py docstring) needs to die
    out, and stays.  (The integrator's perturbed start, initialize(h_start=dt), is meant to remove that
    transient, but on the boom its first step is rejected four times, so it is not a usable check here;
    see the benchmark.  Starting on the steady spin instead removes it: next tests, 1.3e-9 over 0-100 s.)  Asserts: (a) after the start-up, |H(t) - H(5 s)| / |H0| < 1e-8 for 5 <= t <= 100 s
    (conservation to 1e-8; measured 1.3e-9, remeasured 7.0e-10 on 2026-12-15 04:00); (b) the offset is second order: log2 of offset(0.02) /
    offset(0.01) at t = 5 s within 2 +- 0.2 (measured 2.00; the dt = 0.02 run covers the first 5 s only);
    (c) at the default dt = 0.01 the whole error stays below 1e-6 |H0| (measured 5.85e-7)."""
    t, H = spinning_run["t"], spinning_run["H"]
    H0 = np.linalg.norm(H[0])
    after = t >= STARTUP
    i5 = int(np.flatnonzero(np.isclose(t, STARTUP))[0])
    assert np.max(np.linalg.norm(H[after] - H[i5], axis=1)) / H0 < 1e-8
    coarse = _spinning_run(0.02, STARTUP, residual_every=STARTUP, momentum_every=STARTUP)
    offset_fine = np.linalg.norm(H[i5] - H[0]) / H0
    offset_coarse = np.linalg.norm(coarse["H"][-1] - coarse["H"][0]) / H0
    assert abs(np.log2(offset_coarse / offset_fine) - 2.0) < 0.2
    assert np.max(np.linalg.norm(H - H[0], axis=1)) / H0 < 1e-6


def _steady_spin_config(spin_rate=SPIN_3RPM, **kw):
    """The spinning-run craft (7.5 m boom, free hub, 3 rpm, no heat) started on its steady spin."""
    return StructuralConfig(initial_length=7.5, deployment=False, hub="free", spin_rate=spin_rate,
                            thermal_loads=False, initial_tip_deflection=0.0, spin_start="steady", **kw)


@pytest.mark.parametrize("rpm, tol", [(3.0, 1e-5), (30.0, 1e-3)])
def test_steady_spin_start_is_the_centrifugally_stretched_boom(rpm, tol):
    """spin_start = "steady": the boom's relative equilibrium (BoomStructure._steady_spin_shape).
    Expected (closed form, linear elastic rod spinning about the craft's centre of mass c): axial force
    N(s) = Omega^2 (m_tip r_L + rho A (r_L^2 - r(s)^2) / 2), r(s) = r_0 + s the distance from the spin axis, so
    the elongation is int_0^L N / (E A) ds (6.33e-6 m at 3 rpm).  The model's tip-minus-root displacement along
    the boom axis must match to 1e-5 relative at 3 rpm (measured 6.6e-7: the cubic elements represent the
    quadratic strain) and 1e-3 at 30 rpm (measured 5.7e-5: Green strain vs the linear closed form); the boom
    stays straight (lateral tip offset < 1e-12 m) and the root does not move."""
    cfg = _steady_spin_config(rpm * 2.0 * np.pi / 60.0, time_step=0.01, step_tolerance=0.0)
    model = BoomStructure(cfg)
    q = model.initial_state().alpha.q
    n, L = cfg.elements, cfg.initial_length
    qh, qb = q[:12], q[model.beam_slice]
    root, u, v, _ = model._root_frame(qh)
    ref = model.mesh.reference_configuration(L, root=root, axis=u, y_axis=v)
    c = model._mass_centre(ref, qh, L)
    tip_d, root_d = qb[12 * n:12 * n + 3] - ref[12 * n:12 * n + 3], qb[0:3] - ref[0:3]
    r0 = float(u @ (root - c))
    s = np.linspace(0.0, L, 20001)
    EA, rhoA = cfg.youngs_modulus * model.section.A, cfg.density * model.section.A
    N = cfg.spin_rate**2 * (cfg.tip_mass * (r0 + L) + rhoA * ((r0 + L) ** 2 - (r0 + s) ** 2) / 2.0)
    expected = np.trapezoid(N / EA, s)
    assert float(u @ (tip_d - root_d)) == pytest.approx(expected, rel=tol)
    assert np.linalg.norm(tip_d - (u @ tip_d) * u) < 1e-12 and np.linalg.norm(root_d) < 1e-12


def test_steady_spin_start_conserves_momentum_over_100_s():
    """spin_start = "steady" (the relative equilibrium, plus acc_0 = a_0 + (alpha_m - alpha_f) h (omega x a_0),
    AlphaState.jerk), free hub at 3 rpm with the fixed 7.5 m boom, 100 s at the fixed dt = 0.01 s.
    Expected: a free body conserves P and H (no external load); the discrete scheme conserves P exactly (see
    the linear-momentum test) and, started on the steady spin, has no start-up transient to turn into the
    O(h^2) offset of the released start (5.8e-7, previous test).  Assert |P - P0| / |P0| < 1e-8 and
    |H(t) - H0| / |H0| < 1e-8 for every second of 0-100 s (the issue's bound); measured 4.4e-11 and 1.3e-9
    (a slow drift, 1.3e-11 /s; without the jerk start the offset is 6.1e-8, with neither 5.8e-7)."""
    model = BoomStructure(_steady_spin_config(time_step=0.01, step_tolerance=0.0))
    state = model.initial_state()
    inputs = neutral_inputs(model.config.elements)
    P0, H0 = model.momentum(state)
    dP, dH = [], []
    for t in np.arange(1.0, LONG_RUN + 1e-9, 1.0):
        state = model.advance(state, t, inputs)
        P, H = model.momentum(state)
        dP.append(np.linalg.norm(P - P0) / np.linalg.norm(P0))
        dH.append(np.linalg.norm(H - H0) / np.linalg.norm(H0))
    assert max(dP) < 1e-8
    assert max(dH) < 1e-8


def test_spin_start_is_validated():
    """An unknown spin_start, and "steady" with an initial tip deflection (the equilibrium has none), are
    rejected with the scene key named."""
    with pytest.raises(ValueError, match="hub.spin_start must be one of"):
        StructuralConfig(spin_start="spinning")
    with pytest.raises(ValueError, match="boom.initial_tip_deflection = 0"):
        StructuralConfig(spin_start="steady", initial_tip_deflection=1e-3)


# ---------------------------------------------------------------------------------------------------------------
# 3. the section-4 hard start
HARD_START_END = 100.0      # [s]; deployment stops at 39 s
HARD_START_OUTPUT = 0.1     # [s]


@pytest.fixture(scope="module")
def hard_start():
    """Paper section 4 without heat: 10 elements from 0.1 m (1 cm elements, 1e-4 kg each, on a 500 kg hub),
    trapezoidal deployment to 7.5 m (0.1 m/s2, 0.2 m/s, stop at 39 s), free hub at 3 rpm, dt = 0.01 s."""
    cfg = StructuralConfig(hub="free", spin_rate=SPIN_3RPM, thermal_loads=False, time_step=0.01)
    model = BoomStructure(cfg)
    state = model.initial_state()
    inputs = neutral_inputs(cfg.elements)
    rows = {key: [] for key in ("t", "L", "polyline", "residual", "spin", "Hz", "finite")}
    H0 = model.momentum(state)[1]
    for t in np.arange(HARD_START_OUTPUT, HARD_START_END + 1e-9, HARD_START_OUTPUT):
        state = model.advance(state, t, inputs)
        out = model.outputs(state)
        nodes = state.alpha.q[model.beam_slice].reshape(cfg.elements + 1, 4, 3)[:, 0]
        rows["t"].append(t)
        rows["L"].append(out["boom_length"])
        rows["polyline"].append(np.sum(np.linalg.norm(np.diff(nodes, axis=0), axis=1)))
        rows["residual"].append(out["constraint_residual"])
        rows["spin"].append(spin_rate(model, state))
        rows["Hz"].append(model.momentum(state)[1][2])
        rows["finite"].append(all(np.all(np.isfinite(v)) for v in out.values()))
    data = {k: np.array(v) for k, v in rows.items()}
    data["model"], data["H0"] = model, H0
    return data


def rigid_spin_reference(model, t_end):
    """Independent rigid-body model of the deploying spacecraft: spin rate and H_z at t_end.

    Planar rigid motion: hub (mass m_h, I_h = m_h R^2 / 2, centre c(t)), a straight boom along the hub's u
    from radius R to R + L(t) whose material slides outward at L_dot (as in the ANCF model, where every
    material point moves with x_dot = L_dot), and the tip mass at R + L.  With rho A the boom's mass per
    length, S1 = rho A ((R+L)^2 - R^2) / 2 + m_t (R+L) and S2 = rho A ((R+L)^3 - R^3) / 3 + m_t (R+L)^2:
        P = M c_dot + Omega S1 e_perp + (rho A L + m_t) L_dot e_u,
        H = (c x P) + S1 (e_u x c_dot) + Omega (S2 + I_h)      (z components, about the fixed origin).
    The hub keeps its 500 kg while the boom grows, so the deployed mass enters at the root r_in = c + R e_u
    with the velocity v_in = c_dot + Omega R e_perp + L_dot e_u it has there:
        dP/dt = rho A L_dot v_in,    dH/dt = rho A L_dot (r_in x v_in)_z.
    Start: hub centre at rest at the origin, everything turning rigidly at Omega_0 about it (as
    initial_state does).  Neglected: the boom's flexibility and its section rotary inertia rho I L (5e-8 of I).
    """
    c = model.config
    rhoA = c.density * 2.0 * np.pi * c.radius * c.thickness      # thin-wall = exact annulus area
    mh, R, mt = c.hub_mass, c.hub_radius, c.tip_mass
    Ih = 0.5 * mh * R**2

    def sums(L):
        return (rhoA * L + mt, rhoA * ((R + L) ** 2 - R**2) / 2 + mt * (R + L),
                rhoA * ((R + L) ** 3 - R**3) / 3 + mt * (R + L) ** 2)

    def rates(t, y):
        cx, cy, th, Px, Py, H = y
        L, Ld, _ = model.length(t)
        mb, S1, S2 = sums(L)
        eu, ep = np.array([np.cos(th), np.sin(th)]), np.array([-np.sin(th), np.cos(th)])
        A = np.zeros((3, 3))
        A[:2, :2] = (mh + mb) * np.eye(2)
        A[:2, 2] = S1 * ep
        A[2, :2] = S1 * np.array([-eu[1], eu[0]])
        A[2, 2] = S2 + Ih
        b = np.concatenate([[Px, Py] - mb * Ld * eu, [H - (cx * Py - cy * Px)]])
        x = np.linalg.solve(A, b)
        return x[:2], x[2], Ld, eu, ep

    def rhs(t, y):
        c_dot, omega, Ld, eu, ep = rates(t, y)
        v_in = c_dot + omega * R * ep + Ld * eu
        r_in = y[:2] + R * eu
        f = rhoA * Ld
        return [*c_dot, omega, *(f * v_in), f * (r_in[0] * v_in[1] - r_in[1] * v_in[0])]

    L0, Ld0, _ = model.length(0.0)
    mb, S1, S2 = sums(L0)
    y0 = [0.0, 0.0, 0.0, mb * Ld0, c.spin_rate * S1, c.spin_rate * (S2 + Ih)]
    sol = solve_ivp(rhs, (0.0, t_end), y0, rtol=1e-11, atol=1e-12, max_step=0.5)
    return rates(t_end, sol.y[:, -1])[1], sol.y[5, -1]


def test_hard_start_deploys_to_full_length(hard_start):
    """Section-4 hard start (fixture), 100 s.  Expected: no StructuralSolverError (the fixture would raise),
    every output finite, constraint residual at the solver tolerance (< 1e-9 m; measured 1.8e-14 m), and
    the mesh follows the length programme: boom_length = L(t) of the trapezoid (7.5 m from 39 s on) and the
    polyline through the nodes equals L(t) to 1e-4 relative (it is shorter than the arc by
    ~sum l^3 kappa^2 / 24, and the centrifugal stretch is ~1e-6; measured max deviation 9.8e-7)."""
    d = hard_start
    assert np.all(d["finite"])
    assert np.max(d["residual"]) < 1e-9
    L_expected = np.array([d["model"].length(t)[0] for t in d["t"]])
    np.testing.assert_allclose(d["L"], L_expected, rtol=1e-12)
    assert d["L"][-1] == pytest.approx(7.5, rel=1e-12)
    assert np.max(np.abs(d["polyline"] / d["L"] - 1.0)) < 1e-4


def test_hard_start_spin_rate_follows_angular_momentum(hard_start):
    """Section-4 hard start (fixture).  Expected from rigid_spin_reference (independent ODE, its docstring):
    H_z(100 s) = 178.3875 kg m2/s, up from 177.9283 by the momentum of the deployed material
    (rho A L_dot R^2 Omega integrated over the deployment, +0.26 %), and a final spin rate of 0.80313 Omega_0
    (I(0.1 m) / I(7.5 m) alone would give 0.80040; the centre-of-mass shift adds +0.08 % and the inflow
    +0.26 %).  Asserts: the model's H_z at 100 s within 1e-4 of the reference (the inflow term is 2.6e-3 of
    H_z; 1e-4 allows for the rigid root velocity used in the reference, whose spin differs from the
    flexible hub's by ~1 %; measured 1.4e-6), and the mean hub spin rate over 40-100 s (after deployment)
    within 1e-3 of 0.80313 Omega_0.  The spin oscillates by +-1.2 % with the in-plane boom vibration (period
    9.1 s), so a 60 s window average is uncertain by <= 1.2 % x 9.1 / (pi 60) = 5.8e-4 (plus ~1e-4 from the
    deflected boom's inertia); measured mean 0.80325 Omega_0 (1.5e-4 off)."""
    d = hard_start
    model = d["model"]
    omega_ref, Hz_ref = rigid_spin_reference(model, HARD_START_END)
    assert omega_ref / SPIN_3RPM == pytest.approx(0.80313, abs=1e-5)
    assert d["Hz"][-1] == pytest.approx(Hz_ref, rel=1e-4)
    after = d["t"] >= 40.0
    assert np.mean(d["spin"][after]) == pytest.approx(omega_ref, rel=1e-3)


# ---------------------------------------------------------------------------------------------------------------
# 4. rigid deployment of a straight boom
def _output_history(cfg, t_end, every, pick):
    """Run cfg without heat from its initial state; rows pick(t, outputs) every ``every`` seconds."""
    model = BoomStructure(cfg)
    state = model.initial_state()
    inputs = neutral_inputs(cfg.elements)
    rows = []
    for t in np.arange(every, t_end + 1e-9, every):
        state = model.advance(state, t, inputs)
        rows.append(pick(t, model.outputs(state)))
    return np.array(rows)


def _straight_deployment(acceleration, t_end, every):
    """Straight Table-1 boom (no initial deflection), 1.5 kg tip mass, clamped hub, no spin, dt = 0.01 s."""
    cfg = StructuralConfig(initial_tip_deflection=0.0, hub="clamped", thermal_loads=False, acceleration=acceleration)
    return cfg, _output_history(cfg, t_end, every, lambda t, out: (
        t, out["tip_deflection_y"], out["tip_deflection_z"], out["strain_energy"],
        out["tip_position"][0] - cfg.hub_radius - out["boom_length"], out["boom_length"]))


def test_straight_boom_deploying_at_constant_speed_stays_straight_and_unstrained():
    """Straight boom extruded at a constant 0.2 m/s from t = 0 (acceleration = 0) from 0.1 m to 2.1 m in 10 s.
    Expected: every material point moves at constant velocity, so no force acts and the exact solution is
    the straight, strain-free boom whose tip sits at x = R + L(t) (any non-zero value would be a spurious
    force of the moving-mesh terms C, K of Eqs. 18-19).  Bounds: the Newton increment test resolves the
    coordinates to newton_tolerance (1 + |q|) ~ 1e-9 m, so tip deflections < 1e-9 m and |x_tip - R - L| <
    1e-9 m; strain energy < EA L (1e-10)^2 / 2 = 2e-14 J (a strain at the Newton tolerance; for scale, a
    1 mm tip deflection of the 2.1 m boom stores 1.4e-5 J).  Measured: 1.0e-10 m, 1.1e-13 m, 1.7e-19 J."""
    cfg, r = _straight_deployment(0.0, 10.0, 0.1)
    assert r[-1, 5] == pytest.approx(2.1, rel=1e-12)
    assert np.max(np.abs(r[:, 1:3])) < 1e-9
    assert np.max(np.abs(r[:, 4])) < 1e-9
    assert np.max(r[:, 3]) < 2e-14


def test_straight_boom_under_deployment_acceleration_carries_the_axial_compression():
    """Paper trapezoid start: 0.1 m/s2 for 0 < t < 2 s, then 0.2 m/s.  Expected (quasi-static axial balance):
    the material right of x must be accelerated at L_ddot, so the compression is
    N(x) = -L_ddot (m_t + rho A (L - x)), the strain energy U = int N^2 / (2 EA) dx
    = L_ddot^2 ((m_t + rho A L)^3 - m_t^3) / (6 EA rho A) and the tip lags by int N / EA dx
    = -L_ddot (m_t L + rho A L^2 / 2) / EA.  The sudden acceleration at t = 0 starts a transient that decays
    by about 10x per 0.3 s (measured U error -0.5 % at 0.4 s, -2e-4 at 0.7 s, 1e-5 at 1 s; its source is
    not isolated here; the axial modes, > 3e3 rad/s with omega h > 30, are damped within a few steps).
    Asserts for 1.0 <= t <= 1.9 s: U and the tip lag within 1e-4 of the closed forms (10x the transient
    left at 1 s; measured worst 5e-6 and 3e-6); after the acceleration ends (t >= 3 s) U < 1e-15 J; no
    transverse deflection (< 1e-9 m) at any time."""
    cfg, r = _straight_deployment(0.1, 4.0, 0.1)
    area = 2.0 * np.pi * cfg.radius * cfg.thickness
    EA, rhoA, m = cfg.youngs_modulus * area, cfg.density * area, cfg.tip_mass
    t, L = r[:, 0], r[:, 5]
    ramp = (t >= 1.0) & (t <= 1.9)
    a = cfg.acceleration
    U_expected = a**2 * ((m + rhoA * L) ** 3 - m**3) / (6.0 * EA * rhoA)
    lag_expected = -a * (m * L + rhoA * L**2 / 2.0) / EA
    np.testing.assert_allclose(r[ramp, 3], U_expected[ramp], rtol=1e-4)
    np.testing.assert_allclose(r[ramp, 4], lag_expected[ramp], rtol=1e-4)
    assert np.max(r[t >= 3.0, 3]) < 1e-15
    assert np.max(np.abs(r[:, 1:3])) < 1e-9


# ---------------------------------------------------------------------------------------------------------------
# 5. thermal bending
def test_uniform_T1_bends_the_clamped_tube_into_the_thermal_arc():
    """Fixed 2 m Table-1 tube, 10 elements, clamped, no tip mass, straight start; T1 raised to 10 K along the
    whole boom by a half-cosine ramp over 3 s (12 periods of the 0.243 s first mode), then held 2 s; T0 = T_ref.
    Expected: T1 sin(phi) over the annulus gives the thermal moment E alpha T1 pi (Ro^3 - Ri^3) / 3 and the
    curvature kappa = alpha T1 (4/3) (Ro^3 - Ri^3) / (Ro^4 - Ri^4) = 1.7732e-2 1/m (ancf_beam docs,
    THEORY_NOTES (f)), away from the heated +z side; an inextensible cantilever of uniform curvature is a
    circular arc: tip z = -(1 - cos kappa L) / kappa = -3.5461e-2 m (the small-deflection kappa L^2 / 2 is
    1.0e-4 larger) and tip x - root x = sin(kappa L) / kappa.  The quasi-static ramp leaves a residual
    vibration of 1.6e-3 of the deflection (peak to peak), so the hold-window mean is within ~1e-4 of the static
    value.  Assert the mean tip z and x within 1e-3 of the arc (relative to the deflection; measured 3e-6)
    and no y deflection."""
    L, n, dt, ramp, hold, T1 = 2.0, 10, 5e-3, 3.0, 2.0, 10.0
    cfg = StructuralConfig(elements=n, initial_length=L, tip_mass=0.0, initial_tip_deflection=0.0,
                           deployment=False, hub="clamped", thermal_loads=True, time_step=dt)
    model = BoomStructure(cfg)
    state = model.initial_state()
    Ro, Ri = cfg.radius + cfg.thickness / 2.0, cfg.radius - cfg.thickness / 2.0
    kappa = cfg.expansion_coefficient * T1 * 4.0 / 3.0 * (Ro**3 - Ri**3) / (Ro**4 - Ri**4)
    z_arc, x_arc = -(1.0 - np.cos(kappa * L)) / kappa, np.sin(kappa * L) / kappa
    times = np.arange(dt, ramp + hold + 1e-9, dt)
    tip = []
    for t in times:
        level = 0.5 * (1.0 - np.cos(np.pi * min(t, ramp) / ramp))
        state = model.advance(state, t, neutral_inputs(n, T1=level * T1))
        out = model.outputs(state)
        tip.append((out["tip_deflection_y"], out["tip_deflection_z"], out["tip_position"][0] - cfg.hub_radius))
    tip = np.array(tip)[times > ramp]
    assert kappa == pytest.approx(1.7732e-2, rel=1e-4)
    assert np.mean(tip[:, 1]) == pytest.approx(z_arc, rel=1e-3)
    assert abs(np.mean(tip[:, 2]) - x_arc) < 1e-3 * abs(z_arc)
    assert np.max(np.abs(tip[:, 0])) < 1e-9


def test_hub_spin_rate_output():
    """hub_spin_rate = u_dot . v is the rate of turn about the hub axis.

    Expected (exact, by construction of the initial state and of the prescribed motion): a free hub started at
    3 rpm reports 3 * 2 pi / 60 rad/s at t = 0; a spin-driven hub reports its prescribed 2 rad/s at any time;
    a clamped hub reports 0.
    """
    base = dict(elements=2, initial_length=1.0, deployment=False, thermal_loads=False, time_step=0.01)
    omega0 = 3.0 * 2.0 * np.pi / 60.0
    free = BoomStructure(StructuralConfig(hub="free", spin_rate=omega0, **base))
    assert free.outputs(free.initial_state())["hub_spin_rate"] == pytest.approx(omega0, rel=1e-12)
    driven = BoomStructure(StructuralConfig(hub="spin-driven", spin_rate=2.0, **base))
    s = driven.advance(driven.initial_state(), 0.1, StructuralInputs(np.full(3, 290.0), np.zeros(3), np.zeros(3)))
    assert driven.outputs(s)["hub_spin_rate"] == pytest.approx(2.0, rel=1e-12)
    clamped = BoomStructure(StructuralConfig(hub="clamped", **base))
    assert clamped.outputs(clamped.initial_state())["hub_spin_rate"] == 0.0


# ---------------------------------------------------------------------------------------------------------------
# 6. the vibration of the deploying boom: adaptive steps against the adiabatic invariant
E_MOD, R_TUBE, H_WALL, RHO = 152.18e9, 9.53e-3, 2.03e-4, 8026.0      # Table 1
RHO_A = RHO * 2.0 * np.pi * R_TUBE * H_WALL                          # kg/m (thin wall)
M_TIP, L0, A0 = 1.5, 0.1, 1e-3                                       # section 4: tip mass, 0.1 m, 1 mm


def adiabatic_tip_amplitude(L):
    """Tip amplitude [m] of the first bending mode when the boom has grown from L0 (amplitude A0) to L slowly.

    For a slowly varying oscillator the action E/omega is invariant (L_dot / (L omega) <= 0.015 here).  With
    the Rayleigh tip-load mode k = 3 EI / L^3 and m_eff = m_tip + (33/140) rho A L: E/omega = a^2 sqrt(k m_eff)/2,
    so a(L) = A0 (L / L0)^(3/4) (m_eff(L0) / m_eff(L))^(1/4).  The paper (section 4): "the vibrations are
    generated due to the small deflection at the initial moment, the amplitude and the frequency are increased
    and decreased respectively with the increasing of the boom's length".
    """
    m_eff = lambda x: M_TIP + 33.0 / 140.0 * RHO_A * x         # noqa: E731
    return A0 * (L / L0) ** 0.75 * (m_eff(L0) / m_eff(L)) ** 0.25


def _deploying_vibration(step_tolerance, t_end=8.0, every=0.01):
    """Section-4 deployment (clamped hub, no heat, 10 elements from 0.1 m, 1 mm initial tip z), h <= 0.01 s."""
    cfg = StructuralConfig(hub="clamped", thermal_loads=False, time_step=0.01, step_tolerance=step_tolerance)
    return _output_history(cfg, t_end, every, lambda t, out: (t, out["boom_length"], out["tip_deflection_z"]))


def test_deploying_boom_vibration_grows_as_the_adiabatic_invariant_says():
    """The 1 mm initial deflection of the 0.1 m stub rings at omega = 410 rad/s; as the boom deploys the mode
    slows and its amplitude grows (adiabatic_tip_amplitude: 1 mm -> 6.2 mm at t = 5 s, L = 0.9 m, and 8.0 mm
    at t = 8 s, L = 1.5 m).  Expected: with adaptive steps (solver.step_tolerance = 1e-6 m) the peak |tip z|
    in the windows 4-5 s and 7-8 s is that amplitude within 4 % (measured within 1 %; the output every 10 ms
    samples the 0.25-0.5 s period finely enough, <= 0.8 % loss; the estimate neglects O(L_dot/(L omega))
    ~ 1 %).  The same run with fixed 0.01 s steps (one per output) (omega h = 4 at the start: the stub mode is not resolved and
    rho_inf = 0.8 damps it) keeps only ~40 % of the amplitude (measured 0.39): asserted below 60 %, to show the
    check discriminates and why the scenes default to adaptive steps.  ~8 s + 4 s wall."""
    for tol, low, high in ((1e-6, 0.96, 1.04), (0.0, 0.0, 0.6)):
        r = _deploying_vibration(tol)
        for t0, t1 in ((4.0, 5.0), (7.0, 8.0)):
            sel = (r[:, 0] > t0) & (r[:, 0] <= t1)
            i = np.argmax(np.abs(r[sel, 2]))
            ratio = abs(r[sel, 2][i]) / adiabatic_tip_amplitude(r[sel, 1][i])
            assert low <= ratio <= high, (tol, t0, ratio)


def test_work_budget_stops_advance_with_the_state_unchanged():
    """max_attempts bounds one advance call (the FMU's hang guard): 1 s at h <= 0.01 s needs >= 100 attempts,
    so a budget of 5 raises StructuralWorkBudgetError naming the budget; the same call without it reaches 1 s."""
    from fmus.structural.assembly import StructuralWorkBudgetError

    model = BoomStructure(StructuralConfig(elements=2, time_step=0.01, step_tolerance=0.0))
    state = model.initial_state()
    inputs = model._neutral_inputs()
    with pytest.raises(StructuralWorkBudgetError, match="5 step attempts"):
        model.advance(state, 1.0, inputs, max_attempts=5)
    assert state.alpha.t == 0.0
    assert model.advance(state, 1.0, inputs, max_attempts=200).alpha.t == pytest.approx(1.0, abs=1e-12)
