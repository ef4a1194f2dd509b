"""``qpbench tradeoff``: the grid's points flown, each saved as it ends; resumable.

The points fly as every grid's do (:mod:`qpbench.run.grid_run`): each case with its
``params`` (the sweep's, and the point's ``axis``, ``value`` and ``form``), the metadata's
``tradeoff`` entry holding the grid (:class:`~qpbench.run.tradeoff.TradeoffSpec`), the
reference and where the points ran.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from qpbench.errors import ResultsError
from qpbench.results.files import ResultsWriter, load_results
from qpbench.run.grid_run import Execution, fly_grid, grid_writer, versions_of
from qpbench.run.tradeoff import (
    REFERENCE_PROFILE,
    REFERENCE_SOLVERS,
    TradeoffPoint,
    TradeoffSpec,
    budget_units,
    plan_points,
)
from qpbench.untrusted import shown

__all__ = ["Execution", "planned_rungs", "spec_in", "stored_spec", "tradeoff_command"]

REFERENCE_WHY = (f"the first installed of {', '.join(REFERENCE_SOLVERS)} "
                 f"(or --reference) at profile '{REFERENCE_PROFILE}' (1e-9), an interior-point "
                 "method that reaches 1e-9 on these QPs in a few iterations more than at its "
                 "default, inside its own iteration limit (PIQP first: there its answers pass "
                 "the harness's check at 1e-9 where Clarabel's miss it on some steps)")


def stored_spec(out: Path) -> tuple[TradeoffSpec, dict[str, dict[str, Any]]]:
    """The grid of the tradeoff in ``out`` and the settings it began with, to resume it."""
    meta = load_results(out)["meta"]
    spec = spec_in(meta, out, "to resume")
    settings = meta["tradeoff"].get("settings", {})
    if not isinstance(settings, dict) or any(not isinstance(v, dict) for v in settings.values()):
        raise ResultsError(f"{shown(out)}: its tradeoff's settings are damaged")
    return spec, settings


def spec_in(meta: dict[str, Any], out: Path, purpose: str) -> TradeoffSpec:
    """The tradeoff grid stored in a run's metadata, or one line why there is none."""
    info = meta.get("tradeoff")
    if not isinstance(info, dict) or "spec" not in info:
        raise ResultsError(f"{shown(out)} holds no tradeoff {purpose} (its results are another "
                           "command's)")
    return TradeoffSpec.from_data(info["spec"], str(out / "results.json"))


def tradeoff_command(spec: TradeoffSpec, out: Path, argv: list[str], how: Execution,
                     say: Callable[[str], None], resume: bool = False) -> ResultsWriter:
    """Fly every point of ``spec`` not finished yet, saving each as it ends."""
    points = plan_points(spec)
    info = {"spec": spec.as_data(), "points": len(points),
            "reference": {"solver": spec.reference, "profile": REFERENCE_PROFILE,
                          "why": REFERENCE_WHY},
            "settings": how.settings or {}}
    writer = grid_writer(out, argv, "tradeoff", info, spec.track, versions_of(list(points)),
                         how, resume)
    writer.meta["tradeoff"].setdefault("rungs", planned_rungs(points))  # files before it lack it
    writer.meta["tradeoff"].setdefault("budget_units", budget_units(spec.solvers))
    fly_grid(list(points), writer, how, spec.on_failure, say)
    return writer


def planned_rungs(points: list[TradeoffPoint]) -> dict[str, dict[str, int]]:
    """How many rungs of each ladder the grid flies, per ``solver/constraints/form``.

    A ladder a solver does not have (qpOASES's tolerances) counts 0, so that the report
    tells a ladder not flown yet from one that does not exist.
    """
    rungs: dict[str, dict[str, int]] = {}
    for p in points:
        if p.axis in ("tolerance", "budget") and p.case.solver:
            key = f"{p.case.solver}/{p.case.constraints}/{p.form}"
            counts = rungs.setdefault(key, {"tolerance": 0, "budget": 0})
            counts[p.axis] += 1
    return rungs
