"""Summary statistics of per-solve figures."""

from __future__ import annotations

import numpy as np


def summary(values: np.ndarray) -> dict[str, float | int | None]:
    """Median, p90, p99, max and mean of the finite values, and how many there were.

    Missing values (NaN: no duals, a failed solve) are left out; with none left every
    figure is ``None``.
    """
    finite = values[np.isfinite(values)]
    if finite.size == 0:
        return {"median": None, "p90": None, "p99": None, "max": None, "mean": None, "n": 0}
    p50, p90, p99 = np.percentile(finite, [50, 90, 99])
    return {
        "median": float(p50), "p90": float(p90), "p99": float(p99),
        "max": float(finite.max()), "mean": float(finite.mean()), "n": int(finite.size),
    }
