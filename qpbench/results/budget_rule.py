"""The budget map's rule: which points count, and whether their calls fit the budget.

A point *counts* when its case ended ``ok`` with every lap flown and completed, no lap
more than :data:`IN_TUBE_M` outside the tube, and at most :data:`FAILED_SHARE` of its
solves rejected by the harness's check. It flies *inside the budget* when both its p99
and its largest call time are within the budget: every step, not most of them.

Both the run (which points to time again by replay) and the report (the answers) judge by
these functions, read from a results entry alone.
"""

from __future__ import annotations

from typing import Any

from qpbench.results.laps import excursion, flown_last_lap

IN_TUBE_M = 0.1
"""Farthest outside the tube a counted point's drone may go, m (the tradeoff's margin)."""
FAILED_SHARE = 0.01
"""Most of a counted point's solves that may fail the harness's check (the tradeoff's)."""
KNOBS = {"horizon": "horizon N", "safe_set_points": "K_SS", "safe_set_laps": "safe-set laps"}
"""A budget grid's knobs, as each point's ``params`` names them, and as the report does."""


def why_not_counted(entry: dict[str, Any], laps: int) -> str | None:
    """Why a point does not count (one phrase), or None when it does."""
    if flown_last_lap(entry, laps) is None:
        if entry["status"] != "ok":
            error = entry.get("error")
            return f"status {entry['status']}" + (f": {error}" if error else "")
        return f"{len(entry['laps'])} of {laps} laps flown and finished"
    outside = excursion(entry)
    if outside > IN_TUBE_M:
        return f"{outside:.2f} m outside the tube"
    solves = entry["solves"]
    if solves["count"] and solves["failed"] > FAILED_SHARE * solves["count"]:
        return f"{solves['failed']} of {solves['count']} solves failed"
    return None


def closed_loop_ms(entry: dict[str, Any], key: str) -> float | None:
    """A point's closed-loop figure (``median``, ``p99``, ``max``) of time a step, ms.

    The backend call and the form's work around it (``step_ms``), or the call alone in
    files without it.
    """
    solves = entry["solves"]
    value = (solves.get("step_ms") or solves.get("call_ms") or {}).get(key)
    return None if value is None else float(value)


def inside(p99_ms: float | None, max_ms: float | None, budget_ms: float) -> bool:
    """Whether every call was within the budget (the p99 and the largest)."""
    return p99_ms is not None and max_ms is not None and max(p99_ms, max_ms) <= budget_ms


def group_of(entry: dict[str, Any]) -> tuple[str, str, str]:
    """A point's answer group: its solver, QP form and constraint form."""
    return (str(entry["solver"]), str(entry.get("form") or "sparse"),
            str(entry["constraints"]))


def ranked(entries: list[dict[str, Any]], laps: int) -> list[dict[str, Any]]:
    """The counted points among ``entries``, fastest last lap first.

    Equal laps go smallest QP first (N, then K_SS, then the safe set's laps): the answer
    is the cheapest configuration that flies its lap.
    """
    counted = [e for e in entries if why_not_counted(e, laps) is None]
    return sorted(counted, key=lambda e: (flown_last_lap(e, laps), _size(e)))


def _size(entry: dict[str, Any]) -> tuple[int, ...]:
    params = entry.get("params") or {}
    return tuple(int(params.get(knob, 1)) for knob in KNOBS)
