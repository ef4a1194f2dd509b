"""The tradeoff's answers and report, from hand-made results files (no laps flown)."""

import json

import pytest

from qpbench.errors import ResultsError
from qpbench.report.tradeoff import (
    answer_table,
    groups,
    other_optima,
    twenty_hertz,
    write_tradeoff_report,
)
from qpbench.report.tradeoff_answers import frontier, iteration_cost, sufficient
from qpbench.report.tradeoff_figures import front_of
from qpbench.results.files import ResultsWriter, metadata
from qpbench.run.summary import SOLVES_COLUMNS

LAPS = 3
REF = 40.0


def entry(solver, axis, value, last=REF, outside=0.0, status="ok", laps=LAPS, median=2.0,
          p99=5.0, iterations=10.0, constraints="safe"):
    times = [60.0] * (laps - 1) + [last]
    stats = {"median": median, "p90": p99, "p99": p99, "max": p99 * 2, "mean": median}
    return {
        "id": f"lmpc/{solver}/hot/{axis}{value}/{constraints}", "controller": "lmpc",
        "solver": solver, "mode": "hot", "profile": f"{axis}={value}", "track": "loop",
        "constraints": constraints, "status": status, "error": None,
        "laps": [{"lap": n, "completed": True, "lap_time_s": t, "max_track_violation_m": outside,
                  "max_failure_streak": 0} for n, t in enumerate(times, start=1)],
        "solves": {"count": 100, "failed": 4, "failures_by_reason": {"status max_iter": 4},
                   "failed_answers_applied": 3, "iterations": {"median": iterations},
                   "solve_ms": stats, "call_ms": stats},
        "params": {"track": "loop", "horizon": 30, "safe_set_points": 60, "laps": laps,
                   "axis": axis, "value": value, "form": "sparse"}}


def results(tmp_path, cases, laps=LAPS, rungs=None, points=None):
    meta = {**metadata(["qpbench", "tradeoff", "--quick"], {}),
            "tradeoff": {"spec": {"laps": laps, "track": "loop", "horizon": 30,
                                  "safe_set_points": 60, "on_failure": "answer"},
                         **({} if rungs is None else {"rungs": rungs}),
                         "points": len(cases) if points is None else points,
                         "ran_on": "2 local worker(s)",
                         "parallel_load": True,
                         "reference": {"solver": "clarabel", "profile": "high", "why": "w"}}}
    writer = ResultsWriter(tmp_path, meta, SOLVES_COLUMNS)
    for case in cases:
        writer.add(case, [], {})
    return tmp_path


def test_the_margins_of_a_sufficient_point():
    assert sufficient(entry("osqp", "tolerance", 0.1, last=REF * 1.01), REF, LAPS)
    assert sufficient(entry("osqp", "tolerance", 0.1, last=REF * 0.99), REF, LAPS)
    # one-sided: a faster lap is no loss (an exact active-set solver's vertex, not noise)
    assert sufficient(entry("osqp", "tolerance", 0.1, last=REF * 0.95), REF, LAPS)
    assert not sufficient(entry("osqp", "tolerance", 0.1, last=REF * 1.0101), REF, LAPS)
    assert sufficient(entry("osqp", "tolerance", 0.1, outside=0.1), REF, LAPS)
    assert not sufficient(entry("osqp", "tolerance", 0.1, outside=0.1001), REF, LAPS)
    assert not sufficient(entry("osqp", "tolerance", 0.1, status="failed"), REF, LAPS)
    assert not sufficient(entry("osqp", "tolerance", 0.1, laps=LAPS - 1), REF, LAPS)
    assert not sufficient(entry("osqp", "tolerance", 0.1), None, LAPS)
    # the paper form's exact laps leave the soft tube: the margin is beyond the reference's
    assert sufficient(entry("osqp", "tolerance", 0.1, outside=2.0), REF, LAPS, 1.95)
    assert not sufficient(entry("osqp", "tolerance", 0.1, outside=2.06), REF, LAPS, 1.95)


def test_the_answer_holds_from_its_rung_on_not_at_a_lucky_one():
    assert frontier([(0.1, False), (0.01, True), (0.001, True)], strict_small=True) == 0.01
    assert frontier([(0.1, True), (0.01, False), (0.001, True)], strict_small=True) == 0.001
    assert frontier([(0.1, True), (0.001, False)], strict_small=True) is None
    assert frontier([(5, False), (10, True), (20, True)], strict_small=False) == 10
    assert frontier([(5, True), (10, False), (20, True)], strict_small=False) == 20
    assert frontier([(5, True), (20, False)], strict_small=False) is None


def test_per_iteration_cost_and_what_20_hz_buys(tmp_path):
    pts = [entry("osqp", "budget", b, median=1.0 + 0.5 * b, iterations=b, last=REF * 1.2)
           for b in (5, 10, 20)]
    pts.append(entry("osqp", "budget", 200, median=101.0, iterations=200))
    cost = iteration_cost(pts)
    assert cost.per_iteration_ms == pytest.approx(0.5) and cost.fixed_ms == pytest.approx(1.0)
    assert cost.affordable() == 98
    doc = json.loads((results(tmp_path, [entry("clarabel", "reference", 1e-9), *pts])
                      / "results.json").read_text())
    line = twenty_hertz(groups(doc)[0])
    assert "affords about 98 iterations" in line and "at budget 20 it reaches lap 48.00 s" in line
    assert "(reference 40.00 s)" in line
    other = twenty_hertz(groups(doc)[0], {"osqp": "outer iterations"})
    assert "affords about 98 of its counted iterations" in other and "budget 20" not in other


def test_a_budget_that_caps_other_iterations_is_said_beside_the_answers(tmp_path):
    out = results(tmp_path, [entry("clarabel", "reference", 1e-9),
                             entry("proxsuite", "budget", 5, iterations=40.0)])
    doc = json.loads((out / "results.json").read_text())
    doc["meta"]["tradeoff"]["budget_units"] = {"proxsuite": "outer iterations"}
    (out / "results.json").write_text(json.dumps(doc))
    text = write_tradeoff_report(out).read_text()
    assert "proxsuite's budgets cap its outer iterations." in text
    assert "proxsuite (safe) affords about" in text and "no budget is read off" in text


def test_the_answer_table(tmp_path):
    cases = [entry("clarabel", "reference", 1e-9),
             entry("osqp", "tolerance", 0.1, last=REF * 1.5),
             entry("osqp", "tolerance", 0.001, median=3.0, p99=7.5),
             entry("osqp", "tolerance", 1e-6),
             entry("osqp", "budget", 5, last=REF * 1.5), entry("osqp", "budget", 50),
             entry("piqp", "tolerance", 0.1, outside=0.5), entry("piqp", "budget", 5,
                                                                   status="failed"),
             entry("piqp", "tolerance", 0.1, constraints="paper"),
             entry("piqp", "budget", 5, constraints="paper"),
             entry("clarabel", "reference", 1e-9, constraints="paper", status="failed")]
    doc = json.loads((results(tmp_path, cases) / "results.json").read_text())
    rows = answer_table(groups(doc))[4:-1]
    assert rows == [
        "| osqp | safe | sparse | 40.00 | 0.001 | 3.00 / 7.50 | 50 | 2.00 / 5.00 |",
        "| piqp | paper | sparse | failed | none sufficient | - | none sufficient | - |",
        "| piqp | safe | sparse | 40.00 | none sufficient | - | none sufficient | - |"]


def test_a_ladder_whose_decisive_rung_fails_answers_none_before_it_is_all_flown(tmp_path):
    """The tightest tolerance and the largest budget must be sufficient for any answer: one
    flown and insufficient settles the ladder at none; a sufficient one settles nothing."""
    rungs = {"osqp/safe/sparse": {"tolerance": 3, "budget": 3}}
    cases = [entry("clarabel", "reference", 1e-9),
             entry("osqp", "tolerance", 1e-9, status="timeout", laps=2),
             entry("osqp", "budget", 500)]
    out = results(tmp_path, cases, rungs=rungs)
    doc = json.loads((out / "results.json").read_text())
    doc["meta"]["tradeoff"]["spec"].update(tolerances=[0.1, 1e-3, 1e-9], budgets=[5, 50, 500])
    assert answer_table(groups(doc))[4:-1] == [
        "| osqp | safe | sparse | 40.00 | none sufficient (1 of 3 rungs flown: the decisive "
        "one is not) | - | 1 of 3 rungs flown | - |"]
    del doc["meta"]["tradeoff"]["spec"]["budgets"]  # a grid that does not say: wait for all
    assert "| 1 of 3 rungs flown | - | 1 of 3 rungs flown | - |" in answer_table(groups(doc))[4]


def test_a_ladder_not_all_flown_has_no_answer_yet(tmp_path):
    """An unfinished grid says how far each ladder got; a ladder a solver does not have
    (qpOASES's tolerances) is said so, not 'none sufficient'; a group none of whose
    points has finished is listed, and a reference not flown yet is not called failed."""
    rungs = {"osqp/safe/sparse": {"tolerance": 3, "budget": 2},
             "qpoases/safe/condensed": {"tolerance": 0, "budget": 1},
             "piqp/paper/sparse": {"tolerance": 1, "budget": 1}}
    cases = [entry("clarabel", "reference", 1e-9),
             entry("osqp", "tolerance", 0.1), entry("osqp", "tolerance", 0.01),
             entry("osqp", "budget", 5, last=REF * 1.5), entry("osqp", "budget", 50)]
    qpoases = entry("qpoases", "budget", 20)
    qpoases["params"]["form"] = "condensed"
    out = results(tmp_path, [*cases, qpoases], rungs=rungs, points=9)
    rows = answer_table(groups(json.loads((out / "results.json").read_text())))[4:-1]
    assert rows == [
        "| osqp | safe | sparse | 40.00 | 2 of 3 rungs flown | - | 50 | 2.00 / 5.00 |",
        "| piqp | paper | sparse | not flown | 0 of 1 rungs flown | - | 0 of 1 rungs flown | - |",
        "| qpoases | safe | condensed | 40.00 | no such ladder in the grid | - | 20 "
        "| 2.00 / 5.00 |"]
    assert "6 of 9 points finished" in write_tradeoff_report(out).read_text()


def test_the_report_and_its_figures_from_the_files(tmp_path):
    cases = [entry("clarabel", "reference", 1e-9), entry("osqp", "tolerance", 0.1),
             entry("osqp", "budget", 5, last=50.0)]
    out = results(tmp_path, cases)
    text = write_tradeoff_report(out).read_text()
    assert "| osqp | safe | sparse | 40.00 | 0.1 | 2.00 / 5.00 | none sufficient | - |" in text
    assert "Measured under parallel load" in text and "Reference: `clarabel`" in text
    for name in ("tolerance", "pareto", "budget"):
        assert (out / "figures" / f"tradeoff_{name}.png").stat().st_size > 0
        assert f"(figures/tradeoff_{name}.png)" in text
    assert "| osqp/safe | budget | 5 | ok | 50.00 | +25.00% | 0.000 | 4 (status max_iter 4) " \
           "| 3 / 1 |" in text


def test_a_point_stopped_early_is_set_beside_the_references_lap_of_its_number(tmp_path):
    cases = [entry("clarabel", "reference", 1e-9),
             entry("osqp", "tolerance", 0.1, last=66.0, laps=1, status="timeout")]
    text = write_tradeoff_report(results(tmp_path, cases)).read_text()
    assert "| osqp/safe | tolerance | 0.1 | timeout | 66.00 (lap 1 of 3) | +10.00% |" in text
    assert "| clarabel/safe | reference | 1e-09 | ok | 40.00 | +0.00% |" in text


def test_a_pareto_front_keeps_what_nothing_beats():
    assert front_of([(1.0, 50.0), (2.0, 45.0), (3.0, 47.0), (0.5, 60.0), (4.0, 40.0)]) == [
        (0.5, 60.0), (1.0, 50.0), (2.0, 45.0), (4.0, 40.0)]


def test_a_damaged_or_foreign_results_file_is_refused_in_one_line(tmp_path):
    out = results(tmp_path / "a", [entry("osqp", "tolerance", 0.1)])
    doc = json.loads((out / "results.json").read_text())
    doc["cases"][0]["params"]["value"] = "loose"
    (out / "results.json").write_text(json.dumps(doc))
    with pytest.raises(ResultsError, match="is damaged: cases.0..params"):
        write_tradeoff_report(out)
    del doc["meta"]["tradeoff"]
    (out / "results.json").write_text(json.dumps(doc))
    with pytest.raises(ResultsError, match="holds no tradeoff"):
        write_tradeoff_report(out)


def test_qpbench_report_re_renders_a_tradeoffs_report(tmp_path, capsys):
    from qpbench.cli.main import main

    out = results(tmp_path, [entry("clarabel", "reference", 1e-9), entry("osqp", "budget", 5)])
    assert main(["report", str(out)]) == 0
    assert "| osqp | safe | sparse | 40.00 | none sufficient | - | 5 | 2.00 / 5.00 |" in \
        (out / "report.md").read_text()


def exact(e, failed=0):
    """``e`` with ``failed`` of its 100 solves failed."""
    e["solves"].update(failed=failed, failures_by_reason={"bounds violated": failed} if failed
                       else {}, failed_answers_applied=failed)
    return e


def test_an_exact_solver_that_learns_other_laps_is_told_apart_from_an_inexact_one(tmp_path):
    """DAQP at 1e-6 on the loop: 1 of 1057 answers failed, lap 3 2.4 % slower than PIQP's
    reference. 'None sufficient' stands by the rule; a note says why, and what the ladder
    gives against the solver's own tightest rung."""
    cases = [entry("piqp", "reference", 1e-9),
             exact(entry("daqp", "tolerance", 0.1, last=REF * 1.034)),
             exact(entry("daqp", "tolerance", 1e-3, last=REF * 1.024)),
             exact(entry("daqp", "tolerance", 1e-6, last=REF * 1.024), failed=1),
             entry("osqp", "tolerance", 0.1, last=REF * 1.05),
             exact(entry("osqp", "tolerance", 1e-6, last=REF * 1.03), failed=5)]
    doc = json.loads((results(tmp_path, cases) / "results.json").read_text())
    doc["meta"]["tradeoff"]["spec"].update(tolerances=[0.1, 1e-3, 1e-6], budgets=[5])
    gs = groups(doc)
    assert [g.answer("tolerance") for g in gs] == [None, None]
    notes = other_optima(gs)
    assert len(notes) == 2 and notes[1] == ""  # OSQP's tightest failed 5 %: not exact
    assert notes[0].startswith("- daqp (safe): at its tightest tolerance, 1e-06, its answers "
                               "passed the harness's check on 99 of 100 steps, yet its last "
                               "lap is 40.96 s, +2.40% on the reference's")
    assert notes[0].endswith("Against its own tightest rung the loosest tolerance within 1% "
                             "is 0.1.")
    text = write_tradeoff_report(results(tmp_path / "w", cases)).read_text()
    assert "learns other laps" not in text  # a grid that does not name its tightest rung


@pytest.mark.parametrize("change", ["outside", "failed", "sufficient"])
def test_no_note_where_the_tightest_rung_is_not_an_exact_other_optimum(tmp_path, change):
    last = REF if change == "sufficient" else REF * 1.03
    tight = exact(entry("daqp", "tolerance", 1e-6, last=last,
                        outside=0.2 if change == "outside" else 0.0),
                  failed=2 if change == "failed" else 0)
    doc = json.loads((results(tmp_path, [entry("piqp", "reference", 1e-9), tight])
                      / "results.json").read_text())
    doc["meta"]["tradeoff"]["spec"].update(tolerances=[1e-6], budgets=[5])
    assert other_optima(groups(doc)) == []
