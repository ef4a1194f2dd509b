"""Index maps from the canonical form to split forms, computed once per pattern.

Many solvers want equality rows, general inequality rows and variable bounds apart:
PIQP (``A x = b``, ``h_l <= G x <= h_u``, ``x_l <= x <= x_u``) and qpsolvers
(``G x <= h``, ``A x = b``, ``lb <= x <= ub``). :class:`Split` finds which canonical rows
go where from the row blocks' kinds, builds the sub-matrices' fixed patterns, and maps
each step's values into them with array indexing only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from formulations.qp import SparseQP


class RowStack:
    """Chosen rows of ``A``, stacked part after part with a sign per part, as one CSC matrix.

    The pattern is fixed when built; :meth:`refresh` rewrites the values from the current
    ``A.data`` with one gather. A row may appear in several parts (a double-sided row as
    ``A z <= u`` and ``-A z <= -l``, say).
    """

    def __init__(self, A: sp.csc_matrix, parts: list[tuple[np.ndarray, float]]) -> None:
        m, n = A.shape
        col_of_entry = np.repeat(np.arange(n), np.diff(A.indptr))
        rows, cols, positions, signs, offset = [], [], [], [], 0
        for part_rows, sign in parts:
            new_index = np.full(m, -1, dtype=np.int64)
            new_index[part_rows] = offset + np.arange(part_rows.size)
            kept = np.flatnonzero(new_index[A.indices] >= 0)
            rows.append(new_index[A.indices[kept]])
            cols.append(col_of_entry[kept])
            positions.append(kept)
            signs.append(np.full(kept.size, float(sign)))
            offset += part_rows.size
        r, c = np.concatenate(rows), np.concatenate(cols)
        order = np.lexsort((r, c))
        self._positions = np.concatenate(positions)[order]
        self._signs = np.concatenate(signs)[order]
        indptr = np.searchsorted(c[order], np.arange(n + 1)).astype(np.int32)
        self.matrix = sp.csc_matrix(
            (self._signs * A.data[self._positions], r[order].astype(np.int32), indptr),
            shape=(offset, n),
        )
        self.positions = self._positions
        """Where each stored entry comes from in ``A.data``."""

    def refresh(self, A_data: np.ndarray) -> None:
        """Rewrite the values from the current ``A.data``, in place."""
        np.multiply(self._signs, A_data[self._positions], out=self.matrix.data)


def _row_subset(A: sp.csc_matrix, rows: np.ndarray) -> tuple[sp.csc_matrix, np.ndarray]:
    """The rows ``rows`` (ascending) of ``A`` as CSC, and its data's positions in ``A.data``."""
    stack = RowStack(A, [(rows, 1.0)])
    return stack.matrix, stack.positions


@dataclass(frozen=True)
class SplitQP:
    """One step's problem in split form (fresh arrays; matrices share the fixed patterns)."""

    P: sp.csc_matrix
    q: np.ndarray
    A_eq: sp.csc_matrix
    b: np.ndarray
    G: sp.csc_matrix
    h_l: np.ndarray
    h_u: np.ndarray
    x_l: np.ndarray
    x_u: np.ndarray


class Split:
    r"""Canonical rows sorted into equalities, general inequalities and variable bounds.

    With ``boxes=False`` the ``bounds`` rows count as general rows (for a solver that
    would turn variable bounds into rows anyway, infinite ones included). With
    ``equal_bounds=True`` a ``bounds`` or general row whose bounds are equal now is an
    equality row (as the stage-wise form poses the initial state, a fixed variable, and
    LMPC's :math:`\mathbf 1^\top\lambda = 1`): an interior-point method takes it as an
    equality, where equal bounds leave it no interior. :meth:`same_fixed` tells a step
    whose rows so taken are no longer equalities.
    """

    def __init__(self, qp: SparseQP, boxes: bool = True, equal_bounds: bool = False) -> None:
        layout, A = qp.layout, qp.A
        self.eq_rows = layout.rows_of_kind("equality")
        self.fixed_rows = np.zeros(0, dtype=np.intp)
        if boxes:
            self.box_rows = layout.rows_of_kind("bounds")
            self.general_rows = layout.rows_of_kind("general")
            if equal_bounds:
                self.box_rows, fixed_box = _take_equal(qp, self.box_rows)
                self.general_rows, fixed_general = _take_equal(qp, self.general_rows)
                self.fixed_rows = np.union1d(fixed_box, fixed_general)
                self.eq_rows = np.union1d(self.eq_rows, self.fixed_rows)
        else:
            self.box_rows = np.zeros(0, dtype=np.intp)
            self.general_rows = np.setdiff1d(np.arange(qp.m), self.eq_rows)
        self.n = qp.n
        self._eq, self._eq_pos = _row_subset(A, self.eq_rows)
        self._G, self._G_pos = _row_subset(A, self.general_rows)
        box, box_pos = _row_subset(A, self.box_rows)
        coo = box.tocoo()
        if coo.nnz != self.box_rows.size or np.any(A.data[box_pos] != 1.0):
            raise ValueError("Split: every 'bounds' row must be one identity entry")
        var = np.empty(self.box_rows.size, dtype=np.int64)
        var[coo.row] = coo.col
        if np.unique(var).size != var.size:
            raise ValueError("Split: a variable has two 'bounds' rows")
        self.box_vars = var

    def same_fixed(self, qp: SparseQP) -> bool:
        """Whether every ``bounds`` row taken as an equality still has equal bounds."""
        rows = self.fixed_rows
        return bool(np.array_equal(qp.l[rows], qp.u[rows]))

    def split(self, qp: SparseQP) -> SplitQP:
        """The current values of ``qp`` in split form, in fresh arrays."""
        x_l, x_u = np.full(self.n, -np.inf), np.full(self.n, np.inf)
        out = SplitQP(
            qp.P, qp.q.copy(), self._eq.copy(), np.zeros(self.eq_rows.size), self._G.copy(),
            np.zeros(self.general_rows.size), np.zeros(self.general_rows.size), x_l, x_u,
        )
        self.refresh(qp, out)
        return out

    def refresh(self, qp: SparseQP, out: SplitQP) -> None:
        """Write the current values of ``qp`` into an earlier split, in place."""
        out.q[:] = qp.q
        out.A_eq.data[:] = qp.A.data[self._eq_pos]
        out.b[:] = qp.l[self.eq_rows]
        out.G.data[:] = qp.A.data[self._G_pos]
        out.h_l[:] = qp.l[self.general_rows]
        out.h_u[:] = qp.u[self.general_rows]
        out.x_l[self.box_vars] = qp.l[self.box_rows]
        out.x_u[self.box_vars] = qp.u[self.box_rows]

    def duals_to_canonical(
        self, y_eq: np.ndarray, z_general: np.ndarray, z_box: np.ndarray, m: int
    ) -> np.ndarray:
        """Canonical row multipliers from split ones (same sign convention: + at upper)."""
        y = np.zeros(m)
        y[self.eq_rows] = y_eq
        y[self.general_rows] = z_general
        y[self.box_rows] = z_box[self.box_vars]
        return y


def _take_equal(qp: SparseQP, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``rows`` apart: those whose bounds differ now, and those whose bounds are equal."""
    equal = qp.l[rows] == qp.u[rows]
    return rows[~equal], rows[equal]


@dataclass(frozen=True)
class QpsolversProblem:
    """qpsolvers' form: ``min 1/2 x'Px + q'x  s.t.  Gx <= h, Ax = b, lb <= x <= ub``."""

    P: sp.csc_matrix
    q: np.ndarray
    G: sp.csc_matrix
    h: np.ndarray
    A: sp.csc_matrix
    b: np.ndarray
    lb: np.ndarray | None
    ub: np.ndarray | None


def to_qpsolvers(split: Split, qp: SparseQP) -> tuple[QpsolversProblem, np.ndarray, np.ndarray]:
    """Qpsolvers' form of ``qp``; also which general rows became the upper and lower parts.

    ``G`` stacks the general rows with a finite upper bound, then the negated rows with a
    finite lower bound. Without variable bounds in the split, ``lb`` and ``ub`` are None.
    """
    s = split.split(qp)
    up, lo = np.flatnonzero(np.isfinite(s.h_u)), np.flatnonzero(np.isfinite(s.h_l))
    G = sp.vstack([s.G[up], -s.G[lo]], format="csc")
    h = np.concatenate([s.h_u[up], -s.h_l[lo]])
    P = qp.P_full()
    lb, ub = (s.x_l, s.x_u) if split.box_rows.size else (None, None)
    return QpsolversProblem(P, s.q, G, h, s.A_eq, s.b, lb, ub), up, lo
