"""Sweeps: grids of parameters, run on a local process pool or a Dask cluster.

A sweep file (:mod:`qpbench.run.sweep_file`) names a grid of parameters. Every
combination is one point: one case flown in its own world (track, N, K_SS). Points run on
``--jobs`` local worker processes (default) or on a Dask distributed cluster
(``--scheduler tcp://HOST:PORT``); results land in the usual results files, each case
with its ``params``, and the run's metadata says how many points ran side by side, since
timings measured under parallel load are not those of a quiet machine. On the local pool
each point runs in its own child process under ``--case-timeout``, so a crashing solver
ends only its point; on Dask a worker that dies is Dask's to report, and its point ends
as ``crashed``.

The local pool's workers end with the sweep, even when it is killed, and a sweep stopped
by Ctrl-C or SIGTERM kills them before it exits. A Dask worker returns plain JSON bytes,
which are checked before use (:mod:`qpbench.run.wire`); a result that is anything else is
refused, and the sweep stops with the points that finished kept.
"""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import as_completed
from functools import lru_cache
from pathlib import Path
from typing import Any

from qpbench import __version__
from qpbench.control.mpc import MPC_LEAD_M
from qpbench.control.scenario import World
from qpbench.errors import ConfigError, QPBenchError, ResultsError
from qpbench.results.files import ResultsWriter, metadata
from qpbench.results.inputs import check_unchanged, track_digest
from qpbench.run.cases import DEFAULTS, RunOptions
from qpbench.run.flight import run_case
from qpbench.run.isolation import run_isolated, worker_pool
from qpbench.run.summary import SOLVES_COLUMNS, CaseRun, solve_summary
from qpbench.run.sweep_file import Point, parse_sweep, read_sweep
from qpbench.run.wire import WorkerFailure, decode_run, encode_failure, encode_run
from qpbench.untrusted import shown
from qpbench.world.track_file import load_track

WORLDS_KEPT = 8
"""The worlds each worker process keeps (and their LQR laps), the most recent first."""


@lru_cache(maxsize=WORLDS_KEPT)
def _world(track: str, horizon: int, safe_set_points: int, mpc_lead: float) -> World:
    """One world per (track, N, K_SS, MPC's lead) in each worker process."""
    return World(load_track(track), horizon, safe_set_points, mpc_lead=mpc_lead)


def world_key(point: Point) -> tuple[str, int, int, float]:
    """What makes a point's world: its track, N, K_SS and MPC's lead."""
    lead = MPC_LEAD_M if point.mpc_lead is None else point.mpc_lead
    return point.track, point.horizon, point.safe_set_points, lead


def world_of(point: Point) -> World:
    """The world a point flies in, shared by this worker's points of the same world."""
    return _world(*world_key(point))


def run_point(point: Point, settings: dict[str, dict[str, Any]], timeout_s: float | None = None,
              solve_limit_s: float = DEFAULTS.solve_limit_s,
              on_failure: str = DEFAULTS.on_failure) -> CaseRun:
    """Fly one point (in a worker); its results entry carries the point's parameters.

    With ``timeout_s`` the point runs in its own child process under that wall-clock
    limit, so a solver that crashes takes only its point down (local pool workers can
    have children; Dask's cannot, and Dask itself reports a worker that died), and a
    step longer than ``solve_limit_s`` gets the point flown again guarded. A failed step
    applies what ``on_failure`` says (a tradeoff's choice; a sweep's is the default).
    """
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=1):
        world = world_of(point)
        options = RunOptions(laps=point.laps, settings=settings, solve_limit_s=solve_limit_s,
                             on_failure=on_failure)
        if timeout_s is None:
            run = run_case(world, point.case, options)
        else:
            run = run_isolated(world, point.case, options, timeout_s)
    run.entry["id"], run.entry["params"] = point.id, point.params
    run.rows = [(point.id, *row[1:]) for row in run.rows]
    run.traces = {k.replace(point.case.id, point.id, 1): v for k, v in run.traces.items()}
    return run


def execute(points: list[Point], settings: dict[str, dict[str, Any]], jobs: int,
            scheduler: str | None, on_done: Any, timeout_s: float = DEFAULTS.case_timeout_s,
            solve_limit_s: float = DEFAULTS.solve_limit_s,
            on_failure: str = DEFAULTS.on_failure) -> None:
    """Run every point, handing each finished :class:`CaseRun` to ``on_done``."""
    if scheduler is not None:
        _on_dask(points, settings, scheduler, on_done, on_failure)
        return
    with worker_pool(jobs) as pool:
        futures = {pool.submit(run_point, p, settings, timeout_s, solve_limit_s, on_failure): p
                   for p in points}
        for future in as_completed(futures):
            on_done(futures[future], _result(future, futures[future]))


def remote_point(point: Point, settings: dict[str, dict[str, Any]],
                 on_failure: str = DEFAULTS.on_failure) -> bytes:
    """Fly one point in a Dask worker; its results, or its failure, as JSON bytes."""
    try:
        return encode_run(run_point(point, settings, on_failure=on_failure))
    except Exception as exc:  # the harness boundary: the client is told, not sent objects
        return encode_failure(exc)


def _on_dask(points: list[Point], settings: dict[str, dict[str, Any]], scheduler: str,
             on_done: Any, on_failure: str) -> None:
    try:
        from distributed import Client
        from distributed import as_completed as dask_completed
    except ImportError as exc:
        raise ConfigError("--scheduler needs Dask: pip install 'dask[distributed]' "
                          "(or, in a qpbench checkout, pip install '.[dask]')") from exc
    try:
        client = Client(scheduler, timeout=10)
    except (OSError, TimeoutError, ValueError) as exc:
        raise QPBenchError(f"cannot reach the Dask scheduler at {scheduler}: {exc}") from exc
    with client:
        futures = {client.submit(remote_point, p, settings, on_failure, pure=False): p
                   for p in points}
        for future in dask_completed(list(futures)):
            on_done(futures[future], _from_dask(future, futures[future]))


def _from_dask(future: Any, point: Point) -> CaseRun:
    """A point's results as a Dask worker sent them, checked; or its crash as a result."""
    try:
        blob = future.result()
    except Exception as exc:  # a dead worker: this point crashed
        return _crashed(point, f"{type(exc).__name__}: {exc}")
    run = decode_run(blob, point.id, point.case, point.params)
    if isinstance(run, WorkerFailure):
        return _crashed(point, run.message)
    return run


def _result(future: Any, point: Point) -> CaseRun:
    """A finished point of the local pool, or its crash as a result."""
    try:
        return future.result()  # type: ignore[no-any-return]
    except Exception as exc:  # a dead worker or a broken pool: this point crashed
        return _crashed(point, f"{type(exc).__name__}: {exc}")


def _crashed(point: Point, error: str) -> CaseRun:
    """The results of a point that ended without results of its own."""
    entry: dict[str, Any] = {
        "controller": point.case.controller, "solver": point.case.solver,
        "mode": point.case.mode, "profile": point.case.profile, "track": point.track,
        "constraints": point.case.constraints, "id": point.id, "status": "crashed",
        "error": error, "laps": [], "solves": solve_summary([]), "params": point.params}
    return CaseRun(entry, [], {})


def sweep_command(path: Path | None, out: Path, argv: list[str], jobs: int,
                  scheduler: str | None, settings: dict[str, dict[str, Any]], overwrite: bool,
                  say: Callable[[str], None], timeout_s: float = DEFAULTS.case_timeout_s,
                  solve_limit_s: float = DEFAULTS.solve_limit_s) -> int:
    """``qpbench sweep FILE`` (or ``--resume DIR``: ``path`` None): run the grid's points.

    A new sweep stores its file's text, its settings and its tracks' digests, and writes
    its (empty) results at once, so that an interruption at any time leaves a sweep that
    ``--resume`` finishes with the grid and settings it began with, keeping each finished
    point; the results are written as points finish. The report is the command line's
    to write, from the files (:mod:`qpbench.report`).
    """
    if path is None:
        writer, points, settings = _resumed(out)
    else:
        text = read_sweep(path)
        points = parse_sweep(text, f"sweep {shown(path)}")
        writer = _new_sweep(path, text, points, out, argv, jobs, scheduler, settings,
                            overwrite)
    for point in points:
        if point.id in writer.finished:
            say(f"{point.id}: finished before, kept")
    todo = [p for p in points if p.id not in writer.finished]

    def done(point: Point, run: CaseRun) -> None:
        writer.add(run.entry, run.rows, run.traces)
        say(f"{point.id}: {run.entry['status']}"
              + (f" ({run.entry['error']})" if run.entry["error"] else ""))

    where = f"Dask scheduler {scheduler}" if scheduler else f"{jobs} local worker(s)"
    say(f"{len(todo)} of {len(points)} points on {where}")
    execute(todo, settings, jobs, scheduler, done, timeout_s, solve_limit_s)
    say(f"wrote {writer.results_path}")
    return 0


def _solvers(points: list[Point]) -> list[str]:
    return sorted({p.case.solver for p in points if p.case.solver})


def _versions(points: list[Point]) -> dict[str, str]:
    from qpbench.solvers import versions

    return versions(_solvers(points))


def _track_digests(points: list[Point]) -> dict[str, str]:
    """The SHA-256 of each track the points fly, by the name the grid gives it."""
    return {name: track_digest(load_track(name).as_data())
            for name in dict.fromkeys(p.track for p in points)}


def _new_sweep(path: Path, text: str, points: list[Point], out: Path, argv: list[str],
               jobs: int, scheduler: str | None, settings: dict[str, dict[str, Any]],
               overwrite: bool) -> ResultsWriter:
    """The writer of a new sweep, its empty results written at once."""
    if (out / "results.json").exists() and not overwrite:
        raise ConfigError(f"{shown(out)} already holds a run's results: --overwrite replaces "
                          "it, --resume finishes a sweep")
    where = f"Dask scheduler {scheduler}" if scheduler else f"{jobs} local worker(s)"
    from qpbench.solvers import builds

    meta = {**metadata(["qpbench", *argv], _versions(points), builds(_solvers(points))),
            "threads": 1,
            "track": load_track(points[0].track).as_data(),
            "sweep": {"file": str(path), "points": len(points), "ran_on": where,
                      "parallel_load": scheduler is not None or jobs > 1, "text": text,
                      "settings": settings, "tracks": _track_digests(points)}}
    writer = ResultsWriter(out, meta, SOLVES_COLUMNS)
    writer.save()
    return writer


def _resumed(out: Path) -> tuple[ResultsWriter, list[Point], dict[str, dict[str, Any]]]:
    """The sweep in ``out`` to finish: its writer, its stored grid's points, its settings.

    Its stored file text is read by the rules of a sweep file; its tracks, qpbench and
    solver versions must be those it began with.
    """
    writer = ResultsWriter.resume(out, SOLVES_COLUMNS)
    info = writer.meta.get("sweep")
    if not isinstance(info, dict) or "text" not in info:
        raise ResultsError(f"{shown(out)} holds no sweep to resume (another command's "
                           "results, or a sweep's from before --resume)")
    points = parse_sweep(info["text"], f"{shown(out / 'results.json')} (meta.sweep.text)")
    settings = info.get("settings", {})
    if not isinstance(settings, dict) or any(not isinstance(v, dict) for v in settings.values()):
        raise ResultsError(f"{shown(out)}: its sweep's settings are damaged")
    check_unchanged(writer.meta, load_track(points[0].track).as_data(), _versions(points),
                    __version__, str(out))
    stored, now = info.get("tracks"), _track_digests(points)
    changed = [name for name, digest in now.items()
               if not isinstance(stored, dict) or stored.get(name) != digest]
    if changed:
        raise ResultsError(f"cannot resume {shown(out)}: the track {shown(changed[0])} "
                           "changed since the sweep began: start a new sweep")
    writer.meta.setdefault("resumed", []).append(metadata([], {})["start_time"])
    return writer, points, settings
