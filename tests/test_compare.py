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


def test_github_format_is_custom_smaller_is_better_json(capsys):
    assert main(["compare", str(DATA), str(DATA), "--format", "github"]) == 0
    entries = json.loads(capsys.readouterr().out)
    assert entries and all(set(e) == {"name", "unit", "value"} for e in entries)
    assert all(isinstance(e["value"], (int, float)) and e["unit"] in ("ms", "s")
               for e in entries)
    assert len({e["name"] for e in entries}) == len(entries)


def test_bad_inputs_exit_2(tmp_path, capsys):
    assert main(["compare", str(tmp_path), str(DATA)]) == 2
    assert main(["compare", str(DATA), str(DATA), "--lap-tol", "-1"]) == 2
