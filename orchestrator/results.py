"""Run results: ``results.csv`` (one column per recorded variable, flushed row by row) and ``run.json``.

``results.csv`` starts with the column ``time`` [s], then every recorded FMU output under its FMU
variable name (``tip_deflection_z``, ``T0[3]``, ``rz[2,3]``; ``role.name`` only when two FMUs output
the same name), then the master's coupling columns.  Names containing a comma are quoted (RFC 4180),
numbers are written with 17 significant digits so the file round-trips the in-memory doubles exactly.
Each row reaches the file as soon as it is complete (one unbuffered write per row), so a killed run keeps
everything it computed.

``run.json`` is rewritten atomically (temporary file + rename) at the start, now and then during the
run, and at the end, so it is always a complete JSON document.
"""
from __future__ import annotations

import csv
import io
import json
import os
import tempfile
from collections.abc import Mapping
from pathlib import Path

import numpy as np

ROW_FORMAT = "%.17g"  # round-trips float64 exactly


class Recorder:
    """Collects rows in memory (a preallocated array) and appends them to ``results.csv``.

    Parameters
    ----------
    columns : list of str
        Column names, ``time`` first.
    max_rows : int
        Rows to preallocate (the number of output points of the run).
    out_dir : Path or None
        Folder for ``results.csv``; None keeps the rows in memory only.
    """

    def __init__(self, columns, max_rows: int, out_dir: Path | None = None):
        self.columns = list(columns)
        self.data = np.full((max_rows, len(self.columns)), np.nan)
        self.rows = 0
        # bytes %-formatting gives the same digits as str's; the file is written unbuffered, one write per row
        self._fmt = (",".join([ROW_FORMAT] * len(self.columns)) + "\n").encode("ascii")
        self._file = None
        if out_dir is not None:
            out_dir.mkdir(parents=True, exist_ok=True)
            self._file = open(out_dir / "results.csv", "wb", buffering=0)
            header = io.StringIO()
            csv.writer(header, lineterminator="\n").writerow(self.columns)
            self._write(header.getvalue().encode("utf-8"))

    def _write(self, data: bytes) -> None:
        view = memoryview(data)
        while view:                        # a raw write may be partial
            view = view[self._file.write(view):]

    def append(self, row) -> None:
        """Store one row (a sequence of floats in column order) and write it to the CSV."""
        if self.rows == self.data.shape[0]:
            self.data = np.vstack([self.data, np.full_like(self.data, np.nan)])
        stored = self.data[self.rows]
        stored[:] = row
        self.rows += 1
        if self._file is not None:
            self._write(self._fmt % tuple(stored.tolist()))

    def close(self) -> None:
        """Close the CSV file (rows stay available in memory)."""
        if self._file is not None:
            self._file.close()
            self._file = None

    def results(self, info: dict, out_dir: Path | None) -> "Results":
        """The rows recorded so far as a `Results`."""
        return Results(self.columns, self.data[: self.rows].copy(), info, out_dir)


class Results(Mapping):
    """Columns of one run by name, as numpy arrays; ``info`` is the run.json content.

    ``res["tip_deflection_z"]`` is a 1-D array over the recorded times ``res["time"]`` (also
    ``res.time``).  Load a finished (or killed) run with `Results.load`.
    """

    def __init__(self, columns, data: np.ndarray, info: dict | None = None, out_dir: Path | None = None):
        self.columns = list(columns)
        self.data = np.asarray(data, dtype=float).reshape(-1, len(self.columns))
        self.info = info or {}
        self.out_dir = out_dir
        self._index = {c: i for i, c in enumerate(self.columns)}

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self.data[:, self._index[name]]
        except KeyError:
            import difflib
            close = difflib.get_close_matches(name, self.columns, n=1)
            hint = f"; did you mean '{close[0]}'?" if close else ""
            raise KeyError(f"no column '{name}'{hint}") from None

    def __iter__(self):
        return iter(self.columns)

    def __len__(self):
        return len(self.columns)

    @property
    def time(self) -> np.ndarray:
        """Recorded times [s]."""
        return self["time"]

    @property
    def status(self) -> str:
        """``completed``, ``failed``, ``interrupted`` or ``running`` (from run.json)."""
        return self.info.get("status", "unknown")

    def __repr__(self):
        t = self.time
        span = f"{t[0]:g}..{t[-1]:g} s" if len(t) else "empty"
        return f"<Results {len(t)} rows x {len(self.columns)} columns, {span}, {self.status}>"

    @classmethod
    def load(cls, out_dir: str | os.PathLike) -> "Results":
        """Read ``results.csv`` (and ``run.json`` if present) from a run folder.

        A last line cut short by a killed run is dropped.
        """
        out_dir = Path(out_dir)
        with open(out_dir / "results.csv", encoding="utf-8", newline="") as f:
            text = f.read()
        lines = text.split("\n")
        header = next(csv.reader([lines[0]]))
        body = [ln for ln in lines[1:] if ln]
        if body and not text.endswith("\n"):
            body = body[:-1]               # incomplete last row
        rows = [np.array(ln.split(","), dtype=float) for ln in body if ln.count(",") == len(header) - 1]
        data = np.array(rows) if rows else np.empty((0, len(header)))
        info = {}
        if (out_dir / "run.json").is_file():
            info = json.loads((out_dir / "run.json").read_text(encoding="utf-8"))
        return cls(header, data, info, out_dir)


def _json_default(obj):
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, (np.floating,)):
        return float(obj)
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, (set, frozenset)):
        return sorted(obj)
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def write_json(path: Path, info: dict) -> None:
    """Write ``info`` to ``path`` atomically (never a half-written run.json)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".run-", suffix=".json", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            json.dump(info, f, indent=2, default=_json_default, allow_nan=True)
            f.write("\n")
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
