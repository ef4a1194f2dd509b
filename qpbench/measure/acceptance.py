"""The harness's one rule for accepting an answer, and the names of its failure reasons.

Every solve, in closed loop and in replay, is judged here: a status other than solved, no
solution, or relative residuals outside the tolerance each make it a failed solve, with a
reason that says which (and, for a crash or a time limit, the backend's message).
"""

from __future__ import annotations

from qpbench.measure.residuals import Residuals
from qpbench.solvers import SolveResult, Status

OUTSIDE_TOLERANCE = "residuals outside"
"""How the reason of an answer rejected for its residuals starts."""

_EXPLAINED = (Status.ERROR, Status.TIME_LIMIT)
"""Failed statuses whose reason carries the backend's message (what broke, which limit)."""


def failure_reason(result: SolveResult, res: Residuals | None, tol: float) -> str:
    """Why a solution cannot be applied, or "" when it can.

    The status must be solved and the relative primal and dual residuals within ``tol``;
    a solver that returns no duals is judged on its primal residual alone.
    """
    if result.status is not Status.SOLVED:
        detail = f": {result.message}" if result.status in _EXPLAINED and result.message else ""
        return f"status {result.status.value}{detail}"
    if res is None:
        return "no solution returned"
    if res.primal_rel <= tol and (result.y is None or res.dual_rel <= tol):
        return ""
    return (f"{OUTSIDE_TOLERANCE} {tol:g} "
            f"(primal {res.primal_rel:.1e}, dual {res.dual_rel:.1e})")


def failure_kind(reason: str) -> str:
    """The reason of a failed solve without its numbers or message, for counting."""
    return reason.split(" (")[0].split(":")[0]


def outside_tolerance(reason: str) -> bool:
    """Whether a failure reason is a rejection for the residuals (not the status)."""
    return reason.startswith(OUTSIDE_TOLERANCE)
