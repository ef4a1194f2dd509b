"""The report's figures (PNG, drawn on matplotlib's Agg canvas: no display needed).

The paper's four figures are regenerated from a run: the track in 3D (Fig. 1), the LMPC
learning curves (Fig. 2), the lateral and vertical deviations against path length (Fig. 3)
and the speed against path length (Fig. 4), for every solver (:mod:`.lap_figures`); then
the solve-time distributions and, when the run replayed a QP sequence, the performance
profile (:mod:`.evidence_figures` draws the rest).

Each figure is a :class:`matplotlib.figure.Figure` on its own Agg canvas, made without
pyplot: drawing one neither needs nor changes matplotlib's global backend, and nothing
is kept in pyplot's registry of open figures.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from qpbench.report.palette import label_solver, line_styles, solver_colour
from qpbench.results.files import atomic_write

PAPER_LMPC_S = 59.05
"""The paper's LMPC lap time after 30 laps (OSQP)."""


def save_figure(fig: Figure, path: Path) -> Path:
    """Write ``fig`` to ``path`` (see :func:`_save`, which tests may replace)."""
    return _save(fig, path)


def blank_figure(width: float, height: float) -> Figure:
    """A figure of ``width`` x ``height`` inches on an Agg canvas of its own."""
    fig = Figure(figsize=(width, height))
    FigureCanvasAgg(fig)
    return fig


def image_formats() -> list[str]:
    """The formats a figure is written in, by suffix (``png``, ``pdf``, ``svg``...).

    Matplotlib's own, less those that need more than matplotlib (``pgf`` needs LaTeX) or
    lose transparency (``eps``, ``ps``).
    """
    usable = {"png", "pdf", "svg", "jpg", "jpeg", "tif", "tiff", "webp"}
    return sorted(usable & set(FigureCanvasAgg.get_supported_filetypes()))


def _save(fig: Figure, path: Path) -> Path:
    """Write ``fig`` to ``path`` (its format named by the suffix) through a rename.

    A full disk leaves no half-drawn image behind, only the one that was there.
    """
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format=path.suffix[1:].lower() or "png", dpi=110)
    atomic_write(path, buf.getvalue())
    return path


def learning_curves(curves: dict[str, list[float]], first: float | None, path: Path,
                    optimal: float | None = None) -> Path:
    """Fig. 2: LMPC lap time against lap number, one line per case, from the LQR lap.

    ``optimal``, the time-optimal lap's time when the run has one, is a horizontal line.
    """
    fig = blank_figure(7.5, 4.2)
    ax = fig.subplots()
    styles = line_styles(curves)
    for label, times in curves.items():
        laps = np.arange(1, len(times) + 1)
        if first is not None:
            laps, times = np.r_[0, laps], [first, *times]
        colour, dash = styles[label]
        ax.plot(laps, times, marker="o", ms=3, lw=1.2, label=label, color=colour, ls=dash)
    ax.axhline(PAPER_LMPC_S, color="0.5", ls=":", lw=1, label="paper, lap 30 (OSQP)")
    if optimal is not None:
        ax.axhline(optimal, color="k", ls="--", lw=1, label=f"time-optimal lap ({optimal:.2f} s)")
    ax.set_xlabel("LMPC lap")
    ax.set_ylabel("lap time (s)")
    ax.set_title("LMPC learning curves (lap 0 is the LQR lap)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, path)


def excursions(curves: dict[str, list[float]], path: Path) -> Path:
    """LMPC's largest excursion outside the tube per lap, one line per case.

    Read beside Fig. 2: a lap time bought by leaving the tube shows here (0: inside it).
    """
    fig = blank_figure(7.5, 3.6)
    ax = fig.subplots()
    styles = line_styles(curves)
    for label, metres in curves.items():
        colour, dash = styles[label]
        ax.plot(np.arange(1, len(metres) + 1), metres, marker="o", ms=3, lw=1.2, label=label,
                color=colour, ls=dash)
    ax.set_xlabel("LMPC lap")
    ax.set_ylabel("largest excursion outside the tube (m)")
    ax.set_ylim(bottom=0.0)
    ax.set_title("LMPC excursions outside the tube, per lap")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, path)


def unwrapped(s: np.ndarray, length: float) -> np.ndarray:
    """Path length along a lap without the jump at the finish line (it may start below 0)."""
    return np.unwrap(s, period=length)


def solve_times(times: dict[str, np.ndarray], path: Path,
                colours: dict[str | None, str] | None = None) -> Path:
    """Empirical distribution of each case's solve times (log scale).

    A case id ``controller/solver/...`` takes its solver's colour (``colours`` where it
    names one, else :func:`~qpbench.report.palette.solver_colour`) and a line style per
    controller (solid MPC, dashed LMPC).
    """
    fig = blank_figure(7.5, 4.2)
    ax = fig.subplots()
    for label, t in times.items():
        t = np.sort(t[np.isfinite(t) & (t > 0)])
        parts = label.split("/")
        solver = label_solver(label)
        colour = (colours or {}).get(solver) or solver_colour(solver)
        style = "--" if parts[0] == "lmpc" else "-"
        if t.size:
            ax.step(t, np.arange(1, t.size + 1) / t.size, where="post", lw=1.2, label=label,
                    color=colour, ls=style)
    ax.axvline(50.0, color="k", ls=":", lw=1, label="50 ms sampling period")
    ax.set_xscale("log")
    ax.set_xlabel("backend call per step (ms)")
    ax.set_ylabel("share of steps")
    ax.set_title("Solve-time distributions (closed loop)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7)
    return _save(fig, path)


def performance_profile(tau: list[float], shares: dict[str, list[float]], path: Path) -> Path:
    """Dolan-More performance profiles of the replayed sequence."""
    fig = blank_figure(7.5, 4.2)
    ax = fig.subplots()
    styles = line_styles(shares)
    for label, share in shares.items():
        colour, dash = styles[label]
        ax.step(tau, share, where="post", lw=1.2, label=label, color=colour, ls=dash)
    ax.set_xscale("log")
    ax.set_xlabel("tau: within this factor of the fastest solver on a QP")
    ax.set_ylabel("share of QPs solved")
    ax.set_ylim(0, 1.02)
    ax.set_title("Performance profile (replayed QP sequence)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7)
    return _save(fig, path)


def sweep_plot(param: str, series: dict[str, list[tuple[float, float, float]]],
               path: Path) -> Path:
    """Median solver time a step and last lap time against a swept parameter.

    One line per series: ``series`` maps a label to ``(value, median call (+ form) ms,
    last lap s)`` points.
    """
    fig = blank_figure(7.5, 6.0)
    top, bottom = fig.subplots(2, 1, sharex=True)
    styles = line_styles(series)
    for label, points in series.items():
        points = sorted(points)
        x = [p[0] for p in points]
        colour, dash = styles[label]
        top.plot(x, [p[1] for p in points], marker="o", lw=1.2, label=label, color=colour,
                 ls=dash)
        bottom.plot(x, [p[2] for p in points], marker="o", lw=1.2, label=label, color=colour,
                    ls=dash)
    top.set_ylabel("median call + form (ms)")
    top.set_yscale("log")
    bottom.set_ylabel("last lap (s)")
    bottom.set_xlabel(param)
    top.set_title(f"Solve time and lap time against {param}")
    for ax in (top, bottom):
        ax.grid(alpha=0.3, which="both")
    top.legend(fontsize=7)
    return _save(fig, path)
