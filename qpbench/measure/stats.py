r"""Summary statistics of per-solve figures.

Besides the quantiles, a shifted geometric mean
:math:`\exp(\overline{\log(t + s)}) - s`: it weighs ratios rather than differences above
the shift and behaves like the arithmetic mean below it. qpbenchmark's shift of 10 s suits
seconds-long solves; here solves take 0.1 to 100 ms, so the shift is 0.1 ms
(:data:`GEOMEAN_SHIFT_MS`), the fastest solves' scale, and the mean is geometric above it.
"""

from __future__ import annotations

import gc
from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np

GEOMEAN_SHIFT_MS = 0.1
"""Shift of the shifted geometric mean of times in milliseconds."""


@contextmanager
def collector_paused() -> Iterator[None]:
    """Python's cyclic garbage collector off inside the block, and run once after it.

    Reference counting still frees what the block drops; only cycles wait. A collection
    landing inside a timed call would otherwise add its pause to whichever solve it hit
    (``timeit`` turns the collector off for the same reason).
    """
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was_enabled:
            gc.enable()
        gc.collect()


def shifted_geomean(values: np.ndarray, shift: float) -> float:
    """``exp(mean(log(values + shift))) - shift`` of nonnegative values."""
    if values.size == 0:
        return float("nan")
    if np.any(values < 0):
        raise ValueError("shifted_geomean: values must be nonnegative")
    return float(np.exp(np.mean(np.log(values + shift))) - shift)


def summary(values: np.ndarray, shift: float | None = None) -> dict[str, float | int | None]:
    """Median, p90, p99, max and mean of the finite values, and how many there were.

    With a ``shift``, also the shifted geometric mean (``geomean``). Missing values (NaN:
    no duals, a failed solve) are left out; with none left every figure is ``None``.
    """
    finite = values[np.isfinite(values)]
    keys = ["median", "p90", "p99", "max", "mean"] + (["geomean"] if shift is not None else [])
    if finite.size == 0:
        return {**dict.fromkeys(keys), "n": 0}
    p50, p90, p99 = np.percentile(finite, [50, 90, 99])
    out: dict[str, float | int | None] = {
        "median": float(p50), "p90": float(p90), "p99": float(p99),
        "max": float(finite.max()), "mean": float(finite.mean()),
    }
    if shift is not None:
        out["geomean"] = shifted_geomean(finite, shift)
    out["n"] = int(finite.size)
    return out
