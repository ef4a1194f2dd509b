"""The budget map's answers, read from its results: the best lap inside the budget, and why.

Per solver, QP form and constraint form, the answer is the fastest last lap among the
points that count (:func:`~qpbench.results.budget_rule.why_not_counted`) whose p99 and
largest call both fit the budget; equal laps go to the smallest QP. The calls judged are
those the map's timing names (``meta.budget.timing.source``): the closed loop's, or the
best-of-repeats replay of the point (``meta.budget.replays``), where a point not replayed
has no verdict.

Why the gap: each knob's effect on the last lap is the largest spread of last laps over
the knob's values among counted points that differ in that knob alone (same solver, forms
and other knobs); the laps flown, the spread between the lap halfway and the last lap of
each counted point.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

from qpbench.results.budget_rule import (
    KNOBS,
    closed_loop_ms,
    group_of,
    inside,
    ranked,
    why_not_counted,
)
from qpbench.results.laps import flown_last_lap

Entry = dict[str, Any]
REPLAY = "replay"
"""The timing source of a map whose closed-loop timing was noisy."""


@dataclass(frozen=True)
class Timing:
    """A point's p99 and largest call, ms, and where they come from."""

    p99_ms: float | None
    max_ms: float | None
    source: str


@dataclass(frozen=True)
class Answer:
    """One group's answer: its best point inside the budget, or why there is none."""

    solver: str
    form: str
    constraints: str
    entry: Entry | None
    lap_s: float | None
    timing: Timing | None
    closed_loop: Timing | None
    why_none: str | None


def timing_of(entry: Entry, source: str, replays: dict[str, Any]) -> Timing | None:
    """The calls the verdict judges: the closed loop's, or the point's replay (or None)."""
    if source != REPLAY:
        return Timing(closed_loop_ms(entry, "p99"), closed_loop_ms(entry, "max"), source)
    best = (replays.get(entry["id"]) or {}).get("best_call_ms")
    if not isinstance(best, dict):
        return None
    return Timing(best.get("p99"), best.get("max"), source)


def answers(cases: list[Entry], laps: int, budget_ms: float, source: str,
            replays: dict[str, Any]) -> list[Answer]:
    """Each group's answer, in the order its first point appears."""
    groups: dict[tuple[str, str, str], list[Entry]] = {}
    for entry in cases:
        if entry.get("solver"):
            groups.setdefault(group_of(entry), []).append(entry)
    return [_answer(key, entries, laps, budget_ms, source, replays)
            for key, entries in groups.items()]


def _answer(key: tuple[str, str, str], entries: list[Entry], laps: int, budget_ms: float,
            source: str, replays: dict[str, Any]) -> Answer:
    counted = ranked(entries, laps)
    for entry in counted:
        timing = timing_of(entry, source, replays)
        if timing is not None and inside(timing.p99_ms, timing.max_ms, budget_ms):
            closed = timing_of(entry, "closed loop", replays)
            return Answer(*key, entry, flown_last_lap(entry, laps), timing, closed, None)
    return Answer(*key, None, None, None, None, _why_none(entries, counted, laps, source,
                                                          replays))


def _why_none(entries: list[Entry], counted: list[Entry], laps: int, source: str,
              replays: dict[str, Any]) -> str:
    """Why a group has no answer, in one phrase."""
    if not counted:
        reasons = [why_not_counted(e, laps) or "" for e in entries]
        common = Counter(reasons).most_common(1)[0][0]  # ties: the first point's
        return f"none of its {len(entries)} points counts (e.g. {common})"
    timed = [(t.p99_ms, t.max_ms, e) for e in counted
             if (t := timing_of(e, source, replays)) is not None and t.p99_ms is not None]
    if not timed:
        return f"none of its {len(counted)} counted points was timed by replay"
    p99, most, entry = min(timed, key=lambda t: max(t[0], t[1] or math.inf))
    untimed = len(counted) - len(timed)
    rest = f" ({untimed} slower counted points not replayed)" if untimed else ""
    return (f"no timed point fits{rest}: the closest, {config(entry)}, has p99 "
            f"{p99:.1f} ms and max {most:.1f} ms")


SYMBOLS = {"horizon": "N", "safe_set_points": "K_SS", "safe_set_laps": "L"}
"""Each knob's symbol in a configuration (L: the safe set's laps)."""


def config(entry: Entry) -> str:
    """A point's configuration in symbols: ``N = 30, K_SS = 60, L = 1``."""
    params = entry.get("params") or {}
    return ", ".join(f"{SYMBOLS[k]} = {params.get(k, '?')}" for k in KNOBS)


@dataclass(frozen=True)
class KnobEffect:
    """How far one knob moved the last lap, s, over the grid's own points."""

    knob: str
    largest_s: float
    median_s: float
    comparisons: int
    fastest_value: str
    """Where the fastest lap of the largest spread was: ``horizon N = 10``."""


def knob_effects(cases: list[Entry], laps: int) -> list[KnobEffect]:
    """Each knob's effect (and the laps flown), largest first; knobs never varied left out."""
    counted = [e for e in cases if e.get("solver") and why_not_counted(e, laps) is None]
    effects = [_knob(knob, counted, laps) for knob in KNOBS]
    effects.append(_laps_flown(counted, laps))
    found = [e for e in effects if e is not None]
    return sorted(found, key=lambda e: -e.largest_s)


def _knob(knob: str, counted: list[Entry], laps: int) -> KnobEffect | None:
    rows: dict[tuple[Any, ...], list[tuple[float, Any]]] = {}
    for e in counted:
        params = e["params"]
        rest = (group_of(e), *(params.get(k) for k in KNOBS if k != knob))
        rows.setdefault(rest, []).append((float(flown_last_lap(e, laps) or 0.0),
                                          params.get(knob)))
    spreads = [(max(r)[0] - min(r)[0], min(r)[1]) for r in rows.values() if len(r) > 1]
    return _effect(KNOBS[knob], spreads)


def _laps_flown(counted: list[Entry], laps: int) -> KnobEffect | None:
    """The last lap against the lap halfway: what flying twice as many laps bought."""
    if laps < 2:
        return None
    half = math.ceil(laps / 2)
    spreads = [(abs(float(e["laps"][half - 1]["lap_time_s"]) - float(e["laps"][-1]
                                                                     ["lap_time_s"])), laps)
               for e in counted]
    return _effect(f"laps flown (lap {half} against lap {laps})", spreads)


def _effect(name: str, spreads: Iterable[tuple[float, Any]]) -> KnobEffect | None:
    found = sorted(spreads, key=lambda s: s[0])
    if not found:
        return None
    largest, value = found[-1]
    value = f"{name} = {value}"
    median = found[len(found) // 2][0] if len(found) % 2 else \
        (found[len(found) // 2 - 1][0] + found[len(found) // 2][0]) / 2
    return KnobEffect(name, largest, median, len(found), value)


def gap_percent(lap_s: float, optimal_s: float) -> float:
    """How far a lap is above the time-optimal lap, per cent of it."""
    return 100.0 * (lap_s - optimal_s) / optimal_s
