r"""Compiled kernels for the per-step hot path: the residual check and the projection.

Every closed-loop step checks the solver's answer and projects the drone onto the track.
Written with NumPy these are some fifty small array calls, each costing about a microsecond
of interpreter and dispatch, which is most of the harness overhead per step. Numba compiles
each to one call over the raw arrays (cached on disk after the first run).

The formulas are those documented in :mod:`qpbench.metrics` and :mod:`qpbench.waypoints`;
the tests compare both kernels with direct NumPy evaluations of the same formulas.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def _products(
    A_indptr: np.ndarray, A_indices: np.ndarray, A_data: np.ndarray,
    P_indptr: np.ndarray, P_indices: np.ndarray, P_data: np.ndarray,
    z: np.ndarray, y: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # pragma: no cover - compiled
    """``Az``, ``A'y`` (CSC ``A``) and ``Pz`` (``P`` as its CSC upper triangle)."""
    n = z.size
    Az, Aty, Pz = np.zeros(y.size), np.zeros(n), np.zeros(n)
    for j in range(n):
        zj, acc = z[j], 0.0
        for k in range(A_indptr[j], A_indptr[j + 1]):
            i = A_indices[k]
            Az[i] += A_data[k] * zj
            acc += A_data[k] * y[i]
        Aty[j] = acc
        for k in range(P_indptr[j], P_indptr[j + 1]):
            i = P_indices[k]
            Pz[i] += P_data[k] * zj
            if i != j:
                Pz[j] += P_data[k] * z[i]
    return Az, Aty, Pz


@njit(cache=True)
def _primal(
    Az: np.ndarray, l: np.ndarray, u: np.ndarray, y: np.ndarray
) -> tuple[float, float, float]:  # pragma: no cover - compiled
    """Primal residual, its scale, and the bounds' part of the gap ``u'y+ + l'y-``."""
    r_p, scale, bounds = 0.0, 1.0, 0.0
    for i in range(l.size):
        r_p = max(r_p, Az[i] - u[i], l[i] - Az[i])
        scale = max(scale, abs(Az[i]))
        if math.isfinite(l[i]):  # infinite bounds drop out of the scale and the gap
            scale = max(scale, abs(l[i]))
            bounds += l[i] * min(y[i], 0.0)
        if math.isfinite(u[i]):
            scale = max(scale, abs(u[i]))
            bounds += u[i] * max(y[i], 0.0)
    return r_p, scale, bounds


@njit(cache=True)
def _all_finite(v: np.ndarray) -> bool:  # pragma: no cover - compiled
    for x in v:
        if not math.isfinite(x):
            return False
    return True


@njit(cache=True)
def residuals(
    A_indptr: np.ndarray, A_indices: np.ndarray, A_data: np.ndarray,
    P_indptr: np.ndarray, P_indices: np.ndarray, P_data: np.ndarray,
    q: np.ndarray, l: np.ndarray, u: np.ndarray, z: np.ndarray, y: np.ndarray, has_y: bool,
) -> tuple[float, float, float, float, float, float, float]:  # pragma: no cover - compiled
    """Primal residual, dual residual, gap, their three scales and the objective.

    ``A`` is CSC; ``P`` is the CSC upper triangle. Without duals (``has_y`` false, ``y``
    zeros) the dual residual and the gap come back as NaN. A non-finite primal or dual
    value makes every residual infinite.
    """
    if not (_all_finite(z) and _all_finite(y)):
        return math.inf, math.inf, math.inf, 1.0, 1.0, 1.0, math.nan
    Az, Aty, Pz = _products(A_indptr, A_indices, A_data, P_indptr, P_indices, P_data, z, y)
    r_p, scale_p, bounds = _primal(Az, l, u, y)
    zPz, qz, r_d, scale_d = 0.0, 0.0, 0.0, 1.0
    for j in range(z.size):
        zPz += z[j] * Pz[j]
        qz += q[j] * z[j]
        r_d = max(r_d, abs(Pz[j] + q[j] + Aty[j]))
        scale_d = max(scale_d, abs(Pz[j]), abs(Aty[j]), abs(q[j]))
    objective = 0.5 * zPz + qz
    if not has_y:
        return r_p, math.nan, math.nan, scale_p, 1.0, 1.0, objective
    gap = abs(zPz + qz + bounds)
    return r_p, r_d, gap, scale_p, scale_d, max(1.0, abs(zPz), abs(qz)), objective


@njit(cache=True)
def window_nearest(
    padded: np.ndarray, window: int, count: int, point: np.ndarray, hint: int
) -> int:  # pragma: no cover - compiled
    """Nearest waypoint within ``window`` of ``hint``, or -1 when it sits on the window's edge.

    ``padded`` is the waypoint table with ``window`` rows of wrap-around on either side.
    """
    h = hint % count
    best, best_d = 0, math.inf
    for j in range(2 * window + 1):
        d0 = padded[h + j, 0] - point[0]
        d1 = padded[h + j, 1] - point[1]
        d2 = padded[h + j, 2] - point[2]
        d = d0 * d0 + d1 * d1 + d2 * d2
        if d < best_d:
            best, best_d = j, d
    if best == 0 or best == 2 * window:
        return -1
    return (h + best - window) % count


@njit(cache=True)
def _bend(a: float, b: float, c: float, kl: float, kn: float) -> tuple[float, float, float]:
    """Local waypoint coordinates to arc coordinates, by the arc's closed form."""
    if kl == 0.0 and kn == 0.0:
        return a, b, c
    k, off = (kl, b) if kl != 0.0 else (kn, c)
    arc = math.atan2(a * abs(k), 1.0 - off * k) / abs(k)
    radial = (1.0 - math.hypot(1.0 - off * k, a * k)) / k
    if kl != 0.0:
        return arc, radial, c
    return arc, b, radial


@njit(cache=True)
def _local(
    p: np.ndarray, frame_t: np.ndarray, s: np.ndarray, kappa: np.ndarray,
    point: np.ndarray, i: int,
) -> tuple[float, float, float]:
    """Path length of the foot, lateral and normal offsets of ``point`` from waypoint ``i``."""
    d0, d1, d2 = point[0] - p[i, 0], point[1] - p[i, 1], point[2] - p[i, 2]
    a = frame_t[i, 0, 0] * d0 + frame_t[i, 0, 1] * d1 + frame_t[i, 0, 2] * d2
    b = frame_t[i, 1, 0] * d0 + frame_t[i, 1, 1] * d1 + frame_t[i, 1, 2] * d2
    c = frame_t[i, 2, 0] * d0 + frame_t[i, 2, 1] * d1 + frame_t[i, 2, 2] * d2
    da, b, c = _bend(a, b, c, kappa[i, 0], kappa[i, 1])
    return s[i] + da, b, c


@njit(cache=True)
def project_at(
    p: np.ndarray, frame_t: np.ndarray, s: np.ndarray, kappa: np.ndarray,
    segment: np.ndarray, neighbour: np.ndarray, length: float, point: np.ndarray, i: int,
) -> tuple[float, float, float]:  # pragma: no cover - compiled
    """Track coordinates ``(s, e_l, e_n)`` of ``point`` from its nearest waypoint ``i``.

    ``kappa`` holds each waypoint's lateral and normal curvature, ``segment`` the start
    and end of its segment, and ``neighbour`` the first waypoint of the next segment and
    the last of the previous one: a foot beyond the segment is measured from there.
    """
    foot, b, c = _local(p, frame_t, s, kappa, point, i)
    if foot > segment[i, 1]:
        foot, b, c = _local(p, frame_t, s, kappa, point, neighbour[i, 0])
    elif foot < segment[i, 0]:
        foot, b, c = _local(p, frame_t, s, kappa, point, neighbour[i, 1])
    return foot % length, b, c


@njit(cache=True)
def project_many(
    p: np.ndarray, frame_t: np.ndarray, s: np.ndarray, kappa: np.ndarray,
    segment: np.ndarray, neighbour: np.ndarray, length: float, points: np.ndarray,
    index: np.ndarray,
) -> np.ndarray:  # pragma: no cover - compiled
    """:func:`project_at` for each point with its nearest waypoint, (n, 3)."""
    out = np.empty((len(points), 3))
    for k in range(len(points)):
        out[k, 0], out[k, 1], out[k, 2] = project_at(
            p, frame_t, s, kappa, segment, neighbour, length, points[k], index[k]
        )
    return out


@njit(cache=True)
def nearest_in_range(points: np.ndarray, lo: int, hi: int, point: np.ndarray) -> int:
    """Index of the point of ``points[lo:hi]`` (rows of 3) nearest ``point``."""
    best, best_d = lo, math.inf
    for k in range(lo, hi):
        d0, d1, d2 = points[k, 0] - point[0], points[k, 1] - point[1], points[k, 2] - point[2]
        d = d0 * d0 + d1 * d1 + d2 * d2
        if d < best_d:
            best, best_d = k, d
    return best
