"""Figures of the choice's evidence: accuracy against time, call time per lap and along it.

- :func:`accuracy_vs_time`: per replayed sequence, each backend and profile's median call
  against its median first-input error (whiskers to the p99 call and the worst error);
- :func:`calls_per_lap`: per LMPC case, the median and p99 call of each lap;
- :func:`calls_along_lap`: each shown lap's call per step against the path length s,
  the track's arcs shaded, to see whether the slow calls cluster at corners.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from qpbench.report.figures import blank_figure, save_figure, unwrapped
from qpbench.report.inputs import SolveTable
from qpbench.report.lap_figures import Flown
from qpbench.report.palette import solver_colour
from qpbench.world.geometry import Centreline
from qpbench.world.track import Track

_MARKERS = {"default": "o", "low": "v", "mid": "s", "high": "^"}


def _point(e: dict[str, Any]) -> tuple[float, float, float, float] | None:
    """(median call, p99 call, median u0 error, max u0 error) of a replay entry, if finite."""
    values = (e["call_ms"]["median"], e["call_ms"]["p99"], e["u0_error"].get("median"),
              e["u0_error"]["max"])
    if any(not isinstance(v, (int, float)) or not np.isfinite(v) for v in values):
        return None
    return tuple(float(v) for v in values)  # type: ignore[return-value]


def accuracy_vs_time(replays: list[dict[str, Any]], colours: dict[str | None, str],
                     path: Path) -> Path:
    """Call time against first-input error, per backend and profile, a panel per sequence."""
    fig = blank_figure(4.2 * len(replays) + 1.0, 4.2)
    axes = fig.subplots(1, len(replays), squeeze=False)[0]
    for ax, replay in zip(axes, replays):
        for e in replay["entries"]:
            point = _point(e) if e["status"] == "ok" else None
            if point is None:
                continue
            med, p99, err, worst = (max(v, 1e-12) for v in point)
            ax.errorbar([med], [err], xerr=[[0.0], [p99 - med]], yerr=[[0.0], [worst - err]],
                        fmt=_MARKERS.get(e.get("profile", ""), "o"), capsize=2,
                        color=solver_colour(e.get("solver")), label=e["id"])
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("call median, whisker to p99 (ms)")
        ax.set_title(f"{replay['meta'].get('trace', {}).get('id', '?')}", fontsize=8)
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=6)
    axes[0].set_ylabel("|u0 - u0_ref| median, whisker to max")
    fig.suptitle("Accuracy against time on the replayed QPs (lower left is better)")
    return save_figure(fig, path)


def calls_per_lap(cases: list[dict[str, Any]], tables: dict[str, SolveTable],
                  colours: dict[str | None, str], path: Path) -> Path:
    """Median (solid) and p99 (dotted) backend call of each LMPC lap, a line per case."""
    fig = blank_figure(7.5, 4.2)
    ax = fig.subplots()
    for c in cases:
        t = tables.get(c["id"])
        if c["controller"] != "lmpc" or t is None or not np.isfinite(t.lap).any():
            continue
        laps = np.unique(t.lap[np.isfinite(t.lap)])
        med = [np.median(t.call_ms[t.lap == lap]) for lap in laps]
        p99 = [np.quantile(t.call_ms[t.lap == lap], 0.99) for lap in laps]
        colour = solver_colour(c.get("solver"))
        ax.plot(laps, med, marker="o", ms=3, color=colour, label=f"{c['id']} median")
        ax.plot(laps, p99, ls=":", color=colour, label=f"{c['id']} p99")
    ax.axhline(50.0, color="k", ls=":", lw=1, label="50 ms sampling period")
    ax.set_yscale("log")
    ax.set_xlabel("LMPC lap")
    ax.set_ylabel("backend call (ms)")
    ax.set_title("Call time per LMPC lap")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=6)
    return save_figure(fig, path)


def _shade_arcs(ax: Any, track: Track) -> None:
    starts = Centreline(track).segment_starts
    for seg, s0 in zip(track.segments, starts):
        if seg.is_arc:
            ax.axvspan(s0, s0 + seg.length, color="0.9", zorder=0)


def calls_along_lap(laps: list[Flown], steps: dict[str, np.ndarray],
                    colours: dict[str | None, str], track: Track, path: Path) -> Path:
    """Each lap's call per step against path length s, a panel per controller; arcs shaded.

    ``steps`` maps a lap's label to its calls in ms, one per step from the lap's start.
    """
    shown = [lap for lap in laps if lap.label in steps]
    panels = sorted({lap.controller for lap in shown}, key=["mpc", "lmpc"].index)
    fig = blank_figure(7.5, 2.6 * max(1, len(panels)) + 0.6)
    axes = fig.subplots(max(1, len(panels)), 1, sharex=True, squeeze=False)[:, 0]
    for ax, controller in zip(axes, panels):
        _shade_arcs(ax, track)
        for lap in (f for f in shown if f.controller == controller):
            s = unwrapped(lap.traces["s"], track.length)
            calls = steps[lap.label][: s.size]
            ax.plot(s[: calls.size], calls, lw=0.8, color=solver_colour(lap.solver),
                    label=lap.label)
        ax.set_yscale("log")
        ax.set_ylabel(f"{controller.upper()} call (ms)")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=6, loc="upper right")
    axes[-1].set_xlabel("path length s (m); shaded: arcs")
    fig.suptitle("Backend call along the lap: do slow calls cluster at corners?")
    return save_figure(fig, path)
