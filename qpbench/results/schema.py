"""Structure checks for the JSON that qpbench reads back, and the spec of ``results.json``.

Every file qpbench reads is untrusted: a results file may be cut short, edited by hand or
made by someone else. A spec says what a reader needs of a value (its type; for numbers,
that they are finite, whole or at least some minimum; for lists and objects, the spec of
their items and keys) and :func:`check` walks a document against it, raising
:class:`SchemaError` with the path of the first value that does not fit
(``cases[2].laps[0].lap_time_s must be a finite number, got 'fast'``). Readers turn that
into their own one-line error naming the file. Objects may hold keys their spec does not
name, so that a file written by a newer qpbench of the same format version still reads.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any


class SchemaError(ValueError):
    """A value that does not fit its spec; the message names it by its path."""


def _at(where: str, key: Any) -> str:
    """The path of an object's ``key`` (odd keys quoted, so that it stays one line)."""
    plain = isinstance(key, str) and key.replace("_", "a").isalnum() and key.isascii()
    return f"{where}.{key}" if plain else f"{where}[{key!r}]"


def _shown(value: Any) -> str:
    """A short, one-line picture of a value for an error message."""
    text = repr(value)
    return text if len(text) <= 40 else f"{type(value).__name__} {text[:30]}..."


class Spec:
    """What a reader needs of one value."""

    null: bool = False

    def check(self, value: Any, where: str) -> None:
        """Raise :class:`SchemaError` unless ``value`` fits (``where`` names it)."""
        raise NotImplementedError


@dataclass(frozen=True)
class Num(Spec):
    """A number (never a boolean); finite unless told, whole and bounded below if told."""

    whole: bool = False
    minimum: float | None = None
    null: bool = False
    finite: bool = True

    def check(self, value: Any, where: str) -> None:
        """Raise unless ``value`` is such a number (or null, when allowed)."""
        if value is None and self.null:
            return
        kinds = int if self.whole else (int, float)
        if isinstance(value, bool) or not isinstance(value, kinds):
            what = "a whole number" if self.whole else "a number"
            raise SchemaError(f"{where} must be {what}, got {_shown(value)}")
        try:
            number = float(value)
        except OverflowError:
            raise SchemaError(f"{where} is too large ({len(str(value))} digits)") from None
        if self.finite and not math.isfinite(number):
            raise SchemaError(f"{where} must be finite, got {value}")
        if self.minimum is not None and not number >= self.minimum:
            raise SchemaError(f"{where} must be at least {self.minimum:g}, got {value}")


@dataclass(frozen=True)
class Str(Spec):
    """A string (or null, when allowed)."""

    null: bool = False

    def check(self, value: Any, where: str) -> None:
        """Raise unless ``value`` is a string (or null, when allowed)."""
        if not (isinstance(value, str) or (value is None and self.null)):
            raise SchemaError(f"{where} must be a string, got {_shown(value)}")


@dataclass(frozen=True)
class Bool(Spec):
    """``true`` or ``false``."""

    def check(self, value: Any, where: str) -> None:
        """Raise unless ``value`` is a boolean."""
        if not isinstance(value, bool):
            raise SchemaError(f"{where} must be true or false, got {_shown(value)}")


@dataclass(frozen=True)
class Anything(Spec):
    """Any value: one the reader only shows, or checks itself."""

    def check(self, value: Any, where: str) -> None:
        """Accept ``value``."""


@dataclass(frozen=True)
class ListOf(Spec):
    """A list whose every item fits ``item``, at least ``min_len`` of them."""

    item: Spec
    min_len: int = 0

    def check(self, value: Any, where: str) -> None:
        """Raise unless ``value`` is such a list."""
        if not isinstance(value, list):
            raise SchemaError(f"{where} must be a list, got {_shown(value)}")
        if len(value) < self.min_len:
            raise SchemaError(f"{where} must hold at least {self.min_len} item(s)")
        for i, item in enumerate(value):
            self.item.check(item, f"{where}[{i}]")


@dataclass(frozen=True)
class Row(Spec):
    """A list of exactly ``len(items)`` values, each fitting its spec."""

    items: tuple[Spec, ...]

    def check(self, value: Any, where: str) -> None:
        """Raise unless ``value`` is such a list."""
        if not isinstance(value, list) or len(value) != len(self.items):
            raise SchemaError(f"{where} must be a list of {len(self.items)} values, "
                              f"got {_shown(value)}")
        for i, (item, spec) in enumerate(zip(value, self.items)):
            spec.check(item, f"{where}[{i}]")


@dataclass(frozen=True)
class MapOf(Spec):
    """An object of any keys whose every value fits ``value`` (or null, when allowed)."""

    value: Spec
    null: bool = False

    def check(self, value: Any, where: str) -> None:
        """Raise unless ``value`` is such an object."""
        if value is None and self.null:
            return
        if not isinstance(value, Mapping):
            raise SchemaError(f"{where} must be an object, got {_shown(value)}")
        for key, item in value.items():
            self.value.check(item, _at(where, key))


@dataclass(frozen=True)
class Obj(Spec):
    """An object with the ``required`` keys, and maybe the ``optional`` ones, each fitting."""

    required: dict[str, Spec]
    optional: dict[str, Spec] = field(default_factory=dict)

    def check(self, value: Any, where: str) -> None:
        """Raise unless ``value`` is such an object."""
        if not isinstance(value, Mapping):
            raise SchemaError(f"{where} must be an object, got {_shown(value)}")
        missing = [key for key in self.required if key not in value]
        if missing:
            raise SchemaError(f"{where} lacks {', '.join(repr(k) for k in missing)}")
        for specs in (self.required, self.optional):
            for key, spec in specs.items():
                if key in value:
                    spec.check(value[key], _at(where, key))


def check(value: Any, spec: Spec, where: str = "the document") -> None:
    """Raise :class:`SchemaError`, naming the first value of ``value`` that misfits ``spec``."""
    spec.check(value, where)


_TEXT, _TEXT_OR_NULL = Str(), Str(null=True)
_COUNT = Num(whole=True, minimum=0)
STATS = Obj({"median": Num(null=True)},
            {key: Num(null=True) for key in ("p90", "p99", "max", "mean", "geomean")})
"""A summary of one quantity over the solves: its median, maybe the tail too."""
LAP = Obj({"lap_time_s": Num(minimum=0), "max_track_violation_m": Num(minimum=0),
           "max_failure_streak": _COUNT},
          {"max_input_violation": Num(minimum=0), "max_input_violation_rel": Num(minimum=0),
           "max_tilt_rad": Num(minimum=0), "max_tilt_rate_rad_s": Num(minimum=0),
           "min_thrust": Num(), "max_thrust": Num()})
SOLVES = Obj({"count": _COUNT, "failed": _COUNT, "iterations": STATS, "solve_ms": STATS},
             {"call_ms": STATS, "deadline_misses": _COUNT, "failed_answers_applied": _COUNT,
              "failures_by_reason": MapOf(_COUNT), "deadline_ms": Num(null=True, minimum=0),
              "budget_ms": Num(null=True, minimum=0),
              "budget_misses": Num(whole=True, minimum=0, null=True), "gap_steps": STATS,
              "overhead_ms": STATS, "form_ms": STATS, "step_ms": STATS,
              **{f"solver_res_{r}": STATS for r in ("stat", "eq", "ineq", "comp")}})
PARAMS = Obj({key: Num(whole=True) for key in ("horizon", "safe_set_points", "laps")})
CASE = Obj(
    {"id": _TEXT, "controller": _TEXT, "solver": _TEXT_OR_NULL, "mode": _TEXT_OR_NULL,
     "profile": _TEXT_OR_NULL, "track": _TEXT, "constraints": _TEXT_OR_NULL, "status": _TEXT,
     "error": _TEXT_OR_NULL, "laps": ListOf(LAP), "solves": SOLVES},
    {"guarded": _TEXT_OR_NULL, "settings": MapOf(Anything(), null=True), "params": PARAMS,
     "on_failure": _TEXT_OR_NULL, "clock": MapOf(Anything(), null=True),
     "margin_m": Num(null=True, minimum=0), "safe_set_laps": Num(whole=True, minimum=1),
     "safe_set_from": _TEXT_OR_NULL, "plant": _TEXT, "form": _TEXT_OR_NULL,
     "model": _TEXT},
)
MACHINE = Obj({"cpu": _TEXT, "cores": Num(whole=True, null=True), "system": _TEXT,
               "release": _TEXT}, {"arch": _TEXT})
SWEEP = Obj({"points": _COUNT, "file": _TEXT, "ran_on": _TEXT, "parallel_load": Bool()})
LIMITS = Obj({}, {"max_excursion_m": Num(minimum=0), "max_lap_s": Num(minimum=0)})
"""A run's lap limits (``--max-excursion``, ``--max-lap-time``; absent from older files)."""
META = Obj(
    {"qpbench_version": _TEXT, "python": _TEXT, "numpy": _TEXT, "machine": MACHINE,
     "command": ListOf(_TEXT, min_len=1), "start_time": _TEXT},
    {"qpbench_commit": _TEXT_OR_NULL, "solver_versions": MapOf(_TEXT),
     "solver_builds": MapOf(MapOf(_TEXT)), "threads": Anything(),
     "parallel_load": Bool(), "jobs": Num(whole=True), "track": MapOf(Anything()),
     "sweep": SWEEP, "limits": LIMITS},
)
RESULTS = Obj({"meta": META, "cases": ListOf(CASE)})
"""What every reader of ``results.json`` (report, compare, resume) needs of it."""
