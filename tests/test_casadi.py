"""HPIPM and qpOASES through CasADi: duals' signs, hot mode, bounds, and the harness's rule.

Skipped where casadi is not installed (``pip install '.[casadi]'``).
"""

import importlib.util
from dataclasses import replace

import numpy as np
import pytest
from test_constraint_forms import lmpc_qps
from test_stagewise import mpc_qps, to_update

from formulations.qp import LayoutBuilder, PatternBuilder, SparseQP, WarmStart
from formulations.stagewise import StagewiseForm
from qpbench.control.scenario import ConstraintForm, World
from qpbench.errors import ConfigError, Unsupported
from qpbench.measure.acceptance import failure_reason
from qpbench.measure.residuals import ResidualChecker
from qpbench.solvers import Status, backend_class, make_backend
from qpbench.solvers.forms import FormBackend, build_form
from qpbench.world.track_file import load_track

pytestmark = pytest.mark.skipif(importlib.util.find_spec("casadi") is None,
                                reason="casadi is not installed: pip install '.[casadi]'")
BACKENDS = ("hpipm-casadi", "qpoases")


@pytest.fixture(scope="module")
def world():
    return World(load_track("paper"))


@pytest.fixture(scope="module")
def short():
    """A short horizon (N = 6, K = 12): qpOASES, dense, takes seconds a solve at N = 30."""
    return World(load_track("paper"), horizon=6, safe_set_points=12)


def known_duals_qp():
    r"""min 1/2 |z|^2 + q'z with two general rows and four boxes, and its KKT point.

    Row 0 (``z0 - z1 <= 1.5``) is active at its upper bound (y = 1.25), row 1
    (``z0 + z1 >= 0.5``) at its lower one (y = -0.25); z2 sits at its lower bound -1
    (y = -2), z3 at its upper bound 1 (y = 2); z0 and z1 are inside their boxes.
    """
    layout = LayoutBuilder()
    layout.variable("z", 1, 4)
    layout.rows("general", 2, 1)
    layout.rows("box", 4, 1, "bounds")
    P = PatternBuilder((4, 4))
    P.add("P", np.arange(4), np.arange(4), 1.0)
    A = PatternBuilder((6, 4))
    A.add("general", np.array([0, 0, 1, 1]), np.array([0, 1, 0, 1]),
          np.array([1.0, -1.0, 1.0, 1.0]))
    A.add("box", np.arange(2, 6), np.arange(4), 1.0)
    l = np.array([-np.inf, 0.5, -2, -2, -1, -1])
    u = np.array([1.5, np.inf, 2, 2, 1, 1])
    qp = SparseQP(P.build()[0], np.array([-2.0, 2, 3, -3]), A.build()[0], l, u, layout.build())
    return qp, np.array([1.0, -0.5, -1, 1]), np.array([1.25, -0.25, 0, 0, -2, 2])


@pytest.mark.parametrize("mode", ["cold", "hot"])
def test_qpoases_multipliers_have_qpbench_sign(mode):
    """y > 0 where an upper bound is active, < 0 at a lower one, rows and boxes alike."""
    qp, z, y = known_duals_qp()
    backend = make_backend("qpoases", qp, mode=mode, form="condensed")  # a QP of no stages
    result = backend.solve(to_update(qp, qp.q, qp.l, qp.u, qp.A), None)
    assert result.status is Status.SOLVED
    np.testing.assert_allclose(result.x, z, atol=1e-6)
    np.testing.assert_allclose(result.y, y, atol=1e-6)


@pytest.mark.parametrize("mode", ["cold", "hot"])
def test_hpipm_multipliers_are_the_sparse_problems(short, mode):
    """HPIPM's stage-wise multipliers, expanded, are PIQP's on the sparse QP (MPC: P > 0, so
    the optimum is unique), with active bounds of both signs among them."""
    f, qps = mpc_steps(short, "paper")
    form = StagewiseForm(f.qp)
    for step in qps[:2]:
        update = to_update(f.qp, *step)
        f.qp.apply(update)
        result = make_backend("hpipm-casadi", form.qp, mode=mode, profile="high",
                              form="stagewise").solve(form.update(update), None)
        x, y = form.expand(result.x, result.y)
        exact = make_backend("piqp", f.qp, profile="high").solve(update, None)
        assert result.status is Status.SOLVED and exact.status is Status.SOLVED
        scale = max(1.0, np.abs(exact.y).max())
        np.testing.assert_allclose(x, exact.x, atol=1e-5 * max(1.0, np.abs(exact.x).max()))
        np.testing.assert_allclose(y, exact.y, atol=1e-5 * scale)
        assert (exact.y > 1e-3 * scale).any() and (exact.y < -1e-3 * scale).any()


def lmpc_steps(world, name, steps=(60, 700, 1500)):
    f, qps = lmpc_qps(world, ConstraintForm.named(name), steps=list(steps))
    return f, [qp[:4] for qp in qps]


def mpc_steps(world, name):
    return mpc_qps(world, ConstraintForm.named(name))


def test_qpoases_hot_mode_is_hot(short):
    """Hot: an unchanged QP re-solved from the last active set in at most one iteration."""
    f, qps = lmpc_steps(short, "paper", steps=[700])
    update = to_update(f.qp, *qps[0])
    f.qp.apply(update)
    hot, cold = (make_backend("qpoases", f.qp, mode=mode, form="condensed")
                 for mode in ("hot", "cold"))
    first = hot.solve(update, None)
    again = hot.solve(update, None)
    assert first.status is again.status is Status.SOLVED and first.iterations > 10
    assert again.iterations <= 1 and again.setup_ns == 0
    np.testing.assert_allclose(again.x, first.x, atol=1e-9)
    assert all(cold.solve(update, None).iterations == first.iterations for _ in range(2))


def test_no_backend_claims_a_warm_mode():
    """Neither takes the harness's hint: CasADi gives qpOASES no start, HPIPM is an IPM."""
    for name in BACKENDS:
        assert backend_class(name).capabilities.modes == ("cold", "hot")


def solved_on(backend_name, form, f, qps):
    """Each step solved on ``form``'s QP, its answer in the sparse QP's terms."""
    backend = make_backend(backend_name, form.qp, mode="hot", form=form.name)
    for step in qps:
        update = form.update(to_update(f.qp, *step))
        f.qp.apply(to_update(f.qp, *step))
        result = backend.solve(update, None)
        x, y = (None, None) if result.x is None else form.expand(result.x, result.y)
        yield backend, replace(result, x=x, y=y)


CASES = [("hpipm-casadi", "stagewise", "world"), ("qpoases", "condensed", "short")]


@pytest.mark.parametrize(("name", "form_name", "horizon"), CASES)
@pytest.mark.parametrize("constraints", ["paper", "safe"])
@pytest.mark.parametrize("controller", ["mpc", "lmpc"])
def test_answers_pass_the_harness_rule(request, name, form_name, horizon, constraints,
                                       controller):
    """Sampled real steps: accepted on the sparse problem, its overhead timed apart."""
    world = request.getfixturevalue(horizon)
    f, qps = (mpc_steps if controller == "mpc" else lmpc_steps)(world, constraints)
    form = build_form(form_name, f.qp)
    checker = ResidualChecker(f.qp, f.step_cost)
    for backend, result in solved_on(name, form, f, qps):
        res = checker(result.x, result.y)
        assert failure_reason(result, res, backend.accept_tolerance, f.layout) == ""
        assert 0 < result.solver_time_s < result.solve_ns * 1e-9


def test_hpipm_needs_finite_stand_ins_for_infinite_bounds(world):
    """The safe form's one-sided rows: at CasADi's 1e8 HPIPM runs out of iterations."""
    f, qps = lmpc_steps(world, "safe", steps=[700])
    form = StagewiseForm(f.qp)
    update = form.update(to_update(f.qp, *qps[0]))
    pinned = make_backend("hpipm-casadi", form.qp, mode="cold",
                          form="stagewise").solve(update, None)
    casadi_default = make_backend("hpipm-casadi", form.qp, mode="cold", settings={"inf": 1e8},
                                  form="stagewise")
    trapped = casadi_default.solve(update, None)
    assert pinned.status is Status.SOLVED and pinned.iterations < 50
    assert trapped.status is Status.MAX_ITER and trapped.iterations == 100


def test_plugin_options_are_checked(world):
    """Unknown names, and values CasADi refuses when it builds the plugin."""
    for name, bad in (("hpipm-casadi", {"mode": "fastest"}), ("qpoases", {"printLevel": "loud"})):
        with pytest.raises(ConfigError, match=next(iter(bad))):
            backend_class(name).check_settings(bad)
        with pytest.raises(ConfigError, match="bogus"):
            backend_class(name).check_settings({"bogus": 1})
    backend_class("hpipm-casadi").check_settings({"iter_max": 30, "mode": "speed"})


def test_profiles_set_hpipm_residual_limits(world):
    qp, _, _ = known_duals_qp()
    stagewise = StagewiseForm(world.mpc(ConstraintForm.named("paper")).qp).qp
    high = make_backend("hpipm-casadi", stagewise, profile="high", form="stagewise").solver_settings
    assert {high[k] for k in ("res_g_max", "res_b_max", "res_d_max", "res_m_max")} == {1e-9}
    qpoases = make_backend("qpoases", qp, profile="high", form="condensed")
    assert qpoases.solver_settings == {
        "printLevel": "none", "enableEqualities": True, "enableRegularisation": True,
        "initialStatusBounds": "inactive"}


@pytest.mark.parametrize("name", BACKENDS)
def test_the_sparse_form_is_not_taken(name):
    """Both would pose it dense (module docstrings): the case is unsupported, with why."""
    qp, _, _ = known_duals_qp()
    with pytest.raises(Unsupported, match="does not take the sparse form"):
        make_backend(name, qp)


def test_hpipm_takes_the_stagewise_form_only():
    """The condensed QP would reach HPIPM's OCP solver as one dense stage (its docstring)."""
    qp, _, _ = known_duals_qp()
    assert backend_class("hpipm-casadi").capabilities.forms == frozenset({"stagewise"})
    with pytest.raises(Unsupported, match="does not take the condensed form"):
        make_backend("hpipm-casadi", qp, form="condensed")


def accepted(name, form, f, qps, mode="hot", settings=None):
    """Each step's status and whether the harness accepts its answer on the sparse QP."""
    backend = make_backend(name, form.qp, mode=mode, form=form.name, settings=settings)
    checker = ResidualChecker(f.qp, f.step_cost)
    for step in qps:
        f.qp.apply(to_update(f.qp, *step))
        result = backend.solve(form.update(to_update(f.qp, *step)), None)
        if result.x is None:
            yield result, "no answer"
            continue
        x, y = form.expand(result.x, result.y)
        result = replace(result, x=x, y=y)
        yield result, failure_reason(result, checker(x, y), backend.accept_tolerance, f.layout)


@pytest.mark.parametrize("constraints", ["paper", "safe"])
def test_qpoases_solves_lmpc_steps_at_the_papers_horizon(world, constraints):
    """N = 30, cold: a fresh ``init`` on LMPC's singular Hessian (Q = R = 0).

    Posed as qpOASES ships it (every bound at its lower side to start, no regularisation)
    every one of these steps failed ("Initialisation failed"); posed for a semidefinite
    Hessian each is solved and accepted.
    """
    f, qps = lmpc_steps(world, constraints, steps=(60, 700, 1100, 1500))
    form = build_form("condensed", f.qp)
    for result, why in accepted("qpoases", form, f, qps, mode="cold"):
        assert result.status is Status.SOLVED and why == ""


def test_qpoases_as_it_ships_fails_on_lmpc(world):
    """The failure the posing fixes, kept visible: qpOASES's own defaults fail ``init``."""
    f, qps = lmpc_steps(world, "paper", steps=(60,))
    form = build_form("condensed", f.qp)
    shipped = {"enableRegularisation": False, "initialStatusBounds": "lower"}
    (result, _), = accepted("qpoases", form, f, qps, mode="cold", settings=shipped)
    assert result.status is Status.ERROR and "Initialisation failed" in result.message


def test_hpipm_runs_its_robust_mode(world):
    """Pinned ``robust``: the speed modes stop at their 15 iterations on LMPC steps."""
    assert backend_class("hpipm-casadi").pinned["mode"] == "robust"
    f, qps = lmpc_steps(world, "safe", steps=(700, 1500))
    form = StagewiseForm(f.qp)
    for result, why in accepted("hpipm-casadi", form, f, qps):
        assert result.status is Status.SOLVED and why == "" and result.iterations <= 35
    for mode in ("speed", "speed_abs"):
        for result, _ in accepted("hpipm-casadi", form, f, qps, settings={"mode": mode}):
            assert result.status is Status.MAX_ITER and result.iterations == 15


@pytest.mark.parametrize("constraints", ["paper", "safe"])
def test_hpipm_iterations_on_mpc_steps(world, constraints):
    """The Riccati IPM on the declared stages: MPC's sampled steps in at most 15 iterations."""
    f, qps = mpc_steps(world, constraints)
    form = StagewiseForm(f.qp)
    for result, why in accepted("hpipm-casadi", form, f, qps):
        assert result.status is Status.SOLVED and why == "" and result.iterations <= 15


class _NoHint:
    """A backend that takes no hint, recording what it is given."""

    accept_tolerance = 1e-6
    takes_hint = False

    def __init__(self, result):
        self.result, self.hints = result, []

    def solve(self, update, hint):
        self.hints.append(hint)
        return self.result

    def close(self):
        pass


def test_the_form_does_not_translate_a_hint_nobody_takes(world):
    """A backend without hints (both CasADi ones) costs the form no hint translation."""
    f, qps = mpc_steps(world, "paper")
    form = StagewiseForm(f.qp)
    calls = []
    form.hint = lambda hint: calls.append(hint) or hint
    inner = _NoHint(make_backend("hpipm-casadi", form.qp, form="stagewise").solve(
        form.update(to_update(f.qp, *qps[0])), None))
    wrapped = FormBackend(inner, form)
    hint = WarmStart(np.zeros(f.qp.n), np.zeros(f.qp.m))
    wrapped.solve(to_update(f.qp, *qps[0]), hint)
    assert calls == [] and inner.hints == [None]
    inner.takes_hint = True
    wrapped.solve(to_update(f.qp, *qps[0]), hint)
    assert len(calls) == 1 and inner.hints[-1] is not None
