"""Closed-loop laps: plant steps, lap detection and the per-step log.

The plant is the controller's own affine model (no mismatch, as in the paper), or another
one (:mod:`qpbench.world.plant`) that the controllers know nothing of. A lap
starts at rest at the origin (s = 0, on the centreline) and is complete when the drone's
unwrapped progress along the centreline reaches one track length, which is the NOTES
rule: having passed the far half of the track, it crosses s = 0 again. Lap time is
``steps x 0.05 s``. A lap may go on for ``extra_steps`` past the finish line so that its
trajectory can serve as a safe set that reaches beyond the line.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from qpbench.world._kernels import LapStepArrays, lap_step
from qpbench.world.drone import DT, N_INPUTS, N_STATES, POSITION, DroneModel
from qpbench.world.waypoints import Waypoints

MAX_LAP_STEPS = 6000
"""Steps (300 s) after which a lap that has not finished is ended as failed, by default."""
MAX_LAP_S = 3600.0
"""The longest lap limit (an hour of flight): a lap's arrays are sized by it."""


@dataclass(frozen=True)
class LapLimits:
    """When an unfinished lap is ended as failed, with its reason.

    A lap fails when it has not finished after ``max_steps``, when the drone is more
    than ``max_excursion_m`` outside the tube, or when its progress along the centreline
    over the last ``stall_steps`` is less than ``stall_m``. The tube of the paper's track
    is 15 m wide; an exact solve of the paper's formulation leaves it by up to 2.4 m.
    """

    max_steps: int = MAX_LAP_STEPS
    max_excursion_m: float = 5.0
    stall_steps: int = 200
    stall_m: float = 1.0

    def __post_init__(self) -> None:
        for name in ("max_steps", "stall_steps"):
            if getattr(self, name) < 1:
                raise ValueError(f"LapLimits.{name} must be at least 1, got {getattr(self, name)}")
        if self.max_steps > round(MAX_LAP_S / DT):
            raise ValueError(f"LapLimits.max_steps must be at most {round(MAX_LAP_S / DT)} "
                             f"({MAX_LAP_S:g} s of flight), got {self.max_steps}")
        for name in ("max_excursion_m", "stall_m"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"LapLimits.{name} must be finite and >= 0, got {value}")


def lap_steps(seconds: float) -> int:
    """The steps of ``seconds`` of flight, rounded up: a lap limit given in seconds."""
    if not (np.isfinite(seconds) and 0 < seconds <= MAX_LAP_S):
        raise ValueError(f"a lap limit must be above 0 and at most {MAX_LAP_S:g} s, got "
                         f"{seconds}")
    return max(1, int(np.ceil(seconds / DT - 1e-9)))


class Controller(Protocol):
    """What the simulation needs of a controller."""

    def reset(self) -> None:
        """Prepare for a new lap from rest at the origin."""

    def control(self, x: np.ndarray) -> np.ndarray:
        """The input to apply in state ``x``."""


@dataclass(frozen=True)
class LapLog:
    """Per-step record of one lap, the extension past the finish line included.

    ``x`` has one row more than ``u``: the state after the last input. ``s``, ``e_l``,
    ``e_n`` and ``inside`` are those of each state in ``x``; ``speed`` is the distance flown
    in each step divided by 0.05 s.
    """

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    s: np.ndarray
    e_l: np.ndarray
    e_n: np.ndarray
    speed: np.ndarray
    inside: np.ndarray


@dataclass(frozen=True)
class LapResult:
    """Outcome of one lap."""

    completed: bool
    steps: int
    """Steps to the finish line (or steps flown, when not completed)."""
    max_lateral_m: float
    """Largest lateral excursion beyond the tube over the lap, m."""
    max_vertical_m: float
    """Largest vertical excursion beyond the tube over the lap, m."""
    steps_outside: int
    reason: str = ""
    log: LapLog = field(repr=False, default=None)  # type: ignore[assignment]

    @property
    def lap_time_s(self) -> float:
        """Lap time by the paper's convention, steps x 0.05 s."""
        return self.steps * DT

    @property
    def time_outside_s(self) -> float:
        """Time spent outside the tube, s."""
        return self.steps_outside * DT

    @property
    def max_excursion_m(self) -> float:
        """Largest excursion beyond the tube in either direction, m."""
        return max(self.max_lateral_m, self.max_vertical_m)


class Plant(Protocol):
    """What the simulation steps when the plant is not the affine model itself."""

    def step(self, x: np.ndarray, u: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """The state one step after ``x`` under the input ``u``."""


def fly_lap(
    model: DroneModel,
    waypoints: Waypoints,
    controller: Controller,
    extra_steps: int = 0,
    limits: LapLimits = LapLimits(),
    plant: Plant | None = None,
) -> LapResult:
    """Fly one lap from rest at the origin, then ``extra_steps`` beyond the finish.

    The plant is ``model`` itself unless ``plant`` is given (:mod:`qpbench.world.plant`).
    """
    if plant is not None:
        controller = _PlantStepped(controller, plant, model)
        model = controller.carrier
    total = limits.max_steps + extra_steps
    xs = np.zeros((total + 1, N_STATES))
    us = np.zeros((total, N_INPUTS))
    coords = np.zeros((total + 1, 3))
    progress = np.zeros(total + 1)
    length = waypoints.length
    controller.reset()
    hint, finish, reason = 0, None, ""
    coords[0] = waypoints.project_one(xs[0, POSITION], 0)[:3]
    step = tuple(_bind_step(model, waypoints, limits.stall_steps, xs, us, coords, progress))
    max_excursion, stall_m = limits.max_excursion_m, limits.stall_m
    k = 0
    while finish is None or k < finish + extra_steps:
        if finish is None and k >= limits.max_steps:
            reason = f"no finish within {k} steps"
            break
        u = controller.control(xs[k])
        hint, flown, excursion, gain = lap_step(*step, k, u, hint)  # step: a plain tuple
        k += 1
        if finish is None:
            if flown >= length:
                finish = k
            elif excursion > max_excursion or gain < stall_m:
                reason = _lap_failure(limits, k, excursion)
                break
    return _result(waypoints, xs[: k + 1], us[:k], coords[: k + 1], finish, k, reason)


class _PlantStepped:
    """A controller whose every input also steps another plant, for the compiled lap step.

    The lap step (:func:`qpbench.world._kernels.lap_step`) advances ``A x + B u + C``; with
    ``A = 0``, ``B = 0`` and ``C`` the plant's next state, written here as the input is
    given, it records that state and projects it as it does the model's.
    """

    def __init__(self, controller: Controller, plant: Plant, model: DroneModel) -> None:
        self.controller, self.plant = controller, plant
        zero = np.zeros_like
        self.carrier = DroneModel(zero(model.A), zero(model.B), np.zeros(N_STATES))

    def reset(self) -> None:
        self.controller.reset()

    def control(self, x: np.ndarray) -> np.ndarray:
        u = self.controller.control(x)
        self.plant.step(x, u, out=self.carrier.C)
        return u


def _bind_step(
    model: DroneModel, waypoints: Waypoints, stall_steps: int, xs: np.ndarray, us: np.ndarray,
    coords: np.ndarray, progress: np.ndarray,
) -> LapStepArrays:
    """The constant arguments of :func:`qpbench.world._kernels.lap_step` for one lap."""
    return LapStepArrays(
        A=model.A, B=model.B, C=model.C, position=POSITION, bound=waypoints.bound,
        **waypoints.search_tables._asdict(), **waypoints.projection_tables._asdict(),
        stall_steps=stall_steps, xs=xs, us=us, coords=coords, progress=progress,
    )


def _lap_failure(limits: LapLimits, k: int, excursion: float) -> str:
    """Why the unfinished lap ends at step ``k``: out of the tube, else stalled."""
    if excursion > limits.max_excursion_m:
        return f"left the tube by {excursion:.2f} m at step {k} (limit {limits.max_excursion_m} m)"
    return (f"stalled: less than {limits.stall_m} m of progress in {limits.stall_steps} "
            f"steps, at step {k}")


def _result(
    waypoints: Waypoints, xs: np.ndarray, us: np.ndarray, coords: np.ndarray,
    finish: int | None, flown: int, reason: str,
) -> LapResult:
    over = np.maximum(np.abs(coords[:, 1:]) - waypoints.bound, 0.0)
    inside = ~np.any(over > 0, axis=1)
    steps = finish if finish is not None else flown
    lap = slice(0, steps + 1)
    speed = np.linalg.norm(np.diff(xs[:, POSITION], axis=0), axis=1) / DT
    log = LapLog(
        t=np.arange(len(xs)) * DT, x=xs, u=us, s=coords[:, 0], e_l=coords[:, 1],
        e_n=coords[:, 2], speed=speed, inside=inside,
    )
    return LapResult(
        completed=finish is not None,
        steps=steps,
        max_lateral_m=float(over[lap, 0].max()),
        max_vertical_m=float(over[lap, 1].max()),
        steps_outside=int((~inside[lap]).sum()),
        reason=reason,
        log=log,
    )
