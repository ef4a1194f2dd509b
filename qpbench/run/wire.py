"""What a sweep's Dask worker sends back: JSON bytes, decoded safely and checked.

A worker of a Dask cluster returns one point's results as UTF-8 JSON text in ``bytes``
(:func:`encode_run`), never as Python objects: the results entry and the ``solves.csv``
rows as plain values, each lap trace as a list of floats. The client takes nothing else
(:func:`decode_run`): a result that is not ``bytes``, not JSON, larger than
:data:`MAX_PAYLOAD_BYTES`, or that does not match the wire's shape (keys, types, sizes,
and the point it was asked for) is refused with one line, and nothing in it is turned
into an object other than dicts, lists, strings, numbers and float arrays. A result of
the right shape whose entry breaks the rules every reader of ``results.json`` holds a case
to (:data:`qpbench.results.schema.CASE`, the one check of ``load_results``: a lap time
below 0, a missing streak, a non-finite number) would make the saved file unreadable: it
is that point's failure (a :class:`WorkerFailure`, saved as ``crashed``), never saved.

This protects qpbench's own use of what comes back. Dask's protocol deserialises its
messages itself (with pickle, for task errors among others) before qpbench sees them, so a
scheduler address must still be a cluster you trust.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any, get_type_hints

import numpy as np

from qpbench.errors import ResultsError
from qpbench.measure.record import SolveRecord
from qpbench.results.files import json_default
from qpbench.results.schema import CASE, SchemaError, check
from qpbench.run.cases import Case
from qpbench.run.summary import SOLVES_COLUMNS, CaseRun
from qpbench.untrusted import shown

WIRE_FORMAT = "qpbench-point"
WIRE_VERSION = 1
MAX_PAYLOAD_BYTES = 256 * 2**20
"""The most a point's result may weigh (a 30-lap LMPC case weighs about 10 MB)."""
MAX_STRING = 100_000
"""The longest string a result may hold (an error message, a failure reason)."""
STATUSES = ("ok", "failed", "timeout", "crashed", "unsupported")
NUMBER = (int, float)
LAP_KEYS: dict[str, Any] = {"lap": int, "completed": bool, "lap_time_s": NUMBER,
                            "steps": int, "max_track_violation_m": NUMBER,
                            "solver_failures": int}
SUMMARIES = ("solve_ms", "setup_ms", "overhead_ms", "iterations", "primal_residual",
             "dual_residual", "duality_gap")
SUMMARY_KEYS = ("median", "p90", "p99", "max")
TRACES = {"s": 1, "e_l": 1, "e_n": 1, "speed": 1, "position": 2}
"""Each lap trace's name and number of dimensions (positions are rows of three)."""
ROW_KINDS = [NUMBER if kind is float else kind
             for kind in get_type_hints(SolveRecord).values()]
"""The type of each solve record field in a row, after the case's columns and the lap."""


@dataclass(frozen=True)
class WorkerFailure:
    """A point whose worker raised: the worker's one-line account of it."""

    message: str


def encode_run(run: CaseRun) -> bytes:
    """A point's results as JSON bytes: what a Dask worker returns."""
    doc = {"format": WIRE_FORMAT, "version": WIRE_VERSION, "entry": run.entry,
           "rows": [list(row) for row in run.rows],
           "traces": {k: np.asarray(v, dtype=float).tolist() for k, v in run.traces.items()}}
    return json.dumps(doc, default=json_default).encode()


def encode_failure(exc: Exception) -> bytes:
    """A worker's exception as JSON bytes, instead of the exception object."""
    doc = {"format": WIRE_FORMAT, "version": WIRE_VERSION,
           "failure": f"{type(exc).__name__}: {exc}"[:MAX_STRING]}
    return json.dumps(doc).encode()


def decode_run(blob: object, point_id: str, case: Case,
               params: dict[str, Any]) -> CaseRun | WorkerFailure:
    """The run a worker sent for the point ``point_id``, or why it failed; else refused.

    Raises
    ------
    ResultsError
        When ``blob`` is anything but the JSON of a result for this very point.

    """
    try:
        return _decoded(blob, point_id, case, params)
    except RecursionError:  # json's own limit, on a hostile nesting
        why = "nested too deep for JSON"
    except _Unsavable as exc:  # the point's answer, not the cluster, is at fault
        return WorkerFailure(f"refused its answer: {exc}")
    except _Refused as exc:
        why = str(exc)
    raise ResultsError(f"refused what the Dask cluster returned for point {point_id}: {why}")


def _decoded(blob: object, point_id: str, case: Case,
             params: dict[str, Any]) -> CaseRun | WorkerFailure:
    doc = _document(blob)
    if "failure" in doc:
        _expect(set(doc) == {"format", "version", "failure"}, "a failure with other keys")
        return WorkerFailure(_string(doc["failure"], "failure"))
    _expect(set(doc) == {"format", "version", "entry", "rows", "traces"},
            f"{len(doc)} keys, not those of a result")
    entry = _entry(doc["entry"], point_id, case, params)
    rows = _rows(doc["rows"], point_id, case)
    return CaseRun(entry, rows, _traces(doc["traces"], point_id, len(entry["laps"])))


class _Refused(Exception):
    """What is wrong with a worker's result."""


class _Unsavable(_Refused):
    """A well-formed result for the point whose entry ``results.json`` could not hold."""


def _expect(condition: bool, what: str) -> None:
    if not condition:
        raise _Refused(f"not a qpbench point result ({what})")


def _document(blob: object) -> dict[str, Any]:
    """The top level of a result: JSON bytes of the expected format and version."""
    if type(blob) is not bytes:  # exactly bytes: no subclass, no look-alike
        raise _Refused("not bytes of JSON text")
    if len(blob) > MAX_PAYLOAD_BYTES:
        raise _Refused(f"{len(blob)} bytes, more than {MAX_PAYLOAD_BYTES}")
    try:
        doc = json.loads(blob)
    except ValueError as exc:  # UnicodeDecodeError is a ValueError
        raise _Refused(f"not JSON text ({type(exc).__name__})") from None
    _expect(isinstance(doc, dict) and doc.get("format") == WIRE_FORMAT, "no format")
    if doc.get("version") != WIRE_VERSION:
        raise _Refused(f"format version {repr(doc.get('version'))[:20]}, this qpbench reads "
                       f"{WIRE_VERSION}: do the workers run the same qpbench?")
    return doc  # type: ignore[no-any-return]


def _string(value: Any, where: str) -> str:
    _expect(type(value) is str and len(value) <= MAX_STRING, f"{where} is not a string")
    return value  # type: ignore[no-any-return]


def _same(value: Any, expected: Any) -> bool:
    """Equal as JSON, so that neither 1.0 nor true passes for 1."""
    return json.dumps(value, sort_keys=True) == json.dumps(expected, sort_keys=True)


def _is(value: Any, kind: Any) -> bool:
    """Whether a JSON value is of ``kind`` (a bool is no number here)."""
    kinds = kind if isinstance(kind, tuple) else (kind,)
    return type(value) in kinds


def _entry(entry: Any, point_id: str, case: Case, params: dict[str, Any]) -> dict[str, Any]:
    """The results entry, checked against the point asked for and the results schema."""
    _expect(isinstance(entry, dict), "the entry is not an object")
    asked = {"id": point_id, "params": params, "controller": case.controller,
             "solver": case.solver, "mode": case.mode, "profile": case.profile,
             "track": case.track, "constraints": case.constraints}
    for key, value in asked.items():
        _expect(key in entry and _same(entry[key], value), f"entry {shown(key)} is not the point's")
    _expect(entry.get("status") in STATUSES, "entry 'status'")
    if entry.get("error") is not None:
        _string(entry["error"], "entry 'error'")
    laps = entry.get("laps")
    _expect(isinstance(laps, list), "entry 'laps'")
    for number, lap in enumerate(laps, start=1):
        _lap(lap, number)
    _solves(entry.get("solves"))
    try:  # what results.json can hold: no NaN, no nesting past what JSON writers take
        json.dumps(entry, allow_nan=False)
    except (ValueError, RecursionError):
        raise _Unsavable("the entry holds non-finite numbers or is nested too deep") from None
    try:  # the rules every reader of results.json holds a case to (load_results)
        check(entry, CASE, "entry")
    except SchemaError as exc:
        raise _Unsavable(str(exc)) from None
    return entry


def _lap(lap: Any, number: int) -> None:
    _expect(isinstance(lap, dict) and lap.get("lap") == number, f"lap {number}")
    for key, kind in LAP_KEYS.items():
        _expect(_is(lap.get(key), kind), f"lap {number} {shown(key)}")


def _solves(solves: Any) -> None:
    _expect(isinstance(solves, dict), "entry 'solves'")
    for key in ("count", "failed"):
        _expect(_is(solves.get(key), int) and solves[key] >= 0, f"solves {shown(key)}")
    for name in SUMMARIES:
        values = solves.get(name)
        _expect(isinstance(values, dict), f"solves {shown(name)}")
        for key in SUMMARY_KEYS:
            _expect(values.get(key) is None or _is(values[key], NUMBER),  # absent: the schema's
                    f"solves {shown(name)} {shown(key)}")


def _rows(rows: Any, point_id: str, case: Case) -> list[tuple[Any, ...]]:
    """The ``solves.csv`` rows: the point's columns, a lap number, a typed solve record."""
    _expect(isinstance(rows, list), "rows")
    columns = [point_id, *case.columns[1:]]
    head = len(columns)
    for row in rows:
        _expect(isinstance(row, list) and len(row) == len(SOLVES_COLUMNS), "a row's length")
        _expect(row[:head] == columns and _is(row[head], int), "a row's case columns")
        for value, kind in zip(row[head + 1:], ROW_KINDS):
            _expect(_is(value, kind), "a row's solve fields")
            if kind is str:
                _string(value, "a row's text")
    return [tuple(row) for row in rows]


def _traces(traces: Any, point_id: str, laps: int) -> dict[str, np.ndarray]:
    """The lap traces as float arrays: known names, laps the entry has, numbers only."""
    _expect(isinstance(traces, dict), "traces")
    names = {f"{point_id}/lap{n}/{name}": dims for n in range(1, laps + 1)
             for name, dims in TRACES.items()}
    arrays = {}
    for key, values in traces.items():
        _expect(key in names, f"trace {key[:80]!r}")
        arrays[key] = _trace(values, names[key], key)
    return arrays


def _trace(values: Any, dims: int, key: str) -> np.ndarray:
    _expect(isinstance(values, list), f"trace {key!r}")
    flat = values
    if dims == 2:
        _expect(all(isinstance(v, list) and len(v) == 3 for v in values), f"trace {key!r}")
        flat = [x for v in values for x in v]
    _expect(all(_is(x, NUMBER) for x in flat), f"trace {key!r} holds other than numbers")
    return np.array(values, dtype=np.float64)
