"""The condensed form of time-varying stages: condensed anew every step, the sparse optimum.

Two sizes: the small test model of ``test_formulations`` with every entry of its stages
varying (each combination of controller, track slack and terminal slack), and the paper's
drone (N = 30, 10 states, 3 inputs) on the nonlinear plant's Jacobian pattern, linearised
along the LQR lap as a real-time iteration would. Each test runs several consecutive
steps whose stages all differ, so that anything left of the previous step shows.
"""

import numpy as np
import pytest
from test_formulations import A_DYN, B_DYN, CASES, NU, NX, N, random_params
from test_stage_dynamics import FULL, build, write

from formulations.condensed import CondensedForm
from formulations.condensed_varying import VaryingCondensedForm, condensed_form
from formulations.horizon import Horizon, StagePattern
from formulations.lmpc import LMPCFormulation
from formulations.mpc import MPCFormulation
from qpbench.control.scenario import Q_MU_MPC, ConstraintForm, World
from qpbench.errors import Unsupported
from qpbench.measure.acceptance import failure_reason
from qpbench.measure.residuals import ResidualChecker
from qpbench.solvers import Capabilities, Status, available, backend_class, make_backend
from qpbench.solvers.forms import build_form, with_form
from qpbench.world.plant import NonlinearPlant
from qpbench.world.track_file import load_track

STEPS = 4
"""Consecutive steps, each with its own stages."""
needs_piqp = pytest.mark.skipif("piqp" not in available(), reason="piqp is not installed")


def stages(rng):
    """N stages near the test model, each its own (every entry moves)."""
    return (A_DYN + 0.1 * rng.normal(size=(N, NX, NX)), B_DYN + 0.1 * rng.normal(size=(N, NX, NU)),
            0.05 * rng.normal(size=(N, NX)))


def feasible_params(f, rng):
    """A step's parameters whose hard rows can hold: a small state, wide track rows."""
    p = random_params(f, rng)
    p["x0"] = 0.2 * p["x0"]
    p["lower"] = rng.uniform(-3.0, -1.0, (N, 2))
    p["upper"] = p["lower"] + rng.uniform(3.0, 5.0, (N, 2))
    return p


def small_steps(f, seed):
    """STEPS consecutive updates of ``f``, new stages written before each."""
    rng = np.random.default_rng(seed)
    for _ in range(STEPS):
        f.write_stages(*stages(rng))
        yield write(f, feasible_params(f, rng))


def from_scratch(f):
    r"""The condensed QP of ``f``'s current values, by dense algebra on the sparse QP.

    :math:`S = -E_x^{-1} E_w`, :math:`s_0 = E_x^{-1} b`, and the cost and rows with them:
    an oracle independent of the form's patterns and kernels.
    """
    qp = f.qp
    A, P = qp.A.toarray(), qp.P_full().toarray()
    x = f.horizon.x.index().ravel()
    w = np.setdiff1d(np.arange(qp.n), x)
    e = np.concatenate([f.layout.row(n).index().ravel() for n in ("initial", "dynamics")])
    k = np.setdiff1d(np.arange(qp.m), e)
    S = -np.linalg.solve(A[np.ix_(e, x)], A[np.ix_(e, w)])
    s0 = np.linalg.solve(A[np.ix_(e, x)], qp.l[e])
    Pxx, Pxw, Pww = P[np.ix_(x, x)], P[np.ix_(x, w)], P[np.ix_(w, w)]
    shift = A[np.ix_(k, x)] @ s0
    return {"P": Pww + S.T @ Pxw + Pxw.T @ S + S.T @ Pxx @ S,
            "q": qp.q[w] + S.T @ (Pxx @ s0 + qp.q[x]) + Pxw.T @ s0,
            "A": A[np.ix_(k, w)] + A[np.ix_(k, x)] @ S, "l": qp.l[k] - shift,
            "u": qp.u[k] - shift, "offset": 0.5 * s0 @ Pxx @ s0 + qp.q[x] @ s0}


def same(a, b, rel=1e-12):
    """Equal to rounding where finite (relative to the array's scale), infinite alike."""
    a, b = np.asarray(a), np.asarray(b)
    assert np.array_equal(np.isfinite(a), np.isfinite(b))
    fin = np.isfinite(b)
    scale = max(1.0, float(np.max(np.abs(b[fin]), initial=0.0)))
    np.testing.assert_allclose(a[fin], b[fin], rtol=0, atol=rel * scale)


def same_as_scratch(c, f, update):
    """The form's values after ``update`` are the oracle's."""
    got, want = c.update(update), from_scratch(f)
    same(c.qp.P_full().toarray(), want["P"])
    same(c.P_dense, want["P"])
    same(c.qp.A.toarray(), want["A"])
    for name in ("q", "l", "u"):
        same(getattr(got, name), want[name])
    np.testing.assert_array_equal(got.A_values, c.qp.A.data[c.qp.A_changing])
    assert c.offset == pytest.approx(want["offset"], rel=1e-12, abs=1e-12)


# --- the small model ----------------------------------------------------------------------
@CASES
def test_each_step_is_condensed_as_from_scratch(name, kind, terminal, relative):
    f = build(name, kind, terminal, relative, FULL)
    c = condensed_form(f.qp)
    assert isinstance(c, VaryingCondensedForm)
    for update in small_steps(f, 5):
        same_as_scratch(c, f, update)


@needs_piqp
@CASES
def test_the_expanded_optimum_is_the_sparse_one(name, kind, terminal, relative):
    """PIQP's dense solver on the condensed QP, expanded; Clarabel on the sparse one.

    Both at the ``high`` profile: objectives within 1e-8, MPC's unique optimum alike, and
    the expansion's multipliers make the sparse problem stationary.
    """
    f = build(name, kind, terminal, relative, FULL)
    c = condensed_form(f.qp)
    checker = ResidualChecker(f.qp, f.step_cost)
    dense = with_form(make_backend("piqp", c.qp, mode="hot", profile="high",
                                   form="condensed"), c)
    for update in small_steps(f, 6):
        sparse = make_backend("clarabel", f.qp, mode="cold", profile="high").solve(update, None)
        got = dense.solve(update, None)
        assert sparse.status is Status.SOLVED and got.status is Status.SOLVED
        want, have = checker(sparse.x, sparse.y), checker(got.x, got.y)
        assert have.objective == pytest.approx(want.objective, rel=1e-8, abs=1e-8)
        assert have.stationarity < 1e-7 and failure_reason(got, have, 1e-6, f.qp.layout) == ""
        if name == "mpc" and kind == "quadratic":  # P_c positive definite: one optimum
            np.testing.assert_allclose(got.x, sparse.x, atol=1e-7)


def test_the_models_own_stages_condense_as_the_constant_form():
    """Stages that are the model's condense, anew, to the constant form's QP."""
    rng = np.random.default_rng(8)
    for name in ("mpc", "lmpc"):
        constant = build(name, "exact", "quadratic", False, None)
        varying = build(name, "exact", "quadratic", False, FULL)
        varying.write_stages(np.repeat(A_DYN[None], N, 0), np.repeat(B_DYN[None], N, 0),
                             np.repeat(constant.horizon.model.C[None], N, 0))
        p = feasible_params(constant, rng)
        fixed, moving = CondensedForm(constant.qp), VaryingCondensedForm(varying.qp)
        a, b = fixed.update(write(constant, p)), moving.update(write(varying, p))
        for x, y in ((b.q, a.q), (b.l, a.l), (b.u, a.u), (moving.qp.A.toarray(), fixed.A_dense),
                     (moving.P_dense, fixed.P_dense)):
            same(x, y)
        assert moving.offset == pytest.approx(fixed.offset, rel=1e-12, abs=1e-12)


def test_P_changes_where_the_states_carry_cost():
    """MPC's condensed P follows the stages, LMPC's (Q = R = 0) stays: from the patterns."""
    mpc = build("mpc", "quadratic", "quadratic", False, FULL)
    c = condensed_form(mpc.qp)
    assert c.qp.P_changes
    seen = []
    for update in small_steps(mpc, 9):
        own = c.update(update)
        assert update.P_values is None  # the sparse problem's P never changes
        np.testing.assert_array_equal(own.P_values, c.qp.P.data)
        seen.append(own.P_values.copy())
    assert not np.allclose(seen[0], seen[1])
    lmpc = build("lmpc", "quadratic", "quadratic", False, FULL)
    c = condensed_form(lmpc.qp)
    first = c.qp.P.data.copy()
    assert not c.qp.P_changes
    for update in small_steps(lmpc, 9):
        assert c.update(update).P_values is None
        np.testing.assert_array_equal(c.qp.P.data, first)


def test_the_constant_form_stays_for_constant_stages():
    constant = build("mpc", "exact", "quadratic", False, None)
    assert type(condensed_form(constant.qp)) is CondensedForm
    assert type(build_form("condensed", constant.qp)) is CondensedForm
    varying = build("mpc", "exact", "quadratic", False, FULL)
    assert type(build_form("condensed", varying.qp)) is VaryingCondensedForm
    with pytest.raises(ValueError, match="VaryingCondensedForm condenses time-varying"):
        CondensedForm(varying.qp)


def test_apply_and_copy_carry_P_values():
    f = build("mpc", "quadratic", "quadratic", False, FULL)
    c = condensed_form(f.qp)
    update = next(small_steps(f, 10))
    own = c.update(update).copy()
    assert not np.shares_memory(own.P_values, c.qp.P.data)
    other = build_form("condensed", build("mpc", "quadratic", "quadratic", False, FULL).qp)
    other.qp.apply(own)
    np.testing.assert_array_equal(other.qp.P.data, c.qp.P.data)


# --- the paper's drone on the plant's Jacobians -----------------------------------------
def drone(world, controller, tube):
    """World's MPC or LMPC on the plant's Jacobian pattern, and its step parameters."""
    A, B = NonlinearPlant(world.model).jacobian_pattern()
    form = ConstraintForm.named(tube)
    slack = form.mpc_slack if controller == "mpc" else form.lmpc_slack
    horizon = Horizon(world.affine, world.N, world.boxes, slack, StagePattern(A, B))
    if controller == "mpc":
        eye = np.eye(world.affine.nx)
        f = MPCFormulation(horizon, eye, np.eye(world.affine.nu), world.model.hover_input,
                           world.gain.P, Q_MU_MPC * eye)
        params = world.mpc_parameters(f, form)
    else:
        f = LMPCFormulation(horizon, world.K, form.lmpc_terminal, form.cost_unit,
                            form.relative_cost)
        params = world.lmpc_parameters(f, world.lqr_lap, form)
    params.reset()
    return f, params


def lap_steps(world, f, params, first=40, count=3):
    """Consecutive steps of the LQR lap, each on the plant linearised along the lap ahead."""
    plant, log, N_ = NonlinearPlant(world.model), world.lqr_lap.log, world.N
    for t in range(0, first, 5):
        params.write(log.x[t], None)  # LMPC's safe-set window follows the steps before
    for t in range(first, first + count):
        f.write_stages(*plant.linearise(log.x[t:t + N_], log.u[t:t + N_]))
        yield params.write(log.x[t], None)[0]


@pytest.fixture(scope="module")
def paper():
    return World(load_track("paper"))


DRONE_CASES = [(c, t) for c in ("mpc", "lmpc") for t in ("paper", "safe")]


@needs_piqp
@pytest.mark.parametrize(("controller", "tube"), DRONE_CASES)
def test_the_drone_is_condensed_anew_and_solved_alike(paper, controller, tube):
    """Per step: the form's values are a fresh build's; PIQP dense = PIQP sparse (1e-8)."""
    f, params = drone(paper, controller, tube)
    c = condensed_form(f.qp)
    assert isinstance(c, VaryingCondensedForm) and c.qp.P_changes == (controller == "mpc")
    checker = ResidualChecker(f.qp, f.step_cost)
    dense = with_form(make_backend("piqp", c.qp, mode="hot", profile="high",
                                   form="condensed"), c)
    for update in lap_steps(paper, f, params):
        got = dense.solve(update, None)
        fresh = VaryingCondensedForm(f.qp)
        for a, b in ((c.qp.q, fresh.qp.q), (c.qp.l, fresh.qp.l), (c.qp.u, fresh.qp.u),
                     (c.qp.A.data, fresh.qp.A.data), (c.qp.P.data, fresh.qp.P.data)):
            same(a, b, rel=1e-11)
        sparse = make_backend("piqp", f.qp, mode="cold", profile="high").solve(update, None)
        assert sparse.status is Status.SOLVED and got.status is Status.SOLVED
        want, have = checker(sparse.x, sparse.y), checker(got.x, got.y)
        assert have.objective == pytest.approx(want.objective, rel=1e-8)
        assert failure_reason(got, have, 1e-6, f.qp.layout) == ""
        if controller == "mpc":
            u = f.horizon.u.slice
            np.testing.assert_allclose(got.x[u], sparse.x[u], atol=1e-5)


# --- each condensed backend, in each mode it declares -------------------------------------
BACKENDS = ("piqp", "proxsuite", "daqp", "qpoases", "qpsolvers:quadprog", "qpsolvers:proxqp")
_OBJECTIVE = {"proxsuite": 1e-6, "qpsolvers:proxqp": 1e-6}
"""Objective tolerance (relative) at the ``high`` profile, where not 1e-8: ProxQP's ALM
stops at its residual tolerance with the objective a little further off."""


def _combinations():
    for name in BACKENDS:
        installed = name in available()
        modes = backend_class(name).capabilities.modes if installed else ("cold",)
        for mode in modes:
            yield pytest.param(name, mode, id=f"{name}-{mode}", marks=pytest.mark.skipif(
                not installed, reason=f"{name} is not installed"))


@pytest.fixture(scope="module")
def short():
    """A 10-step horizon: qpOASES's dense homotopy, cold, is slow at N = 30."""
    return World(load_track("paper"), horizon=10)


@pytest.mark.parametrize("tube", ["paper", "safe"])
@pytest.mark.parametrize(("name", "mode"), list(_combinations()))
def test_each_condensed_backend_follows_the_changing_stages(short, name, mode, tube):
    """Consecutive MPC steps, P changing every step: each answer the sparse optimum's."""
    f, params = drone(short, "mpc", tube)
    form = build_form("condensed", f.qp)
    try:
        native = make_backend(name, form.qp, mode=mode, profile="high", form="condensed")
    except Unsupported as exc:  # quadprog: the safe form's linear slacks leave P singular
        assert name == "qpsolvers:quadprog" and tube == "safe", exc
        return
    backend = with_form(native, form)
    checker = ResidualChecker(f.qp, f.step_cost)
    for update in lap_steps(short, f, params, count=4):
        sparse = make_backend("clarabel", f.qp, mode="cold", profile="high").solve(update, None)
        hint = f.warm_start(sparse.x, sparse.y)
        got = backend.solve(update, hint)
        assert got.status is Status.SOLVED, got.message
        want, have = checker(sparse.x, sparse.y), checker(got.x, got.y)
        assert have.objective == pytest.approx(want.objective, rel=_OBJECTIVE.get(name, 1e-8))
        assert failure_reason(got, have, 1e-6, f.qp.layout) == ""


@needs_piqp
def test_a_backend_that_takes_no_P_is_refused_hot_where_P_changes():
    """Hot needs P in place on such a sequence; cold and warm set up afresh with it."""
    piqp = backend_class("piqp")
    no_P = type("NoP", (piqp,), {"name": "no-p", "capabilities": Capabilities(
        update=frozenset("qluA"), forms=frozenset({"condensed"}))})
    mpc = condensed_form(build("mpc", "quadratic", "quadratic", False, FULL).qp)
    with pytest.raises(Unsupported, match="its P changes at every step"):
        no_P(mpc.qp, mode="hot", form="condensed")
    no_P(mpc.qp, mode="cold", form="condensed")
    lmpc = condensed_form(build("lmpc", "quadratic", "quadratic", False, FULL).qp)
    no_P(lmpc.qp, mode="hot", form="condensed")  # its P is constant


@pytest.mark.parametrize("name", [
    pytest.param(n, marks=pytest.mark.skipif(n not in available(), reason=f"{n} is not installed"))
    for n in ("piqp", "proxsuite", "daqp", "qpoases")])
def test_the_condensed_backends_declare_P(name):
    assert "P" in backend_class(name).capabilities.update
