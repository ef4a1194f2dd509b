"""qpbench tradeoff: the ladders, the parametrised profiles, the grid, and bad input."""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from support import one_error
from test_backends import mixed_problem, small_qp, to_update

from formulations.qp import WarmStart
from qpbench.errors import ConfigError, UsageError
from qpbench.run.tradeoff import (
    QUICK,
    TradeoffSpec,
    check_grid,
    parse_budgets,
    parse_tolerances,
    plan_points,
)
from qpbench.run.tradeoff_run import planned_rungs
from qpbench.solvers import Status, available, backend_class, make_backend
from qpbench.solvers.profiles import (
    ITERATION_SETTINGS,
    accept_tolerance,
    budget_profile,
    check_profile,
    profile_settings,
    tolerance_profile,
)

NATIVE = [s for s in ("clarabel", "osqp", "piqp", "proxsuite") if s in available()]


def test_a_tolerance_profile_sets_what_the_named_profile_of_that_tolerance_sets():
    for name, tol in (("low", 1e-3), ("mid", 1e-6), ("high", 1e-9)):
        for solver in ("osqp", "piqp", "clarabel", "proxqp", "scs"):
            assert profile_settings(solver, tolerance_profile(tol)) == \
                profile_settings(solver, name)
        assert accept_tolerance(tolerance_profile(tol)) == accept_tolerance(name)


@pytest.mark.parametrize("tol", [0.1, 1e-3, 2.5e-4, 1 / 3, 1e-9, 5e-324])
def test_a_tolerance_has_one_spelling_that_reads_back(tol):
    profile = tolerance_profile(tol)
    check_profile(profile)
    assert profile_settings("osqp", profile) == {"eps_abs": tol, "eps_rel": 0.0}


def test_a_budget_caps_iterations_at_the_solvers_default_tolerance():
    assert profile_settings("osqp", budget_profile(20)) == {"max_iter": 20}
    assert profile_settings("proxqp", budget_profile(7)) == {"max_iter": 7}
    assert accept_tolerance(budget_profile(20)) == accept_tolerance("default")
    with pytest.raises(ConfigError, match="no iteration limit"):
        profile_settings("quadprog", budget_profile(20))


@pytest.mark.parametrize("bad", ["tol=0", "tol=1", "tol=-0.1", "tol=nan", "tol=inf",
                                 "tol=1e-1", "iter=0", "iter=-3", "iter=1.0", "iter=05",
                                 "iter=", "tol=", "budget=5", "mid "])
def test_misspelt_parametrised_profiles_are_refused(bad):
    with pytest.raises(ConfigError, match="unknown profile"):
        check_profile(bad)


@pytest.mark.parametrize("name", NATIVE)
def test_every_native_backend_takes_its_budget_and_stops_there(name):
    """The budget is the solver's own limit: one iteration is all it gets, then max_iter."""
    cls = backend_class(name)
    assert ITERATION_SETTINGS[cls.solver] in cls.effective_settings(budget_profile(1), {})
    P, steps, rows = mixed_problem()
    qp = small_qp(P, steps, rows)
    capped = make_backend(name, qp, profile=budget_profile(1))
    free = make_backend(name, qp, profile="default")
    hint = WarmStart(np.zeros(qp.n), np.zeros(qp.m))
    update = to_update(qp, steps[0])
    qp.apply(update)
    result, reference = capped.solve(update, hint), free.solve(update, hint)
    assert reference.status is Status.SOLVED and reference.iterations > 1
    assert result.status is not Status.SOLVED and result.iterations <= 1


OWN_FORM = [(s, f) for s, f in (("daqp", "condensed"), ("hpipm", "stagewise"),
                                 ("hpipm-casadi", "stagewise"),
                                 ("qpoases", "condensed")) if s in available()]


def mpc_step():
    """An MPC step of the paper track, safe form (a short horizon: qpOASES is dense): the
    sparse QP and its update."""
    from qpbench.control.scenario import ConstraintForm, World
    from qpbench.world.track_file import load_track

    world = World(load_track("paper"), horizon=6, safe_set_points=12)
    tube = ConstraintForm.named("safe")
    f = world.mpc(tube)
    params = world.mpc_parameters(f, tube)
    params.reset()
    return f.qp, params.write(world.lqr_lap.log.x[40], None)[0]


@pytest.mark.parametrize(("name", "form_name"), OWN_FORM)
def test_the_structure_exploiting_backends_take_their_budget_too(name, form_name):
    """DAQP's and qpOASES's working-set changes, HPIPM's iterations, capped at one on an MPC
    step that each solves in more."""
    from qpbench.solvers.forms import build_form

    qp, update = mpc_step()
    form = build_form(form_name, qp)
    own = form.update(update)
    cls = backend_class(name)
    assert ITERATION_SETTINGS[cls.solver] in cls.effective_settings(budget_profile(1), {})
    capped, free = (make_backend(name, form.qp, mode="cold", profile=p, form=form_name)
                    for p in (budget_profile(1), "default"))
    result, reference = capped.solve(own, None), free.solve(own, None)
    assert reference.status is Status.SOLVED and reference.iterations > 1
    assert result.status is not Status.SOLVED and result.iterations <= 1


def test_ladders_parse_in_order_without_repeats():
    assert parse_tolerances("1e-1, 1e-3,1e-3,0.5") == (0.1, 1e-3, 0.5)
    assert parse_budgets("5,10, 5,1000000") == (5, 10, 1_000_000)


BAD_LADDERS = [
    ("--tolerances", "0", "above 0"), ("--tolerances", "-1e-3", "above 0"),
    ("--tolerances", "nan", "finite"), ("--tolerances", "inf", "finite"),
    ("--tolerances", "1", "below 1"), ("--tolerances", "", "comma-separated"),
    ("--tolerances", "1e-3,", "comma-separated"), ("--tolerances", "tight", "not a number"),
    ("--budgets", "0", "from 1"), ("--budgets", "-5", "from 1"),
    ("--budgets", "2.5", "not a whole number"), ("--budgets", "", "comma-separated"),
    ("--budgets", "1e3", "not a whole number"), ("--budgets", "10,,20", "comma-separated"),
]


@pytest.mark.parametrize(("option", "value", "fragment"), BAD_LADDERS)
def test_bad_ladders_are_one_line_and_exit_2(capsys, tmp_path, option, value, fragment):
    out = tmp_path / "out"
    one_error(capsys, ["tradeoff", "--solvers", "osqp", f"{option}={value}", "--out", str(out)],
              option, fragment)
    assert not out.exists()  # refused before anything was written


def _is_good_tolerance(text):
    try:
        value = float(text)
    except ValueError:
        return False
    return math.isfinite(value) and 0 < value < 1


def _is_good_budget(text):
    try:
        return 1 <= int(text) <= 1_000_000
    except ValueError:
        return False


@settings(max_examples=150, deadline=None)
@given(st.lists(st.text(alphabet="0123456789e.-+,naifx \t", max_size=8), min_size=1,
                max_size=4))
def test_any_ladder_string_parses_or_is_refused_in_one_line(items):
    text = ",".join(items)
    for parse, good in ((parse_tolerances, _is_good_tolerance),
                        (parse_budgets, _is_good_budget)):
        fine = all(t.strip() and good(t.strip()) for t in text.split(","))
        try:
            values = parse(text)
        except UsageError as exc:
            assert not fine, (text, exc)
            assert "\n" not in str(exc)
        else:
            assert fine and values, text


_ITEM = st.text(alphabet="0123456789e.-+naifx \t", max_size=8)


@settings(max_examples=40, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.data())
def test_bad_ladder_strings_exit_2_through_the_command(capsys, data):
    option, good = data.draw(st.sampled_from([("--tolerances", _is_good_tolerance),
                                              ("--budgets", _is_good_budget)]))
    bad = data.draw(_ITEM.filter(lambda t: not (t.strip() and good(t.strip()))))
    others = data.draw(st.lists(_ITEM, max_size=3))
    items = [*others]
    items.insert(data.draw(st.integers(0, len(others))), bad)
    one_error(capsys, ["tradeoff", "--solvers", "osqp", f"{option}={','.join(items)}",
                       "--out", "/nonexistent/never-made"], option)


@pytest.mark.parametrize(("argv", "fragment"), [
    (["tradeoff"], "needs --solvers"),
    (["tradeoff", "--solvers", "nope"], "unknown solver 'nope'"),
    (["tradeoff", "--solvers", ""], "at least one"),
    (["tradeoff", "--solvers", "osqp", "--constraints", "tight"], "unknown constraint"),
    (["tradeoff", "--solvers", "osqp", "--forms", "dense"], "unknown form 'dense'"),
    (["tradeoff", "--solvers", "osqp", "--track", "no/such.toml"], "no such"),
    (["tradeoff", "--solvers", "osqp", "--set", "osqp.max_iter=10"], "ladders set it"),
    (["tradeoff", "--solvers", "osqp", "--set", "osqp.eps_abs=0.1"], "ladders set it"),
    (["tradeoff", "--solvers", "osqp", "--laps", "0"], "at least 1"),
    (["tradeoff", "--solvers", "osqp", "--ladders", "time"], "unknown ladder 'time'"),
    (["tradeoff", "--solvers", "osqp", "--ladders", ","], "--ladders needs at least one"),
    (["tradeoff", "--solvers", "qpoases", "--forms", "condensed", "--ladders", "tolerance"],
     "qpoases: it has no tolerance the ladders could set (see --ladders)"),
    (["tradeoff", "--resume", "somewhere", "--ladders", "budget"], "takes no grid option"),
    (["tradeoff", "--resume", "somewhere", "--laps", "3"], "takes no grid option"),
    (["tradeoff", "--resume", "somewhere", "--out", "elsewhere"], "--out"),
    (["tradeoff", "--resume", "."], "cannot read results"),
])
def test_bad_tradeoff_options_are_one_line(capsys, argv, fragment):
    one_error(capsys, argv, fragment)


def test_the_reference_is_the_tightest_named_profile():
    from qpbench.run.tradeoff import REFERENCE_PROFILE, REFERENCE_TOL
    from qpbench.solvers.profiles import PROFILE_TOL

    assert PROFILE_TOL[REFERENCE_PROFILE] == REFERENCE_TOL == min(
        t for t in PROFILE_TOL.values() if t is not None)


def test_the_quick_grid():
    spec = TradeoffSpec(("osqp", "piqp"), QUICK["tolerances"], QUICK["budgets"],
                        track=QUICK["track"], laps=QUICK["laps"], reference="clarabel",
                        quick=True)
    points = plan_points(spec)
    assert points[0].case.controller == "lqr" and points[0].params["axis"] == "lqr"
    assert [(p.params["axis"], p.case.solver) for p in points[1:3]] == [
        ("reference", "clarabel"), ("tolerance", "osqp")]
    ladder = [p.case.profile for p in points if p.case.solver == "piqp"]
    assert ladder == ["tol=0.1", "tol=0.001", "tol=1e-06", "iter=5", "iter=25"]
    assert len(points) == 1 + 1 + 2 * 5 and len({p.id for p in points}) == len(points)
    assert {p.laps for p in points[1:]} == {3} and {p.track for p in points} == {"loop"}
    assert {p.params["form"] for p in points} == {"sparse"}


def test_the_grid_over_forms_flies_each_solver_on_the_forms_it_takes():
    """DAQP and qpOASES on the condensed form only, qpOASES on no tolerance ladder (it has
    no residual tolerance), one reference per constraint form on the sparse form."""
    spec = TradeoffSpec(("piqp", "daqp", "qpoases"), (0.1, 1e-6), (5, 50), ("safe",),
                        "loop", 2, forms=("sparse", "condensed"))
    points = plan_points(spec)
    flown = {(p.case.solver, p.params["form"], p.params["axis"]) for p in points[1:]}
    assert flown == {("piqp", "sparse", "reference"),
                     *{(s, f, a) for s in ("piqp",) for f in ("sparse", "condensed")
                       for a in ("tolerance", "budget")},
                     ("daqp", "condensed", "tolerance"), ("daqp", "condensed", "budget"),
                     ("qpoases", "condensed", "budget")}
    assert all(p.case.form == p.params["form"] for p in points[1:])
    assert len({p.id for p in points}) == len(points)
    assert {p.case.id for p in points if p.params["form"] == "condensed"} >= {
        "lmpc/daqp/hot/iter=5/safe/condensed", "lmpc/piqp/hot/tol=0.1/safe/condensed"}
    with pytest.raises(UsageError, match="qpoases: it takes none of the forms sparse"):
        check_grid(TradeoffSpec(("qpoases",), forms=("sparse",)))
    check_grid(spec)
    # what the report needs to tell a ladder not flown yet from one that does not exist
    assert planned_rungs(points) == {
        "piqp/safe/sparse": {"tolerance": 2, "budget": 2},
        "piqp/safe/condensed": {"tolerance": 2, "budget": 2},
        "daqp/safe/condensed": {"tolerance": 2, "budget": 2},
        "qpoases/safe/condensed": {"tolerance": 0, "budget": 2}}


def test_proxqps_budget_caps_its_outer_iterations_and_the_grid_says_so():
    """ProxQP's max_iter counts outer iterations; the iterations it reports are inner ones,
    more than the budget on an MPC step (so the report reads no budget off them)."""
    from qpbench.run.tradeoff import budget_units

    if "proxsuite" not in available():
        pytest.skip("needs proxsuite")
    assert set(budget_units(("proxsuite", "piqp", "osqp"))) == {"proxsuite"}
    qp, update = mpc_step()
    capped = make_backend("proxsuite", qp, mode="cold", profile=budget_profile(1))
    result = capped.solve(update, None)
    assert result.status is Status.MAX_ITER and result.iterations > 1


def test_a_grid_of_one_ladder_flies_that_ladder_only():
    both = TradeoffSpec(("piqp", "qpoases"), (0.1, 1e-6), (5, 50), ("safe",), "loop", 2,
                        forms=("condensed",))
    parts = [plan_points(TradeoffSpec(**{**both.__dict__, "ladders": (name,)}))
             for name in ("tolerance", "budget")]
    axes = [{p.params["axis"] for p in points[1:]} for points in parts]
    assert axes == [{"reference", "tolerance"}, {"reference", "budget"}]
    assert {p.id for points in parts for p in points} == {p.id for p in plan_points(both)}
    assert planned_rungs(parts[0])["piqp/safe/condensed"] == {"tolerance": 2, "budget": 0}
    with pytest.raises(ConfigError, match="unknown ladder"):
        TradeoffSpec(("piqp",), ladders=("time",))


def test_a_spec_survives_its_file_and_refuses_a_damaged_one():
    spec = TradeoffSpec(("osqp",), (0.1,), (5,), ("paper", "safe"), "loop", 2)
    assert TradeoffSpec.from_data(spec.as_data(), "f") == spec
    for damage in ({"tolerances": [0.0]}, {"budgets": []}, {"laps": True}, {"colour": 1},
                   {"forms": ["dense"]}, {"on_failure": "pray"}, {"ladders": []}):
        with pytest.raises(ConfigError, match="no readable tradeoff grid"):
            TradeoffSpec.from_data({**spec.as_data(), **damage}, "f")


def _figures(out):
    """Per point id: its lap times, and its solves' iterations in solves.csv order."""
    import csv
    import json

    doc = json.loads((out / "results.json").read_text())
    laps = {c["id"]: [lap["lap_time_s"] for lap in c["laps"]] for c in doc["cases"]}
    iterations = {}
    with open(out / "solves.csv", newline="") as fh:
        for row in csv.DictReader(fh):
            iterations.setdefault(row["case"], []).append(row["iterations"])
    return doc, laps, iterations


QUICK_ARGS = ["tradeoff", "--quick", "--solvers", "piqp", "--tolerances", "0.1",
              "--budgets", "5", "--reference", "piqp"]
"""The quick preset (track loop, 3 laps) on one solver and one rung of each ladder."""


@pytest.mark.slow
def test_two_runs_of_the_quick_preset_give_identical_laps_and_iterations(tmp_path):
    from qpbench.cli.main import main

    runs = []
    for name in ("a", "b"):
        assert main([*QUICK_ARGS, "--out", str(tmp_path / name)]) == 0
        runs.append(_figures(tmp_path / name))
    (doc, laps, iterations), (_, laps_b, iterations_b) = runs
    assert laps == laps_b and iterations == iterations_b
    assert len(doc["cases"]) == 4 and all(c["status"] == "ok" for c in doc["cases"])
    assert {len(t) for i, t in laps.items() if i.startswith("lmpc")} == {QUICK["laps"]}
    budget = next(c for c in doc["cases"] if c["profile"] == "iter=5")
    assert budget["solves"]["iterations"]["max"] <= 5 and budget["solves"]["failed"] > 0
    assert (tmp_path / "a" / "report.md").read_text().count("![") == 3


@pytest.mark.slow
def test_a_tradeoff_resumes_with_its_grid_and_flies_with_its_on_failure(tmp_path, capsys):
    import json

    from qpbench.cli.main import main

    out = tmp_path / "t"
    argv = ["tradeoff", "--solvers", "piqp", "--reference", "piqp", "--track", "loop",
            "--laps", "1", "--tolerances", "0.1", "--budgets", "3", "--on-failure", "shifted",
            "--out", str(out)]
    assert main(argv) == 0
    doc, laps, iterations = _figures(out)
    budget = next(c for c in doc["cases"] if c["profile"] == "iter=3")
    assert budget["on_failure"] == "shifted" and budget["solves"]["failed"] > 0
    assert budget["solves"]["failed_answers_applied"] == 0  # shifted: never the answer
    one_error(capsys, argv, "already holds a run's results")
    doc["cases"] = [c for c in doc["cases"] if c["id"] != budget["id"]]  # as if interrupted
    (out / "results.json").write_text(json.dumps(doc))
    capsys.readouterr()
    assert main(["tradeoff", "--resume", str(out), "--jobs", "1"]) == 0
    said = capsys.readouterr().out
    assert said.count("finished before, kept") == 3 and "1 of 4 points to fly" in said
    assert _figures(out)[1:] == (laps, iterations)


@pytest.mark.slow
def test_a_tradeoff_on_a_dask_cluster_flies_the_same_laps_as_on_the_local_pool(tmp_path):
    distributed = pytest.importorskip("distributed")
    from qpbench.cli.main import main

    argv = ["tradeoff", "--solvers", "piqp", "--reference", "piqp", "--track", "loop",
            "--laps", "1", "--tolerances", "0.1", "--budgets", "3", "--on-failure", "shifted"]
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        assert main([*argv, "--scheduler", cluster.scheduler_address,
                     "--out", str(tmp_path / "dask")]) == 0
    assert main([*argv, "--jobs", "1", "--out", str(tmp_path / "local")]) == 0
    (doc, *figures), (_, *local) = _figures(tmp_path / "dask"), _figures(tmp_path / "local")
    assert figures == local and len(doc["cases"]) == 4
    assert {c["on_failure"] for c in doc["cases"] if c["solver"]} == {"shifted"}
    assert "Dask scheduler" in doc["meta"]["tradeoff"]["ran_on"]


def test_the_quick_preset_applies_where_no_option_is_given():
    from qpbench.cli.parser import build_parser
    from qpbench.cli.tradeoff import spec_of

    def spec(*argv):
        return spec_of(build_parser().parse_args(["tradeoff", "--solvers", "piqp", *argv]))

    quick = spec("--quick", "--laps", "2", "--budgets", "7")
    assert (quick.track, quick.laps, quick.tolerances, quick.budgets, quick.quick) == (
        "loop", 2, QUICK["tolerances"], (7,), True)
    plain = spec()
    assert (plain.track, plain.laps, plain.constraints, plain.forms, plain.on_failure) == (
        "paper", 30, ("safe",), ("sparse",), "answer")
    assert len(plain.tolerances) == 9 and plain.budgets[0] == 5
