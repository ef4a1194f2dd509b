"""A results file's lap times: a lap that did not finish has none.

A lap that stalled or left the tube has only the time it flew; every table and figure of
the report reads lap times through here.
"""

from __future__ import annotations

from typing import Any


def lap_time(lap: dict[str, Any]) -> float | None:
    """The lap's time, or None where it did not finish.

    Files without ``completed`` hold finished laps only.
    """
    return float(lap["lap_time_s"]) if lap.get("completed", True) else None


def finished_times(case: dict[str, Any]) -> list[float]:
    """The times of the case's finished laps, in order."""
    return [t for t in map(lap_time, case["laps"]) if t is not None]


def last_lap_time(case: dict[str, Any]) -> float | None:
    """The case's last lap's time: None with no lap, or where the last did not finish."""
    return lap_time(case["laps"][-1]) if case["laps"] else None


def flown_last_lap(entry: dict[str, Any] | None, laps: int) -> float | None:
    """The last lap's time of a case that flew all ``laps`` laps and ended ok, else None."""
    if entry is None or entry["status"] != "ok" or len(entry["laps"]) != laps or \
            not all(lap.get("completed", True) for lap in entry["laps"]):
        return None
    return float(entry["laps"][-1]["lap_time_s"])


def excursion(entry: dict[str, Any]) -> float:
    """The farthest the drone went outside the tube over the case's laps (0 with none)."""
    return max((lap["max_track_violation_m"] for lap in entry["laps"]), default=0.0)
