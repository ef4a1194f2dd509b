import json
import re

import pytest

from qpbench.cli.main import main
from qpbench.errors import QPBenchError
from qpbench.results.files import FORMAT, VERSION, load_results
from qpbench.solvers import available, known


# Not slow: one LQR lap (no QP), the fast suite's one run through the whole command.
def test_lqr_run_writes_the_results_contract(tmp_path, capsys):
    assert main(["--controllers", "lqr", "--out", str(tmp_path), "-q"]) == 0
    out = capsys.readouterr().out
    assert "lap time 130.35 s" in out
    doc = json.loads((tmp_path / "results.json").read_text())
    assert doc["format"] == FORMAT and doc["version"] == VERSION
    assert {"qpbench_version", "qpbench_commit", "python", "machine", "solver_versions",
            "command", "start_time"} <= set(doc["meta"])
    definitions = doc["meta"]["definitions"]  # a reader need not guess what is relative
    assert definitions["dual_residual"].startswith("absolute")
    assert definitions["duality_gap"].startswith("absolute")
    assert definitions["row_violation"].startswith("relative")
    commit = doc["meta"]["qpbench_commit"]
    assert commit is None or re.fullmatch(r"[0-9a-f]{40}(-dirty)?", commit)
    (case,) = doc["cases"]
    assert case["controller"] == "lqr" and case["solver"] is None
    assert case["status"] == "ok" and case["error"] is None
    (lap,) = case["laps"]
    assert lap["lap_time_s"] == pytest.approx(130.35, rel=0.03)
    assert lap["max_track_violation_m"] <= 0.5
    assert {"lap", "lap_time_s", "steps", "max_track_violation_m", "solver_failures"} <= set(lap)
    for key in ("count", "failed", "solve_ms", "setup_ms", "overhead_ms", "iterations",
                "primal_residual", "dual_residual", "duality_gap"):
        assert key in case["solves"]
    assert (tmp_path / "solves.csv").exists() and (tmp_path / "laps.npz").exists()


@pytest.mark.slow
def test_short_lmpc_run_records_every_lap_and_solve(tmp_path):
    args = ["--solvers", "piqp", "--controllers", "lmpc", "--laps", "1", "--constraints",
            "paper", "--set", "piqp.max_iter=250", "--out", str(tmp_path), "-q"]
    assert main(args) == 0
    doc = load_results(tmp_path)
    case = doc["cases"][-1]
    assert case["controller"] == "lmpc" and case["solver"] == "piqp"
    # what the solver ran with: the backend's pinned settings, then the user's
    assert case["settings"] == {"verbose": False, "compute_timings": True, "max_iter": 250}
    assert case["status"] == "ok"
    (lap,) = case["laps"]
    assert 50.0 < lap["lap_time_s"] < 60.0  # NOTES: 56.4 s for an exact solve
    rows = (tmp_path / "solves.csv").read_text().splitlines()
    solves = case["solves"]
    assert len(rows) - 1 == solves["count"] > lap["steps"]
    assert solves["solve_ms"]["median"] > 0
    assert solves["success_rate"] == (solves["count"] - solves["failed"]) / solves["count"]
    assert solves["no_duals"] == 0 and solves["deadline_ms"] == 50.0
    assert 0 <= solves["deadline_misses"] <= solves["count"] and solves["budget_misses"] is None
    assert solves["solve_ms"]["geomean"] <= solves["solve_ms"]["mean"]


@pytest.mark.slow
def test_unsupported_combinations_are_recorded_not_run(tmp_path, capsys):
    args = ["--solvers", "piqp,qpsolvers:osqp", "--controllers", "mpc", "--modes", "warm",
            "--budget-ms", "0.001", "--out", str(tmp_path), "-q"]
    assert main(args) == 0
    cases = {c["id"]: c for c in load_results(tmp_path)["cases"]}
    piqp = cases["mpc/piqp/warm/default/safe"]
    assert piqp["status"] == "unsupported" and "cannot run in mode 'warm'" in piqp["error"]
    assert piqp["laps"] == []
    generic = cases["mpc/qpsolvers:osqp/warm/default/safe"]
    assert generic["status"] == "ok" and generic["laps"][0]["completed"]
    solves = generic["solves"]
    assert solves["budget_ms"] == 0.001 and solves["budget_misses"] == solves["count"]
    assert solves["iterations"]["n"] == 0  # qpsolvers does not say
    assert "unsupported" in capsys.readouterr().out


@pytest.mark.parametrize(
    "args, message",
    [
        (["--solvers", "nope"], "unknown solver 'nope'"),
        (["--controllers", "pid"], "unknown controller 'pid'"),
        (["--modes", "lukewarm"], "unknown mode 'lukewarm'"),
        (["--profiles", "ultra"], "unknown profile 'ultra'"),
        (["--constraints", "loose"], "unknown constraint 'loose'"),
        (["--track", "no/such/file.toml"], "no such file"),
        (["--set", "osqp.bogus=1"], "unknown setting(s) bogus"),
        (["--set", "osqp.eps_abs=nan"], "must be finite"),
        (["--set", "nonsense"], "SOLVER.SETTING=VALUE"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys, args, message):
    assert main([*args, "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1


def test_laps_zero_is_a_usage_error(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--laps", "0"])
    assert exc.value.code == 2
    assert "must be at least 1" in capsys.readouterr().err


@pytest.mark.parametrize(
    "content, message",
    [("{", "not valid JSON"), ('{"format": "other"}', "not a qpbench results file"),
     ('{"format": "qpbench-results", "version": 99}', "format version 99")],
)
def test_load_results_rejects_bad_files(tmp_path, content, message):
    path = tmp_path / "results.json"
    path.write_text(content)
    with pytest.raises(QPBenchError, match=message):
        load_results(path)


def test_list_shows_installed_backends(capsys):
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    table = out.split("\n\n")[0]  # the notes follow a blank line
    lines = {line.split()[0]: line for line in table.splitlines()[1:]}
    for name in ("clarabel", "osqp", "piqp", "proxsuite"):
        assert "installed" in lines[name] and "cold" in lines[name]
    assert "cold,warm,hot" in lines["osqp"] and "primal+dual" in lines["osqp"]
    assert set(lines) == set(known())
    missing = [name for name in known() if name not in available()]
    for name in missing:
        assert "not installed" in lines[name]
        assert "pip install" in lines[name] or "not on PyPI" in lines[name]


# Not slow: LQR laps (no QP) on the short loop track.
def test_a_lap_longer_than_the_lap_limit_fails_and_the_limits_are_recorded(tmp_path, capsys):
    base = ["--controllers", "lqr", "--track", "loop", "--no-replay", "-q", "--in-process"]
    assert main([*base, "--out", str(tmp_path / "a")]) == 0
    doc = json.loads((tmp_path / "a" / "results.json").read_text())
    assert doc["meta"]["limits"] == {"max_excursion_m": 5.0, "max_lap_s": 300.0}
    (lap,) = doc["cases"][0]["laps"]
    assert lap["completed"] and lap["lap_time_s"] > 5.0
    assert main([*base, "--max-lap-time", "5", "--out", str(tmp_path / "b")]) == 0
    doc = json.loads((tmp_path / "b" / "results.json").read_text())
    assert doc["meta"]["limits"]["max_lap_s"] == 5.0
    (case,) = doc["cases"]
    assert case["status"] == "failed" and "no finish within 100 steps" in case["error"]
    capsys.readouterr()


def test_progress_bars_on_a_terminal_and_log_lines_elsewhere(capsys, caplog):
    from types import SimpleNamespace

    from qpbench.cli.progress import RunProgress

    case = SimpleNamespace(id="lmpc/x")
    lap = SimpleNamespace(lap_time_s=40.0, max_excursion_m=0.0)
    plain = RunProgress(quiet=False, terminal=False)
    caplog.set_level("INFO", logger="qpbench")
    with plain.running():
        plain.case(case, 3)(case, lap, 1)
        plain.say("done")
    assert "lmpc/x lap 1 of 3: 40.00 s" in caplog.text and capsys.readouterr().out == "done\n"
    bars = RunProgress(quiet=False, terminal=True)
    with bars.running():
        bars.case(case, 3)(case, lap, 2)
        assert bars._bar is not None and bars._bar.tasks[0].completed == 2
    assert RunProgress(quiet=True).case(case, 3) is None


def test_lap_lines_estimate_the_time_left_from_the_laps_flown(caplog):
    from types import SimpleNamespace

    from qpbench.cli.progress import RunProgress

    ticks = iter([100.0, 130.0, 150.0, 400.0, 405.0, 410.0, 420.0, 430.0])
    plain = RunProgress(quiet=False, terminal=False, clock=lambda: next(ticks))
    case, lap = SimpleNamespace(id="lmpc/x"), SimpleNamespace(lap_time_s=40.0,
                                                              max_excursion_m=0.0)
    caplog.set_level("INFO", logger="qpbench")
    on_lap = plain.case(case, 30)  # starts at 100
    for number in (1, 2, 3):
        on_lap(case, lap, number)
    lines = [r.getMessage() for r in caplog.records]
    assert lines[0].endswith("(about 14 min left)")  # from the first lap: 30 s, 29 to go
    assert lines[1].endswith("(about 12 min left)")  # 25 s a lap, 28 laps to go
    assert lines[2].endswith("(about 45 min left)")  # 100 s a lap, 27 to go
    plain.finished(case)  # the worker is free: the next case handed over starts
    last = plain.case(case, 1)
    last(case, lap, 1)
    assert caplog.records[-1].getMessage().endswith("lap 1 of 1: 40.00 s, 0.000 m outside")
    stalled = SimpleNamespace(lap_time_s=10.05, max_excursion_m=0.0, completed=False,
                              reason="stalled: less than 1.0 m of progress")
    last(case, stalled, 1)  # a lap that did not finish has no lap time: it says so, and why
    assert caplog.records[-1].getMessage().endswith(
        "lap 1 of 1: not finished after 10.05 s (stalled: less than 1.0 m of progress), "
        "0.000 m outside")


@pytest.mark.slow
def test_laps_are_flown_with_the_garbage_collector_paused(gc_during_solves):
    import gc

    import qpbench.run.flight as flight
    from qpbench.control.scenario import World
    from qpbench.run.cases import Case, RunOptions
    from qpbench.world.track_file import load_track

    seen = gc_during_solves(flight)
    case = Case("mpc", "piqp", "hot", "default", "loop", "safe")
    run = flight.run_case(World(load_track("loop")), case, RunOptions(laps=1))
    assert run.entry["status"] == "ok"
    assert seen and not any(seen)
    assert gc.isenabled()


def test_a_replay_trace_says_how_many_laps_it_holds_not_how_many_the_case_flew():
    from qpbench.cli.runner import _case_meta
    from qpbench.run.replays import REPLAY_LAPS

    entry = {"id": "lmpc/piqp/hot/default/safe", "controller": "lmpc", "solver": "piqp",
             "mode": "hot", "profile": "default", "track": "paper", "constraints": "safe",
             "laps": [{"lap": k} for k in range(1, 31)]}
    assert _case_meta(entry, REPLAY_LAPS)["laps"] == REPLAY_LAPS == 1
    assert _case_meta(entry)["laps"] == 30  # --record keeps every lap
    assert _case_meta({**entry, "laps": []}, REPLAY_LAPS)["laps"] == 0
