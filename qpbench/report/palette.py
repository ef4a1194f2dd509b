"""One colour per solver, the same in every figure of every report.

A solver's colour depends on its name alone, never on which other solvers a run has or
on the order they were named in, so PIQP is orange in the learning curves, the lap
figures, the call-time figures, the replays' performance profile, a sweep's, a tradeoff's
and a history's figures, and in the next run's too. Lines of one solver within a figure
(its cases of each constraint form, mode or profile) keep its colour and differ by dash
(:func:`line_styles`).
"""

from __future__ import annotations

import zlib
from collections.abc import Iterable

LQR_COLOUR = "0.2"
"""The colour of the LQR lap (no solver)."""
SOLVER_COLOURS: dict[str, str] = {
    "clarabel": "tab:green",
    "daqp": "tab:olive",
    "hpipm": "tab:brown",
    "hpipm-casadi": "tab:pink",
    "osqp": "tab:blue",
    "piqp": "tab:orange",
    "proxsuite": "tab:purple",
    "qpalm": "tab:red",
    "qpoases": "tab:cyan",
}
"""Every native backend's colour (tests/test_palette.py checks each registered one has its
own). ``qpsolvers:NAME`` takes its native twin's, so the two routes to one solver match."""
SPARE_COLOURS = ("tab:gray", "#17becf", "#1a55a3", "#8c6d31", "#7b4173",
                 "#637939", "#e7969c", "#393b79", "#ad494a")
"""Colours for the solvers without one of their own, picked by a stable hash of the name."""
DASHES = ("-", "--", ":", "-.")
"""A solver's second, third and fourth line in one figure."""
CONTROLLERS = ("lqr", "mpc", "lmpc")
ALIASES = {"proxqp": "proxsuite"}
"""qpsolvers' names of a native backend of another name."""


def solver_colour(solver: str | None) -> str:
    """The colour of ``solver`` (a backend name; None for the LQR lap)."""
    if not solver:
        return LQR_COLOUR
    name = solver.removeprefix("qpsolvers:")
    name = ALIASES.get(name, name)
    if name in SOLVER_COLOURS:
        return SOLVER_COLOURS[name]
    return SPARE_COLOURS[zlib.crc32(name.encode()) % len(SPARE_COLOURS)]


def label_solver(label: str) -> str | None:
    """The solver a figure's label names.

    A case id ``controller/solver/...`` (None for LQR's), or a replay's
    ``solver/mode/profile``.
    """
    parts = label.split("/")
    if parts[0] in CONTROLLERS:
        return parts[1] if len(parts) > 1 and parts[1] not in ("", "None") else None
    return parts[0] or None


def line_styles(labels: Iterable[str]) -> dict[str, tuple[str, str]]:
    """Each label's (colour, dash): its solver's colour, a new dash per line of a solver."""
    seen: dict[str | None, int] = {}
    styles = {}
    for label in labels:
        solver = label_solver(label)
        count = seen.get(solver, 0)
        seen[solver] = count + 1
        styles[label] = (solver_colour(solver), DASHES[count % len(DASHES)])
    return styles
