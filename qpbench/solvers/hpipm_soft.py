r"""Exact-penalty slacks as HPIPM's own soft constraints, where that poses the same QP.

The ``safe`` form softens each tube pair with one slack :math:`\eta \ge 0` of linear cost
:math:`\rho\eta` in two one-sided rows,

.. math::

    f^\top z + c\,\eta \ge l, \qquad f^\top z - c\,\eta \le u, \qquad \eta \ge 0 .

HPIPM softens a two-sided row with a slack per side, :math:`l - s_l \le f^\top z \le u +
s_u`, :math:`s_l, s_u \ge 0`, of cost :math:`z_l s_l + z_u s_u`. With :math:`z_l = z_u =
\rho / c` the two are the same QP wherever :math:`l \le u` (a tube that is not empty):
at most one side can be violated, so an optimum has :math:`c\eta = s_l + s_u`, the same
:math:`z` and the same objective. :class:`SoftView` finds such slacks in a stage-wise QP
by their structure and values (a stage input with no quadratic cost, in one bound row
:math:`\eta \ge 0` and in two general rows of its stage with coefficients :math:`\pm c`
whose other entries are equal), and poses the QP without them: the slack's column, its
bound row and the second row of its pair gone, the pair one two-sided row that HPIPM
softens (``idxs``). It refreshes that QP's values from the full one at each step (and
refuses a step where the pair's rows part or the tube is empty), and expands an answer
back: :math:`\eta = (s_l + s_u)/c`, the pair's multipliers :math:`-\lambda_{lg}` and
:math:`\lambda_{ug}`, and the bound row's from the slack's stationarity.

The ``paper`` form's slack is not of this kind: one free :math:`\eta` shared by both
pairs of a step, of quadratic cost, which HPIPM's per-row slacks cannot pose.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from formulations.stagewise import Stages, StagewiseQP, stage_layout
from qpbench.errors import Unsupported


@dataclass(frozen=True)
class Slack:
    """One exact-penalty slack: its column, its rows, its coefficient ``c``."""

    column: int
    bound: int
    lower: int
    """The row ``f'z + c eta >= l``."""
    upper: int
    """The row ``f'z - c eta <= u``."""
    c: float
    stage: int


class SoftView:
    """The stage-wise QP without its exact-penalty slacks, and the maps both ways."""

    def __init__(self, qp: StagewiseQP) -> None:
        if qp.stages is None:
            raise Unsupported("hpipm needs the stage-wise form's dimensions")
        self.slacks = _find(qp)
        if not self.slacks:
            raise Unsupported("hpipm: soft needs exact-penalty slacks (the safe form's); the "
                              "paper form's one free quadratic slack shared by both pairs of "
                              "a step is no per-row soft constraint of HPIPM's")
        self._build(qp)

    def _build(self, qp: StagewiseQP) -> None:
        s = self.slacks
        drop_cols = np.array([x.column for x in s])
        drop_rows = np.array([x.bound for x in s] + [max(x.lower, x.upper) for x in s])
        self.cols = np.setdiff1d(np.arange(qp.n), drop_cols)
        self.rows = np.setdiff1d(np.arange(qp.m), drop_rows)
        new_row = np.full(qp.m, -1)
        new_row[self.rows] = np.arange(self.rows.size)
        new_col = np.full(qp.n, -1)
        new_col[self.cols] = np.arange(self.cols.size)
        self.merged = np.array([new_row[min(x.lower, x.upper)] for x in s])
        self._l_from, self._u_from = self.rows.copy(), self.rows.copy()
        self._l_from[self.merged] = [x.lower for x in s]
        self._u_from[self.merged] = [x.upper for x in s]
        A, self._A_from = _submatrix(qp.A, self.rows, self.cols)
        P, self._P_from = _submatrix(qp.P, self.cols, self.cols)
        stages = qp.stages
        assert stages is not None
        self.stage = np.array([x.stage for x in s])
        per_stage = np.bincount(self.stage, minlength=stages.N + 1)
        self.ns = per_stage.tolist()
        """Each stage's soft constraints (HPIPM's ``ns``)."""
        self.stages = Stages(stages.nx, tuple(np.subtract(stages.nu, per_stage).tolist()),
                             tuple(np.subtract(stages.ng, per_stage).tolist()))
        bound_rows = self.rows[self.rows >= stages.m]
        self.qp = StagewiseQP(P, qp.q[self.cols], A, qp.l[self._l_from], qp.u[self._u_from],
                              stage_layout(self.stages, bound_rows.size),
                              _changing(qp.A_changing, self._A_from), stages=self.stages,
                              bounded=new_col[qp.bounded[bound_rows - stages.m]])
        self._pair = _pair_positions(qp, s)
        self._column = np.array([x.column for x in s])
        self._c = np.array([x.c for x in s])
        self._lower = np.array([x.lower for x in s])
        self._upper = np.array([x.upper for x in s])
        self._bound = np.array([x.bound for x in s])
        self._bound_coef = np.array([_entry(qp.A, x.bound, x.column) for x in s])

    def soft_rows(self, general_first: list[int], nb: list[int]) -> list[np.ndarray]:
        """Each stage's ``idxs``: its softened rows among its ``[bu, bx, g]`` constraints.

        Also sets :attr:`rank`, each slack's place in its stage's ``idxs`` (and so in
        HPIPM's per-stage ``ls``, ``us``).
        """
        out = []
        self.rank = np.zeros(len(self.slacks), dtype=np.intp)
        for k, (first, bounds) in enumerate(zip(general_first, nb)):
            mine = np.flatnonzero(self.stage == k)
            local = self.merged[mine] - first
            order = np.argsort(local)
            self.rank[mine[order]] = np.arange(mine.size)
            out.append((local[order] + bounds).astype(np.int32))
        return out

    def costs(self, qp: StagewiseQP) -> np.ndarray:
        """``z_l = z_u`` of each slack: its linear cost over its coefficient."""
        return qp.q[self._column] / self._c

    def refresh(self, qp: StagewiseQP) -> None:
        """The view's values from ``qp``'s, refused where the slacks' posing does not hold."""
        first, second = self._pair
        if not np.array_equal(qp.A.data[first], qp.A.data[second]):
            raise Unsupported("hpipm: a tube pair's two rows differ in this step: HPIPM's soft "
                              "constraints do not pose it")
        if np.any(qp.l[self._lower] > qp.u[self._upper]):
            raise Unsupported("hpipm: an empty tube in this step (l > u): HPIPM's soft "
                              "constraints do not pose it")
        if np.any(qp.l[self._bound] != 0) or np.any(qp.q[self._column] < 0):
            raise Unsupported("hpipm: a slack's bound or cost is no longer an exact penalty's")
        view = self.qp
        np.take(qp.A.data, self._A_from, out=view.A.data)
        np.take(qp.P.data, self._P_from, out=view.P.data)
        np.take(qp.q, self.cols, out=view.q)
        np.take(qp.l, self._l_from, out=view.l)
        np.take(qp.u, self._u_from, out=view.u)

    def restrict(self, x: np.ndarray, y: np.ndarray | None
                 ) -> tuple[np.ndarray, np.ndarray | None]:
        """A full QP's point in the view's terms (a pair's multipliers summed)."""
        if y is None:
            return x[self.cols], None
        yv = y[self.rows].copy()
        yv[self.merged] = y[self._lower] + y[self._upper]
        return x[self.cols], yv

    def expand(self, qp: StagewiseQP, x: np.ndarray, y: np.ndarray, slack: np.ndarray,
               lam_lg: np.ndarray, lam_ug: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        r"""The full QP's answer from the view's and HPIPM's slacks and pair multipliers.

        ``slack`` is HPIPM's :math:`s_l + s_u` per slack, ``lam_lg`` and ``lam_ug`` its pair
        row's multipliers; the bound row's multiplier follows from the slack's stationarity
        :math:`q_\eta + c\,y_{lower} - c\,y_{upper} + b\,y_{bound} = 0`.
        """
        full_x = np.zeros(qp.n)
        full_x[self.cols] = x
        full_x[self._column] = slack / self._c
        full_y = np.zeros(qp.m)
        full_y[self.rows] = y
        full_y[self._lower] = -lam_lg
        full_y[self._upper] = lam_ug
        q = qp.q[self._column]
        full_y[self._bound] = -(q - self._c * lam_lg - self._c * lam_ug) / self._bound_coef
        return full_x, full_y


def _find(qp: StagewiseQP) -> list[Slack]:
    """The exact-penalty slacks of ``qp`` (module docstring), in column order."""
    stages = qp.stages
    assert stages is not None
    if qp.P_changes:
        return []  # a slack's cost could become quadratic
    A = qp.A
    P_full = qp.P_full()
    changing = np.zeros(A.nnz, dtype=bool)
    changing[qp.A_changing] = True
    bound_of = {int(v): stages.m + i for i, v in enumerate(qp.bounded)}
    starts = np.concatenate([[0], np.cumsum(np.add(stages.nx, stages.nu))])
    general = _general_rows(stages)
    found = []
    for k in range(stages.N + 1):
        for j in range(int(starts[k] + stages.nx[k]), int(starts[k + 1])):
            rows = A.indices[A.indptr[j]:A.indptr[j + 1]]
            values = A.data[A.indptr[j]:A.indptr[j + 1]]
            if (j not in bound_of or P_full[:, j].count_nonzero() or rows.size != 3
                    or changing[A.indptr[j]:A.indptr[j + 1]].any()):
                continue
            slack = _slack(qp, j, k, rows, values, bound_of[j], general[k])
            if slack is not None:
                found.append(slack)
    rows = [r for x in found for r in (x.lower, x.upper)]
    shared = {r for r in rows if rows.count(r) > 1}
    return [x for x in found if x.lower not in shared and x.upper not in shared]


def _slack(qp: StagewiseQP, j: int, k: int, rows: np.ndarray, values: np.ndarray,
           bound: int, general: range) -> Slack | None:
    """Column ``j`` as an exact-penalty slack of stage ``k``, or None where it is not one."""
    inside = [(int(r), float(v)) for r, v in zip(rows, values) if r != bound]
    if len(inside) != 2 or not all(r in general for r, _ in inside):
        return None
    (r1, c1), (r2, c2) = sorted(inside, key=lambda rv: -rv[1])
    l, u = qp.l, qp.u
    if not (c1 > 0 and c2 == -c1 and np.isposinf(u[r1]) and np.isneginf(l[r2])
            and np.isfinite(l[r1]) and np.isfinite(u[r2]) and l[r1] <= u[r2]):
        return None
    if qp.l[bound] != 0 or not np.isposinf(qp.u[bound]) or qp.q[j] < 0:
        return None
    row1, row2 = qp.A.getrow(r1), qp.A.getrow(r2)
    row1.sort_indices()
    row2.sort_indices()
    rest1, rest2 = row1.indices != j, row2.indices != j
    if not (np.array_equal(row1.indices[rest1], row2.indices[rest2])
            and np.array_equal(row1.data[rest1], row2.data[rest2])):
        return None
    return Slack(j, bound, r1, r2, c1, k)


def _general_rows(stages: Stages) -> list[range]:
    """Each stage's general rows (after its gap rows)."""
    out, row = [], 0
    for k in range(stages.N + 1):
        row += stages.nx[k + 1] if k < stages.N else 0
        out.append(range(row, row + stages.ng[k]))
        row += stages.ng[k]
    return out


def _submatrix(M: sp.csc_matrix, rows: np.ndarray, cols: np.ndarray
               ) -> tuple[sp.csc_matrix, np.ndarray]:
    """``M[rows][:, cols]`` with every structural entry, and where each lives in ``M.data``."""
    tagged = sp.csc_matrix((np.arange(1, M.nnz + 1, dtype=float), M.indices, M.indptr),
                           shape=M.shape)
    sub = tagged[rows][:, cols].tocsc()
    sub.sort_indices()
    at = sub.data.astype(np.intp) - 1
    sub.data = M.data[at]
    return sub, at


def _changing(A_changing: np.ndarray, A_from: np.ndarray) -> np.ndarray:
    """The view's changing ``A.data`` positions: those fed from a changing entry."""
    return np.flatnonzero(np.isin(A_from, A_changing))


def _pair_positions(qp: StagewiseQP, slacks: list[Slack]) -> tuple[np.ndarray, np.ndarray]:
    """``A.data`` positions of each pair's entries off its slack: the first row's, the second's.

    In column order, so that the two align (their patterns are equal off the slack).
    """
    A = qp.A
    cols = np.repeat(np.arange(qp.n), np.diff(A.indptr))
    first = [np.flatnonzero((A.indices == s.lower) & (cols != s.column)) for s in slacks]
    second = [np.flatnonzero((A.indices == s.upper) & (cols != s.column)) for s in slacks]
    return np.concatenate(first), np.concatenate(second)


def _entry(A: sp.csc_matrix, row: int, col: int) -> float:
    column = slice(A.indptr[col], A.indptr[col + 1])
    return float(A.data[column][A.indices[column] == row][0])
