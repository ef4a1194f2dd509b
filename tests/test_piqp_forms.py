"""PIQP's KKT solver follows the form: ``sparse_multistage`` on the stage-wise form only.

The exact solves are Clarabel's at the ``high`` profile on the sparse QP.
"""

import pytest
from test_constraint_forms import lmpc_qps
from test_stagewise import to_update

from formulations.stagewise import StagewiseForm
from qpbench.control.scenario import ConstraintForm, World
from qpbench.errors import Unsupported
from qpbench.measure.acceptance import failure_reason
from qpbench.measure.residuals import ResidualChecker
from qpbench.run.cases import Case, RunOptions, case_settings
from qpbench.solvers import Status, available, backend_class, make_backend
from qpbench.solvers.forms import with_form
from qpbench.world.track_file import load_track

pytestmark = pytest.mark.skipif("piqp" not in available(), reason="piqp is not installed")


@pytest.fixture(scope="module")
def world():
    return World(load_track("paper"))


@pytest.mark.parametrize("constraints", ["paper", "safe"])
@pytest.mark.parametrize("mode", ["cold", "hot"])
def test_multistage_on_the_stagewise_form_solves_the_sparse_qp(world, constraints, mode):
    """LMPC steps: the stage-wise default is sparse_multistage, applied to PIQP's solver; its
    answers, expanded, have the sparse optimum (1e-8 relative) and pass the harness's rule."""
    f, qps = lmpc_qps(world, ConstraintForm.named(constraints), steps=[60, 61, 700])
    form = StagewiseForm(f.qp)
    backend = with_form(make_backend("piqp", form.qp, mode=mode, profile="high",
                                     form="stagewise"), form)
    checker = ResidualChecker(f.qp, f.step_cost)
    for step in qps:
        update = to_update(f.qp, *step[:4])
        f.qp.apply(update)
        result = backend.solve(update, None)
        exact = make_backend("clarabel", f.qp, mode="cold", profile="high").solve(update, None)
        assert result.status is Status.SOLVED and exact.status is Status.SOLVED
        ours, theirs = f.qp.objective(result.x), f.qp.objective(exact.x)
        assert abs(ours - theirs) <= 1e-8 * max(1.0, abs(theirs))
        why = failure_reason(result, checker(result.x, result.y), 1e-6, f.layout)
        assert why == ""
    assert str(backend.backend._solver.settings.kkt_solver).endswith(".sparse_multistage")


def test_the_kkt_solver_is_the_forms_unless_set():
    cls = backend_class("piqp")
    assert cls.effective_settings("default", {}, "stagewise")["kkt_solver"] == "sparse_multistage"
    assert "kkt_solver" not in cls.effective_settings("default", {}, "sparse")
    assert cls.effective_settings("default", {"kkt_solver": "sparse_ldlt"},
                                  "stagewise")["kkt_solver"] == "sparse_ldlt"
    options = RunOptions()
    case = Case("lmpc", "piqp", "hot", "default", "paper", "safe", "stagewise")
    assert case_settings(case, options)["kkt_solver"] == "sparse_multistage"


def test_multistage_is_refused_off_the_stagewise_form(world):
    """One line naming the setting and the form, before any solver work."""
    f, _ = lmpc_qps(world, ConstraintForm.named("safe"), steps=[60])
    with pytest.raises(Unsupported, match="sparse_multistage exploits stages .* only the "
                                          "stagewise form has") as sparse:
        make_backend("piqp", f.qp, settings={"kkt_solver": "sparse_multistage"})
    assert "\n" not in str(sparse.value)
    with pytest.raises(Unsupported, match="condensed form runs PIQP's DenseSolver"):
        make_backend("piqp", f.qp, form="condensed", settings={"kkt_solver": "sparse_ldlt"})


@pytest.mark.parametrize("constraints", ["paper", "safe"])
def test_the_initial_state_is_an_equality_on_the_stagewise_form(world, constraints):
    """The stage-wise form's x0 = x(t) bound rows (equal bounds) go to PIQP as equality rows,
    as the sparse form poses them: the two posings have the same equalities, bounds and
    general rows, and the same optimum."""
    from formulations.split import Split

    f, qps = lmpc_qps(world, ConstraintForm.named(constraints), steps=[60, 700])
    form = StagewiseForm(f.qp)
    stagewise = with_form(make_backend("piqp", form.qp, mode="hot", profile="high",
                                       form="stagewise"), form)
    sparse = make_backend("piqp", f.qp, mode="cold", profile="high")
    for step in qps:
        update = to_update(f.qp, *step[:4])
        f.qp.apply(update)
        ours, theirs = stagewise.solve(update, None), sparse.solve(update, None)
        obj, ref = f.qp.objective(ours.x), f.qp.objective(theirs.x)
        assert abs(obj - ref) <= 1e-8 * max(1.0, abs(ref))
    split, plain = stagewise.backend._split, Split(f.qp)
    sizes = [(s.eq_rows.size, s.general_rows.size, s.box_rows.size) for s in (split, plain)]
    assert sizes[0] == sizes[1]
    x0 = form.qp.bounded[split.fixed_rows - form.stages.m]
    assert set(range(form.stages.nx[0])) <= set(x0.tolist())
