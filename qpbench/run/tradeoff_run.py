"""``qpbench tradeoff``: the grid's points flown, each saved as it ends; resumable.

The results are the usual files (``results.json``, ``solves.csv``, ``laps.npz``:
:mod:`qpbench.results.files`), each case with its ``params`` (the sweep's, and the
point's ``axis``, ``value`` and ``form``) and the metadata's ``tradeoff`` entry holding
the grid (:class:`~qpbench.run.tradeoff.TradeoffSpec`), the reference and where the points
ran. A new tradeoff writes its (empty) results at once, so an interruption at any time
leaves a run that ``--resume`` finishes with the grid it stored, keeping finished points.
The directory is the command line's to claim and check (locked, never a user's file).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from qpbench import __version__
from qpbench.results.files import ResultsWriter, metadata
from qpbench.results.inputs import check_unchanged, run_inputs
from qpbench.run.cases import DEFAULTS
from qpbench.run.summary import SOLVES_COLUMNS, CaseRun
from qpbench.run.tradeoff import (
    REFERENCE_PROFILE,
    REFERENCE_SOLVERS,
    TradeoffPoint,
    TradeoffSpec,
    budget_units,
    plan_points,
)
from qpbench.run.tradeoff_exec import execute
from qpbench.solvers import builds
from qpbench.solvers import versions as solver_versions
from qpbench.world.track_file import bundled_tracks, load_track

REFERENCE_WHY = (f"the first installed of {', '.join(REFERENCE_SOLVERS)} "
                 f"(or --reference) at profile '{REFERENCE_PROFILE}' (1e-9), an interior-point "
                 "method that reaches 1e-9 on these QPs in a few iterations more than at its "
                 "default, inside its own iteration limit (PIQP first: there its answers pass "
                 "the harness's check at 1e-9 where Clarabel's miss it on some steps)")


@dataclass(frozen=True)
class Execution:
    """Where and how the points fly (not part of the grid: a resumed run may change it)."""

    jobs: int = 2
    scheduler: str | None = None
    settings: dict[str, dict[str, Any]] | None = None
    timeout_s: float = DEFAULTS.case_timeout_s
    solve_limit_s: float = DEFAULTS.solve_limit_s


def stored_spec(out: Path) -> tuple[TradeoffSpec, dict[str, dict[str, Any]]]:
    """The grid of the tradeoff in ``out`` and the settings it began with, to resume it."""
    from qpbench.errors import ResultsError
    from qpbench.results.files import load_results

    meta = load_results(out)["meta"]
    spec = spec_in(meta, out, "to resume")
    settings = meta["tradeoff"].get("settings", {})
    if not isinstance(settings, dict) or any(not isinstance(v, dict) for v in settings.values()):
        raise ResultsError(f"'{out}': its tradeoff's settings are damaged")
    return spec, settings


def spec_in(meta: dict[str, Any], out: Path, purpose: str) -> TradeoffSpec:
    """The tradeoff grid stored in a run's metadata, or one line why there is none."""
    from qpbench.errors import ResultsError

    info = meta.get("tradeoff")
    if not isinstance(info, dict) or "spec" not in info:
        raise ResultsError(f"'{out}' holds no tradeoff {purpose} (its results are another "
                           "command's)")
    return TradeoffSpec.from_data(info["spec"], str(out / "results.json"))


def tradeoff_command(spec: TradeoffSpec, out: Path, argv: list[str], how: Execution,
                     say: Callable[[str], None], resume: bool = False) -> ResultsWriter:
    """Fly every point of ``spec`` not finished yet, saving each as it ends."""
    points = plan_points(spec)
    solvers = sorted({p.case.solver for p in points if p.case.solver})
    versions = solver_versions(solvers)
    writer = _writer(spec, out, argv, how, versions, len(points), resume)
    writer.meta["tradeoff"].setdefault("rungs", planned_rungs(points))  # files before it lack it
    writer.meta["tradeoff"].setdefault("budget_units", budget_units(spec.solvers))
    todo = [p for p in points if p.id not in writer.finished]
    for point in points:
        if point.id in writer.finished:
            say(f"{point.id}: finished before, kept")

    def done(point: TradeoffPoint, run: CaseRun) -> None:
        writer.add(run.entry, run.rows, run.traces)
        say(_line(point, run.entry))

    say(f"{len(todo)} of {len(points)} points to fly on {_where(how)}")
    execute(todo, how.settings or {}, spec.on_failure, how.jobs, how.scheduler, done,
            how.timeout_s, how.solve_limit_s)
    say(f"wrote {writer.results_path}")
    return writer


def _writer(spec: TradeoffSpec, out: Path, argv: list[str], how: Execution,
            versions: dict[str, str], count: int, resume: bool) -> ResultsWriter:
    """A writer for a new tradeoff (its empty results written at once), or the resumed one's."""
    track = load_track(spec.track).as_data()
    if resume:
        writer = ResultsWriter.resume(out, SOLVES_COLUMNS)
        check_unchanged(writer.meta, track, versions, __version__, str(out))
        writer.meta.setdefault("resumed", []).append(metadata([], {})["start_time"])
        return writer
    track_file = None if spec.track in bundled_tracks() else str(Path(spec.track).resolve())
    meta = {**metadata(["qpbench", *argv], versions, builds(list(versions))), "threads": 1,
            "track": track,
            "inputs": run_inputs(track, spec.track, track_file),
            "tradeoff": {"spec": spec.as_data(), "points": count, "ran_on": _where(how),
                         "parallel_load": how.scheduler is not None or how.jobs > 1,
                         "reference": {"solver": spec.reference, "profile": REFERENCE_PROFILE,
                                       "why": REFERENCE_WHY},
                         "settings": how.settings or {}}}
    writer = ResultsWriter(out, meta, SOLVES_COLUMNS)
    writer.save()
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


def _where(how: Execution) -> str:
    return f"Dask scheduler {how.scheduler}" if how.scheduler else f"{how.jobs} local worker(s)"


def _line(point: TradeoffPoint, entry: dict[str, Any]) -> str:
    """One point's line: status, and its last lap when it has one."""
    laps = entry["laps"]
    head = f"{point.id}: {entry['status']}" + (f" ({entry['error']})" if entry["error"] else "")
    if not laps:
        return head
    worst = max(lap["max_track_violation_m"] for lap in laps)
    return (f"{head}; {len(laps)} lap(s), last {laps[-1]['lap_time_s']:.2f} s, at most "
            f"{worst:.3f} m outside the tube, {entry['solves']['failed']} failed solves")
