"""The time-optimal lap: its NLP, its search, its independent check and its file."""

import json
from pathlib import Path

import numpy as np
import pytest
from support import one_error

pytest.importorskip("casadi")

from qpbench.cli.main import main  # noqa: E402
from qpbench.control.optimal import (  # noqa: E402
    CHECK_TOL,
    Reference,
    check_lap,
    fastest_lap,
)
from qpbench.control.optimal_nlp import CentrelineSpline, MaxProgress  # noqa: E402
from qpbench.control.scenario import World  # noqa: E402
from qpbench.errors import ResultsError  # noqa: E402
from qpbench.results.optimal_file import read_optimal, write_optimal  # noqa: E402
from qpbench.world.drone import INPUT_BOUND, POSITION  # noqa: E402
from qpbench.world.track_file import load_track  # noqa: E402

SMALL_RUN = Path(__file__).parent / "data" / "small-run"


@pytest.fixture(scope="module")
def loop():
    return World(load_track("loop"))


def _reference(world):
    lap = world.lqr_lap
    s = np.unwrap(lap.log.s, period=world.waypoints.length)
    return Reference(lap.log.x, lap.log.u, s - s[0], lap.steps, "the LQR lap")


def test_the_track_rows_are_the_exact_track_coordinates(loop):
    """Through the vertical and inverted: the NLP's rows are the projection's, to 1e-6 m."""
    wp = loop.waypoints
    rng = np.random.default_rng(1)
    s = rng.uniform(-5.0, wp.length + 5.0, 3000)
    e_l, e_n = rng.uniform(-7.5, 7.5, (2, s.size))
    points = wp.centreline.to_world(s, e_l, e_n)
    rows = np.asarray(CentrelineSpline(wp).track_rows().map(s.size)(points.T, s[None, :]))
    assert np.abs(rows[0]).max() < 1e-6
    assert np.abs(rows[1] - e_l).max() < 1e-6
    assert np.abs(rows[2] - e_n).max() < 1e-6


@pytest.fixture(scope="module")
def solved(loop):
    """The maximum-progress NLP at the LQR lap's own step count (LQR breaks the input bounds)."""
    ref = _reference(loop)
    return MaxProgress(loop.model, loop.waypoints, ref.steps).solve(*ref.guess(ref.steps))


def test_one_step_count_keeps_the_model_and_bounds(loop, solved):
    """At the LQR lap's own step count the maximum progress is past the finish."""
    assert solved.status == "Solve_Succeeded"
    assert solved.progress > loop.waypoints.length
    check = check_lap(loop.model, loop.waypoints, solved.x, solved.u)
    assert check.worst <= CHECK_TOL
    assert check.finish_step < solved.steps


def test_the_check_finds_each_breach(loop, solved):
    x, u = solved.x, solved.u
    bad = x.copy()
    bad[40, 1] += 1e-5
    assert check_lap(loop.model, loop.waypoints, bad, u).defect == pytest.approx(1e-5, rel=0.01)
    over = u.copy()
    over[3, 0] = INPUT_BOUND[0] + 2e-6
    assert check_lap(loop.model, loop.waypoints, x, over).input_excess > CHECK_TOL
    fast = x.copy()
    fast[7, 1] = 51.0
    assert check_lap(loop.model, loop.waypoints, fast, u).state_excess > CHECK_TOL
    out = x.copy()
    out[100:, POSITION[1]] += 30.0  # the rest of the lap far outside the tube
    assert check_lap(loop.model, loop.waypoints, out, u).tube_excess_m > 1.0
    assert check_lap(loop.model, loop.waypoints, x[:50], u[:49]).finish_step is None


@pytest.mark.slow
def test_the_fastest_lap_of_the_loop_is_checked_and_minimal(loop):
    ref = _reference(loop)
    lap = fastest_lap(loop.model, loop.waypoints, ref)
    check = check_lap(loop.model, loop.waypoints, lap.attempt.x, lap.attempt.u)
    assert check.defect <= CHECK_TOL and check.input_excess <= CHECK_TOL
    assert check.state_excess <= CHECK_TOL and check.tube_excess_m <= CHECK_TOL
    assert check.finish_step == lap.steps < ref.steps
    assert lap.unreached == lap.steps - 1  # one step fewer does not reach the finish


@pytest.mark.slow
def test_a_lap_kept_inside_a_margin_keeps_it_and_is_no_faster(loop):
    ref = _reference(loop)
    free = fastest_lap(loop.model, loop.waypoints, ref)
    kept = fastest_lap(loop.model, loop.waypoints, ref, margin_m=0.5)
    coords = loop.waypoints.project(np.ascontiguousarray(kept.attempt.x[:, POSITION]))
    assert np.max(np.abs(coords.e_l)) <= loop.waypoints.bound[0] - 0.5 + 1e-6
    assert np.max(np.abs(coords.e_n)) <= loop.waypoints.bound[1] - 0.5 + 1e-6
    assert kept.steps >= free.steps


def _arrays(steps):
    return {"position": np.zeros((steps + 1, 3)), "s": np.zeros(steps + 1),
            "e_l": np.zeros(steps + 1), "e_n": np.zeros(steps + 1), "speed": np.zeros(steps),
            "x": np.zeros((steps + 1, 10)), "u": np.zeros((steps, 3))}


def test_the_file_round_trips_and_refuses_damage(tmp_path):
    path = tmp_path / "optimal.npz"
    write_optimal(path, _arrays(4), {"steps": 4, "lap_time_s": 0.2, "track": "loop"})
    meta, arrays = read_optimal(path)
    assert meta["steps"] == 4 and meta["track"] == "loop" and arrays["x"].shape == (5, 10)
    write_optimal(path, _arrays(4), {"steps": 5, "lap_time_s": 0.25})
    with pytest.raises(ResultsError, match="shape"):
        read_optimal(path)
    write_optimal(path, _arrays(4), {"steps": 4, "lap_time_s": -1.0})
    with pytest.raises(ResultsError, match="lap_time_s"):
        read_optimal(path)
    np.savez(path, meta=np.array(json.dumps({"format": "qpbench-optimal", "version": 9})))
    with pytest.raises(ResultsError, match="version 9"):
        read_optimal(path)
    path.write_bytes(b"not a zip")
    with pytest.raises(ResultsError, match="cannot read the optimal lap"):
        read_optimal(path)


def test_bad_input_is_one_line(capsys, tmp_path):
    one_error(capsys, ["optimal", "--from", str(tmp_path / "nowhere")], "nowhere")
    one_error(capsys, ["optimal", "--from", str(SMALL_RUN), "--track", "paper",
                       "--out", str(tmp_path / "o.npz")], "is not the track of the run")
    one_error(capsys, ["optimal", "--laps", "0"], "--laps")
    existing = tmp_path / "there.npz"
    existing.write_bytes(b"")
    one_error(capsys, ["optimal", "--out", str(existing)], "there.npz")


def test_optimal_is_a_subcommand():
    with pytest.raises(SystemExit) as exc:
        main(["optimal", "--help"])
    assert exc.value.code == 0


def test_the_report_shows_each_lmpc_laps_gap(run_dir, capsys):
    """From the file only: the section, its gaps and the learning figure's line."""
    write_optimal(run_dir / "optimal.npz", _arrays(300),
                  {"steps": 300, "lap_time_s": 15.0, "track": "loop", "unreached_steps": 299,
                   "check": {"defect": 1e-12, "input_excess": 0.0, "tube_excess_m": 0.0}})
    assert main(["report", str(run_dir)]) == 0
    text = (run_dir / "report.md").read_text()
    assert "## The time-optimal lap" in text and "**15.00 s** (300 steps; 299 do not" in text
    assert "| lap | lmpc/piqp/hot/default/safe | lmpc/osqp/hot/default/safe |" in text
    assert "| 1 | +1.25 | +3.10 |" in text  # 16.25 s and 18.1 s against 15 s
    assert "dashed: the time-optimal lap" in text


def test_the_report_leaves_out_an_optimal_lap_of_another_track(run_dir):
    write_optimal(run_dir / "optimal.npz", _arrays(3),
                  {"steps": 3, "lap_time_s": 0.15, "track": "paper"})
    assert main(["report", str(run_dir)]) == 0
    assert "## The time-optimal lap" not in (run_dir / "report.md").read_text()
