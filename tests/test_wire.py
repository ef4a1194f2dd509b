"""What a sweep's Dask worker returns: JSON bytes that round-trip, and nothing else taken."""

import copy
import json
import math

import numpy as np
import pytest

from qpbench.errors import ResultsError
from qpbench.results.files import json_default
from qpbench.run import wire
from qpbench.run.cases import Case
from qpbench.run.summary import CaseRun
from qpbench.run.sweep import Point, run_point

POINT = Point(Case("mpc", "piqp", "hot", "default", "loop", "safe"), "loop", 10, 60, 1)
LAP = f"{POINT.id}/lap1"


@pytest.fixture(scope="module")
def flown():
    """A point's run, and the JSON document a worker sends for it."""
    run = run_point(POINT, {})
    return run, json.loads(wire.encode_run(run))


def decode(blob):
    return wire.decode_run(blob, POINT.id, POINT.case, POINT.params)


def test_a_good_payload_round_trips_exactly(flown):
    run, _ = flown
    back = decode(wire.encode_run(run))
    as_json = json.dumps(run.entry, sort_keys=True, default=json_default)
    assert json.dumps(back.entry, sort_keys=True) == as_json
    assert len(back.rows) == len(run.rows) > 100
    # NaN too; a status is its text (a str-valued Status member in the local rows)
    assert [repr(r) for r in back.rows] == [
        repr(tuple(str(v) if isinstance(v, str) else v for v in r)) for r in run.rows]
    nan_row = (*run.rows[0][:-1], float("nan"))  # a residual that was not computed
    assert math.isnan(decode(wire.encode_run(CaseRun(run.entry, [nan_row], {}))).rows[0][-1])
    assert set(back.traces) == set(run.traces)
    for key, values in run.traces.items():
        assert back.traces[key].dtype == np.float64
        np.testing.assert_array_equal(back.traces[key], values)


def test_a_worker_failure_is_its_message(flown):
    failure = decode(wire.encode_failure(RuntimeError("no such solver here")))
    assert failure == wire.WorkerFailure("RuntimeError: no such solver here")


class Hostile:
    """An object that would run code if anything unpickled, compared, printed or read it."""

    touched = []

    def __reduce__(self):
        Hostile.touched.append("reduce")
        return (print, ("pwned",))

    def __getattr__(self, name):
        Hostile.touched.append(name)
        raise AttributeError(name)

    def __eq__(self, other):
        Hostile.touched.append("eq")
        return True

    __hash__ = object.__hash__

    def __repr__(self):
        Hostile.touched.append("repr")
        return "pwned"

    __str__ = __repr__


class LooksLikeBytes:
    """Passes ``isinstance(x, bytes)`` through its ``__class__``."""

    @property
    def __class__(self):
        return bytes


class BytesSubclass(bytes):
    pass


BAD_BLOBS = {
    "a hostile object": (Hostile(), "not bytes"),
    "an object that looks like bytes": (LooksLikeBytes(), "not bytes"),
    "a bytes subclass": (BytesSubclass(b"{}"), "not bytes"),
    "a str of JSON": ('{"format": "qpbench-point"}', "not bytes"),
    "a dict": ({"format": "qpbench-point"}, "not bytes"),
    "None": (None, "not bytes"),
    "a pickle": (b"\x80\x04\x95\x05\x00\x00\x00\x00\x00\x00\x00K\x01.", "not JSON text"),
    "not UTF-8": (b"\xff\xfe\x00{", "not JSON text"),
    "empty": (b"", "not JSON text"),
    "nested too deep": (b"[" * 200_000 + b"]" * 200_000, "nested too deep"),
    "a JSON list": (b"[1, 2]", "no format"),
    "a JSON string": (b'"qpbench-point"', "no format"),
}


@pytest.mark.parametrize("name", BAD_BLOBS)
def test_what_is_not_json_bytes_is_refused_in_one_line(name):
    blob, message = BAD_BLOBS[name]
    refused(blob, message)
    assert Hostile.touched == []  # refused without being read, compared or printed


def refused(blob, message):
    with pytest.raises(ResultsError) as err:
        decode(blob)
    text = str(err.value)
    assert text.startswith(f"refused what the Dask cluster returned for point {POINT.id}: ")
    assert message in text
    assert "\n" not in text and len(text) < 300


def test_a_result_too_large_is_refused_before_it_is_parsed(flown, monkeypatch):
    blob = wire.encode_run(flown[0])
    monkeypatch.setattr(wire, "MAX_PAYLOAD_BYTES", len(blob) - 1)
    refused(blob, f"{len(blob)} bytes, more than {len(blob) - 1}")


def _set(path, value):
    """A change to the document: ``value`` at ``path`` (keys and indices)."""
    def change(doc):
        *head, last = path
        for key in head:
            doc = doc[key]
        doc[last] = value
    return change


def _drop(*path):
    def change(doc):
        *head, last = path
        for key in head:
            doc = doc[key]
        del doc[last]
    return change


BAD_DOCS = {
    "no format": (_drop("format"), "no format"),
    "another format": (_set(["format"], "qpbench-results"), "no format"),
    "another version": (_set(["version"], 2), "format version 2"),
    "a version as a string": (_set(["version"], "1"), "format version '1'"),
    "an extra key": (_set(["code"], "import os"), "keys, not those of a result"),
    "no rows": (_drop("rows"), "keys, not those of a result"),
    "an entry that is a list": (_set(["entry"], []), "the entry is not an object"),
    "another point's id": (_set(["entry", "id"], "lqr"), "entry 'id'"),
    "another solver": (_set(["entry", "solver"], "osqp"), "entry 'solver'"),
    "no controller": (_drop("entry", "controller"), "entry 'controller'"),
    "a horizon as a float": (_set(["entry", "params", "horizon"], 10.0), "entry 'params'"),
    "an extra parameter": (_set(["entry", "params", "x"], 1), "entry 'params'"),
    "an unknown status": (_set(["entry", "status"], "pwned"), "entry 'status'"),
    "an error that is a number": (_set(["entry", "error"], 3), "entry 'error'"),
    "an error of a megabyte": (_set(["entry", "error"], "x" * 2**20), "entry 'error'"),
    "laps that are an object": (_set(["entry", "laps"], {}), "entry 'laps'"),
    "a lap that is a number": (_set(["entry", "laps", 0], 1), "lap 1"),
    "a lap numbered true": (_set(["entry", "laps", 0, "lap"], True), "lap 1"),
    "a lap numbered 2": (_set(["entry", "laps", 0, "lap"], 2), "lap 1"),
    "a lap time as a string": (_set(["entry", "laps", 0, "lap_time_s"], "20.85"),
                               "lap 1 'lap_time_s'"),
    "a lap time that is null": (_set(["entry", "laps", 0, "lap_time_s"], None),
                                "lap 1 'lap_time_s'"),
    "steps as a float": (_set(["entry", "laps", 0, "steps"], 417.0), "lap 1 'steps'"),
    "completed as 1": (_set(["entry", "laps", 0, "completed"], 1), "lap 1 'completed'"),
    "no solves": (_drop("entry", "solves"), "entry 'solves'"),
    "a negative count": (_set(["entry", "solves", "count"], -1), "solves 'count'"),
    "a count as a bool": (_set(["entry", "solves", "failed"], False), "solves 'failed'"),
    "a summary as a list": (_set(["entry", "solves", "solve_ms"], [1.0]), "solves 'solve_ms'"),
    "a median as a string": (_set(["entry", "solves", "iterations", "median"], "11"),
                             "solves 'iterations' 'median'"),
    "rows as a string": (_set(["rows"], "x"), "rows"),
    "a row that is an object": (_set(["rows", 0], {}), "a row's length"),
    "a row too short": (lambda d: d["rows"][0].pop(), "a row's length"),
    "a row too long": (lambda d: d["rows"][0].append(1), "a row's length"),
    "a row of another point": (_set(["rows", 0, 0], "lqr"), "a row's case columns"),
    "a row of another solver": (_set(["rows", 0, 2], "osqp"), "a row's case columns"),
    "a lap number as a string": (_set(["rows", 0, 6], "1"), "a row's case columns"),
    "a step as a string": (_set(["rows", 0, 7], "0"), "a row's solve fields"),
    "a status that is a list": (_set(["rows", 0, 8], ["solved"]), "a row's solve fields"),
    "ok as 1": (_set(["rows", 0, 9], 1), "a row's solve fields"),
    "a residual as null": (_set(["rows", 0, -1], None), "a row's solve fields"),
    "a reason of a megabyte": (_set(["rows", 0, 10], "x" * 2**20), "a row's text"),
    "traces as a list": (_set(["traces"], []), "traces"),
    "a trace outside the point": (_set(["traces", "../../etc/passwd"], [1.0]), "trace"),
    "a trace of another point": (_set(["traces", "lqr/lap1/s"], [1.0]), "trace"),
    "a trace of a lap not flown": (_set(["traces", f"{POINT.id}/lap2/s"], [1.0]), "trace"),
    "a trace of an unknown name": (_set(["traces", f"{LAP}/code"], [1.0]), "trace"),
    "a trace of strings": (_set(["traces", f"{LAP}/s"], ["1.5"]), "other than numbers"),
    "a trace of booleans": (_set(["traces", f"{LAP}/speed"], [True]), "other than numbers"),
    "a trace that is a number": (_set(["traces", f"{LAP}/s"], 1.5), "trace"),
    "nested lists as a 1-D trace": (_set(["traces", f"{LAP}/s"], [[1.0]]),
                                    "other than numbers"),
    "ragged positions": (_set(["traces", f"{LAP}/position", 0], [1.0, 2.0]), "trace"),
    "positions of four": (_set(["traces", f"{LAP}/position", 0], [1.0, 2.0, 3.0, 4.0]),
                          "trace"),
    "a position of strings": (_set(["traces", f"{LAP}/position", 0], ["a", "b", "c"]),
                              "other than numbers"),
}


UNSAVABLE = {
    # a result of the right shape whose entry results.json could not hold: the point's failure
    "NaN in the entry": (_set(["entry", "extra"], float("nan")), "non-finite"),
    "infinity in a lap": (_set(["entry", "laps", 0, "lap_time_s"], float("inf")),
                          "non-finite"),
    "a negative lap time": (_set(["entry", "laps", 0, "lap_time_s"], -1.0),
                            "entry.laps[0].lap_time_s"),
    "no failure streak": (_drop("entry", "laps", 0, "max_failure_streak"),
                          "entry.laps[0] lacks 'max_failure_streak'"),
}


@pytest.mark.parametrize("name", UNSAVABLE)
def test_an_answer_results_json_could_not_hold_is_the_points_failure(flown, name):
    change, message = UNSAVABLE[name]
    doc = copy.deepcopy(flown[1])
    change(doc)
    failure = decode(json.dumps(doc).encode())
    assert isinstance(failure, wire.WorkerFailure) and message in failure.message, failure


@pytest.mark.parametrize("name", BAD_DOCS)
def test_a_result_that_is_not_the_points_is_refused_in_one_line(flown, name):
    change, message = BAD_DOCS[name]
    doc = copy.deepcopy(flown[1])
    change(doc)
    refused(json.dumps(doc).encode(), message)


@pytest.mark.parametrize(("doc", "message"), [
    ({"failure": {"cmd": "rm"}}, "failure is not a string"),
    ({"failure": "x" * 2**20}, "failure is not a string"),
    ({"failure": "boom", "entry": {}}, "a failure with other keys"),
])
def test_a_malformed_failure_is_refused(doc, message):
    refused(json.dumps({"format": "qpbench-point", "version": 1, **doc}).encode(), message)
