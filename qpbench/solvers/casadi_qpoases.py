"""qpOASES through CasADi: the online active-set method, dense, on the condensed form.

It solves any QP (the backend poses the canonical one with its ``bounds`` rows as variable
bounds), but dense: on the sparse LMPC QP (500 variables, 831 rows) one cold solve took
10 to 20 s here, so it declares the condensed form only.

CasADi keeps one qpOASES ``SQProblem`` per function memory: its first call runs
``init`` and every later one ``hotstart``, from the previous QP's active set and
factorisation with the new ``H``, ``A``, ``g`` and bounds. That is what ``hot`` mode is
here (one function for the whole run); ``cold`` builds a new function, so ``init``, at
every step. CasADi passes qpOASES no starting point (its ``x0`` and ``lam_x0`` inputs
are not read), so there is no ``warm`` mode. After a failed solve the next step starts a
new function: a failed homotopy leaves no active set worth starting from. ``H`` is an
input of every call like the others (the backend writes the step's ``P`` into it), and
``hotstart`` is ``SQProblem``'s, the variant of qpOASES whose homotopy takes a new ``H``
and ``A``: so hot mode holds on a sequence whose ``P`` changes too (the condensed form of
time-varying stages).

LMPC's Hessian is singular (the paper's LMPC has Q = R = 0: only the slacks cost), and
so is MPC's on the safe form. qpOASES's manual poses such a QP with its automatic
regularisation (``enableRegularisation``: ``epsRegularisation`` times the norm of ``H``
added to its diagonal, the default 1e3 machine epsilon, and the answer then corrected
towards the unregularised problem's); qpOASES's own MPC option set adds
``initialStatusBounds = inactive``, the initial homotopy started with no bound active.
As it ships (every bound at its lower side to start, no regularisation) the first
``init`` on N = 30 LMPC steps of either constraint form failed ("Initialisation failed",
a division by zero in its TQ factorisation); posed so, each is solved and passes the
harness's rule, cold and hot. ``hessian_type`` is left to qpOASES to detect from ``H``:
``semidef`` said outright changed no iteration on those steps.

qpOASES is exact up to rounding: its tolerances (``terminationTolerance``,
``boundTolerance``) are those of the homotopy's steps, not of a residual, so the profiles
set nothing and every profile runs the solver as it ships.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np

from qpbench.solvers.base import Capabilities, Status
from qpbench.solvers.casadi_ import CasadiBackend

_UNIFIED = {
    "SOLVER_RET_SUCCESS": Status.SOLVED,
    "SOLVER_RET_LIMITED": Status.MAX_ITER,
    "SOLVER_RET_INFEASIBLE": Status.PRIMAL_INFEASIBLE,
}


class QpoasesBackend(CasadiBackend):
    """qpOASES (CasADi's ``qpoases`` conic plugin), dense unless its ``sparse`` is set."""

    name: ClassVar[str] = "qpoases"
    solver: ClassVar[str] = "qpoases"
    plugin: ClassVar[str] = "qpoases"
    capabilities: ClassVar[Capabilities] = Capabilities(
        sparse=False, update=frozenset("qluAP"), forms=frozenset({"condensed"}))
    pinned: ClassVar[dict[str, Any]] = {
        "printLevel": "none", "enableEqualities": True, "enableRegularisation": True,
        "initialStatusBounds": "inactive"}
    """Quiet, and posed for a semidefinite Hessian (module docstring): equality rows
    (LMPC's ``sum(lambda) = 1``) in the working set from the start, qpOASES's automatic
    regularisation of a singular ``H``, and the initial homotopy started with no bound
    active."""
    prints_on_failure: ClassVar[bool] = True
    """qpOASES's global message handler prints a failed ``init``'s errors at print level
    ``none`` too."""
    defaults: ClassVar[dict[str, Any]] = {
        "printLevel": "medium", "sparse": False, "schur": False, "nWSR": 0,
        "hessian_type": "unknown", "enableEqualities": False, "enableRegularisation": False,
        "numRegularisationSteps": 0, "epsRegularisation": 1e3 * np.finfo(float).eps,
        "enableFarBounds": True, "enableFlippingBounds": True, "initialStatusBounds": "lower",
        "enableFullLITests": False, "enableNZCTests": True, "enableCholeskyRefactorisation": 0,
        "epsLITests": 1e5 * np.finfo(float).eps, "enableRamping": True,
        "terminationTolerance": 5e6 * np.finfo(float).eps,
        "boundTolerance": 1e6 * np.finfo(float).eps, "numRefinementSteps": 1,
    }
    """qpOASES's options as CasADi takes them, with their defaults; ``nWSR`` 0 leaves
    CasADi's own limit of working-set changes, 5 (n + m)."""

    @classmethod
    def _plugin_options(cls, settings: dict[str, Any], stages: Any) -> dict[str, Any]:
        """The options as qpOASES takes them; ``nWSR`` 0 is left out (CasADi's default)."""
        return {k: v for k, v in settings.items() if not (k == "nWSR" and v == 0)}

    def _status(self, stats: dict[str, Any]) -> tuple[Status, str]:
        unified = str(stats.get("unified_return_status", ""))
        return _UNIFIED.get(unified, Status.ERROR), str(stats.get("return_status", unified))
