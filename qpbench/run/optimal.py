"""``qpbench optimal``: the time-optimal lap, warm-started from the best LMPC lap.

The lap is flown on the world's plant: the paper's affine model, or the nonlinear plant
within its bounds. The reference lap comes from a run's directory (its fastest completed
LMPC lap, from ``results.json`` and ``laps.npz``; the run must have been flown on the same
plant with the same parameters), else from LMPC flown here for a few laps (the affine
model) or from the centreline (the nonlinear plant, :func:`centreline_lap`). The search
(:func:`qpbench.control.optimal.fastest_lap`) and its independent check
(:func:`qpbench.control.optimal.check_lap`) give the lap that
:func:`qpbench.results.optimal_file.write_optimal` stores.
"""

from __future__ import annotations

import logging
import math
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
from qpbench.control.optimal_dynamics import LapDynamics, lap_dynamics
from qpbench.control.optimal_nlp import casadi_version
from qpbench.control.scenario import World
from qpbench.errors import ConfigError, ResultsError, UsageError
from qpbench.results.files import load_results
from qpbench.results.optimal_file import BOUNDS, write_optimal
from qpbench.results.plant_record import plant_difference, plant_record
from qpbench.results.readers import Unreadable, read_npz, why
from qpbench.results.schema import SchemaError
from qpbench.run.cases import Case, RunOptions
from qpbench.run.flight import fly_case
from qpbench.untrusted import shown
from qpbench.world.drone import DT, N_STATES, POSITION, VELOCITY, S
from qpbench.world.plant import STEP_S, NonlinearPlant

log = logging.getLogger(__name__)

REFERENCE_LAPS = 5
"""LMPC laps flown for a reference when no run is given (PIQP's reach 37.3 s by lap 5)."""
REFERENCE_SOLVER = "piqp"
"""The backend of that reference flight: an exact one (OSQP's laps are 20 s slower)."""
GUESS_SPEED_M_S = 8.0
"""The nonlinear plant's centreline guess: its cruising speed (:func:`centreline_lap`)."""
GUESS_ACCEL_M_S2 = 2.0
"""The centreline guess's acceleration from rest to its cruising speed."""
GUESS_TILT = 0.2
"""The nonlinear plant's guesses hold pitch and roll at this share of the tilt bound."""


def lap_of(world: World) -> LapDynamics:
    """What the world's laps are flown on: its nonlinear plant, else the paper's model."""
    if world.plant is None:
        return lap_dynamics(world.model)
    if isinstance(world.plant, NonlinearPlant):
        return lap_dynamics(world.plant)
    raise ConfigError(f"the optimal lap flies the affine model or the nonlinear plant, not "
                      f"a {type(world.plant).__name__}")


def plant_of(dynamics: LapDynamics) -> dict[str, Any]:
    """The plant's record, as ``results.json`` keeps it (``meta.plant``)."""
    return {"name": dynamics.name, "params": dynamics.params}


def check_run_plant(run_dir: Path, doc: dict[str, Any], dynamics: LapDynamics) -> None:
    """Refuse a run flown on another plant, or on the same with other parameters."""
    meta = doc.get("meta", {})
    try:
        found = plant_record(meta.get("plant"), "meta.plant")
    except SchemaError as exc:
        raise ResultsError(f"{shown(run_dir / 'results.json')} is damaged: {exc}") from exc
    difference = plant_difference(found, plant_of(dynamics))
    if difference is not None:
        raise UsageError(f"the run in {shown(run_dir)} was flown on the {difference} (--plant, "
                         f"--plant-file): its laps are no start for this plant's lap")


def best_lmpc_lap(run_dir: Path, world: World) -> Reference:
    """The fastest completed LMPC lap of a run, as positions turned into a first guess.

    The run must have been flown on the world's plant (:func:`check_run_plant`).
    ``laps.npz`` keeps positions only: the guess's velocities are their differences over
    the position rows' 0.025 per step, its inputs hover and its angles zero (the affine
    model) or :data:`GUESS_TILT` of the tilt bound (the nonlinear plant, see
    :func:`centreline_lap`); IPOPT starts from it infeasible and finds the plant's own
    states.
    """
    doc = load_results(run_dir)
    dynamics = lap_of(world)
    check_run_plant(run_dir, doc, dynamics)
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
    return _from_positions(position, unwrapped - unwrapped[0], dynamics,
                           f"{run_dir}: {case_id} lap {number}")


def centreline_lap(world: World, speed: float = GUESS_SPEED_M_S,
                   accel: float = GUESS_ACCEL_M_S2) -> Reference:
    """The nonlinear plant's start without a run: the centreline, flown at one speed.

    From rest it speeds up at ``accel`` to ``speed`` and holds it to the finish; its
    positions make the guess as a run's lap does (:func:`_from_positions`). Why this and
    not the LQR lap flown on the plant: that lap tilts to nearly 2 rad at 22 rad/s and
    pushes the thrust past its bound (LQR knows no bound), so, clipped into the bounds,
    it is neither near a lap of the plant nor short (2719 steps on the paper track). The
    centreline at 8 m/s is slower than the optimal lap on both bundled tracks, so the
    search's first, greedy solve passes the finish and the search only goes down.

    Its pitch and roll are not zero but :data:`GUESS_TILT` of the tilt bound. The bound is
    a box on each axis, so a lap at the pitch bound that has lift to spare can roll to
    shed it and keep its forward thrust; at zero roll, on a track that lies in a plane
    (the bundled loop), the NLP sits on that saddle of a symmetry, and IPOPT, with a
    curvature it must correct at every iteration, crept without converging for 3000
    iterations (a 400-step greedy solve on the loop), where from 0.02 to 0.1 rad of
    roll it converged in about 220.
    """
    dynamics = lap_of(world)
    length = world.waypoints.length
    ramp_s = speed / accel
    flight_s = ramp_s + (length - accel * ramp_s**2 / 2) / speed
    t = np.arange(math.ceil(flight_s / STEP_S) + 1) * STEP_S
    s = np.where(t < ramp_s, accel * t**2 / 2, accel * ramp_s**2 / 2 + speed * (t - ramp_s))
    position, _, _ = world.waypoints.centreline.evaluate(s)
    return _from_positions(position, s, dynamics,
                           f"the centreline at {speed:g} m/s, from rest at {accel:g} m/s^2")


def _from_positions(position: np.ndarray, s: np.ndarray, dynamics: LapDynamics,
                    source: str) -> Reference:
    """A guess from a lap's positions: velocities by differences, hover, the guess's tilt.

    The tilt is zero for the affine model, :data:`GUESS_TILT` of the bound for the plant.
    """
    x = np.zeros((len(position), N_STATES))
    x[:, POSITION] = position
    pace = np.diff(position, axis=0) / STEP_S
    x[:-1, VELOCITY] = pace
    x[-1, VELOCITY] = pace[-1]
    if dynamics.name == "nonlinear":
        tilt = GUESS_TILT * dynamics.bounds.x_hi[[S.TH1, S.TH2]]
        x[1:, [S.TH1, S.TH2]] = tilt
    u = np.tile(dynamics.hover, (len(position) - 1, 1))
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
                on_solve: Callable[[Solve], None] | None = None,
                margin_m: float = 0.0) -> tuple[OptimalLap, LapCheck]:
    """The search from ``reference`` on the world's plant, and its check against the same.

    An unchecked lap is an error. ``margin_m`` keeps the lap that far inside the tube (a
    constraint form's margin).
    """
    dynamics = lap_of(world)
    lap = fastest_lap(dynamics, world.waypoints, reference, on_solve, margin_m=margin_m)
    check = check_lap(dynamics, world.waypoints, lap.attempt.x, lap.attempt.u)
    if check.worst > CHECK_TOL or check.finish_step != lap.steps:
        raise ResultsError(f"the optimal lap of {lap.steps} steps fails its check: {check}")
    if lap.attempt.drift > CHECK_TOL:  # the NLP's step is not the plant's
        raise ResultsError(f"the optimal lap of {lap.steps} steps, flown again on the plant, "
                           f"strays {lap.attempt.drift:.1e} from the NLP's states")
    return lap, check


def save_optimal(path: Path, world: World, lap: OptimalLap, check: LapCheck,
                 reference: Reference, command: list[str], margin_m: float = 0.0) -> None:
    """Write the lap (:mod:`qpbench.results.optimal_file`) with its search and check.

    ``tube_margin_m`` in its metadata says how far inside the tube it was kept.

    Its plant (name and parameters, as a run records its own) and the bounds the lap was
    held to go with it, so that a report sets it only beside laps of the same plant.
    """
    x, u = lap.attempt.x, lap.attempt.u
    dynamics = lap_of(world)
    bounds = dynamics.bounds
    coords = world.waypoints.project(np.ascontiguousarray(x[:, POSITION]))
    arrays = {"position": x[:, POSITION], "s": coords.s, "e_l": coords.e_l, "e_n": coords.e_n,
              "speed": np.linalg.norm(np.diff(x[:, POSITION], axis=0), axis=1) / DT,
              "x": x, "u": u}
    meta: dict[str, Any] = {
        "lap_time_s": round(lap.lap_time_s, 10), "steps": lap.steps,
        "unreached_steps": lap.unreached, "track": world.track.name,
        "tube_margin_m": margin_m,
        "track_length_m": world.waypoints.length, "reference": reference.source,
        "reference_steps": reference.steps, "check": asdict(check),
        "drift": lap.attempt.drift,
        "solves": [asdict(s) for s in lap.solves], "qpbench_version": __version__,
        "casadi_version": casadi_version(), "command": command,
        "plant": plant_of(dynamics),
        "bounds": {key: getattr(bounds, key).tolist() for key in BOUNDS},
    }
    write_optimal(path, arrays, meta)
