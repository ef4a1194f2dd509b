"""The solve record: one row per closed-loop step, read and written by field name.

The controller makes one per step (:meth:`SolveRecord.of`), the run layer summarises
them and writes them to ``solves.csv`` (whose header is taken from these fields), and
the report reads the file back by column name. The last ten fields are those of
:class:`~qpbench.measure.residuals.Residuals` that a record keeps, in its order.
"""

from __future__ import annotations

from typing import NamedTuple

from qpbench.measure.residuals import RECORDED, Residuals
from qpbench.solvers import SolveResult

_NAN = float("nan")
_new = tuple.__new__
_NO_ACCURACY = (_NAN,) * RECORDED
_NO_OWN = (_NAN,) * 4


class SolveRecord(NamedTuple):
    """One step's solve: its outcome, its times (ns) and the harness's accuracy check."""

    step: int
    status: str
    """The backend's status (a :class:`~qpbench.solvers.Status`, which is its text)."""
    ok: bool
    """Whether the harness accepted the answer (``reason`` is empty)."""
    reason: str
    """Why the answer was not applied (:mod:`qpbench.measure.acceptance`), or ""."""
    streak: int
    """Consecutive failed solves up to this one (0 when it succeeded)."""
    applied: str
    """What the step applied: ``answer`` (this solve's) or ``shifted`` (the last plan)."""
    iterations: int
    setup_ns: int
    update_ns: int
    solve_ns: int
    call_ns: int
    """The whole backend call, as the controller (or a guard process) timed it."""
    overhead_ns: int
    """The step's harness time outside the backend call (and outside ``form_ns``)."""
    form_ns: int
    """The form's work around the call: condensing, the hint, the answer's expansion (0 on
    the sparse form; :mod:`qpbench.solvers.forms`)."""
    solver_time_s: float
    """The solver's own timer, or NaN where it reports none."""
    solver_res_stat: float
    """The solver's own largest stationarity residual, NaN where it reports none (HPIPM's
    ``max_res_stat``: :attr:`~qpbench.solvers.SolveResult.solver_residuals`)."""
    solver_res_eq: float
    """Its own largest equality residual (HPIPM's ``max_res_eq``), or NaN."""
    solver_res_ineq: float
    """Its own largest inequality residual (HPIPM's ``max_res_ineq``), or NaN."""
    solver_res_comp: float
    """Its own largest complementarity residual (HPIPM's ``max_res_comp``), or NaN."""
    objective: float
    primal_residual: float
    dual_residual: float
    duality_gap: float
    primal_residual_rel: float
    dual_residual_rel: float
    duality_gap_rel: float
    row_violation: float
    """The worst row's violation over its own size (:mod:`qpbench.measure.acceptance`)."""
    stationarity: float
    """The worst variable's dual residual over its own terms; NaN without duals."""
    gap_steps: float
    """The duality gap in steps of lap time; NaN without duals or without a step cost."""

    @classmethod
    def of(
        cls, step: int, result: SolveResult, res: Residuals | None, reason: str, streak: int,
        call_ns: int, overhead_ns: int, applied: str = "answer",
    ) -> SolveRecord:
        """The record of one solve; NaN accuracy where the backend gave no solution."""
        solver_time = _NAN if result.solver_time_s is None else result.solver_time_s
        # one is made per closed-loop step: built as the tuple it is, without _make's checks
        return _new(cls, (
            step, result.status, not reason, reason, streak, applied, result.iterations,
            result.setup_ns, result.update_ns, result.solve_ns, call_ns, overhead_ns,
            result.form_ns, solver_time)
            + (_NO_OWN if result.solver_residuals is None else tuple(result.solver_residuals))
            + (_NO_ACCURACY if res is None else res.recorded()))


SOLVE_FIELDS = SolveRecord._fields
"""The record's columns, in order."""
