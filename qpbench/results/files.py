"""Results files: ``results.json`` (format "qpbench-results", version 1) and its tables.

``results.json`` holds the run's metadata and one entry per case; the per-solve rows go to
``solves.csv`` beside it, and the laps' per-step traces (path length, deviations, speed)
to ``laps.npz``. Every write goes through a temporary file and a rename, so a reader never
sees half a file and a crash never loses what was already written.
"""

from __future__ import annotations

import contextlib
import csv
import datetime as dt
import io
import json
import os
import platform
import sys
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from qpbench import __version__
from qpbench.errors import ResultsError
from qpbench.results.provenance import DEFINITIONS, source_commit
from qpbench.results.readers import Unreadable, one_line, read_csv, read_json, read_npz, why
from qpbench.results.schema import RESULTS, SchemaError, check
from qpbench.untrusted import shown

FORMAT = "qpbench-results"
VERSION = 1


def atomic_write(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file and a rename.

    Raises
    ------
    ResultsError
        When the file cannot be written (a full disk, a missing or read-only directory).
        The temporary file is removed, and whatever ``path`` held is left as it was.

    """
    tmp = path.with_name(f".{path.name}.tmp")
    try:
        with open(tmp, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException as exc:
        with contextlib.suppress(OSError):
            tmp.unlink()
        if isinstance(exc, OSError):
            raise ResultsError(f"cannot write {shown(path)}: {exc.strerror or one_line(exc)}") \
                from exc
        raise


def cpu_model() -> str:
    """The CPU model as Linux names it, else what :mod:`platform` knows."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def metadata(command: list[str], solver_versions: dict[str, str],
             solver_builds: dict[str, dict[str, str]] | None = None) -> dict[str, Any]:
    """Run metadata: versions (qpbench's commit too, when known), machine, command, start.

    ``solver_builds`` says, for a solver whose build changes what its figures mean, what
    the build is (HPIPM's BLASFEO target: :meth:`qpbench.solvers.base.Backend.build`).
    """
    return {
        "qpbench_version": __version__,
        "qpbench_commit": source_commit(),
        "python": sys.version.split()[0],
        "machine": {
            "cpu": cpu_model(), "cores": os.cpu_count(), "system": platform.system(),
            "release": platform.release(), "arch": platform.machine(),
        },
        "numpy": np.__version__,
        "solver_versions": solver_versions,
        "solver_builds": solver_builds or {},
        "command": command,
        "start_time": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
        "definitions": DEFINITIONS,
    }


class ResultsWriter:
    """Writes a run's files as its cases finish."""

    def __init__(self, out: Path, meta: dict[str, Any], columns: tuple[str, ...]) -> None:
        """A writer of ``out``'s files; ``columns`` is the header of ``solves.csv``."""
        try:
            out.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise ResultsError(f"cannot create output directory {shown(out)}: {exc}") from exc
        self.out = out
        self.meta = meta
        self.cases: list[dict[str, Any]] = []
        self.columns = columns
        self._csv = io.StringIO()
        csv.writer(self._csv).writerow(self.columns)
        self._traces: dict[str, np.ndarray] = {}

    @classmethod
    def resume(cls, out: Path, columns: tuple[str, ...]) -> ResultsWriter:
        """A writer that goes on with the run in ``out``, keeping every finished case."""
        doc = load_results(out)
        writer = cls(out, doc["meta"], columns)
        rows, traces = read_tables(out, columns, f"cannot resume {shown(out)}")
        kept = {c["id"] for c in doc["cases"]}
        writer.cases = list(doc["cases"])
        csv.writer(writer._csv).writerows(r for r in rows if r and r[0] in kept)
        writer._traces = {k: v for k, v in traces.items() if k.rsplit("/", 2)[0] in kept}
        return writer

    @property
    def finished(self) -> set[str]:
        """Ids of the cases already written."""
        return {c["id"] for c in self.cases}

    @property
    def results_path(self) -> Path:
        """Where ``results.json`` goes."""
        return self.out / "results.json"

    def add(self, case: dict[str, Any], rows: list[tuple], traces: dict[str, np.ndarray]) -> None:
        """Add a finished case with its per-solve rows and lap traces, and save all."""
        self.extend([case], rows, traces)
        self.save()

    def extend(self, cases: list[dict[str, Any]], rows: Iterable[Sequence[Any]],
               traces: dict[str, np.ndarray]) -> None:
        """Add finished cases with their rows and traces, leaving the files to :meth:`save`."""
        self.cases.extend(cases)
        csv.writer(self._csv).writerows(rows)
        self._traces.update(traces)

    def save(self, tables: bool = True) -> None:
        """Write every file anew (atomically); ``tables=False``: ``results.json`` alone."""
        doc = {"format": FORMAT, "version": VERSION, "meta": self.meta, "cases": self.cases}
        text = json.dumps(doc, indent=1, allow_nan=False, default=json_default)
        if tables:
            atomic_write(self.out / "solves.csv", self._csv.getvalue().encode())
            buf = io.BytesIO()
            np.savez_compressed(buf, **self._traces)  # type: ignore[arg-type]
            atomic_write(self.out / "laps.npz", buf.getvalue())
        atomic_write(self.results_path, text.encode())


def read_tables(out: Path, columns: tuple[str, ...],
                head: str) -> tuple[list[list[str]], dict[str, np.ndarray]]:
    """The rows of ``out/solves.csv`` (header checked, then left out) and ``out/laps.npz``.

    ``head`` begins each error's line (``cannot resume 'DIR'``).
    """
    rows = _upgraded(_table(lambda path: list(read_csv(path)), out / "solves.csv", head),
                     columns)
    traces = _table(read_npz, out / "laps.npz", head)
    if not rows or tuple(rows[0]) != columns:
        raise ResultsError(f"{head}: solves.csv has other columns")
    short = next((i for i, row in enumerate(rows) if len(row) != len(columns)), None)
    if short is not None:
        raise ResultsError(f"{head}: row {short + 1} of solves.csv has {len(rows[short])} "
                           f"fields, not {len(columns)}")
    return rows[1:], traces


def _table(read: Any, path: Path, head: str) -> Any:
    """``read(path)``, or why not, after ``head``."""
    try:
        return read(path)
    except (OSError, Unreadable) as exc:
        raise ResultsError(f"{head}: {path.name} is unreadable ({why(exc)})") from exc


def json_default(value: Any) -> Any:
    """NumPy scalars as plain numbers for :func:`json.dumps`."""
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


def load_results(path: Path) -> dict[str, Any]:
    """Read and check a ``results.json`` (a file or the directory holding one).

    Raises
    ------
    ResultsError
        In one line naming the file, when it cannot be read, is not a qpbench results
        file of this version, or lacks (or mistypes) a value its readers need.

    """
    path = path / "results.json" if path.is_dir() else path
    try:
        doc = read_json(path)
    except OSError as exc:
        raise ResultsError(f"cannot read results {shown(path)}: {exc.strerror or exc}") from exc
    except Unreadable as exc:
        raise ResultsError(f"results {shown(path)} is unreadable: {exc}") from exc
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise ResultsError(f"{shown(path)} is not a qpbench results file")
    if doc.get("version") != VERSION:
        raise ResultsError(
            f"results {shown(path)} has format version {_version(doc.get('version'))}; "
            f"this qpbench reads version {VERSION}"
        )
    try:
        check(doc, RESULTS, "results")
    except SchemaError as exc:
        raise ResultsError(f"{shown(path)} is damaged: {exc}") from exc
    return doc


def _version(value: Any) -> str:
    """A version as found in a file, shortened to fit a line."""
    text = repr(value)
    return text if len(text) <= 20 else text[:17] + "..."


FILLED = {"form_ns": "0", "solver_res_stat": "nan", "solver_res_eq": "nan",
          "solver_res_ineq": "nan", "solver_res_comp": "nan"}
"""Columns ``solves.csv`` gained, with the value a row written before them takes (a run
from before forms flew the sparse form, whose form time is 0; one from before the solver's
own residuals were kept has none)."""


def _upgraded(rows: list[list[str]], columns: tuple[str, ...]) -> list[list[str]]:
    """Rows of a ``solves.csv`` that lacks only :data:`FILLED` columns, with them filled.

    Anything else is returned as it is, for the caller's checks; a row of the old width
    gains the values, a row of another width is left to be refused.
    """
    if not rows or tuple(rows[0]) == columns:
        return rows
    header = list(rows[0])
    if [c for c in columns if c in header] != header or not set(columns) - set(header) <= set(
            FILLED):
        return rows
    where = [(columns.index(c), FILLED[c]) for c in columns if c not in header]
    out = [list(columns)]
    for row in rows[1:]:
        if len(row) == len(header):
            row = list(row)
            for index, value in where:
                row.insert(index, value)
        out.append(row)
    return out
