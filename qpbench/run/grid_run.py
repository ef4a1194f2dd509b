"""A grid of LMPC points flown on the sweep's machinery, each saved as it ends; resumable.

What ``qpbench tradeoff`` and ``qpbench budget`` share: the results are the usual files
(``results.json``, ``solves.csv``, ``laps.npz``: :mod:`qpbench.results.files`), each case
with its ``params``, and the metadata's entry named by the command (``tradeoff``,
``budget``) holding its grid and where the points ran. A new grid writes its (empty)
results at once, so an interruption at any time leaves a run that ``--resume`` finishes
with the grid it stored, keeping finished points. The directory is the command line's to
claim and check (locked, never a user's file).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from qpbench import __version__
from qpbench.errors import ResultsError
from qpbench.results.files import ResultsWriter, load_results, metadata
from qpbench.results.inputs import check_unchanged, run_inputs
from qpbench.run.cases import DEFAULTS
from qpbench.run.summary import SOLVES_COLUMNS, CaseRun
from qpbench.run.sweep_file import Point
from qpbench.run.tradeoff_exec import execute
from qpbench.solvers import builds
from qpbench.solvers import versions as solver_versions
from qpbench.untrusted import shown
from qpbench.world.track_file import bundled_tracks, load_track


@dataclass(frozen=True)
class Execution:
    """Where and how the points fly (not part of the grid: a resumed run may change it)."""

    jobs: int = 2
    scheduler: str | None = None
    settings: dict[str, dict[str, Any]] | None = None
    timeout_s: float = DEFAULTS.case_timeout_s
    solve_limit_s: float = DEFAULTS.solve_limit_s


def where(how: Execution) -> str:
    """Where the points fly, in words (the metadata's ``ran_on``)."""
    return f"Dask scheduler {how.scheduler}" if how.scheduler else f"{how.jobs} local worker(s)"


def versions_of(points: list[Point]) -> dict[str, str]:
    """The versions of the backends the points fly."""
    solvers = sorted({p.case.solver for p in points if p.case.solver})
    return solver_versions(solvers)


def stored_grid(out: Path, key: str, purpose: str) -> dict[str, Any]:
    """The metadata entry ``key`` of the grid stored in ``out``, or one line why there is none."""
    meta = load_results(out)["meta"]
    info = meta.get(key)
    if not isinstance(info, dict) or "spec" not in info:
        raise ResultsError(f"{shown(out)} holds no {key} {purpose} (its results are another "
                           "command's)")
    return info


def grid_writer(out: Path, argv: list[str], key: str, info: dict[str, Any], track_name: str,
                versions: dict[str, str], how: Execution, resume: bool) -> ResultsWriter:
    """A writer for a new grid (its empty results written at once), or the resumed one's.

    A new grid's metadata entry ``key`` is ``info`` with where its points run.
    """
    track = load_track(track_name).as_data()
    if resume:
        writer = ResultsWriter.resume(out, SOLVES_COLUMNS)
        check_unchanged(writer.meta, track, versions, __version__, str(out))
        writer.meta.setdefault("resumed", []).append(metadata([], {})["start_time"])
        return writer
    track_file = None if track_name in bundled_tracks() else str(Path(track_name).resolve())
    meta = {**metadata(["qpbench", *argv], versions, builds(list(versions))), "threads": 1,
            "track": track,
            "inputs": run_inputs(track, track_name, track_file),
            key: {**info, "ran_on": where(how),
                  "parallel_load": how.scheduler is not None or how.jobs > 1}}
    writer = ResultsWriter(out, meta, SOLVES_COLUMNS)
    writer.save()
    return writer


def fly_grid(points: list[Point], writer: ResultsWriter, how: Execution, on_failure: str,
             say: Callable[[str], None]) -> None:
    """Fly every point not finished yet, saving each as it ends; ``say`` tells of each."""
    todo = [p for p in points if p.id not in writer.finished]
    for point in points:
        if point.id in writer.finished:
            say(f"{point.id}: finished before, kept")

    def done(point: Point, run: CaseRun) -> None:
        writer.add(run.entry, run.rows, run.traces)
        say(point_line(point, run.entry))

    say(f"{len(todo)} of {len(points)} points to fly on {where(how)}")
    execute(todo, how.settings or {}, on_failure, how.jobs, how.scheduler, done,
            how.timeout_s, how.solve_limit_s)
    say(f"wrote {writer.results_path}")


def point_line(point: Point, entry: dict[str, Any]) -> str:
    """One point's line: status, and its last lap when it has one."""
    laps = entry["laps"]
    head = f"{point.id}: {entry['status']}" + (f" ({entry['error']})" if entry["error"] else "")
    if not laps:
        return head
    worst = max(lap["max_track_violation_m"] for lap in laps)
    return (f"{head}; {len(laps)} lap(s), last {laps[-1]['lap_time_s']:.2f} s, at most "
            f"{worst:.3f} m outside the tube, {entry['solves']['failed']} failed solves")
