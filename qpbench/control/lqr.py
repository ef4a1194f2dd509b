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
from qpbench.world.drone import N_STATES, POSITION, DroneModel, S, U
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


HELD_TILT_SHARE = 0.6
"""The saturated LQR's attitude commands stop at the command that holds this share of the
tilt bound: the attitude loop overshoots a step of its command, and on the paper track at
a 0.5 rad bound the saturated LQR's largest tilt was 0.43 rad (85 % of it)."""


def held_tilt_per_command(model: DroneModel) -> float:
    r"""The pitch a constant pitch command holds once its attitude loop settles, rad per unit.

    :math:`[(I - A_\theta)^{-1} B_\theta]_\theta` of the first horizontal axis (the second's
    loop is the same): 0.499 for the paper's loop.
    """
    loop = [S.TH1, S.DTH1]
    A = model.A[np.ix_(loop, loop)]
    B = model.B[loop, U.PITCH]
    return float(np.linalg.solve(np.eye(2) - A, B)[0])


class SaturatedLQR:
    """The LQR with its inputs clipped into a vehicle's range, as actuators clip them.

    The attitude commands are clipped at the one that holds :data:`HELD_TILT_SHARE` of the
    tilt bound, the thrust into ``[lo, hi]``: the LQR is not a constrained controller, so
    the lap itself reports the tilt and thrust it flew.
    """

    def __init__(self, lqr: LQRController, lo: np.ndarray, hi: np.ndarray,
                 max_tilt: float) -> None:
        cap = HELD_TILT_SHARE * max_tilt / held_tilt_per_command(lqr.model)
        self.lqr = lqr
        self.lo, self.hi = lo.copy(), hi.copy()
        for command in (U.PITCH, U.ROLL):
            self.lo[command], self.hi[command] = max(lo[command], -cap), min(hi[command], cap)

    def reset(self) -> None:
        """The LQR's own reset."""
        self.lqr.reset()

    def control(self, x: np.ndarray) -> np.ndarray:
        """The LQR's input, clipped."""
        return np.clip(self.lqr.control(x), self.lo, self.hi)
