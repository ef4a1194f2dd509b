"""``qpbench compare``: ratios, regressions, and github-action-benchmark's format."""

import copy
import json
import shutil
from pathlib import Path

import pytest

from qpbench.cli.main import main
from qpbench.results.files import load_results

DATA = Path(__file__).parent / "data" / "small-run"


def write(tmp_path, name, doc):
    out = tmp_path / name
    shutil.copytree(DATA, out)
    (out / "results.json").write_text(json.dumps(doc))
    return out


@pytest.fixture
def base():
    return load_results(DATA)


def test_identical_runs_pass(base, tmp_path, capsys):
    assert main(["compare", str(DATA), str(write(tmp_path, "new", base))]) == 0
    out = capsys.readouterr().out
    assert "no regression" in out and "mpc/piqp/hot/default/safe: median call 1.000x" in out


def test_a_twofold_slowdown_fails(base, tmp_path, capsys):
    slow = copy.deepcopy(base)
    case = next(c for c in slow["cases"] if c["id"] == "mpc/osqp/hot/default/safe")
    for key in ("median", "p99", "max", "mean"):
        case["solves"]["call_ms"][key] *= 2
    new = str(write(tmp_path, "slow", slow))
    assert main(["compare", str(DATA), new]) == 1
    out = capsys.readouterr().out
    assert "1 regression(s)" in out and "median call 2.00x slower (limit 1.25x)" in out
    assert main(["compare", str(DATA), new, "--max-slowdown", "2.5"]) == 0
    assert main(["compare", str(DATA), new, "--no-timing"]) == 0


def test_a_changed_lap_time_fails(base, tmp_path, capsys):
    changed = copy.deepcopy(base)
    case = next(c for c in changed["cases"] if c["controller"] == "lmpc")
    case["laps"][0]["lap_time_s"] += 0.05
    new = str(write(tmp_path, "changed", changed))
    assert main(["compare", str(DATA), new, "--no-timing"]) == 1
    assert "lap 1 time" in capsys.readouterr().out
    assert main(["compare", str(DATA), new, "--no-timing", "--lap-tol", "0.1"]) == 0


def test_missing_cases_and_changed_failures_fail(base, tmp_path, capsys):
    fewer = copy.deepcopy(base)
    fewer["cases"] = fewer["cases"][:-1]
    fewer["cases"][1]["solves"]["failed"] += 3
    assert main(["compare", str(DATA), str(write(tmp_path, "fewer", fewer))]) == 1
    out = capsys.readouterr().out
    assert "missing from the new results" in out and "failed solves" in out


UNITS = {"median call": "ms", "p99 call": "ms", "last lap": "s", "failed solves": "solves",
         "failed share (100 % - success rate)": "%", "largest excursion": "m",
         "normalised best call": "x calibration"}
"""The unit of each kind of entry: times in ms and s, as before, and the figures added."""


def kind(name):
    return next(k for k in UNITS if name.endswith(f" {k}"))


def test_github_format_is_custom_smaller_is_better_json(capsys):
    assert main(["compare", str(DATA), str(DATA), "--format", "github"]) == 0
    entries = json.loads(capsys.readouterr().out)
    assert entries and all(set(e) == {"name", "unit", "value"} for e in entries)
    assert all(isinstance(e["value"], (int, float)) and e["unit"] == UNITS[kind(e["name"])]
               for e in entries)
    assert len({e["name"] for e in entries}) == len(entries)


def test_github_format_carries_failures_success_and_excursion(base, capsys):
    assert main(["compare", str(DATA), str(DATA), "--format", "github"]) == 0
    got = {e["name"]: e["value"] for e in json.loads(capsys.readouterr().out)}
    for case in base["cases"]:
        assert got[f"{case['id']} last lap"] == case["laps"][-1]["lap_time_s"]
        assert got[f"{case['id']} largest excursion"] == max(
            lap["max_track_violation_m"] for lap in case["laps"])
        if case["solves"]["count"]:
            assert got[f"{case['id']} failed solves"] == case["solves"]["failed"]
            share = got[f"{case['id']} failed share (100 % - success rate)"]
            assert share == pytest.approx(100 * (1 - case["solves"]["success_rate"]))


def test_github_format_exits_1_on_a_regression_with_the_verdict_on_stderr(base, tmp_path,
                                                                          capsys):
    changed = copy.deepcopy(base)
    case = next(c for c in changed["cases"] if c["id"] == "mpc/osqp/hot/default/safe")
    case["solves"]["failed"] += 2
    new = str(write(tmp_path, "changed", changed))
    assert main(["compare", str(DATA), new, "--format", "github", "--no-timing"]) == 1
    captured = capsys.readouterr()
    entries = {e["name"]: e["value"] for e in json.loads(captured.out)}
    assert entries["mpc/osqp/hot/default/safe failed solves"] == case["solves"]["failed"]
    assert "1 regression(s)" in captured.err and "failed solves" in captured.err
    assert main(["compare", str(DATA), new, "--no-timing"]) == 1


def test_improvements_are_printed_apart_and_do_not_fail(base, tmp_path, capsys):
    better = copy.deepcopy(base)
    fewer = next(c for c in better["cases"] if c["id"] == "mpc/osqp/hot/default/safe")
    fewer["solves"]["failed"] -= 1
    faster = next(c for c in better["cases"] if c["controller"] == "lmpc")
    faster["laps"][0]["lap_time_s"] -= 0.5
    assert main(["compare", str(DATA), str(write(tmp_path, "b", better)), "--no-timing"]) == 0
    out = capsys.readouterr().out
    assert "2 improvement(s)" in out and "no regression" in out
    assert "regression(s)" not in out
    head, tail = out.split("improvement(s)")
    assert "failed solves" in tail and "lap 1 time" in tail


def test_a_larger_excursion_fails_beyond_its_tolerance(base, tmp_path, capsys):
    out_of_tube = copy.deepcopy(base)
    case = next(c for c in out_of_tube["cases"] if c["controller"] == "mpc")
    case["laps"][0]["max_track_violation_m"] += 0.2
    new = str(write(tmp_path, "x", out_of_tube))
    assert main(["compare", str(DATA), new, "--no-timing"]) == 1
    assert "largest excursion 0.000 m -> 0.200 m" in capsys.readouterr().out
    assert main(["compare", str(DATA), new, "--no-timing", "--excursion-tol", "0.3"]) == 0
    assert main(["compare", str(DATA), new, "--excursion-tol", "nan"]) == 2


def test_bad_inputs_exit_2(tmp_path, capsys):
    assert main(["compare", str(tmp_path), str(DATA)]) == 2
    assert main(["compare", str(DATA), str(DATA), "--lap-tol", "-1"]) == 2


@pytest.mark.parametrize(("change", "message"), [
    (lambda m: m["track"].update(name="paper"), "different tracks, 'loop' and 'paper'"),
    (lambda m: m["track"]["segments"][0].update(length=49.0),
     "different tracks, 'loop' and 'loop' (of one name, other geometry)"),
    (lambda m: m.update(world={"horizon": 20, "safe_set_points": 60, "mpc_lead_m": 30.0}),
     "different worlds, horizon 30 and 20"),
    (lambda m: m.update(world={"horizon": 30, "safe_set_points": 60, "mpc_lead_m": 20.0}),
     "different worlds, mpc_lead_m 30.0 and 20.0"),
])
def test_runs_of_different_experiments_are_refused_in_one_line(base, tmp_path, capsys, change,
                                                               message):
    """Another track or world changes every lap for another reason than the code: no
    verdict, exit 2 (and files that do not say their world are not held to it)."""
    base = copy.deepcopy(base)
    base["meta"]["world"] = {"horizon": 30, "safe_set_points": 60, "mpc_lead_m": 30.0}
    other = copy.deepcopy(base)
    change(other["meta"])
    old, new = str(write(tmp_path, "old", base)), str(write(tmp_path, "new", other))
    assert main(["compare", old, new, "--no-timing"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("qpbench: error: BASE and NEW flew ") and message in err, err
    assert len(err.splitlines()) == 1
    if "worlds" in message:  # a run that does not say its world is not held to it
        del other["meta"]["world"]
        assert main(["compare", old, str(write(tmp_path, "silent", other)), "--no-timing"]) == 0
