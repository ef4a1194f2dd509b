"""The compiled nearest-point search of LMPC's safe set (:mod:`qpbench.control.safe_set`).

Its constant arguments lead and come from :class:`SafeSetSearch`, unpacked at the call.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from qpbench.world._kernels import nearest_in_range


class SafeSetSearch(NamedTuple):
    """The safe set's positions and window, the leading arguments of :func:`nearest_around`."""

    points: np.ndarray
    back: int
    ahead: int
    position: np.ndarray


@njit(cache=True)
def nearest_around(
    points: np.ndarray, back: int, ahead: int, position: np.ndarray, centre: int,
    x: np.ndarray,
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
