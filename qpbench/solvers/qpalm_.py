r"""QPALM: a proximal augmented-Lagrangian solver with a persistent workspace.

QPALM solves :math:`\min \tfrac12 x^\top Q x + q^\top x` s.t.
:math:`b_{min} \le A x \le b_{max}`, the canonical form itself: the sparse QP's ``P``
(upper triangle, which is all QPALM reads), ``A``, ``l`` and ``u`` go in as they are. Its
multipliers are positive at an upper bound, as the harness's.

A workspace is set up once (``qpalm.Solver``) and takes each step's values in place:
``update_q``, ``update_bounds`` and ``update_Q_A`` (the values of the fixed patterns, in
pattern order; ``A``'s whole ``data`` with the step's changing entries written in). Hot
and warm start from the harness's hint (``warm_start(x, y)``); cold from QPALM's own zero
start. No time limit is set (its default, 1e20 s): results must not depend on the machine.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
import qpalm

from formulations.qp import QPUpdate, WarmStart
from qpbench.solvers.base import Backend, Capabilities, SolveResult, Status, timed
from qpbench.solvers.settings import assign, captured_output, reason_of, tiny_qp

_STATUS = {
    "solved": Status.SOLVED,
    "dual terminated": Status.INACCURATE,
    "maximum iterations reached": Status.MAX_ITER,
    "time limit exceeded": Status.TIME_LIMIT,
    "primal infeasible": Status.PRIMAL_INFEASIBLE,
    "dual infeasible": Status.DUAL_INFEASIBLE,
    "user cancelled": Status.ERROR,
    "unsolved": Status.ERROR,
    "error": Status.ERROR,
}
"""QPALM's ``info.status`` texts; ``dual terminated`` stops at ``dual_objective_limit``."""
_WITH_SOLUTION = (Status.SOLVED, Status.INACCURATE, Status.MAX_ITER, Status.TIME_LIMIT)


class QPALMBackend(Backend):
    """``qpalm.Solver``: set up once, then ``update_*`` in place and ``warm_start``."""

    name: ClassVar[str] = "qpalm"
    solver: ClassVar[str] = "qpalm"
    package: ClassVar[str] = "qpalm"
    extra: ClassVar[str] = "all"
    capabilities: ClassVar[Capabilities] = Capabilities(
        warm_primal=True, warm_dual=True, update=frozenset("qluAP"), time_limit=True,
    )
    pinned: ClassVar[dict[str, Any]] = {"verbose": 0}
    """QPALM prints a table per solve by default."""

    @staticmethod
    def version() -> str:
        """QPALM's version."""
        return str(qpalm.__version__)

    @classmethod
    def settings_object(cls) -> Any:
        """QPALM's ``Settings`` with its defaults."""
        return qpalm.Settings()

    @classmethod
    def rejects(cls, settings: dict[str, Any]) -> str | None:
        """QPALM's ``validate_settings`` when a solver is built: its reason, or None."""
        with captured_output() as said:
            try:
                obj = qpalm.Settings()
                assign(obj, {"verbose": 0, **settings})
                cls._solver_of(*tiny_qp(), obj)
            except Exception as exc:  # the solver's judgement, whatever it raises
                failure: Exception | None = exc
            else:
                failure = None
        if failure is None:
            return None
        printed = [line for line in said.text.splitlines() if "validate_settings" in line]
        return printed[0].split(":", 1)[-1].strip() if printed else reason_of(failure)

    @staticmethod
    def _solver_of(P: Any, q: np.ndarray, A: Any, l: np.ndarray, u: np.ndarray,
                   settings: Any) -> Any:
        data = qpalm.Data(P.shape[0], A.shape[0])
        data.Q, data.q, data.A, data.bmin, data.bmax = P, q, A, l, u
        return qpalm.Solver(data, settings)

    def _setup(self) -> None:
        qp = self.qp
        settings = qpalm.Settings()
        assign(settings, self.solver_settings)
        self._A = qp.A.data.copy()
        self._solver = self._solver_of(qp.P, qp.q, qp.A, qp.l, qp.u, settings)

    def _update(self, update: QPUpdate) -> None:
        self._solver.update_q(update.q)
        self._solver.update_bounds(update.l, update.u)
        if update.A_values.size or update.P_values is not None:
            self._A[self.qp.A_changing] = update.A_values
            P = self.qp.P.data if update.P_values is None else update.P_values
            self._solver.update_Q_A(P, self._A)

    def _warm_start(self, hint: WarmStart) -> None:
        self._solver.warm_start(hint.x, hint.y)

    def _solve(self) -> SolveResult:
        _, ns = timed(self._solver.solve)
        info = self._solver.info
        status = _STATUS.get(str(info.status), Status.ERROR)
        x = y = None
        if status in _WITH_SOLUTION:
            x = np.array(self._solver.solution.x)
            y = np.array(self._solver.solution.y)
        return SolveResult(status, x, y, int(info.iter), solve_ns=ns,
                           solver_time_s=float(info.solve_time), message=str(info.status))
