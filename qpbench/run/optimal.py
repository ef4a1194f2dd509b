"""``qpbench optimal``: the time-optimal lap, warm-started from the best LMPC lap.

The reference lap comes from a run's directory (its fastest completed LMPC lap, from
``results.json`` and ``laps.npz``), else from LMPC flown here for a few laps. The search
(:func:`qpbench.control.optimal.fastest_lap`) and its independent check
(:func:`qpbench.control.optimal.check_lap`) give the lap that
:func:`qpbench.results.optimal_file.write_optimal` stores.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from qpbench import __version__
from qpbench.control.optimal import (
    CHECK_TOL,
    LapCheck,
    OptimalLap,
    Reference,
    Solve,
    check_lap,
    fastest_lap,
)
from qpbench.control.optimal_nlp import casadi_version
from qpbench.control.scenario import World
from qpbench.errors import ResultsError
from qpbench.results.files import load_results
from qpbench.results.optimal_file import write_optimal
from qpbench.results.readers import Unreadable, read_npz, why
from qpbench.run.cases import Case, RunOptions
from qpbench.run.flight import fly_case
from qpbench.untrusted import shown
from qpbench.world.drone import DT, N_STATES, POSITION, VELOCITY, DroneModel

log = logging.getLogger(__name__)

REFERENCE_LAPS = 5
"""LMPC laps flown for a reference when no run is given (PIQP's reach 37.3 s by lap 5)."""
REFERENCE_SOLVER = "piqp"
"""The backend of that reference flight: an exact one (OSQP's laps are 20 s slower)."""


def best_lmpc_lap(run_dir: Path, world: World) -> Reference:
    """The fastest completed LMPC lap of a run, as positions turned into a first guess.

    ``laps.npz`` keeps positions only: the guess's velocities are their differences over
    the position rows' 0.025 per step, its angles zero and its inputs hover; IPOPT starts
    from it infeasible and finds the model's own states.
    """
    doc = load_results(run_dir)
    laps = [(lap["lap_time_s"], case["id"], lap["lap"]) for case in doc["cases"]
            if case["controller"] == "lmpc" for lap in case["laps"] if lap.get("completed", True)]
    if not laps:
        raise ResultsError(f"{shown(run_dir)} holds no completed LMPC lap to start from")
    _, case_id, number = min(laps)
    path = run_dir / "laps.npz"
    try:
        traces = read_npz(path)
    except (OSError, Unreadable) as exc:
        raise ResultsError(f"cannot read the lap traces {shown(path)}: {why(exc)}") from exc
    prefix = f"{case_id}/lap{number}"
    position, s = traces.get(f"{prefix}/position"), traces.get(f"{prefix}/s")
    if position is None or s is None or position.ndim != 2 or position.shape[1] != 3 \
            or s.shape != (len(position),) or len(s) < 2:
        raise ResultsError(f"{shown(path)} lacks the positions of lap {number} of {case_id!r}")
    if position.dtype.kind not in "iuf" or s.dtype.kind not in "iuf" \
            or not (np.isfinite(position).all() and np.isfinite(s).all()):
        raise ResultsError(f"{shown(path)}: the positions of lap {number} of {case_id!r} are "
                           "not all finite numbers (IPOPT would start from them)")
    unwrapped = np.unwrap(s, period=world.waypoints.length)
    return _from_positions(position, unwrapped - unwrapped[0], world.model,
                           f"{run_dir}: {case_id} lap {number}")


def _from_positions(position: np.ndarray, s: np.ndarray, model: DroneModel,
                    source: str) -> Reference:
    """A guess from a lap's positions: velocities by differences, no angles, hover."""
    x = np.zeros((len(position), N_STATES))
    x[:, POSITION] = position
    pace = np.diff(position, axis=0) / model.A[POSITION[0], VELOCITY[0]]
    x[:-1, VELOCITY] = pace
    x[-1, VELOCITY] = pace[-1]
    u = np.tile(model.hover_input, (len(position) - 1, 1))
    return Reference(x, u, s, len(u), source)


def flown_lmpc_lap(world: World, laps: int = REFERENCE_LAPS,
                   solver: str = REFERENCE_SOLVER) -> Reference:
    """The fastest of ``laps`` LMPC laps flown here (safe form), with its states and inputs."""
    case = Case("lmpc", solver, "hot", "default", world.track.name, "safe")
    outcome = fly_case(world, case, RunOptions(laps=laps), lambda lap, n: log.info(
        "reference: LMPC lap %d, %.2f s", n, lap[0].lap_time_s))
    done = [lap for lap, _ in outcome.laps if lap.completed]
    if not done:
        raise ResultsError(f"LMPC with {solver} flew no lap to start from: {outcome.error}")
    best = min(done, key=lambda lap: lap.steps)
    s = np.unwrap(best.log.s, period=world.waypoints.length)
    return Reference(best.log.x, best.log.u, s - s[0], best.steps,
                     f"LMPC flown with {solver}, lap {done.index(best) + 1} of {laps}")


def optimal_lap(world: World, reference: Reference,
                on_solve: Callable[[Solve], None] | None = None) -> tuple[OptimalLap, LapCheck]:
    """The search from ``reference``, and its check; an unchecked lap is an error."""
    lap = fastest_lap(world.model, world.waypoints, reference, on_solve)
    check = check_lap(world.model, world.waypoints, lap.attempt.x, lap.attempt.u)
    if check.worst > CHECK_TOL or check.finish_step != lap.steps:
        raise ResultsError(f"the optimal lap of {lap.steps} steps fails its check: {check}")
    return lap, check


def save_optimal(path: Path, world: World, lap: OptimalLap, check: LapCheck,
                 reference: Reference, command: list[str]) -> None:
    """Write the lap (:mod:`qpbench.results.optimal_file`) with its search and check."""
    x, u = lap.attempt.x, lap.attempt.u
    coords = world.waypoints.project(np.ascontiguousarray(x[:, POSITION]))
    arrays = {"position": x[:, POSITION], "s": coords.s, "e_l": coords.e_l, "e_n": coords.e_n,
              "speed": np.linalg.norm(np.diff(x[:, POSITION], axis=0), axis=1) / DT,
              "x": x, "u": u}
    meta: dict[str, Any] = {
        "lap_time_s": round(lap.lap_time_s, 10), "steps": lap.steps,
        "unreached_steps": lap.unreached, "track": world.track.name,
        "track_length_m": world.waypoints.length, "reference": reference.source,
        "reference_steps": reference.steps, "check": asdict(check),
        "solves": [asdict(s) for s in lap.solves], "qpbench_version": __version__,
        "casadi_version": casadi_version(), "command": command,
    }
    write_optimal(path, arrays, meta)
