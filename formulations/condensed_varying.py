r"""The condensed form of time-varying stages: the whole QP condensed anew at every step.

With a :class:`~formulations.horizon.StagePattern` each stage has its own dynamics
:math:`x_{k+1} = A_k x_k + B_k u_k + c_k`, rewritten at every step (the plant's equations
linearised along the last plan, as a real-time iteration does). The eliminated rows
then change, and with them everything :mod:`formulations.condensed` builds once: the
prediction :math:`x = S w + s_0`, every kept row with a state entry
(:math:`A_w + A_x S`) and its bounds, :math:`q_c`, and, where the states carry cost,
:math:`P_c = P_{ww} + S^\top P_{xw} + P_{wx} S + S^\top P_{xx} S`. :class:`VaryingCondensedForm`
condenses them from each step's sparse values (:mod:`formulations._condensing_varying`):
:math:`S` and :math:`s_0` by forward substitution through the eliminated rows, whose
stage-by-stage form is :math:`S_{k+1} = A_k S_k + [\dots B_k \dots]`, on the pattern of
:math:`S` that the rows' structural entries give (every row a range of the inputs);
the kept rows by :func:`formulations._condensing.condense_rows`, as the constant form
condenses its tube rows; :math:`S^\top P_{xx} S` as :math:`-E_w^\top V` with
:math:`E_x^\top V = P_{xx} S` by back substitution (for the stages,
:math:`V_k = Q_k S_k + A_k^\top V_{k+1}`), which costs the rows' nonzeros times the
inputs rather than the square of ``S``'s rows. The expansion is the constant form's, on
the step's rows.

Whether ``P`` changes is read from the patterns, not the values: it does where ``P`` has
a structural entry in a state's row (MPC's Q and terminal P). Then the form's QP says so
(:attr:`~formulations.qp.SparseQP.P_changes`) and each step's update carries the whole
``P.data`` (:attr:`~formulations.qp.QPUpdate.P_values`). LMPC's states carry no cost
(Q = R = 0): its ``P`` stays :math:`P_{ww}` and its updates carry none.

Every structural entry stays in the full pattern of the constant form: the two forms
of one QP have the same variables, rows and patterns.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from formulations._condensing_varying import (
    PredictionArrays,
    StageCostArrays,
    StageVectorArrays,
    condense_stages,
    predict,
)
from formulations.condensed import (
    CondensedForm,
    _csr_arrays,
    _int64,
    _read_only,
    _rows_of,
    stages_vary,
)
from formulations.qp import Layout, SparseQP


class VaryingCondensedForm(CondensedForm):
    """The condensed form of a QP whose eliminated rows change every step (module docs)."""

    def __init__(self, sparse: SparseQP) -> None:
        super().__init__(sparse)
        if self.qp.P_changes:
            self._update = self._update._replace(P_values=_read_only(self.qp.P.data))

    # --- built once --------------------------------------------------------------
    def _build_elimination(self) -> None:
        """The patterns of ``L``, ``E_w``, ``U`` and ``S``, and their values now."""
        A, nX = self.sparse.A, self.x_vars.size
        row, col, pos = _rows_of(A, self.e_rows)
        is_x = np.isin(col, self.x_vars)
        x_col, w_col = np.searchsorted(self.x_vars, col), np.searchsorted(self.w_vars, col)
        diag, below = is_x & (x_col == row), is_x & (x_col < row)
        if (np.any(is_x & (x_col > row)) or np.count_nonzero(diag) != nX
                or np.any(A.data[pos[diag]] != 1.0) or np.isin(pos[diag], self._changing).any()):
            raise ValueError("VaryingCondensedForm: the eliminated rows must be unit lower "
                             "triangular in the states (x_0 first, then each step's next), "
                             "their unit diagonal constant")
        self.s_cols = np.unique(w_col[~is_x])
        """The other variables' columns that the eliminated rows touch (the inputs')."""
        L = _csr(row[below], x_col[below], pos[below], nX)
        U = _csr(x_col[below], row[below], pos[below], nX)
        Ew = _csr(row[~is_x], w_col[~is_x], pos[~is_x], nX)
        Ew_s = _int64(np.searchsorted(self.s_cols, Ew[1]))
        S_lo, S_size = _prediction_ranges(L, Ew[0], Ew_s)
        S_indptr = _int64(np.concatenate([[0], np.cumsum(S_size)]))
        S_indices = _int64(np.concatenate([np.arange(a, a + n) for a, n in zip(S_lo, S_size)]))
        self._S_u = (S_indptr, S_indices, np.zeros(S_indices.size))
        """``S`` in the columns ``s_cols``: a range of them a row (:func:`_prediction_ranges`)."""
        self._L = (L[0], L[1], np.zeros(L[1].size))
        self._U = (U[0], U[1], np.zeros(U[1].size))
        self._Ew = (Ew[0], Ew[1], np.zeros(Ew[1].size))
        self._prediction = PredictionArrays(
            self._e_rows, *self._L[:2], L[2], self._L[2], U[2], self._U[2], *self._Ew[:2],
            Ew[2], self._Ew[2], Ew_s, S_indptr, S_lo, self._S_u[2], self._s0)
        predict(*self._prediction, self._A_now, self.sparse.l)
        self._nu, self._r = np.empty(nX), np.empty(nX)

    @property
    def S(self) -> np.ndarray:
        """The prediction matrix as of the last update, (states, other variables), dense."""
        indptr, indices, data = self._S_u
        S = np.zeros((self.x_vars.size, self.w_vars.size))
        S[:, self.s_cols] = sp.csr_matrix((data, indices, indptr),
                                          shape=(self.x_vars.size, self.s_cols.size)).toarray()
        return S

    def _build_cost(self) -> None:
        """``P``'s parts, whether ``P_c`` changes (the pattern's state entries), ``P_c`` now."""
        rows, cols, values = _symmetric_entries(self.sparse.P)
        x_of, w_of = _places(self.x_vars, self.sparse.n), _places(self.w_vars, self.sparse.n)
        self._P_changes = bool(np.any(x_of[rows] >= 0))
        """Whether the states carry cost, so that ``P_c`` follows ``S``."""
        full = sp.csr_matrix((values, (rows, cols)), shape=self.sparse.P.shape)
        self._P_x = _csr_arrays(full[self.x_vars])  # (nX, n): the states' rows
        Pxx, Pxw, Pww = (_part(rows, cols, values, r_of, c_of)
                         for r_of, c_of in ((x_of, x_of), (x_of, w_of), (w_of, w_of)))
        self._Pxx, self._Pxw = _csr_arrays(Pxx), _csr_arrays(Pxw)
        self._Pww = np.ascontiguousarray(Pww.toarray())
        S, Pxx_d, Pxw_d = self.S, Pxx.toarray(), Pxw.toarray()
        Pc = self._Pww + S.T @ Pxw_d + Pxw_d.T @ S + S.T @ Pxx_d @ S
        self.P_dense = np.ascontiguousarray((Pc + Pc.T) / 2)

    def _recondensed_rows(self, rows: np.ndarray, is_x: np.ndarray, changing: np.ndarray
                          ) -> np.ndarray:
        """Every kept row with a state entry: ``S`` changes at every step."""
        return np.unique(rows[is_x])

    def _build_qp(self, layout: Layout) -> SparseQP:
        """The constant form's QP, its ``P`` changing where the states carry cost."""
        qp = super()._build_qp(layout)
        n_w = self.w_vars.size
        if not np.array_equal(qp.P.indices, np.concatenate([np.arange(j + 1) for j in range(n_w)])):
            raise ValueError("VaryingCondensedForm: P must store its upper triangle column by "
                             "column")
        qp.P_changes = self._P_changes
        return qp

    def _bind(self) -> None:
        """The constant arguments of :func:`formulations._condensing_varying.condense_stages`."""
        qp, nX, ns, nW = self.qp, self.x_vars.size, self.s_cols.size, self.w_vars.size
        self._vectors = StageVectorArrays(
            self._changing, _int64(self.k_rows), _int64(self.w_vars), _int64(self.x_vars),
            _int64(self.s_cols), self._S_u[1], *self._Ax_arrays, _int64(self._Ax_pos),
            self._Ax.data, *self._Pxx, *self._Pxw, self._A_now, np.zeros(nX), self._q_x,
            qp.q, qp.l, qp.u)
        self._cost = StageCostArrays(
            self._P_changes, self._Pww, _places(self.s_cols, nW), *self._U[:2],
            np.zeros((nX, ns)), np.zeros((ns, ns)), np.zeros((ns, nW)), self.P_dense, qp.P.data)

    # --- per step ----------------------------------------------------------------
    def _write(self, q: np.ndarray, l: np.ndarray, u: np.ndarray, A_values: np.ndarray) -> None:
        """The step's stages, prediction, vectors and ``P`` (one compiled call)."""
        self.offset = condense_stages(*self._prediction, *self._vectors, *self._cost, q, l, u,
                                      A_values)


def condensed_form(sparse: SparseQP) -> CondensedForm:
    """The condensed form of ``sparse``'s sequence, condensed anew at every step if need be.

    :class:`VaryingCondensedForm` where a step rewrites the stages
    (:func:`~formulations.condensed.stages_vary`), else :class:`CondensedForm`.
    """
    return VaryingCondensedForm(sparse) if stages_vary(sparse) else CondensedForm(sparse)


def _csr(rows: np.ndarray, cols: np.ndarray, pos: np.ndarray, n_rows: int
         ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Entries as a CSR pattern: ``indptr``, ``indices`` and each entry's ``pos``, by row."""
    order = np.lexsort((cols, rows))
    indptr = np.searchsorted(rows[order], np.arange(n_rows + 1))
    return _int64(indptr), _int64(cols[order]), _int64(pos[order])


def _prediction_ranges(L: tuple[np.ndarray, ...], Ew_indptr: np.ndarray, Ew_s: np.ndarray
                       ) -> tuple[np.ndarray, np.ndarray]:
    """Each row of ``S``'s range (first column, length) in ``s_cols``, from the patterns.

    Row ``i`` covers its ``E_w`` entries and the ranges of the rows its ``L`` entries name
    (earlier ones), so that a row added into another lands inside it.
    """
    n = Ew_indptr.size - 1
    lo, hi = np.zeros(n, dtype=np.int64), np.zeros(n, dtype=np.int64)
    for i in range(n):
        own = Ew_s[Ew_indptr[i]:Ew_indptr[i + 1]]
        deps = L[1][L[0][i]:L[0][i + 1]]
        deps = deps[hi[deps] > lo[deps]]
        starts, stops = np.concatenate([own, lo[deps]]), np.concatenate([own + 1, hi[deps]])
        if starts.size:
            lo[i], hi[i] = starts.min(), stops.max()
    return lo, hi - lo


def _symmetric_entries(P_upper: sp.csc_matrix) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The symmetric ``P``'s structural entries (rows, columns, values) from its upper triangle."""
    cols = np.repeat(np.arange(P_upper.shape[1]), np.diff(P_upper.indptr))
    rows, values = P_upper.indices.astype(np.int64), P_upper.data
    off = rows != cols
    return (np.concatenate([rows, cols[off]]), np.concatenate([cols, rows[off]]),
            np.concatenate([values, values[off]]))


def _places(indices: np.ndarray, n: int) -> np.ndarray:
    """Each of ``n`` places' position among ``indices`` (-1 where none)."""
    out = np.full(n, -1, dtype=np.int64)
    out[indices] = np.arange(indices.size)
    return out


def _part(rows: np.ndarray, cols: np.ndarray, values: np.ndarray, row_of: np.ndarray,
          col_of: np.ndarray) -> sp.csr_matrix:
    """The entries whose row and column ``row_of`` and ``col_of`` place, renumbered, as CSR."""
    keep = (row_of[rows] >= 0) & (col_of[cols] >= 0)
    shape = (int(row_of.max()) + 1, int(col_of.max()) + 1)
    return sp.csr_matrix((values[keep], (row_of[rows][keep], col_of[cols][keep])), shape=shape)
