r"""ProxQP (proxsuite), sparse: a proximal augmented-Lagrangian solver with warm start.

ProxQP solves :math:`\min \tfrac12 x^\top H x + g^\top x` s.t. :math:`Ax = b`,
:math:`l \le Cx \le u`: the equality blocks become ``A``, every other row ``C`` (infinite
bounds stay infinite). ``H`` is the stored upper triangle.

Modes: ``cold`` sets up and solves from ProxQP's own initial guess (the equality-
constrained one); ``warm`` sets up and starts from the hint (primal and duals); ``hot``
keeps one workspace, ``update``\ s its values (keeping the preconditioner of the setup,
ProxQP's default, unless ``update_preconditioner`` is set: ProxQP has that setting but
its ``update`` only reads the argument, so the backend passes it on) and starts from its
own previous result (``WARM_START_WITH_PREVIOUS_RESULT``, ProxQP's way for a sequence of
close problems), not from the harness's shifted hint, unless that result was not solved:
a start from a failed result carries its error into every following solve, so after a
failure hot starts from the hint (or, without one, from ProxQP's cold guess) until a
solve succeeds again.
Measured on the first 400 QPs of the MPC lap (PIQP's hints, ``safe`` constraints), a hot
start from the hint made ProxQP about 100 times slower than its previous result (median
60 ms against 0.54 ms, p99 126 ms against 9.5 ms). A user's ``initial_guess`` setting
(``--set proxsuite.initial_guess=NAME``, a name of ``proxsuite.proxqp.InitialGuess``)
replaces these choices in every mode.

On the condensed form the same cycle runs on ``proxsuite.proxqp.dense.QP`` (dense ``H``,
``A`` and ``C``), whose ``update`` takes the dense matrices in place. Both QPs' ``update``
take ``H`` too, so on a sequence whose ``P`` changes (the condensed form of time-varying
stages) hot mode hands each step's ``H`` over with the rest, with the preconditioner of
the setup as for every other update.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
import proxsuite

from formulations.qp import QPUpdate, SparseQP, WarmStart
from formulations.split import RowStack
from qpbench.solvers.base import Backend, Capabilities, SolveResult, Status, timed
from qpbench.solvers.forms import DenseParts
from qpbench.solvers.settings import assign

proxqp = proxsuite.proxqp

_STATUS = {
    "PROXQP_SOLVED": Status.SOLVED,
    "PROXQP_MAX_ITER_REACHED": Status.MAX_ITER,
    "PROXQP_PRIMAL_INFEASIBLE": Status.PRIMAL_INFEASIBLE,
    "PROXQP_SOLVED_CLOSEST_PRIMAL_FEASIBLE": Status.PRIMAL_INFEASIBLE,
    "PROXQP_DUAL_INFEASIBLE": Status.DUAL_INFEASIBLE,
    "PROXQP_NOT_RUN": Status.ERROR,
}


class ProxsuiteBackend(Backend):
    """``proxsuite.proxqp.sparse.QP``: ``init`` once, then ``update`` and warm-started solves."""

    name: ClassVar[str] = "proxsuite"
    solver: ClassVar[str] = "proxqp"
    package: ClassVar[str] = "proxsuite"
    extra: ClassVar[str] = ""
    capabilities: ClassVar[Capabilities] = Capabilities(
        warm_primal=True, warm_dual=True, update=frozenset("qluAP"),
        forms=frozenset({"sparse", "condensed"}),
    )
    pinned: ClassVar[dict[str, Any]] = {"verbose": False, "compute_timings": True}

    @staticmethod
    def version() -> str:
        """Proxsuite's version."""
        return str(proxsuite.__version__)

    @classmethod
    def settings_object(cls) -> Any:
        """The settings of a fresh sparse QP (ProxQP validates none of them itself)."""
        return proxqp.sparse.QP(1, 0, 0).settings

    def _setup(self) -> None:
        qp = self.qp
        if not hasattr(self, "_eq_rows"):
            self._eq_rows = qp.layout.rows_of_kind("equality")
            self._in_rows = np.setdiff1d(np.arange(qp.m), self._eq_rows)
            self._A: RowStack | _DenseRows = RowStack(qp.A, [(self._eq_rows, 1.0)])
            self._C: RowStack | _DenseRows = RowStack(qp.A, [(self._in_rows, 1.0)])
            self._P: Any = qp.P  # the sparse P itself, current
            if self.form == "condensed":
                self._A, self._C = _DenseRows(qp, self._eq_rows), _DenseRows(qp, self._in_rows)
                self._parts = DenseParts(qp)
                self._P = self._parts.P
        self._refresh()
        kind = proxqp.dense if self.form == "condensed" else proxqp.sparse
        solver = kind.QP(qp.n, self._eq_rows.size, self._in_rows.size)
        assign(solver.settings, self.solver_settings)  # initial_guess by its name
        self._cold_guess = solver.settings.initial_guess
        self._rescale = bool(solver.settings.update_preconditioner)
        """Whether ``update`` re-derives the preconditioner (ProxQP's update reads no setting)."""
        self._own_guess = "initial_guess" in self.settings
        solver.init(self._P, qp.q, self._A.matrix, qp.l[self._eq_rows], self._C.matrix,
                    qp.l[self._in_rows], qp.u[self._in_rows])
        self._solver = solver
        self._start: tuple[np.ndarray, np.ndarray | None, np.ndarray | None] | None = None
        self._last_solved = False
        """Whether the last solve succeeded (hot mode then starts the next one from it)."""

    def _refresh(self) -> None:
        """The rows' matrices and, where it changes, ``H`` from the QP's current values."""
        qp = self.qp
        self._A.refresh(qp.A.data)
        self._C.refresh(qp.A.data)
        if qp.P_changes and self.form == "condensed":
            self._parts.refresh_P(qp)

    def _update(self, update: QPUpdate) -> None:
        self._refresh()
        self._solver.update(H=self._P if self.qp.P_changes else None, g=update.q,
                            A=self._A.matrix, b=update.l[self._eq_rows], C=self._C.matrix,
                            l=update.l[self._in_rows], u=update.u[self._in_rows],
                            update_preconditioner=self._rescale)
        self._start = None

    def _warm_start(self, hint: WarmStart) -> None:
        if self._from_previous:
            return  # its previous result is the better start (module docstring)
        y = None if hint.y is None else hint.y[self._eq_rows]
        z = None if hint.y is None else hint.y[self._in_rows]
        self._start = (hint.x, y, z)

    @property
    def _from_previous(self) -> bool:
        """Whether hot mode starts from the workspace's previous (solved) result."""
        return self.mode == "hot" and self._last_solved

    def _solve(self) -> SolveResult:
        solver, guess = self._solver, proxqp.InitialGuess
        if self._own_guess:
            pass  # the user's initial_guess, as set up
        elif self._from_previous:
            solver.settings.initial_guess = guess.WARM_START_WITH_PREVIOUS_RESULT
        elif self._start is not None:
            solver.settings.initial_guess = guess.WARM_START
        else:
            solver.settings.initial_guess = self._cold_guess
        if self._start is not None and solver.settings.initial_guess == guess.WARM_START:
            _, ns = timed(solver.solve, *self._start)
        else:
            _, ns = timed(solver.solve)
        self._start = None
        result, info = solver.results, solver.results.info
        status = _STATUS.get(str(info.status).split(".")[-1], Status.ERROR)
        self._last_solved = status is Status.SOLVED
        x = y = None
        if status in (Status.SOLVED, Status.MAX_ITER):
            x = np.array(result.x)
            y = np.zeros(self.qp.m)
            y[self._eq_rows] = result.y
            y[self._in_rows] = result.z
        return SolveResult(status, x, y, int(info.iter), solve_ns=ns,
                           solver_time_s=float(info.solve_time) * 1e-6, message=str(info.status))


class _DenseRows:
    """Chosen rows of a full-pattern QP's ``A`` as a dense matrix (a RowStack's dense twin)."""

    def __init__(self, qp: SparseQP, rows: np.ndarray) -> None:
        self.rows = rows
        self.matrix = np.array(DenseParts.dense_A(qp)[rows])
        self._m, self._n = qp.m, qp.n

    def refresh(self, A_data: np.ndarray) -> None:
        """Rewrite the rows from the current ``A.data``, in place."""
        self.matrix[:] = A_data.reshape(self._n, self._m).T[self.rows]
