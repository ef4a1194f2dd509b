"""The form in the report and in compare: a case's identity, and the structure gain table."""

from qpbench.report.compare import compare
from qpbench.report.forms_section import form_of, structure_gain_section
from qpbench.run.cases import Case, plan_cases


def entry(solver, form, median, form_ms=None, count=10):
    solves = {"count": count, "call_ms": {"median": median}, "solve_ms": {"median": median}}
    if form_ms is not None:
        solves["form_ms"] = {"median": form_ms}
    case = {"controller": "mpc", "solver": solver, "mode": "hot", "profile": "default",
            "constraints": "safe", "status": "ok", "solves": solves}
    return case | ({} if form is None else {"form": form})


def test_a_file_without_forms_reads_as_sparse():
    assert form_of(entry("piqp", None, 1.0)) == "sparse"
    assert form_of({"solver": None}) == "-"
    assert form_of(entry("daqp", "condensed", 1.0)) == "condensed"


def test_the_structure_gain_sets_each_solvers_forms_side_by_side():
    cases = [entry("piqp", "sparse", 2.0), entry("piqp", "condensed", 30.0, 0.5),
             entry("osqp", "sparse", 1.0), entry("daqp", "sparse", 0.0, count=0),
             entry("daqp", "condensed", 0.2, 0.4)]
    cases[3]["status"] = "unsupported"
    lines = structure_gain_section(cases)
    assert lines[0] == "## Structure gain"
    assert "| sparse | condensed |" in lines[4]
    rows = {line.split(" | ")[1]: line for line in lines[6:] if line}
    assert rows["piqp"].endswith("| 2.00 | 30.00 + 0.500 |")
    assert rows["daqp"].endswith("| - (unsupported) | 0.20 + 0.400 |")
    assert "osqp" not in rows  # one form only: no gain to show
    assert structure_gain_section([entry("osqp", "sparse", 1.0)]) == []


def test_the_form_is_part_of_the_case_key():
    """The sparse case keeps its old id (old files compare as before); other forms differ."""
    sparse = Case("mpc", "piqp", "hot", "default", "paper", "safe")
    assert sparse.form == "sparse" and sparse.id == "mpc/piqp/hot/default/safe"
    condensed = Case("mpc", "piqp", "hot", "default", "paper", "safe", "condensed")
    assert condensed.id == "mpc/piqp/hot/default/safe/condensed" and condensed != sparse
    assert Case("lqr", None, None, None, "paper", None).form is None
    cases = plan_cases(["lqr", "mpc"], ["piqp"], ["hot"], ["default"], ["safe"], "paper",
                       forms=["sparse", "condensed"])
    assert [c.id for c in cases] == ["lqr", "mpc/piqp/hot/default/safe",
                                     "mpc/piqp/hot/default/safe/condensed"]


def test_compare_matches_cases_by_form():
    def doc(*ids):
        return {"cases": [{"id": i, "controller": "mpc", "status": "ok", "laps": [],
                           "solves": {"count": 0, "failed": 0, "solve_ms": {"median": None},
                                      "iterations": {"median": None}}} for i in ids]}
    old = doc("mpc/piqp/hot/default/safe")  # a file from before forms
    new = doc("mpc/piqp/hot/default/safe", "mpc/piqp/hot/default/safe/condensed")
    result = compare(old, new)
    assert not result.regressions
    assert "mpc/piqp/hot/default/safe/condensed: new case (not in the base)" in result.lines
    assert compare(new, old).regressions == [
        "mpc/piqp/hot/default/safe/condensed: missing from the new results"]


def test_an_unknown_form_is_bad_usage(capsys, tmp_path):
    from support import one_error

    one_error(capsys, ["--forms", "sparse,dense", "--out", str(tmp_path / "out")],
              "unknown form 'dense'", "sparse, condensed, stagewise")


def test_the_list_shows_each_backends_forms(capsys):
    from qpbench.cli.main import main

    assert main(["list"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert "forms" in lines[0].split()
    daqp = next(line for line in lines if line.startswith("daqp "))
    piqp = next(line for line in lines if line.startswith("piqp "))
    assert " condensed " in daqp and "sparse" not in daqp.split()
    assert " sparse,condensed,stagewise " in piqp


def test_a_run_from_before_forms_resumes_with_no_form_time():
    from qpbench.results.files import _upgraded

    columns = ("case", "overhead_ns", "form_ns", "solver_time_s")
    old = [["case", "overhead_ns", "solver_time_s"], ["mpc/piqp", "5", "0.1"], ["cut", "1"]]
    assert _upgraded(old, columns) == [list(columns), ["mpc/piqp", "5", "0", "0.1"],
                                       ["cut", "1"]]
    other = [["case", "something"], ["a", "b"]]
    assert _upgraded(other, columns) is other  # not an older header: refused by the caller


def test_a_step_of_the_solver_is_its_call_and_the_forms_work():
    """``step_ms`` adds the condensing and the expansion to the call; the deadline counts it."""
    from qpbench.measure.record import SolveRecord
    from qpbench.run.summary import solve_summary
    from qpbench.solvers.base import SolveResult, Status

    def record(call_ms, form_ms):
        result = SolveResult(Status.SOLVED, None, None, 5, form_ns=int(form_ms * 1e6))
        return SolveRecord.of(0, result, None, "", 0, int(call_ms * 1e6), 1000)

    summary = solve_summary([record(49.0, 2.0), record(1.0, 0.5), record(2.0, 0.5)])
    assert summary["call_ms"]["median"] == 2.0
    assert summary["step_ms"]["median"] == 2.5 and summary["step_ms"]["max"] == 51.0
    assert summary["deadline_misses"] == 1  # 49 ms of call + 2 ms of condensing > 50 ms


def test_the_choice_ranks_the_solvers_step_not_its_bare_call():
    """A condensed case whose call is the fastest but whose call and condensing are not."""
    from qpbench.report.eligibility import call_ms

    dense = entry("daqp", "condensed", 0.8, 0.5)
    dense["solves"]["step_ms"] = {"median": 1.3, "p99": 2.0}
    sparse = entry("piqp", "sparse", 1.0)
    sparse["solves"]["step_ms"] = {"median": 1.0, "p99": 1.5}
    assert call_ms(dense, "median") == 1.3 and call_ms(sparse, "median") == 1.0
    assert min([dense, sparse], key=lambda c: call_ms(c, "median")) is sparse
    assert call_ms(entry("piqp", "sparse", 1.0), "median") == 1.0  # a file without step_ms


def test_the_figure_of_calls_per_form_is_drawn_where_a_form_other_than_sparse_flew(tmp_path):
    from qpbench.report.forms_section import calls_by_form, has_forms

    cases = [entry("piqp", "sparse", 2.0), entry("piqp", "condensed", 30.0, 0.5),
             entry("daqp", "condensed", 0.2, 0.4), entry("daqp", "sparse", 0.0, count=0)]
    for c in cases:
        c["solves"]["call_ms"]["p99"] = 3 * c["solves"]["call_ms"]["median"]
    assert has_forms(cases) and not has_forms([entry("osqp", None, 1.0)])
    path = calls_by_form(cases, tmp_path / "calls_by_form.png")
    assert path.read_bytes().startswith(b"\x89PNG")
