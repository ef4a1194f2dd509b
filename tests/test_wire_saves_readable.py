"""One reader per input kind (issue 32, class 2): nothing the cluster wire takes makes the
saved results unreadable.

A worker's answer for a point, damaged anywhere in its entry (a key dropped, a value made
negative, null, text, a boolean or huge), is either refused (the cluster is at fault:
exit 2), or that point's failure, or taken; what is taken is saved by the results writer
and read back by ``load_results``, the reader of every command: the wire and the reader
hold a case to the same rules (:data:`qpbench.results.schema.CASE`).
"""

import copy
import json
import tempfile
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from qpbench.errors import ResultsError
from qpbench.results.files import ResultsWriter, load_results, metadata
from qpbench.run import wire
from qpbench.run.cases import Case
from qpbench.run.summary import SOLVES_COLUMNS
from qpbench.run.sweep import Point, run_point

POINT = Point(Case("mpc", "piqp", "hot", "default", "loop", "safe"), "loop", 5, 60, 1)
VALUES = [-1.0, -1, None, "x", True, 1e308 * 10, 0, 2**70, [], {}]


@pytest.fixture(scope="module")
def answer():
    """What a worker sends for a point it flew."""
    return json.loads(wire.encode_run(run_point(POINT, {})))


def _paths(value, path=()):
    """Every path to a value of the entry, the entry's own keys first."""
    if isinstance(value, dict):
        for key, item in value.items():
            yield (*path, key)
            yield from _paths(item, (*path, key))
    elif isinstance(value, list):
        for number, item in enumerate(value[:2]):
            yield (*path, number)
            yield from _paths(item, (*path, number))


def _damaged(doc, path, value):
    entry = doc["entry"]
    for key in path[:-1]:
        entry = entry[key]
    if value == "drop" and isinstance(entry, dict):
        del entry[path[-1]]
    else:
        entry[path[-1]] = value
    return doc


@settings(max_examples=300, deadline=None)
@given(data=st.data())
def test_what_the_wire_takes_the_results_file_reads(answer, data):
    path = data.draw(st.sampled_from(list(_paths(answer["entry"]))))
    value = data.draw(st.sampled_from(["drop", *VALUES]))
    doc = _damaged(copy.deepcopy(answer), path, value)
    try:
        run = wire.decode_run(json.dumps(doc).encode(), POINT.id, POINT.case, POINT.params)
    except ResultsError:
        return  # refused: nothing saved
    if isinstance(run, wire.WorkerFailure):
        assert run.message.startswith("refused its answer: ")
        return  # the point's failure: the sweep saves it as crashed, not this entry
    with tempfile.TemporaryDirectory() as tmp:
        writer = ResultsWriter(Path(tmp), metadata(["qpbench", "sweep"], {}), SOLVES_COLUMNS)
        writer.add(run.entry, run.rows, run.traces)
        load_results(Path(tmp))  # raises if what was taken made the file unreadable


def test_a_sweep_saves_an_unsavable_answer_as_that_points_failure(answer, tmp_path,
                                                                  monkeypatch, capsys):
    """End to end on a Dask cluster: the sweep goes on, its results stay readable."""
    distributed = pytest.importorskip("distributed")
    from qpbench.cli.main import main
    from qpbench.run import sweep

    doc = copy.deepcopy(answer)
    doc["entry"]["laps"][0]["lap_time_s"] = -1.0  # results.json could not hold it
    blob = json.dumps(doc).encode()
    monkeypatch.setattr(sweep, "remote_point", lambda point, settings, on_failure: blob)
    grid = tmp_path / "sweep.toml"
    grid.write_text('[grid]\nsolvers = ["piqp"]\nhorizon = [5]\ntracks = ["loop"]\n')
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster:
        assert main(["sweep", str(grid), "--scheduler", cluster.scheduler_address,
                     "--out", str(tmp_path / "out")]) == 0
    [case] = load_results(tmp_path / "out")["cases"]
    assert case["id"] == POINT.id and case["status"] == "crashed" and case["laps"] == []
    assert "refused its answer: entry.laps[0].lap_time_s" in case["error"]
    assert f"{POINT.id}: crashed (refused its answer" in capsys.readouterr().out
