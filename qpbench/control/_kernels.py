"""The compiled nearest-point search of LMPC's safe set (:mod:`qpbench.control.safe_set`)."""

from __future__ import annotations

import numpy as np
from numba import njit

from qpbench.world._kernels import nearest_in_range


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
