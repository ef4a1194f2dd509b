r"""The plants a lap is flown on: the paper's affine model, or a nonlinear drone.

The paper's model is an exact zero-order-hold discretisation of a point mass over
:math:`h = 0.025` s (its position rows; lap time is still counted at 0.05 s a step, the
paper's convention), pushed by a thrust whose direction is linearised about hover:
:math:`\ddot x_1 = g\,\theta_1`, :math:`\ddot x_2 = g\,\theta_2`,
:math:`\ddot x_3 = k_T u_3 - g`, with :math:`g = 0.2453 / h = 9.812` and
:math:`k_T = 0.0175 / h = 0.7`, and the identified discrete attitude loops
:math:`A_\theta, B_l` of each horizontal axis.

The nonlinear plant keeps those attitude loops and the hold of the attitude and the inputs
over a step, but rotates the actual thrust by the actual pitch and roll, against gravity,
with a linear drag and an error of the thrust map:

.. math::

    \ddot p = (1 + \epsilon)\,k_T u_3
    \begin{bmatrix} \sin\theta_1 \\ \cos\theta_1 \sin\theta_2 \\
    \cos\theta_1 \cos\theta_2 \end{bmatrix}
    - g\,e_3 - D\,\dot p ,

integrated over h with ``substeps`` classical Runge-Kutta (RK4) steps. Its linearisation at
hover is the paper's model: with :math:`\epsilon = 0` and D = 0 the acceleration is
constant over a step, so RK4 is exact, and the Jacobians of a step are the paper's A and
B except where the paper prints :math:`g h^2 / 2 = 0.0030665` as 0.0031.

The attitude and the thrust are held over a step, so the step is linear in the position,
the velocity and the forcing :math:`a = (1 + \epsilon) k_T u_3 r(\theta) - g e_3` (RK4 on
:math:`\dot v = a - D v` is a linear map): :meth:`NonlinearPlant.linearise` gives its exact
Jacobians about any state and input from that map and the derivatives of :math:`r`.

The plant also holds the bounds a quadrotor flies within (:class:`VehicleBounds`): a tilt
bound on pitch and roll at which full thrust still holds altitude with a margin, a bound
on their rates, and a thrust from 0 to its maximum. The ``ltv`` model's QPs carry them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np

from qpbench.world._linearise import StepMaps, linearise_steps
from qpbench.world.drone import (
    N_INPUTS,
    N_STATES,
    POSITION,
    STATE_BOUND,
    VELOCITY,
    DroneModel,
    S,
    U,
)

PLANTS = ("affine", "nonlinear")
"""The plants ``--plant`` names: the paper's model itself, or :class:`NonlinearPlant`."""
STEP_S = 0.025
"""The model's own integration period, its position rows' 0.025 per step."""
ATTITUDE = ((S.TH1, S.DTH1), (S.TH2, S.DTH2))
"""The attitude loop's states of each horizontal axis."""
HOLD_MARGIN = 1.05
"""Full thrust at the tilt bound on both axes must hold at least this much of gravity."""
ATTITUDE_INPUT_BOUND = (15.0, 5.0)
"""The attitude commands' bounds, the paper's (the tilt and its rate bound the attitude)."""


@dataclass(frozen=True)
class PlantParameters:
    """The nonlinear plant's physics (documented in the bundled ``nonlinear.toml``)."""

    gravity: float = 0.2453 / STEP_S
    thrust_gain: float = 0.0175 / STEP_S
    thrust_map_error: float = 0.0
    drag: tuple[float, float, float] = (0.0, 0.0, 0.0)
    substeps: int = 1
    max_tilt: float = 0.5
    """Bound on pitch and on roll, rad."""
    max_tilt_rate: float = 5.0
    """Bound on the pitch and roll rates, rad/s."""
    max_thrust: float = 20.0
    """The thrust input's upper bound (its lower bound is 0), in units of u3."""

    def __post_init__(self) -> None:
        for name, low, high in (("gravity", 0.0, 100.0), ("thrust_gain", 0.0, 100.0)):
            value = getattr(self, name)
            if not (np.isfinite(value) and low < value <= high):
                raise ValueError(f"PlantParameters.{name} must be in ({low}, {high}], got "
                                 f"{value}")
        if not (np.isfinite(self.thrust_map_error) and -0.5 <= self.thrust_map_error <= 0.5):
            raise ValueError(f"PlantParameters.thrust_map_error must be in [-0.5, 0.5], got "
                             f"{self.thrust_map_error}")
        if len(self.drag) != 3 or not all(np.isfinite(d) and 0 <= d <= 10 for d in self.drag):
            raise ValueError(f"PlantParameters.drag must be three numbers in [0, 10] (1/s), "
                             f"got {self.drag}")
        if not 1 <= self.substeps <= 100:
            raise ValueError(f"PlantParameters.substeps must be 1 to 100, got {self.substeps}")
        self._check_bounds()

    def _check_bounds(self) -> None:
        """The vehicle's bounds: finite, in range, and full thrust holds altitude at the tilt."""
        for name, low, high in (("max_tilt", 0.0, np.pi / 2), ("max_tilt_rate", 0.0, 50.0),
                                ("max_thrust", 0.0, 1000.0)):
            value = getattr(self, name)
            if not (np.isfinite(value) and low < value <= high):
                raise ValueError(f"PlantParameters.{name} must be in ({low:g}, {high:g}], got "
                                 f"{value}")
        lift = self.vertical_capacity()
        if lift < HOLD_MARGIN * self.gravity:
            raise ValueError(
                f"PlantParameters.max_tilt {self.max_tilt:g} rad with max_thrust "
                f"{self.max_thrust:g} leaves {lift:.4g} m/s^2 of vertical thrust at the tilt "
                f"bound on both axes; holding altitude with a {HOLD_MARGIN - 1:.0%} margin "
                f"needs {HOLD_MARGIN * self.gravity:.4g}")

    def vertical_capacity(self) -> float:
        """The vertical thrust acceleration at full thrust, tilted to the bound on both axes."""
        return ((1.0 + self.thrust_map_error) * self.thrust_gain * self.max_thrust
                * np.cos(self.max_tilt) ** 2)

    @property
    def bounds(self) -> VehicleBounds:
        """The bounds the vehicle flies within, as box bounds on the model's state and input."""
        return VehicleBounds.of(self)


@dataclass(frozen=True)
class VehicleBounds:
    """Box bounds of a vehicle on the model's ten states and three inputs."""

    x_lo: np.ndarray = field(repr=False)
    x_hi: np.ndarray = field(repr=False)
    u_lo: np.ndarray = field(repr=False)
    u_hi: np.ndarray = field(repr=False)

    @classmethod
    def of(cls, params: PlantParameters) -> VehicleBounds:
        """The paper's state box with the tilt and its rate bounded; a thrust of 0 to max."""
        x_hi = STATE_BOUND.copy()
        x_hi[[S.TH1, S.TH2]] = params.max_tilt
        x_hi[[S.DTH1, S.DTH2]] = params.max_tilt_rate
        u_hi = np.array([*ATTITUDE_INPUT_BOUND, params.max_thrust])
        u_lo = -u_hi
        u_lo[U.THRUST] = 0.0
        return cls(-x_hi, x_hi, u_lo, u_hi)


@dataclass(frozen=True)
class NonlinearPlant:
    """A drone whose thrust turns with its attitude (the module's equations)."""

    model: DroneModel
    """The affine model whose attitude loops the plant keeps."""
    params: PlantParameters = field(default_factory=PlantParameters)
    name: str = "nonlinear"

    def _thrust(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """The thrust acceleration, turned by the held pitch and roll, m/s^2."""
        p = self.params
        pitch, roll = x[S.TH1], x[S.TH2]
        magnitude = (1.0 + p.thrust_map_error) * p.thrust_gain * u[U.THRUST]
        return magnitude * np.array([np.sin(pitch), np.cos(pitch) * np.sin(roll),
                                     np.cos(pitch) * np.cos(roll)])

    def step(self, x: np.ndarray, u: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """Advance one step: RK4 on position and velocity, the attitude loops as identified."""
        if out is None:
            out = np.empty(N_STATES)
        forcing = self._thrust(x, u) - self.params.gravity * np.array([0.0, 0.0, 1.0])
        pos, vel = x[POSITION].astype(float), x[VELOCITY].astype(float)
        h = STEP_S / self.params.substeps
        for _ in range(self.params.substeps):
            pos, vel = rk4(pos, vel, forcing, np.asarray(self.params.drag), h)
        attitude = self.model.A @ x + self.model.B @ u + self.model.C
        out[:] = attitude  # the attitude rows are the model's; its translation is replaced
        out[POSITION], out[VELOCITY] = pos, vel
        return out

    @cached_property
    def _translation(self) -> tuple[np.ndarray, np.ndarray]:
        """The step's linear map of each axis: ``(p+, v+) = M (p, v) + G a``, (3, 2, 2), (3, 2).

        Read off the plant's own RK4 at unit position, velocity and forcing (each axis
        separately: the drag is diagonal), so the Jacobians are those of :meth:`step`.
        """
        h = STEP_S / self.params.substeps
        columns = []
        for pos, vel, forcing in ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)):
            p, v = np.full(3, pos), np.full(3, vel)
            for _ in range(self.params.substeps):
                p, v = rk4(p, v, np.full(3, forcing), np.asarray(self.params.drag), h)
            columns.append(np.stack([p, v], axis=1))  # (3 axes, 2)
        M = np.stack(columns[:2], axis=2)  # (3, 2 rows, 2 columns)
        return M, columns[2]

    @cached_property
    def _maps(self) -> StepMaps:
        """The constant arguments of :func:`qpbench.world._linearise.linearise_steps`."""
        p = self.params
        M, G = self._translation
        return StepMaps(
            self.model.A, self.model.B, self.model.C, np.ascontiguousarray(M),
            np.ascontiguousarray(G), (1.0 + p.thrust_map_error) * p.thrust_gain, p.gravity,
            POSITION.astype(np.int64), VELOCITY.astype(np.int64), int(S.TH1), int(S.TH2),
            int(U.THRUST))

    def linearise(self, xs: np.ndarray, us: np.ndarray, out: tuple[np.ndarray, np.ndarray,
                  np.ndarray] | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        r"""The step's exact Jacobians about each of K states and inputs, and their offsets.

        Returns ``A`` (K, 10, 10), ``B`` (K, 10, 3) and ``c`` (K, 10) such that
        :math:`A_k x + B_k u + c_k` is the first-order model of :meth:`step` about
        ``(xs[k], us[k])`` and equals the step there; into ``out`` when given. One compiled
        call (:func:`qpbench.world._linearise.linearise_steps`).
        """
        xs = np.ascontiguousarray(np.atleast_2d(xs), dtype=float)
        us = np.ascontiguousarray(np.atleast_2d(us), dtype=float)
        K = xs.shape[0]
        if xs.shape != (K, N_STATES) or us.shape != (K, N_INPUTS):
            raise ValueError(f"linearise: xs must be (K, {N_STATES}) and us (K, {N_INPUTS}), "
                             f"got {xs.shape} and {us.shape}")
        if out is None:
            out = (np.empty((K, N_STATES, N_STATES)), np.empty((K, N_STATES, N_INPUTS)),
                   np.empty((K, N_STATES)))
        linearise_steps(*self._maps, xs, us, *out)
        return out

    def jacobian_pattern(self) -> tuple[np.ndarray, np.ndarray]:
        """Where :meth:`linearise`'s ``A`` and ``B`` can be nonzero, at any state and input."""
        A = self.model.A != 0
        B = self.model.B != 0
        for row_p, row_v in zip(POSITION, VELOCITY):
            for row in (row_p, row_v):
                A[row, [row_p, row_v, S.TH1, S.TH2]] = True
                B[row, U.THRUST] = True
        return A, B


def rk4(pos: Any, vel: Any, forcing: Any, drag: Any, h: float) -> tuple[Any, Any]:
    """One classical Runge-Kutta step of ``p' = v``, ``v' = forcing - D v`` over ``h``.

    Written with ``+``, ``-`` and ``*`` alone, so that the same operations in the same order
    step NumPy arrays (:meth:`NonlinearPlant.step`) and CasADi expressions (the optimal
    lap's NLP, :mod:`qpbench.control.optimal_dynamics`), which then agree to the bit.
    """
    k1p, k1v = vel, forcing - drag * vel
    k2p = vel + h / 2 * k1v
    k2v = forcing - drag * k2p
    k3p = vel + h / 2 * k2v
    k3v = forcing - drag * k3p
    k4p = vel + h * k3v
    k4v = forcing - drag * k4p
    return (pos + h / 6 * (k1p + 2 * k2p + 2 * k3p + k4p),
            vel + h / 6 * (k1v + 2 * k2v + 2 * k3v + k4v))
