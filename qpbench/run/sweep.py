"""Sweeps: grids of parameters, run on a local process pool or a Dask cluster.

A sweep file (TOML) names the grid:

.. code-block:: toml

    [sweep]
    controllers = ["mpc"]          # any of lqr, mpc, lmpc
    [grid]
    solvers = ["osqp", "piqp"]
    modes = ["hot"]
    profiles = ["default"]
    constraints = ["safe"]
    horizon = [10, 20, 30]         # N
    safe_set_points = [60]         # K_SS
    tracks = ["paper"]             # bundled names or TOML files
    laps = [3]                     # LMPC laps

Every combination is one point: one case flown in its own world (track, N, K_SS). Points
run on ``--jobs`` local worker processes (default) or on a Dask distributed cluster
(``--scheduler tcp://HOST:PORT``); results land in the usual results files, each case with
its ``params``, and the run's metadata says how many points ran side by side, since
timings measured under parallel load are not those of a quiet machine. On the local pool
each point runs in its own child process under ``--case-timeout``, so a crashing solver
ends only its point; on Dask a worker that dies is Dask's to report, and its point ends
as ``crashed``.
"""

from __future__ import annotations

import itertools
import sys
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

from qpbench.control.scenario import CONSTRAINTS, World
from qpbench.errors import ConfigError, QPBenchError
from qpbench.results.readers import Unreadable, one_line, read_bounded
from qpbench.run.cases import CONTROLLERS, DEFAULTS, Case, RunOptions
from qpbench.run.flight import run_case
from qpbench.run.summary import SOLVES_COLUMNS, CaseRun, solve_summary
from qpbench.solvers import MODES, PROFILES, resolve
from qpbench.world.track_file import load_track

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

GRID_KEYS = {"solvers": str, "modes": str, "profiles": str, "constraints": str,
             "horizon": int, "safe_set_points": int, "tracks": str, "laps": int}
GRID_DEFAULTS = {"modes": list(DEFAULTS.modes), "profiles": list(DEFAULTS.profiles),
                 "constraints": list(DEFAULTS.constraints), "horizon": [DEFAULTS.horizon],
                 "safe_set_points": [DEFAULTS.safe_set_points], "tracks": [DEFAULTS.track],
                 "laps": [DEFAULTS.laps]}
SWEPT_NUMBERS = ("horizon", "safe_set_points", "laps")
GRID_LIMITS = {"horizon": 1000, "safe_set_points": 10_000, "laps": 1000}
"""Largest value of each number in a grid: far past any sensible one (the paper's are 30,
60 and 30), short of a QP that does not fit in memory."""
MAX_GRID_VALUES = 1000
"""Most values one grid key may list."""
MAX_SWEEP_BYTES = 1 << 20
"""Largest sweep file read (1 MiB)."""


@dataclass(frozen=True)
class Point:
    """One point of a sweep: a case and the world it flies in."""

    case: Case
    track: str
    horizon: int
    safe_set_points: int
    laps: int

    @property
    def params(self) -> dict[str, Any]:
        """The swept parameters of this point."""
        return {"track": self.track, "horizon": self.horizon,
                "safe_set_points": self.safe_set_points, "laps": self.laps}

    @property
    def id(self) -> str:
        """The case id with its parameters."""
        return (f"{self.case.id}/N={self.horizon}/K={self.safe_set_points}/"
                f"laps={self.laps}/{self.track}")


def load_sweep(path: Path) -> list[Point]:
    """Read and check a sweep file; every combination of its grid, in order.

    The file is untrusted: anything but a valid grid is a :class:`ConfigError` of one line.
    """
    try:
        text = read_bounded(Path(path), MAX_SWEEP_BYTES).decode("utf-8")
        data = tomllib.loads(text)
    except FileNotFoundError:
        raise ConfigError(f"no such sweep file: '{path}'") from None
    except OSError as exc:
        raise ConfigError(f"cannot read sweep file '{path}': {exc.strerror or exc}") from exc
    except (UnicodeDecodeError, Unreadable) as exc:
        raise ConfigError(f"cannot read sweep file '{path}': {one_line(exc)}") from exc
    except RecursionError:
        raise ConfigError(f"sweep '{path}': not valid TOML: nested too deeply") from None
    except ValueError as exc:  # TOMLDecodeError, or an integer of too many digits
        raise ConfigError(f"sweep '{path}': not valid TOML: {one_line(exc)}") from exc
    unknown = set(data) - {"sweep", "grid"}
    if unknown or "grid" not in data:
        raise ConfigError(f"sweep '{path}': needs a [grid] table and at most a [sweep] table"
                          + (f", not {sorted(unknown)}" if unknown else ""))
    grid = _grid(data["grid"], f"sweep '{path}'")
    return _points(_controllers(data.get("sweep", {}), f"sweep '{path}'"), grid)


def _controllers(raw: Any, where: str) -> list[str]:
    """The ``[sweep]`` table's controllers (MPC alone by default)."""
    if not isinstance(raw, dict) or set(raw) - {"controllers"}:
        raise ConfigError(f"{where}: [sweep] must be a table holding at most 'controllers'")
    controllers = raw.get("controllers", ["mpc"])
    if not isinstance(controllers, list) or not controllers or \
            any(not isinstance(c, str) or c not in CONTROLLERS for c in controllers):
        raise ConfigError(f"{where}: controllers must be a list of {CONTROLLERS}")
    return controllers


def _grid(raw: Any, where: str) -> dict[str, list[Any]]:
    if not isinstance(raw, dict):
        raise ConfigError(f"{where}: [grid] must be a table")
    unknown = set(raw) - set(GRID_KEYS)
    if unknown:
        raise ConfigError(f"{where}: unknown grid key(s) {sorted(unknown)} "
                          f"(known: {', '.join(GRID_KEYS)})")
    if "solvers" not in raw:
        raise ConfigError(f"{where}: the grid needs 'solvers'")
    grid = {**GRID_DEFAULTS, **raw}
    for key, kind in GRID_KEYS.items():
        _check_values(key, kind, grid[key], where)
    for key, allowed in (("modes", MODES), ("profiles", PROFILES),
                         ("constraints", CONSTRAINTS)):
        bad = [v for v in grid[key] if v not in allowed]
        if bad:
            raise ConfigError(f"{where}: unknown {key[:-1]} {bad[0]!r} "
                              f"(choose from {', '.join(allowed)})")
    grid["solvers"] = [resolve(s) for s in grid["solvers"]]
    for track in grid["tracks"]:
        load_track(track)  # a bad track is an error now, not in a worker
    return grid


def _check_values(key: str, kind: type, values: Any, where: str) -> None:
    """A grid key's values: a short non-empty list of ``kind``.

    Names are one line each; numbers run from 1 to their :data:`GRID_LIMITS`.
    """
    if not isinstance(values, list) or not 0 < len(values) <= MAX_GRID_VALUES or \
            any(type(v) is not kind for v in values):
        raise ConfigError(f"{where}: grid '{key}' must be a non-empty list of "
                          f"{kind.__name__}s (at most {MAX_GRID_VALUES}), got {_shown(values)}")
    if kind is str and any(not v.isprintable() or len(v) > 1000 for v in values):
        raise ConfigError(f"{where}: grid '{key}' values must be one line of printable text")
    limit = GRID_LIMITS.get(key)
    if limit is not None and any(not 1 <= v <= limit for v in values):
        raise ConfigError(f"{where}: grid '{key}' values must be at least 1 and at most "
                          f"{limit}, got {_shown(values)}")


def _shown(values: Any) -> str:
    """A value of a sweep file, shortened to fit a line."""
    text = repr(values) if not isinstance(values, list) or len(values) <= 20 else \
        f"a list of {len(values)}"
    return text if len(text) <= 80 else text[:77] + "..."


def _points(controllers: list[str], grid: dict[str, list[Any]]) -> list[Point]:
    points = []
    for controller, track, n, k, laps in itertools.product(
            controllers, grid["tracks"], grid["horizon"], grid["safe_set_points"],
            grid["laps"]):
        if controller == "lqr":
            points.append(Point(Case("lqr", None, None, None, track, None), track, n, k, 1))
            continue
        for form, solver, mode, profile in itertools.product(
                grid["constraints"], grid["solvers"], grid["modes"], grid["profiles"]):
            case = Case(controller, solver, mode, profile, track, form)
            points.append(Point(case, track, n, k, laps if controller == "lmpc" else 1))
    return list(dict.fromkeys(points))


@lru_cache(maxsize=8)
def _world(track: str, horizon: int, safe_set_points: int) -> World:
    """One world per (track, N, K_SS) in each worker process."""
    return World(load_track(track), horizon, safe_set_points)


def run_point(point: Point, settings: dict[str, dict[str, Any]], timeout_s: float | None = None,
              solve_limit_s: float = DEFAULTS.solve_limit_s) -> CaseRun:
    """Fly one point (in a worker); its results entry carries the point's parameters.

    With ``timeout_s`` the point runs in its own child process under that wall-clock
    limit, so a solver that crashes takes only its point down (local pool workers can
    have children; Dask's cannot, and Dask itself reports a worker that died), and a
    step longer than ``solve_limit_s`` gets the point flown again guarded.
    """
    from threadpoolctl import threadpool_limits

    from qpbench.run.isolation import run_isolated

    with threadpool_limits(limits=1):
        world = _world(point.track, point.horizon, point.safe_set_points)
        options = RunOptions(laps=point.laps, settings=settings, solve_limit_s=solve_limit_s)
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
            solve_limit_s: float = DEFAULTS.solve_limit_s) -> None:
    """Run every point, handing each finished :class:`CaseRun` to ``on_done``."""
    if scheduler is not None:
        _on_dask(points, settings, scheduler, on_done)
        return
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        futures = {pool.submit(run_point, p, settings, timeout_s, solve_limit_s): p
                   for p in points}
        for future in as_completed(futures):
            on_done(futures[future], _result(future, futures[future]))


def _on_dask(points: list[Point], settings: dict[str, dict[str, Any]], scheduler: str,
             on_done: Any) -> None:
    try:
        from distributed import Client
        from distributed import as_completed as dask_completed
    except ImportError as exc:
        raise ConfigError("--scheduler needs Dask: pip install 'qpbench[dask]'") from exc
    try:
        client = Client(scheduler, timeout=10)
    except (OSError, TimeoutError, ValueError) as exc:
        raise QPBenchError(f"cannot reach the Dask scheduler at {scheduler}: {exc}") from exc
    with client:
        futures = {client.submit(run_point, p, settings, pure=False): p for p in points}
        for future in dask_completed(list(futures)):
            on_done(futures[future], _result(future, futures[future]))


def _result(future: Any, point: Point) -> CaseRun:
    """A finished point, or its crash as a result."""
    try:
        return future.result()  # type: ignore[no-any-return]
    except Exception as exc:  # a dead worker or a broken pool: this point crashed
        entry: dict[str, Any] = {"controller": point.case.controller, "solver": point.case.solver,
                 "mode": point.case.mode, "profile": point.case.profile,
                 "track": point.track, "constraints": point.case.constraints, "id": point.id,
                 "status": "crashed", "error": f"{type(exc).__name__}: {exc}", "laps": [],
                 "solves": solve_summary([]), "params": point.params}
        return CaseRun(entry, [], {})


def sweep_command(path: Path, out: Path, argv: list[str], jobs: int, scheduler: str | None,
                  settings: dict[str, dict[str, Any]], overwrite: bool,
                  say: Callable[[str], None], timeout_s: float = DEFAULTS.case_timeout_s,
                  solve_limit_s: float = DEFAULTS.solve_limit_s) -> int:
    """``qpbench sweep FILE``: run the grid, writing the results as points finish.

    The report is the command line's to write, from the files (:mod:`qpbench.report`).
    """
    from qpbench.results.files import ResultsWriter, metadata
    from qpbench.solvers import backend_class

    points = load_sweep(path)
    solvers = sorted({p.case.solver for p in points if p.case.solver})
    versions = {name: backend_class(name).version() for name in solvers}
    if (out / "results.json").exists() and not overwrite:
        raise ConfigError(f"'{out}' already holds a run's results: --overwrite replaces it")
    where = f"Dask scheduler {scheduler}" if scheduler else f"{jobs} local worker(s)"
    meta = {**metadata(["qpbench", *argv], versions), "threads": 1,
            "track": load_track(points[0].track).as_data(),
            "sweep": {"file": str(path), "points": len(points), "ran_on": where,
                      "parallel_load": scheduler is not None or jobs > 1}}
    writer = ResultsWriter(out, meta, SOLVES_COLUMNS)

    def done(point: Point, run: CaseRun) -> None:
        writer.add(run.entry, run.rows, run.traces)
        say(f"{point.id}: {run.entry['status']}"
              + (f" ({run.entry['error']})" if run.entry["error"] else ""))

    say(f"{len(points)} points on {where}")
    execute(points, settings, jobs, scheduler, done, timeout_s, solve_limit_s)
    say(f"wrote {writer.results_path}")
    return 0
