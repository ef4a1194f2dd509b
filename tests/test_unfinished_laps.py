"""A lap that did not finish has no lap time, in every table, figure and chart of a run.

An LMPC case of three laps whose third stalled after 5 s: its 'best lap' was that 5 s, its
'last lap' too, and github-action-benchmark was sent 5 s as the last lap.
"""

import copy
import json
import shutil
from pathlib import Path

import numpy as np

from qpbench.cli.main import main
from qpbench.report.compare import github_benchmark
from qpbench.report.history import METRICS
from qpbench.results.files import load_results
from qpbench.results.laps import finished_times, lap_time, last_lap_time

DATA = Path(__file__).parent / "data" / "small-run"
CASE = "lmpc/piqp/hot/default/safe"


def stalled_run(tmp_path):
    """The small run with its PIQP LMPC case flown on: a 40 s lap, then one that stalled."""
    doc = load_results(DATA)
    case = next(c for c in doc["cases"] if c["id"] == CASE)
    first = case["laps"][0]
    case["laps"] += [{**copy.deepcopy(first), "lap": 2, "lap_time_s": 40.0},
                     {**copy.deepcopy(first), "lap": 3, "lap_time_s": 5.0, "completed": False,
                      "reason": "stalled: less than 1.0 m of progress in 200 steps"}]
    case["status"], case["error"] = "failed", "lap 3: stalled"
    out = tmp_path / "run"
    shutil.copytree(DATA, out)
    (out / "results.json").write_text(json.dumps(doc))
    with np.load(DATA / "laps.npz") as traces:
        arrays = dict(traces)
    for key in [k for k in arrays if k.startswith(f"{CASE}/lap1/")]:
        for lap in (2, 3):  # the laps flown on draw as the first did
            arrays[key.replace("/lap1/", f"/lap{lap}/")] = arrays[key]
    np.savez(out / "laps.npz", **arrays)
    return out, case, first["lap_time_s"]


def test_the_lap_helpers():
    done, stalled = {"lap_time_s": 40.0, "completed": True}, {"lap_time_s": 5.0,
                                                              "completed": False}
    assert lap_time(done) == 40.0 and lap_time(stalled) is None
    assert lap_time({"lap_time_s": 36.0}) == 36.0  # older files: finished laps only
    case = {"laps": [done, stalled]}
    assert finished_times(case) == [40.0] and last_lap_time(case) is None
    assert last_lap_time({"laps": []}) is None


def test_a_report_never_shows_an_unfinished_lap_as_a_lap_time(tmp_path, capsys):
    out, case, first = stalled_run(tmp_path)
    assert main(["report", str(out)]) == 0
    row = next(line for line in (out / "report.md").read_text().splitlines()
               if line.startswith(f"| {CASE} | failed"))
    cells = [cell.strip() for cell in row.split("|")[1:-1]]
    assert cells[2:5] == ["3", "-", f"{min(first, 40.0):.2f}"]  # laps, last lap, best lap


def test_charts_and_trends_leave_an_unfinished_last_lap_out(tmp_path):
    out, case, _ = stalled_run(tmp_path)
    names = [e["name"] for e in json.loads(github_benchmark(load_results(out)))]
    assert f"{CASE} last lap" not in names and f"{CASE} largest excursion" in names
    assert METRICS["last-lap"][1](case) is None
