"""The harness's residuals against qpsolvers' own ``Solution`` methods, on real QPs."""

import numpy as np
import pytest
import qpsolvers

from formulations.qp import QPUpdate
from formulations.split import Split, to_qpsolvers
from qpbench.control.scenario import ConstraintForm, World
from qpbench.measure.residuals import ResidualChecker
from qpbench.solvers import available, make_backend
from qpbench.world.track_file import load_track


@pytest.fixture(scope="module")
def world():
    return World(load_track("paper"))


def lmpc_qp(world, form):
    """An LMPC QP of the LQR lap, 300 steps in, with its current values."""
    lap = world.lqr_lap
    shape = ConstraintForm.named(form)
    params = world.lmpc_parameters(world.lmpc(shape), lap, shape)
    for x in lap.log.x[:300]:
        params.write(x, None)
    return params.formulation.qp


def qpsolvers_solution(qp, z, y):
    """``(z, y)`` in qpsolvers' split form: G rows up then negated low, equalities, boxes."""
    split = Split(qp)
    problem, up, lo = to_qpsolvers(split, qp)
    prob = qpsolvers.Problem(problem.P, problem.q, problem.G, problem.h, problem.A, problem.b,
                             problem.lb, problem.ub)
    sol = qpsolvers.Solution(prob)
    sol.found, sol.x = True, z
    y_general = y[split.general_rows]
    sol.z = np.concatenate([np.maximum(y_general[up], 0.0), -np.minimum(y_general[lo], 0.0)])
    sol.y = y[split.eq_rows]
    sol.z_box = np.zeros(qp.n)
    sol.z_box[split.box_vars] = y[split.box_rows]
    return sol


def feasible_signs(qp, y):
    """``y`` with each row's sign a multiplier can have: none on a side with no bound.

    A row with no upper bound can only push up (``y <= 0``), one with no lower bound only
    down (``y >= 0``), and a free row has none.
    """
    y = y.copy()
    no_upper, no_lower = np.isinf(qp.u), np.isinf(qp.l)
    y[no_upper] = -np.abs(y[no_upper])
    y[no_lower] = np.abs(y[no_lower])
    y[no_upper & no_lower] = 0.0
    return y


@pytest.mark.parametrize("form", ["paper", "safe"])
@pytest.mark.parametrize("seed", range(4))
def test_residuals_match_qpsolvers(world, form, seed):
    qp = lmpc_qp(world, form)
    rng = np.random.default_rng(seed)
    z = rng.normal(size=qp.n)
    y = feasible_signs(qp, rng.normal(size=qp.m) * (rng.random(qp.m) < 0.3))
    sol = qpsolvers_solution(qp, z, y)
    res = ResidualChecker(qp)(z, y)
    assert np.isinf(qp.l).any() or np.isinf(qp.u).any()
    assert (y[np.isinf(qp.u)] < 0).any() or (y[np.isinf(qp.l)] > 0).any()  # one-sided rows
    assert res.primal == pytest.approx(sol.primal_residual(), rel=1e-12, abs=1e-9)
    assert res.dual == pytest.approx(sol.dual_residual(), rel=1e-12, abs=1e-9)
    assert res.gap == pytest.approx(sol.duality_gap(), rel=1e-12, abs=1e-6)
    assert res.objective == pytest.approx(qp.objective(z), rel=1e-12)


def test_non_finite_solution_is_never_within_tolerance(world):
    qp = lmpc_qp(world, "paper")
    z, y = np.zeros(qp.n), np.zeros(qp.m)
    z[3] = np.nan
    res = ResidualChecker(qp)(z, y)
    assert np.isinf(res.primal) and not res.within(1.0)
    z[3], y[5] = 0.0, np.inf
    assert not ResidualChecker(qp)(z, y).within(1.0)


def test_no_duals_are_not_credited(world):
    qp = lmpc_qp(world, "safe")
    res = ResidualChecker(qp)(np.zeros(qp.n), None)
    assert np.isnan(res.dual) and np.isnan(res.gap) and not res.within(1.0)
    assert res.primal > 0


SETTINGS = {"proxsuite": {"default_rho": 0.01, "max_iter": 200, "max_iter_in": 200,
                          "update_preconditioner": True}}
"""The settings docs/backends.md gives for ProxQP. At its shipped ones its solve of the safe
form's QP hangs on the data's last bits: with the states scaled by 1 +- 1e-15 it took
1175 to 2225 iterations, and once did not return in 15 s (the hang of upstream issue
#63). With these it took 407 to 518 in the same six runs."""


@pytest.mark.parametrize("name", [
    pytest.param(name, marks=pytest.mark.skipif(name not in available(),
                                                reason=f"{name} is not installed"))
    for name in ("osqp", "piqp", "clarabel", "proxsuite")])
@pytest.mark.parametrize("form", ["paper", "safe"])
def test_residuals_of_real_solves_match_qpsolvers(world, form, name):
    qp = lmpc_qp(world, form)
    update = QPUpdate(qp.q.copy(), qp.l.copy(), qp.u.copy(), qp.A.data[qp.A_changing])
    backend = make_backend(name, qp, mode="cold", settings=SETTINGS.get(name, {}))
    result = backend.solve(update, None)
    assert result.x is not None and result.y is not None
    sol = qpsolvers_solution(qp, result.x, result.y)
    res = ResidualChecker(qp)(result.x, result.y)
    assert res.primal == pytest.approx(sol.primal_residual(), rel=1e-9, abs=1e-12)
    assert res.dual == pytest.approx(sol.dual_residual(), rel=1e-9, abs=1e-9)
    assert res.gap == pytest.approx(sol.duality_gap(), rel=1e-9, abs=1e-6)
