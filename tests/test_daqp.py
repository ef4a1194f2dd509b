"""DAQP natively, on the condensed form: its answers, its modes, its settings."""

import numpy as np
import pytest

from formulations.condensed import CondensedForm
from qpbench.control.scenario import ConstraintForm, World
from qpbench.errors import ConfigError
from qpbench.measure.acceptance import failure_reason
from qpbench.measure.residuals import ResidualChecker
from qpbench.solvers import Status, available, backend_class, make_backend
from qpbench.solvers.forms import with_form
from qpbench.world.track_file import load_track

pytestmark = pytest.mark.skipif("daqp" not in available(), reason="daqp is not installed")


@pytest.fixture(scope="module")
def world():
    return World(load_track("paper"))


def condensed_step(world, controller, tube, step=40):
    """A formulation, its condensed form and the update of one step of the LQR lap."""
    form = ConstraintForm.named(tube)
    if controller == "mpc":
        f = world.mpc(form)
        params = world.mpc_parameters(f, form)
    else:
        f = world.lmpc(form)
        params = world.lmpc_parameters(f, world.lqr_lap, form)
    params.reset()
    for s in range(0, step, 5):
        params.write(world.lqr_lap.log.x[s], None)
    update = params.write(world.lqr_lap.log.x[step], None)[0]
    return f, CondensedForm(f.qp), update


CASES = [(c, t) for c in ("mpc", "lmpc") for t in ("paper", "safe")]


@pytest.mark.parametrize("mode", ["cold", "warm", "hot"])
@pytest.mark.parametrize(("controller", "tube"), CASES)
def test_daqp_solves_the_condensed_step_as_piqp_does(world, controller, tube, mode):
    """Same objective (1e-8 relative) as PIQP's sparse one; the expanded answer passes.

    LMPC's condensed P is singular (and MPC's on the safe form, whose slacks cost linearly):
    DAQP's proximal iterations reach the optimum all the same, at the ``high`` profile.
    In ``warm`` mode, started from the optimum (shifted or not), DAQP stops in 1-3
    iterations at a point one track row of MPC's safe form leaves by 1.5e-6 m, whose
    exact penalty (2e5 per metre) lowers the objective by 4e-4 of itself: within the
    harness's rule, not the optimum, so warm answers are held to the rule and to 1e-3.
    """
    f, c, update = condensed_step(world, controller, tube)
    reference = make_backend("piqp", f.qp, mode="cold", profile="high").solve(update, None)
    backend = with_form(make_backend("daqp", c.qp, mode=mode, form="condensed",
                                     profile="high"), c)
    result = backend.solve(update, f.warm_start(reference.x, reference.y))
    assert result.status is Status.SOLVED
    checker = ResidualChecker(f.qp, f.step_cost)
    res = checker(result.x, result.y)
    assert failure_reason(result, res, 1e-3, f.qp.layout) == ""
    want = checker(reference.x, reference.y).objective
    assert res.objective == pytest.approx(want, rel=1e-3 if mode == "warm" else 1e-8)


@pytest.mark.parametrize(("controller", "tube"), CASES)
def test_the_hot_mode_really_hot_starts(world, controller, tube):
    """An unchanged QP re-solved in place takes at most one iteration (its working set kept)."""
    f, c, update = condensed_step(world, controller, tube, step=250)  # rows active in each
    backend = with_form(make_backend("daqp", c.qp, mode="hot", form="condensed"), c)
    first = backend.solve(update, None)
    again = backend.solve(update, None)
    assert first.status is Status.SOLVED and again.status is Status.SOLVED
    assert first.iterations > 1 and again.iterations <= 1
    assert again.setup_ns == 0 and again.update_ns > 0  # updated in place, not set up
    cold = with_form(make_backend("daqp", c.qp, mode="cold", form="condensed"), c)
    assert cold.solve(update, None).iterations == first.iterations


def test_a_hot_workspace_that_answered_nan_is_set_up_afresh(world):
    """A NaN "optimal" answer (as DAQP's broken factorisation once gave, 112 steps in a
    row) leaves the hot workspace: the next solve sets up anew and solves as a cold one."""
    f, c, update = condensed_step(world, "lmpc", "safe", step=250)
    inner = make_backend("daqp", c.qp, mode="hot", form="condensed")
    backend = with_form(inner, c)
    assert backend.solve(update, None).status is Status.SOLVED

    class Broken:
        """The real workspace, its answers made NaN (DAQP's flag and counts kept)."""

        def __init__(self, model):
            self.model = model

        def __getattr__(self, name):
            return getattr(self.model, name)

        def solve(self):
            x, fval, flag, info = self.model.solve()
            return np.full_like(x, np.nan), fval, flag, info

    model = inner._model = Broken(inner._model)
    assert not np.isfinite(backend.solve(update, None).x).all()
    again = backend.solve(update, None)
    assert inner._model is not model and again.setup_ns > 0
    cold = with_form(make_backend("daqp", c.qp, mode="cold", form="condensed"), c)
    want = cold.solve(update, None)
    assert again.status is Status.SOLVED and again.iterations == want.iterations
    np.testing.assert_allclose(again.x, want.x, atol=1e-9)
    healthy = backend.solve(update, None)  # hot again: in place, from the kept working set
    assert healthy.setup_ns == 0 and healthy.iterations <= 1


def test_a_warm_start_from_the_optimum_takes_few_iterations(world):
    f, c, update = condensed_step(world, "mpc", "safe")
    reference = make_backend("piqp", f.qp, mode="cold", profile="high").solve(update, None)
    cold = with_form(make_backend("daqp", c.qp, mode="cold", form="condensed"), c)
    warm = with_form(make_backend("daqp", c.qp, mode="warm", form="condensed"), c)
    hint = f.warm_start(reference.x, reference.y)
    assert warm.solve(update, hint).iterations < cold.solve(update, hint).iterations


def test_daqp_settings_are_checked_and_pinned(world):
    _, c, _ = condensed_step(world, "mpc", "safe")
    with pytest.raises(ConfigError, match="unknown setting"):
        make_backend("daqp", c.qp, form="condensed", settings={"bogus": 1})
    with pytest.raises(ConfigError, match="iter_limit"):
        make_backend("daqp", c.qp, form="condensed", settings={"iter_limit": "many"})
    backend = make_backend("daqp", c.qp, form="condensed", profile="high",
                           settings={"iter_limit": 500})
    assert backend.solver_settings["time_limit"] == 0.0  # no wall-clock dependence
    assert backend.solver_settings["eps_prox"] < 0  # automatic proximal iterations
    assert backend.solver_settings["primal_tol"] == 1e-9
    assert backend.solver_settings["iter_limit"] == 500


def test_daqp_declares_the_condensed_form_only():
    caps = backend_class("daqp").capabilities
    assert caps.forms == frozenset({"condensed"})
    assert caps.modes == ("cold", "warm", "hot")


def test_a_replay_hands_daqp_the_condensed_form(tmp_path):
    """The replay's sparse QPs reach DAQP condensed, and its answers are judged sparse."""
    from support import record_small_trace

    from qpbench.measure.replay import reference, replay
    from qpbench.measure.trace import load_trace

    trace = load_trace(record_small_trace(tmp_path / "trace.npz", steps=4))
    ref = reference(trace)
    rows, summary = replay(trace, ref, "daqp", "hot", "default", repeats=1)
    assert len(rows) == 4 and all(r.ok for r in rows)
    assert max(r.objective_error for r in rows) < 1e-6
    assert rows[-1].iterations <= rows[0].iterations
