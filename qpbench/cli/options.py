"""Parsing of command-line values: lists of names, numbers, solver settings."""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable, Iterable
from typing import Any

from qpbench.errors import UsageError
from qpbench.solvers import available, backend_class, resolve
from qpbench.untrusted import shown


def choices(text: str, allowed: tuple[str, ...] | list[str], what: str) -> list[str]:
    """Comma-separated names, each one of ``allowed``, without repeats."""
    items = [t.strip() for t in text.split(",") if t.strip()]
    if not items:
        raise UsageError(f"--{what} needs at least one value")
    for item in items:
        if item not in allowed:
            raise UsageError(f"unknown {what[:-1]} {shown(item)} "
                             f"(choose from {', '.join(allowed)})")
    return list(dict.fromkeys(items))


def whole_numbers(text: str, what: str, most: int) -> tuple[int, ...]:
    """Comma-separated whole numbers from 1 to ``most``, without repeats (``--what``)."""
    items = [t.strip() for t in text.split(",") if t.strip()]
    if not items:
        raise UsageError(f"--{what} needs at least one value")
    for item in items:
        if not item.isdigit() or not 1 <= int(item) <= most:
            raise UsageError(f"--{what}: {shown(item)} is not a whole number from 1 to {most}")
    return tuple(dict.fromkeys(int(item) for item in items))


def solvers(text: str) -> list[str]:
    """Backend names, canonical; ``all`` is every installed backend."""
    items = [t.strip() for t in text.split(",") if t.strip()]
    if not items:
        raise UsageError("--solvers needs at least one value")
    names: list[str] = []
    for item in items:
        names.extend(available() if item == "all" else [resolve(item)])
    return list(dict.fromkeys(names))


MAX_WAIT_S = (2**31 - 1) // 1000
"""The longest timeout, in seconds: the operating system's wait (``poll``) counts
milliseconds in a C ``int``, and a longer one fails only when the wait begins."""


def _number(text: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {shown(text)}") from None


def positive_float(text: str) -> float:
    """A positive finite number (an argparse type)."""
    value = _number(text)
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a positive finite number, got {text}")
    return value


def timeout_s(text: str) -> float:
    """A positive finite number of seconds, at most :data:`MAX_WAIT_S` (an argparse type)."""
    value = positive_float(text)
    if value > MAX_WAIT_S:
        raise argparse.ArgumentTypeError(f"must be at most {MAX_WAIT_S} s (the longest wait "
                                         f"the system takes), got {text}")
    return value


def positive_int(text: str) -> int:
    """A whole number of at least 1 (an argparse type)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {shown(text)}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def int_up_to(most: int, why: str) -> Callable[[str], int]:
    """An argparse type: a whole number from 1 to ``most``; ``why`` explains the limit."""

    def parse(text: str) -> int:
        value = positive_int(text)
        if value > most:
            raise argparse.ArgumentTypeError(f"must be at most {most} ({why}), got {value}")
        return value

    return parse


def float_up_to(most: float, why: str) -> Callable[[str], float]:
    """An argparse type: a positive finite number up to ``most``; ``why`` explains the limit."""

    def parse(text: str) -> float:
        value = positive_float(text)
        if value > most:
            raise argparse.ArgumentTypeError(f"must be at most {most:g} ({why}), got {text}")
        return value

    return parse


def setting_value(text: str) -> Any:
    """A solver setting's value: a boolean, a whole number, a finite number, or text."""
    lowered = text.lower()
    if lowered in ("true", "false"):
        return lowered == "true"
    for kind in (int, float):
        try:
            value = kind(text)
        except ValueError:
            continue
        if isinstance(value, float) and not math.isfinite(value):
            raise UsageError(f"--set value must be finite, got {shown(text)}")
        return value
    return text


def settings(pairs: list[str]) -> dict[str, dict[str, Any]]:
    """``SOLVER.SETTING=VALUE`` pairs, per canonical backend name, each checked by its solver.

    Every setting is judged before any work (its name, type and range, by the solver's
    own settings and validation: :meth:`~qpbench.solvers.Backend.check_settings`).
    """
    out: dict[str, dict[str, Any]] = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        solver, dot, name = key.partition(".")
        if not sep or not dot or not solver or not name:
            raise UsageError(f"--set takes SOLVER.SETTING=VALUE, got {shown(pair)}")
        out.setdefault(resolve(solver), {})[name] = setting_value(value)
    for solver, values in out.items():
        cls = backend_class(solver)
        out[solver] = cls.coerce_settings(values)
        cls.check_settings(out[solver])
    return out


def no_grid_options(args: argparse.Namespace, grid: Iterable[str], what: str) -> None:
    """Refuse a grid option beside ``--resume DIR``: ``what`` goes on with its own grid."""
    given = [f"--{k.replace('_', '-')}" for k in grid if getattr(args, k) not in (None, False)]
    if given:
        raise UsageError(f"--resume DIR takes no grid option (got {', '.join(given)}): "
                         f"{what} goes on with its own")
