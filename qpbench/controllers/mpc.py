"""MPC's per-step parameters: a target point ahead on the centreline, and the tube.

The target ``x_f`` sits ``lead`` metres along the centreline ahead of the drone's own
projection, with zero velocities and angles, so the terminal slack ``mu`` is never zero
and acts as a terminal cost that pulls the drone along. 30 m is about the distance the
drone covers in 2.5 horizons at its cruising speed: far enough that the pull never
fades, near enough that the straight line to the target stays inside the U-turns' tube
(a longer lead cuts the corners until the tube rows bind on every step). The track rows
of step k are linearised about the previous plan's state k + 1 (its shifted plan); the
first step of a lap, with no plan, linearises every step about the drone's position.
"""

from __future__ import annotations

import numpy as np

from formulations.mpc import MPCFormulation
from formulations.qp import QPUpdate
from qpbench.drone import N_STATES, POSITION
from qpbench.waypoints import Tube, Waypoints

MPC_LEAD_M = 30.0
"""How far ahead of the drone the MPC target sits, along the centreline (m)."""


class MPCParameters:
    """Target and tube of eq. (1), per step."""

    def __init__(
        self, formulation: MPCFormulation, waypoints: Waypoints, lead: float = MPC_LEAD_M,
        margin: float = 0.0,
    ) -> None:
        if not lead > 0:
            raise ValueError(f"MPCParameters.lead must be positive, got {lead}")
        self.formulation = formulation
        self.waypoints = waypoints
        self.lead = lead
        self.margin = margin
        self.N = formulation.horizon.N
        self.reset()

    def reset(self) -> None:
        """Start a lap: the drone is at s = 0."""
        self._hint = np.zeros(self.N, dtype=np.intp)
        self._drone_hint = 0

    def write(self, x: np.ndarray, plan: np.ndarray | None) -> tuple[QPUpdate, int]:
        """Write x(t), the target and the tube about the shifted plan."""
        wp = self.waypoints
        s, _, _, self._drone_hint = wp.project_one(x[POSITION], self._drone_hint)
        x_f = np.zeros(N_STATES)
        x_f[POSITION] = wp.centreline.evaluate(np.array([s + self.lead]))[0][0]
        if plan is None:
            points = np.broadcast_to(x[POSITION], (self.N, 3))
        else:
            points = np.concatenate([plan[2:, POSITION], plan[-1:, POSITION]])
        index = wp.nearest(points, self._hint)
        self._hint = index
        tube = wp.tube(index, self.margin)
        return self.formulation.update(x, x_f, tube.normals, tube.lower, tube.upper), 0


__all__ = ["MPCParameters", "Tube"]
