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
from qpbench.world.drone import N_STATES, POSITION
from qpbench.world.waypoints import Tube, Waypoints

MPC_LEAD_M = 30.0
"""How far ahead of the drone the MPC target sits, along the centreline (m)."""


class PlanTube:
    """Track rows linearised about the previous plan, shifted one step.

    Row k (for the predicted state x_k) is the tube at the waypoint nearest the previous
    plan's state x_{k+1}, the last one repeated; that is where the new plan's x_k will
    nearly be, so the hyperplanes are tangent where they are used.
    """

    def __init__(self, waypoints: Waypoints, N: int, margin: float = 0.0) -> None:
        self.waypoints, self.N, self.margin = waypoints, N, margin
        self.reset()

    def reset(self) -> None:
        """Forget the waypoint hints (a lap starts)."""
        self._hint = np.zeros(self.N, dtype=np.intp)

    def about(self, plan: np.ndarray) -> Tube:
        """The tube rows for the predicted states, from the previous plan (N+1, nx)."""
        points = np.concatenate([plan[2:, POSITION], plan[-1:, POSITION]])
        return self.at(points)

    def at(self, points: np.ndarray, index: np.ndarray | None = None) -> Tube:
        """The tube rows about points (N, 3), or about their known waypoints ``index``.

        The search stays near the last step's waypoints, so a plan point never snaps to
        another branch of the track where the track passes close to itself.
        """
        if index is None:
            index = self.waypoints.nearest(points, self._hint, local=True)
        self._hint = index
        return self.waypoints.tube(index, self.margin)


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
        self.N = formulation.horizon.N
        self.tube = PlanTube(waypoints, self.N, margin)
        self.reset()

    def reset(self) -> None:
        """Start a lap: the drone is at s = 0."""
        self.tube.reset()
        self._drone_hint = 0

    def initial_plan(self) -> None:
        """MPC has no plan before its first solve."""
        return None

    def write(self, x: np.ndarray, previous: np.ndarray | None) -> tuple[QPUpdate, int]:
        """Write x(t), the target and the tube about the last solution's shifted plan."""
        wp = self.waypoints
        s, _, _, self._drone_hint = wp.project_one(x[POSITION], self._drone_hint)
        x_f = np.zeros(N_STATES)
        x_f[POSITION] = wp.centreline.evaluate(np.array([s + self.lead]))[0][0]
        if previous is None:
            tube = self.tube.at(np.broadcast_to(x[POSITION], (self.N, 3)))
        else:
            tube = self.tube.about(self.formulation.states(previous))
        return self.formulation.update(x, x_f, tube.normals, tube.lower, tube.upper), 0


