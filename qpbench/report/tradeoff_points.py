"""The tradeoff report's table of points: every point beside the exact reference's lap.

Each row is one point of the grid, in the grid's order (not the order the points finished
in): its status, its last lap against the reference's lap of the same number, how far it
went outside the tube, its failed solves and what they applied, its solver time a step
and its iterations.
"""

from __future__ import annotations

from typing import Any

from qpbench.report.tradeoff_answers import Entry, call, excursion
from qpbench.results.laps import last_lap_time


def points_table(doc: dict[str, Any]) -> list[str]:
    """The ``## Points`` section: one row per point of the tradeoff in ``doc``."""
    lines = ["## Points", "", "| case | axis | rung | status | last lap (s) | vs reference | "
             "most outside (m) | failed solves | answers applied / shifted | solver ms a step "
             "(call + form) median / p99 / max | median iterations |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    points = [c for c in doc["cases"] if isinstance(c.get("params"), dict)
              and c["params"].get("axis") in _AXES and c["solver"]]
    refs = {c["constraints"]: [lap["lap_time_s"] for lap in c["laps"]]
            for c in points if c["params"]["axis"] == "reference"}
    for c in sorted(points, key=_grid_order):
        lines.append(_point_row(c, refs.get(c["constraints"]),
                                int(doc["meta"]["tradeoff"]["spec"]["laps"])))
    return lines + [""]


_AXES = ("reference", "tolerance", "budget")


def _grid_order(c: Entry) -> tuple[str, str, str, int, float]:
    """Where a point's row goes: the grid's order, not the order the points finished in.

    Per QP form and constraint form the reference first, then each solver's ladders, the
    tolerances loose to tight and the budgets small to large.
    """
    p = c["params"]
    rung = -p["value"] if p["axis"] == "tolerance" and p["value"] is not None else \
        (p["value"] or 0.0)
    solver = "" if p["axis"] == "reference" else c["solver"]
    return p["form"], c["constraints"], solver, _AXES.index(p["axis"]), rung


def _point_row(c: Entry, ref_laps: list[float] | None, laps: int) -> str:
    """A point's row: its last lap beside the reference's lap of the same number.

    That is the last one, unless the point stopped early: then the row says which lap of
    how many it is.
    """
    p, s = c["params"], c["solves"]
    lap = last_lap_time(c)  # a lap that ended outside the tube is no lap time
    number = len(c["laps"])
    ref = ref_laps[number - 1] if ref_laps and 0 < number <= len(ref_laps) else None
    versus = "-" if lap is None or not ref else f"{(lap - ref) / ref:+.2%}"
    shown = "-" if lap is None else f"{lap:.2f}" + ("" if number == laps else
                                                     f" (lap {number} of {laps})")
    reasons = ", ".join(f"{k} {v}" for k, v in sorted(s.get("failures_by_reason", {}).items()))
    applied = s.get("failed_answers_applied", 0)
    iters = s["iterations"].get("median")
    form = "" if p.get("form", "sparse") == "sparse" else f"/{p['form']}"
    return (f"| {c['solver']}/{c['constraints']}{form} | {p['axis']} | "
            f"{rung_text(p['value'], p['axis'])} "
            f"| {_status(c)} | {shown} | {versus} | "
            f"{excursion(c):.3f} | {s['failed']}{f' ({reasons})' if reasons else ''} | "
            f"{applied} / {s['failed'] - applied} | {ms_text(call(c, 'median'))} / "
            f"{ms_text(call(c, 'p99'))} / {ms_text(call(c, 'max'))} | "
            f"{'-' if iters is None else f'{iters:g}'} |")


def _status(c: Entry) -> str:
    """A point's status, with why it failed (shortened, one table cell)."""
    if not c["error"]:
        return str(c["status"])
    why = " ".join(str(c["error"]).replace("|", "/").split())
    return f"{c['status']}: {why if len(why) <= 60 else why[:57] + '...'}"


def rung_text(value: float | None, axis: str) -> str:
    """A rung as the tables write it; none is ``none sufficient``."""
    if value is None:
        return "none sufficient"
    return f"{int(value)}" if axis == "budget" else f"{value:g}"


def ms_text(value: float | None) -> str:
    """Milliseconds to two decimals, ``-`` for none."""
    return "-" if value is None else f"{value:.2f}"
