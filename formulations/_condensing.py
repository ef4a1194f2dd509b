r"""Compiled per-step kernels of the condensed form (:mod:`formulations.condensed`).

Kept apart from :mod:`formulations._kernels` (the sparse formulations' writes and shift)
so that each module stays one idea; the conventions are the same: index maps computed
once by the form, constant arguments first (from :class:`CondenseArrays` where there are
many), the step's values last, outputs allocated by the caller.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit


@njit(cache=True)
def condense_rows(
    rows: np.ndarray, x_ptr: np.ndarray, x_cols: np.ndarray, x_pos: np.ndarray,
    w_ptr: np.ndarray, w_cols: np.ndarray, w_pos: np.ndarray, rows_at: np.ndarray,
    w_at: np.ndarray, copy_flat: np.ndarray, copy_pos: np.ndarray, copy_base: np.ndarray,
    copy_at: np.ndarray, S_indptr: np.ndarray, S_indices: np.ndarray, S_data: np.ndarray,
    s_cols: np.ndarray, buf: np.ndarray, A_data: np.ndarray, A_dense: np.ndarray,
    A_flat: np.ndarray, A_values: np.ndarray,
) -> None:  # pragma: no cover - compiled
    r"""One step's changing entries of the condensed ``A``, into it and into ``A_values``.

    Row ``rows[i]`` is condensed again, :math:`A_w + A_x S`: its state entries
    ``x_ptr[i]:x_ptr[i+1]`` (rows ``x_cols`` of ``S``, values ``A_data[x_pos]``) times
    the prediction matrix ``S`` (CSR over the columns ``s_cols``, its nonzeros only), plus
    its other entries (columns ``w_cols``, values ``A_data[w_pos]``), which lie outside
    ``s_cols``. The rows are summed into ``buf`` (rows by ``s_cols``) and written column by
    column, so that the Fortran-ordered ``A_dense`` is written along its memory. Then the
    other changing entries (``copy_flat`` in the flat ``A_flat``, the same memory) are
    their constant part ``copy_base`` plus the sparse value at ``copy_pos``. Every value
    written lands in ``A_values`` too, at ``rows_at`` (``s_cols`` by rows), ``w_at`` and
    ``copy_at``: the QP's values at its ``A_changing``. :mod:`formulations.condensed`
    builds the maps.
    """
    buf[:] = 0.0
    for i in range(rows.size):
        for e in range(x_ptr[i], x_ptr[i + 1]):
            v = A_data[x_pos[e]]
            k = x_cols[e]
            for f in range(S_indptr[k], S_indptr[k + 1]):
                buf[i, S_indices[f]] += v * S_data[f]
    for j in range(s_cols.size):
        c = s_cols[j]
        for i in range(rows.size):
            A_dense[rows[i], c] = buf[i, j]
            A_values[rows_at[j, i]] = buf[i, j]
    for i in range(rows.size):
        for e in range(w_ptr[i], w_ptr[i + 1]):
            value = A_data[w_pos[e]]
            A_dense[rows[i], w_cols[e]] = value
            A_values[w_at[e]] = value
    for e in range(copy_flat.size):
        value = copy_base[e] + A_data[copy_pos[e]]
        A_flat[copy_flat[e]] = value
        A_values[copy_at[e]] = value


class CondenseArrays(NamedTuple):
    """The condensed form's maps, the leading arguments of :func:`condense_vectors`."""

    changing: np.ndarray
    initial_rows: np.ndarray
    k_rows: np.ndarray
    w_vars: np.ndarray
    x_vars: np.ndarray
    s_cols: np.ndarray
    Phi: np.ndarray
    c: np.ndarray
    G_Phi: np.ndarray
    G_c: np.ndarray
    S_indptr: np.ndarray
    S_indices: np.ndarray
    S_data: np.ndarray
    Ax_indptr: np.ndarray
    Ax_indices: np.ndarray
    Ax_pos: np.ndarray
    Pxx_indptr: np.ndarray
    Pxx_indices: np.ndarray
    Pxx_data: np.ndarray
    A_now: np.ndarray
    Ax_data: np.ndarray
    s0: np.ndarray
    q_x: np.ndarray
    q_c: np.ndarray
    l_c: np.ndarray
    u_c: np.ndarray


@njit(cache=True)
def _mat_rows_at(M: np.ndarray, v: np.ndarray, at: np.ndarray, out: np.ndarray,
                 offset: np.ndarray) -> None:  # pragma: no cover - compiled
    """``out = offset + M @ v[at]`` for a small dense ``M``."""
    for i in range(out.size):
        value = offset[i]
        for j in range(at.size):
            value += M[i, j] * v[at[j]]
        out[i] = value


@njit(cache=True)
def csr_row_dot(indptr: np.ndarray, indices: np.ndarray, data: np.ndarray, v: np.ndarray,
               i: int) -> float:  # pragma: no cover - compiled
    """Row ``i`` of a CSR matrix times ``v``."""
    value = 0.0
    for e in range(indptr[i], indptr[i + 1]):
        value += data[e] * v[indices[e]]
    return value


@njit(cache=True)
def shift_rows(k_rows: np.ndarray, Ax_indptr: np.ndarray, Ax_indices: np.ndarray,
               Ax_data: np.ndarray, s0: np.ndarray, l: np.ndarray, u: np.ndarray,
               l_c: np.ndarray, u_c: np.ndarray) -> None:  # pragma: no cover - compiled
    r"""The kept rows' bounds less :math:`l - A_x s_0`, :math:`u - A_x s_0`."""
    for r in range(k_rows.size):
        shift = csr_row_dot(Ax_indptr, Ax_indices, Ax_data, s0, r)
        l_c[r] = l[k_rows[r]] - shift
        u_c[r] = u[k_rows[r]] - shift


@njit(cache=True)
def condense_vectors(
    changing: np.ndarray, initial_rows: np.ndarray, k_rows: np.ndarray, w_vars: np.ndarray,
    x_vars: np.ndarray, s_cols: np.ndarray, Phi: np.ndarray, c: np.ndarray,
    G_Phi: np.ndarray, G_c: np.ndarray, S_indptr: np.ndarray, S_indices: np.ndarray,
    S_data: np.ndarray, Ax_indptr: np.ndarray,
    Ax_indices: np.ndarray, Ax_pos: np.ndarray, Pxx_indptr: np.ndarray,
    Pxx_indices: np.ndarray, Pxx_data: np.ndarray, A_now: np.ndarray, Ax_data: np.ndarray,
    s0: np.ndarray, q_x: np.ndarray, q_c: np.ndarray, l_c: np.ndarray, u_c: np.ndarray,
    q: np.ndarray, l: np.ndarray, u: np.ndarray, A_values: np.ndarray,
) -> float:  # pragma: no cover - compiled
    r"""One step's condensed vectors from the sparse ones; returns the objective's constant.

    The changing sparse entries into ``A_now``; the kept rows' state part ``Ax_data``
    (CSR, gathered from ``A_now``); :math:`s_0 = \Phi x(t) + c`; the bounds moved by
    :math:`A_x s_0` (infinite ones stay so);
    :math:`q_c = q_w + G\Phi x(t) + Gc + S^\top q_x` (``S`` CSR over ``s_cols``, skipped
    where ``q_x`` is zero, as LMPC's is);
    and :math:`\tfrac12 s_0^\top P_{xx} s_0 + q_x^\top s_0`. :mod:`formulations.condensed`.
    """
    for i in range(changing.size):
        A_now[changing[i]] = A_values[i]
    for i in range(Ax_pos.size):
        Ax_data[i] = A_now[Ax_pos[i]]
    _mat_rows_at(Phi, l, initial_rows, s0, c)
    for i in range(x_vars.size):
        q_x[i] = q[x_vars[i]]
    shift_rows(k_rows, Ax_indptr, Ax_indices, Ax_data, s0, l, u, l_c, u_c)
    _mat_rows_at(G_Phi, l, initial_rows, q_c, G_c)
    for i in range(w_vars.size):
        q_c[i] += q[w_vars[i]]
    for i in range(x_vars.size):
        if q_x[i] != 0.0:
            for f in range(S_indptr[i], S_indptr[i + 1]):
                q_c[s_cols[S_indices[f]]] += S_data[f] * q_x[i]
    offset = 0.0
    for i in range(s0.size):
        quad = csr_row_dot(Pxx_indptr, Pxx_indices, Pxx_data, s0, i)
        offset += s0[i] * (0.5 * quad + q_x[i])
    return offset


class ExpandArrays(NamedTuple):
    """The condensed form's maps and arrays, the leading arguments of :func:`expand_condensed`."""

    w_vars: np.ndarray
    x_vars: np.ndarray
    L_indptr: np.ndarray
    L_indices: np.ndarray
    L_data: np.ndarray
    Ew_indptr: np.ndarray
    Ew_indices: np.ndarray
    Ew_data: np.ndarray
    s0: np.ndarray
    q_x: np.ndarray
    k_rows: np.ndarray
    e_rows: np.ndarray
    Ax_indptr: np.ndarray
    Ax_indices: np.ndarray
    Ax_data: np.ndarray
    Px_indptr: np.ndarray
    Px_indices: np.ndarray
    Px_data: np.ndarray
    U_indptr: np.ndarray
    U_indices: np.ndarray
    U_data: np.ndarray
    r: np.ndarray
    nu: np.ndarray


@njit(cache=True)
def expand_condensed(
    w_vars: np.ndarray, x_vars: np.ndarray, L_indptr: np.ndarray, L_indices: np.ndarray,
    L_data: np.ndarray, Ew_indptr: np.ndarray, Ew_indices: np.ndarray, Ew_data: np.ndarray,
    s0: np.ndarray, q_x: np.ndarray, k_rows: np.ndarray, e_rows: np.ndarray,
    Ax_indptr: np.ndarray, Ax_indices: np.ndarray, Ax_data: np.ndarray,
    Px_indptr: np.ndarray, Px_indices: np.ndarray, Px_data: np.ndarray,
    U_indptr: np.ndarray, U_indices: np.ndarray, U_data: np.ndarray, r: np.ndarray,
    nu: np.ndarray, x: np.ndarray, y: np.ndarray, z: np.ndarray, y_out: np.ndarray,
) -> None:  # pragma: no cover - compiled
    r"""The sparse primal ``z`` and, when ``y`` is not empty, its multipliers ``y_out``.

    :math:`z_w = x`, :math:`z_x = s_0 + t` with :math:`E_x t = -E_w x` by forward
    substitution (``L`` is :math:`E_x` without its unit diagonal, ``E_w`` the eliminated
    rows in the other variables, both CSR): the states the dynamics give the inputs, at
    the cost of the rows' nonzeros. The kept rows' multipliers are ``y``; the eliminated
    rows' solve :math:`E_x^\top \nu = -(P_x z + q_x + A_x^\top y)` by back
    substitution (``U`` is :math:`E_x^\top` without its unit diagonal, row by row).
    """
    for i in range(w_vars.size):
        z[w_vars[i]] = x[i]
    for i in range(x_vars.size):
        r[i] = -csr_row_dot(Ew_indptr, Ew_indices, Ew_data, x, i) \
            - csr_row_dot(L_indptr, L_indices, L_data, r, i)
    for i in range(x_vars.size):
        z[x_vars[i]] = s0[i] + r[i]
    if y.size == 0:
        return
    for i in range(x_vars.size):
        r[i] = q_x[i] + csr_row_dot(Px_indptr, Px_indices, Px_data, z, i)
    for k in range(k_rows.size):
        y_out[k_rows[k]] = y[k]
        for e in range(Ax_indptr[k], Ax_indptr[k + 1]):
            r[Ax_indices[e]] += Ax_data[e] * y[k]
    for i in range(r.size - 1, -1, -1):
        nu[i] = -r[i] - csr_row_dot(U_indptr, U_indices, U_data, nu, i)
        y_out[e_rows[i]] = nu[i]
