"""The per-row, per-variable and gap rules: the kernel against NumPy, each rule's reason."""

import csv
import json
import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from formulations.qp import LayoutBuilder, PatternBuilder, SparseQP
from qpbench.cli.main import main
from qpbench.control.receding import RecedingController, actuator_tolerance
from qpbench.control.scenario import HORIZON, ConstraintForm, World
from qpbench.errors import CaseStopped, ConfigError
from qpbench.measure.acceptance import (
    GAP_STEPS,
    failure_kind,
    failure_reason,
    outside_tolerance,
    reference_reason,
    suboptimality,
)
from qpbench.measure.record import SolveRecord
from qpbench.measure.residuals import ResidualChecker, Residuals
from qpbench.results.files import ResultsWriter
from qpbench.run.cases import Case, RunOptions
from qpbench.run.summary import SOLVES_COLUMNS
from qpbench.solvers import SolveResult, Status, available, make_backend
from qpbench.solvers.profiles import DEFAULT_ACCEPT
from qpbench.world.drone import INPUT_BOUND, N_STATES
from qpbench.world.track_file import load_track


def dense_qp(P, A, q, l, u, blocks=None, variables=None):
    """A SparseQP of dense data: every entry structural; one row and variable block each.

    ``blocks`` and ``variables`` are (name, steps, width, kind) and (name, steps, width)
    lists when the test names its blocks.
    """
    m, n = A.shape
    layout = LayoutBuilder()
    for name, steps, width in variables or [("z", 1, n)]:
        layout.variable(name, steps, width)
    for name, steps, width, kind in blocks or [("r", 1, m, "general")]:
        layout.rows(name, steps, width, kind)
    rows, cols = np.indices((m, n))
    a = PatternBuilder((m, n))
    a.add("A", rows, cols, A)
    r, c = np.triu_indices(n)
    p = PatternBuilder((n, n))
    p.add("P", r, c, P[r, c])
    return SparseQP(p.build()[0], q.astype(float), a.build()[0], l.astype(float),
                    u.astype(float), layout.build())


def numpy_rules(P, A, q, l, u, z, y):
    """The scaled worst row and variable, evaluated directly (rows, variables)."""
    Az, size = A @ z, np.abs(A * z).sum(axis=1)
    with np.errstate(invalid="ignore"):
        above, below = Az - u, l - Az
        violation = np.maximum(np.maximum(above, below), 0.0)
        bound = np.where(above >= below, u, l)
        rows = np.where(violation > 0, violation / np.maximum.reduce(
            [np.ones_like(size), np.abs(bound), size]), 0.0)
    Pz, terms = P @ z, np.abs(A * y[:, None]).sum(axis=0)
    d = np.abs(Pz + q + A.T @ y)
    variables = d / np.maximum.reduce([np.ones_like(d), np.abs(Pz), np.abs(q), terms])
    return rows, variables


@st.composite
def small_qps(draw):
    """A random small QP with some infinite bounds and zero entries, and a point (z, y)."""
    m, n = draw(st.integers(1, 6)), draw(st.integers(1, 5))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    A = rng.normal(size=(m, n)) * 10.0 ** rng.integers(-2, 3, size=(m, n))
    A[rng.random((m, n)) < 0.3] = 0.0
    L = rng.normal(size=(n, n))
    P = L @ L.T * (rng.random() < 0.8)
    centre, width = rng.normal(size=m) * 10, rng.exponential(size=m) * (rng.random(m) < 0.7)
    l, u = centre - width, centre + width
    l[rng.random(m) < 0.25], u[rng.random(m) < 0.25] = -np.inf, np.inf
    z = rng.normal(size=n) * 10.0 ** rng.integers(-1, 2)
    y = rng.normal(size=m) * (rng.random(m) < 0.6)
    return P, A, rng.normal(size=n) * 10.0 ** rng.integers(-1, 3), l, u, z, y


@settings(max_examples=200, deadline=None, derandomize=True, database=None)
@given(small_qps())
def test_the_kernels_worst_row_and_variable_match_numpy(data):
    P, A, q, l, u, z, y = data
    res = ResidualChecker(dense_qp(P, A, q, l, u))(z, y)
    rows, variables = numpy_rules(P, A, q, l, u, z, y)
    assert res.row_violation == pytest.approx(rows.max(), rel=1e-9, abs=1e-14)
    assert rows[res.worst_row] == pytest.approx(rows.max(), rel=1e-9, abs=1e-14)
    assert res.stationarity == pytest.approx(variables.max(), rel=1e-9, abs=1e-14)
    assert variables[res.worst_variable] == pytest.approx(variables.max(), rel=1e-9,
                                                          abs=1e-14)
    no_duals = ResidualChecker(dense_qp(P, A, q, l, u))(z, None)
    assert no_duals.row_violation == res.row_violation and math.isnan(no_duals.stationarity)
    assert math.isnan(no_duals.gap_steps) and no_duals.worst_variable == -1


@settings(max_examples=50, deadline=None, derandomize=True, database=None)
@given(small_qps(), st.floats(0.1, 1000.0))
def test_the_gap_in_steps_is_the_gap_over_the_step_cost(data, step_cost):
    P, A, q, l, u, z, y = data
    res = ResidualChecker(dense_qp(P, A, q, l, u), step_cost)(z, y)
    assert res.gap_steps == pytest.approx(res.gap / step_cost, rel=1e-12)
    assert math.isnan(ResidualChecker(dense_qp(P, A, q, l, u))(z, y).gap_steps)


def test_a_non_finite_solution_has_no_worst_row():
    P, A = np.eye(2), np.eye(2)
    res = ResidualChecker(dense_qp(P, A, np.zeros(2), -np.ones(2), np.ones(2)))(
        np.array([np.nan, 0.0]), np.zeros(2))
    assert math.isinf(res.row_violation) and res.worst_row == -1
    assert failure_reason(solved(res_y=True), res, 1e-3).startswith("not finite")


# --- a crafted QP: u (2 steps) in a box of +-5, s in a box of 0, u0 + u1 + s <= 8 ---

BLOCKS = [("input_box", 2, 1, "bounds"), ("zero_box", 1, 1, "bounds"),
          ("sum", 1, 1, "general")]
VARIABLES = [("u", 2, 1), ("s", 1, 1)]


def crafted(q=(0.0, 0.0, 0.0)):
    A = np.array([[1.0, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1]])
    l, u = np.array([-5.0, -5, 0, -np.inf]), np.array([5.0, 5, 0, 8])
    return dense_qp(np.eye(3), A, np.array(q), l, u, BLOCKS, VARIABLES)


def solved(z=None, y=None, res_y=True, status=Status.SOLVED):
    return SolveResult(status, z, y if y is not None else (np.zeros(4) if res_y else None), 5)


def judge(z, y=None, step_cost=None, q=(0.0, 0.0, 0.0), tol=1e-3):
    qp = crafted(q)
    z = np.asarray(z, dtype=float)
    y = None if y is None else np.asarray(y, dtype=float)
    res = ResidualChecker(qp, step_cost)(z, y)
    return failure_reason(SolveResult(Status.SOLVED, z, y, 5), res, tol, qp.layout), res


@pytest.mark.parametrize(("z", "reason"), [
    ([5.004, 0.0, 0.0], ""),
    ([-5.004, 0.0, 0.0], ""),
    ([0.0, 5.006, 0.0], "bounds violated (input_box, step 1: 1.2e-03 of its bound)"),
    ([-5.006, 0.0, 0.0], "bounds violated (input_box, step 0: 1.2e-03 of its bound)"),
    ([0.0, 0.0, 0.0009], ""),
    ([0.0, 0.0, 0.002], "bounds violated (zero_box, step 0: 2.0e-03 of its bound)"),
    ([4.5, 4.5, 0.0], "constraints violated (sum, step 0: 1.1e-01 of its size)"),
    ([4.004, 4.004, 0.0], ""),  # 0.008 over a row whose terms sum to 8.008
])
def test_each_row_is_judged_against_its_own_bound(z, reason):
    assert judge(z)[0] == reason


def test_the_row_rule_takes_the_profiles_tolerance():
    assert judge([5.004, 0.0, 0.0], tol=1e-6)[0].startswith("bounds violated (input_box")
    assert judge([0.0, 5.006, 0.0], tol=1e-2)[0] == ""


def test_a_variable_off_stationarity_is_not_stationary():
    reason, res = judge([0.0, 0.0, 0.0], np.zeros(4), q=(0.0, 1.0, 0.0))
    assert reason == "not stationary (u, step 1: 1.0e+00 of its terms)"
    assert res.stationarity == 1.0 and res.worst_variable == 1
    assert judge([0.0, 0.0, 0.0], np.zeros(4), q=(0.0, 1e-3 * 0.9, 0.0))[0] == ""
    assert judge([0.0, 0.0, 0.0], None, q=(0.0, 1.0, 0.0))[0] == ""  # no duals: skipped


def test_stationarity_is_judged_against_the_variables_own_terms():
    # u1 = -5 at its lower bound, q1 = 1000: y1 = -995 is exact; an error of 0.9 is 9e-4
    # of the variable's terms (|q1| = 1000) and passes, 1.1 does not
    reason, res = judge([0.0, -5.0, 0.0], [0, -994.1, 0, 0], q=(0.0, 1000.0, 0.0))
    assert reason == "" and res.stationarity == pytest.approx(0.9 / 1000.0)
    reason, res = judge([0.0, -5.0, 0.0], [0, -993.9, 0, 0], q=(0.0, 1000.0, 0.0))
    assert reason == "not stationary (u, step 1: 1.1e-03 of its terms)"


# z0 = 0.5 with y0 = 0.5 on its upper bound of 5 is stationary for q0 = -1 but not
# complementary: the gap is |z'Pz + q'z + u'y+| = |0.25 - 0.5 + 2.5| = 2.25
GAP_Z, GAP_Y, GAP_Q = [0.5, 0.0, 0.0], [0.5, 0.0, 0.0, 0.0], (-1.0, 0.0, 0.0)


def test_the_gap_is_judged_in_steps_of_lap_time():
    reason, res = judge(GAP_Z, GAP_Y, step_cost=2.25 / (2 * GAP_STEPS), q=GAP_Q)
    assert res.stationarity == 0.0 and res.gap == pytest.approx(2.25)
    assert reason == f"not optimal (gap {2 * GAP_STEPS:.3g} steps)"
    assert judge(GAP_Z, GAP_Y, step_cost=2.25 / (0.5 * GAP_STEPS), q=GAP_Q)[0] == ""


def test_without_a_step_cost_the_gap_is_relative():
    reason, res = judge(GAP_Z, GAP_Y, q=GAP_Q)
    assert math.isnan(res.gap_steps)
    assert reason == "not optimal (gap 2.2e+00 of the objective)"
    assert judge(GAP_Z, GAP_Y, q=GAP_Q, tol=3.0)[0] == ""


def test_the_reasons_count_by_kind_and_as_judged():
    for z, y, kind in [([0.0, 5.006, 0.0], None, "bounds violated"),
                       ([4.5, 4.5, 0.0], None, "constraints violated"),
                       (GAP_Z, GAP_Y, "not optimal")]:
        reason = judge(z, y, q=GAP_Q if y else (0.0, 0.0, 0.0))[0]
        assert failure_kind(reason) == kind and outside_tolerance(reason)
    assert not outside_tolerance("status max_iter")


def test_the_objective_against_the_reference_is_in_steps_or_relative():
    assert suboptimality(1500.0, 500.0, 500.0) == 2.0
    assert suboptimality(-90.0, -100.0, None) == pytest.approx(0.1)
    assert reference_reason(2 * GAP_STEPS, True, 1e-3) == \
        f"not optimal ({2 * GAP_STEPS:.3g} steps above the reference)"
    assert reference_reason(0.5 * GAP_STEPS, True, 1e-3) == ""
    assert reference_reason(2e-3, False, 1e-3) == "not optimal (2.0e-03 of the objective " \
        "above the reference)"
    assert reference_reason(math.nan, True, 1e-3) == ""


# --- what the controller applies on a failed solve (a fake backend, crafted answers) ---

needs_piqp = pytest.mark.skipif("piqp" not in available(), reason="piqp is not installed")


@pytest.fixture(scope="module")
def world():
    return World(load_track("paper"))


class Crafted:
    """A backend whose answer is PIQP's, crafted by ``craft`` (status, solution, duals)."""

    def __init__(self, backend, craft):
        self.backend, self.craft, self.accept_tolerance = backend, craft, 1e-3
        self.takes_hint = backend.takes_hint

    def solve(self, update, hint):
        return self.craft(self.backend.solve(update, hint))


def with_a_nan_state(r):
    """The answer with one predicted state NaN, its inputs untouched."""
    x = r.x.copy()
    x[N_STATES + 1] = np.nan
    return replace(r, x=x)


def beyond_the_input_bound(r):
    """The answer with its first roll 1 % beyond the bound: a max_iter answer off a row."""
    x = r.x.copy()
    x[FIRST_INPUT] = INPUT_BOUND[0] * 1.01
    return replace(r, status=Status.MAX_ITER, x=x)


def below_a_weight(r):
    """The answer with its first safe-set weight at -0.01: solved, its terminal rows off."""
    x = r.x.copy()
    x[FIRST_WEIGHT] = -0.01
    return replace(r, x=x)


FIRST_INPUT = (HORIZON + 1) * N_STATES
"""Where u_0 sits in the variables: after the states x_0 ... x_N (the fixture checks it)."""
FIRST_WEIGHT = FIRST_INPUT + HORIZON * 3 + HORIZON + N_STATES
"""Where lambda_0 sits in the paper form: after the 3 inputs and the one track slack of
each step, and mu (the fixture checks it)."""


@pytest.fixture
def lmpc(world):
    form = ConstraintForm.named("paper")
    params = world.lmpc_parameters(world.lmpc(form), world.lqr_lap, form)
    assert params.formulation.horizon.u.start == FIRST_INPUT
    assert params.formulation.layout.var("lambda").start == FIRST_WEIGHT
    piqp = make_backend("piqp", params.formulation.qp)
    good = RecedingController(params, piqp)
    good.control(world.lqr_lap.log.x[0])  # a plan to fall back on
    return params, piqp, good


@needs_piqp
@pytest.mark.parametrize(("on_failure", "craft", "applied", "kind"), [
    ("answer", lambda r: replace(r, status=Status.MAX_ITER), "answer", "status max_iter"),
    ("shifted", lambda r: replace(r, status=Status.MAX_ITER), "shifted", "status max_iter"),
    ("answer", lambda r: replace(r, status=Status.INACCURATE), "answer", "status inaccurate"),
    ("answer", lambda r: replace(r, y=-r.y), "answer", "not stationary"),
    ("shifted", lambda r: replace(r, y=-r.y), "shifted", "not stationary"),
    ("answer", beyond_the_input_bound, "shifted", "status max_iter"),
    ("answer", below_a_weight, "answer", "constraints violated"),
    ("answer", with_a_nan_state, "shifted", "not finite"),
    ("shifted", below_a_weight, "shifted", "constraints violated"),
    ("answer", lambda r: replace(r, status=Status.PRIMAL_INFEASIBLE), "shifted",
     "status primal_infeasible"),
    ("answer", lambda r: replace(r, status=Status.NUMERICAL), "shifted", "status numerical"),
])
def test_a_failed_step_applies_what_the_choice_says(world, lmpc, on_failure, craft, applied,
                                                    kind):
    params, piqp, good = lmpc
    controller = RecedingController(params, Crafted(piqp, craft), on_failure=on_failure)
    controller._z, controller._y = good._z, good._y
    xs = world.lqr_lap.log.x
    shifted = params.formulation.warm_start(good._z, good._y, 1)
    u = controller.control(xs[1])
    record = controller.records[0]
    assert not record.ok and failure_kind(record.reason) == kind and record.streak == 1
    assert record.applied == applied
    plan = controller._z if applied == "answer" else shifted.x
    np.testing.assert_array_equal(u, params.formulation.inputs(plan)[0])
    if applied == "shifted":
        np.testing.assert_array_equal(u, params.formulation.inputs(shifted.x)[0])
    else:
        assert not np.array_equal(u, params.formulation.inputs(shifted.x)[0])
    controller.control(xs[2])  # the streak counts failed solves, whatever was applied
    assert controller.records[1].streak == 2 and not controller.records[1].ok


def past_the_input_bound(share):
    """A max_iter answer with its first roll ``share`` of the bound past it."""
    def craft(r):
        x = r.x.copy()
        x[FIRST_INPUT] = INPUT_BOUND[0] * (1 + share)
        return replace(r, status=Status.MAX_ITER, x=x)
    return craft


@needs_piqp
@pytest.mark.parametrize(("tolerance", "share", "applied"), [
    (1e-9, 1e-6, "answer"),  # tighter judging asks more of the solver, not the actuators
    (1e-9, 2e-3, "shifted"),  # past the default's 1e-3 at any tolerance
    (1e-3, 5e-4, "answer"),
    (1e-3, 2e-3, "shifted"),
    (1e-1, 5e-2, "answer"),  # a looser tolerance lets the inputs pass as far as it does
    (1e-1, 2e-1, "shifted"),
])
def test_a_failed_steps_inputs_are_held_to_the_actuators_standard(world, lmpc, tolerance,
                                                                  share, applied):
    params, piqp, good = lmpc
    assert actuator_tolerance(tolerance) == max(tolerance, DEFAULT_ACCEPT)
    controller = RecedingController(params, Crafted(piqp, past_the_input_bound(share)),
                                    tolerance=tolerance)
    controller._z, controller._y = good._z, good._y
    controller.control(world.lqr_lap.log.x[1])
    record = controller.records[0]
    assert not record.ok and failure_kind(record.reason) == "status max_iter"
    assert record.applied == applied


@needs_piqp
def test_a_feasible_first_answer_saves_a_case_with_no_plan(world):
    from qpbench.control.mpc import MPCParameters

    formulation = world.mpc(ConstraintForm.named("paper"))
    params = MPCParameters(formulation, world.waypoints)
    piqp = make_backend("piqp", formulation.qp)
    max_iter = Crafted(piqp, lambda r: replace(r, status=Status.MAX_ITER))
    controller = RecedingController(params, max_iter)
    controller.control(world.lqr_lap.log.x[0])
    assert controller.records[0].applied == "answer" and not controller.records[0].ok
    with pytest.raises(CaseStopped, match="status max_iter"):
        RecedingController(params, max_iter, on_failure="shifted").control(
            world.lqr_lap.log.x[0])


def test_an_unknown_choice_is_refused():
    with pytest.raises(ConfigError, match="on-failure"):
        RunOptions(on_failure="best")


def test_the_new_fields_round_trip_through_solves_csv(tmp_path):
    res = Residuals(1.5, 2e-3, 3e-4, 4.0, 5e-5, 6e-6, 7e-7, 1.25e-3, 2.5e-4, 0.75, 3, 4)
    result = SolveResult(Status.MAX_ITER, np.zeros(2), None, 9, 1, 2, 3)
    records = [SolveRecord.of(0, result, res, "status max_iter", 1, 10, 11, "answer"),
               SolveRecord.of(1, result, None, "no solution returned", 2, 10, 11, "shifted")]
    case = Case("lmpc", "osqp", "hot", "default", "loop", "paper")
    writer = ResultsWriter(tmp_path, {}, SOLVES_COLUMNS)
    writer.add({"id": case.id, "status": "ok"}, [(*case.columns, 1, *r) for r in records], {})
    writer.save()
    with open(tmp_path / "solves.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    for row, record in zip(rows, records):
        assert row["applied"] == record.applied and row["reason"] == record.reason
        for name in ("row_violation", "stationarity", "gap_steps"):
            assert float(row[name]) == pytest.approx(getattr(record, name), nan_ok=True)
    assert (rows[0]["row_violation"], rows[0]["gap_steps"]) == ("0.00125", "0.75")
    assert math.isnan(float(rows[1]["stationarity"]))


@pytest.mark.slow
@pytest.mark.skipif(not {"osqp", "piqp"} <= set(available()), reason="needs osqp and piqp")
def test_every_closed_loop_lap_holds_the_input_bounds_to_the_tolerance(tmp_path):
    """MPC and LMPC laps on the loop track: no applied input beyond 1e-3 of its bound."""
    out = tmp_path / "run"
    assert main(["--solvers", "osqp,piqp", "--controllers", "mpc,lmpc", "--laps", "2",
                 "--track", "loop", "--constraints", "paper,safe", "--no-replay",
                 "--in-process", "-q", "--out", str(out)]) == 0
    cases = json.loads((out / "results.json").read_text())["cases"]
    laps = [(c["id"], lap) for c in cases for lap in c["laps"]]
    assert len(laps) == 12 and all(c["on_failure"] == "answer" for c in cases)
    for case, lap in laps:
        excess = lap["max_input_violation"]
        # 1e-3 of the row's size: max(1, |bound|, |u|), with |u| = 5 + excess
        assert excess <= 1e-3 * (INPUT_BOUND.max() + excess), (case, lap["lap"], excess)
    applied = [c["solves"]["failed_answers_applied"] for c in cases]
    assert all(isinstance(n, int) for n in applied)
