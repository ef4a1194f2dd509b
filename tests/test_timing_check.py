"""The normalised timing check: its arithmetic, its limit, the slowdown hook, the command."""

import copy
import importlib.util
import itertools
import json
import shutil
import time
from pathlib import Path

import pytest

from qpbench.cli.main import main
from qpbench.report.timing_check import (
    DEFAULT_LIMIT,
    TIMING_FILE,
    TimingOutcome,
    compare_timing,
    load_timing,
    normalised,
)

DATA = Path(__file__).parent / "data" / "small-run"
BENCH = Path(__file__).parent.parent / "benchmarks"
# benchmarks/timing.py, 11 runs of identical code under load (docs/measurements.md, timing)
MEASURED = {
    "piqp/hot/default": [1.2148, 1.2168, 1.1973, 1.1942, 1.2095, 1.2131, 1.1856, 1.1878,
                         1.2020, 1.1799, 1.1837],
    "osqp/hot/default": [0.4160, 0.4287, 0.4220, 0.4186, 0.4192, 0.4188, 0.4284, 0.4265,
                         0.4309, 0.4238, 0.4283],
}


def timing_module():
    spec = importlib.util.spec_from_file_location("bench_timing", BENCH / "timing.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def doc(calibration_ms, best_ms):
    """A synthetic timing.json: ``best_ms`` maps backend ids to their best call."""
    return {"format": "qpbench-timing", "version": 1,
            "meta": {"load_before": [3.0, 3.0, 3.0], "load_after": [3.5, 3.0, 3.0],
                     "injected_slowdown": {}},
            "calibration": {"best_ms": calibration_ms},
            "entries": [{"id": key, "best_ms": value} for key, value in best_ms.items()]}


def test_a_machine_twice_as_slow_is_no_regression():
    base = doc(1.0, {"piqp/hot/default": 2.0, "osqp/hot/default": 0.5})
    new = doc(2.0, {"piqp/hot/default": 4.0, "osqp/hot/default": 1.0})
    outcomes, missing = compare_timing(base, new)
    assert not missing
    assert [(o.ratio, o.raw_ratio) for o in outcomes] == [(1.0, 2.0), (1.0, 2.0)]
    assert not any(o.regressed or o.improved for o in outcomes)


def test_the_limit_separates_regressions_improvements_and_noise():
    base = doc(1.0, {"a": 1.0, "b": 1.0, "c": 1.0, "d": 1.0})
    new = doc(1.0, {"a": 1.3, "b": 1.2, "c": 0.7, "d": 0.85})
    verdict = {o.id: (o.regressed, o.improved) for o in compare_timing(base, new, 1.25)[0]}
    assert verdict == {"a": (True, False), "b": (False, False), "c": (False, True),
                       "d": (False, False)}


def test_a_missing_backend_is_reported():
    _, missing = compare_timing(doc(1.0, {"a": 1.0, "b": 1.0}), doc(1.0, {"a": 1.0}))
    assert missing == ["b"]


def test_the_default_limit_passes_the_measured_spread_and_fails_a_1_5x_slowdown():
    for values in MEASURED.values():
        assert max(values) / min(values) < DEFAULT_LIMIT
        assert min(values) * 1.5 / max(values) > DEFAULT_LIMIT


def test_a_limit_must_be_above_1():
    with pytest.raises(ValueError, match="limit"):
        TimingOutcome("a", 1.0, 1.0, 1.0)


def test_the_slowdown_hook_stretches_a_call_by_its_factor(monkeypatch):
    clock = itertools.count(0, 1000)
    monkeypatch.setattr(time, "perf_counter_ns", lambda: next(clock))
    timing = timing_module()

    def solve(update, hint):  # 100 clock reads: 100 us of "work"
        for _ in range(100):
            time.perf_counter_ns()
        return "result"

    t0 = time.perf_counter_ns()
    assert timing.slowed(solve, 1.5)(None, None) == "result"
    slow = time.perf_counter_ns() - t0
    t0 = time.perf_counter_ns()
    solve(None, None)
    plain = time.perf_counter_ns() - t0
    assert 1.45 < slow / plain < 1.6


def test_slowdown_specs_are_checked():
    timing = timing_module()
    assert timing.parse_slowdown("osqp=1.5, piqp=2") == {"osqp": 1.5, "piqp": 2.0}
    assert timing.parse_slowdown("") == {}
    for bad in ("osqp", "osqp=0.5", "osqp=x", "=2", "osqp=nan", "osqp=inf"):
        with pytest.raises(SystemExit):
            timing.parse_slowdown(bad)


def test_an_injected_slowdown_reaches_the_backend_and_fails_the_check(monkeypatch, tmp_path):
    """Measured on a clock that ticks per read: deterministic, whatever the machine."""
    timing = timing_module()
    trace = tmp_path / "tiny.trace.npz"
    spec = importlib.util.spec_from_file_location("cut", BENCH / "timing_trace.py")
    cut = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(cut)
    trace.write_bytes(cut.window(timing.TRACE, 0, 6))
    clock = itertools.count(0, 1000)
    monkeypatch.setattr(time, "perf_counter_ns", lambda: next(clock))
    plain = timing.run(trace, ["osqp"], 2, {})
    slow = timing.run(trace, ["osqp"], 2, {"osqp": 3.0})
    assert slow["meta"]["injected_slowdown"] == {"osqp": 3.0}
    outcomes, _ = compare_timing(plain, slow)
    assert outcomes[0].regressed and not compare_timing(plain, plain)[0][0].regressed


def run_dir(tmp_path, name, timing_doc):
    out = tmp_path / name
    shutil.copytree(DATA, out)
    if timing_doc is not None:
        (out / TIMING_FILE).write_text(json.dumps(timing_doc))
    return str(out)


BASE = doc(1.5, {"mpc/piqp/hot/default": 1.7, "mpc/osqp/hot/default": 0.6})


def test_compare_judges_timing_json_and_not_the_closed_loop_medians(tmp_path, capsys):
    base = run_dir(tmp_path, "base", BASE)
    same = run_dir(tmp_path, "same", doc(1.8, {"mpc/piqp/hot/default": 2.04,
                                              "mpc/osqp/hot/default": 0.72}))
    assert main(["compare", base, same]) == 0
    out = capsys.readouterr().out
    assert "normalised best call 1.000x (raw 1.200x)" in out and "no regression" in out
    slow = copy.deepcopy(BASE)
    slow["entries"][1]["best_ms"] *= 1.5
    assert main(["compare", base, run_dir(tmp_path, "slow", slow)]) == 1
    out = capsys.readouterr().out
    assert "1 regression(s)" in out and "1.50x slower (limit 1.25x)" in out
    assert main(["compare", base, run_dir(tmp_path, "slow2", slow), "--timing-limit", "1.6"]) == 0
    assert main(["compare", base, run_dir(tmp_path, "slow3", slow), "--no-timing"]) == 0


def test_an_improvement_is_not_a_regression(tmp_path, capsys):
    fast = copy.deepcopy(BASE)
    fast["entries"][0]["best_ms"] *= 0.5
    assert main(["compare", run_dir(tmp_path, "b", BASE), run_dir(tmp_path, "f", fast)]) == 0
    out = capsys.readouterr().out
    assert "1 improvement(s)" in out and "2.00x faster" in out and "no regression" in out
    assert "regression(s)" not in out


def test_timing_files_are_checked(tmp_path, capsys):
    bad = tmp_path / "bad"
    shutil.copytree(DATA, bad)
    (bad / TIMING_FILE).write_text(json.dumps({"format": "qpbench-timing", "version": 9}))
    assert main(["compare", str(DATA), str(bad)]) == 2
    assert "version 9" in capsys.readouterr().err
    with pytest.raises(Exception, match="damaged"):
        load_timing(Path(run_dir(tmp_path, "d", {**BASE, "calibration": {"best_ms": 0}}))
                    / TIMING_FILE)


def test_normalised_is_best_over_calibration():
    assert normalised(BASE) == {"mpc/piqp/hot/default": (1.7 / 1.5, 1.7),
                                "mpc/osqp/hot/default": (0.6 / 1.5, 0.6)}


def test_timings_of_different_machines_are_not_judged(tmp_path, capsys):
    here = {**BASE, "meta": {**BASE["meta"], "machine": {"cpu": "A", "cores": 2}}}
    slow = copy.deepcopy(here)
    slow["entries"][1]["best_ms"] *= 2
    same_kind = run_dir(tmp_path, "same", slow)
    assert main(["compare", run_dir(tmp_path, "b", here), same_kind]) == 1
    slow["meta"]["machine"] = {"cpu": "B", "cores": 2}
    assert main(["compare", run_dir(tmp_path, "b2", here), run_dir(tmp_path, "o", slow)]) == 0
    out = capsys.readouterr().out
    assert "not judged: measured on different machines (A, 2 cores vs B, 2 cores)" in out
