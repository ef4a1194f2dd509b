r"""The report's section on multi-lap safe sets: lap times and call-time growth with L K_SS.

When a run flies LMPC with several safe-set sizes (``--safe-set-laps 1,2,4,8``), each
solver setting's median backend call is drawn against the number of safe-set points
:math:`L K_{SS}` on log-log axes, with the growth exponent *b* of a least-squares fit of
:math:`\log t = a + b \log (L K_{SS})` over the sizes the run has.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np

from qpbench.report.figures import blank_figure, save_figure
from qpbench.report.palette import line_styles
from qpbench.results.laps import finished_times, last_lap_time

PAPER_K_SS = 60
"""K_SS when the run's command does not name another (the paper's, qpbench's default)."""


def safe_set_points(meta: dict[str, Any]) -> int:
    """K_SS of the run: ``--safe-set-points`` of its stored command, else 60."""
    command = meta.get("command")
    if isinstance(command, list):
        for i, token in enumerate(command):
            found = re.fullmatch(r"--safe-set-points(?:=(\d+))?", str(token))
            if found and (found.group(1) or (i + 1 < len(command)
                                             and str(command[i + 1]).isdigit())):
                return int(found.group(1) or command[i + 1])
    return PAPER_K_SS


def _setting(case: dict[str, Any]) -> str:
    """A case's id without its safe-set size: what the growth is measured along."""
    return re.sub(r"/L\d+$", "", case["id"])


def growth(cases: list[dict[str, Any]], K: int) -> dict[str, list[tuple[int, float]]]:
    """Per solver setting with two sizes or more: (L K_SS, median call ms), by size."""
    series: dict[str, list[tuple[int, float]]] = {}
    for c in cases:
        median = (c.get("solves", {}).get("call_ms") or {}).get("median")
        if c["controller"] == "lmpc" and c["laps"] and median is not None:
            series.setdefault(_setting(c), []).append((c.get("safe_set_laps", 1) * K, median))
    return {k: sorted(v) for k, v in series.items() if len({n for n, _ in v}) > 1}


def exponent(points: list[tuple[int, float]]) -> float:
    """The least-squares slope of log(call) against log(points)."""
    x, y = (np.log([p[i] for p in points]) for i in (0, 1))
    return float(np.polyfit(x, y, 1)[0])


def growth_figure(series: dict[str, list[tuple[int, float]]], path: Path) -> Path:
    """Median call against L K_SS per solver setting, log-log, with each fitted exponent."""
    fig = blank_figure(7.0, 4.2)
    ax = fig.subplots()
    styles = line_styles(series)
    for label, points in series.items():
        n, t = zip(*points)
        colour, dash = styles[label]
        ax.plot(n, t, marker="o", ms=4, lw=1.2, label=f"{label} (b = {exponent(points):.2f})",
                color=colour, ls=dash)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("safe-set points L x K_SS")
    ax.set_ylabel("median backend call (ms)")
    ax.set_title("LMPC call time against the safe set's size")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    return save_figure(fig, path)


def growth_figures(cases: list[dict[str, Any]], meta: dict[str, Any],
                   fig_dir: Path) -> dict[str, Path]:
    """``{"growth": PNG}`` when the run flew several safe-set sizes, else nothing."""
    series = growth(cases, safe_set_points(meta))
    return {"growth": growth_figure(series, fig_dir / "safe_set_growth.png")} if series else {}


def growth_section(cases: list[dict[str, Any]], meta: dict[str, Any]) -> list[str]:
    """The table of each size's laps and calls, and each setting's exponent."""
    K = safe_set_points(meta)
    series = growth(cases, K)
    if not series:
        return []
    lines = ["## Multi-lap safe sets", "",
             f"LMPC with the K_SS = {K} nearest points of each of L laps (`--safe-set-laps`): "
             "lambda has L x K_SS weights. Call times are the closed loop's (each case "
             "flies its own laps).", "",
             "| case | L | points | last lap s | best lap s | max out m | call median / p99 ms |",
             "|---|---|---|---|---|---|---|"]
    for c in (c for c in cases if c["controller"] == "lmpc" and _setting(c) in series):
        times, last = finished_times(c), last_lap_time(c)
        out = max(lap["max_track_violation_m"] for lap in c["laps"])
        call = c["solves"].get("call_ms") or {}
        L = c.get("safe_set_laps", 1)
        lines.append(f"| {c['id']} | {L} | {L * K} | {_s(last)} | {_s(min(times, default=None))} | "
                     f"{out:.3f} | {call.get('median', float('nan')):.2f} / "
                     f"{call.get('p99') or float('nan'):.2f} |")
    lines.append("")
    for label, points in series.items():
        sizes = ", ".join(str(n // K) for n, _ in points)
        lines.append(f"- {label}: median call grows as (L K_SS)^{exponent(points):.2f}, "
                     f"fitted over L = {sizes}")
    return [*lines, ""]


def _s(seconds: float | None) -> str:
    """A lap time in a table cell: ``-`` for none."""
    return "-" if seconds is None else f"{seconds:.2f}"
