"""HPIPM on its own C API: the sparse optimum, mapped answers the harness accepts, modes.

The exact solves are Clarabel's at the ``high`` profile on the sparse QP. Skipped where
casadi (whose wheel ships HPIPM's libraries) is not installed.
"""

import importlib.util
from dataclasses import replace

import numpy as np
import pytest
from test_constraint_forms import lmpc_qps
from test_stagewise import mpc_qps, to_update

from formulations.qp import WarmStart
from formulations.stagewise import StagewiseForm
from qpbench.control.scenario import ConstraintForm, World
from qpbench.errors import ConfigError, Unsupported
from qpbench.measure.acceptance import failure_reason
from qpbench.measure.residuals import ResidualChecker
from qpbench.solvers import Status, backend_class, make_backend
from qpbench.world.track_file import load_track

pytestmark = pytest.mark.skipif(importlib.util.find_spec("casadi") is None,
                                reason="casadi is not installed: pip install '.[casadi]'")


@pytest.fixture(scope="module")
def world():
    return World(load_track("paper"))


@pytest.fixture(scope="module")
def loop_world():
    from test_ltv import PLANT

    return World(load_track("loop"), plant=PLANT, model="ltv")


def steps_of(world, controller, constraints):
    form = ConstraintForm.named(constraints)
    if controller == "mpc":
        return mpc_qps(world, form)
    f, qps = lmpc_qps(world, form, steps=[60, 61, 62, 700, 1500])
    return f, [qp[:4] for qp in qps]


def solved(f, qps, mode="hot", profile="high", settings=None):
    """Each step's native answer in the sparse QP's terms, beside Clarabel's and the judge's."""
    form = StagewiseForm(f.qp)
    backend = make_backend("hpipm", form.qp, mode=mode, profile=profile, form="stagewise",
                           settings=settings)
    checker = ResidualChecker(f.qp, f.step_cost)
    for step in qps:
        update = to_update(f.qp, *step)
        f.qp.apply(update)
        result = backend.solve(form.update(update), None)
        exact = make_backend("clarabel", f.qp, mode="cold", profile="high").solve(update, None)
        assert exact.status is Status.SOLVED
        if result.x is None:
            yield result, exact, "no answer"
            continue
        x, y = form.expand(result.x, result.y)
        result = replace(result, x=x, y=y)
        yield result, exact, failure_reason(result, checker(x, y), backend.accept_tolerance,
                                            f.layout)


@pytest.mark.parametrize("constraints", ["paper", "safe"])
@pytest.mark.parametrize("controller", ["mpc", "lmpc"])
def test_the_sparse_optimum_and_an_accepted_answer(world, controller, constraints):
    """Objective within 1e-8 of the exact sparse solve's; the mapped answer passes the rule."""
    f, qps = steps_of(world, controller, constraints)
    for result, exact, why in solved(f, qps):
        assert result.status is Status.SOLVED and why == "", (result.message, why)
        ours, theirs = f.qp.objective(result.x), f.qp.objective(exact.x)
        assert abs(ours - theirs) <= 1e-8 * max(1.0, abs(theirs))
        assert 0 < result.iterations <= 100


def test_multipliers_are_the_sparse_problems(world):
    """MPC (P > 0: one optimum): HPIPM's pi and lam, mapped, are Clarabel's row multipliers,
    with active bounds of both signs among them."""
    f, qps = steps_of(world, "mpc", "paper")
    for result, exact, _ in solved(f, qps[:2], mode="cold"):
        scale = max(1.0, np.abs(exact.y).max())
        np.testing.assert_allclose(result.y, exact.y, atol=1e-5 * scale)
        assert (exact.y > 1e-3 * scale).any() and (exact.y < -1e-3 * scale).any()


def test_hot_sets_only_what_changes(world):
    """Hot: one workspace; a repeated QP sets no array, a new step some, never all."""
    f, qps = steps_of(world, "lmpc", "safe")
    form = StagewiseForm(f.qp)
    backend = make_backend("hpipm", form.qp, mode="hot", form="stagewise")
    calls = []
    original = backend._set
    backend._set = lambda slots: (calls.append(len(slots)), original(slots))[1]
    for step in (qps[0], qps[0], qps[1]):
        update = to_update(f.qp, *step)
        f.qp.apply(update)
        assert backend.solve(form.update(update), None).status is Status.SOLVED
    every = len(backend._map.slots)
    assert calls[0] == every and calls[1] == 0 and 0 < calls[2] < every


def test_modes_declared_and_honoured(world):
    """cold, warm and hot; cold ignores the hint, warm and hot start from it."""
    assert backend_class("hpipm").capabilities.modes == ("cold", "warm", "hot")
    f, qps = steps_of(world, "mpc", "paper")
    form = StagewiseForm(f.qp)
    update = to_update(f.qp, *qps[1])
    f.qp.apply(update)
    first = make_backend("hpipm", form.qp, mode="cold", form="stagewise").solve(
        form.update(update), None)
    hint = form.hint(WarmStart(*form.expand(first.x, first.y)))
    for mode in ("cold", "warm", "hot"):
        backend = make_backend("hpipm", form.qp, mode=mode, form="stagewise")
        assert backend.takes_hint is (mode != "cold")
        result = backend.solve(form.update(update), hint if mode != "cold" else None)
        assert result.status is Status.SOLVED
        if mode == "cold":
            assert result.iterations == first.iterations and result.setup_ns > 0
        else:  # started at the optimum: fewer iterations than from HPIPM's own point
            assert result.iterations < first.iterations


def test_bad_settings_are_refused():
    cls = backend_class("hpipm")
    with pytest.raises(ConfigError, match="unknown mode 'fastest'"):
        cls.check_settings({"mode": "fastest"})
    with pytest.raises(ConfigError, match="unknown setting"):
        cls.check_settings({"inf": 1e4})
    with pytest.raises(ConfigError, match="at least 0"):
        cls.check_settings({"tol_stat": -1.0})
    cls.check_settings({"mode": "balance", "iter_max": 50, "tol_comp": 1e-7})


def test_the_profile_sets_hpipms_tolerances(world):
    f, _ = steps_of(world, "mpc", "paper")
    high = make_backend("hpipm", StagewiseForm(f.qp).qp, profile="high", form="stagewise")
    assert {k: high.solver_settings[k] for k in ("tol_stat", "tol_eq", "tol_ineq", "tol_comp")
            } == dict.fromkeys(("tol_stat", "tol_eq", "tol_ineq", "tol_comp"), 1e-9)


def test_the_stagewise_form_only(world):
    f, _ = steps_of(world, "mpc", "paper")
    with pytest.raises(Unsupported, match="stagewise"):
        make_backend("hpipm", f.qp, form="sparse")


def test_the_ltv_models_varying_stages(loop_world):
    """Consecutive ltv MPC steps, A_k, B_k, b_k new at each: native HPIPM's optimum is the
    sparse one's, hot (only the changed arrays set) and cold."""
    from test_ltv import _solve_steps

    reference = _solve_steps(loop_world, "sparse", "clarabel")
    for mode in ("hot", "cold"):
        ours = _solve_steps(loop_world, "stagewise", "hpipm", mode=mode)
        np.testing.assert_allclose(ours, reference, rtol=1e-8)


def test_every_hpipm_status_is_mapped():
    """HPIPM's enum hpipm_status, each code to qpbench's status, none left to 'error'."""
    from qpbench.solvers import hpipm_ as native
    from qpbench.solvers import hpipm_c

    assert [native._STATUS[code] for code in range(len(hpipm_c.STATUS_NAMES))] == [
        Status.SOLVED, Status.MAX_ITER, Status.NUMERICAL, Status.NUMERICAL,
        Status.PRIMAL_INFEASIBLE]


def test_hpipms_own_status_iterations_and_residuals_are_kept(world):
    """A capped solve says max_iter after exactly its cap; a solved one's own residuals are
    HPIPM's, within its tolerances, and the solve record keeps them beside the harness's."""
    from qpbench.measure.record import SolveRecord

    f, qps = steps_of(world, "lmpc", "paper")
    capped = next(solved(f, qps[:1], mode="cold", settings={"iter_max": 3}))[0]
    assert capped.status is Status.MAX_ITER and capped.iterations == 3
    assert capped.message == "maximum number of iterations reached"
    result, _, _ = next(solved(f, qps[:1], mode="cold", profile="mid"))
    assert result.status is Status.SOLVED
    own = result.solver_residuals
    assert own is not None and all(0 <= r <= 1e-6 for r in own)
    record = SolveRecord.of(0, result, None, "", 0, 1, 1)
    assert (record.solver_res_stat, record.solver_res_eq, record.solver_res_ineq,
            record.solver_res_comp) == own
    assert capped.solver_residuals is not None and max(capped.solver_residuals) > 1e-6


def test_results_record_hpipms_build():
    """meta.solver_builds: HPIPM's origin, BLASFEO's version and target from the wheel's own
    header, and the instruction sets the library says it needs; the report says what a
    generic build means for HPIPM's figures."""
    from qpbench.report.evidence import build_notes
    from qpbench.results.files import metadata
    from qpbench.results.schema import META, check
    from qpbench.solvers import builds, hpipm_c

    build = builds(["hpipm", "piqp"])
    assert list(build) == ["hpipm"]  # the others' builds say nothing their version does not
    info = build["hpipm"]
    assert set(info) == {"hpipm", "blasfeo", "blasfeo_target", "blasfeo_needs"}
    header = (hpipm_c.DIRECTORY + "/include/blasfeo_target.h")
    assert f"#define TARGET_{info['blasfeo_target']}" in open(header).read()
    assert (hpipm_c.Path(hpipm_c.DIRECTORY) / f"libblasfeo.so.{info['blasfeo']}").exists()
    meta = metadata(["qpbench"], {"hpipm": "x"}, build)
    check(meta, META)
    notes = build_notes(meta)
    assert len(notes) == 1 and notes[0].startswith("hpipm ran on BLASFEO")
    if info["blasfeo_target"] == "GENERIC":
        assert "not of the AVX2 build" in notes[0]


@pytest.mark.parametrize("constraints", ["paper", "safe"])
@pytest.mark.parametrize("N2", [1, 5, 10, 15])
def test_partial_condensing_gives_the_uncondensed_answers(world, constraints, N2):
    """MPC (one optimum): the answer expanded from N2 blocks is the uncondensed one, primal
    and multipliers; LMPC (the safe-set weights are not unique): the same optimum (1e-10
    relative) and an answer the harness accepts; hot, cold and warm alike."""
    for controller, mode in (("mpc", "cold"), ("lmpc", "hot"), ("lmpc", "warm")):
        f, qps = steps_of(world, controller, constraints)
        plain = [r for r, _, _ in solved(f, qps, mode="cold")]
        condensed = solved(f, qps, mode=mode, settings={"cond_horizon": N2})
        for (ours, _, why), theirs in zip(condensed, plain):
            assert ours.status is Status.SOLVED and why == "", (ours.message, why)
            obj, ref = f.qp.objective(ours.x), f.qp.objective(theirs.x)
            assert abs(obj - ref) <= 1e-10 * max(1.0, abs(ref))
            if controller == "mpc":
                size = max(1.0, np.abs(theirs.x).max())
                np.testing.assert_allclose(ours.x, theirs.x, atol=1e-8 * size)
                scale = max(1.0, np.abs(theirs.y).max())
                np.testing.assert_allclose(ours.y, theirs.y, atol=1e-7 * scale)


def test_partial_condensing_runs_n2_blocks_of_hpipms_choosing(world):
    from qpbench.solvers.hpipm_cond import PartCond

    f, qps = steps_of(world, "mpc", "safe")
    form = StagewiseForm(f.qp)
    backend = make_backend("hpipm", form.qp, mode="hot", form="stagewise",
                           settings={"cond_horizon": 5})
    update = to_update(f.qp, *qps[0])
    f.qp.apply(update)
    assert backend.solve(form.update(update), None).status is Status.SOLVED
    assert isinstance(backend._cond, PartCond)
    assert len(backend._cond.blocks) == 5 and sum(backend._cond.blocks) == form.stages.N
    assert max(backend._cond.blocks) - min(backend._cond.blocks) <= 1
    too_many = make_backend("hpipm", form.qp, mode="hot", form="stagewise",
                            settings={"cond_horizon": form.stages.N + 1})
    with pytest.raises(Unsupported, match="cond_horizon 32 is more blocks than this QP's 31"):
        too_many.solve(form.update(update), None)
    with pytest.raises(ConfigError, match="cond_horizon takes a whole number"):
        backend_class("hpipm").check_settings({"cond_horizon": 2.5})


@pytest.mark.parametrize("controller", ["mpc", "lmpc"])
@pytest.mark.parametrize("mode", ["cold", "warm", "hot"])
def test_soft_constraints_pose_the_slack_variable_qp(world, controller, mode):
    """The safe form's exact-penalty tube slacks as HPIPM's own soft constraints: a QP with
    fewer inputs and rows per stage, whose answers, expanded (the slacks, the pair rows' and
    the slack bounds' multipliers), are the slack-variable posing's: the same optimum, MPC's
    primal and multipliers alike, and answers the harness accepts."""
    f, qps = steps_of(world, controller, "safe")
    plain = [r for r, _, _ in solved(f, qps, mode="cold")]
    for (ours, _, why), theirs in zip(solved(f, qps, mode=mode, settings={"soft": 1}), plain):
        assert ours.status is Status.SOLVED and why == "", (ours.message, why)
        obj, ref = f.qp.objective(ours.x), f.qp.objective(theirs.x)
        assert abs(obj - ref) <= 1e-9 * max(1.0, abs(ref))
        if controller == "mpc":
            np.testing.assert_allclose(ours.x, theirs.x, atol=1e-8 * max(1, abs(theirs.x).max()))
            np.testing.assert_allclose(ours.y, theirs.y, atol=1e-7 * max(1, abs(theirs.y).max()))


def test_soft_constraints_take_the_slacks_out_of_the_stages(world):
    """Two tube pairs a stage: two inputs and two general rows fewer, two soft constraints
    (idxs on the general rows, after the stage's box bounds); the paper form is refused."""
    from qpbench.solvers.hpipm_soft import SoftView

    f, qps = steps_of(world, "mpc", "safe")
    form = StagewiseForm(f.qp)
    view = SoftView(form.qp)
    s, v = form.stages, view.stages
    assert v.nu == tuple(nu - ns for nu, ns in zip(s.nu, view.ns))
    assert v.ng == tuple(ng - ns for ng, ns in zip(s.ng, view.ns))
    assert view.ns[1:-1] == [2] * (len(view.ns) - 2) and view.ns[0] == 0
    backend = make_backend("hpipm", form.qp, mode="hot", form="stagewise", settings={"soft": 1})
    update = to_update(f.qp, *qps[0])
    f.qp.apply(update)
    assert backend.solve(form.update(update), None).status is Status.SOLVED
    k = 1
    stage = backend._map.stage[k]
    nb = stage.bx_rows.size + stage.bu_rows.size
    assert backend._soft_rows()[k].tolist() == [nb, nb + 1]
    paper, _ = steps_of(world, "mpc", "paper")
    with pytest.raises(Unsupported, match="soft needs exact-penalty slacks"):
        make_backend("hpipm", StagewiseForm(paper.qp).qp, form="stagewise",
                     settings={"soft": 1}).solve(form.update(update), None)


def test_soft_constraints_with_partial_condensing(world):
    """HPIPM's partial condensing carries the soft constraints: the same optimum."""
    f, qps = steps_of(world, "lmpc", "safe")
    plain = [r for r, _, _ in solved(f, qps, mode="cold")]
    settings = {"soft": 1, "cond_horizon": 8}
    for (ours, _, why), theirs in zip(solved(f, qps, mode="hot", settings=settings), plain):
        assert ours.status is Status.SOLVED and why == "", (ours.message, why)
        obj, ref = f.qp.objective(ours.x), f.qp.objective(theirs.x)
        assert abs(obj - ref) <= 1e-9 * max(1.0, abs(ref))
