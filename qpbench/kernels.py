r"""Compiled kernels for the per-step hot path: the residual check, plant and projection.

Every closed-loop step checks the solver's answer, steps the plant and projects the drone
onto the track. Written with NumPy these are some fifty small array calls, each costing a
microsecond or more of interpreter and dispatch (more once a solver has run between two
steps and evicted the interpreter from the caches), which was most of the harness
overhead per step. Numba compiles each to one call over the raw arrays (cached on disk
after the first run).

The formulas are those documented in :mod:`qpbench.metrics`, :mod:`qpbench.waypoints`
and :mod:`qpbench.sim`; the tests compare the kernels with direct NumPy evaluations of
the same formulas.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from formulations.kernels import affine_step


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


@njit(cache=True)
def residuals(
    A_indptr: np.ndarray, A_indices: np.ndarray, A_data: np.ndarray,
    P_indptr: np.ndarray, P_indices: np.ndarray, P_data: np.ndarray,
    q: np.ndarray, l: np.ndarray, u: np.ndarray, z: np.ndarray, y: np.ndarray, has_y: bool,
    work: np.ndarray,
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
def nearest_waypoint(
    padded: np.ndarray, window: int, count: int, p: np.ndarray, point: np.ndarray, hint: int
) -> int:  # pragma: no cover - compiled
    """Nearest waypoint: :func:`window_nearest` around ``hint``, else a scan of all of ``p``."""
    i = window_nearest(padded, window, count, point, hint)
    if i >= 0:
        return i
    return nearest_in_range(p, 0, count, point)


@njit(cache=True)
def project_near(
    padded: np.ndarray, window: int, count: int,
    p: np.ndarray, frame_t: np.ndarray, s: np.ndarray, kappa: np.ndarray,
    segment: np.ndarray, neighbour: np.ndarray, length: float, point: np.ndarray, hint: int,
) -> tuple[float, float, float, int]:  # pragma: no cover - compiled
    """:func:`nearest_waypoint`, then :func:`project_at`: ``(s, e_l, e_n, index)``."""
    i = nearest_waypoint(padded, window, count, p, point, hint)
    foot, b, c = project_at(p, frame_t, s, kappa, segment, neighbour, length, point, i)
    return foot, b, c, i


@njit(cache=True)
def lap_step(
    A: np.ndarray, B: np.ndarray, C: np.ndarray, position: np.ndarray, bound: np.ndarray,
    padded: np.ndarray, window: int, count: int,
    p: np.ndarray, frame_t: np.ndarray, s: np.ndarray, kappa: np.ndarray,
    segment: np.ndarray, neighbour: np.ndarray, length: float,
    stall_steps: int, xs: np.ndarray, us: np.ndarray, coords: np.ndarray,
    progress: np.ndarray, k: int, u: np.ndarray, hint: int,
) -> tuple[int, float, float, float]:  # pragma: no cover - compiled
    """One simulation step from the controller's input ``u``: plant, projection, progress.

    Writes ``us[k] = u``, ``xs[k + 1]`` (:func:`affine_step`), its track coordinates
    ``coords[k + 1]`` (:func:`project_near` from ``hint``) and ``progress[k + 1]``, the
    unwrapped distance along the centreline. Returns the new hint, the progress, the
    excursion beyond the tube (``max(|e_l| - b_l, |e_n| - b_n)``, negative inside) and
    the progress over the last ``stall_steps`` steps (infinite before there are as many).
    """
    us[k] = u
    affine_step(A, B, C, xs[k], u, xs[k + 1])
    point = np.empty(3)
    for j in range(3):
        point[j] = xs[k + 1, position[j]]
    foot, e_l, e_n, i = project_near(padded, window, count, p, frame_t, s, kappa, segment,
                                     neighbour, length, point, hint)
    half = length / 2
    progress[k + 1] = progress[k] + (foot - coords[k, 0] + half) % length - half
    coords[k + 1, 0], coords[k + 1, 1], coords[k + 1, 2] = foot, e_l, e_n
    gain = progress[k + 1] - progress[k + 1 - stall_steps] if k >= stall_steps else math.inf
    return i, progress[k + 1], max(abs(e_l) - bound[0], abs(e_n) - bound[1]), gain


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


@njit(cache=True)
def nearest_around(
    points: np.ndarray, centre: int, back: int, ahead: int, x: np.ndarray,
    position: np.ndarray,
) -> int:  # pragma: no cover - compiled
    """The point of ``points[centre - back : centre + ahead]`` nearest the state's position.

    The window is clipped to the table; the position is ``x``'s entries ``position``.
    """
    point = np.empty(3)
    for j in range(3):
        if not 0 <= position[j] < x.size:
            raise ValueError("the state has no entry at one of its position indices")
        point[j] = x[position[j]]
    lo, hi = max(centre - back, 0), min(centre + ahead, len(points))
    return nearest_in_range(points, lo, hi, point)
