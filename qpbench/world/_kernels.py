r"""Compiled kernels for the per-step hot path: plant and projection.

Every closed-loop step steps the plant and projects the drone onto the track. Written
with NumPy these are some fifty small array calls, each costing a microsecond or more of
interpreter and dispatch (more once a solver has run between two steps and evicted the
interpreter from the caches), which was most of the harness overhead per step. Numba
compiles each to one call over the raw arrays (cached on disk after the first run).

The formulas are those documented in :mod:`qpbench.world.waypoints` and
:mod:`qpbench.world.sim`; the tests compare the kernels with direct NumPy evaluations of
the same formulas.

The tables a kernel reads at every call lead its parameters and come from a named bundle
(:class:`SearchTables`, :class:`ProjectionTables`, :class:`LapStepArrays`) built once and
unpacked at the call, ``kernel(*bundle, ...)``; a bundle's fields are the kernel's leading
parameters, name for name (the tests check it).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from formulations._kernels import affine_step


class SearchTables(NamedTuple):
    """The padded waypoint table, the leading arguments of :func:`window_nearest`."""

    padded: np.ndarray
    window: int
    n_waypoints: int


@njit(cache=True)
def window_nearest(
    padded: np.ndarray, window: int, n_waypoints: int, point: np.ndarray, hint: int
) -> int:  # pragma: no cover - compiled
    """Nearest waypoint within ``window`` of ``hint``, or -1 when it sits on the window's edge.

    ``padded`` is the waypoint table with ``window`` rows of wrap-around on either side.
    """
    h = hint % n_waypoints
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
    return (h + best - window) % n_waypoints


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


class ProjectionTables(NamedTuple):
    """The waypoints' frames and segments, the leading arguments of :func:`project_at`."""

    p: np.ndarray
    frame_t: np.ndarray
    s: np.ndarray
    kappa: np.ndarray
    segment: np.ndarray
    neighbour: np.ndarray
    length: float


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
    padded: np.ndarray, window: int, n_waypoints: int, p: np.ndarray, point: np.ndarray,
    hint: int,
) -> int:  # pragma: no cover - compiled
    """Nearest waypoint: :func:`window_nearest` around ``hint``, else a scan of all of ``p``."""
    i = window_nearest(padded, window, n_waypoints, point, hint)
    if i >= 0:
        return i
    return nearest_in_range(p, 0, n_waypoints, point)


@njit(cache=True)
def project_near(
    padded: np.ndarray, window: int, n_waypoints: int,
    p: np.ndarray, frame_t: np.ndarray, s: np.ndarray, kappa: np.ndarray,
    segment: np.ndarray, neighbour: np.ndarray, length: float, point: np.ndarray, hint: int,
) -> tuple[float, float, float, int]:  # pragma: no cover - compiled
    """:func:`nearest_waypoint`, then :func:`project_at`: ``(s, e_l, e_n, index)``."""
    i = nearest_waypoint(padded, window, n_waypoints, p, point, hint)
    foot, b, c = project_at(p, frame_t, s, kappa, segment, neighbour, length, point, i)
    return foot, b, c, i


class LapStepArrays(NamedTuple):
    """Plant, track tables and a lap's log, the leading arguments of :func:`lap_step`."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    position: np.ndarray
    bound: np.ndarray
    padded: np.ndarray
    window: int
    n_waypoints: int
    p: np.ndarray
    frame_t: np.ndarray
    s: np.ndarray
    kappa: np.ndarray
    segment: np.ndarray
    neighbour: np.ndarray
    length: float
    stall_steps: int
    xs: np.ndarray
    us: np.ndarray
    coords: np.ndarray
    progress: np.ndarray


@njit(cache=True)
def lap_step(
    A: np.ndarray, B: np.ndarray, C: np.ndarray, position: np.ndarray, bound: np.ndarray,
    padded: np.ndarray, window: int, n_waypoints: int,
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
    foot, e_l, e_n, i = project_near(padded, window, n_waypoints, p, frame_t, s, kappa,
                                     segment, neighbour, length, point, hint)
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
