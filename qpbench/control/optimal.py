r"""The time-optimal lap of a track: the fewest steps of a vehicle that finish it.

The vehicle is the paper's affine model or the nonlinear plant, each within its own boxes
(:mod:`qpbench.control.optimal_dynamics`). Lap time is counted as every LMPC lap is (steps
x 0.05 s, the paper's convention) and the vehicle is stepped at its own period, so the
minimum time is an integer number of steps.
:func:`fastest_lap` searches it with the maximum-progress NLPs of
:mod:`qpbench.control.optimal_nlp`: a step count N *reaches* when its maximal progress is at
least the track length. It starts at the reference lap's own step count (the best LMPC lap,
whose states and inputs are a feasible first guess when it stayed in the tube). At each N
the greedy lap (the most progress at every step) is solved first, from the prefix of the
shortest lap found so far; the first step where it passes the finish is a shorter lap, and
the search goes on one step below it. When the greedy lap falls short, the maximum of the
final progress decides; when that falls short too, N + 1 is the answer. What it finds is
a *locally* optimal lap of the same vehicle, input bounds, state box and tube (not
relaxed): IPOPT's answer of a non-convex problem.
:func:`check_lap` judges the answer independently: the vehicle's defects (its own numeric
step), its boxes, and the exact track coordinates of every state (the simulation's
projection, not the NLP's spline).
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from qpbench.control.optimal_dynamics import LapDynamics, Vehicle, lap_dynamics
from qpbench.control.optimal_nlp import (
    OBJECTIVES,
    SOLVED,
    SPLINE_MARGIN_M,
    Attempt,
    MaxProgress,
)
from qpbench.errors import ConfigError
from qpbench.world.drone import DT, N_STATES, POSITION
from qpbench.world.waypoints import Waypoints

log = logging.getLogger(__name__)

MAX_SOLVES = 16
"""The most NLP solves of one search (each 10 to 60 s on the paper track)."""
PACE_FLOOR_M = 0.05
"""The least progress per step assumed when the search estimates the steps still missing."""
CHECK_TOL = 1e-6
"""What :func:`check_lap` allows: model defects, box excess and tube excess."""


@dataclass(frozen=True)
class Reference:
    """The lap the search starts from: states (n + 1, 10), inputs (n, 3), progress (n + 1,).

    It may run past the finish line (LMPC's laps do) and it need not be feasible.
    """

    x: np.ndarray
    u: np.ndarray
    s: np.ndarray
    steps: int
    """Its own lap's step count, the search's first N."""
    source: str

    def __post_init__(self) -> None:
        n = len(self.u)
        if self.x.shape != (n + 1, N_STATES) or self.s.shape != (n + 1,) or n < self.steps:
            raise ValueError(f"Reference: x {self.x.shape}, u {self.u.shape} and s "
                             f"{self.s.shape} do not make a lap of {self.steps} steps")

    def guess(self, steps: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """A guess of ``steps`` steps: its prefix, else the whole lap stretched in time."""
        if steps <= len(self.u):
            return self.x[: steps + 1], self.u[:steps], self.s[: steps + 1]
        src = np.linspace(0.0, len(self.u), steps + 1)
        grid = np.arange(len(self.x))
        x = np.stack([np.interp(src, grid, col) for col in self.x.T], axis=1)
        u = np.stack([np.interp(src[:-1], grid[:-1], col) for col in self.u.T], axis=1)
        return x, u, np.interp(src, grid, self.s)


@dataclass(frozen=True)
class Solve:
    """One NLP solve of the search."""

    steps: int
    objective: str
    """``sum`` (the greedy lap) or ``final`` (the maximum final progress)."""
    progress_m: float
    status: str
    iterations: int
    seconds: float


@dataclass(frozen=True)
class OptimalLap:
    """The shortest lap the search found, with the search's solves."""

    attempt: Attempt
    solves: list[Solve] = field(default_factory=list)
    unreached: int | None = None
    """The step count one fewer that did not reach (None: the search ran out of solves
    before it showed that the lap's count is the fewest)."""

    @property
    def steps(self) -> int:
        """Its step count."""
        return self.attempt.steps

    @property
    def lap_time_s(self) -> float:
        """Its lap time, steps x 0.05 s."""
        return self.steps * DT


def fastest_lap(
    vehicle: Vehicle | LapDynamics, waypoints: Waypoints, reference: Reference,
    on_solve: Callable[[Solve], None] | None = None, max_solves: int = MAX_SOLVES,
    margin_m: float = 0.0,
) -> OptimalLap:
    """Search the fewest steps that finish the lap (the module's recipe) on ``vehicle``.

    ``margin_m`` keeps the lap that far inside the tube (the safe form's 0.5 m), beyond
    the spline's own :data:`~qpbench.control.optimal_nlp.SPLINE_MARGIN_M`.
    """
    length = waypoints.length
    solves: list[Solve] = []
    best: Attempt | None = None
    steps = reference.steps
    while len(solves) < max_solves and steps >= 1:
        attempt = _reach(vehicle, waypoints, steps, best, reference, solves, on_solve,
                         margin_m)
        finish = attempt.finish(length)
        if finish is None and best is not None:
            return OptimalLap(best, solves, steps)
        if finish is None:  # the reference's own count is too few: add the shortfall
            pace = max(float(attempt.s[-1] - attempt.s[-2]), PACE_FLOOR_M)
            steps += max(1, math.ceil((length - attempt.progress) / pace))
            continue
        best = attempt.prefix(finish)
        steps = finish - 1
    if best is None:
        raise ConfigError(f"no lap reached the finish in {len(solves)} solves (the most "
                          f"steps tried: {max(s.steps for s in solves)})")
    log.warning("optimal lap: %d solves did not show that %d steps are the fewest",
                len(solves), best.steps)
    return OptimalLap(best, solves, None)


def _reach(vehicle: Vehicle | LapDynamics, waypoints: Waypoints, steps: int, best: Attempt | None,
           reference: Reference, solves: list[Solve],
           on_solve: Callable[[Solve], None] | None, margin_m: float = 0.0) -> Attempt:
    """Whether ``steps`` steps reach: the greedy lap first, then the final-progress one.

    The greedy lap (``sum``) starts from the best lap's prefix, else from the reference;
    only when it falls short does the final-progress problem decide, from its answer.
    """
    if best is not None and best.steps >= steps:
        guess = best.x[: steps + 1], best.u[:steps], best.s[: steps + 1]
    else:
        guess = reference.guess(steps)
    for objective in OBJECTIVES[::-1]:  # "sum", then "final"
        start = time.perf_counter()
        attempt = MaxProgress(vehicle, waypoints, steps, SPLINE_MARGIN_M + margin_m,
                              objective).solve(*guess)
        solve = Solve(steps, objective, attempt.progress, attempt.status, attempt.iterations,
                      time.perf_counter() - start)
        solves.append(solve)
        log.debug("optimal lap: %s", solve)
        if on_solve is not None:
            on_solve(solve)
        if attempt.finish(waypoints.length) is not None:
            break
        if attempt.status == SOLVED:
            guess = attempt.x, attempt.u, attempt.s
    return attempt


@dataclass(frozen=True)
class LapCheck:
    """How far a lap is from the model and its constraints (0 where it holds them)."""

    defect: float
    """Largest ``|x_{k+1} - f(x_k, u_k)|``, with ``|x_0|`` (the start at rest)."""
    input_excess: float
    """Largest distance of an input outside its bounds."""
    state_excess: float
    """Largest distance of a state outside its box."""
    tube_excess_m: float
    """Largest distance outside the true tube, by the exact track coordinates."""
    finish_step: int | None
    """The first step whose unwrapped progress reaches the track length."""

    @property
    def worst(self) -> float:
        """The largest of the four excesses."""
        return max(self.defect, self.input_excess, self.state_excess, self.tube_excess_m)


def check_lap(vehicle: Vehicle | LapDynamics, waypoints: Waypoints, x: np.ndarray,
              u: np.ndarray) -> LapCheck:
    """Judge a lap of states ``x`` (n + 1, 10) and inputs ``u`` (n, 3) independently.

    The step is ``vehicle``'s own (the model's matrices, the plant's
    :meth:`~qpbench.world.plant.NonlinearPlant.step`) and the boxes are its bounds.
    """
    dynamics = lap_dynamics(vehicle)
    step, boxes = dynamics.step_rows(x[:-1], u), dynamics.bounds
    defect = max(float(np.abs(x[1:] - step).max(initial=0.0)), float(np.abs(x[0]).max()))
    positions = np.ascontiguousarray(x[:, POSITION])
    coords = waypoints.project(positions)
    outside = waypoints.excursion(coords).max(initial=0.0)
    progress = np.unwrap(coords.s, period=waypoints.length)
    progress -= progress[0]
    reached = np.flatnonzero(progress >= waypoints.length)
    return LapCheck(
        defect=defect,
        input_excess=_excess(u, boxes.u_lo, boxes.u_hi),
        state_excess=_excess(x, boxes.x_lo, boxes.x_hi),
        tube_excess_m=float(outside),
        finish_step=int(reached[0]) if len(reached) else None,
    )


def _excess(values: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> float:
    """The largest distance of a row of ``values`` outside the box ``[lo, hi]`` (0 inside)."""
    return float(np.maximum(np.maximum(values - hi, lo - values), 0.0).max(initial=0.0))
