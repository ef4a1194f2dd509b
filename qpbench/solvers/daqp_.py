r"""DAQP: a dual active-set solver for dense QPs, on the condensed form.

DAQP (``daqp.Model``) solves :math:`\min \tfrac12 x^\top H x + f^\top x` s.t.
:math:`b_l \le A x \le b_u`, where the first entries of the bounds beyond ``A``'s rows are
*simple bounds* on the first variables (``x_i`` itself, no row of ``A``), and a row's
``sense`` marks it an equality (5). The backend hands every variable a simple bound
(``+-inf`` where it has none: DAQP never activates an infinite bound), the condensed
form's general rows as the rows of ``A`` and its equality rows after them, as equalities.
Row multipliers (``info['lam']``) are positive at an upper bound, as the harness's.

The condensed ``H`` of LMPC is singular (its inputs and safe-set weights have no cost).
DAQP's dual method needs ``H`` positive definite; for a singular one its *proximal-point*
outer iterations (``eps_prox < 0``, the default: regularisation chosen automatically, only
when the factorisation finds ``H`` singular) solve a sequence of regularised QPs
:math:`\tfrac{\epsilon}2\lVert x - x_k\rVert^2` added, whose limit is an optimum of the
original QP. That is how DAQP's authors pose semidefinite problems, and the backend keeps
it: adding a fixed regularisation to ``H`` would change the problem the harness judges.
MPC's condensed ``H`` (:math:`\Gamma^\top Q \Gamma + R`) is positive definite and is
solved directly.

Modes: ``cold`` sets up and solves from DAQP's empty working set; ``warm`` sets up and
starts from the hint (its primal point and multipliers pick the starting working set);
``hot`` keeps one workspace, ``update``\ s ``f``, ``A`` and the bounds in place (and ``H``
where it changes, as in the condensed form of time-varying stages: DAQP then factorises
it afresh, as its update of ``A`` already redoes its factorisations), and starts
from the working set of its previous solve (an active-set solver's hot start: an
unchanged QP is re-solved in one iteration), not from the harness's hint. After a solve
that ends without a finite answer (infeasible, a numerical failure, or NaN or infinite
values handed back as optimal), the next one sets up a new workspace: in the closed loop
(safe form, lap 16 of 30) DAQP's hot workspace once answered NaN "optimal" in one
iteration on 112 steps in a row, until the drone left the tube, because every hot start
began from the broken factorisation.
"""

from __future__ import annotations

import types
from dataclasses import replace
from typing import Any, ClassVar

import daqp
import numpy as np

from formulations.qp import QPUpdate, WarmStart
from qpbench.solvers.base import Backend, Capabilities, SolveResult, Status, timed
from qpbench.solvers.forms import DenseParts

EQUALITY = 5
"""DAQP's ``sense`` flag of an equality row."""
_STATUS = {1: Status.SOLVED, 2: Status.SOLVED, -1: Status.PRIMAL_INFEASIBLE,
           -2: Status.NUMERICAL, -3: Status.DUAL_INFEASIBLE, -4: Status.MAX_ITER,
           -5: Status.NUMERICAL, -6: Status.ERROR, -7: Status.TIME_LIMIT}
"""DAQP's exit flags: 1 optimal, 2 soft-optimal; -1 infeasible, -2 cycling, -3 unbounded,
-4 iteration limit, -5 non-convex, -6 overdetermined initial active set, -7 time limit."""


class DAQPBackend(Backend):
    """``daqp.Model``: ``setup`` once, then ``update`` and a hot-started ``solve``."""

    name: ClassVar[str] = "daqp"
    solver: ClassVar[str] = "daqp"
    package: ClassVar[str] = "daqp"
    extra: ClassVar[str] = "all"
    capabilities: ClassVar[Capabilities] = Capabilities(
        sparse=False, warm_primal=True, warm_dual=True, update=frozenset("qluAP"),
        forms=frozenset({"condensed"}),
    )
    pinned: ClassVar[dict[str, Any]] = {"time_limit": 0.0, "eps_prox": -1e-6}
    """No wall-clock limit (results must not depend on the machine's speed); proximal
    iterations chosen automatically for a singular ``H`` (DAQP's default, pinned)."""

    @staticmethod
    def version() -> str:
        """DAQP's version (the distribution's: the module has none)."""
        from importlib.metadata import version

        return version("daqp")

    @classmethod
    def settings_object(cls) -> Any:
        """DAQP's settings, as attributes (its ``Model.settings`` is a dict)."""
        return types.SimpleNamespace(**daqp.Model().settings)

    @property
    def takes_hint(self) -> bool:
        """Only in ``warm`` mode.

        ``hot`` starts from its own last working set (module docs), so the harness makes it
        no hint (the shifted plan is still made after a failed solve).
        """
        return self.mode == "warm"

    def _setup(self) -> None:
        if not hasattr(self, "_parts"):
            self._bind()
        self._refresh()
        self._model = daqp.Model()
        self._model.settings = dict(self.solver_settings)
        self._start: WarmStart | None = None
        self._set_up = False

    def _bind(self) -> None:
        """DAQP's arrays, made once: the rows stacked as it takes them, and their maps.

        Its ``A`` is the condensed form's general rows, then its equalities; its bounds are
        every variable's simple bound, then those rows'. A step rewrites only the rows it
        changes, straight from the condensed ``A``, and the bounds.
        """
        p = self._parts = DenseParts(self.qp)
        n, g = self.qp.n, p.general.size
        self._sense = np.zeros(n + g + p.eq.size, dtype=np.int32)
        self._sense[n + g:] = EQUALITY
        self._rows = np.concatenate([p.general, p.eq])
        self._A = np.ascontiguousarray(DenseParts.dense_A(self.qp)[self._rows])
        self._changing = p.changing_among(self._rows)  # DAQP's rows a step changes, and A's
        size = n + g + p.eq.size
        self._upper, self._lower = np.full(size, np.inf), np.full(size, -np.inf)
        self._f = np.zeros(n)

    def _refresh(self) -> None:
        """The QP's current values in DAQP's arrays, in place."""
        qp, p, n = self.qp, self._parts, self.qp.n
        local, rows = self._changing
        self._A[local] = DenseParts.dense_A(qp)[rows]
        self._upper[p.box_vars] = qp.u[p.box]
        self._lower[p.box_vars] = qp.l[p.box]
        np.take(qp.u, self._rows, out=self._upper[n:])
        np.take(qp.l, self._rows, out=self._lower[n:])
        g = n + p.general.size
        self._upper[g:] = self._lower[g:]  # the equalities' right-hand side, b = l
        self._f[:] = qp.q
        if p.P_changes:
            p.refresh_P(qp)

    def _update(self, update: QPUpdate) -> None:
        self._refresh()
        H = self._parts.P.T if self.qp.P_changes else None  # symmetric: C order, no copy
        self._model.update(H=H, f=self._f, A=self._A, bupper=self._upper, blower=self._lower)

    def _warm_start(self, hint: WarmStart) -> None:
        if self.mode == "warm":
            self._start = hint  # hot mode starts from its own working set (module docs)

    def _first_setup(self) -> None:
        """DAQP sets up with the data and the starting point together."""
        start = self._start
        primal = None if start is None else np.array(start.x)
        dual = None if start is None or start.y is None else self._stacked(start.y)
        self._model.setup(self._parts.P, self._f, self._A, self._upper, self._lower,
                          self._sense, primal_start=primal, dual_start=dual)
        self._set_up = True

    def _stacked(self, y: np.ndarray) -> np.ndarray:
        """Row multipliers of the QP in DAQP's order (bounds by variable, rows, equalities)."""
        p = self._parts
        box = np.zeros(self.qp.n)
        box[p.box_vars] = y[p.box]
        return np.concatenate([box, y[p.general], y[p.eq]])

    def solve(self, update: QPUpdate, hint: WarmStart | None) -> SolveResult:
        """The base cycle, with DAQP's own setup (made with the start) counted as setup."""
        self._setup_ns = 0
        result = super().solve(update, hint)
        return replace(result, setup_ns=result.setup_ns + self._setup_ns)

    def _solve(self) -> SolveResult:
        if not self._set_up:
            _, self._setup_ns = timed(self._first_setup)
        (x, _, flag, info), ns = timed(self._model.solve)
        status = _STATUS.get(int(flag), Status.ERROR)
        x_out = y = None
        if status in (Status.SOLVED, Status.MAX_ITER):
            x_out = np.array(x, dtype=float)
            lam = np.asarray(info["lam"], dtype=float)
            p, n = self._parts, self.qp.n
            g = p.general.size
            y = p.duals(lam[n + g:], lam[n:n + g], lam[:n], self.qp.m)
        finite = x_out is not None and y is not None \
            and bool(np.isfinite(x_out).all() and np.isfinite(y).all())
        if status in (Status.NUMERICAL, Status.ERROR) or not finite:
            self._ready = False  # a broken factorisation stays broken: set up afresh next step
        return SolveResult(status, x_out, y, int(info["iterations"]), solve_ns=ns,
                           solver_time_s=float(info["solve_time"]), message=f"exitflag {flag}")
