"""Scenes: the TOML description of one simulation case, validated once, then read-only.

A scene file has the sections of `SCHEMA` (``[run]``, ``[effects]``, ``[boom]``, ``[deployment]``, ``[hub]``,
``[heating]``, ``[solver]``); every key is optional and defaults to the paper's value (Shen, Li, Liu, Hu,
Table 1 and section 4: the free spacecraft deploying its boom from 0.1 m to 7.5 m, coupled heating).  Where
section 4 has two cases the default is the first: 0 rpm and beta = 0 deg (scenes/default.toml sets 3 rpm
and 80 deg, Fig. 7b).  The defaults equal the start values of the project FMUs (an integration test
checks it).  `load_scene` is the only reader of TOML.

FMU parameters carry the scene key as their name (``boom.tip_mass``), so `Scene.start_values` is a
name match against the modelDescriptions; the unit conversion of the two non-SI keys
(``hub.spin_rate_rpm``, ``heating.incidence_deg``) belongs to the FMUs, which declare them with these
names, and `Scene.spin_rate` / `Scene.incidence` give the SI values to the orchestrator.

Every key an FMU takes is a row of ``fmus/parameters.toml``, the one parameter table that the FMUs ship and read
too (``fmus.parameter_table``): its type, default, unit, range or choices come from there, and a value outside is
refused here in the same words as by the FMU's setter.  Only the master's own keys are written in `SCHEMA` below.

Keys the master consumes itself (never sent to an FMU): ``run.*``, ``boom.fmu`` and ``heating.fmu``
(replacement FMUs).  ``boom.elements`` (selects the FMU build) and ``effects.heating`` (selects the
thermal FMU) are used by the master and also sent to every FMU that declares them.
"""
from __future__ import annotations

import difflib
import math
import os
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any, Callable, Iterable, Mapping, NamedTuple

from .errors import InputError, SceneError

from fmus import parameter_table

COUPLING_SCHEMES = ("jacobi", "gauss-seidel", "iterative")
INPUT_HOLDS = ("constant", "midpoint")

#: The FMU parameters (every key but run.*, boom.fmu, heating.fmu): the rows of fmus/parameters.toml, the one table
#: the FMUs read too, so that a value is refused in the same words here and by the FMU's setter.
TABLE = parameter_table.ROWS
HUB_MODES = TABLE["effects.hub"].choices
SPIN_STARTS = TABLE["hub.spin_start"].choices
HEATING_MODES = TABLE["effects.heating"].choices
SECTION_SHAPES = TABLE["boom.section"].choices
ROOT_JOINTS = TABLE["boom.root_joint"].choices
BENDING_STRAINS = TABLE["boom.bending_strain"].choices

# Limits that keep every accepted scene at a bounded cost (exit 2 naming the key instead of a run that never ends).
MAX_ELEMENTS = int(TABLE["boom.elements"].maximum)          # why: the row's description
MAX_STEPS = 10_000_000          # communication steps per run: 1e5 s at 0.01 s; results stream, memory stays flat
MAX_WORK_PER_DO_STEP = 100_000  # = fmus.fmu_support.MAX_WORK_PER_DO_STEP (a test holds them equal): structural steps
                                # of solver.time_step (and thermal sub-steps of solver.thermal_max_step) one
                                # communication step may need
HUB_MASS_MIN = TABLE["hub.mass"].minimum                    # kg (why: the row's description)
SOLAR_FLUX_MAX = TABLE["heating.solar_flux"].maximum        # W/m2 (why: the row's description)

# Relative slack when checking that run.output_step is a whole number of communication steps:
# both come from decimal TOML literals, so their ratio is integral up to rounding of the last bit.
STEP_RATIO_RTOL = 1e-9


class Key(NamedTuple):
    """One scene key: Python type, default, admissibility check, the rule in words, unit, meaning."""

    type: type
    default: Any
    check: Callable[[Any], bool] | None
    rule: str
    unit: str
    doc: str


def _pos(v):
    return math.isfinite(v) and v > 0.0


def _nonneg(v):
    return math.isfinite(v) and v >= 0.0


def _choice(options):
    def check(v):
        return v in options
    check.options = options
    return check


def _K(type_, default, check, rule, unit, doc):
    return Key(type_, default, check, rule, unit, doc)


def _from_table(row: parameter_table.Row) -> Key:
    """The scene key of one parameters.toml row: its rules are the row's (``Row.admits``, ``Row.rule``)."""
    if row.choices:
        check = _choice(row.choices)
    elif row.type in ("bool", "str"):
        check = None
    else:
        check = row.admits
    return Key(row.python_type, row.python_type(row.default), check, row.rule(),
               "" if row.unit == "-" else row.unit, row.description)


# Section -> key -> Key.  The keys only the master owns are written here; the FMU parameters come from the table.
SCHEMA: dict[str, dict[str, Key]] = {
    "run": {
        "end_time": _K(float, 100.0, _pos, "> 0", "s", "simulated time span (section 4: 0-100 s)"),
        "communication_step": _K(float, 0.01, _pos, "> 0", "s", "co-simulation macro step"),
        "coupling": _K(str, "gauss-seidel", _choice(COUPLING_SCHEMES), "", "",
                       "coupling scheme: jacobi | gauss-seidel (thermal, then structure) | iterative"),
        "input_hold": _K(str, "constant", _choice(INPUT_HOLDS), "", "",
                         "exchanged values over a step: constant (latest value) | midpoint (second order)"),
        "coupling_tolerance": _K(float, 1e-6, _pos, "> 0", "K",
                                 "iterative coupling: stop when the exchanged temperatures change less"),
        "coupling_max_iterations": _K(int, 10, lambda v: v >= 1, ">= 1", "",
                                      "iterative coupling: structural passes per step at most"),
        "output_step": _K(float, 0.0, _nonneg, ">= 0", "s",
                          "recording interval, a multiple of communication_step (0: every step)"),
    },
    "effects": {}, "boom": {}, "deployment": {}, "hub": {}, "heating": {}, "solver": {},
}
for _row in TABLE.values():
    _section, _key = _row.key.split(".")
    SCHEMA[_section][_key] = _from_table(_row)
SCHEMA["boom"]["fmu"] = _K(str, "", None, "", "", "replacement structural FMU (path); empty: the built BoomStructure")
SCHEMA["heating"]["fmu"] = _K(str, "", None, "", "",
                              "replacement thermal FMU: a path, or the name of a built one (BoomThermalQuasiSteady)")
del _row, _section, _key

ALL_KEYS: tuple[str, ...] = tuple(f"{s}.{k}" for s, keys in SCHEMA.items() for k in keys)

# Keys only the master consumes (never sent to an FMU) ...
MASTER_ONLY = frozenset({f"run.{k}" for k in SCHEMA["run"]} | {"boom.fmu", "heating.fmu"})
# ... and keys the master uses that are also sent to every FMU declaring them (the structural FMU
# receives effects.heating = "off" when no thermal FMU is loaded).
MASTER_USED = frozenset({"boom.elements", "effects.heating"})
MASTER_KEYS = MASTER_ONLY | MASTER_USED
# Keys that name files: relative paths are resolved against the scene file's folder (TOML) or the
# current directory (overrides), once, at load time.
PATH_KEYS = ("boom.fmu", "heating.fmu")
TYPE_NAMES = {float: "a float", int: "an integer", bool: "a boolean", str: "a string"}
# Data of the heat conduction solution only (unused when temperatures are prescribed or heating is off).
THERMAL_MATERIAL_KEYS = ("boom.specific_heat", "boom.conductivity_axial", "boom.conductivity_circumferential",
                         "boom.absorptivity", "boom.emissivity", "solver.thermal_theta",
                         "solver.thermal_max_step", "solver.thermal_tolerance")


def _typename(value) -> str:
    if isinstance(value, dict):
        return "table"
    if isinstance(value, list):
        return "array"
    return type(value).__name__


def _did_you_mean(word: str, candidates: Iterable[str]) -> str:
    match = difflib.get_close_matches(word, list(candidates), n=1, cutoff=0.6)
    return f"; did you mean '{match[0]}'?" if match else ""


def _suggest_key(section: str, key: str) -> str:
    """Did-you-mean for an unknown key: first within its section, then the same key elsewhere."""
    hint = _did_you_mean(key, SCHEMA[section])
    if hint:
        return hint.replace("'", f"'{section}.", 1)
    elsewhere = [f"{s}.{key}" for s in SCHEMA if key in SCHEMA[s]]
    if elsewhere:
        return f"; did you mean '{elsewhere[0]}'?"
    return _did_you_mean(f"{section}.{key}", ALL_KEYS)


def _coerce(name: str, value: Any) -> Any:
    """Check the type of one value against the schema; ints are accepted for floats."""
    spec = SCHEMA[name.split(".")[0]][name.split(".")[1]]
    expected = spec.type
    unit = f" [{spec.unit}]" if spec.unit else ""
    ok = isinstance(value, expected) and not (expected is not bool and isinstance(value, bool))
    if expected is float and isinstance(value, int) and not isinstance(value, bool):
        value, ok = float(value), True
    if not ok:
        raise SceneError(f"{name}: expected {TYPE_NAMES[expected]}{unit}, got {value!r} ({_typename(value)})")
    return value


def _check_value(name: str, value: Any) -> None:
    row = TABLE.get(name)
    if row is not None:        # an FMU parameter: the table's rule and message (the FMU's setter gives the same)
        problem = row.problem(value)
        if problem:
            raise SceneError(problem + (_did_you_mean(value, row.choices) if row.choices else ""))
        return
    section, key = name.split(".")
    spec = SCHEMA[section][key]
    if spec.check is None or spec.check(value):
        return
    options = getattr(spec.check, "options", None)
    if options is not None:
        choices = ", ".join(f'"{o}"' for o in options)
        raise SceneError(f'{name} must be one of {choices}, got "{value}"{_did_you_mean(value, options)}')
    unit = f" {spec.unit}" if spec.unit and spec.rule.startswith(("<", ">")) else ""
    raise SceneError(f"{name} must be {spec.rule}{unit}, got {value!r}")


def _resolve_path(value: str, base: Path) -> str:
    """Absolute path for a file-naming key; a bare name without suffix (a built FMU's name) stays as is."""
    if not value or ("/" not in value and os.sep not in value and not value.endswith(".fmu")):
        return value
    p = Path(value).expanduser()
    return str(p if p.is_absolute() else (base / p).resolve())


def parse_override(text: str) -> tuple[str, Any]:
    """Split ``section.key=value``; the value is read as a TOML literal, else taken as a bare string."""
    name, sep, raw = text.partition("=")
    name = name.strip()
    if not sep or "." not in name:
        raise SceneError(f"override {text!r}: expected section.key=value (e.g. boom.tip_mass=1.5)")
    raw = raw.strip()
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw          # lets `--set effects.hub=free` work without shell-quoted TOML quotes
    return name, value


def _locate(name: str, where: str) -> tuple[str, str]:
    """Split and check a dotted key; unknown section or key raises with a did-you-mean."""
    section, _, key = name.partition(".")
    if section not in SCHEMA:
        hint = _did_you_mean(section, SCHEMA)
        if not hint and key:
            owners = [s for s in SCHEMA if key in SCHEMA[s]]
            hint = f"; did you mean '{owners[0]}.{key}'?" if owners else ""
        raise SceneError(f"unknown section '{section}' in {where}{hint}")
    if key not in SCHEMA[section]:
        raise SceneError(f"unknown key '{section}.{key}' in {where}{_suggest_key(section, key)}")
    return section, key


@dataclass(frozen=True, eq=False)
class Scene:
    """A validated scene: every key of `SCHEMA`, defaults filled in.  Read-only.

    Attributes
    ----------
    name : str
        Scene name (the TOML file's stem); the default output folder is ``results/<name>``.
    values : Mapping[str, Any]
        ``"section.key" -> value`` for every schema key (SI units except the ``_rpm``/``_deg`` keys).
    explicit : frozenset[str]
        The keys set by the file or an override (the rest are defaults).
    source : str or None
        Path of the TOML file.
    """

    name: str
    values: Mapping[str, Any]
    explicit: frozenset = field(default_factory=frozenset)
    source: str | None = None

    def __getitem__(self, name: str) -> Any:
        if name not in self.values:
            _locate(name, "scene")          # raises, with a did-you-mean
        return self.values[name]

    @property
    def spin_rate(self) -> float:
        """Spin rate [rad/s] from ``hub.spin_rate_rpm``."""
        return self.values["hub.spin_rate_rpm"] * 2.0 * math.pi / 60.0

    @property
    def incidence(self) -> float:
        """Solar incidence angle beta [rad] from ``heating.incidence_deg``."""
        return math.radians(self.values["heating.incidence_deg"])

    def sections(self) -> dict[str, dict[str, Any]]:
        """The values as nested ``{section: {key: value}}`` (for run.json and TOML round trips)."""
        out: dict[str, dict[str, Any]] = {s: {} for s in SCHEMA}
        for name, value in self.values.items():
            s, k = name.split(".")
            out[s][k] = value
        return out

    def with_overrides(self, overrides: Iterable[str | tuple[str, Any]]) -> "Scene":
        """A new scene with ``section.key=value`` strings or ``(name, value)`` pairs applied."""
        raw = {}
        for item in overrides:
            name, value = parse_override(item) if isinstance(item, str) else item
            _locate(name, "override")
            if name in PATH_KEYS and isinstance(value, str):
                value = _resolve_path(value, Path.cwd())
            raw[name] = value
        merged = dict(self.values)
        for name, value in raw.items():
            merged[name] = _coerce(name, value)
        return _validated(self.name, merged, self.explicit | frozenset(raw), self.source)

    def dormant_keys(self) -> frozenset[str]:
        """Keys whose effect is switched off (no error if no FMU takes them): heating.* when heating is off,
        the conduction data (`THERMAL_MATERIAL_KEYS`) when heating is off or prescribed, deployment.*
        without deployment, the other section shape's dimensions."""
        dormant = set()
        heating = self.values["effects.heating"]
        if heating == "off":
            dormant |= {f"heating.{k}" for k in SCHEMA["heating"]}
        if heating != "prescribed":
            dormant |= {"heating.prescribed_T0", "heating.prescribed_T1"}
        if heating in ("off", "prescribed"):      # no heat conduction is computed
            dormant |= set(THERMAL_MATERIAL_KEYS)
        if not self.values["effects.deployment"]:
            dormant |= {f"deployment.{k}" for k in SCHEMA["deployment"]}
        if self.values["boom.section"] == "tube":
            dormant |= {"boom.width", "boom.height"}
        else:
            dormant |= {"boom.radius", "boom.thickness"}
        return frozenset(dormant)

    def start_values(self, model_descriptions: Mapping[str, Any] | None = None) -> dict[str, dict[str, Any]]:
        """Start values per FMU role, keyed by FMU variable name (= scene key).

        Parameters
        ----------
        model_descriptions : mapping role -> fmpy ModelDescription, optional
            The loaded FMUs (``"structural"``, optionally ``"thermal"``).  A key goes to every FMU that
            declares a settable variable of that name; values are converted to the declared type
            (Real, Integer, Boolean, String).  Without it, every non-master key is returned for both
            roles (the candidates).

        Returns
        -------
        dict
            ``{"structural": {...}, "thermal": {...}}``; a role not loaded maps to ``{}``.

        Raises
        ------
        InterfaceError
            A scene value does not fit the FMU variable's type, or a constant FMU variable differs.
        SceneError
            An explicitly set key is taken by no loaded FMU and not used by the master (unless its
            effect is off, see `dormant_keys`).
        """
        from .errors import InterfaceError

        candidates = {n: v for n, v in self.values.items() if n not in MASTER_ONLY}
        if model_descriptions is None:
            plain = {n: v for n, v in candidates.items() if n != "boom.elements"}
            return {"structural": dict(plain), "thermal": dict(plain)}
        out: dict[str, dict[str, Any]] = {"structural": {}, "thermal": {}}
        taken = set()
        for role, md in model_descriptions.items():
            by_name = {v.name: v for v in md.modelVariables}
            for name, value in candidates.items():
                var = by_name.get(name)
                if var is None or var.causality not in ("parameter", "calculatedParameter", "input"):
                    continue
                if var.variability == "constant" or var.causality == "calculatedParameter":
                    # not settable: accept it only if the FMU was built with the scene's value
                    if _as_start(var) is not None and _as_start(var) != value:
                        raise InterfaceError(
                            f"{name} = {value!r} but the {role} FMU {md.modelName} fixes it to "
                            f"{var.start} (rebuild it, or change {name})")
                    taken.add(name)
                    continue
                out[role][name] = _convert(name, value, var, role, md.modelName)
                taken.add(name)
        dormant = self.dormant_keys()
        unused = sorted(n for n in self.explicit if n not in taken and n not in MASTER_KEYS and n not in dormant)
        if unused:
            roles = ", ".join(f"{r} ({md.modelName})" for r, md in model_descriptions.items())
            more = f" (and {len(unused) - 1} more)" if len(unused) > 1 else ""
            raise SceneError(f"{unused[0]}: no loaded FMU takes this key [{roles}]{more}")
        return out

    def ignored_keys(self, model_descriptions: Mapping[str, Any]) -> list[str]:
        """Explicit keys no FMU took because their effect is off (reported in run.json)."""
        names = {v.name for md in model_descriptions.values() for v in md.modelVariables}
        return sorted(n for n in self.explicit & self.dormant_keys() if n not in names)


def _as_start(var):
    """The declared start value of a modelDescription variable, as a Python value (None if absent)."""
    if var.start is None:
        return None
    s = var.start
    try:
        if var.type == "Real":
            return float(s)
        if var.type in ("Integer", "Enumeration"):
            return int(s)
        if var.type == "Boolean":
            return s in (True, "true", "1", 1)
    except (TypeError, ValueError):
        return None
    return s


def _convert(name: str, value: Any, var, role: str, model: str) -> Any:
    """Convert one scene value to the FMU variable's declared type, or fail naming both."""
    from .errors import InterfaceError

    t = var.type
    if t == "Real" and isinstance(value, (int, float)) and not isinstance(value, bool):
        return float(value)
    if t == "Integer" and isinstance(value, int) and not isinstance(value, bool):
        return int(value)
    if t == "Boolean" and isinstance(value, bool):
        return value
    if t == "String" and isinstance(value, str):
        return value
    raise InterfaceError(
        f"{name}: the scene gives {value!r} ({_typename(value)}) but the {role} FMU {model} declares "
        f"it {t}")


def _validated(name: str, values: dict[str, Any], explicit: frozenset, source: str | None) -> Scene:
    for key, value in values.items():
        _check_value(key, value)
    v = values
    steps = v["run.end_time"] / v["run.communication_step"]
    if not steps <= MAX_STEPS * (1.0 + STEP_RATIO_RTOL):
        raise SceneError(f"run.end_time / run.communication_step = {v['run.end_time']!r} s / "
                         f"{v['run.communication_step']!r} s is {steps:.3g} communication steps, more than the "
                         f"{MAX_STEPS} a run may take: lengthen run.communication_step or shorten run.end_time")
    per_step = [("solver.time_step", v["solver.time_step"])]
    if v["effects.heating"] in ("coupled", "one-way") and math.isfinite(v["solver.thermal_max_step"]):
        per_step.append(("solver.thermal_max_step", v["solver.thermal_max_step"]))
    for key, h in per_step:
        if v["run.communication_step"] / h > MAX_WORK_PER_DO_STEP:
            raise SceneError(f"run.communication_step = {v['run.communication_step']!r} s needs more than "
                             f"{MAX_WORK_PER_DO_STEP} steps of {key} = {h!r} s in one communication step (the "
                             f"FMUs' work budget): shorten run.communication_step or lengthen {key}")
    if v["run.communication_step"] > v["run.end_time"]:
        raise SceneError(f"run.communication_step must be <= run.end_time = {v['run.end_time']} s, "
                         f"got {v['run.communication_step']!r}")
    out_step = v["run.output_step"]
    if out_step > 0.0:
        ratio = out_step / v["run.communication_step"]
        if ratio < 1.0 - STEP_RATIO_RTOL or abs(ratio - round(ratio)) > STEP_RATIO_RTOL * ratio:
            raise SceneError(f"run.output_step must be a whole multiple of run.communication_step = "
                             f"{v['run.communication_step']} s, got {out_step!r}")
    if abs(v["boom.initial_tip_deflection"]) > v["boom.initial_length"]:
        raise SceneError(f"boom.initial_tip_deflection must be within +-boom.initial_length = "
                         f"{v['boom.initial_length']} m (a tip deflected further than the boom is long is not a "
                         f"small deflection of it), got {v['boom.initial_tip_deflection']!r}")
    if v["boom.section"] == "tube" and v["boom.thickness"] > 2.0 * v["boom.radius"]:
        raise SceneError(f"boom.thickness must be <= 2 * boom.radius = {2.0 * v['boom.radius']} m, "
                         f"got {v['boom.thickness']!r}")
    if v["effects.deployment"]:
        travel = v["deployment.final_length"] - v["boom.initial_length"]
        speed = v["deployment.speed"]
        if speed != 0.0 and travel != 0.0 and math.copysign(1.0, travel) != math.copysign(1.0, speed):
            raise SceneError(f"deployment.final_length = {v['deployment.final_length']} m cannot be reached "
                             f"from boom.initial_length = {v['boom.initial_length']} m with deployment.speed "
                             f"= {speed} m/s")
    return Scene(name=name, values=MappingProxyType(dict(values)), explicit=frozenset(explicit), source=source)


def default_scene(name: str = "default") -> Scene:
    """The scene with every key at its default (the paper's section 4, Fig. 7b case)."""
    values = {f"{s}.{k}": spec.default for s, keys in SCHEMA.items() for k, spec in keys.items()}
    return _validated(name, values, frozenset(), None)


def load_scene(path: str | os.PathLike, overrides: Iterable[str | tuple[str, Any]] = ()) -> Scene:
    """Read, check and complete a scene file.

    Parameters
    ----------
    path : str or path-like
        The TOML file.
    overrides : iterable of str or (name, value)
        ``"section.key=value"`` strings (as ``boomsim run --set``), applied after the file.

    Returns
    -------
    Scene

    Raises
    ------
    SceneError
        Unknown section or key (with a did-you-mean), wrong type (naming key, expected type and value),
        or impossible value (naming the key).
    InputError
        The file is missing or not valid TOML.
    """
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise InputError(f"cannot read scene {str(path)!r}: {exc.strerror or exc}") from None
    try:
        text = raw.decode("utf-8-sig")          # a leading byte-order mark is allowed (editors write one)
    except UnicodeDecodeError as exc:
        raise InputError(f"{path.name}: not a UTF-8 text file (byte 0x{raw[exc.start]:02x} at offset {exc.start}); "
                         f"a scene is a TOML text file") from None
    if "\x00" in text:
        raise InputError(f"{path.name}: not a text file (it contains NUL bytes); a scene is a TOML text file")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{path.name}: not valid TOML ({exc})") from None
    values = {f"{s}.{k}": spec.default for s, keys in SCHEMA.items() for k, spec in keys.items()}
    explicit = set()
    for section, table in data.items():
        if not isinstance(table, dict):
            owners = [s for s in SCHEMA if section in SCHEMA[s]]
            hint = f"; did you mean '{owners[0]}.{section}'?" if owners else ""
            raise SceneError(f"unknown top-level key '{section}' in {path.name}: keys belong in a "
                             f"[section]{hint}")
        for key, value in table.items():
            name = f"{section}.{key}"
            _locate(name, path.name)
            value = _coerce(name, value)
            if name in PATH_KEYS:
                value = _resolve_path(value, path.parent.resolve())
            values[name] = value
            explicit.add(name)
    scene = _validated(path.stem, values, frozenset(explicit), str(path.resolve()))
    overrides = list(overrides)
    return scene.with_overrides(overrides) if overrides else scene


SCENES_DIR = Path(__file__).resolve().parents[1] / "scenes"    # the shipped scenes


def find_scene(text: str | os.PathLike) -> Path:
    """The scene file ``text`` names: a path as given, or the shipped ``scenes/<text>.toml`` when ``text``
    is a bare name (no suffix) that is not a file here (``default``, ``heated_cantilever``)."""
    p = Path(text)
    if not p.exists() and not p.suffix and (SCENES_DIR / f"{p}.toml").is_file():
        return SCENES_DIR / f"{p}.toml"
    return p
