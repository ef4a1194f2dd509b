r"""The condensed form: the states eliminated, a small dense QP in the other variables.

The sparse QP's variables are the states :math:`x = (x_0, \dots, x_N)` and the rest
:math:`w` (inputs, slacks, safe-set weights). Its ``initial`` and ``dynamics`` rows,

.. math::

    E_x x + E_w w = b, \qquad b = (x(t), C, \dots, C),

have :math:`E_x` block lower bidiagonal with identity blocks on its diagonal, so they fix
the states: :math:`x = S w + s_0` with :math:`S = -E_x^{-1} E_w` (the prediction matrix
:math:`\Gamma`, zero outside the inputs' columns) and :math:`s_0 = \Phi x(t) + c`. The model
is affine and constant, so :math:`S`, :math:`\Phi` and :math:`c` are built once (where the
stages vary, :mod:`formulations.condensed_varying` condenses everything anew per step;
:func:`stages_vary` tells the two apart). Every other row
:math:`l \le A_x x + A_w w \le u` becomes

.. math::

    l - A_x s_0 \;\le\; (A_w + A_x S)\, w \;\le\; u - A_x s_0,

and the cost :math:`\tfrac12 w^\top P_c w + q_c^\top w` + const with
:math:`P_c = P_{ww} + S^\top P_{xw} + P_{wx} S + S^\top P_{xx} S` (constant: the sparse
``P`` never changes) and :math:`q_c = q_w + S^\top q_x + (S^\top P_{xx} + P_{wx}) s_0`.

Per step only the rows whose state entries change (the tube rows) are condensed again;
entries in the other variables' columns that change (the safe set's, in the ``lambda``
columns) are copied; ``q`` and the bounds move with :math:`x(t)` (and with ``q_x``, MPC's
target). Both matrices are *dense as a full pattern*: every entry structural, ``A`` in
column order, so that its CSC ``data`` is the memory of a Fortran-ordered dense array
(:attr:`CondensedForm.A_dense`) that dense solvers take without a copy; ``P`` stores its
whole upper triangle and :attr:`CondensedForm.P_dense` is the symmetric matrix.

:meth:`CondensedForm.expand` rebuilds the states and the eliminated rows' multipliers
:math:`\nu` from the sparse problem's stationarity in the states,
:math:`E_x^\top \nu = -(P_{xx} x + P_{xw} w + q_x + A_x^\top y)`, so an answer of the
condensed problem is an answer of the sparse one, judged on it by the same rule.

No row is dropped: a state-box row can be active for some initial state (the bounds are
finite and the initial state is whatever the plant measured), so none is provably idle.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from formulations._condensing import (
    CondenseArrays,
    ExpandArrays,
    condense_rows,
    condense_vectors,
    expand_condensed,
)
from formulations.qp import Block, Layout, LayoutBuilder, QPUpdate, SparseQP, WarmStart

ELIMINATED_ROWS = ("initial", "dynamics")
"""The row blocks that fix the states (and leave the condensed problem)."""
STATES = "x"


class CondensedForm:
    """The sparse QP with its states eliminated (module docstring)."""

    name = "condensed"

    def __init__(self, sparse: SparseQP) -> None:
        self.sparse = sparse
        layout = sparse.layout
        self.x_vars = layout.var(STATES).index().ravel()
        self.w_vars = np.setdiff1d(np.arange(sparse.n), self.x_vars)
        self.e_rows = np.concatenate([layout.row(n).index().ravel() for n in ELIMINATED_ROWS])
        self.k_rows = np.setdiff1d(np.arange(sparse.m), self.e_rows)
        self.initial_rows = layout.row("initial").index().ravel()
        self._A_now = sparse.A.data.copy()
        """The sparse ``A.data`` as of the last update (its changing entries rewritten)."""
        self._changing = np.asarray(sparse.A_changing, dtype=np.int64)
        self._s0 = np.zeros(self.x_vars.size)
        self._q_x = np.zeros(self.x_vars.size)
        self._empty = np.zeros(0)
        self._e_rows = _int64(self.e_rows)
        self.offset = 0.0
        """The objective's constant at the last update: sparse = condensed + offset."""
        self._build_elimination()
        self._build_cost()
        self._build_rows()
        self.qp = self._build_qp(self._condensed_layout())
        self._bind()
        self._expand_arrays = self._bind_expand()
        self._write(sparse.q, sparse.l, sparse.u, sparse.A.data[self._changing])
        self._update = QPUpdate(*(_read_only(a) for a in (self.qp.q, self.qp.l, self.qp.u,
                                                          self._A_values)))

    # --- built once --------------------------------------------------------------
    def _build_elimination(self) -> None:
        """``S``, ``Phi`` and ``c`` from the eliminated rows; their values never change."""
        A = self.sparse.A.tocsr()
        E = A[self.e_rows]
        if stages_vary(self.sparse):
            raise ValueError("CondensedForm: the initial and dynamics rows must be constant "
                             "(VaryingCondensedForm condenses time-varying ones)")
        Ex = E[:, self.x_vars].toarray()
        Ew = E[:, self.w_vars].toarray()
        if not np.array_equal(np.diag(Ex), np.ones(Ex.shape[0])) or np.triu(Ex, 1).any():
            raise ValueError("CondensedForm: the eliminated rows must be unit lower "
                             "triangular in the states (x_0 first, then each step's next)")
        Ex_inv = np.linalg.solve(Ex, np.eye(Ex.shape[0]))
        self.S = -Ex_inv @ Ew
        self.s_cols = np.flatnonzero(np.diff(E[:, self.w_vars].tocsc().indptr))
        """The columns of ``S`` that can be nonzero (the inputs'): the others are zero."""
        self._S_u = _csr_arrays(sp.csr_matrix(self.S[:, self.s_cols]))
        """``S`` in the columns ``s_cols``, its nonzeros only (CSR): about a third of it."""
        where = np.searchsorted(self.e_rows, self.initial_rows)
        b = self.sparse.l[self.e_rows].copy()
        b[where] = 0.0
        self.Phi = np.ascontiguousarray(Ex_inv[:, where])
        self.c = Ex_inv @ b
        U = sp.csr_matrix(np.triu(Ex.T, 1))  # E_x' without its unit diagonal
        self._U = _csr_arrays(U)
        self._L = _csr_arrays(sp.csr_matrix(np.tril(Ex, -1)))  # E_x without its diagonal
        self._Ew = _csr_arrays(sp.csr_matrix(Ew))
        self._nu, self._r = np.empty(Ex.shape[0]), np.empty(Ex.shape[0])

    def _build_cost(self) -> None:
        """The constant condensed ``P`` and the maps of ``q``."""
        P = self.sparse.P_full().tocsr()
        self._P_x = _csr_arrays(P[self.x_vars])  # (nX, n): the states' rows
        Pxx = P[self.x_vars][:, self.x_vars].toarray()
        Pxw = P[self.x_vars][:, self.w_vars].toarray()
        Pww = P[self.w_vars][:, self.w_vars].toarray()
        S = self.S
        Pc = Pww + S.T @ Pxw + Pxw.T @ S + S.T @ Pxx @ S
        self.P_dense = (Pc + Pc.T) / 2
        self._Pxx = _csr_arrays(sp.csr_matrix(Pxx))
        G = S.T @ Pxx + Pxw.T  # (nW, nX): q_c's term in s0
        self._G_Phi = np.ascontiguousarray(G @ self.Phi)
        self._G_c = G @ self.c

    def _build_rows(self) -> None:
        """The kept rows' state and other parts, and which of them change per step."""
        A = self.sparse.A
        kept = _rows_of(A, self.k_rows)  # (row in kept, column, position in A.data)
        is_x = np.isin(kept[1], self.x_vars)
        x_col = np.searchsorted(self.x_vars, kept[1])
        w_col = np.searchsorted(self.w_vars, kept[1])
        m_c, n_w = self.k_rows.size, self.w_vars.size
        changing = np.isin(kept[2], self._changing)
        self._recondensed = self._recondensed_rows(kept[0], is_x, changing)
        again = np.isin(kept[0], self._recondensed)
        x_entries = is_x
        self._Ax = sp.csr_matrix((A.data[kept[2][x_entries]], (kept[0][x_entries],
                                  x_col[x_entries])), shape=(m_c, self.x_vars.size))
        self._Ax.sort_indices()
        self._Ax_pos = _csr_positions(kept[0][x_entries], x_col[x_entries], kept[2][x_entries])
        self._Ax_arrays = _csr_arrays(self._Ax)[:2]
        self.A_dense = np.zeros((m_c, n_w), order="F")
        self.A_dense[:] = self._Ax @ self.S
        w_entries = ~is_x
        self.A_dense[kept[0][w_entries], w_col[w_entries]] += A.data[kept[2][w_entries]]
        copy = w_entries & changing & ~again
        rows, cols, pos = kept[0][copy], w_col[copy], kept[2][copy]
        self._copy = (cols * m_c + rows, pos)
        """Changing entries outside the recondensed rows: flat index in the dense ``A``
        (column order) and position in the sparse ``A.data``."""
        self._copy_base = self.A_dense[rows, cols] - A.data[pos]
        """Their rows' state part (constant) at those entries."""
        self._redo = _kernel_rows(kept, again, is_x, x_col, w_col, self._recondensed)
        if np.isin(self._redo[5], self.s_cols).any():
            raise ValueError("CondensedForm: a tube row has an entry in an input's column")
        self._redo_entries = self._redo[5] * m_c + np.repeat(self._recondensed,
                                                             np.diff(self._redo[4]))

    def _recondensed_rows(self, rows: np.ndarray, is_x: np.ndarray, changing: np.ndarray
                          ) -> np.ndarray:
        """The kept rows condensed again at every step: those whose state entries change.

        ``rows``, ``is_x`` and ``changing`` describe the kept rows' entries: the row of
        each among the kept ones, whether it is a state's, whether a step rewrites it.
        """
        return np.unique(rows[is_x & changing])

    def _condensed_layout(self) -> Layout:
        """The sparse layout without the states and the eliminated rows."""
        layout, builder = self.sparse.layout, LayoutBuilder()
        for block in sorted(layout.variables.values(), key=lambda b: b.start):
            if block.name != STATES:
                builder.variable(block.name, block.steps, block.width)
        for block in sorted(layout.rows.values(), key=lambda b: b.start):
            if block.name not in ELIMINATED_ROWS:
                kind = "general" if block.kind == "bounds" and _touches(
                    self.sparse.A, block, self.x_vars) else block.kind
                builder.rows(block.name, block.steps, block.width, kind)
        return builder.build()

    def _build_qp(self, layout: Layout) -> SparseQP:
        """The condensed QP: full-pattern CSC matrices over the dense arrays."""
        m_c, n_w = self.A_dense.shape
        data = self.A_dense.reshape(-1, order="F")  # a view: A_dense is Fortran-ordered
        indptr = (np.arange(n_w + 1) * m_c).astype(np.int32)
        indices = np.tile(np.arange(m_c, dtype=np.int32), n_w)
        A = sp.csc_matrix((data, indices, indptr), shape=(m_c, n_w), copy=False)
        A.data = data  # keep the view (scipy may have checked it out as another array)
        cols = np.repeat(np.arange(n_w), np.arange(1, n_w + 1))
        rows = np.concatenate([np.arange(j + 1) for j in range(n_w)])
        P = sp.csc_matrix((self.P_dense[rows, cols], (rows, cols)), shape=(n_w, n_w))
        changing = [np.ravel(np.add.outer(self.s_cols * m_c, self._recondensed)),
                    self._redo_entries, self._copy[0]]
        A_changing = np.unique(np.concatenate(changing)).astype(np.int64)
        self._A_values = data[A_changing].copy()
        flat, pos = self._copy
        at = np.searchsorted  # each changing entry's place among the QP's A_changing
        self._rows_kernel = (
            *self._redo,
            _int64(at(A_changing, np.add.outer(self.s_cols * m_c, self._recondensed))),
            _int64(at(A_changing, self._redo_entries)), _int64(flat), _int64(pos),
            np.ascontiguousarray(self._copy_base), _int64(at(A_changing, flat)),
            *self._S_u, _int64(self.s_cols), np.zeros((self._recondensed.size, self.s_cols.size)),
        )
        """The constant arguments of :func:`formulations._condensing.condense_rows`."""
        q, l, u = np.zeros(n_w), np.zeros(m_c), np.zeros(m_c)
        return SparseQP(P, q, A, l, u, layout, A_changing)

    def _bind(self) -> None:
        """The constant arguments of the per-step kernels, once the QP is built."""
        self._vector_arrays = self._bind_vectors()

    def _bind_expand(self) -> ExpandArrays:
        """The constant arguments of :func:`formulations._condensing.expand_condensed`."""
        return ExpandArrays(
            _int64(self.w_vars), _int64(self.x_vars), *self._L, *self._Ew, self._s0, self._q_x,
            _int64(self.k_rows), self._e_rows, *self._Ax_arrays, self._Ax.data, *self._P_x,
            *self._U, self._r, self._nu)

    def _bind_vectors(self) -> CondenseArrays:
        """The constant arguments of :func:`formulations._condensing.condense_vectors`."""
        qp = self.qp
        return CondenseArrays(
            self._changing, _int64(self.initial_rows), _int64(self.k_rows),
            _int64(self.w_vars), _int64(self.x_vars), _int64(self.s_cols), self.Phi, self.c,
            self._G_Phi, self._G_c, *self._S_u, *self._Ax_arrays,
            _int64(self._Ax_pos),
            *self._Pxx, self._A_now, self._Ax.data, self._s0, self._q_x, qp.q, qp.l, qp.u)

    # --- per step ----------------------------------------------------------------
    def update(self, update: QPUpdate) -> QPUpdate:
        """Condense one step's sparse values into this form's QP (in place) and return them."""
        self._write(update.q, update.l, update.u, update.A_values)
        condense_rows(*self._rows_kernel, self._A_now, self.A_dense, self.qp.A.data,
                      self._A_values)
        return self._update

    def _write(self, q: np.ndarray, l: np.ndarray, u: np.ndarray, A_values: np.ndarray) -> None:
        """The changing sparse entries, ``q`` and the bounds condensed with ``x(t)``."""
        self.offset = condense_vectors(*self._vector_arrays, q, l, u, A_values)

    def hint(self, hint: WarmStart) -> WarmStart:
        """The hint's other variables, and its kept rows' multipliers."""
        return WarmStart(hint.x[self.w_vars], None if hint.y is None else hint.y[self.k_rows])

    def expand(self, x: np.ndarray, y: np.ndarray | None
               ) -> tuple[np.ndarray, np.ndarray | None]:
        """The sparse primal, and its multipliers with the eliminated rows' (module docs)."""
        z = np.empty(self.sparse.n)
        y_sparse = self._empty if y is None else np.empty(self.sparse.m)
        expand_condensed(*self._expand_arrays, np.ascontiguousarray(x, dtype=float),
                         self._empty if y is None else np.ascontiguousarray(y, dtype=float),
                         z, y_sparse)
        return z, None if y is None else y_sparse


def stages_vary(sparse: SparseQP) -> bool:
    """Whether a step rewrites entries of ``sparse``'s initial or dynamics rows."""
    e_rows = np.concatenate([sparse.layout.row(n).index().ravel() for n in ELIMINATED_ROWS])
    return bool(np.intersect1d(_entry_positions(sparse.A, e_rows), sparse.A_changing).size)


def _int64(a: np.ndarray) -> np.ndarray:
    """``a`` as a contiguous int64 index map, as the kernels take them."""
    return np.ascontiguousarray(a, dtype=np.int64)


def _csr_arrays(M: sp.csr_matrix) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A sorted CSR matrix's ``indptr``, ``indices`` (int64) and ``data``."""
    M.sort_indices()
    return _int64(M.indptr), _int64(M.indices), np.ascontiguousarray(M.data, dtype=float)


def _read_only(a: np.ndarray) -> np.ndarray:
    """A view of ``a`` that cannot be written through."""
    view = a.view()
    view.flags.writeable = False
    return view


def _entry_positions(A: sp.csc_matrix, rows: np.ndarray) -> np.ndarray:
    """Positions in ``A.data`` of the entries in ``rows``."""
    return np.flatnonzero(np.isin(A.indices, rows))


def _rows_of(A: sp.csc_matrix, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The entries of ``rows`` (ascending): their row among them, column and position."""
    cols = np.repeat(np.arange(A.shape[1]), np.diff(A.indptr))
    positions = np.flatnonzero(np.isin(A.indices, rows))
    return np.searchsorted(rows, A.indices[positions]), cols[positions], positions


def _csr_positions(rows: np.ndarray, cols: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """The positions in row-major (CSR) order of the entries, as a sorted CSR stores them."""
    return positions[np.lexsort((cols, rows))]


def _touches(A: sp.csc_matrix, block: Block, x_vars: np.ndarray) -> bool:
    """Whether any row of ``block`` has an entry in a state's column."""
    cols = np.repeat(np.arange(A.shape[1]), np.diff(A.indptr))
    in_block = (A.indices >= block.start) & (A.indices < block.stop)
    return bool(np.isin(cols[in_block], x_vars).any())


def _kernel_rows(
    kept: tuple[np.ndarray, np.ndarray, np.ndarray], redo: np.ndarray, is_x: np.ndarray,
    x_col: np.ndarray, w_col: np.ndarray, rows: np.ndarray,
) -> tuple[np.ndarray, ...]:
    """The leading arguments of :func:`formulations._condensing.condense_rows`.

    Per recondensed row (``rows``), its state entries (CSR-like: ``x_ptr``, ``x_cols``,
    ``x_pos``) and its other entries (``w_ptr``, ``w_cols``, ``w_pos``).
    """
    out: list[np.ndarray] = [np.ascontiguousarray(rows, dtype=np.int64)]
    for mask, col in ((redo & is_x, x_col), (redo & ~is_x, w_col)):
        r, c, p = kept[0][mask], col[mask], kept[2][mask]
        order = np.lexsort((c, r))
        counts = np.array([np.count_nonzero(r == row) for row in rows], dtype=np.int64)
        out += [np.concatenate([[0], np.cumsum(counts)]).astype(np.int64),
                np.ascontiguousarray(c[order], dtype=np.int64),
                np.ascontiguousarray(p[order], dtype=np.int64)]
    return tuple(out)
