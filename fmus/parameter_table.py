"""The one table of FMU parameters, ``parameters.toml`` next to this file: reading it and its single-value rules.

Pure standard library (no numpy, no pythonfmu), so that the scene (orchestrator/scene.py), the FMU catalogue
(fmus/fmu_support.py) and the build (build_fmus.py) read the same rows and word a refused value the same way:
``"<key> must be <rule>, got <value>"``. Inside an FMU, ``build_fmus.py`` ships this file as ``<script>_table.py``
(a module name of its own, see fmu_support) and ``parameters.toml`` next to it in ``resources/``.
"""
from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

TABLE_FILE = "parameters.toml"
TYPES = {"float": float, "int": int, "bool": bool, "str": str}
FMI_TYPES = {"float": "Real", "int": "Integer", "bool": "Boolean", "str": "String"}
ROW_KEYS = {"type", "default", "unit", "min", "max", "above", "below", "choices", "finite", "nominal", "fields",
            "convert", "description"}


@dataclass(frozen=True)
class Row:
    """One parameter: a scene key, its type, default, unit, admissible values and the kernel fields it feeds."""

    key: str
    type: str
    default: Any
    unit: str
    description: str
    minimum: float | None = None        # inclusive (``min``) or exclusive (``above``) lower bound
    maximum: float | None = None
    min_open: bool = False
    max_open: bool = False
    choices: tuple[str, ...] = ()
    finite: bool = True
    nominal: float | None = None
    fields: dict[str, str] = field(default_factory=dict)   # FMU model name -> kernel config field
    convert: str | None = None

    @property
    def python_type(self) -> type:
        return TYPES[self.type]

    @property
    def fmus(self) -> tuple[str, ...]:
        """The FMUs that take this key."""
        return tuple(self.fields)

    def rule(self) -> str:
        """The admissible values in words: 'in (-1, 0.5)', '> 0 m', 'one of "a", "b"', 'finite' or ''."""
        if self.choices:
            return "one of " + ", ".join(f'"{c}"' for c in self.choices)
        unit = f" {self.unit}" if self.unit not in ("", "-") else ""
        lo, hi = self.minimum, self.maximum
        if lo is not None and hi is not None:
            return f"in {'(' if self.min_open else '['}{lo:g}, {hi:g}{')' if self.max_open else ']'}"
        if lo is not None:
            return f"{'>' if self.min_open else '>='} {lo:g}{unit}"
        if hi is not None:
            return f"{'<' if self.max_open else '<='} {hi:g}{unit}"
        if self.type == "float":
            return "finite" if self.finite else "a number (inf allowed)"
        return ""

    def admits(self, value) -> bool:
        """Whether ``value`` (already of the row's type) satisfies the row's single-value rules."""
        if self.choices:
            return value in self.choices
        if self.type in ("bool", "str"):
            return True
        v = float(value)
        if math.isnan(v) or (self.finite and not math.isfinite(v)):
            return False
        lo, hi = self.minimum, self.maximum
        if lo is not None and not (v > lo if self.min_open else v >= lo):
            return False
        if hi is not None and not (v < hi if self.max_open else v <= hi):
            return False
        return True

    def problem(self, value) -> str | None:
        """None if ``value`` is admissible, else the message naming the key, the rule and the value."""
        if self.admits(value):
            return None
        shown = f'"{value}"' if isinstance(value, str) else repr(value)
        return f"{self.key} must be {self.rule()}, got {shown}"


def _row(key: str, raw: dict) -> Row:
    unknown = set(raw) - ROW_KEYS
    if unknown or raw.get("type") not in TYPES:
        raise ValueError(f"{TABLE_FILE}: row {key}: unknown entries {sorted(unknown)} or type {raw.get('type')!r}")
    if "min" in raw and "above" in raw or "max" in raw and "below" in raw:
        raise ValueError(f"{TABLE_FILE}: row {key}: give min or above, max or below, not both")
    default = raw["default"]
    if raw["type"] == "float":
        default = float(default)
    lo = raw.get("min", raw.get("above"))
    hi = raw.get("max", raw.get("below"))
    return Row(key=key, type=raw["type"], default=default, unit=raw.get("unit", "-"),
               description=raw.get("description", ""), minimum=lo, maximum=hi, min_open="above" in raw,
               max_open="below" in raw, choices=tuple(raw.get("choices", ())), finite=raw.get("finite", True),
               nominal=raw.get("nominal"), fields=dict(raw.get("fields", {})), convert=raw.get("convert"))


def load(path: str | Path | None = None) -> dict[str, Row]:
    """The rows of the table (default: ``parameters.toml`` next to this module), keyed by scene key, in file order."""
    path = Path(path) if path is not None else Path(__file__).with_name(TABLE_FILE)
    with open(path, "rb") as f:
        data = tomllib.load(f)
    return {key: _row(key, raw) for key, raw in data.items()}


ROWS: dict[str, Row] = load()
