"""Master coupling logic on toy FMUs built here with pythonfmu (no project kernels needed).

Toy coupled system, per node k (x = the structure's rz[k,3], y = the thermal FMU's T1[k]):

    structure:  x' = -A x + B y          thermal:  y' = -C y + D x,   T0[k] = 290 + E * boom_length

Each toy integrates its ODE *exactly* over a communication step with its input held constant
(x(t+h) = e^{-Ah} x + (B/A)(1 - e^{-Ah}) y), so every coupling scheme has a closed-form recurrence,
derived in `expected`:  Jacobi   x+ = ea x + ga y,           y+ = ec y + gc x
                        G.-S.    y+ = ec y + gc x,           x+ = ea x + ga y+
                        implicit x+ = (ea x + ga ec y)/(1 - ga gc),  y+ = ec y + gc x+
with ea = e^{-AH}, ga = B/A (1 - ea), ec = e^{-CH}, gc = D/C (1 - ec).  The iterative scheme converges
to the implicit one (contraction factor ga gc).  All three are first-order approximations of the
monolithic ODE z' = [[-A, B], [D, -C]] z, whose exact solution is expm(M t) z0.
"""
from __future__ import annotations

import hashlib
import json
import math
import os
import string
from pathlib import Path

import numpy as np
import pytest

import fmpy                                     # noqa: E402  (a core dependency: missing fails)
import pythonfmu                                # noqa: E402,F401

from orchestrator import master                       # noqa: E402
from orchestrator.errors import InputError, InterfaceError, SimulationError   # noqa: E402
from orchestrator.results import Results              # noqa: E402
from orchestrator.scene import load_scene             # noqa: E402

TOY_TEMPLATE = string.Template('''
"""Toy $kind FMU for the boomsim master tests (generated)."""
import math
import time

from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real, String

KIND = "$kind"
NODES = $nodes
P = $params
SKIP = set($skip)
CAUSALITY = $causality
TYPES = $types
T_REF = 290.0


class $cls(Fmi2Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        n = NODES
        self.t = 0.0
        self.x = list(P["x0"])                        # structure state, one per node
        self.T = [[T_REF] * n, [0.0] * n, [0.0] * n]  # T0, T1, T2 (inputs or state)
        self.rz = [[0.0, 0.0, P["rz_start"]] for _ in range(n)]
        self.L = 0.0
        self.Ldot = 0.0
        self.par = {"boom.initial_length": 0.1, "deployment.speed": 0.2, "effects.heating": "coupled",
                    "heating.solar_flux": 1350.0}
        if KIND == "structure":
            self._param("boom.initial_length")
            self._param("deployment.speed")
            self._param("effects.heating", String)
            for k in range(n):
                for j in range(3):
                    self._var(f"T{j}[{k + 1}]", "input", lambda k=k, j=j: self.T[j][k],
                              lambda v, k=k, j=j: self.T[j].__setitem__(k, v))
            for k in range(n):
                for i in range(3):
                    self._var(f"rz[{k + 1},{i + 1}]", "output",
                              lambda k=k, i=i: self.x[k] if i == 2 else 0.0)
            self._var("boom_length", "output", lambda: self.par["boom.initial_length"]
                      + self.par["deployment.speed"] * self.t)
            self._var("boom_length_rate", "output", lambda: self.par["deployment.speed"])
            self._var("tip_deflection_z", "output", lambda: self.x[-1])
            self._var("newton_iterations", "output", lambda: 1 + int(self.t / P["H"] + 0.5) % 3, Integer)
            self._var("constraint_residual", "output", lambda: 1e-13 * (1.0 + self.t))
            self._var("heating_on", "output", lambda: int(self.par["effects.heating"] != "off"), Integer)
        else:
            self._param("heating.solar_flux")
            for k in range(n):
                for i in range(3):
                    self._var(f"rz[{k + 1},{i + 1}]", "input", lambda k=k, i=i: self.rz[k][i],
                              lambda v, k=k, i=i: self.rz[k].__setitem__(i, v))
            self._var("boom_length", "input", lambda: self.L, lambda v: setattr(self, "L", v))
            self._var("boom_length_rate", "input", lambda: self.Ldot, lambda v: setattr(self, "Ldot", v))
            for j in range(3):
                for k in range(n):
                    self._var(f"T{j}[{k + 1}]", "output", lambda k=k, j=j: self.T[j][k])
            self._var("shadowed_nodes", "output", lambda: 0, Integer)

    def _var(self, name, causality, getter, setter=None, kind=Real):
        if name in SKIP:
            return
        causality = CAUSALITY.get(name, causality)
        kind = {"Integer": Integer, "Real": Real}.get(TYPES.get(name), kind)
        variability = Fmi2Variability.discrete if kind is Integer else Fmi2Variability.continuous
        self.register_variable(kind(name, causality=getattr(Fmi2Causality, causality),
                                    variability=variability, getter=getter, setter=setter))

    def _param(self, name, kind=Real):
        if name in SKIP:
            return
        kind = {"Integer": Integer, "Real": Real}.get(TYPES.get(name), kind)
        self.register_variable(kind(name, causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.tunable,
                                    getter=lambda: self.par[name],
                                    setter=lambda v: self.par.__setitem__(name, v)), nested=False)

    def exit_initialization_mode(self):
        if self.par["heating.solar_flux"] > P["max_flux"]:
            raise ValueError(f"heating.solar_flux must be <= {P['max_flux']} W/m2 for the toy, "
                             f"got {self.par['heating.solar_flux']}")

    def do_step(self, t, h):
        if P["fail_at"] >= 0.0 and t >= P["fail_at"] - 1e-9:
            raise RuntimeError(f"toy Newton iteration diverged at t = {t:g} s")
        if P["sleep"]:
            time.sleep(P["sleep"])
        if KIND == "structure":
            A, B = P["A"], P["B"]
            if self.par["effects.heating"] == "off":
                B = 0.0
            e = math.exp(-A * h)
            self.x = [e * x + B / A * (1.0 - e) * y for x, y in zip(self.x, self.T[1])]
        else:
            C, D = P["C"], P["D"] * self.par["heating.solar_flux"] / 1350.0
            e = math.exp(-C * h)
            self.T[1] = [e * y + D / C * (1.0 - e) * r[2] for y, r in zip(self.T[1], self.rz)]
            self.T[0] = [T_REF + P["E"] * self.L] * NODES
        self.t = t + h
        return True

    def _get_fmu_state(self):
        return {"t": self.t, "x": list(self.x), "T": [list(a) for a in self.T]}

    def _set_fmu_state(self, state):
        self.t, self.x, self.T = state["t"], list(state["x"]), [list(a) for a in state["T"]]
''')

DEFAULTS = dict(A=1.0, B=0.5, C=2.0, D=0.8, E=10.0, H=0.05, x0=None, rz_start=0.7, fail_at=-1.0,
                sleep=0.0, max_flux=1e4)


def build_toy(out_dir: Path, kind: str, nodes: int = 3, skip=(), causality=None, types=None, state=True,
              **params) -> Path:
    """Build a toy FMU ("structure" or "thermal") into out_dir.

    The module and class names carry a hash of the generated source: pythonfmu imports the FMU's
    module into this process by name, so two different toys must never share one.
    """
    p = dict(DEFAULTS, **params)
    if p["x0"] is None:
        p["x0"] = [0.01 * (k + 1) for k in range(nodes)]
    p["state"] = state
    body = dict(kind=kind, nodes=nodes, params=repr(p), skip=repr(sorted(skip)),
                causality=repr(causality or {}), types=repr(types or {}), cls="CLS")
    digest = hashlib.sha1(TOY_TEMPLATE.substitute(body).encode()).hexdigest()[:10]
    cls = f"BoomToy{kind.capitalize()}{digest}"
    body["cls"] = cls
    out_dir.mkdir(parents=True, exist_ok=True)
    script = out_dir / f"boomtoy_{kind}_{digest}.py"
    fmu = out_dir / f"{cls}.fmu"
    if not fmu.exists():
        from pythonfmu.builder import FmuBuilder
        script.write_text(TOY_TEMPLATE.substitute(body))
        FmuBuilder.build_FMU(script, dest=out_dir, canGetAndSetFMUstate=state, canSerializeFMUstate=state)
    return fmu


def write_scene(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def toy_scene(tmp_path, structure, thermal=None, heating="coupled", coupling="gauss-seidel",
              end_time=1.0, step=0.05, extra="", name="toy"):
    th = f'fmu = "{thermal}"' if thermal else ""
    return load_scene(write_scene(tmp_path / f"{name}.toml", f"""
[run]
end_time = {end_time}
communication_step = {step}
coupling = "{coupling}"
[effects]
heating = "{heating}"
[boom]
elements = 2
fmu = "{structure}"
[heating]
{th}
{extra}
"""))


pytestmark = pytest.mark.usefixtures("private_cache")    # BOOMSIM_CACHE: the module's cache (conftest)


@pytest.fixture(scope="module")
def toys(tmp_path_factory):
    d = tmp_path_factory.mktemp("toys")
    return {"s": build_toy(d, "structure"), "t": build_toy(d, "thermal"), "dir": d}


def coefficients(H, A=1.0, B=0.5, C=2.0, D=0.8):
    ea, ec = math.exp(-A * H), math.exp(-C * H)
    return ea, B / A * (1 - ea), ec, D / C * (1 - ec)


def expected(scheme, steps, H, x0, y0=0.0, **coef):
    """The closed-form recurrence of each scheme (module docstring); arrays over t_n = n H."""
    ea, ga, ec, gc = coefficients(H, **coef)
    x, y = [np.asarray(x0, float)], [np.full_like(np.asarray(x0, float), y0)]
    for _ in range(steps):
        xn, yn = x[-1], y[-1]
        if scheme == "jacobi":
            x1, y1 = ea * xn + ga * yn, ec * yn + gc * xn
        elif scheme == "gauss-seidel":
            y1 = ec * yn + gc * xn
            x1 = ea * xn + ga * y1
        else:
            x1 = (ea * xn + ga * ec * yn) / (1 - ga * gc)
            y1 = ec * yn + gc * x1
        x.append(x1)
        y.append(y1)
    return np.array(x), np.array(y)


def replica_iterative(steps, H, x0, tol, kmax, L0=0.1, v=0.2, E=10.0, **coef):
    """The iterative scheme of orchestrator.master re-done in numpy, T0 = 290 + E L included.

    Returns x, y over the grid and per step (structural passes, final residual).  Independent of the
    FMU machinery: it checks that the master applies exactly the documented algorithm.
    """
    ea, ga, ec, gc = coefficients(H, **coef)
    x, y = np.asarray(x0, float), np.zeros(len(x0))
    xs, ys, counts, residuals = [x], [y], [], []
    for n in range(steps):
        L_n, L_n1 = L0 + v * n * H, L0 + v * (n + 1) * H
        T1_held, T0_held = ec * y + gc * x, 290.0 + E * L_n      # pass 1 with rz(t_n), L(t_n)
        x1 = ea * x + ga * T1_held
        k = 1
        while True:
            T1_new, T0_new = ec * y + gc * x1, 290.0 + E * L_n1
            res = max(np.max(np.abs(T1_new - T1_held)), abs(T0_new - T0_held))
            if res < tol or k >= kmax:
                break
            x1 = ea * x + ga * T1_new
            T1_held, T0_held = T1_new, T0_new
            k += 1
        x, y = x1, T1_new
        xs.append(x)
        ys.append(y)
        counts.append(k)
        residuals.append(res)
    return np.array(xs), np.array(ys), np.array(counts), np.array(residuals)


def node_columns(res, prefix, nodes=3):
    if prefix == "rz":
        return np.column_stack([res[f"rz[{k},3]"] for k in range(1, nodes + 1)])
    return np.column_stack([res[f"{prefix}[{k}]"] for k in range(1, nodes + 1)])


X0 = [0.01, 0.02, 0.03]


def test_jacobi_has_the_one_step_lag(tmp_path, toys):
    """Jacobi: x+ = ea x + ga y, y+ = ec y + gc x (each FMU sees the other's value at t_n).

    Expected: the recurrence (module docstring), to 1e-14 (round-off of the same arithmetic in another
    order).  The lag is visible at t_1: y_0 = 0, so the structure has not yet felt any heating
    (x_1 = ea x_0 exactly), and T0 at t_1 is 290 + E L(t_0) = 291 K.
    """
    res = master.run(toy_scene(tmp_path, toys["s"], toys["t"], coupling="jacobi"))
    x, y = expected("jacobi", 20, 0.05, X0)
    assert np.max(np.abs(node_columns(res, "rz") - x)) < 1e-14
    assert np.max(np.abs(node_columns(res, "T1") - y)) < 1e-14
    assert np.array_equal(node_columns(res, "rz")[1], math.exp(-0.05) * np.array(X0))
    assert res["T0[2]"][1] == pytest.approx(291.0, abs=1e-12)
    assert np.allclose(res.time, np.arange(21) * 0.05, rtol=0, atol=1e-15)


def test_gauss_seidel_structure_sees_new_temperatures(tmp_path, toys):
    """Gauss-Seidel (thermal first): y+ = ec y + gc x, then x+ = ea x + ga y+.  Recurrence to 1e-14;
    the coupling_residual column (T held by the structure vs T at the step end) is exactly 0."""
    res = master.run(toy_scene(tmp_path, toys["s"], toys["t"], coupling="gauss-seidel"))
    x, y = expected("gauss-seidel", 20, 0.05, X0)
    assert np.max(np.abs(node_columns(res, "rz") - x)) < 1e-14
    assert np.max(np.abs(node_columns(res, "T1") - y)) < 1e-14
    assert np.all(res["coupling_residual"] == 0.0)
    assert np.all(res["coupling_residual_rz"][1:] > 0.0)
    assert res.info["coupling"]["iterations_total"] == 20


def test_iterative_converges_to_the_implicit_coupling(tmp_path, toys):
    """Iterative scheme, tol = 1e-12 K: converges to the implicit (monolithic discrete) coupling
    x+ = (ea x + ga ec y)/(1 - ga gc), y+ = ec y + gc x+.

    Bound: the iteration contracts by q = ga gc; stopping at a change < tol leaves a per-step error
    < q/(1-q) tol / gc in x, accumulated over N = 20 contracting steps, so max error < N tol / (1 - q)
    (x and y are O(1e-2), so this is far below any physical scale).  Iteration counts and residuals
    must equal the numpy replica of the algorithm exactly (same arithmetic, 1e-15).
    """
    tol = 1e-12
    res = master.run(toy_scene(tmp_path, toys["s"], toys["t"], coupling="iterative",
                               extra=f"[run]\n" if False else "").with_overrides([f"run.coupling_tolerance={tol}"]))
    ea, ga, ec, gc = coefficients(0.05)
    q = ga * gc
    bound = 20 * tol / (1 - q)
    x, y = expected("iterative", 20, 0.05, X0)
    assert np.max(np.abs(node_columns(res, "rz") - x)) < bound
    assert np.max(np.abs(node_columns(res, "T1") - y)) < bound
    xr, yr, counts, residuals = replica_iterative(20, 0.05, X0, tol, 10)
    assert np.array_equal(res["coupling_iterations"][1:], counts)
    assert np.allclose(res["coupling_residual"][1:], residuals, rtol=0, atol=1e-15)
    assert np.max(np.abs(node_columns(res, "rz") - xr)) < 1e-15
    assert res.info["coupling"]["nonconverged_steps"] == 0
    assert np.all(res["coupling_residual"][1:] < tol)


def test_schemes_are_first_order_against_the_monolithic_ode(tmp_path, toys):
    """Against the exact monolithic solution z(t) = expm(M t) z0, M = [[-A, B], [D, -C]], every scheme
    (zero-order-hold exchange) is first order: the error max over the grid of max(|dx|, |dy|) at node 3,
    for H = 0.1, 0.05, 0.025 over [0, 1] s, has a fitted log-log slope within 0.1 of 1.  (The maximum
    over time is used because the x error of Jacobi changes sign near t = 1.)"""
    from scipy.linalg import expm
    M = np.array([[-1.0, 0.5], [0.8, -2.0]])
    Hs = [0.1, 0.05, 0.025]
    for scheme in ("jacobi", "gauss-seidel", "iterative"):
        errors = []
        for H in Hs:
            sc = toy_scene(tmp_path, toys["s"], toys["t"], coupling=scheme, step=H,
                           name=f"o{scheme}{H}").with_overrides(["run.coupling_tolerance=1e-13"])
            res = master.run(sc)
            assert res.time[-1] == pytest.approx(1.0, abs=1e-12)
            exact = np.array([expm(M * t) @ np.array([X0[2], 0.0]) for t in res.time])
            errors.append(max(np.max(np.abs(res["rz[3,3]"] - exact[:, 0])),
                              np.max(np.abs(res["T1[3]"] - exact[:, 1]))))
        slope = np.polyfit(np.log(Hs), np.log(errors), 1)[0]
        assert abs(slope - 1.0) < 0.1, (scheme, errors, slope)


def test_midpoint_input_hold_makes_every_scheme_second_order(tmp_path, toys):
    """run.input_hold = "midpoint" (orchestrator/master.py docstring): each FMU holds the value at the middle
    of the step (interpolated where the step-end value is known, else extrapolated from the last two
    communication points), so the exchanged loads are integrated by the trapezoidal / midpoint rule.
    Against the exact monolithic solution expm(M t) z0 (as in the first-order test above), the error for
    H = 0.1, 0.05, 0.025 over [0, 1] s has a fitted log-log slope within 0.2 of 2 for every scheme (the first
    step holds u_0: its O(H^2) local error does not lower the global order; measured 1.94, 1.94, 2.00), and at
    H = 0.025 it is below a fifth of the constant hold's error (measured 0.11, 0.09, 0.013).  Jacobi and
    Gauss-Seidel give the same maximum: it is the thermal error of the early steps, where both hold the same
    extrapolated rz."""
    from scipy.linalg import expm
    M = np.array([[-1.0, 0.5], [0.8, -2.0]])
    Hs = [0.1, 0.05, 0.025]

    def error(scheme, H, hold):
        sc = toy_scene(tmp_path, toys["s"], toys["t"], coupling=scheme, step=H,
                       name=f"m{scheme}{H}{hold}").with_overrides(["run.coupling_tolerance=1e-13",
                                                                    f"run.input_hold={hold}"])
        res = master.run(sc)
        exact = np.array([expm(M * t) @ np.array([X0[2], 0.0]) for t in res.time])
        return max(np.max(np.abs(res["rz[3,3]"] - exact[:, 0])), np.max(np.abs(res["T1[3]"] - exact[:, 1])))

    for scheme in ("jacobi", "gauss-seidel", "iterative"):
        errors = [error(scheme, H, "midpoint") for H in Hs]
        slope = np.polyfit(np.log(Hs), np.log(errors), 1)[0]
        assert abs(slope - 2.0) < 0.2, (scheme, errors, slope)
        ratio = errors[-1] / error(scheme, Hs[-1], "constant")
        print(f"{scheme}: midpoint errors {errors}, slope {slope:.2f}, ratio to constant at H = 0.025: {ratio:.3f}")
        assert ratio < 0.2, scheme


def test_iterative_nonconvergence_is_counted_and_warned(tmp_path, toys):
    """coupling_max_iterations = 2 with tol = 1e-14 K: the replica predicts which steps stop at the limit
    with a residual >= tol; run.json must count exactly those, the CSV records the residuals, and a
    RuntimeWarning names the count (non-convergence is reported, not hidden)."""
    tol, kmax = 1e-14, 2
    sc = toy_scene(tmp_path, toys["s"], toys["t"], coupling="iterative").with_overrides(
        [f"run.coupling_tolerance={tol}", f"run.coupling_max_iterations={kmax}"])
    with pytest.warns(RuntimeWarning, match="did not converge") as record:
        res = master.run(sc, tmp_path / "out")
    _, _, counts, residuals = replica_iterative(20, 0.05, X0, tol, kmax)
    predicted = int(np.sum(residuals >= tol))
    assert predicted > 0
    assert res.info["coupling"]["nonconverged_steps"] == predicted
    assert f"in {predicted} of 20 steps" in str(record[0].message)
    info = json.loads((tmp_path / "out" / "run.json").read_text())
    assert info["coupling"]["nonconverged_steps"] == predicted
    assert info["warnings"] and info["status"] == "completed"
    assert np.allclose(res["coupling_residual"][1:], residuals, rtol=0, atol=1e-15)


def test_one_way_heating_leaves_rz_unconnected(tmp_path, toys):
    """One-way: the thermal FMU keeps its start rz[k,3] = 0.7, so y' = -C y + 0.7 D has the exact solution
    y(t) = 0.7 D/C (1 - e^{-Ct}) (ZOH of a constant input is exact), to 1e-14.  The structure is loaded
    by it (Gauss-Seidel: x+ = ea x + ga y+).  boom_length is still connected: T0 = 290 + E L(t_n)."""
    res = master.run(toy_scene(tmp_path, toys["s"], toys["t"], heating="one-way"))
    t = res.time
    y_exact = 0.7 * 0.8 / 2.0 * (1 - np.exp(-2.0 * t))
    assert np.max(np.abs(res["T1[2]"] - y_exact)) < 1e-14
    ea, ga, _, _ = coefficients(0.05)
    x = [X0[1]]
    for n in range(20):
        x.append(ea * x[-1] + ga * y_exact[n + 1])
    assert np.max(np.abs(res["rz[2,3]"] - np.array(x))) < 1e-14
    conn = res.info["connections"]["structural->thermal"]
    assert conn == ["boom_length", "boom_length_rate"]
    assert res["T0[1]"][5] == pytest.approx(290.0 + 10.0 * (0.1 + 0.2 * 4 * 0.05), abs=1e-12)


def test_heating_off_loads_no_thermal_fmu(tmp_path, toys):
    """Heating off: the thermal FMU is not loaded (heating.fmu names a missing file and nothing fails),
    the structural FMU receives effects.heating = "off" (its heating_on output is 0), and with no load
    x(t) = x0 e^{-At} exactly.  The explicit heating.* keys are dormant and reported as ignored."""
    sc = toy_scene(tmp_path, toys["s"], tmp_path / "missing.fmu", heating="off",
                   extra="solar_flux = 1000.0")
    res = master.run(sc)
    assert list(res.info["fmus"]) == ["structural"]
    assert res.info["fmus"]["structural"]["start_values"]["effects.heating"] == "off"
    assert np.all(res["heating_on"] == 0)
    assert "T1[1]" not in res and "coupling_residual" not in res
    assert np.max(np.abs(res["rz[3,3]"] - 0.03 * np.exp(-res.time))) < 1e-15
    assert res.info["scene"]["ignored"] == ["heating.fmu", "heating.solar_flux"]


def test_parameters_reach_the_fmus(tmp_path, toys):
    """heating.solar_flux = 2700 W/m2 doubles the toy's gain D (D = 0.8 S0/1350): Gauss-Seidel recurrence
    with D = 1.6 to 1e-14; boom.initial_length = 0.5 and deployment.speed = 0.1 give
    boom_length = 0.5 + 0.1 t."""
    sc = toy_scene(tmp_path, toys["s"], toys["t"], extra="solar_flux = 2700.0\n[boom]\n"
                   if False else "solar_flux = 2700.0").with_overrides(
        ["boom.initial_length=0.5", "deployment.speed=0.1"])
    res = master.run(sc)
    x, y = expected("gauss-seidel", 20, 0.05, X0, D=1.6)
    assert np.max(np.abs(node_columns(res, "T1") - y)) < 1e-14
    assert np.max(np.abs(res["boom_length"] - (0.5 + 0.1 * res.time))) < 1e-14
    assert res.info["fmus"]["thermal"]["start_values"] == {"heating.solar_flux": 2700.0}


def test_explicit_key_no_fmu_takes_is_an_error(tmp_path, toys):
    """An explicit key that no loaded FMU declares (the toys have no boom.tip_mass) is an error naming it."""
    sc = toy_scene(tmp_path, toys["s"], toys["t"]).with_overrides(["boom.tip_mass=2.0"])
    with pytest.raises(InputError, match=r"boom\.tip_mass: no loaded FMU takes this key"):
        master.run(sc)


def test_parameter_type_mismatch_names_the_key(tmp_path, toys):
    """A toy declaring deployment.speed as Integer: the scene's float cannot be sent; the error names
    the key, the FMU and the declared type."""
    bad = build_toy(toys["dir"], "structure", types={"deployment.speed": "Integer"})
    sc = toy_scene(tmp_path, bad, toys["t"]).with_overrides(["deployment.speed=0.3"])
    with pytest.raises(InterfaceError, match=r"deployment\.speed: .*declares it Integer"):
        master.run(sc)


@pytest.mark.parametrize("variant, pattern", [
    (dict(skip=["rz[2,3]"]), r"thermal FMU .* has no variable 'rz\[2,3\]'"),
    (dict(causality={"boom_length": "output"}), r"'boom_length' has causality 'output', expected 'input'"),
    (dict(types={"T1[2]": "Integer"}), r"'T1\[2\]' is Integer, expected Real"),
    (dict(nodes=4), r"'T0\[4\]': it is built for more nodes than boom.elements \+ 1 = 3"),
    (dict(skip=["T2[3]"]), r"has no variable 'T2\[3\]'"),
])
def test_swapped_thermal_fmu_interface_is_checked(tmp_path, toys, variant, pattern):
    """heating.fmu swaps in another thermal FMU: each interface defect is an InterfaceError (an
    InputError, exit 2 in the CLI) naming the variable, raised before anything runs."""
    bad = build_toy(toys["dir"], "thermal", **variant)
    with pytest.raises(InterfaceError, match=pattern):
        master.run(toy_scene(tmp_path, toys["s"], bad), tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_one_way_does_not_need_rz_inputs(tmp_path, toys):
    """One-way heating connects no rz, so a thermal FMU without rz[2,3] is acceptable there."""
    ok = build_toy(toys["dir"], "thermal", skip=["rz[2,3]"])
    res = master.run(toy_scene(tmp_path, toys["s"], ok, heating="one-way"))
    assert res.status == "completed"


def test_structure_node_count_must_match_elements(tmp_path, toys):
    """boom.elements = 2 needs 3 nodes; a 4-node structural FMU is rejected naming boom.elements."""
    bad = build_toy(toys["dir"], "structure", nodes=4)
    with pytest.raises(InterfaceError, match=r"boom\.elements = 2 but the structural FMU .* has 4 nodes"):
        master.run(toy_scene(tmp_path, bad, toys["t"]))


def test_missing_or_invalid_fmu_names_the_key(tmp_path, toys):
    """A missing file or a file that is not an FMU is an InputError naming heating.fmu / boom.fmu."""
    with pytest.raises(InputError, match=r"heating\.fmu: no such FMU file"):
        master.run(toy_scene(tmp_path, toys["s"], tmp_path / "nope.fmu"))
    junk = tmp_path / "junk.fmu"
    junk.write_text("not a zip")
    with pytest.raises(InputError, match=r"boom\.fmu: .* is not a valid FMU"):
        master.run(toy_scene(tmp_path, junk, toys["t"]))


def test_iterative_needs_state_support(tmp_path, toys):
    """A thermal FMU without canGetAndSetFMUstate cannot be iterated: InputError naming run.coupling."""
    nostate = build_toy(toys["dir"], "thermal", state=False)
    with pytest.raises(InputError, match=r"run\.coupling = 'iterative' needs FMU state"):
        master.run(toy_scene(tmp_path, toys["s"], nostate, coupling="iterative"))
    assert master.run(toy_scene(tmp_path, toys["s"], nostate)).status == "completed"


def test_prescribed_heating_connects_only_declared_inputs(tmp_path, toys):
    """Prescribed: the thermal inputs are optional.  A thermal toy with no inputs runs, nothing is sent
    to it, and its T1 follows y' = -C y + 0.7 D from its own start rz (exact as in one-way, 1e-14).
    A thermal output named like a structural output (boom_length) is recorded under role prefixes."""
    names = [f"rz[{k},{i}]" for k in range(1, 4) for i in range(1, 4)] + ["boom_length_rate"]
    presc = build_toy(toys["dir"], "thermal", skip=names, causality={"boom_length": "output"})
    res = master.run(toy_scene(tmp_path, toys["s"], presc, heating="prescribed"))
    assert res.info["connections"]["structural->thermal"] == []
    y_exact = 0.7 * 0.8 / 2.0 * (1 - np.exp(-2.0 * res.time))
    assert np.max(np.abs(res["T1[1]"] - y_exact)) < 1e-14
    assert "structural.boom_length" in res and "thermal.boom_length" in res and "boom_length" not in res


def test_fmu_failure_mid_run_keeps_results(tmp_path, toys):
    """The structure raises in do_step at t = 0.5 s: SimulationError with time 0.5, role structural and
    the FMU's own message; results.csv keeps the 11 rows t = 0..0.5 (equal to the Gauss-Seidel
    recurrence, 1e-14) and run.json says failed, with time and message."""
    failing = build_toy(toys["dir"], "structure", fail_at=0.5)
    out = tmp_path / "out"
    with pytest.raises(SimulationError) as err:
        master.run(toy_scene(tmp_path, failing, toys["t"]), out)
    e = err.value
    assert e.time == pytest.approx(0.5) and e.role == "structural"
    assert "toy Newton iteration diverged at t = 0.5 s" in str(e)
    assert "t = 0.5 s" in str(e)
    saved = Results.load(out)
    assert len(saved.time) == 11 and saved.time[-1] == pytest.approx(0.5)
    x, _ = expected("gauss-seidel", 10, 0.05, X0)
    assert np.max(np.abs(node_columns(saved, "rz") - x)) < 1e-14
    info = json.loads((out / "run.json").read_text())
    assert info["status"] == "failed"
    assert info["error"]["time"] == pytest.approx(0.5)
    assert "toy Newton iteration diverged" in info["error"]["message"]
    assert info["steps"]["done"] == 10
    assert len(e.results.time) == 11


def test_fmu_rejecting_its_parameters_is_bad_input(tmp_path, toys):
    """A ValueError raised by an FMU while initialising (the kernels' way to reject a parameter) is an
    InputError carrying the FMU's message, which names the key."""
    picky = build_toy(toys["dir"], "thermal", max_flux=2000.0)
    sc = toy_scene(tmp_path, toys["s"], picky, extra="solar_flux = 2700.0")
    with pytest.raises(InputError, match=r"rejected the scene: heating\.solar_flux must be <= 2000"):
        master.run(sc)


def test_csv_is_flushed_during_the_run(tmp_path, toys):
    """Read results.csv from the progress callback mid-run: it already holds every row up to the
    current time, equal (exactly: 17 significant digits) to the Gauss-Seidel recurrence."""
    out = tmp_path / "out"
    seen = []
    x, y = expected("gauss-seidel", 20, 0.05, X0)

    def peek(t, end):
        if abs(t - 0.5) < 1e-9:
            saved = Results.load(out)
            seen.append(len(saved.time))
            assert np.max(np.abs(node_columns(saved, "rz") - x[:11])) < 1e-14
            assert json.loads((out / "run.json").read_text())["status"] == "running"

    master.run(toy_scene(tmp_path, toys["s"], toys["t"]), out, progress=peek)
    assert seen == [11]


def test_results_round_trip_and_run_json(tmp_path, toys):
    """Results.load(dir) equals the in-memory results exactly (17 significant digits round-trip float64),
    headers with commas (rz[1,3]) are quoted, and run.json records FMUs (path, GUID), wall times and the
    Newton statistics of the toy's newton_iterations = 1 + (n mod 3) at t_n = n H: total over n = 1..20
    is 39, max 3."""
    out = tmp_path / "out"
    res = master.run(toy_scene(tmp_path, toys["s"], toys["t"]), out)
    saved = Results.load(out)
    assert saved.columns == res.columns
    assert np.array_equal(saved.data, res.data)
    assert '"rz[1,3]"' in (out / "results.csv").read_text().splitlines()[0]
    info = saved.info
    assert info["status"] == "completed"
    assert info["fmus"]["thermal"]["guid"] == fmpy.read_model_description(str(toys["t"])).guid
    assert info["fmus"]["structural"]["path"] == str(Path(toys["s"]).resolve())
    assert info["newton"] == {"total": sum(1 + n % 3 for n in range(1, 21)), "max": 3,
                              "mean": sum(1 + n % 3 for n in range(1, 21)) / 20}
    assert info["constraint_residual_max"] == pytest.approx(2e-13)
    wt = info["wall_time"]
    assert set(wt["do_step"]) == {"structural", "thermal"} and wt["total"] >= wt["loop"] > 0
    assert 0.0 <= wt["master_overhead_fraction"] <= 1.0


def test_output_step_and_clipped_last_step(tmp_path, toys):
    """run.output_step = 0.1 records every second step; end_time = 0.52 with H = 0.05 ends with a
    0.02 s step.  Expected: times 0, 0.1, ..., 0.5, 0.52 and the Gauss-Seidel recurrence with the last
    step's own coefficients (1e-14)."""
    sc = toy_scene(tmp_path, toys["s"], toys["t"], end_time=0.52).with_overrides(["run.output_step=0.1"])
    res = master.run(sc)
    assert np.allclose(res.time, [0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.52], rtol=0, atol=1e-12)
    x, y = expected("gauss-seidel", 10, 0.05, X0)
    ea, ga, ec, gc = coefficients(0.02)
    y_last = ec * y[-1] + gc * x[-1]
    x_last = ea * x[-1] + ga * y_last
    assert np.max(np.abs(node_columns(res, "rz")[-1] - x_last)) < 1e-14
    assert np.max(np.abs(node_columns(res, "rz")[:-1] - x[::2])) < 1e-14


@pytest.mark.parametrize("H, end", [(0.01, 100.0), (0.04, 100.0), (0.05, 0.52), (1.0 / 3.0, 10.0)])
def test_step_sizes_land_on_the_next_communication_point(H, end):
    """master._steps: t_n + H_n == t_{n+1} exactly for every step (the step size passed to fmi2DoStep is the
    floating-point difference of the communication points, as libcosim passes it, not H itself), the points
    are the correctly rounded (n H_ns) / 1e9 when H is a whole number of nanoseconds, and the last step
    ends at end_time.  Source: exact arithmetic (Sterbenz: t_{n+1} - t_n is exact for t_{n+1} <= 2 t_n)."""
    steps = master._steps(end, H)
    t_next = [t for t, _ in steps[1:]] + [end]
    assert all(t + h == tn for (t, h), tn in zip(steps, t_next))
    h_ns = round(H * 1e9)
    if h_ns / 1e9 == H:
        assert [t for t, _ in steps] == [(i * h_ns) / 1e9 for i in range(len(steps))]
        assert sum(h != H for _, h in steps) > 0      # the sizes do differ from H in the last bit


# ------------------------------------------------------------------------------------------------
# Integration: the project's FMUs, built on demand into a private cache (a failing build fails)
# ------------------------------------------------------------------------------------------------
INTEGRATION_ELEMENTS = 2      # smallest mesh: the orchestrator is under test here, not the physics


@pytest.fixture(scope="module")
def real_fmus(shared_cache):
    from orchestrator import fmu_cache
    root = shared_cache
    # a build that fails is a defect of the project, never a reason to skip (issue 16)
    paths = fmu_cache.built_fmus(["BoomStructure", "BoomThermal"], INTEGRATION_ELEMENTS, root)
    return root, paths


def _as_python(var):
    from orchestrator.scene import _as_start
    return _as_start(var)


@pytest.mark.integration
def test_scene_defaults_equal_the_fmus_start_values(real_fmus):
    """Every FMU parameter is a scene key, and its modelDescription start value equals the scene
    default (the scene duplicates the FMUs' defaults; this catches drift).  boom.elements is the
    build's element count."""
    from orchestrator.scene import SCHEMA
    _, paths = real_fmus
    for name, path in paths.items():
        md = fmpy.read_model_description(str(path), validate=False)
        for v in md.modelVariables:
            if v.causality != "parameter":
                continue
            section, _, key = v.name.partition(".")
            assert key in SCHEMA.get(section, {}), f"{name}: parameter {v.name} is no scene key"
            expected_default = INTEGRATION_ELEMENTS if v.name == "boom.elements" else SCHEMA[section][key].default
            assert _as_python(v) == expected_default, (name, v.name, v.start)


@pytest.mark.integration
@pytest.mark.parametrize("name", sorted(p.name for p in (Path(__file__).resolve().parents[1] / "scenes").glob("*.toml")))
def test_every_shipped_scene_fits_the_real_fmus(real_fmus, name):
    """Every explicit key of every shipped scene is taken by the FMUs that scene loads (plan only, nothing
    run): resolve_fmus + plan_connections + start_values succeed on the project FMUs."""
    root, _ = real_fmus
    scene = load_scene(Path(__file__).resolve().parents[1] / "scenes" / name,
                       [f"boom.elements={INTEGRATION_ELEMENTS}"])
    fmus = master.resolve_fmus(scene, root)
    parts = {role: master.Participant(role, path, key) for role, (path, key) in fmus.items()}
    master.plan_connections(scene, parts)
    start = scene.start_values({r: p.md for r, p in parts.items()})
    assert start["structural"]["effects.heating"] == scene["effects.heating"]


@pytest.mark.integration
def test_real_fmus_run_coupled(real_fmus, tmp_path):
    """default.toml (coupled, free hub, 3 rpm) for 3 communication steps on the 2-element FMUs: it completes,
    records the contract's columns, starts from the scene's initial state (T0 = 290 K everywhere,
    L = 0.1 m, T1 = 0) and run.json carries GUIDs, Newton statistics and the overhead split."""
    root, paths = real_fmus
    scene = load_scene(Path(__file__).resolve().parents[1] / "scenes" / "default.toml",
                       [f"boom.elements={INTEGRATION_ELEMENTS}", "run.end_time=0.03",
                        "run.communication_step=0.01"])
    res = master.run(scene, tmp_path / "out", cache=root)
    assert res.status == "completed" and len(res.time) == 4
    nodes = INTEGRATION_ELEMENTS + 1
    for col in ("tip_deflection_z", "tip_deflection_y", "hub_attitude_angle", f"rz[{nodes},3]", f"T0[{nodes}]",
                "newton_iterations", "coupling_residual", "shadowed_nodes"):
        assert col in res, col
    assert np.all(np.array([res[f"T0[{k}]"][0] for k in range(1, nodes + 1)]) == 290.0)
    assert res["boom_length"][0] == pytest.approx(0.1, abs=1e-15)
    assert all(res[f"T1[{k}]"][0] == 0.0 for k in range(1, nodes + 1))
    info = res.info
    assert info["fmus"]["thermal"]["guid"] == fmpy.read_model_description(str(paths["BoomThermal"])).guid
    assert info["newton"]["total"] >= 3
    assert info["wall_time"]["do_step"]["structural"] > 0


def _run_info(scene, root):
    """run.json content of a run, also when a kernel fails mid-run (the wiring is what is checked)."""
    try:
        return master.run(scene, cache=root).info
    except SimulationError as exc:
        return exc.results.info


@pytest.mark.integration
def test_real_fmus_heating_off_and_one_way(real_fmus):
    """Heating off loads only BoomStructure (effects.heating = "off" sent); one-way connects
    boom_length and boom_length_rate but no rz.  (Checked on run.json, which is written even if a
    kernel fails: this test is about the wiring.)"""
    root, _ = real_fmus
    base = Path(__file__).resolve().parents[1] / "scenes"
    off = _run_info(load_scene(base / "deploy_noheat_0rpm.toml",
                               [f"boom.elements={INTEGRATION_ELEMENTS}", "run.end_time=0.02"]), root)
    assert list(off["fmus"]) == ["structural"]
    assert off["fmus"]["structural"]["start_values"]["effects.heating"] == "off"
    one = _run_info(load_scene(base / "deploy_beta0_0rpm.toml",
                               [f"boom.elements={INTEGRATION_ELEMENTS}", "run.end_time=0.02",
                                "run.communication_step=0.01", "effects.heating=one-way"]), root)
    assert one["connections"]["structural->thermal"] == ["boom_length", "boom_length_rate"]
    assert len(one["connections"]["thermal->structural"]) == 3 * (INTEGRATION_ELEMENTS + 1)


@pytest.mark.integration
def test_fmu_cache_reuses_builds(real_fmus):
    """A second request for the same element count and sources builds nothing: same files, same mtimes,
    under fmus/<source hash prefix>/<python tag>/n<elements>/.  (Skipped if the sources change during the test,
    which only happens while developers edit the kernels: then a rebuild is the right answer.)"""
    from orchestrator import fmu_cache
    root, paths = real_fmus
    build = fmu_cache.load_build_module()
    digest = build.source_hash()
    first = fmu_cache.built_fmus(list(paths), INTEGRATION_ELEMENTS, root)
    before = {n: p.stat().st_mtime_ns for n, p in first.items()}
    again = fmu_cache.built_fmus(list(paths), INTEGRATION_ELEMENTS, root)
    if build.source_hash() != digest:
        pytest.skip("FMU sources changed during the test")
    assert again == first
    assert {n: p.stat().st_mtime_ns for n, p in again.items()} == before
    prefix = digest[:fmu_cache.HASH_PREFIX]
    tag = fmu_cache.python_tag()
    assert all(p.parent == root / "fmus" / prefix / tag / f"n{INTEGRATION_ELEMENTS}" for p in again.values())


# ------------------------------------------------------------------------------------------------
# FMU cache: atomic publication under concurrency
# ------------------------------------------------------------------------------------------------
def _unpack_worker(args):
    from orchestrator import fmu_cache
    fmu, root = args
    return str(fmu_cache.unpacked(Path(fmu), Path(root)))


def test_concurrent_unpacking_publishes_one_complete_folder(tmp_path, toys):
    """Four processes unpack the same FMU into one cache at once: all get the same folder, it holds
    every file of the zip byte for byte, and no temporary folder is left behind."""
    import multiprocessing as mp
    import zipfile
    root = tmp_path / "shared"
    with mp.get_context("spawn").Pool(4) as pool:
        got = pool.map(_unpack_worker, [(str(toys["t"]), str(root))] * 4)
    assert len(set(got)) == 1
    folder = Path(got[0])
    with zipfile.ZipFile(toys["t"]) as z:
        for item in z.infolist():
            if not item.is_dir():
                assert (folder / item.filename).read_bytes() == z.read(item.filename)
    assert sorted(p.name for p in folder.parent.iterdir()) == [".lib", folder.name]


def test_identical_fmu_binaries_are_mapped_once(tmp_path, toys):
    """Two different toy FMUs ship the same pythonfmu binary under different names: unpacked, both are
    hard links to one file, and after running both (plus a third) in this process the loader has
    mapped that binary from the cache exactly once (one (device, inode) in /proc/self/maps among the
    mapped files with the toys' bytes)."""
    from orchestrator import fmu_cache
    if not Path("/proc/self/maps").exists():
        pytest.skip("needs /proc/self/maps (Linux)")
    root = Path(os.environ["BOOMSIM_CACHE"])
    other = build_toy(toys["dir"], "thermal", E=11.0)
    libs = [next((fmu_cache.unpacked(f, root) / "binaries").rglob("*.so")) for f in (toys["t"], other)]
    assert libs[0].name != libs[1].name
    assert libs[0].stat().st_ino == libs[1].stat().st_ino
    for thermal in (toys["t"], other):
        master.run(toy_scene(tmp_path, toys["s"], thermal))
    mapped = set()
    toy_binary = libs[0].read_bytes()       # the project FMUs' binary differs (build_fmus links it to libpython)
    for line in Path("/proc/self/maps").read_text().splitlines():
        fields = line.split(maxsplit=5)
        if len(fields) == 6 and fields[5].startswith(str(root)) and fields[5].endswith(".so") \
                and Path(fields[5]).read_bytes() == toy_binary:
            mapped.add((fields[3], fields[4]))
    assert len(mapped) == 1, mapped


def test_concurrent_builds_publish_complete_files(tmp_path, monkeypatch):
    """Four threads ask a cold cache for the same FMUs; a stub build_fmus writes each FMU slowly in
    chunks.  Every caller gets the same paths, every file is complete (the stub's full content), and
    no temporary build folder is left: builds go to private folders and are published by os.replace."""
    import sys
    import threading
    import time
    from types import SimpleNamespace
    from orchestrator import fmu_cache
    chunk, chunks = b"x" * 4096, 50
    calls = []

    def build_all(elements, out_dir, only):
        calls.append(tuple(only))
        out = {}
        for name in only:
            p = Path(out_dir) / f"{name}.fmu"
            with open(p, "wb") as f:
                for _ in range(chunks):
                    f.write(chunk)
                    f.flush()
                    time.sleep(0.0005)
            out[name] = p
        return out

    monkeypatch.setitem(sys.modules, "build_fmus",
                        SimpleNamespace(build_all=build_all, source_hash=lambda: "ab" * 32, __file__="stub"))
    root = tmp_path / "cache"
    results = []
    names = ["BoomStructure", "BoomThermal"]
    threads = [threading.Thread(target=lambda: results.append(fmu_cache.built_fmus(names, 3, root)))
               for _ in range(4)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    assert len(results) == 4 and all(r == results[0] for r in results)
    for p in results[0].values():
        assert p.read_bytes() == chunk * chunks
        assert p.parent == root / "fmus" / ("ab" * 8) / fmu_cache.python_tag() / "n3"
    assert 1 <= len(calls) <= 4
    assert not [p for p in root.iterdir() if p.name.startswith(".build-")]
    assert fmu_cache.built_fmus(names, 3, root) == results[0] and len(calls) <= 4


def test_fmu_cache_keys_builds_by_interpreter(tmp_path, monkeypatch):
    """A built FMU carries its interpreter (bytecode of that version, its libpython in the binary, its
    site-packages in boomsim_python.json): another Python sharing BOOMSIM_CACHE must get its own build.
    With python_identity monkeypatched, a second interpreter (another version, implementation, ABI,
    platform or prefix) builds into another folder; the same identity again reuses the first build."""
    import sys
    from types import SimpleNamespace
    from orchestrator import fmu_cache
    calls = []

    def build_all(elements, out_dir, only):
        calls.append(fmu_cache.python_identity()["version"])
        out = {}
        for name in only:
            out[name] = Path(out_dir) / f"{name}.fmu"
            out[name].write_bytes(f"built by {calls[-1]}".encode())
        return out

    monkeypatch.setitem(sys.modules, "build_fmus",
                        SimpleNamespace(build_all=build_all, source_hash=lambda: "ef" * 32, __file__="stub"))
    here = fmu_cache.python_identity()
    assert here["version"] == "%d.%d" % sys.version_info[:2] and here["cache_tag"] == sys.implementation.cache_tag
    root = tmp_path / "cache"
    first = fmu_cache.built_fmus(["BoomStructure"], 3, root)["BoomStructure"]
    assert first.parent.parent.name == fmu_cache.python_tag(here) and len(calls) == 1
    others = [dict(here, version="3.99", cache_tag="cpython-399", soname="libpython3.99.so.1.0"),
              dict(here, implementation="pypy", cache_tag="pypy311"), dict(here, abiflags="t"),
              dict(here, platform="macosx-14.0-arm64"), dict(here, prefix="/opt/another-venv")]
    folders = {first.parent}
    for i, other in enumerate(others, 2):
        monkeypatch.setattr(fmu_cache, "python_identity", lambda other=other: other)
        path = fmu_cache.built_fmus(["BoomStructure"], 3, root)["BoomStructure"]
        assert len(calls) == i and path.parent not in folders, other
        folders.add(path.parent)
        assert fmu_cache.built_fmus(["BoomStructure"], 3, root)["BoomStructure"] == path and len(calls) == i
    monkeypatch.setattr(fmu_cache, "python_identity", lambda: dict(here))
    assert fmu_cache.built_fmus(["BoomStructure"], 3, root)["BoomStructure"] == first
    assert len(calls) == len(others) + 1 and first.read_bytes() == f"built by {here['version']}".encode()
    assert fmu_cache.python_tag(dict(here)) == fmu_cache.python_tag(here)


@pytest.mark.integration
def test_real_alternative_thermal_fmus(real_fmus):
    """heating = "prescribed" loads BoomThermalPrescribed: with prescribed_T1 = 2 K the recorded T1 is 2 K
    at every node but the root (0 there, the FMU's documented rule) from the first step on.
    heating.fmu = "BoomThermalQuasiSteady" (a built FMU's name) swaps in that FMU, checked against the
    thermal interface like any other."""
    from orchestrator import fmu_cache
    root, _ = real_fmus
    fmu_cache.built_fmus(["BoomThermalPrescribed", "BoomThermalQuasiSteady"], INTEGRATION_ELEMENTS, root)
    base = Path(__file__).resolve().parents[1] / "scenes"
    common = [f"boom.elements={INTEGRATION_ELEMENTS}", "run.end_time=0.02", "run.communication_step=0.01"]
    presc = master.run(load_scene(base / "heated_cantilever.toml",
                                  common + ["effects.heating=prescribed", "heating.prescribed_T1=2.0"]), cache=root)
    assert presc.info["fmus"]["thermal"]["model_name"] == "BoomThermalPrescribed"
    nodes = INTEGRATION_ELEMENTS + 1
    for k in range(2, nodes + 1):
        assert np.all(presc[f"T1[{k}]"][1:] == 2.0)
    assert np.all(presc["T1[1]"] == 0.0)
    quasi = _run_info(load_scene(base / "heated_cantilever.toml",
                                 common + ["heating.fmu=BoomThermalQuasiSteady"]), root)
    assert quasi["fmus"]["thermal"]["model_name"] == "BoomThermalQuasiSteady"
    assert len(quasi["connections"]["structural->thermal"]) == 2 + 3 * nodes


def test_a_failing_build_is_reported_in_one_line(tmp_path, monkeypatch):
    """build_fmus.build_all raising (its child build failed) becomes a BuildError whose message names
    what was built and ends with the build's last line; nothing is published into the cache."""
    import sys
    from types import SimpleNamespace
    from orchestrator import fmu_cache
    from orchestrator.errors import BuildError

    def build_all(elements, out_dir, only):
        raise RuntimeError("building BoomStructure failed (exit 1):\nTraceback ...\nValueError: bad kernel")

    monkeypatch.setitem(sys.modules, "build_fmus",
                        SimpleNamespace(build_all=build_all, source_hash=lambda: "cd" * 32, __file__="stub"))
    with pytest.raises(BuildError, match=r"building BoomStructure for 4 elements failed: ValueError: bad kernel"):
        fmu_cache.built_fmus(["BoomStructure"], 4, tmp_path / "c")
    assert not list((tmp_path / "c" / "fmus" / ("cd" * 8) / fmu_cache.python_tag() / "n4").iterdir())


def test_pythonfmu_exit_hook_is_safe_mid_process(tmp_path, toys):
    """The atexit hook that resets pythonfmu's static state (see master._release_pythonfmu_state; under
    valgrind it removes the use-after-free in finalizePythonInterpreter at exit) finds the symbol in
    the loaded toy library, may run while the process goes on, and a later run still gives the exact
    Gauss-Seidel recurrence (1e-14): pythonfmu re-creates its state on the next instantiation."""
    master.run(toy_scene(tmp_path, toys["s"], toys["t"]))
    assert any(hasattr(dll, "finalizePythonInterpreter") for dll in master._LIBRARIES.values())
    master._release_pythonfmu_state()
    res = master.run(toy_scene(tmp_path, toys["s"], toys["t"]))
    x, _ = expected("gauss-seidel", 20, 0.05, X0)
    assert np.max(np.abs(node_columns(res, "rz") - x)) < 1e-14


def test_scheme_table_and_run_record_timer():
    """Issue 15, item 2: every run.coupling choice of the scene has its step function in coupling.SCHEMES (and
    no other); RunRecord.timed(role) charges the block to that role only, and leaves the role named when the
    call inside raises (the failure handler reports it); the names moved out of master are the same objects."""
    from orchestrator import coupling, fmi_host, run_record
    from orchestrator.scene import COUPLING_SCHEMES
    assert set(coupling.SCHEMES) == set(COUPLING_SCHEMES)
    assert master.Participant is fmi_host.Participant and master._LIBRARIES is fmi_host._LIBRARIES
    assert master._release_pythonfmu_state is fmi_host._release_pythonfmu_state
    rec = run_record.RunRecord({}, {"structural": None, "thermal": None}, ["time"], None, 0.0)
    with rec.timed("thermal"):
        sum(range(1000))
    assert rec.current["role"] == "thermal"
    assert rec.do_step["thermal"] > 0.0 and rec.do_step["structural"] == 0.0
    assert rec.fmu_state == {"structural": 0.0, "thermal": 0.0}
    with pytest.raises(RuntimeError):
        with rec.timed("structural", "fmu_state"):
            raise RuntimeError("inside the FMI call")
    assert rec.current["role"] == "structural" and rec.fmu_state["structural"] > 0.0


@pytest.mark.parametrize("rows", [0, 1, 4095, 4096, 4097, 3 * 4096 + 17])
def test_in_memory_rows_are_gathered_whole_and_in_order(rows):
    """A run without a folder keeps its rows in blocks of Recorder.CHUNK and gathers them into one array at the
    end, block by block, releasing each (peak memory measured in the commit message). Every row comes back,
    in order and bit for bit, across block boundaries; asking twice gives the same rows; no block is left."""
    from orchestrator.results import Recorder
    assert Recorder.CHUNK == 4096                  # the parametrised row counts sit on its boundaries
    columns = ["time", "a", "b"]
    rec = Recorder(columns)
    expected = np.column_stack([np.arange(rows) * 0.01, np.sqrt(np.arange(rows)), -np.arange(rows) / 3.0])
    for r in expected:
        rec.append(r)
    res = rec.results({"status": "completed"}, None)
    assert res.data.shape == (rows, 3) and np.array_equal(res.data, expected)
    assert np.array_equal(res["b"], expected[:, 2]) and res.info["status"] == "completed"
    assert rec._blocks == []
    assert np.array_equal(rec.results({}, None).data, expected)


def test_interrupted_in_memory_run_keeps_its_rows(tmp_path, toys):
    """A run without a folder interrupted mid-way (Ctrl-C, here the progress callback raising KeyboardInterrupt
    after 7 of 20 steps) loses no row: the KeyboardInterrupt carries the rows recorded so far as exc.results
    (the start row and 7 steps, times 0..0.35 s at 0.05 s), status "interrupted"."""
    def stop(t, end):
        if t >= 0.35 - 1e-12:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt) as caught:
        master.run(toy_scene(tmp_path, toys["s"], toys["t"]), progress=stop)
    res = caught.value.results
    assert res.info["status"] == "interrupted"
    assert np.allclose(res.time, np.arange(8) * 0.05, rtol=0, atol=1e-12) and len(res.columns) > 1
    assert np.all(np.isfinite(res.data))
