"""The report's inputs beside ``results.json``: the lap traces, the solves, the replay.

A run's directory is untrusted input like any file: each reader checks what the report
will use of its file (keys, types, shapes, finite numbers) before the report uses it, and
raises :class:`~qpbench.errors.ResultsError` in one line naming the file and the fault.
``results.json`` itself is read and checked by :func:`qpbench.results.files.load_results`.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from qpbench.errors import ResultsError
from qpbench.measure.replay_summary import REPLAY_FORMAT, REPLAY_VERSION
from qpbench.results.readers import Unreadable, read_csv, read_json, read_npz, why
from qpbench.results.schema import Anything, Bool, ListOf, MapOf, Num, Obj, SchemaError, Str, check
from qpbench.untrusted import shown

LAP_KEYS = ("position", "s", "e_l", "e_n", "speed")
"""The per-step traces of a lap that the figures draw."""
SOLVE_COLUMNS = ("case", "call_ns", "primal_residual_rel", "dual_residual_rel")
"""The columns of ``solves.csv`` that the report needs."""
EXTRA_COLUMNS = ("lap", "step", "overhead_ns")
"""Columns the report reads when they are there (older files lack some)."""


@dataclass(frozen=True)
class SolveTable:
    """One case's solves, in the order of ``solves.csv``: what the figures and tables read."""

    call_ms: np.ndarray
    residual: np.ndarray
    """The larger of the relative primal and dual residuals (NaN without duals)."""
    lap: np.ndarray
    """The lap of each solve (NaN in files without the column)."""
    step: np.ndarray
    """The step of each solve within its lap (NaN in files without the column)."""
    overhead_ms: np.ndarray
    """Harness time of the step outside the backend call (NaN in files without it)."""


_ANY_NUMBER = Num(null=True, finite=False)  # replay summaries hold NaN when nothing solved
_MEDIAN = Obj({"median": _ANY_NUMBER})
ENTRY = Obj({"id": Str(), "status": Str()}, {"error": Str(null=True)})
ENTRY_OK = Obj(
    {"success_rate": _ANY_NUMBER, "call_ms": Obj({"median": _ANY_NUMBER, "p99": _ANY_NUMBER}),
     "objective_error": _MEDIAN,
     "u0_error": Obj({"max": _ANY_NUMBER}, {"median": _ANY_NUMBER})},
    {"best_call_ms": _MEDIAN, "warning": Str(null=True), "repeats": Num(whole=True),
     "repeat_medians_ms": ListOf(_ANY_NUMBER), "first_call_ms": Obj({}, {"median": _ANY_NUMBER}),
     "suboptimality": Obj({"median": _ANY_NUMBER}, {"max": _ANY_NUMBER})},
)
REPLAY = Obj({
    "meta": Obj({"qps": Num(whole=True, minimum=0)},
                {"trace": MapOf(Anything()), "reference_solver": Str(null=True),
                 "step_cost": Num(null=True), "repeats": Num(whole=True, minimum=1),
                 "reference_version": Str(null=True), "reference_contestant": Bool(),
                 "sizes": MapOf(Num(whole=True, minimum=0))}),
    "entries": ListOf(ENTRY),
    "performance_profile": Obj({"tau": ListOf(Num(minimum=1)),
                                "share": MapOf(ListOf(Num(minimum=0)))}),
})
"""What the report needs of ``replay.json`` (entries whose status is ``ok``: ENTRY_OK too)."""



def read_traces(path: Path) -> dict[str, np.ndarray]:
    """Every array of ``laps.npz``; a lap's are checked when it is drawn (:func:`lap_traces`)."""
    try:
        return read_npz(path)
    except (OSError, Unreadable) as exc:
        raise ResultsError(f"cannot read the lap traces {shown(path)}: {why(exc)}") from exc


def lap_traces(traces: dict[str, np.ndarray], case: str, lap: int,
               path: Path) -> dict[str, np.ndarray]:
    """The traces of ``case``'s lap ``lap``, checked: every key, finite, matching lengths."""
    prefix = f"{case}/lap{lap}/"
    found = {k[len(prefix):]: v for k, v in traces.items() if k.startswith(prefix)}
    missing = [key for key in LAP_KEYS if key not in found]
    if missing:
        raise ResultsError(f"{shown(path)} lacks {', '.join(missing)} of lap {lap} of {case!r}")
    for key in LAP_KEYS:
        if found[key].dtype.kind not in "iuf" or not np.isfinite(found[key]).all():
            raise ResultsError(f"{shown(path)}: {key} of lap {lap} of {case!r} must hold finite "
                               "numbers")
    steps = found["s"].shape[0] if found["s"].ndim == 1 else -1
    shapes = {"position": (steps, 3), "s": (steps,), "e_l": (steps,), "e_n": (steps,),
              "speed": (steps - 1,)}
    bad = next((key for key, shape in shapes.items() if found[key].shape != shape), None)
    if steps < 1 or bad is not None:
        raise ResultsError(f"{shown(path)}: the traces of lap {lap} of {case!r} do not fit "
                           f"together ({bad or 's'} has the shape {found[bad or 's'].shape})")
    return {key: found[key].astype(float) for key in LAP_KEYS}


def solve_columns(path: Path, cases: set[str]) -> tuple[dict[str, np.ndarray],
                                                        dict[str, float]]:
    """Per case of ``cases``: the backend call times (ms) and its median relative residual.

    The residual of a solve is the larger of its relative primal and dual residuals.
    Rows of other cases (left by a run that stopped between two writes) are passed over.
    """
    tables = solve_tables(path, cases)
    accuracy = {c: float(np.nanmedian(t.residual)) if np.isfinite(t.residual).any()
                else float("nan") for c, t in tables.items()}
    return {c: t.call_ms for c, t in tables.items()}, accuracy


def solve_tables(path: Path, cases: set[str]) -> dict[str, SolveTable]:
    """Per case of ``cases``, its rows of ``solves.csv`` as a :class:`SolveTable`."""
    rows: dict[str, list[list[float]]] = {}
    for case, (call_ns, p, d, *extra) in _solve_rows(path):
        if case in cases:
            rows.setdefault(case, []).append([call_ns / 1e6, max(p, d) if np.isfinite(d)
                                              else np.nan, *extra])
    tables = {}
    for case, values in rows.items():
        a = np.array(values, dtype=float)
        tables[case] = SolveTable(a[:, 0], a[:, 1], a[:, 2], a[:, 3], a[:, 4] / 1e6)
    return tables


def _solve_rows(path: Path) -> Iterator[tuple[str, list[float]]]:
    """The report's columns of every row of ``solves.csv``, checked (NaN where absent)."""
    try:
        rows = read_csv(path)
        header = next(rows, [])
        missing = [c for c in SOLVE_COLUMNS if c not in header]
        if missing:
            raise ResultsError(f"{shown(path)} lacks the column(s) {', '.join(missing)}")
        where = [header.index(c) for c in SOLVE_COLUMNS]
        where += [header.index(c) if c in header else -1 for c in EXTRA_COLUMNS]
        for number, row in enumerate(rows, start=2):
            if len(row) != len(header):
                raise ResultsError(f"{shown(path)}: row {number} has {len(row)} fields, not "
                                   f"{len(header)} (cut short?)")
            case, *numbers = (row[i] if i >= 0 else "nan" for i in where)
            yield case, _floats(numbers, path, number)
    except (OSError, Unreadable) as exc:
        raise ResultsError(f"cannot read {shown(path)}: {why(exc)}") from exc


def _floats(texts: list[str], path: Path, number: int) -> list[float]:
    try:
        return [float(text) for text in texts]
    except ValueError:
        raise ResultsError(f"{shown(path)}: row {number} holds {texts} where numbers belong") \
            from None


def read_replay(path: Path) -> dict[str, Any] | None:
    """``replay.json``, checked, when the run replayed a QP sequence (else ``None``)."""
    if not path.exists():
        return None
    try:
        doc = read_json(path, allow_nan=True)
    except (OSError, Unreadable) as exc:
        raise ResultsError(f"cannot read {shown(path)}: {why(exc)}") from exc
    if not isinstance(doc, dict) or doc.get("format") != REPLAY_FORMAT \
            or doc.get("version") != REPLAY_VERSION:
        raise ResultsError(f"{shown(path)} is not a qpbench replay file of version "
                           f"{REPLAY_VERSION}")
    try:
        check(doc, REPLAY, "replay")
        for i, entry in enumerate(doc["entries"]):
            if entry["status"] == "ok":
                check(entry, ENTRY_OK, f"replay.entries[{i}]")
        profile = doc["performance_profile"]
        for label, share in profile["share"].items():
            if len(share) != len(profile["tau"]):
                raise SchemaError(f"the profile of {label!r} has {len(share)} points for "
                                  f"{len(profile['tau'])} values of tau")
    except SchemaError as exc:
        raise ResultsError(f"{shown(path)} is damaged: {exc}") from exc
    return doc
