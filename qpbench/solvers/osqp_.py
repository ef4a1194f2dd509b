"""OSQP (the paper's solver): persistent workspace with ``update`` and ``warm_start``."""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
import osqp

from formulations.qp import QPUpdate, WarmStart
from qpbench.solvers.base import (
    Backend,
    Capabilities,
    SolveResult,
    Status,
    reject_unknown,
    timed,
)

_STATUS = {
    "solved": Status.SOLVED,
    "solved inaccurate": Status.INACCURATE,
    "maximum iterations reached": Status.MAX_ITER,
    "run time limit reached": Status.TIME_LIMIT,
    "primal infeasible": Status.PRIMAL_INFEASIBLE,
    "primal infeasible inaccurate": Status.PRIMAL_INFEASIBLE,
    "dual infeasible": Status.DUAL_INFEASIBLE,
    "dual infeasible inaccurate": Status.DUAL_INFEASIBLE,
    "problem non convex": Status.NUMERICAL,
}


def _known_settings() -> set[str]:
    settings = osqp.OSQP().ext.OSQPSettings()
    return {a for a in dir(settings) if not a.startswith("_")}


class OSQPBackend(Backend):
    """OSQP with ``setup`` once, then ``update(q, l, u, Ax, Ax_idx)`` and ``warm_start``."""

    name: ClassVar[str] = "osqp"
    solver: ClassVar[str] = "osqp"
    package: ClassVar[str] = "osqp"
    extra: ClassVar[str] = ""
    capabilities: ClassVar[Capabilities] = Capabilities(
        warm_primal=True, warm_dual=True, update=frozenset("qluAP"), time_limit=True,
    )
    pinned: ClassVar[dict[str, Any]] = {"verbose": False, "adaptive_rho_interval": 25}
    """``adaptive_rho_interval = 0`` would adapt rho on measured setup time: pinned."""

    @staticmethod
    def version() -> str:
        """OSQP's version."""
        return str(osqp.__version__)

    @classmethod
    def check_settings(cls, settings: dict[str, Any]) -> None:
        """Reject settings OSQP does not have."""
        reject_unknown(cls.name, settings, _known_settings())

    def _setup(self) -> None:
        qp = self.qp
        self._solver = osqp.OSQP()
        self._solver.setup(qp.P, qp.q, qp.A, qp.l, qp.u, **self.solver_settings)

    def _update(self, update: QPUpdate) -> None:
        self._solver.update(
            q=update.q, l=update.l, u=update.u, Ax=update.A_values, Ax_idx=self.qp.A_changing
        )

    def _warm_start(self, hint: WarmStart) -> None:
        if hint.y is not None:
            self._solver.warm_start(x=hint.x, y=hint.y)
        else:
            self._solver.warm_start(x=hint.x)

    def _solve(self) -> SolveResult:
        result, ns = timed(self._solver.solve, raise_error=False)
        info = result.info
        status = _STATUS.get(str(info.status).lower(), Status.ERROR)
        ok = status in (Status.SOLVED, Status.INACCURATE, Status.MAX_ITER)
        x = np.array(result.x) if ok else None
        y = np.array(result.y) if ok else None
        return SolveResult(
            status, x, y, int(info.iter), solve_ns=ns,
            solver_time_s=float(info.solve_time), message=str(info.status),
        )
