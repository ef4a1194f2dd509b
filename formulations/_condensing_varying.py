r"""Compiled per-step kernels of the condensed form of time-varying stages.

:mod:`formulations.condensed_varying` condenses the whole QP anew at every step; these
kernels do the parts that change with the stages: the prediction :math:`x = S w + s_0`
by forward substitution through the eliminated rows, the condensed vectors, and the
condensed ``P`` where the states carry cost. The kept rows' matrix is
:func:`formulations._condensing.condense_rows`, as in the constant form.

The conventions are those of :mod:`formulations._kernels`: index maps computed once by
the form, constant arguments first from named bundles (:class:`PredictionArrays`,
:class:`StageVectorArrays`, :class:`StageCostArrays`), the step's values last, outputs
allocated by the caller. A matrix whose rows are *ranges* (``*_indptr`` and ``*_lo``) is
CSR whose row ``i`` holds the columns ``lo[i] .. lo[i] + indptr[i+1] - indptr[i] - 1``,
every one structural: the prediction matrix's rows are such ranges of the inputs
(stage by stage), so a row of it is added into another at an offset, without a search.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from formulations._condensing import csr_row_dot, shift_rows


class PredictionArrays(NamedTuple):
    """The eliminated rows' maps and values, the leading arguments of :func:`predict`.

    Row ``i`` of the eliminated rows fixes state ``i``: its unit diagonal, ``L`` (its other
    state entries, CSR), ``E_w`` (its entries in the other variables, CSR over them, and
    ``Ew_s`` each entry's column among ``S``'s). ``U`` is ``L`` transposed (CSR), for the
    multipliers. ``*_pos`` are the entries' positions in the sparse ``A.data``.
    """

    e_rows: np.ndarray
    L_indptr: np.ndarray
    L_indices: np.ndarray
    L_pos: np.ndarray
    L_data: np.ndarray
    U_pos: np.ndarray
    U_data: np.ndarray
    Ew_indptr: np.ndarray
    Ew_indices: np.ndarray
    Ew_pos: np.ndarray
    Ew_data: np.ndarray
    Ew_s: np.ndarray
    S_indptr: np.ndarray
    S_lo: np.ndarray
    S_data: np.ndarray
    s0: np.ndarray


@njit(cache=True)
def _gather(source: np.ndarray, at: np.ndarray, out: np.ndarray) -> None:  # pragma: no cover
    """``out = source[at]``."""
    for i in range(at.size):
        out[i] = source[at[i]]


@njit(cache=True)
def _add_row_of(indptr: np.ndarray, lo: np.ndarray, data: np.ndarray, j: int,
                out_indptr: np.ndarray, out_lo: np.ndarray, out: np.ndarray, i: int,
                factor: float) -> None:  # pragma: no cover - compiled
    """Row ``i`` of the range matrix ``out`` += ``factor`` times row ``j`` of ``data``.

    Row ``j``'s range lies inside row ``i``'s; ``out`` may be ``data`` itself.
    """
    start, offset = indptr[j], out_indptr[i] + lo[j] - out_lo[i]
    for f in range(indptr[j + 1] - start):
        out[offset + f] += factor * data[start + f]


@njit(cache=True)
def predict(
    e_rows: np.ndarray, L_indptr: np.ndarray, L_indices: np.ndarray, L_pos: np.ndarray,
    L_data: np.ndarray, U_pos: np.ndarray, U_data: np.ndarray, Ew_indptr: np.ndarray,
    Ew_indices: np.ndarray, Ew_pos: np.ndarray, Ew_data: np.ndarray, Ew_s: np.ndarray,
    S_indptr: np.ndarray, S_lo: np.ndarray, S_data: np.ndarray, s0: np.ndarray,
    A_now: np.ndarray, l: np.ndarray,
) -> None:  # pragma: no cover - compiled
    r"""The step's eliminated rows from ``A_now``, and :math:`S` and :math:`s_0` through them.

    :math:`E_x x + E_w w = b` (``b`` the rows' ``l``: :math:`x(t)`, then each stage's
    :math:`c_k`) with :math:`E_x` unit lower triangular gives :math:`x = S w + s_0`,
    :math:`S = -E_x^{-1} E_w`, :math:`s_0 = E_x^{-1} b`, row by row by forward
    substitution: row ``i`` of ``S`` is :math:`-E_{w,i}` minus ``L``'s entries times the
    rows before it. For the stages' dynamics that is
    :math:`S_{k+1} = A_k S_k + [\dots B_k \dots]`, at the cost of the rows' nonzeros.
    """
    _gather(A_now, L_pos, L_data)
    _gather(A_now, U_pos, U_data)
    _gather(A_now, Ew_pos, Ew_data)
    for i in range(s0.size):
        S_data[S_indptr[i]:S_indptr[i + 1]] = 0.0
        for e in range(Ew_indptr[i], Ew_indptr[i + 1]):
            S_data[S_indptr[i] + Ew_s[e] - S_lo[i]] -= Ew_data[e]
        value = l[e_rows[i]]
        for e in range(L_indptr[i], L_indptr[i + 1]):
            j, v = L_indices[e], L_data[e]
            value -= v * s0[j]
            if v != 0.0:
                _add_row_of(S_indptr, S_lo, S_data, j, S_indptr, S_lo, S_data, i, -v)
        s0[i] = value


class StageVectorArrays(NamedTuple):
    """The form's maps and arrays of the vectors, leading :func:`condense_stages`'s own.

    ``Ax`` is the kept rows' state part (CSR, gathered from ``A_now`` at ``Ax_pos``);
    ``Pxx`` and ``Pxw`` are ``P``'s state rows (CSR); ``S_indices`` are the range matrix
    ``S``'s columns (among ``s_cols``); ``g`` is a work vector of the states.
    """

    changing: np.ndarray
    k_rows: np.ndarray
    w_vars: np.ndarray
    x_vars: np.ndarray
    s_cols: np.ndarray
    S_indices: np.ndarray
    Ax_indptr: np.ndarray
    Ax_indices: np.ndarray
    Ax_pos: np.ndarray
    Ax_data: np.ndarray
    Pxx_indptr: np.ndarray
    Pxx_indices: np.ndarray
    Pxx_data: np.ndarray
    Pxw_indptr: np.ndarray
    Pxw_indices: np.ndarray
    Pxw_data: np.ndarray
    A_now: np.ndarray
    g: np.ndarray
    q_x: np.ndarray
    q_c: np.ndarray
    l_c: np.ndarray
    u_c: np.ndarray


@njit(cache=True)
def _condensed_vectors(
    k_rows: np.ndarray, w_vars: np.ndarray, x_vars: np.ndarray, s_cols: np.ndarray,
    S_indptr: np.ndarray, S_indices: np.ndarray, S_data: np.ndarray, s0: np.ndarray,
    Ax_indptr: np.ndarray, Ax_indices: np.ndarray, Ax_data: np.ndarray,
    Pxx_indptr: np.ndarray, Pxx_indices: np.ndarray, Pxx_data: np.ndarray,
    Pxw_indptr: np.ndarray, Pxw_indices: np.ndarray, Pxw_data: np.ndarray, g: np.ndarray,
    q_x: np.ndarray, q_c: np.ndarray, l_c: np.ndarray, u_c: np.ndarray, q: np.ndarray,
    l: np.ndarray, u: np.ndarray,
) -> float:  # pragma: no cover - compiled
    r"""The bounds, :math:`q_c` and the objective's constant, from the step's :math:`s_0`.

    :math:`l - A_x s_0 \le A_c w \le u - A_x s_0`;
    :math:`q_c = q_w + S^\top g + P_{wx} s_0` with :math:`g = P_{xx} s_0 + q_x` (rows
    where ``g`` is zero skipped, as all of LMPC's are); the constant
    :math:`\tfrac12 s_0^\top P_{xx} s_0 + q_x^\top s_0`.
    """
    shift_rows(k_rows, Ax_indptr, Ax_indices, Ax_data, s0, l, u, l_c, u_c)
    for i in range(w_vars.size):
        q_c[i] = q[w_vars[i]]
    offset = 0.0
    for i in range(x_vars.size):
        q_x[i] = q[x_vars[i]]
        quad = csr_row_dot(Pxx_indptr, Pxx_indices, Pxx_data, s0, i)
        offset += s0[i] * (0.5 * quad + q_x[i])
        g[i] = quad + q_x[i]
        if g[i] != 0.0:
            for f in range(S_indptr[i], S_indptr[i + 1]):
                q_c[s_cols[S_indices[f]]] += S_data[f] * g[i]
        for e in range(Pxw_indptr[i], Pxw_indptr[i + 1]):
            q_c[Pxw_indices[e]] += Pxw_data[e] * s0[i]
    return offset


class StageCostArrays(NamedTuple):
    r"""The condensed ``P``'s maps and buffers, ending :func:`condense_stages`'s leading ones.

    ``changes`` is False where the states carry no cost (LMPC's): then ``P`` stays
    :math:`P_{ww}` and nothing here is computed. ``Pww`` is dense; ``U_indptr`` and
    ``U_indices`` are the pattern of ``U`` (:class:`PredictionArrays`); ``V`` (states by
    ``s_cols``), ``Z`` (``s_cols`` square) and ``Y`` (``s_cols`` by the other variables) are
    buffers; ``s_index`` is each other variable's place among ``s_cols`` (-1: none).
    ``P_dense`` is the symmetric result, ``P_data`` its upper triangle, column by column
    (the full pattern's ``P.data``).
    """

    changes: bool
    Pww: np.ndarray
    s_index: np.ndarray
    U_indptr: np.ndarray
    U_indices: np.ndarray
    V: np.ndarray
    Z: np.ndarray
    Y: np.ndarray
    P_dense: np.ndarray
    P_data: np.ndarray


@njit(cache=True)
def _state_cost(
    S_indptr: np.ndarray, S_lo: np.ndarray, S_data: np.ndarray, Pxx_indptr: np.ndarray,
    Pxx_indices: np.ndarray, Pxx_data: np.ndarray, U_indptr: np.ndarray,
    U_indices: np.ndarray, U_data: np.ndarray, Ew_indptr: np.ndarray, Ew_data: np.ndarray,
    Ew_s: np.ndarray, V: np.ndarray, Z: np.ndarray,
) -> None:  # pragma: no cover - compiled
    r""":math:`Z = S^\top P_{xx} S = -E_w^\top V` with :math:`E_x^\top V = P_{xx} S`.

    ``V`` by back substitution, row by row from the last: row ``i`` of :math:`P_{xx} S`,
    less ``U``'s entries times the rows after it. For the stages' dynamics that is the
    backward recursion :math:`V_k = Q_k S_k + A_k^\top V_{k+1}`, and :math:`E_w` holds only
    the stages' :math:`B_k`: :math:`Z` costs the rows' nonzeros times the inputs, not the
    square of ``S``'s rows.
    """
    V[:] = 0.0
    for i in range(S_lo.size - 1, -1, -1):
        for e in range(Pxx_indptr[i], Pxx_indptr[i + 1]):
            j, weight = Pxx_indices[e], Pxx_data[e]
            start, lo = S_indptr[j], S_lo[j]
            for f in range(S_indptr[j + 1] - start):
                V[i, lo + f] += weight * S_data[start + f]
        for e in range(U_indptr[i], U_indptr[i + 1]):
            if U_data[e] != 0.0:
                _axpy(-U_data[e], V[U_indices[e]], V[i])
    Z[:] = 0.0
    for i in range(S_lo.size):
        for e in range(Ew_indptr[i], Ew_indptr[i + 1]):
            if Ew_data[e] != 0.0:
                _axpy(-Ew_data[e], V[i], Z[Ew_s[e]])


@njit(cache=True)
def _axpy(a: float, x: np.ndarray, y: np.ndarray) -> None:  # pragma: no cover - compiled
    """``y += a x``."""
    for k in range(y.size):
        y[k] += a * x[k]


@njit(cache=True)
def _cross_products(
    S_indptr: np.ndarray, S_lo: np.ndarray, S_data: np.ndarray, Pxw_indptr: np.ndarray,
    Pxw_indices: np.ndarray, Pxw_data: np.ndarray, Y: np.ndarray,
) -> None:  # pragma: no cover - compiled
    r""":math:`Y = S^\top P_{xw}` (nothing where the states and the others share no cost)."""
    Y[:] = 0.0
    for i in range(S_lo.size):
        for e in range(Pxw_indptr[i], Pxw_indptr[i + 1]):
            c, v = Pxw_indices[e], Pxw_data[e]
            for f in range(S_indptr[i], S_indptr[i + 1]):
                Y[S_lo[i] + f - S_indptr[i], c] += S_data[f] * v


@njit(cache=True)
def _assemble_P(s_cols: np.ndarray, Pww: np.ndarray, s_index: np.ndarray, Z: np.ndarray,
                Y: np.ndarray, P_dense: np.ndarray, P_data: np.ndarray
                ) -> None:  # pragma: no cover - compiled
    r""":math:`P_c = P_{ww} + Z + Y + Y^\top` in the rows and columns ``s_cols``.

    The rest is :math:`P_{ww}`, written at build; into ``P_dense`` and its upper triangle
    ``P_data``.
    """
    for a in range(s_cols.size):
        r = s_cols[a]
        for c in range(Pww.shape[1]):
            value = Pww[r, c] + Y[a, c]
            b = s_index[c]
            if b >= 0:
                value += Z[min(a, b), max(a, b)] + Y[b, r]
            P_dense[r, c] = value
            P_dense[c, r] = value
            lo, hi = min(r, c), max(r, c)
            P_data[hi * (hi + 1) // 2 + lo] = value


@njit(cache=True)
def condense_stages(
    e_rows: np.ndarray, L_indptr: np.ndarray, L_indices: np.ndarray, L_pos: np.ndarray,
    L_data: np.ndarray, U_pos: np.ndarray, U_data: np.ndarray, Ew_indptr: np.ndarray,
    Ew_indices: np.ndarray, Ew_pos: np.ndarray, Ew_data: np.ndarray, Ew_s: np.ndarray,
    S_indptr: np.ndarray, S_lo: np.ndarray, S_data: np.ndarray, s0: np.ndarray,
    changing: np.ndarray, k_rows: np.ndarray, w_vars: np.ndarray, x_vars: np.ndarray,
    s_cols: np.ndarray, S_indices: np.ndarray, Ax_indptr: np.ndarray, Ax_indices: np.ndarray,
    Ax_pos: np.ndarray, Ax_data: np.ndarray, Pxx_indptr: np.ndarray, Pxx_indices: np.ndarray,
    Pxx_data: np.ndarray, Pxw_indptr: np.ndarray, Pxw_indices: np.ndarray,
    Pxw_data: np.ndarray, A_now: np.ndarray, g: np.ndarray, q_x: np.ndarray, q_c: np.ndarray,
    l_c: np.ndarray, u_c: np.ndarray, changes: bool, Pww: np.ndarray, s_index: np.ndarray,
    U_indptr: np.ndarray, U_indices: np.ndarray, V: np.ndarray, Z: np.ndarray, Y: np.ndarray,
    P_dense: np.ndarray, P_data: np.ndarray, q: np.ndarray, l: np.ndarray, u: np.ndarray,
    A_values: np.ndarray,
) -> float:  # pragma: no cover - compiled
    r"""One step condensed from the sparse values, but the kept rows' matrix; returns the constant.

    The changing sparse entries into ``A_now``, the kept rows' state part gathered from
    it; :func:`predict`; the vectors (:func:`_condensed_vectors`); and, where the states
    carry cost, :math:`P_c = P_{ww} + S^\top P_{xw} + P_{wx} S + S^\top P_{xx} S`.
    """
    for i in range(changing.size):
        A_now[changing[i]] = A_values[i]
    _gather(A_now, Ax_pos, Ax_data)
    predict(e_rows, L_indptr, L_indices, L_pos, L_data, U_pos, U_data, Ew_indptr, Ew_indices,
            Ew_pos, Ew_data, Ew_s, S_indptr, S_lo, S_data, s0, A_now, l)
    offset = _condensed_vectors(
        k_rows, w_vars, x_vars, s_cols, S_indptr, S_indices, S_data, s0, Ax_indptr,
        Ax_indices, Ax_data, Pxx_indptr, Pxx_indices, Pxx_data, Pxw_indptr, Pxw_indices,
        Pxw_data, g, q_x, q_c, l_c, u_c, q, l, u)
    if changes:
        _state_cost(S_indptr, S_lo, S_data, Pxx_indptr, Pxx_indices, Pxx_data, U_indptr,
                    U_indices, U_data, Ew_indptr, Ew_data, Ew_s, V, Z)
        _cross_products(S_indptr, S_lo, S_data, Pxw_indptr, Pxw_indices, Pxw_data, Y)
        _assemble_P(s_cols, Pww, s_index, Z, Y, P_dense, P_data)
    return offset
