import gc

import numpy as np
import pytest

from qpbench.measure.stats import collector_paused, shifted_geomean, summary


def test_shifted_geomean_between_geometric_and_arithmetic():
    v = np.array([0.2, 2.0, 20.0])
    geo, arith = float(np.exp(np.log(v).mean())), float(v.mean())
    assert shifted_geomean(v, 1e-9) == pytest.approx(geo, rel=1e-6)
    assert shifted_geomean(v, 1e9) == pytest.approx(arith, rel=1e-6)
    assert geo < shifted_geomean(v, 0.1) < arith
    assert shifted_geomean(np.full(4, 3.0), 0.1) == pytest.approx(3.0)


def test_shifted_geomean_rejects_negative_values():
    with pytest.raises(ValueError, match="nonnegative"):
        shifted_geomean(np.array([1.0, -1.0]), 0.1)


def test_summary_leaves_out_missing_values():
    s = summary(np.array([1.0, np.nan, 3.0, 2.0]), shift=0.1)
    assert s["n"] == 3 and s["median"] == 2.0 and s["max"] == 3.0 and s["mean"] == 2.0
    assert s["geomean"] == pytest.approx(shifted_geomean(np.array([1.0, 2.0, 3.0]), 0.1))
    empty = summary(np.array([np.nan]), shift=0.1)
    assert empty["n"] == 0 and empty["geomean"] is None and empty["median"] is None
    assert "geomean" not in summary(np.array([1.0]))


def test_collector_is_paused_inside_the_block_and_restored_after():
    assert gc.isenabled()
    with collector_paused():
        assert not gc.isenabled()
    assert gc.isenabled()
    with pytest.raises(RuntimeError), collector_paused():
        raise RuntimeError("inside")
    assert gc.isenabled()
    gc.disable()
    try:
        with collector_paused():
            pass
        assert not gc.isenabled()  # a caller that had it off keeps it off
    finally:
        gc.enable()
