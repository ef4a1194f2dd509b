from dataclasses import dataclass, replace

import numpy as np
import pytest

from formulations.qp import LayoutBuilder, PatternBuilder, QPUpdate, SparseQP, WarmStart
from qpbench.control.receding import RecedingController
from qpbench.control.safe_set import SEARCH_AHEAD, SEARCH_BACK
from qpbench.control.scenario import ConstraintForm, World
from qpbench.errors import CaseStopped, ConfigError, SolverNotAvailable, Unsupported
from qpbench.measure.residuals import ResidualChecker
from qpbench.solvers import Status, available, backend_class, known, make_backend, resolve
from qpbench.solvers.profiles import TOLERANCE_SETTINGS
from qpbench.world.drone import INPUT_BOUND, POSITION
from qpbench.world.track_file import load_track


@dataclass(frozen=True)
class Tol:
    residual: float
    """Relative primal and dual residuals judged by the harness (duality gap: 10x)."""
    solution: float
    """Small QPs: |x - x*| and |y - y*|, relative to max(1, |x*|) and max(1, |y*|)."""
    objective: float
    """LMPC sequence: |f - f_ref| / |f_ref|; OSQP's default stops ~0.3 % off the optimum."""


_TOL = {"osqp": Tol(residual=1e-3, solution=5e-3, objective=1e-2),
        "piqp": Tol(residual=1e-7, solution=1e-7, objective=1e-7),
        "clarabel": Tol(residual=1e-7, solution=1e-6, objective=1e-7),
        "proxqp": Tol(residual=1e-3, solution=5e-3, objective=1e-2)}
"""Per solver (qpsolvers' names), at its default settings, native and generic alike."""
DEFAULT_TOL = Tol(residual=1e-3, solution=5e-3, objective=1e-2)
INSTALLED = set(available())
needs_piqp = pytest.mark.skipif("piqp" not in INSTALLED, reason="piqp is not installed")


def tol_of(name):
    return _TOL.get(backend_class(name).solver, DEFAULT_TOL)


def _installed(name):
    return pytest.mark.skipif(name not in INSTALLED, reason=f"{name} is not installed")


def _modes(name):
    return backend_class(name).capabilities.modes if name in INSTALLED else ("cold",)


def _takes_sparse(name):
    """Whether the backend takes the sparse form (condensed-only ones: tests/test_daqp.py)."""
    return name not in INSTALLED or "sparse" in backend_class(name).capabilities.forms


SPARSE_BACKENDS = [name for name in known() if _takes_sparse(name)]
BACKENDS = [pytest.param(name, marks=_installed(name)) for name in SPARSE_BACKENDS]
BACKEND_MODES = [pytest.param(name, mode, marks=_installed(name), id=f"{name}-{mode}")
                 for name in SPARSE_BACKENDS for mode in _modes(name)]
NATIVE_MODES = [p for p in BACKEND_MODES if ":" not in p.values[0]]
GENERIC_TWINS = [pytest.param(f"qpsolvers:{s}", marks=_installed(f"qpsolvers:{s}"))
                 for s in ("clarabel", "osqp", "piqp", "proxqp")]


@dataclass(frozen=True)
class Step:
    q: np.ndarray
    A: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    z: np.ndarray
    y: np.ndarray


def small_qp(P, steps, row_blocks):
    n, m = P.shape[0], steps[0].A.shape[0]
    layout = LayoutBuilder()
    layout.variable("z", 1, n)
    for name, count, kind in row_blocks:
        layout.rows(name, count, 1, kind)
    pp = PatternBuilder((n, n))
    r, c = np.nonzero(np.triu(P))
    pp.add("P", r, c, P[r, c])
    pa = PatternBuilder((m, n))
    r, c = np.nonzero(sum(np.abs(s.A) for s in steps))
    pa.add("A", r, c, steps[0].A[r, c])
    A, groups = pa.build()
    return SparseQP(pp.build()[0], np.zeros(n), A, np.zeros(m), np.zeros(m), layout.build(),
                    np.sort(groups["A"].ravel()))


def to_update(qp, step):
    col = np.repeat(np.arange(qp.n), np.diff(qp.A.indptr))
    values = step.A[qp.A.indices, col][qp.A_changing]
    return QPUpdate(step.q.copy(), step.lo.copy(), step.hi.copy(), values)


def box_problem():
    P, lo, hi = np.diag([2.0, 1.0, 4.0]), -np.ones(3), np.ones(3)
    steps = [Step(-P @ np.array(c), np.eye(3), lo, hi, np.array(z), np.array(y)) for c, z, y in (
        ([3.0, -2.0, 0.25], [1.0, -1.0, 0.25], [4.0, -1.0, 0.0]),
        ([0.5, 0.1, -5.0], [0.5, 0.1, -1.0], [0.0, 0.0, -16.0]),
    )]
    return P, steps, [("box", 3, "bounds")]


def equality_problem():
    P, A = np.array([[2.0, 0.5], [0.5, 1.0]]), np.array([[1.0, 1.0], [1.0, -1.0]])
    steps = [Step(np.array(q), A, np.array([d, -10.0]), np.array([d, np.inf]), np.array(z),
                  np.array([y, 0.0])) for q, d, z, y in (
        ([1.0, -1.0], 1.0, [-0.75, 1.75], -0.375), ([0.0, 0.0], 2.0, [0.5, 1.5], -1.75),
    )]
    return P, steps, [("eq", 1, "equality"), ("inactive", 1, "general")]


def kkt_step(P, A, eq_rows, z, y):
    """Bounds and q that make (z, y) satisfy the KKT conditions, with strict complementarity."""
    Az = A @ z
    lo, hi = np.where(y < 0, Az, Az - 1.0), np.where(y > 0, Az, Az + 1.0)
    lo[eq_rows] = hi[eq_rows] = Az[eq_rows]
    return Step(-(P @ z + A.T @ y), A, lo, hi, z, y)


def mixed_problem():
    P = np.array([[2.0, 0.5, 0, 0], [0.5, 1.0, 0, 0], [0, 0, 1.0, 0.2], [0, 0, 0.2, 1.0]])
    general = ([[1, 1, 0, 0], [0, 1, -1, 0], [1, 0, -1, 1]], [[1, 2, 0, 0], [0, 0.5, -1, 0],
                                                             [2, 0, -1, 1]])
    equality = ([[0, 0, 1, 1]], [[0, 0, 1, 2]])
    solutions = (([1.0, 0.5, -1.0, 0.3], [2.0, -1.0, 0, 0.7, 0.5, 0, 0, 0]),
                 ([-1.0, 0.25, 0.5, -0.2], [1.0, -2.0, 0, -0.3, -0.5, 0, 0, 0]))
    steps = [kkt_step(P, np.vstack([g, e, np.eye(4)]), [3], np.array(z), np.array(y))
             for g, e, (z, y) in zip(general, equality, solutions)]
    return P, steps, [("general", 3, "general"), ("eq", 1, "equality"), ("box", 4, "bounds")]


PROBLEMS = {"box": box_problem, "equality": equality_problem, "mixed": mixed_problem}


def close(got, want, tol):
    return np.max(np.abs(got - want)) <= tol * max(1.0, np.max(np.abs(want)))


@pytest.mark.parametrize("problem", PROBLEMS)
@pytest.mark.parametrize(("name", "mode"), BACKEND_MODES)
def test_known_solutions(name, mode, problem):
    P, steps, rows = PROBLEMS[problem]()
    qp = small_qp(P, steps, rows)
    backend = make_backend(name, qp, mode=mode)
    checker, tol = ResidualChecker(qp), tol_of(name)
    hint = WarmStart(np.zeros(qp.n), np.zeros(qp.m))
    for i, step in enumerate(steps):
        update = to_update(qp, step)
        qp.apply(update)
        assert np.array_equal(qp.A.toarray(), step.A)
        result = backend.solve(update, hint)
        assert result.status is Status.SOLVED
        assert close(result.x, step.z, tol.solution) and close(result.y, step.y, tol.solution)
        res = checker(result.x, result.y)
        assert res.within(tol.residual) and res.gap_rel <= 10 * tol.residual
        if mode == "hot" and i > 0:
            assert result.setup_ns == 0
        hint = WarmStart(result.x, result.y)


@pytest.mark.parametrize(("name", "mode"), BACKEND_MODES)
def test_dual_sign_convention(name, mode):
    P, steps, rows = mixed_problem()
    qp = small_qp(P, steps[:1], rows)
    step = steps[0]
    qp.apply(to_update(qp, step))
    result = make_backend(name, qp, mode=mode).solve(to_update(qp, step), None)
    inequality = qp.l < qp.u
    upper, lower = inequality & (step.y > 0), inequality & (step.y < 0)
    assert upper.sum() == 2 and lower.sum() == 1
    assert np.allclose((qp.A @ step.z)[upper], qp.u[upper])
    assert np.allclose((qp.A @ step.z)[lower], qp.l[lower])
    assert np.all(result.y[upper] > 0) and np.all(result.y[lower] < 0)
    checker = ResidualChecker(qp)
    assert checker(result.x, result.y).dual_rel <= tol_of(name).residual
    assert checker(result.x, -result.y).dual_rel > 0.1


def test_residual_checker_reads_current_bounds():
    P, steps, rows = equality_problem()
    qp = small_qp(P, steps, rows)
    checker = ResidualChecker(qp)  # built while every bound is still finite (zero)
    qp.apply(to_update(qp, steps[0]))
    assert np.isinf(qp.u).any()
    z, y = steps[0].z + 0.01, steps[0].y + 0.01
    # equal field by field, NaN included (the gap in steps: this QP has no step cost)
    np.testing.assert_equal(tuple(checker(z, y)), tuple(ResidualChecker(qp)(z, y)))
    assert np.isfinite(checker(z, y).gap)


@pytest.fixture(scope="module")
def world():
    return World(load_track("paper"))


def lmpc_params(world, form_name="paper"):
    form = ConstraintForm.named(form_name)
    return world.lmpc_parameters(world.lmpc(form), world.lqr_lap, form)


def test_lmpc_step_takes_the_safe_set_from_the_nearest_point(world):
    """Eqs. (3)-(4): K points from the one nearest the drone, searched near the last one."""
    params = lmpc_params(world)
    f, ss = params.formulation, params.safe_set
    rng, before = np.random.default_rng(7), 0
    for step in range(0, 400, 7):
        x = ss.states[step] + rng.normal(scale=0.5, size=ss.states.shape[1])
        update, advance = params.write(x, None)
        lo, hi = max(before - SEARCH_BACK, 0), before + SEARCH_AHEAD
        d = np.linalg.norm(ss.positions[lo:hi] - x[POSITION], axis=1)
        start = lo + int(np.argmin(d))
        assert params.start == start and advance == start - before
        window = ss.states[start : start + f.K]
        terminal = f.qp.A.data[f._safe_set_pos]  # -X_SS, (K, nx)
        np.testing.assert_array_equal(terminal, -window)
        np.testing.assert_array_equal(f.lam.view(update.q)[0], ss.cost_to_go[start : start + f.K])
        before = start
    with pytest.raises(ValueError, match="position indices"):
        params.write(np.zeros(2), None)


FIRST, LENGTH = 300, 10
ERRATIC = {"proxqp"}
"""Solvers whose answers to these QPs hang on the last bit of the data: at its shipped
settings ProxQP's first solve of this sequence (safe form, hot mode) took 1122 to 3140
iterations when the states were scaled by 1 +- 1e-15, and in one of six such runs the
next solve ended ``primal_infeasible``. A failure it reports is allowed (the harness
counts it); a solution it calls solved must still pass every check."""


@pytest.fixture(scope="module")
def recorded(world):
    """Per form: the formulation, 10 (update, advance) pairs along the LQR lap, PIQP's optima."""
    out = {}
    for form in ("paper", "safe"):
        params = lmpc_params(world, form)
        f = params.formulation
        seq = [(update.copy(), advance) for update, advance in
               (params.write(x, None) for x in world.lqr_lap.log.x[: FIRST + LENGTH])][FIRST:]
        reference = make_backend("piqp", f.qp, mode="cold", profile="high")
        checker, objectives = ResidualChecker(f.qp), []
        for update, _ in seq:
            f.qp.apply(update)
            result = reference.solve(update, None)
            res = checker(result.x, result.y)
            assert result.status is Status.SOLVED and res.within(1e-9)
            objectives.append(res.objective)
        out[form] = f, seq, objectives
    return out


STALLS_ON_SAFE = {"proxsuite"}
"""Backends that stall on the safe form's nearly-LP QPs at their shipped settings (see
docs/backends.md): seconds per solve, so those cases of the recorded sequence are ``slow``."""


def _recorded_case(param, form):
    slow = [pytest.mark.slow] if form == "safe" and param.values[0] in STALLS_ON_SAFE else []
    return pytest.param(*param.values, form, marks=[*param.marks, *slow],
                        id=f"{param.id}-{form}")


RECORDED_CASES = [_recorded_case(p, form) for p in NATIVE_MODES for form in ("paper", "safe")]


@needs_piqp
@pytest.mark.parametrize(("name", "mode", "form"), RECORDED_CASES)
def test_recorded_lmpc_sequence(recorded, name, mode, form):
    f, seq, reference = recorded[form]
    backend = make_backend(name, f.qp, mode=mode)
    checker, tol = ResidualChecker(f.qp), tol_of(name)
    z = y = None
    failed = 0
    for (update, advance), want in zip(seq, reference):
        f.qp.apply(update)
        hint = None if z is None else f.warm_start(z, y, advance)
        result = backend.solve(update, hint)
        if result.status is not Status.SOLVED and backend.solver in ERRATIC:
            failed += 1  # said so: the harness counts it failed and flies the shifted plan
            continue
        assert result.status is Status.SOLVED
        res = checker(result.x, result.y)
        assert res.within(tol.residual)
        assert abs(res.objective - want) <= tol.objective * abs(want)
        z, y = result.x, result.y
    assert failed <= len(seq) // 2


@pytest.mark.parametrize("name", BACKENDS)
def test_unknown_options_rejected(name):
    qp, cls = small_qp(*box_problem()), backend_class(name)
    mode = cls.capabilities.modes[-1]
    cases = [({"mode": "lukewarm"}, "mode"), ({"profile": "ultra"}, "profile")]
    if getattr(cls, "twin", cls) is not None:  # natives, and generic paths with a native twin
        cases.append(({"settings": {"bogus": 1}}, "bogus"))
    for kwargs, match in cases:
        with pytest.raises(ConfigError, match=match):
            make_backend(name, qp, **{"mode": mode, **kwargs})
    table = TOLERANCE_SETTINGS.get(cls.solver)
    if table is None:
        with pytest.raises(Unsupported, match="profile 'high' is unsupported"):
            make_backend(name, qp, mode=mode, profile="high")
        return
    settings = make_backend(name, qp, mode=mode, profile="high").solver_settings
    assert {k: settings[k] for k in table} == {k: 1e-9 if v == "abs" else 0.0
                                               for k, v in table.items()}
    if table:
        first = next(iter(table))
        chosen = make_backend(name, qp, mode=mode, profile="high", settings={first: 1e-5})
        assert chosen.solver_settings[first] == 1e-5  # the user's own settings come last


def test_unknown_solver_lists_known_ones():
    with pytest.raises(ConfigError) as err:
        make_backend("nosuch", small_qp(*box_problem()))
    assert "unknown solver 'nosuch'" in str(err.value)
    assert all(name in str(err.value) for name in known())


def test_plain_names_pick_native_backends_first():
    assert resolve("osqp") == "osqp" and resolve("proxqp") == "proxsuite"
    assert resolve("scs") == "qpsolvers:scs" and resolve("qpsolvers:osqp") == "qpsolvers:osqp"
    with pytest.raises(ConfigError, match="unknown solver 'qpsolvers:nosuch'"):
        backend_class("qpsolvers:nosuch")


@pytest.mark.parametrize("name", [n for n in known() if n not in INSTALLED])
def test_missing_solvers_say_how_to_install_them(name):
    with pytest.raises(SolverNotAvailable, match="is not installed: (pip install|not on PyPI)"):
        backend_class(name)


@pytest.mark.parametrize("name", BACKENDS)
def test_modes_a_backend_cannot_honour_are_unsupported(name):
    caps = backend_class(name).capabilities
    for mode in ("cold", "warm", "hot"):
        if mode in caps.modes:
            continue
        with pytest.raises(Unsupported, match=f"{name} cannot run in mode '{mode}'"):
            make_backend(name, small_qp(*box_problem()), mode=mode)
    assert ("warm" in caps.modes) == caps.warm_primal


def test_interior_point_solvers_have_no_warm_mode():
    for name in {"piqp", "clarabel"} & INSTALLED:
        assert backend_class(name).capabilities.modes == ("cold", "hot")


def fly(controller, world, steps=5):
    x, inputs = world.lqr_lap.log.x[0], []
    for _ in range(steps):
        inputs.append(controller.control(x))
        x = world.model.step(x, inputs[-1])
    return inputs, [r._asdict() for r in controller.records]


def flaky_piqp(qp, good_solves):
    class FlakyPIQP(backend_class("piqp")):
        def _solve(self):
            self.calls = getattr(self, "calls", 0) + 1
            if self.calls > good_solves:
                raise RuntimeError("solver crashed")
            result = super()._solve()
            self.first = result.x
            return result

    return FlakyPIQP(qp)


@needs_piqp
def test_controller_closed_loop(world):
    params = lmpc_params(world)
    controller = RecedingController(params, make_backend("piqp", params.formulation.qp))
    inputs, records = fly(controller, world)
    assert len(records) == 5 and [r["step"] for r in records] == list(range(5))
    assert all(r["ok"] and r["status"] == "solved" for r in records)
    assert all(np.all(np.abs(u) <= INPUT_BOUND + 1e-6) for u in inputs)
    assert controller.plan.shape == (world.N + 1, 10)


@needs_piqp
def test_controller_falls_back_on_shifted_plan(world):
    params = lmpc_params(world)
    backend = flaky_piqp(params.formulation.qp, good_solves=1)
    inputs, records = fly(RecedingController(params, backend), world)
    assert records[0]["ok"] and records[0]["status"] == "solved"
    assert records[0]["reason"] == "" and records[0]["streak"] == 0
    assert all(not r["ok"] and r["status"] == "error" for r in records[1:])
    assert all(r["reason"] == "status error: RuntimeError: solver crashed" for r in records[1:])
    assert [r["streak"] for r in records] == [0, 1, 2, 3, 4]
    plan = params.formulation.inputs(backend.first)
    for k, u in enumerate(inputs):
        np.testing.assert_array_equal(u, plan[k])


@needs_piqp
def test_lmpc_first_failure_falls_back_on_the_previous_lap(world):
    params = lmpc_params(world)
    controller = RecedingController(params, flaky_piqp(params.formulation.qp, good_solves=0))
    u = controller.control(world.lqr_lap.log.x[0])
    np.testing.assert_array_equal(u, params.safe_set.inputs[0])
    (record,) = controller.records
    assert record.ok is False


@needs_piqp
def test_mpc_stops_without_a_plan(world):
    from qpbench.control.mpc import MPCParameters

    formulation = world.mpc(ConstraintForm.named("paper"))
    params = MPCParameters(formulation, world.waypoints)
    controller = RecedingController(params, flaky_piqp(formulation.qp, good_solves=0))
    with pytest.raises(CaseStopped, match="solver crashed"):
        controller.control(world.lqr_lap.log.x[0])
    assert controller.records == []


class Rigged:
    """A backend whose answers are scripted: the real solve, then a tampered copy of it."""

    def __init__(self, backend, tamper):
        self.backend, self.tamper, self.accept_tolerance = backend, tamper, 1e-3
        self.takes_hint = backend.takes_hint

    def solve(self, update, hint):
        return self.tamper(self.backend.solve(update, hint))


@needs_piqp
@pytest.mark.parametrize(("tamper", "reason"), [
    (lambda r: replace(r, x=r.x + 1.0), "constraints violated (initial, step 0: 1.0e+00 of"),
    (lambda r: replace(r, status=Status.MAX_ITER), "status max_iter"),
    (lambda r: replace(r, status=Status.TIME_LIMIT), "status time_limit"),
    (lambda r: replace(r, x=None, y=None), "no solution returned"),
    (lambda r: replace(r, x=np.full_like(r.x, np.nan)), "not finite"),
])
def test_every_kind_of_failure_is_recorded_with_its_reason(world, tamper, reason):
    """With ``--on-failure shifted`` every failed step applies the shifted previous plan."""
    params = lmpc_params(world)
    piqp = make_backend("piqp", params.formulation.qp)
    good = RecedingController(params, piqp)
    good.control(world.lqr_lap.log.x[0])  # a plan to fall back on
    controller = RecedingController(params, Rigged(piqp, tamper), on_failure="shifted")
    controller._z, controller._y = good._z, good._y
    u = controller.control(world.lqr_lap.log.x[1])
    (record,) = [r._asdict() for r in controller.records]
    assert not record["ok"] and record["reason"].startswith(reason) and record["streak"] == 1
    assert record["applied"] == "shifted"
    shifted = params.formulation.warm_start(good._z, good._y, 1)
    np.testing.assert_array_equal(u, params.formulation.inputs(shifted.x)[0])


@needs_piqp
@pytest.mark.parametrize("takes", [True, False])
def test_a_hint_is_made_before_the_solve_for_a_backend_that_takes_it(world, takes):
    params = lmpc_params(world)
    piqp, seen = make_backend("piqp", params.formulation.qp), []

    class Spy:
        accept_tolerance, takes_hint = piqp.accept_tolerance, takes

        def solve(self, update, hint):
            seen.append(hint)
            return piqp.solve(update, hint)

    controller, xs = RecedingController(params, Spy()), world.lqr_lap.log.x
    controller.control(xs[0])
    z, y, before = controller._z, controller._y, params.start
    controller.control(xs[1])
    if not takes:
        assert seen == [None, None]  # made only for a failed solve (the test above)
        return
    np.testing.assert_array_equal(params.formulation.states(seen[0].x)[0], xs[0])
    want = params.formulation.warm_start(z, y, params.start - before, xs[1])
    np.testing.assert_array_equal(seen[1].x, want.x)
    np.testing.assert_array_equal(seen[1].y, want.y)


@pytest.mark.parametrize(("name", "mode", "takes"), [
    pytest.param(name, mode, takes, marks=_installed(name)) for name, mode, takes in [
        ("osqp", "warm", True), ("osqp", "hot", True), ("osqp", "cold", False),
        ("piqp", "hot", False), ("clarabel", "hot", False)]
])
def test_which_backends_take_a_hint(world, name, mode, takes):
    assert make_backend(name, lmpc_params(world).formulation.qp, mode=mode).takes_hint is takes


@needs_piqp
def test_a_solver_without_duals_is_judged_on_its_primal_residual(world):
    params = lmpc_params(world)
    piqp = make_backend("piqp", params.formulation.qp)
    controller = RecedingController(params, Rigged(piqp, lambda r: replace(r, y=None)))
    controller.control(world.lqr_lap.log.x[0])
    (record,) = [r._asdict() for r in controller.records]
    assert record["ok"] and np.isnan(record["dual_residual"]) and np.isnan(record["duality_gap"])


@needs_piqp
def test_the_solve_record_names_the_checked_residuals(world):
    params = lmpc_params(world)
    controller = RecedingController(params, make_backend("piqp", params.formulation.qp))
    controller.control(world.lqr_lap.log.x[0])
    (record,) = [r._asdict() for r in controller.records]
    res = controller.checker(controller._z, controller._y)
    names = {"objective": res.objective, "primal_residual": res.primal,
             "dual_residual": res.dual, "duality_gap": res.gap,
             "primal_residual_rel": res.primal_rel, "dual_residual_rel": res.dual_rel,
             "duality_gap_rel": res.gap_rel}
    assert len(set(names.values())) == len(names)  # distinct, so a swap would show
    assert {name: record[name] for name in names} == names


needs_proxsuite = pytest.mark.skipif("proxsuite" not in INSTALLED,
                                     reason="proxsuite is not installed")


def proxsuite_hot_run(settings, solves, before_solve=lambda i, backend: None):
    """Solve ``solves`` steps of the mixed problem hot, all from a zero hint.

    Returns the QP, the statuses and the initial guess ProxQP was told to use each time.
    """
    P, steps, rows = mixed_problem()
    qp = small_qp(P, steps, rows)
    hint = WarmStart(np.zeros(qp.n), np.zeros(qp.m))
    backend = make_backend("proxsuite", qp, mode="hot", settings=settings)
    statuses, used = [], []
    for i in range(solves):
        before_solve(i, backend)
        update = to_update(qp, steps[i % len(steps)])
        qp.apply(update)
        statuses.append(backend.solve(update, hint).status)
        used.append(backend._solver.settings.initial_guess)
    return qp, statuses, used


@needs_proxsuite
def test_proxsuite_hot_starts_from_its_previous_result_unless_told_otherwise():
    import proxsuite

    guess = proxsuite.proxqp.InitialGuess
    seen = {}
    for settings in ({}, {"initial_guess": "NO_INITIAL_GUESS"}):
        qp, statuses, used = proxsuite_hot_run(settings, 2)
        assert statuses == [Status.SOLVED] * 2
        seen[bool(settings)] = used
    assert seen[False] == [guess.WARM_START, guess.WARM_START_WITH_PREVIOUS_RESULT]
    assert seen[True] == [guess.NO_INITIAL_GUESS] * 2
    with pytest.raises(ConfigError, match="unknown initial_guess 'SOMETIMES'"):
        make_backend("proxsuite", qp, settings={"initial_guess": "SOMETIMES"})


@needs_proxsuite
def test_proxsuite_hot_does_not_start_from_a_failed_result():
    import proxsuite

    guess = proxsuite.proxqp.InitialGuess

    def lift_cap(i, backend):
        if i == 1:
            backend._solver.settings.max_iter = 10_000  # the first solve ran out, the rest not

    _, statuses, used = proxsuite_hot_run({"max_iter": 1}, 4, lift_cap)
    assert statuses == [Status.MAX_ITER] + [Status.SOLVED] * (len(used) - 1)
    assert used[:3] == [guess.WARM_START, guess.WARM_START, guess.WARM_START_WITH_PREVIOUS_RESULT]


class _UpdateSpy:
    """Stands in for a ProxQP workspace and keeps the arguments of its ``update`` calls."""

    def __init__(self, solver):
        self._solver, self.updates = solver, []

    def update(self, **kwargs):
        self.updates.append(kwargs)
        return self._solver.update(**kwargs)

    def __getattr__(self, name):
        return getattr(self._solver, name)


@needs_proxsuite
@pytest.mark.parametrize("setting", [None, True, False])
def test_proxsuite_update_rederives_the_preconditioner_as_set(setting):
    spies = []

    def spy(i, backend):
        if i == 1:
            backend._solver = _UpdateSpy(backend._solver)
            spies.append(backend._solver)

    settings = {} if setting is None else {"update_preconditioner": setting}
    _, statuses, _ = proxsuite_hot_run(settings, 3, spy)
    assert statuses == [Status.SOLVED] * 3
    expected = bool(setting)  # ProxQP's own default keeps the preconditioner of the setup
    assert [u["update_preconditioner"] for u in spies[0].updates] == [expected] * 2
