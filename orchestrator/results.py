"""Run results: ``results.csv`` (one column per recorded variable, flushed row by row) and ``run.json``.

``results.csv`` starts with the column ``time`` [s], then every recorded FMU output under its FMU
variable name (``tip_deflection_z``, ``T0[3]``, ``rz[2,3]``; ``role.name`` only when two FMUs output
the same name), then the master's coupling columns.  Names containing a comma are quoted (RFC 4180),
numbers are written with 17 significant digits so the file round-trips the in-memory doubles exactly.
Each row reaches the file as soon as it is complete (one unbuffered write per row), so a killed run keeps
everything it computed, and no row stays in memory (a run's memory does not grow with its length).
`RunFolder` locks the folder for the run and keeps an earlier completed run as ``results.previous.csv``.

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

from .errors import InputError

ROW_FORMAT = "%.17g"  # round-trips float64 exactly


class RunFolder:
    """The ``--out`` folder of one run: checked before the FMUs start, opened (locked) only once they have.

    Order of a run (orchestrator.master.run): `check` (no write: refuses a file, or a folder inside a file, by
    name), the FMUs are instantiated and initialised, then `open`: create the folder, take an exclusive lock on
    ``.boomsim-run.lock`` for the length of the run (a second run into the same folder gets InputError naming it,
    exit 2), and keep the earlier results. If the folder holds the results of a run that completed (or whose
    run.json is missing or unreadable), they are renamed ``results.previous.csv`` / ``run.previous.json``: so a
    later run that fails never destroys an earlier good one. Results of a failed or interrupted run are
    replaced. The lock is released by `close` (or by the process ending); the lock file stays.

    Errors of the file system (unwritable place, full disk) are `InputError` naming the path (exit 2).
    """

    LOCK = ".boomsim-run.lock"
    PREVIOUS = {"results.csv": "results.previous.csv", "run.json": "run.previous.json"}

    def __init__(self, path: Path):
        self.path = Path(path)
        self._lock = None
        self.kept_previous = False

    def check(self) -> None:
        """Refuse an --out that cannot be a folder, before anything runs (nothing is written)."""
        p = self.path
        if p.exists() and not p.is_dir():
            raise InputError(f"--out {p}: is a file, not a folder")
        for parent in p.parents:
            if parent.exists():
                if not parent.is_dir():
                    raise InputError(f"--out {p}: {parent} is a file, not a folder")
                if not os.access(parent, os.W_OK | os.X_OK):
                    raise InputError(f"--out {p}: cannot create a folder in {parent} (permission denied)")
                break

    def open(self) -> None:
        import fcntl
        try:
            self.path.mkdir(parents=True, exist_ok=True)
            fd = os.open(self.path / self.LOCK, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise InputError(f"--out {self.path}: cannot write there ({exc.strerror or exc})") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            raise InputError(f"--out {self.path}: another boomsim run is writing into this folder (it holds "
                             f"{self.LOCK}); wait for it to end or choose another --out") from None
        self._lock = fd
        try:
            os.ftruncate(fd, 0)
            os.write(fd, f"{os.getpid()}\n".encode())
            self._keep_previous()
        except OSError as exc:
            self.close()
            raise InputError(f"--out {self.path}: cannot write there ({exc.strerror or exc})") from None

    def _keep_previous(self) -> None:
        csv_path, json_path = self.path / "results.csv", self.path / "run.json"
        if not csv_path.exists():
            return
        try:
            status = json.loads(json_path.read_text(encoding="utf-8")).get("status")
        except (OSError, ValueError, AttributeError):
            status = None                      # unknown: keep it, it may be the only copy of a good run
        if status not in (None, "completed"):
            return                             # a failed or interrupted run: the new one replaces it
        for name, previous in self.PREVIOUS.items():
            if (self.path / name).exists():
                os.replace(self.path / name, self.path / previous)
        self.kept_previous = True

    def close(self) -> None:
        if self._lock is not None:
            os.close(self._lock)               # releases the flock
            self._lock = None


class Recorder:
    """Appends rows to ``results.csv`` as they come; keeps them in memory only without a folder.

    Parameters
    ----------
    columns : list of str
        Column names, ``time`` first.
    out_dir : Path or None
        Folder for ``results.csv`` (opened by `RunFolder`). With a folder no row stays in memory, so the
        memory of a run does not grow with its length; `results` then reads the file when asked for data.
        None keeps the rows in memory only (blocks of CHUNK rows).
    """

    CHUNK = 4096

    def __init__(self, columns, out_dir: Path | None = None):
        self.columns = list(columns)
        self.rows = 0
        self._blocks: list[np.ndarray] = []
        self._whole: np.ndarray | None = None     # the rows as one array, once `results` has gathered them
        # bytes %-formatting gives the same digits as str's; the file is written unbuffered, one write per row
        self._fmt = (",".join([ROW_FORMAT] * len(self.columns)) + "\n").encode("ascii")
        self._file = None
        self.path = None
        if out_dir is not None:
            self.path = out_dir / "results.csv"
            try:
                self._file = open(self.path, "wb", buffering=0)
                header = io.StringIO()
                csv.writer(header, lineterminator="\n").writerow(self.columns)
                self._write(header.getvalue().encode("utf-8"))
            except OSError as exc:
                self.close()
                raise InputError(f"{self.path}: cannot write ({exc.strerror or exc})") from None

    def _write(self, data: bytes) -> None:
        view = memoryview(data)
        try:
            while view:                        # a raw write may be partial
                view = view[self._file.write(view):]
        except OSError as exc:
            raise OutputError(f"{self.path}: cannot write ({exc.strerror or exc}) after {self.rows} rows") from None

    def append(self, row) -> None:
        """Store one row (a sequence of floats in column order) and write it to the CSV."""
        if self._file is not None:
            self._write(self._fmt % tuple(np.asarray(row, dtype=float).tolist()))
        else:
            k = self.rows % self.CHUNK
            if k == 0:
                self._blocks.append(np.full((self.CHUNK, len(self.columns)), np.nan))
            self._blocks[-1][k] = row
        self.rows += 1

    def close(self) -> None:
        """Close the CSV file."""
        if self._file is not None:
            try:
                self._file.close()
            except OSError:
                pass
            self._file = None

    def results(self, info: dict, out_dir: Path | None) -> "Results":
        """The rows recorded so far as a `Results` (read from results.csv when there is one)."""
        if self.path is not None:
            return Results(self.columns, None, info, out_dir)
        # one block at a time into the result, each released once copied: the peak is the rows once plus one block
        # (np.concatenate held every row twice, at the end of a long run the likeliest MemoryError). It ends the
        # recording: no row is appended after it.
        if self._whole is None:
            data = np.empty((self.rows, len(self.columns)))
            for i in range(len(self._blocks)):
                part = data[i * self.CHUNK:(i + 1) * self.CHUNK]
                part[:] = self._blocks[i][: len(part)]
                self._blocks[i] = None
            self._blocks, self._whole = [], data
        return Results(self.columns, self._whole, info, out_dir)


class OutputError(InputError):
    """The results could not be written (full disk, file removed): one line naming the file, exit 2."""


class Results(Mapping):
    """Columns of one run by name, as numpy arrays; ``info`` is the run.json content.

    ``res["tip_deflection_z"]`` is a 1-D array over the recorded times ``res["time"]`` (also
    ``res.time``).  Load a finished (or killed) run with `Results.load`.
    """

    def __init__(self, columns, data: np.ndarray | None, info: dict | None = None, out_dir: Path | None = None):
        self.columns = list(columns)
        self._data = None if data is None else np.asarray(data, dtype=float).reshape(-1, len(self.columns))
        self.info = info or {}
        self.out_dir = out_dir
        self._index = {c: i for i, c in enumerate(self.columns)}

    @property
    def data(self) -> np.ndarray:
        """The rows (read from ``out_dir/results.csv`` on first use when the run streamed them to disk)."""
        if self._data is None:
            header, self._data = read_csv(Path(self.out_dir) / "results.csv")
            if header != self.columns:
                raise InputError(f"{Path(self.out_dir) / 'results.csv'}: its columns are not those of this run "
                                 f"(another run wrote the file)")
        return self._data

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

    def to_pandas(self):
        """The columns as a ``pandas.DataFrame`` (one column per name, ``time`` included; needs pandas)."""
        try:
            import pandas as pd
        except ImportError:
            raise ImportError("Results.to_pandas needs pandas: pip install pandas") from None
        return pd.DataFrame(self.data, columns=self.columns)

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
        header, data = read_csv(out_dir / "results.csv")
        info = {}
        if (out_dir / "run.json").is_file():
            try:
                info = json.loads((out_dir / "run.json").read_text(encoding="utf-8"))
            except (OSError, ValueError) as exc:
                raise InputError(f"{out_dir / 'run.json'}: not a readable run record ({exc})") from None
        return cls(header, data, info, out_dir)


def read_csv(path: Path) -> tuple[list[str], np.ndarray]:
    """Header and rows of a results.csv. A last line cut short by a killed run is dropped.

    Raises
    ------
    InputError
        The file is missing, empty, not text, has no ``time`` column or holds a value that is not a number
        (named with its line).
    """
    path = Path(path)
    try:
        with open(path, "rb") as f:
            raw = f.read()
    except OSError as exc:
        raise InputError(f"{path}: cannot read ({exc.strerror or exc})") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise InputError(f"{path}: not a results file (not UTF-8 text at byte {exc.start})") from None
    if not text.strip():
        raise InputError(f"{path}: empty file (no header line); run a scene into this folder first")
    lines = text.split("\n")
    header = next(csv.reader([lines[0]]))
    if not header or header[0] != "time":
        raise InputError(f"{path}: not a boomsim results file (its first column is {header[0]!r}, not 'time')")
    body = [ln for ln in lines[1:] if ln]
    if body and not text.endswith("\n"):
        body = body[:-1]               # incomplete last row
    rows = []
    for k, ln in enumerate(body, start=2):
        if ln.count(",") != len(header) - 1:
            continue                   # a row cut short by a crash or a full disk (never a complete row)
        try:
            rows.append(np.array(ln.split(","), dtype=float))
        except ValueError:
            raise InputError(f"{path}, line {k}: not a row of numbers ({ln[:40]!r})") from None
    data = np.array(rows) if rows else np.empty((0, len(header)))
    return header, data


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
