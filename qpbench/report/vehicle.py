"""The report's section on the vehicle's bounds: the tilt, tilt rate and thrust each case flew.

Shown for a run of the ``ltv`` model, whose QPs carry the bounds of the plant file
(``meta.plant.params``): per case, the largest tilt (pitch or roll) and tilt rate and the
least and most thrust over its laps, beside the bounds, and whether every lap held them
within the harness's row rule (1e-3 of the bound's size, the accuracy every answer is
judged to). A run of the paper's model has no such bounds (its state box allows 50 rad)
and no section; older results, whose laps lack the figures, show ``-``.
"""

from __future__ import annotations

from typing import Any

ROW_TOLERANCE = 1e-3
"""A bound held within this share of its size counts as held (the harness's row rule)."""
FIGURES = ("max_tilt_rad", "max_tilt_rate_rad_s", "min_thrust", "max_thrust")


def _bounds(meta: dict[str, Any]) -> dict[str, float] | None:
    """The plant file's bounds of an ``ltv`` run, or None."""
    world, plant = meta.get("world"), meta.get("plant")
    if not (isinstance(world, dict) and world.get("model") == "ltv" and isinstance(plant, dict)):
        return None
    params = plant.get("params")
    keys = ("max_tilt", "max_tilt_rate", "max_thrust")
    if not isinstance(params, dict) or not all(
            isinstance(params.get(k), (int, float)) and not isinstance(params.get(k), bool)
            for k in keys):
        return None
    return {k: float(params[k]) for k in keys}


def _flown(laps: list[dict[str, Any]]) -> dict[str, float] | None:
    """The case's extremes over its laps, or None where its laps lack them."""
    if not laps or not all(all(isinstance(lap.get(k), (int, float)) for k in FIGURES)
                           for lap in laps):
        return None
    return {"max_tilt_rad": max(lap["max_tilt_rad"] for lap in laps),
            "max_tilt_rate_rad_s": max(lap["max_tilt_rate_rad_s"] for lap in laps),
            "min_thrust": min(lap["min_thrust"] for lap in laps),
            "max_thrust": max(lap["max_thrust"] for lap in laps)}


def held(flown: dict[str, float], bounds: dict[str, float]) -> bool:
    """Whether the extremes flown keep every bound within :data:`ROW_TOLERANCE` of its size."""
    tilt, rate, thrust = bounds["max_tilt"], bounds["max_tilt_rate"], bounds["max_thrust"]
    return (flown["max_tilt_rad"] <= tilt + ROW_TOLERANCE * max(1.0, tilt)
            and flown["max_tilt_rate_rad_s"] <= rate + ROW_TOLERANCE * max(1.0, rate)
            and flown["min_thrust"] >= -ROW_TOLERANCE * max(1.0, thrust)
            and flown["max_thrust"] <= thrust + ROW_TOLERANCE * max(1.0, thrust))


def vehicle_section(cases: list[dict[str, Any]], meta: dict[str, Any]) -> list[str]:
    """The section's lines (none for a run without the vehicle's bounds)."""
    bounds = _bounds(meta)
    if bounds is None:
        return []
    lines = ["## The vehicle's bounds", "",
             f"The QPs hold pitch and roll within {bounds['max_tilt']:g} rad, their rates "
             f"within {bounds['max_tilt_rate']:g} rad/s and the thrust input from 0 to "
             f"{bounds['max_thrust']:g} (the plant file's). What each case flew, over its "
             f"laps; held: every bound within {ROW_TOLERANCE:g} of its size.", "",
             "| case | largest tilt, rad | largest tilt rate, rad/s | least thrust | "
             "most thrust | held |", "|---|---|---|---|---|---|"]
    for c in cases:
        flown = _flown(c.get("laps") or [])
        if flown is None:
            lines.append(f"| {c['id']} | - | - | - | - | - |")
            continue
        lines.append(f"| {c['id']} | {flown['max_tilt_rad']:.4f} | "
                     f"{flown['max_tilt_rate_rad_s']:.3f} | {flown['min_thrust']:.4f} | "
                     f"{flown['max_thrust']:.3f} | {'yes' if held(flown, bounds) else 'no'} |")
    return [*lines, ""]
