r"""LQR for the affine drone (paper section III).

The affine model is made linear by the augmented state :math:`z = [x; 1]`,

.. math::

    z_{k+1} = \tilde A z_k + \tilde B u_k, \qquad
    \tilde A = \begin{bmatrix} A & C \\ 0 & 1 \end{bmatrix}, \quad
    \tilde B = \begin{bmatrix} B \\ 0 \end{bmatrix}.

The constant state is uncontrollable and its cost grows without bound, so the Riccati
recursion is modified: after each iteration the constant state's own cost entry is set
to zero. The recursion stops when the update falls below a tolerance, never on a clock.
The gain splits into :math:`u = K_{lin} (x - x_{ref}) + K_{aff}`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from qpbench.errors import QPBenchError
from qpbench.world.drone import N_STATES, POSITION, DroneModel
from qpbench.world.waypoints import Waypoints

RICCATI_TOL = 1e-10
"""Relative change of the Riccati matrix at which the recursion has converged."""
RICCATI_MAX_ITER = 100_000


@dataclass(frozen=True)
class AffineGain:
    """The affine LQR policy ``u = K_lin x + K_aff`` and its Riccati matrix.

    ``P`` is the cost-to-go of the linear part (the terminal cost of MPC).
    """

    K_lin: np.ndarray
    K_aff: np.ndarray
    P: np.ndarray
    iterations: int


def affine_lqr(
    model: DroneModel,
    Q: np.ndarray,
    R: np.ndarray,
    tol: float = RICCATI_TOL,
    max_iter: int = RICCATI_MAX_ITER,
) -> AffineGain:
    """Solve the modified Riccati recursion of the augmented system.

    Raises
    ------
    QPBenchError
        If the recursion has not converged to ``tol`` within ``max_iter`` iterations.

    """
    n, m = model.B.shape
    if Q.shape != (n, n) or R.shape != (m, m):
        raise ValueError(f"affine_lqr: Q must be {(n, n)} and R {(m, m)}, got {Q.shape}, {R.shape}")
    a = np.block([[model.A, model.C[:, None]], [np.zeros((1, n)), np.ones((1, 1))]])
    b = np.vstack([model.B, np.zeros((1, m))])
    q = np.zeros((n + 1, n + 1))
    q[:n, :n] = Q
    p = q.copy()
    for iteration in range(1, max_iter + 1):
        bp = b.T @ p
        k = -np.linalg.solve(R + bp @ b, bp @ a)
        p_next = q + a.T @ p @ (a + b @ k)
        p_next = (p_next + p_next.T) / 2
        p_next[n, n] = 0.0  # drop the uncontrollable constant state's growing cost
        change = np.max(np.abs(p_next - p))
        p = p_next
        if change <= tol * max(1.0, np.max(np.abs(p))):
            return AffineGain(k[:, :n], k[:, n], p[:n, :n], iteration)
    raise QPBenchError(f"affine LQR: Riccati recursion did not converge in {max_iter} iterations")


@dataclass(frozen=True)
class TargetRule:
    """How the LQR target moves along the centreline (NOTES)."""

    first: float = 10.0
    """Path length of the first target, m."""
    advance: float = 15.0
    """How far the target moves each time it is reached, m."""
    reach: float = 10.0
    """Distance from the drone at which the target counts as reached, m."""

    def __post_init__(self) -> None:
        for name in ("first", "advance", "reach"):
            if not getattr(self, name) > 0:
                raise ValueError(f"TargetRule.{name} must be positive, got {getattr(self, name)}")


class LQRController:
    """Affine LQR chasing a target point that hops along the centreline."""

    def __init__(
        self, model: DroneModel, waypoints: Waypoints, gain: AffineGain,
        rule: TargetRule | None = None,
    ) -> None:
        self.model = model
        self.waypoints = waypoints
        self.gain = gain
        self.rule = rule or TargetRule()
        self.reset()

    def reset(self) -> None:
        """Put the target back at its first place (a lap starts)."""
        self.target_s = self.rule.first
        self._x_ref = self._reference(self.target_s)

    def _reference(self, s: float) -> np.ndarray:
        x_ref = np.zeros(N_STATES)
        x_ref[POSITION] = self.waypoints.centreline.evaluate(np.array([s]))[0][0]
        return x_ref

    def control(self, x: np.ndarray) -> np.ndarray:
        """The input for state ``x``; moves the target first if it has been reached."""
        while np.linalg.norm(x[POSITION] - self._x_ref[POSITION]) <= self.rule.reach:
            self.target_s += self.rule.advance
            self._x_ref = self._reference(self.target_s)
        return self.gain.K_lin @ (x - self._x_ref) + self.gain.K_aff
