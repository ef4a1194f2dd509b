"""The paper's lap figures for every solver: Fig. 1 (3D, with the tube), Fig. 3 and Fig. 4.

Each flown lap is a :class:`Flown`: its controller, its solver (None for LQR) and its
traces. Every solver keeps one colour in every figure (:mod:`qpbench.report.palette`);
Figs. 3 and 4 are small multiples, one panel per controller, one line per solver.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from qpbench.report.figures import blank_figure, save_figure, unwrapped
from qpbench.report.palette import LQR_COLOUR, solver_colour
from qpbench.world.geometry import Centreline
from qpbench.world.track import Track


@dataclass(frozen=True)
class Flown:
    """One lap a figure draws."""

    label: str
    controller: str
    solver: str | None
    traces: dict[str, np.ndarray]


def solver_colours(solvers: Sequence[str | None]) -> dict[str | None, str]:
    """Each solver's colour (:func:`qpbench.report.palette.solver_colour`), and LQR's."""
    colours: dict[str | None, str] = {None: LQR_COLOUR}
    colours.update({name: solver_colour(name) for name in solvers if name})
    return colours


def _tube_edges(centre: Centreline, half: tuple[float, float], inset: float,
                s: np.ndarray) -> list[np.ndarray]:
    """The four corner lines of the tube's rectangular cross-section, ``inset`` inside."""
    hw, hh = half[0] - inset, half[1] - inset
    return [centre.to_world(s, np.full_like(s, a * hw), np.full_like(s, b * hh))
            for a in (-1, 1) for b in (-1, 1)]


def _equal_axes(ax: object, points: np.ndarray) -> None:
    """Equal scales on the three axes of a 3D plot holding ``points``."""
    low, high = points.min(axis=0), points.max(axis=0)
    centre, radius = (low + high) / 2, max(float((high - low).max()) / 2, 1e-6)
    for setter, c in zip(("set_xlim", "set_ylim", "set_zlim"), centre):
        getattr(ax, setter)(c - radius, c + radius)
    ax.set_box_aspect((1, 1, 1))  # type: ignore[attr-defined]


def track_3d(track: Track, laps: list[Flown], colours: dict[str | None, str],
             margin_m: float | None, path: Path) -> Path:
    """Fig. 1: the centreline, the tube's edges (and the ``safe`` margin), every lap flown."""
    centre = Centreline(track)
    s = np.linspace(0.0, centre.length, 1000)
    fig = blank_figure(8.0, 6.5)
    ax = fig.add_subplot(projection="3d")
    p = centre.evaluate(s)[0]
    ax.plot(p[:, 0], p[:, 1], p[:, 2], color="0.5", lw=0.8, ls="--", label="centreline")
    edges = _tube_edges(centre, (track.half_width, track.half_height), 0.0, s)
    for i, edge in enumerate(edges):
        ax.plot(edge[:, 0], edge[:, 1], edge[:, 2], color="0.6", lw=0.6,
                label="tube edges" if i == 0 else None)
    if margin_m:
        inner = _tube_edges(centre, (track.half_width, track.half_height), margin_m, s)
        for i, edge in enumerate(inner):
            ax.plot(edge[:, 0], edge[:, 1], edge[:, 2], color="0.6", lw=0.5, ls=":",
                    label=f"safe margin ({margin_m:g} m)" if i == 0 else None)
    styles = {"lqr": "-", "mpc": "--", "lmpc": "-"}
    for lap in laps:
        pos = lap.traces["position"]
        ax.plot(pos[:, 0], pos[:, 1], pos[:, 2], lw=1.1, ls=styles.get(lap.controller, "-"),
                color=colours.get(lap.solver, LQR_COLOUR), label=lap.label)
    ax.scatter([0.0], [0.0], [0.0], color="k", s=20, label="start / finish")
    _equal_axes(ax, np.vstack(edges))
    ax.set_xlabel("x1 (m)")
    ax.set_ylabel("x2 (m)")
    ax.set_zlabel("x3 (m)")
    ax.set_title(f"Track '{track.name}': {centre.length:.1f} m, tube "
                 f"{track.width:g} x {track.height:g} m (equal axes)")
    ax.legend(loc="upper left", fontsize=7)
    return save_figure(fig, path)


def _by_controller(laps: list[Flown]) -> dict[str, list[Flown]]:
    panels: dict[str, list[Flown]] = {}
    for lap in laps:
        panels.setdefault(lap.controller, []).append(lap)
    return panels


def deviations(laps: list[Flown], colours: dict[str | None, str],
               bounds: tuple[float, float], length: float, path: Path) -> Path:
    """Fig. 3: lateral and vertical deviation against path length, a column per controller."""
    panels = _by_controller(laps)
    fig = blank_figure(4.0 * len(panels) + 1.0, 5.5)
    axes = np.atleast_2d(fig.subplots(2, len(panels), sharex=True, sharey="row", squeeze=False))
    for j, (controller, flown) in enumerate(panels.items()):
        for i, (key, bound, name) in enumerate(zip(("e_l", "e_n"), bounds,
                                                   ("lateral", "vertical"))):
            ax = axes[i, j]
            for lap in flown:
                ax.plot(unwrapped(lap.traces["s"], length), lap.traces[key], lw=0.9,
                        color=colours.get(lap.solver, LQR_COLOUR), label=lap.label)
            for sign in (-1, 1):
                ax.axhline(sign * bound, color="k", lw=0.8, ls="--")
            ax.grid(alpha=0.3)
            if j == 0:
                ax.set_ylabel(f"{name} e (m)")
        axes[0, j].set_title(controller.upper())
        axes[0, j].legend(fontsize=6, loc="upper right")
        axes[1, j].set_xlabel("path length s (m)")
    fig.suptitle("Deviation from the centreline (dashed: the tube)")
    return save_figure(fig, path)


def speeds(laps: list[Flown], colours: dict[str | None, str], length: float,
           path: Path) -> Path:
    """Fig. 4: speed against path length, a panel per controller, a line per solver."""
    panels = _by_controller(laps)
    fig = blank_figure(4.0 * len(panels) + 1.0, 3.8)
    axes = fig.subplots(1, len(panels), sharey=True, squeeze=False)[0]
    for ax, (controller, flown) in zip(axes, panels.items()):
        for lap in flown:
            ax.plot(unwrapped(lap.traces["s"], length)[1:], lap.traces["speed"], lw=0.9,
                    color=colours.get(lap.solver, LQR_COLOUR), label=lap.label)
        ax.set_title(controller.upper())
        ax.set_xlabel("path length s (m)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6)
    axes[0].set_ylabel("speed (m/s)")
    fig.suptitle("Speed along the track")
    return save_figure(fig, path)
