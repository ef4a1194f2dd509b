"""Numbers read from untrusted files (tracks, plants): checked once, the same way."""

from __future__ import annotations

import math
from typing import Any


def finite_number(value: Any, what: str, error: type[Exception]) -> float:
    """``value`` as a finite float, or ``error`` naming ``what`` in one line.

    A bool is no number here (TOML's ``true`` is not 1); an integer too large for a float
    says how many digits it has rather than printing them.
    """
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise error(f"{what} must be a number, got {type(value).__name__}")
    try:
        number = float(value)
    except OverflowError:
        raise error(f"{what} is too large ({len(str(value))} digits)") from None
    if not math.isfinite(number):
        raise error(f"{what} must be finite, got {value}")
    return number
