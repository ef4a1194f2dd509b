r"""The ``ltv`` model: MPC's and LMPC's stages linearised along their previous plan.

A real MPC of a quadrotor does not predict with one model fixed at hover. At every step it
linearises the vehicle's own equations about the plan it flew last, shifted one step (the
real-time iteration that acados runs; Rosolia and Borrelli's racing LMPC does the same
with local models), and solves one QP on those time-varying stages:

.. math::

    x_{k+1} = A_k x_k + B_k u_k + c_k, \qquad
    (A_k, B_k, c_k) = \text{the step's Jacobians and offset about }
    (\bar x_k, \bar u_k),

with :math:`(\bar x_0, \bar u_0) = (x(t), u_1)` and
:math:`(\bar x_k, \bar u_k) = (x_{k+1}, u_{k+1})` of the previous plan for
:math:`0 < k < N - 1`, :math:`(x_N, u_{N-1})` for the last stage. Before any plan, the
stages are linearised about the parameters' own first plan where they have one, which
starts now and is not shifted (LMPC: the previous lap's next N steps,
:meth:`~qpbench.control.safe_set.LMPCParameters.initial_plan`; stage k about its
:math:`(x_k, u_k)`, stage 0 about :math:`x(t)`), else about hover at the drone's position
(MPC's first step, at rest).

:class:`AlongThePlan` wraps MPC's or LMPC's step parameters: it writes the stages, then
lets them write the rest of the step's QP. Its work is the controller's own, harness
overhead like the rest of the step's writes.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from formulations.horizon import StagePattern
from formulations.qp import QPUpdate
from formulations.receding import RecedingQP
from qpbench.control.receding import StepParameters
from qpbench.errors import ConfigError
from qpbench.untrusted import shown

MODELS = ("affine", "ltv")
"""What MPC and LMPC predict with (``--model``): the paper's affine model at every stage,
or the plant's equations linearised along the plan at every step (:class:`AlongThePlan`)."""


SAFE_SET_DEFAULTS = {"affine": (1, "last"), "ltv": (2, "fastest")}
"""LMPC's safe set by default, laps and which: the paper's last lap, or the two fastest laps
on the nonlinear plant. There one lap's K_SS consecutive points span a stretch of track
whose convex hull holds states the vehicle cannot reach (superposition holds for the
affine model only), and linearising along the plan adds its own error: on the paper
track with PIQP (10 laps) the last lap's safe set brought lap 4's 89.90 s back to 94.65 s
by lap 10, which left the tube by 0.52 m; the last two laps drifted from 89.75 to 91.80 s,
inside the tube; the two fastest held 89.75 to 90.55 s from lap 4 on, inside the tube."""


class Linearisable(Protocol):
    """A plant whose step can be linearised (:class:`qpbench.world.plant.NonlinearPlant`)."""

    def linearise(self, xs: np.ndarray, us: np.ndarray,
                  out: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The step's Jacobians and offsets about K states and inputs (into ``out``)."""

    def jacobian_pattern(self) -> tuple[np.ndarray, np.ndarray]:
        """Where the Jacobians can be nonzero."""


def stage_pattern(plant: Linearisable) -> StagePattern:
    """The fixed pattern of the stages' dynamics: where the plant's Jacobians can be nonzero."""
    A, B = plant.jacobian_pattern()
    return StagePattern(A, B)


class AlongThePlan:
    """Step parameters whose QP's stages are ``plant`` linearised along the previous plan."""

    def __init__(self, inner: StepParameters, plant: Linearisable, hover: np.ndarray) -> None:
        self.inner, self.plant = inner, plant
        self.formulation: RecedingQP = inner.formulation
        h = self.formulation.horizon
        self.N, self._hover = h.N, np.tile(hover, (h.N, 1))
        nx, nu = h.model.nx, h.model.nu
        self._xs, self._us = np.empty((h.N, nx)), np.empty((h.N, nu))
        self._stages = (np.empty((h.N, nx, nx)), np.empty((h.N, nx, nu)), np.empty((h.N, nx)))

    def reset(self) -> None:
        """Start a lap: the inner parameters'."""
        self.inner.reset()

    def initial_plan(self) -> np.ndarray | None:
        """The inner parameters' first plan."""
        return self.inner.initial_plan()

    def write(self, x: np.ndarray, previous: np.ndarray | None) -> tuple[QPUpdate, int]:
        """Write the stages about the previous plan (module docstring), then the rest."""
        self._points(x, previous)
        self.formulation.write_stages(*self.plant.linearise(self._xs, self._us, self._stages))
        return self.inner.write(x, previous)

    def _points(self, x: np.ndarray, previous: np.ndarray | None) -> None:
        """Each stage's linearisation point, into ``_xs`` and ``_us``."""
        if previous is not None:
            states, inputs = self.formulation.states(previous), self.formulation.inputs(previous)
            self._xs[:-1], self._xs[-1] = states[1:-1], states[-1]
            self._us[:-1], self._us[-1] = inputs[1:], inputs[-1]
        elif (first := self.inner.initial_plan()) is not None:
            self._xs[:] = self.formulation.states(first)[:-1]
            self._us[:] = self.formulation.inputs(first)
        else:
            self._xs[:], self._us[:] = x, self._hover
        self._xs[0] = x


def check_model(name: str, plant: object | None) -> None:
    """``name`` is a model, and ``ltv`` has a nonlinear ``plant`` to linearise.

    Raises
    ------
    ConfigError
        Naming the model, or what ``ltv`` needs.

    """
    if name not in MODELS:
        raise ConfigError(f"unknown model {shown(name)} (choose from {', '.join(MODELS)})")
    if name == "ltv" and not hasattr(plant, "linearise"):
        raise ConfigError("the ltv model linearises the nonlinear plant's equations: give "
                          "--plant nonlinear")
