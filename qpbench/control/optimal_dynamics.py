r"""What the time-optimal lap flies: one discrete step, numeric and symbolic, and its boxes.

The lap is flown on the paper's affine model (``--plant affine``) or on the nonlinear
plant (:class:`qpbench.world.plant.NonlinearPlant`). Each is written twice, once with
numbers, for :func:`qpbench.control.optimal.check_lap` (the model's own matrices, the
plant's own :meth:`~qpbench.world.plant.NonlinearPlant.step`), and once in CasADi, for the
NLP of :mod:`qpbench.control.optimal_nlp`. The nonlinear plant's symbolic step is the
plant's own: its attitude rows are the model's linear attitude loops and its position and
velocity ``substeps`` classical Runge-Kutta steps of

.. math::

    \dot p = v, \quad \dot v = (1 + \epsilon)\,k_T u_3\,r(\theta) - g\,e_3 - D v ,

with the attitude and the thrust held over the step, the same operations in the same
order (equal to the plant's to the last bit on random states and inputs), so that a lap
the NLP finds, flown again open loop on the plant, is that lap: the lap kept is that
flight (:meth:`NonlinearLap.flown`), within 1e-7 of IPOPT's states.

The boxes are the vehicle's (:class:`qpbench.world.plant.VehicleBounds`): the paper's
state box and input bounds for the affine model; for the nonlinear plant its file's tilt
and tilt-rate bounds on pitch and roll and a thrust from 0 to its maximum.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from functools import cache, cached_property
from typing import Any, ClassVar

import numpy as np
import scipy.sparse as sp

from qpbench.errors import ConfigError
from qpbench.world.drone import (
    INPUT_BOUND,
    N_INPUTS,
    N_STATES,
    POSITION,
    STATE_BOUND,
    VELOCITY,
    DroneModel,
    S,
    U,
)
from qpbench.world.plant import STEP_S, NonlinearPlant, VehicleBounds, rk4

Vehicle = DroneModel | NonlinearPlant
"""What a lap is flown on: the paper's affine model, or the nonlinear plant."""


@cache
def casadi_module() -> Any:
    """The ``casadi`` module; a one-line error naming the extra when it is not installed.

    Imported when an NLP is built, not at import: every qpbench process imports the
    control layer, and CasADi's library is large.
    """
    try:
        import casadi
    except ImportError:
        raise ConfigError("qpbench optimal needs CasADi: pip install casadi (or, in a "
                          "qpbench checkout, pip install '.[casadi]')") from None
    return casadi


@dataclass(frozen=True)
class AffineLap:
    """The paper's model ``x+ = A x + B u + C`` within its state box and input bounds."""

    model: DroneModel
    name: ClassVar[str] = "affine"

    @property
    def params(self) -> None:
        """No parameters: the model is the paper's."""
        return None

    @property
    def bounds(self) -> VehicleBounds:
        """The paper's boxes, ``|x| <= STATE_BOUND`` and ``|u| <= INPUT_BOUND``."""
        return VehicleBounds(-STATE_BOUND, STATE_BOUND, -INPUT_BOUND, INPUT_BOUND)

    @property
    def hover(self) -> np.ndarray:
        """The input that holds the vertical velocity at zero."""
        return self.model.hover_input

    def step_rows(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """The next state of each row of ``x`` (n, 10) under each row of ``u`` (n, 3)."""
        return x @ self.model.A.T + u @ self.model.B.T + self.model.C

    def flown(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """The NLP's states ``x`` as they are, the model's flight of ``u``.

        The model's rows are linear, and IPOPT's last Newton step holds them to rounding
        (3e-14 on the paper track).
        """
        return x

    def symbolic(self, x: Any, u: Any) -> Any:
        """The next states of the columns of ``x`` (10, n) and ``u`` (3, n), A and B sparse."""
        ca = casadi_module()
        a, b = (ca.DM(sp.csc_matrix(m)) for m in (self.model.A, self.model.B))
        n = u.shape[1]
        return ca.mtimes(a, x) + ca.mtimes(b, u) + ca.repmat(ca.DM(self.model.C), 1, n)


@dataclass(frozen=True)
class NonlinearLap:
    """The nonlinear plant's own step within its vehicle bounds (the module's equations)."""

    plant: NonlinearPlant
    name: ClassVar[str] = "nonlinear"

    @property
    def params(self) -> dict[str, Any]:
        """The plant's parameters, as ``results.json`` records them (``meta.plant``)."""
        return asdict(self.plant.params)

    @property
    def bounds(self) -> VehicleBounds:
        """The plant file's tilt, tilt-rate and thrust bounds on the paper's boxes."""
        return self.plant.params.bounds

    @property
    def hover(self) -> np.ndarray:
        """The thrust whose actual lift balances gravity, level."""
        p = self.plant.params
        u = np.zeros(N_INPUTS)
        u[U.THRUST] = p.gravity / ((1.0 + p.thrust_map_error) * p.thrust_gain)
        return u

    def step_rows(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """The plant's step of each row of ``x`` (n, 10) under each row of ``u`` (n, 3)."""
        out = np.empty((len(x), N_STATES))
        for k in range(len(x)):
            self.plant.step(x[k], u[k], out=out[k])
        return out

    def flown(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """The states (n + 1, 10) of the plant flying the inputs ``u`` from ``x[0]``.

        IPOPT holds the step's rows to its ``constr_viol_tol`` (1e-9), not to rounding as it
        does linear rows; on a lap of 506 steps of the loop, rows held to 6e-10 drift 3e-8
        from the plant's own flight by the finish (the position integrates the velocity).
        Flown again, the lap is the plant's to rounding. A tighter tolerance is no cure:
        at 1e-12, IPOPT ended a greedy solve at its acceptable level, the rows' violation
        swinging from 1e-10 to 1e-8 as it moved along the lap's free directions past the
        finish.
        """
        out = np.empty((len(u) + 1, N_STATES))
        out[0] = x[0]
        for k in range(len(u)):
            self.plant.step(out[k], u[k], out=out[k + 1])
        return out

    def symbolic(self, x: Any, u: Any) -> Any:
        """The plant's step of the columns of ``x`` (10, n) and ``u`` (3, n)."""
        return self._step.map(u.shape[1])(x, u)

    @cached_property
    def _step(self) -> Any:
        """One step as a CasADi function of ``(x, u)``, written as :meth:`NonlinearPlant.step`."""
        ca = casadi_module()
        p, model = self.plant.params, self.plant.model
        x, u = ca.SX.sym("x", N_STATES), ca.SX.sym("u", N_INPUTS)
        pitch, roll = x[S.TH1], x[S.TH2]
        magnitude = (1.0 + p.thrust_map_error) * p.thrust_gain * u[U.THRUST]
        thrust = magnitude * ca.vertcat(ca.sin(pitch), ca.cos(pitch) * ca.sin(roll),
                                        ca.cos(pitch) * ca.cos(roll))
        forcing = thrust - p.gravity * ca.DM([0.0, 0.0, 1.0])
        pos, vel = x[list(POSITION)], x[list(VELOCITY)]
        h = STEP_S / p.substeps
        drag = ca.DM(list(p.drag))
        for _ in range(p.substeps):
            pos, vel = rk4(pos, vel, forcing, drag, h)
        a, b = (ca.DM(sp.csc_matrix(m)) for m in (model.A, model.B))
        rows = ca.vertsplit(ca.mtimes(a, x) + ca.mtimes(b, u) + ca.DM(model.C))
        for axis, (row_p, row_v) in enumerate(zip(POSITION, VELOCITY)):
            rows[row_p], rows[row_v] = pos[axis], vel[axis]
        return ca.Function("plant_step", [x, u], [ca.vertcat(*rows)])


LapDynamics = AffineLap | NonlinearLap
"""The dynamics and boxes of the lap's NLP and of its check."""


def lap_dynamics(vehicle: Vehicle | LapDynamics) -> LapDynamics:
    """The lap's dynamics on ``vehicle``: a model is the affine lap, a plant the nonlinear."""
    if isinstance(vehicle, AffineLap | NonlinearLap):
        return vehicle
    if isinstance(vehicle, DroneModel):
        return AffineLap(vehicle)
    if isinstance(vehicle, NonlinearPlant):
        return NonlinearLap(vehicle)
    raise TypeError(f"lap_dynamics: a DroneModel or a NonlinearPlant, got "
                    f"{type(vehicle).__name__}")
