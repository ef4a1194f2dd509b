"""``qpbench budget``: the grid's points flown, each saved as it ends; then their timing.

The points fly as every grid's do (:mod:`qpbench.run.grid_run`): each case with its
``params`` (the sweep's, its safe-set laps and its QP form), the metadata's ``budget``
entry holding the grid (:class:`~qpbench.run.budget.BudgetSpec`), where the points ran
and the machine's load as the grid began. Where that makes the closed-loop timing noisy
(:func:`~qpbench.run.budget_timing.noisy`), the fastest points are timed again by replay
(:mod:`qpbench.run.budget_timing`); ``meta.budget.timing`` says which timing the answers
take, and why.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from qpbench.errors import ResultsError
from qpbench.results.files import ResultsWriter
from qpbench.run.budget import BudgetSpec, plan_points
from qpbench.run.budget_timing import machine_load, noisy, time_by_replay
from qpbench.run.cases import DEFAULTS
from qpbench.run.grid_run import Execution, fly_grid, grid_writer, stored_grid, versions_of
from qpbench.untrusted import shown


def stored_spec(out: Path) -> tuple[BudgetSpec, dict[str, dict[str, Any]]]:
    """The grid of the budget map in ``out`` and the settings it began with, to resume it."""
    info = stored_grid(out, "budget", "to resume")
    settings = info.get("settings", {})
    if not isinstance(settings, dict) or any(not isinstance(v, dict) for v in settings.values()):
        raise ResultsError(f"{shown(out)}: its budget map's settings are damaged")
    return BudgetSpec.from_data(info["spec"], str(out / "results.json")), settings


def budget_command(spec: BudgetSpec, out: Path, argv: list[str], how: Execution,
                   say: Callable[[str], None], resume: bool = False) -> ResultsWriter:
    """Fly every point of ``spec`` not finished yet, then time the answers where noisy."""
    points = plan_points(spec)
    load = machine_load()
    info = {"spec": spec.as_data(), "points": len(points), "settings": how.settings or {},
            **load}
    writer = grid_writer(out, argv, "budget", info, spec.track, versions_of(list(points)),
                         how, resume)
    stored = writer.meta["budget"]
    if resume:  # the points flown now count too: side by side, or under more load
        stored["parallel_load"] = bool(stored.get("parallel_load")) or \
            how.scheduler is not None or how.jobs > 1
        stored["load_average"] = max((v for v in (stored.get("load_average"),
                                                  load["load_average"]) if v is not None),
                                     default=None)
    fly_grid(list(points), writer, how, DEFAULTS.on_failure, say)
    why = noisy(stored)
    stored["timing"] = {"source": "replay" if why else "closed loop",
                        "why": why or "the points flew one at a time on a quiet machine"}
    writer.save(tables=False)
    if why:
        say(f"the closed-loop timing is noisy ({why}): the fastest points are timed again "
            "by replay, best of repeats")
        time_by_replay(spec, points, writer, how.settings or {}, say)
    return writer
