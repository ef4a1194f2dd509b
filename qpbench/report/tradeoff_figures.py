"""The tradeoff's three figures: lap time against tolerance, against p99 call, against budget.

Each is drawn from the results only, one line (or set of markers) per solver and
constraint form, with the exact reference's last lap as a dashed line per constraint
form. A point without a last lap (its case did not fly every lap) is left out.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

from matplotlib.ticker import FuncFormatter, NullFormatter

from qpbench.report.figures import blank_figure, save_figure
from qpbench.report.palette import DASHES, solver_colour
from qpbench.report.tradeoff_answers import Group, call, last_lap

if TYPE_CHECKING:
    from matplotlib.axes import Axes


def draw_all(gs: list[Group], doc: dict[str, Any], fig_dir: Path, out: Path) -> list[str]:
    """Draw the three figures into ``fig_dir``; the report's lines that show them."""
    if not gs:
        return ["No solver point finished: no figures."]
    fig_dir.mkdir(parents=True, exist_ok=True)
    lines = ["## Figures", ""]
    for title, path in ((("Last lap against tolerance"), lap_vs_ladder(gs, "tolerance",
                         fig_dir / "tradeoff_tolerance.png")),
                        ("Last lap against p99 call time", pareto(gs,
                         fig_dir / "tradeoff_pareto.png")),
                        ("Last lap against iteration budget", lap_vs_ladder(gs, "budget",
                         fig_dir / "tradeoff_budget.png"))):
        lines += [f"![{title}]({path.relative_to(out).as_posix()})", ""]
    return lines


def _references(ax: Axes, gs: list[Group]) -> None:
    seen = set()
    for g in gs:
        if g.reference is not None and g.constraints not in seen:
            seen.add(g.constraints)
            ax.axhline(g.reference, ls="--", lw=1, color="k", alpha=0.6)
            ax.annotate(f"reference ({g.constraints})", (0.01, g.reference), fontsize=7,
                        xycoords=("axes fraction", "data"), va="bottom")


def lap_vs_ladder(gs: list[Group], axis: str, path: Path) -> Path:
    """Last lap against one ladder (tolerance, log scale from loose to tight; or budget)."""
    fig = blank_figure(7.0, 4.5)
    ax = fig.subplots()
    for g in gs:
        pts = [(e["params"]["value"], last_lap(e, g.laps)) for e in g.axis(axis)]
        pts = [(x, y) for x, y in pts if y is not None]
        if pts:
            ax.plot(*zip(*pts), marker="o", lw=1.2, label=f"{g.solver} ({g.constraints})",
                    color=solver_colour(g.solver), ls=_dash(g.constraints))
    _references(ax, gs)
    ax.set_xscale("log")
    if axis == "tolerance":
        ax.invert_xaxis()
    ax.set_xlabel("tolerance (loose to tight)" if axis == "tolerance"
                  else "iteration budget per step")
    ax.set_ylabel("last lap (s)")
    finish_axes(ax)
    return save_figure(fig, path)


def pareto(gs: list[Group], path: Path) -> Path:
    """Every point's last lap against its p99 call, and the fronts of those none beats.

    One front per constraint form: each form is its own problem, with its own reference.
    """
    fig = blank_figure(7.0, 4.5)
    ax = fig.subplots()
    every: dict[str, list[tuple[float, float]]] = {}
    for g in gs:
        pts = [(x, y) for x, y in ((call(e, "p99"), last_lap(e, g.laps)) for e in g.points)
               if x is not None and y is not None]
        every.setdefault(g.constraints, []).extend(pts)
        if pts:
            ax.scatter([x for x, _ in pts], [y for _, y in pts], s=18,
                       label=f"{g.solver} ({g.constraints})", color=solver_colour(g.solver),
                       marker="o" if g.constraints == "paper" else "^")
    for number, (constraints, pts) in enumerate(sorted(every.items())):
        front = front_of(pts)
        if front:
            ax.step(*zip(*front), where="post", color="k", lw=1,
                    ls=("-", "--", ":")[number % 3], label=f"Pareto front ({constraints})")
    _references(ax, gs)
    ax.set_xscale("log")
    ax.set_xlabel("p99 backend call (ms)")
    ax.set_ylabel("last lap (s)")
    finish_axes(ax)
    return save_figure(fig, path)


def _dash(constraints: str) -> str:
    """One dash per constraint form, so a solver's two forms share its colour apart."""
    return DASHES[0] if constraints == "paper" else DASHES[1]


def finish_axes(ax: Axes) -> None:
    """A grid, plain numbers on the log axis, and a legend when anything was drawn."""
    ax.grid(alpha=0.3, which="both")
    ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    ax.xaxis.set_minor_formatter(NullFormatter())
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7)


def front_of(points: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """The points no other point beats on both call time and lap time, fastest call first."""
    front: list[tuple[float, float]] = []
    for x, y in sorted(points):
        if not front or y < front[-1][1]:
            front.append((x, y))
    return front
