"""One reader per input kind (issue 32, class 2): a grid a results file stores is held to
the rules of the options that make it, and a merge takes only its parts' grid points.

``tradeoff --resume`` reads the spec its results stored; a horizon, a safe set or a lap
count past what the options take (or not a whole number) is refused in one line before
any point is planned. ``merge`` leaves out a case that is no point of its part's grid
and says how many it left out; ``optimal --from`` refuses a start lap that is not finite.
"""

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import test_tradeoff_merge as hand
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from support import one_error

from qpbench.cli import optimal as cli_optimal
from qpbench.cli.main import main
from qpbench.results.files import load_results
from qpbench.run import grid_run, tradeoff_run
from qpbench.run.sweep_file import GRID_LIMITS

pytestmark = hand.pytestmark


def _never_flown(*args, **kwargs):
    raise AssertionError("the command went on to fly what it should have refused")


@settings(max_examples=30, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(key=st.sampled_from(["horizon", "safe_set_points", "laps"]),
       value=st.sampled_from([0, -1, 10**9, 1.5, True, "30", None, 2**63]))
def test_a_stored_grid_is_held_to_the_options_limits(tmp_path_factory, monkeypatch, capsys,
                                                     key, value):
    monkeypatch.setattr(grid_run, "execute", _never_flown)
    monkeypatch.setattr(tradeoff_run, "plan_points", _never_flown)
    out = hand.part(tmp_path_factory.mktemp("t") / "map", hand.spec_of())
    path = out / "results.json"
    doc = json.loads(path.read_text())
    doc["meta"]["tradeoff"]["spec"][key] = value
    path.write_text(json.dumps(doc))
    one_error(capsys, ["tradeoff", "--resume", str(out)], "no readable tradeoff grid",
              f"{key} must be a whole number from 1 to {GRID_LIMITS[key]}")


def test_a_merge_takes_only_points_of_its_parts_grids(tmp_path, capsys):
    a = hand.part(tmp_path / "a", hand.spec_of(tolerances=(0.1,)))
    b = hand.part(tmp_path / "b", hand.spec_of(tolerances=(0.01,)))
    path = a / "results.json"
    doc = json.loads(path.read_text())
    stray = {**doc["cases"][-1], "id": "lmpc/piqp/hot/tol=0.5/safe/N=30/K=60/laps=2/loop"}
    doc["cases"].append(stray)  # a case of no grid: edited in
    path.write_text(json.dumps(doc))
    assert main(["merge", str(a), str(b), "--out", str(tmp_path / "m")]) == 0
    said = capsys.readouterr().out
    merged = load_results(tmp_path / "m")
    assert stray["id"] not in {c["id"] for c in merged["cases"]}
    assert [p["left_out"] for p in merged["meta"]["tradeoff"]["parts"]] == [1, 0]
    assert f"merged {len(merged['cases'])} of the united grid's" in said
    assert "1 case(s) of no part's grid left out" in said


def test_optimal_from_refuses_a_start_lap_that_is_not_finite(tmp_path, monkeypatch, capsys):
    """The start lap's positions are the run's file: checked finite before IPOPT sees them."""
    pytest.importorskip("casadi")
    monkeypatch.setattr(cli_optimal, "optimal_lap", _never_flown)
    run = tmp_path / "run"
    shutil.copytree(Path(__file__).parent / "data" / "small-run", run)
    doc = load_results(run)
    _, case_id, number = min((lap["lap_time_s"], c["id"], lap["lap"]) for c in doc["cases"]
                             if c["controller"] == "lmpc" for lap in c["laps"])
    with np.load(run / "laps.npz") as data:
        arrays = {key: data[key] for key in data.files}
    arrays[f"{case_id}/lap{number}/position"][5, 1] = np.nan
    np.savez(run / "laps.npz", **arrays)
    one_error(capsys, ["optimal", "--from", str(run), "--out", str(tmp_path / "o.npz")],
              f"the positions of lap {number} of {case_id!r} are not all finite")
