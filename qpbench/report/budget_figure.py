"""The budget map's figure: last lap against p99 call time, one curve per solver and form.

Every counted point is a marker at its closed-loop p99; a replayed point is drawn again,
hollow, at its best-of-repeats p99. Each curve is the front of the group's closed-loop
points that none beats on both (:func:`~qpbench.report.tradeoff_figures.front_of`). The
budget is a vertical line; the time-optimal lap of each tube margin, a horizontal dashed
one: the floor.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from qpbench.report.budget_answers import REPLAY, Entry, timing_of
from qpbench.report.figures import blank_figure, save_figure
from qpbench.report.palette import line_styles
from qpbench.report.tradeoff_figures import finish_axes, front_of
from qpbench.results.budget_rule import closed_loop_ms, group_of, ranked
from qpbench.results.laps import flown_last_lap


def lap_vs_p99(cases: list[Entry], laps: int, budget_ms: float, source: str,
               replays: dict[str, Any], floors: dict[str, float], path: Path) -> Path:
    """Draw the figure into ``path``; ``floors`` are the optimal laps by their label."""
    fig = blank_figure(7.5, 4.8)
    ax = fig.subplots()
    groups: dict[tuple[str, str, str], list[Entry]] = {}
    for entry in cases:
        if entry.get("solver"):
            groups.setdefault(group_of(entry), []).append(entry)
    styles = line_styles("/".join(key) for key in groups)  # a solver's colour, a dash a form
    for key, entries in groups.items():
        _draw_group(ax, "/".join(key), styles["/".join(key)], ranked(entries, laps), laps,
                    source, replays)
    ax.axvline(budget_ms, color="r", lw=1, ls="-", alpha=0.7)
    ax.annotate(f"budget {budget_ms:g} ms", (budget_ms, 0.98), fontsize=7, color="r",
                xycoords=("data", "axes fraction"), ha="right", va="top", rotation=90)
    for label, floor in floors.items():
        ax.axhline(floor, ls="--", lw=1, color="k", alpha=0.6)
        ax.annotate(label, (0.01, floor), fontsize=7, xycoords=("axes fraction", "data"),
                    va="bottom")
    ax.set_xscale("log")
    ax.set_xlabel("p99 call time, ms (dots: closed loop; rings: best-of-repeats replay)"
                  if source == REPLAY else "p99 call time, closed loop (ms)")
    ax.set_ylabel("last lap (s)")
    finish_axes(ax)
    return save_figure(fig, path)


def _draw_group(ax: Any, label: str, style: tuple[str, str], counted: list[Entry], laps: int,
                source: str, replays: dict[str, Any]) -> None:
    """One group's counted points, the front of its closed-loop ones, and its replayed rings."""
    color, dash = style
    closed = [(closed_loop_ms(e, "p99"), flown_last_lap(e, laps)) for e in counted]
    closed_pts = [(x, y) for x, y in closed if x is not None and y is not None]
    front = front_of(closed_pts)
    if front:
        ax.plot([x for x, _ in front], [y for _, y in front], drawstyle="steps-post",
                color=color, ls=dash, lw=1.3, label=label)
        ax.scatter([x for x, _ in closed_pts], [y for _, y in closed_pts], s=16,
                   color=color, alpha=0.6)
    judged = [(t.p99_ms, flown_last_lap(e, laps)) for e in counted
              if (t := timing_of(e, source, replays)) is not None]
    judged_pts = [(x, y) for x, y in judged if x is not None and y is not None]
    if source == REPLAY and judged_pts:
        ax.scatter([x for x, _ in judged_pts], [y for _, y in judged_pts], s=40,
                   facecolors="none", edgecolors=color)
