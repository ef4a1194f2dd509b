r"""The compiled residual check (:mod:`qpbench.measure.residuals` documents its formulas).

A check runs after every solve, so its cost is harness overhead: written with NumPy it
is a dozen array calls, compiled it is one call over the raw CSC arrays (cached on disk
after the first run). The tests compare it with a direct NumPy evaluation. Its constant
arguments lead and come from :class:`ResidualArrays`, unpacked at the call.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit


@njit(cache=True)
def _symmetric_product(
    P_indptr: np.ndarray, P_indices: np.ndarray, P_data: np.ndarray, z: np.ndarray,
    out: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """``out = Pz`` for the symmetric ``P`` stored as its CSC upper triangle."""
    out[:] = 0.0
    for j in range(z.size):
        for k in range(P_indptr[j], P_indptr[j + 1]):
            i = P_indices[k]
            out[i] += P_data[k] * z[j]
            if i != j:
                out[j] += P_data[k] * z[i]


@njit(cache=True)
def _columns(
    A_indptr: np.ndarray, A_indices: np.ndarray, A_data: np.ndarray, Pz: np.ndarray,
    q: np.ndarray, z: np.ndarray, y: np.ndarray, Az: np.ndarray,
) -> tuple[float, float, float, float, bool]:  # pragma: no cover - compiled
    """Over the columns: ``Az``, ``z'Pz``, ``q'z``, the dual residual and its scale.

    ``Az`` is scattered into its argument; the dual residual is ``|Pz + q + A'y|``, and
    the last value says whether ``z`` is finite. The running maxima are updated by tests,
    not chains of ``max``, which would
    serialise the loop.
    """
    Az[:] = 0.0
    finite = True
    zPz, qz, r_d, scale_d = 0.0, 0.0, 0.0, 1.0
    for j in range(z.size):
        zj = z[j]
        finite &= math.isfinite(zj)
        aty = 0.0
        for k in range(A_indptr[j], A_indptr[j + 1]):
            i = A_indices[k]
            Az[i] += A_data[k] * zj
            aty += A_data[k] * y[i]
        zPz += zj * Pz[j]
        qz += q[j] * zj
        d = abs(Pz[j] + q[j] + aty)
        if d > r_d:
            r_d = d
        scale = max(abs(Pz[j]), abs(aty), abs(q[j]))
        if scale > scale_d:
            scale_d = scale
    return zPz, qz, r_d, scale_d, finite


@njit(cache=True)
def _rows(
    Az: np.ndarray, l: np.ndarray, u: np.ndarray, y: np.ndarray
) -> tuple[float, float, float, bool]:  # pragma: no cover - compiled
    """Over the rows: the primal residual, its scale and the bounds' part of the gap.

    That part is ``u'y+ + l'y-``; the last value says whether ``y`` is finite.
    """
    finite = True
    r_p, scale_p, bounds = 0.0, 1.0, 0.0
    for i in range(Az.size):
        finite &= math.isfinite(y[i])
        r = max(Az[i] - u[i], l[i] - Az[i])
        if r > r_p:
            r_p = r
        scale = abs(Az[i])
        if math.isfinite(l[i]):  # infinite bounds drop out of the scale and the gap
            scale = max(scale, abs(l[i]))
            bounds += l[i] * min(y[i], 0.0)
        if math.isfinite(u[i]):
            scale = max(scale, abs(u[i]))
            bounds += u[i] * max(y[i], 0.0)
        if scale > scale_p:
            scale_p = scale
    return r_p, scale_p, bounds, finite


class ResidualArrays(NamedTuple):
    """A QP's CSC arrays, values and scratch, the leading arguments of :func:`residuals`."""

    A_indptr: np.ndarray
    A_indices: np.ndarray
    A_data: np.ndarray
    P_indptr: np.ndarray
    P_indices: np.ndarray
    P_data: np.ndarray
    q: np.ndarray
    l: np.ndarray
    u: np.ndarray
    work: np.ndarray


@njit(cache=True)
def residuals(
    A_indptr: np.ndarray, A_indices: np.ndarray, A_data: np.ndarray,
    P_indptr: np.ndarray, P_indices: np.ndarray, P_data: np.ndarray,
    q: np.ndarray, l: np.ndarray, u: np.ndarray, work: np.ndarray,
    z: np.ndarray, y: np.ndarray, has_y: bool,
) -> tuple[float, float, float, float, float, float, float]:  # pragma: no cover - compiled
    """Primal residual, dual residual, gap, their three scales and the objective.

    ``A`` is CSC; ``P`` is the CSC upper triangle; ``work`` holds ``m + n`` scratch values
    (``Az`` and ``Pz``). Without duals (``has_y`` false, ``y`` zeros) the dual residual and
    the gap come back as NaN. A non-finite primal or dual value makes every residual
    infinite.
    """
    m, n = y.size, z.size
    Az, Pz = work[:m], work[m : m + n]
    _symmetric_product(P_indptr, P_indices, P_data, z, Pz)
    zPz, qz, r_d, scale_d, z_finite = _columns(A_indptr, A_indices, A_data, Pz, q, z, y, Az)
    r_p, scale_p, bounds, y_finite = _rows(Az, l, u, y)
    if not (z_finite and y_finite):
        return math.inf, math.inf, math.inf, 1.0, 1.0, 1.0, math.nan
    objective = 0.5 * zPz + qz
    if not has_y:
        return r_p, math.nan, math.nan, scale_p, 1.0, 1.0, objective
    gap = abs(zPz + qz + bounds)
    return r_p, r_d, gap, scale_p, scale_d, max(1.0, abs(zPz), abs(qz)), objective
