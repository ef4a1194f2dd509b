"""qpbench budget: bad grids refused, the answers picked from the points, resume, laps."""

import json

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from support import one_error

from qpbench.errors import ConfigError
from qpbench.report.budget import answer_lines
from qpbench.report.budget_answers import REPLAY, answers, gap_percent, knob_effects
from qpbench.results.budget_rule import FAILED_SHARE, IN_TUBE_M, why_not_counted
from qpbench.run.budget import MAX_POINTS, QUICK, BudgetSpec, plan_points
from qpbench.run.sweep_file import GRID_LIMITS, MAX_SAFE_SET_POINTS

BAD_GRIDS = [
    (["budget"], "needs --solvers"),
    (["budget", "--solvers", "piqp", "--horizons", "0"], "--horizons: '0'"),
    (["budget", "--solvers", "piqp", "--horizons", "-5"], "--horizons"),
    (["budget", "--solvers", "piqp", "--horizons", "10,x"], "'x' is not a whole number"),
    (["budget", "--solvers", "piqp", "--horizons", "2.5"], "not a whole number"),
    (["budget", "--solvers", "piqp", "--horizons", "1001"], "from 1 to 1000"),
    (["budget", "--solvers", "piqp", "--horizons", ","], "needs at least one value"),
    (["budget", "--solvers", "piqp", "--safe-set-points", "10001"], "from 1 to 10000"),
    (["budget", "--solvers", "piqp", "--safe-set-laps", "65"], "from 1 to 64"),
    (["budget", "--solvers", "piqp", "--safe-set-laps", "64", "--safe-set-points", "200"],
     f"more than {MAX_SAFE_SET_POINTS} safe-set points"),
    (["budget", "--solvers", "piqp", "--horizons", ",".join(map(str, range(1, 201))),
      "--safe-set-points", ",".join(map(str, range(1, 101)))], f"more than {MAX_POINTS}"),
    (["budget", "--solvers", "piqp", "--budget-ms", "0"], "positive finite"),
    (["budget", "--solvers", "piqp", "--budget-ms", "-50"], "positive finite"),
    (["budget", "--solvers", "piqp", "--budget-ms", "nan"], "positive finite"),
    (["budget", "--solvers", "piqp", "--budget-ms", "inf"], "positive finite"),
    (["budget", "--solvers", "piqp", "--budget-ms", "1e12"], "at most"),
    (["budget", "--solvers", "piqp", "--laps", "0"], "at least 1"),
    (["budget", "--solvers", "piqp", "--laps", "1001"], "at most 1000"),
    (["budget", "--solvers", "piqp", "--forms", "dense"], "unknown form 'dense'"),
    (["budget", "--solvers", "piqp", "--constraints", "tight"], "unknown constraint"),
    (["budget", "--solvers", "nope"], "unknown solver 'nope'"),
    (["budget", "--solvers", "piqp", "--track", "no/such.toml"], "no such"),
    (["budget", "--resume", "somewhere", "--horizons", "10"], "takes no grid option"),
    (["budget", "--resume", "somewhere", "--quick"], "takes no grid option"),
    (["budget", "--resume", "."], "cannot read results"),
]


@pytest.mark.parametrize(("argv", "fragment"), BAD_GRIDS)
def test_bad_grids_are_refused_in_one_line_before_anything_is_written(capsys, tmp_path, argv,
                                                                      fragment):
    out = tmp_path / "out"
    extra = [] if "--resume" in argv else ["--out", str(out)]
    one_error(capsys, [*argv, *extra], fragment)
    assert not out.exists()


def test_an_optimal_lap_that_is_not_one_is_refused_before_anything_flies(capsys, tmp_path):
    bogus = tmp_path / "optimal.npz"
    bogus.write_bytes(b"not a zip")
    out = tmp_path / "out"
    one_error(capsys, ["budget", "--solvers", "piqp", "--quick", "--optimal", str(bogus),
                       "--out", str(out)], "optimal lap")
    assert not out.exists()


def _is_whole(text, most):
    text = text.strip()
    return text.isdigit() and 1 <= int(text) <= most


_ITEM = st.text(alphabet="0123456789-+.e x\t", max_size=6)


@settings(max_examples=40, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.data())
def test_any_bad_knob_list_exits_2_in_one_line(capsys, data):
    option, most = data.draw(st.sampled_from([
        ("--horizons", GRID_LIMITS["horizon"]),
        ("--safe-set-points", GRID_LIMITS["safe_set_points"]),
        ("--safe-set-laps", GRID_LIMITS["safe_set_laps"])]))
    bad = data.draw(_ITEM.filter(lambda t: t.strip() and not _is_whole(t, most)))
    others = data.draw(st.lists(st.integers(1, 5).map(str), max_size=3))
    items = [*others]
    items.insert(data.draw(st.integers(0, len(others))), bad)
    one_error(capsys, ["budget", "--solvers", "piqp", f"{option}={','.join(items)}",
                       "--out", "/nonexistent/never-made"], option)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.integers(-3, 20_000), min_size=0, max_size=4),
       st.lists(st.integers(-3, 20_000), min_size=0, max_size=4),
       st.lists(st.integers(-3, 100), min_size=0, max_size=3),
       st.floats(allow_nan=True, allow_infinity=True))
def test_a_spec_is_within_its_limits_or_refused_in_one_line(horizons, points, laps, budget):
    fine = (horizons and points and laps
            and all(1 <= n <= GRID_LIMITS["horizon"] for n in horizons)
            and all(1 <= k <= GRID_LIMITS["safe_set_points"] for k in points)
            and all(1 <= c <= GRID_LIMITS["safe_set_laps"] for c in laps)
            and max(laps) * max(points) <= MAX_SAFE_SET_POINTS
            and 0 < budget <= 3_600_000)
    try:
        BudgetSpec(("piqp",), budget, tuple(horizons), tuple(points), tuple(laps))
    except ConfigError as exc:
        assert not fine, exc
        assert "\n" not in str(exc)
    else:
        assert fine


def test_the_grid_flies_each_solver_on_the_forms_it_takes_world_by_world():
    from qpbench.solvers import available, backend_class

    solvers = tuple(s for s in ("piqp", "osqp") if s in available())
    if not solvers:
        pytest.skip("needs piqp or osqp")
    spec = BudgetSpec(solvers, horizons=(10, 30), safe_set_points=(30,), safe_set_laps=(1, 2))
    points = plan_points(spec)
    takes = sum(len(backend_class(s).capabilities.forms) for s in solvers)
    assert len(points) == 2 * 2 * takes
    assert [p.horizon for p in points] == sorted(p.horizon for p in points)
    assert all(p.form in backend_class(p.case.solver).capabilities.forms for p in points)
    assert len({p.id for p in points}) == len(points)
    assert {p.params["safe_set_laps"] for p in points} == {1, 2}


# --- the answers, from synthetic points -------------------------------------------------

def entry(lap, p99, most, *, solver="s", form="sparse", n=30, k=60, laps_in_set=1,
          outside=0.0, failed=0, count=1000, status="ok", finished=True, laps=3, first=20.0):
    times = [first + (lap - first) * i / max(1, laps - 1) for i in range(laps)]
    point_id = f"lmpc/{solver}/{form}/N={n}/K={k}/L={laps_in_set}"
    return {"id": point_id, "solver": solver, "form": form, "constraints": "safe",
            "status": status, "margin_m": 0.5,
            "params": {"horizon": n, "safe_set_points": k, "safe_set_laps": laps_in_set},
            "laps": [{"lap": i + 1, "lap_time_s": t, "completed": finished or i < laps - 1,
                      "max_track_violation_m": outside} for i, t in enumerate(times)],
            "solves": {"count": count, "failed": failed,
                       "step_ms": {"median": p99 / 3, "p99": p99, "max": most}}}


def test_the_answer_is_the_fastest_counted_lap_with_every_call_inside_the_budget():
    cases = [entry(30.0, 20, 40, n=10),
             entry(28.0, 30, 49.9, n=20),           # the answer
             entry(27.0, 45, 51, n=30),             # p99 inside, one call over
             entry(26.0, 10, 20, n=45, outside=IN_TUBE_M + 0.01),
             entry(25.0, 10, 20, n=60, failed=int(FAILED_SHARE * 1000) + 1),
             entry(24.0, 10, 20, k=30, finished=False),
             entry(23.0, 10, 20, k=120, status="failed")]
    (a,) = answers(cases, 3, 50.0, "closed loop", {})
    assert a.entry is cases[1] and a.lap_s == 28.0
    assert (a.timing.p99_ms, a.timing.max_ms) == (30, 49.9)


def test_equal_laps_go_to_the_smallest_qp():
    cases = [entry(28.0, 5, 6, n=30, k=60), entry(28.0, 5, 6, n=30, k=30),
             entry(28.0, 5, 6, n=45, k=30)]
    (a,) = answers(cases, 3, 50.0, "closed loop", {})
    assert a.entry is cases[1]


def test_each_solver_and_form_gets_its_own_answer():
    cases = [entry(30.0, 5, 6, solver="a"), entry(29.0, 5, 6, solver="a", form="condensed"),
             entry(28.0, 90, 99, solver="b")]
    found = {(a.solver, a.form): a for a in answers(cases, 3, 50.0, "closed loop", {})}
    assert found["a", "sparse"].lap_s == 30.0 and found["a", "condensed"].lap_s == 29.0
    assert found["b", "sparse"].entry is None
    assert "no timed point fits:" in found["b", "sparse"].why_none
    assert "p99 90.0 ms" in found["b", "sparse"].why_none


def test_replay_timing_decides_where_the_map_says_so():
    fast_loaded, slow = entry(27.0, 80, 120, n=10), entry(29.0, 20, 30, n=20)
    replays = {fast_loaded["id"]: {"best_call_ms": {"p99": 9.0, "max": 12.0}}}
    (a,) = answers([fast_loaded, slow], 3, 50.0, REPLAY, replays)
    assert a.entry is fast_loaded and a.timing.source == REPLAY
    assert a.closed_loop.p99_ms == 80  # the closed loop's stated beside it
    (b,) = answers([fast_loaded, slow], 3, 50.0, REPLAY, {})
    assert b.entry is None and "timed by replay" in b.why_none  # not replayed: no verdict


def test_a_group_whose_points_do_not_count_says_why():
    (a,) = answers([entry(25.0, 1, 2, outside=3.0)], 3, 50.0, "closed loop", {})
    assert a.entry is None and "3.00 m outside the tube" in a.why_none
    assert why_not_counted(entry(25.0, 1, 2), 3) is None
    assert "2 of 3 laps" in why_not_counted({**entry(25.0, 1, 2), "laps": entry(25.0, 1, 2)
                                             ["laps"][:2]}, 3)


def test_the_knob_that_moved_the_lap_most_comes_first():
    cases = [entry(30.0 - 5 * (k == 120) - (n == 45), 5, 6, n=n, k=k, first=31.0)
             for n in (30, 45) for k in (60, 120)]
    effects = knob_effects(cases, 3)
    assert effects[0].knob == "K_SS" and effects[0].largest_s == pytest.approx(5.0)
    assert effects[0].comparisons == 2 and effects[0].fastest_value == "K_SS = 120"
    assert {e.knob for e in effects} == {"K_SS", "horizon N", "laps flown (lap 2 against lap 3)"}


def test_the_gap_is_to_the_optimal_lap_of_the_forms_margin():
    (a,) = answers([entry(33.0, 5, 6)], 3, 50.0, "closed loop", {})
    assert gap_percent(33.0, 30.0) == pytest.approx(10.0)
    own = "\n".join(answer_lines([a], {0.5: {"lap_time_s": 30.0}}, 50.0, "closed loop"))
    assert "+10.0 % (of 30.00 s)" in own and "overstated" not in own
    other = "\n".join(answer_lines([a], {0.0: {"lap_time_s": 32.0}}, 50.0, "closed loop"))
    assert "0 m margin" in other and "overstated" in other


# --- flown: deterministic laps, and resume ----------------------------------------------

TINY = ["budget", "--solvers", "piqp", "--track", "loop", "--laps", "2", "--horizons", "10,15",
        "--safe-set-points", "20", "--safe-set-laps", "1", "--forms", "sparse", "--jobs", "1"]


def _laps(out):
    doc = json.loads((out / "results.json").read_text())
    return doc, {c["id"]: [lap["lap_time_s"] for lap in c["laps"]] for c in doc["cases"]}


@pytest.mark.slow
def test_two_runs_give_the_same_laps_and_a_resumed_map_keeps_its_points(tmp_path, capsys,
                                                                        monkeypatch):
    pytest.importorskip("piqp")
    import qpbench.run.budget_run as budget_run
    from qpbench.cli.main import main

    # The replay timing is taken when the machine is loaded: say it is, so that the path
    # runs on a quiet machine too (CI's) and the test does not depend on what else runs.
    monkeypatch.setattr(budget_run, "machine_load", lambda: {"load_average": 8.0, "cores": 2})

    assert main([*TINY, "--out", str(tmp_path / "a")]) == 0
    assert main([*TINY, "--out", str(tmp_path / "b")]) == 0
    said = capsys.readouterr().out
    assert "best last lap with every call inside 50 ms" in said and "figure: " in said
    doc, laps = _laps(tmp_path / "a")
    assert laps == _laps(tmp_path / "b")[1] and len(laps) == 2
    assert all(len(t) == 2 for t in laps.values())
    assert (tmp_path / "a" / "figures" / "budget_lap_p99.png").is_file()
    out = tmp_path / "a"
    gone = doc["cases"][-1]["id"]
    doc["cases"] = doc["cases"][:-1]  # as if interrupted before its last point
    (out / "results.json").write_text(json.dumps(doc))
    assert main(["budget", "--resume", str(out), "--jobs", "1"]) == 0
    said = capsys.readouterr().out
    assert said.count("finished before, kept") == 1 and "1 of 2 points to fly" in said
    resumed, again = _laps(out)
    assert again == laps and resumed["cases"][-1]["id"] == gone
    assert resumed["meta"]["budget"]["spec"]["horizons"] == [10, 15]
    replays = resumed["meta"]["budget"]["replays"]
    assert replays and all(r["best_call_ms"]["n"] > 0 for r in replays.values())
    for damage, where in ((lambda d: d["cases"][0]["params"].update(horizon="x"),
                           "cases[0].params"),
                          (lambda d: next(iter(d["meta"]["budget"]["replays"].values()))
                           ["best_call_ms"].update(p99="fast"), "meta.budget.replays")):
        damaged = json.loads(json.dumps(resumed))
        damage(damaged)
        (out / "results.json").write_text(json.dumps(damaged))
        one_error(capsys, ["report", str(out)], where)


def test_the_quick_preset_applies_where_no_option_is_given():
    from qpbench.cli.budget import spec_of
    from qpbench.cli.parser import build_parser

    def spec(*argv):
        return spec_of(build_parser().parse_args(["budget", "--solvers", "piqp", *argv]))

    quick = spec("--quick", "--laps", "2", "--horizons", "12")
    assert (quick.track, quick.laps, quick.horizons, quick.safe_set_points, quick.forms) == (
        "loop", 2, (12,), QUICK["safe_set_points"], ("sparse",))
    plain = spec()
    assert (plain.track, plain.laps, plain.budget_ms) == ("paper", 30, 50.0)
    assert max(plain.horizons) > 30 and max(plain.safe_set_points) > 60


def test_a_noisy_replay_is_said_beside_its_answer_and_the_reason_is_the_first_points():
    from qpbench.report.budget import replay_warnings

    e = entry(28.0, 80, 90)
    replays = {e["id"]: {"best_call_ms": {"p99": 5.0, "max": 6.0},
                         "warning": "repeat medians differ by 65.3% (more than 5%)"}}
    found = answers([e], 3, 50.0, REPLAY, replays)
    assert "65.3%" in "\n".join(replay_warnings(found, replays))
    assert replay_warnings(found, {e["id"]: {**replays[e["id"]], "warning": None}}) == []
    dense = entry(28.0, 80, 90, form="condensed")
    dense["solves"]["form_ms"] = {"p99": 0.42}
    quiet = {dense["id"]: {"best_call_ms": {"p99": 5.0, "max": 6.0}, "warning": None}}
    said = replay_warnings(answers([dense], 3, 50.0, REPLAY, quiet), quiet)
    assert len(said) == 2 and "not the condensed form's own work" in said[0] and "0.42" in said[0]
    bad = [entry(25.0, 1, 2, n=n, failed=f, count=100) for n, f in ((10, 7), (20, 9))]
    (a,) = answers(bad, 3, 50.0, "closed loop", {})
    assert "e.g. 7 of 100 solves failed" in a.why_none


def test_points_that_do_not_count_are_named_with_why_below_the_spreads():
    from qpbench.report.budget import knob_lines

    stalled = {**entry(25.0, 1, 2, k=240, status="failed"), "error": "lap 2: stalled"}
    text = "\n".join(knob_lines([entry(25.0, 1, 2), stalled], 3))
    assert "do not count" in text and "K_SS = 240" in text and "failed: lap 2: stalled" in text
    assert "do not count" not in "\n".join(knob_lines([entry(25.0, 1, 2)], 3))


@pytest.mark.slow
def test_a_budget_map_on_a_dask_cluster_flies_the_local_pools_laps(tmp_path):
    distributed = pytest.importorskip("distributed")
    pytest.importorskip("piqp")
    from qpbench.cli.main import main

    argv = TINY[:TINY.index("--jobs")]
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        assert main([*argv, "--scheduler", cluster.scheduler_address,
                     "--out", str(tmp_path / "dask")]) == 0
    assert main([*TINY, "--out", str(tmp_path / "local")]) == 0
    (doc, laps), (_, local) = _laps(tmp_path / "dask"), _laps(tmp_path / "local")
    assert laps == local and len(laps) == 2
    assert doc["meta"]["budget"]["parallel_load"] and doc["meta"]["budget"]["timing"][
        "source"] == REPLAY
