r"""The time-optimal lap at a fixed step count: a direct NLP with CasADi and IPOPT.

The model is a discrete one, stepped at its own period (lap time is steps x 0.05 s, as
every LMPC lap is counted), so minimum time is an integer: the fewest steps N whose lap
reaches the finish. The step ``f`` and the boxes are the vehicle's
(:mod:`qpbench.control.optimal_dynamics`): the paper's affine model
:math:`f(x, u) = A x + B u + C` with its state box and input bounds, or the nonlinear
plant's own step with its tilt, tilt-rate and thrust bounds. For one N this module solves
the *maximum-progress* problem

.. math::

    \max_{x, u, s} \; s_N \quad \text{s.t.} \quad x_0 = 0,\;
    x_{k+1} = f(x_k, u_k),\; \underline u \le u_k \le \bar u,\;
    \underline x \le x_k \le \bar x,

    e_s(s_k)^\top (p_k - c(s_k)) = 0,\;
    |e_l(s_k)^\top (p_k - c(s_k))| \le b_l - m,\;
    |e_n(s_k)^\top (p_k - c(s_k))| \le b_n - m ,

where :math:`s_k` is a lifted variable that the first track row makes the projection of
the position :math:`p_k` onto the centreline :math:`c`, and the other two keep the drone
inside the true tube (half-width and half-height, not relaxed, no slack), ``m`` metres
inside it to cover the centreline spline's own error. A lap of N steps exists exactly when
the maximum reaches the track length; :mod:`qpbench.control.optimal` searches N.
The problem is not convex (the tube of a curved track is not, nor is the nonlinear
plant's step), so IPOPT finds a locally optimal lap of the same model and constraints, not
a certified global one.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from qpbench.control.optimal_dynamics import LapDynamics, Vehicle, casadi_module, lap_dynamics
from qpbench.errors import ConfigError
from qpbench.interrupts import raise_pending
from qpbench.world.drone import N_INPUTS, N_STATES, POSITION
from qpbench.world.waypoints import Waypoints

ca: Any = None
"""The ``casadi`` module, imported by :func:`require_casadi` when an NLP is built (not at
import: every qpbench process imports this module, and CasADi's library is large)."""

SPLINE_MARGIN_M = 1e-4
"""How far inside the true tube the NLP's rows sit: its track rows are within 1e-7 m of
the exact coordinates on the bundled tracks, so a lap that holds them holds the true tube."""
IPOPT_OPTIONS = {"tol": 1e-9, "constr_viol_tol": 1e-9, "max_iter": 3000, "print_level": 0,
                 "sb": "yes", "mu_strategy": "adaptive"}
"""IPOPT's settings: tight enough that every row holds to 1e-6 after the solve. It stops on
its tolerances or at ``max_iter``, never on a clock."""
JUNCTION_KNOTS_M = np.array([1e-3, 3e-3, 1e-2, 3e-2])
"""Extra knots either side of each segment's start, where the curvature jumps: the position
spline smooths the jump over a knot interval, so finer ones there keep it exact."""
PAST_FINISH = 0.05
"""How far past the finish (and before the start) the progress may go, as a share of the
track: the centreline functions are defined a tenth of the track beyond either end."""
PROGRESS_STEP_M = (-1.0, 5.0)
"""Bounds on the progress of one step: the lifted s stays on the drone's branch of the
track (a step flies at most 2.2 m at the state box's speeds)."""


SOLVED = "Solve_Succeeded"
"""IPOPT's status of a solve that met its tolerances."""


def require_casadi() -> None:
    """Import CasADi; a one-line error naming the extra when it is not installed."""
    global ca
    ca = casadi_module()


def casadi_version() -> str:
    """The installed CasADi's version (its wheel's IPOPT is what solves)."""
    require_casadi()
    return str(ca.__version__)


@dataclass(frozen=True)
class Attempt:
    """IPOPT's answer for one step count N."""

    steps: int
    x: np.ndarray
    """(N + 1, 10) states."""
    u: np.ndarray
    """(N, 3) inputs."""
    s: np.ndarray
    """(N + 1,) the lifted progress along the centreline, m."""
    status: str
    iterations: int
    drift: float = 0.0
    """How far IPOPT's states were from the vehicle's flight of the inputs, which ``x`` is
    when solved (:meth:`~qpbench.control.optimal_dynamics.NonlinearLap.flown`)."""

    @property
    def progress(self) -> float:
        """How far along the centreline the lap gets in N steps, m."""
        return float(self.s[-1])

    def finish(self, length: float) -> int | None:
        """The first step at which the lap has flown ``length`` (None: never, or unsolved)."""
        past = np.flatnonzero(self.s >= length)
        return int(past[0]) if self.status == SOLVED and len(past) else None

    def prefix(self, steps: int) -> Attempt:
        """The lap's first ``steps`` steps: a lap of its own, as feasible as this one."""
        return Attempt(steps, self.x[: steps + 1], self.u[:steps], self.s[: steps + 1],
                       self.status, self.iterations, self.drift)


class CentrelineSpline:
    """The centreline and its frame as CasADi functions of path length.

    Heading and climb are piecewise linear in s (an arc turns them at a constant rate), so
    a linear interpolant on a grid that holds every segment's start is exact; the frame is
    built from them in closed form. The position is a cubic B-spline of the same grid, with
    finer knots about each segment's start (within 1e-7 m of the exact one). The grid wraps
    a tenth of the track on either side, so that the lap's start (s slightly below 0) and
    its finish are inside.
    """

    def __init__(self, waypoints: Waypoints) -> None:
        require_casadi()
        length, centreline = waypoints.length, waypoints.centreline
        starts = centreline.segment_starts
        graded = (starts[:, None] + np.r_[-JUNCTION_KNOTS_M, JUNCTION_KNOTS_M]).ravel()
        near = np.abs((waypoints.s[:, None] - starts + length / 2) % length - length / 2)
        kept = waypoints.s[near.min(axis=1) > 2 * JUNCTION_KNOTS_M[-1]]
        base = np.union1d(np.union1d(kept, starts), graded % length)
        tenth = base[base < length / 10]
        s = np.r_[base[base > length * 0.9] - length, base, tenth + length]
        p, theta, phi = centreline.evaluate(s)
        angles = np.stack([np.unwrap(theta), np.unwrap(phi)])
        self.position = ca.interpolant("centreline", "bspline", [s], p.ravel())
        """``s -> c(s)``."""
        self.angles = ca.interpolant("angles", "linear", [s], angles.T.ravel())
        """``s -> (theta(s), phi(s))``."""

    def track_rows(self) -> Any:
        """``(p, s) -> [e_s'd, e_l'd, e_n'd]`` with ``d = p - c(s)``, the three track rows."""
        p, s = ca.MX.sym("p", 3), ca.MX.sym("s")
        d = p - self.position(s)
        angles = self.angles(s)
        ct, st, cp, sp_ = ca.cos(angles[0]), ca.sin(angles[0]), ca.cos(angles[1]), ca.sin(angles[1])
        e_s = ca.vertcat(ct * cp, st * cp, sp_)
        e_l = ca.vertcat(-st, ct, 0)
        e_n = ca.vertcat(-ct * sp_, -st * sp_, cp)
        rows = ca.vertcat(ca.dot(e_s, d), ca.dot(e_l, d), ca.dot(e_n, d))
        return ca.Function("track_rows", [p, s], [rows])


OBJECTIVES = ("final", "sum")


class MaxProgress:
    """The maximum-progress NLP of N steps (the module's equations), built once per N.

    ``vehicle`` is what the lap is flown on: the paper's model (a
    :class:`~qpbench.world.drone.DroneModel`), the nonlinear plant, or their
    :data:`~qpbench.control.optimal_dynamics.LapDynamics`, which give the step and the
    boxes. ``objective`` ``final`` maximises :math:`s_N`, the module's problem, which
    decides whether N steps reach the finish; ``sum`` maximises the mean progress over the
    steps, a greedy lap that gets as far as it can at every step, whose first step past the
    finish is a short lap when N is too long (where ``final`` leaves the lap free to dawdle).
    """

    def __init__(self, vehicle: Vehicle | LapDynamics, waypoints: Waypoints, steps: int,
                 margin: float = SPLINE_MARGIN_M, objective: str = "final") -> None:
        require_casadi()
        if steps < 1:
            raise ConfigError(f"the optimal lap needs at least 1 step, got {steps}")
        if objective not in OBJECTIVES:
            raise ValueError(f"MaxProgress.objective must be one of {OBJECTIVES}, got "
                             f"{objective!r}")
        self.N, self.bound, self.length = steps, waypoints.bound - margin, waypoints.length
        self.dynamics = lap_dynamics(vehicle)
        n = steps
        x, u = ca.MX.sym("x", N_STATES, n + 1), ca.MX.sym("u", N_INPUTS, n)
        s = ca.MX.sym("s", 1, n + 1)
        rows = CentrelineSpline(waypoints).track_rows().map(n)(x[list(POSITION), 1:], s[1:])
        defects = self.dynamics.symbolic(x[:, :n], u) - x[:, 1:]
        g = ca.vertcat(ca.vec(defects), ca.vec(rows), ca.vec(ca.diff(s, 1, 1)))
        z = ca.vertcat(ca.vec(x), ca.vec(u), ca.vec(s))
        self._sizes = (N_STATES * (n + 1), N_INPUTS * n, n + 1)
        f = -s[n] if objective == "final" else -ca.sum2(s) / n
        self._solver = ca.nlpsol("optimal_lap", "ipopt", {"x": z, "f": f, "g": g},
                                 {"ipopt": IPOPT_OPTIONS, "print_time": False})

    def _bounds(self) -> dict[str, np.ndarray]:
        """Variable and row bounds: the boxes, x_0 = s_0 = 0, the tube, the step progress."""
        n, boxes = self.N, self.dynamics.bounds
        x_lo, x_hi = np.tile(boxes.x_lo, n + 1), np.tile(boxes.x_hi, n + 1)
        # The lap starts at rest at the origin; IPOPT returns a fixed variable at its lower
        # bound, -0.0 as the negated symmetric box always gave it (the affine lap's file).
        x_lo[:N_STATES], x_hi[:N_STATES] = -0.0, 0.0
        s_hi = np.full(n + 1, self.length * (1 + PAST_FINISH))
        s_hi[0] = 0.0
        s_lo = np.full(n + 1, -self.length * PAST_FINISH)
        s_lo[0] = 0.0
        lbg_rows = np.tile([0.0, -self.bound[0], -self.bound[1]], n)
        steps_lo, steps_hi = (np.full(n, v) for v in PROGRESS_STEP_M)
        u_lo, u_hi = np.tile(boxes.u_lo, n), np.tile(boxes.u_hi, n)
        return {"lbx": np.r_[x_lo, u_lo, s_lo], "ubx": np.r_[x_hi, u_hi, s_hi],
                "lbg": np.r_[np.zeros(N_STATES * n), lbg_rows, steps_lo],
                "ubg": np.r_[np.zeros(N_STATES * n), -lbg_rows, steps_hi]}

    def solve(self, x: np.ndarray, u: np.ndarray, s: np.ndarray) -> Attempt:
        """Solve from the guess ``(x, u, s)`` of shapes (N + 1, 10), (N, 3), (N + 1,).

        Solved, the answer's states are the vehicle's flight of its inputs.
        """
        n = self.N
        if x.shape != (n + 1, N_STATES) or u.shape != (n, N_INPUTS) or s.shape != (n + 1,):
            raise ValueError(f"MaxProgress.solve: a guess of {n} steps must be ({n + 1}, "
                             f"{N_STATES}), ({n}, {N_INPUTS}) and ({n + 1},); got {x.shape}, "
                             f"{u.shape} and {s.shape}")
        z0 = np.r_[x.ravel(), u.ravel(), s]
        answer = self._solver(x0=z0, **self._bounds())
        raise_pending()  # IPOPT stops on Ctrl-C with a status: the interrupt is not an answer
        z = np.asarray(answer["x"]).ravel()
        nx, nu, _ = self._sizes
        stats = self._solver.stats()
        status = str(stats.get("return_status", ""))
        x, u = z[:nx].reshape(n + 1, N_STATES), z[nx : nx + nu].reshape(n, N_INPUTS)
        flown = self.dynamics.flown(x, u) if status == SOLVED else x
        return Attempt(n, flown, u, z[nx + nu :], status, int(stats.get("iter_count", 0)),
                       float(np.abs(flown - x).max()))

