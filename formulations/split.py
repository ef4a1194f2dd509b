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


def _row_subset(A: sp.csc_matrix, rows: np.ndarray) -> tuple[sp.csc_matrix, np.ndarray]:
    """The rows ``rows`` (ascending) of ``A`` as CSC, and its data's positions in ``A.data``."""
    new_index = np.full(A.shape[0], -1, dtype=np.int64)
    new_index[rows] = np.arange(rows.size)
    keep = new_index[A.indices] >= 0
    positions = np.flatnonzero(keep)
    col_of_entry = np.repeat(np.arange(A.shape[1]), np.diff(A.indptr))
    indptr = np.searchsorted(col_of_entry[keep], np.arange(A.shape[1] + 1)).astype(np.int32)
    sub = sp.csc_matrix(
        (A.data[positions].copy(), new_index[A.indices[keep]].astype(np.int32), indptr),
        shape=(rows.size, A.shape[1]),
    )
    return sub, positions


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
    """Canonical rows sorted into equalities, general inequalities and variable bounds."""

    def __init__(self, qp: SparseQP) -> None:
        layout, A = qp.layout, qp.A
        self.eq_rows = layout.rows_of_kind("equality")
        self.box_rows = layout.rows_of_kind("bounds")
        self.general_rows = layout.rows_of_kind("general")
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


@dataclass(frozen=True)
class QpsolversProblem:
    """qpsolvers' form: ``min 1/2 x'Px + q'x  s.t.  Gx <= h, Ax = b, lb <= x <= ub``."""

    P: sp.csc_matrix
    q: np.ndarray
    G: sp.csc_matrix
    h: np.ndarray
    A: sp.csc_matrix
    b: np.ndarray
    lb: np.ndarray
    ub: np.ndarray


def to_qpsolvers(split: Split, qp: SparseQP) -> tuple[QpsolversProblem, np.ndarray, np.ndarray]:
    """Qpsolvers' form of ``qp``; also which general rows became the upper and lower parts.

    ``G`` stacks the general rows with a finite upper bound, then the negated rows with a
    finite lower bound.
    """
    s = split.split(qp)
    up, lo = np.flatnonzero(np.isfinite(s.h_u)), np.flatnonzero(np.isfinite(s.h_l))
    G = sp.vstack([s.G[up], -s.G[lo]], format="csc")
    h = np.concatenate([s.h_u[up], -s.h_l[lo]])
    P = qp.P_full()
    return QpsolversProblem(P, s.q, G, h, s.A_eq, s.b, s.x_l, s.x_u), up, lo
