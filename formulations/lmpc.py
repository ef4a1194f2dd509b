r"""LMPC with a sampled safe set, eqs. (2)-(5) of the paper.

.. math::

    \min \; \text{slack cost}(\eta) + \text{terminal cost}(\mu)
    + \frac{(Q_{SS} - b)^\top \lambda}{c}
    \quad \text{s.t.} \quad x_N = X_{SS}^\top \lambda + \mu,\;
    \lambda \ge 0,\; \mathbf 1^\top\lambda = 1,

with the horizon's dynamics, boxes and soft track rows, and Q = R = 0 as in the paper.
The terminal slack is quadratic (the paper), L1 or Huber (:mod:`formulations.terminal`). The
cost-to-go is written in units of ``cost_unit`` (c) and, when ``relative_cost``, relative
to the window's smallest (b); otherwise b = 0 and, with c = 1, it is :math:`Q_{SS}` as the
paper has it. Since :math:`\mathbf 1^\top\lambda = 1`, the shift by b adds the constant
-b/c to every feasible point's objective and the division by c scales the cost-to-go
term, so the minimiser is that of the problem whose other weights are c times these.
The caller says what a step of lap time is worth in these units (``step_cost``), so that a
judge of an answer can state its suboptimality in steps.
Per step the safe set ``X_SS`` (K points) rewrites the terminal rows' ``A`` entries and
its cost-to-go rewrites ``q``. With Q = R = 0 the minimiser is not unique.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import scipy.sparse as sp

from formulations._kernels import LMPCWriteArrays, write_lmpc
from formulations.horizon import Horizon
from formulations.qp import LayoutBuilder, PatternBuilder, QPUpdate
from formulations.receding import RecedingQP
from formulations.terminal import Terminal, TerminalSlack


class SafeSetTables(NamedTuple):
    """A whole lap's safe-set points and track rows, checked once, read in windows per step.

    Built by :meth:`LMPCFormulation.tables`; :meth:`LMPCFormulation.update_window` takes a
    step's K points and N track rows from them by offset, without copying.
    """

    states: np.ndarray
    """(L, nx) safe-set points."""
    cost_to_go: np.ndarray
    """(L,) their cost-to-go."""
    normals: np.ndarray
    """(T, 2, 3) track hyperplanes."""
    lower: np.ndarray
    """(T, 2) their lower bounds."""
    upper: np.ndarray
    """(T, 2) their upper bounds."""


class LMPCFormulation(RecedingQP):
    """Eq. (2): the terminal state in the convex hull of K safe-set points, plus slack."""

    def __init__(
        self, horizon: Horizon, K: int, terminal: TerminalSlack, cost_unit: float = 1.0,
        relative_cost: bool = False, *, step_cost: float | None = None,
    ) -> None:
        nx = horizon.model.nx
        if K < 1:
            raise ValueError(f"LMPCFormulation.K must be at least 1, got {K}")
        if not (np.isfinite(cost_unit) and cost_unit > 0):
            raise ValueError(f"LMPCFormulation.cost_unit must be finite and > 0, got {cost_unit}")
        self.K, self.cost_unit, self.relative_cost = K, float(cost_unit), bool(relative_cost)
        self.terminal_slack = Terminal(terminal, nx)
        super().__init__(horizon, step_cost=step_cost)
        self._safe_set_pos = np.ascontiguousarray(self._positions["safe_set"])  # (K, nx)
        self._write_arrays = LMPCWriteArrays(
            **horizon.maps._asdict(), **self._qp_arrays,
            safe_set_pos=self._safe_set_pos, lambda_vars=self.lam.index()[0],
            cost_unit=self.cost_unit, relative=self.relative_cost,
        )
        """The constant arguments of :func:`formulations._kernels.write_lmpc`."""

    def _add_blocks(self, layout: LayoutBuilder) -> None:
        nx = self.horizon.model.nx
        self.terminal_slack.add_variables(layout)
        self.lam = layout.variable("lambda", 1, self.K)
        self.terminal = layout.rows("terminal", 1, nx, "equality")
        self.simplex = layout.rows("simplex", 1, 1, "equality")
        self.lambda_box = layout.rows("lambda_box", 1, self.K, "bounds")
        self.terminal_slack.add_rows(layout)

    def _add_entries(self, pattern: PatternBuilder) -> None:
        rows = self.terminal.index()[0]
        lam = self.lam.index()[0]
        pattern.add("terminal_x", rows, self.horizon.x.index()[-1], 1.0)
        self.terminal_slack.add_entries(pattern, rows)
        pattern.add("safe_set", rows[None, :], lam[:, None], 0.0)  # (K, nx): -X_SS
        pattern.add("simplex", self.simplex.index()[0], lam, 1.0)
        pattern.add("lambda_box", self.lambda_box.index()[0], lam, 1.0)

    def _changing_groups(self) -> list[str]:
        return [*self.horizon.changing_groups(), "safe_set"]

    def _constant_bounds(self, l: np.ndarray, u: np.ndarray) -> None:
        self.terminal.view(l)[:] = 0.0
        self.terminal.view(u)[:] = 0.0
        self.simplex.view(l)[:] = 1.0
        self.simplex.view(u)[:] = 1.0
        self.lambda_box.view(l)[:] = 0.0
        self.lambda_box.view(u)[:] = np.inf
        self.terminal_slack.constant_bounds(l, u)

    def _cost(self, q: np.ndarray) -> sp.csc_matrix:
        diag = np.zeros(self.layout.n)
        self.terminal_slack.cost(diag, q)
        self.horizon.slack_cost(diag, q)
        return self._diagonal_P(diag, [])

    def update(
        self, x0: np.ndarray, safe_set: np.ndarray, cost_to_go: np.ndarray,
        normals: np.ndarray, lower: np.ndarray, upper: np.ndarray,
    ) -> QPUpdate:
        """Write one step: the state, the safe set (K, nx), its cost-to-go and the track."""
        nx = self.horizon.model.nx
        if safe_set.shape != (self.K, nx) or cost_to_go.shape != (self.K,):
            raise ValueError(f"safe set must be {(self.K, nx)} with cost {(self.K,)}, "
                             f"got {safe_set.shape} and {cost_to_go.shape}")
        self.horizon.check_step(x0, normals, lower, upper)
        tables = SafeSetTables(safe_set, cost_to_go, normals, lower, upper)
        return self.update_window(x0, tables, 0, 0)

    def tables(
        self, states: np.ndarray, cost_to_go: np.ndarray, normals: np.ndarray,
        lower: np.ndarray, upper: np.ndarray,
    ) -> SafeSetTables:
        """Check a lap's tables once, for :meth:`update_window` to read at every step."""
        t = SafeSetTables(*(np.ascontiguousarray(a, dtype=float)
                            for a in (states, cost_to_go, normals, lower, upper)))
        nx, L, T = self.horizon.model.nx, len(t.states), len(t.normals)
        if (t.states.shape != (L, nx) or t.cost_to_go.shape != (L,) or L < self.K
                or t.normals.shape != (T, 2, 3) or t.lower.shape != (T, 2)
                or t.upper.shape != (T, 2) or T < self.horizon.N):
            raise ValueError(
                f"safe-set tables must be states (L, {nx}) and cost (L,) with L >= K = "
                f"{self.K}, normals (T, 2, 3) and bounds (T, 2) with T >= N = "
                f"{self.horizon.N}; got {t.states.shape}, {t.cost_to_go.shape}, "
                f"{t.normals.shape}, {t.lower.shape} and {t.upper.shape}")
        return t

    def update_window(
        self, x0: np.ndarray, tables: SafeSetTables, first: int, track_first: int
    ) -> QPUpdate:
        """Write one step from a lap's tables (:meth:`tables`).

        The state, the K points from ``first`` with their cost, and the N track rows from
        ``track_first``.
        """
        if (x0.shape != (self.horizon.model.nx,)
                or not 0 <= first <= len(tables.states) - self.K
                or not 0 <= track_first <= len(tables.normals) - self.horizon.N):
            raise ValueError(
                f"x0 must be ({self.horizon.model.nx},) and the windows inside the tables: "
                f"got {x0.shape}, K = {self.K} points from {first} of "
                f"{len(tables.states)}, N = {self.horizon.N} rows from {track_first} of "
                f"{len(tables.normals)}")
        t = tables
        write_lmpc(*self._write_arrays, x0, t.normals, t.lower, t.upper, track_first, t.states,
                   t.cost_to_go, first)
        return self._update

    def _simplex(self) -> np.ndarray:
        """Lambda: it moves with the safe set (``advance`` places) and is renormalised."""
        return self.lam.index()[0]
