"""Which cases of a group can be recommended, and why the others cannot.

A case is *eligible* when it ran to its end, at least :data:`SUCCESS_NEEDED` of its
solves passed the harness's rule (:mod:`qpbench.measure.acceptance`) and its last lap is
no more than :data:`LAP_SLACK` slower than its group's best last lap.
"""

from __future__ import annotations

from typing import Any

SUCCESS_NEEDED = 0.99
"""Share of solves within tolerance a solver needs to be recommended."""
LAP_SLACK = 0.02
"""How much slower than the best lap of its group a recommended solver's last lap may be."""
EXCURSION_NOTED_M = 0.1
"""Excursions beyond this are named beside a lap time."""

Case = dict[str, Any]


def success_rate(case: Case) -> float:
    """Share of a case's solves within tolerance (0 for a case that solved nothing)."""
    s = case["solves"]
    return 1.0 - s["failed"] / s["count"] if s["count"] else 0.0


def call_ms(case: Case, key: str) -> float:
    """A statistic of the solver's time in a step, what the choice ranks.

    The backend call plus, on the condensed and stage-wise forms, the form's work around it
    (condensing the step's values, expanding the answer): ``step_ms``. Files without it
    give the call alone (``call_ms``), older ones the solve time.
    """
    solves = case["solves"]
    stats = solves.get("step_ms") or solves.get("call_ms") or solves["solve_ms"]
    value = stats.get(key)
    return float("inf") if value is None else float(value)


def last_lap(case: Case) -> float | None:
    """A finished case's last lap time (None when it did not finish)."""
    laps = case["laps"]
    return laps[-1]["lap_time_s"] if laps and case["status"] == "ok" else None


def excursion(case: Case) -> float:
    """The largest excursion outside the tube over a case's laps, in metres."""
    return max((lap["max_track_violation_m"] for lap in case["laps"]), default=0.0)


def main_reason(case: Case) -> str:
    """The commonest failure reason of a case, with its count, or ''."""
    reasons = case["solves"].get("failures_by_reason") or {}
    if not reasons:
        return ""
    kind = max(sorted(reasons), key=lambda k: reasons[k])
    return f"; mostly {kind} ({reasons[kind]} of {case['solves']['count']})"


def why_out(case: Case, best_lap: float | None) -> str | None:
    """Why ``case`` is not eligible, with the figure that missed, or None when it is."""
    lap, rate = last_lap(case), success_rate(case)
    if lap is None:
        return f"status {case['status']}" + (f": {case['error']}" if case["error"] else "")
    if rate < SUCCESS_NEEDED:
        return (f"{rate:.1%} of solves accepted, needs {SUCCESS_NEEDED:.0%}"
                f"{main_reason(case)}")
    if best_lap is not None and lap > best_lap * (1 + LAP_SLACK):
        return (f"last lap {lap:.2f} s, {lap - best_lap:.2f} s slower than the best "
                f"{best_lap:.2f} s (allows {LAP_SLACK:.0%})")
    return None
