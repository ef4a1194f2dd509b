r"""LMPC's safe set (eqs. 3-5) and its per-step parameters.

The safe set of a step is ``K`` consecutive states of the previous lap, starting at the
one nearest the drone's position (eq. 3, 4). Its cost-to-go is
:math:`Q_{SS,j} = (T - j)\,\Delta t\,\gamma_{SS}` (eq. 5): the time the previous lap
still needed to reach the finish from point j, scaled by :math:`\gamma_{SS}`. Points past
the finish line (the lap's extension) keep decreasing, so they are negative, which keeps
the gradient across the line. The track rows of the predicted states
:math:`x_1 \dots x_N` are linearised about the safe-set points :math:`1 \dots N` (the
paper's trust region of the safe set); those hyperplanes are computed once per lap.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from formulations.lmpc import LMPCFormulation, SafeSetTables
from formulations.qp import QPUpdate
from qpbench.control._kernels import SafeSetSearch, nearest_around
from qpbench.errors import ConfigError
from qpbench.world.drone import DT, POSITION
from qpbench.world.waypoints import Tube, Waypoints

GAMMA_SS = 1e4
"""Weight of one second of lap time in the cost-to-go (NOTES)."""
SEARCH_BACK, SEARCH_AHEAD = 10, 60
"""How far the nearest-point search looks around the last nearest point."""


@dataclass(frozen=True)
class SafeSet:
    """A lap's states with their cost-to-go and their tube hyperplanes."""

    states: np.ndarray
    inputs: np.ndarray
    """The inputs that took each state to the next (one row fewer than ``states``)."""
    cost_to_go: np.ndarray
    tube: Tube
    index: np.ndarray
    """The nearest waypoint of each state."""
    finish_step: int
    positions: np.ndarray
    """The states' positions (n, 3), contiguous for the nearest-point search."""

    @classmethod
    def from_lap(
        cls, states: np.ndarray, inputs: np.ndarray, finish_step: int, waypoints: Waypoints,
        gamma: float = GAMMA_SS, margin: float = 0.0,
    ) -> SafeSet:
        """Build from a lap's states and inputs (its extension past the finish included)."""
        if inputs.shape != (len(states) - 1, inputs.shape[-1]):
            raise ValueError(f"SafeSet: {len(inputs)} inputs for {len(states)} states")
        if finish_step >= len(states):
            raise ValueError(f"SafeSet: finish step {finish_step} beyond {len(states)} states")
        cost = (finish_step - np.arange(len(states))) * DT * gamma
        positions = np.ascontiguousarray(states[:, POSITION])
        coords = waypoints.project(positions)
        tube = waypoints.tube(coords.index, margin)
        return cls(states, inputs, cost, tube, coords.index, finish_step, positions)

    def __len__(self) -> int:
        return len(self.states)


class LMPCParameters:
    """Safe set, cost-to-go and tube of eq. (2), per step."""

    def __init__(self, formulation: LMPCFormulation, safe_set: SafeSet) -> None:
        N, K = formulation.horizon.N, formulation.K
        if len(safe_set) < max(K, N + 1):
            raise ValueError(f"LMPCParameters: the safe set has {len(safe_set)} points, "
                             f"fewer than K = {K} or N + 1 = {N + 1}")
        self.formulation = formulation
        self.safe_set = safe_set
        self.N, self.K = N, K
        tube = safe_set.tube
        self._tables = formulation.tables(safe_set.states, safe_set.cost_to_go, tube.normals,
                                          tube.lower, tube.upper)
        self._last_start = len(safe_set) - max(K, N + 1)
        """The last start whose K points and N track rows lie within the safe set."""
        self._search = tuple(SafeSetSearch(points=safe_set.positions, back=SEARCH_BACK,
                                           ahead=SEARCH_AHEAD, position=POSITION))
        """The constant arguments of :func:`qpbench.control._kernels.nearest_around`, named
        by their bundle and kept as a plain tuple, which unpacks at the call faster."""
        self.reset()

    def reset(self) -> None:
        """Start a lap at the safe set's first point."""
        self.start = 0

    def initial_plan(self) -> np.ndarray:
        """The previous lap's own next N steps as a solution of this step's QP.

        It ends on safe-set point N (so ``mu = 0``) and is feasible when the drone is where
        the previous lap was, as at a lap's start: the fallback before any solve succeeds.
        """
        return lap_plan(self.formulation, self.safe_set, self.start, self.N, self.K)

    def write(self, x: np.ndarray, previous: np.ndarray | None) -> tuple[QPUpdate, int]:
        """Write x(t), the K safe-set points from the nearest, their cost and the tube."""
        before = self.start
        nearest = nearest_around(*self._search, before, x)
        self.start = start = min(nearest, self._last_start)
        update = self.formulation.update_window(x, self._tables, start, start + 1)
        return update, start - before


SAFE_SET_FROM = ("last", "fastest")
"""Which laps a multi-lap safe set takes: the last ones flown, or the fastest."""


def lap_plan(f: LMPCFormulation, ss: SafeSet, s: int, N: int, K: int) -> np.ndarray:
    """A lap's own N steps from its point ``s`` as a QP solution, ending on its point N.

    The first weight of the window (the lap's) sits on point ``min(N, K - 1)`` of it and the
    terminal slack takes up the rest, so that ``mu = 0`` when the window reaches point N.
    """
    z = np.zeros(f.qp.n)
    f.horizon.x.view(z)[:] = ss.states[s : s + N + 1]
    f.horizon.u.view(z)[:] = ss.inputs[s : s + N]
    end = min(N, K - 1)
    f.lam.view(z)[0, end] = 1.0
    f.terminal_slack.write(z, ss.states[s + N] - ss.states[s + end])
    return z


def pick_laps(laps: Sequence[SafeSet], count: int, rule: str = "last") -> list[SafeSet]:
    """The ``count`` laps a safe set takes from ``laps`` (oldest first), leading lap first.

    ``last``: the most recent first; ``fastest``: the fewest steps first (the most recent
    of equals). Until ``count`` laps have been flown the leading lap fills the missing
    places, so the QP keeps its size (its pattern is fixed): a repeated lap adds copies of
    its points, which leave the QP's optimal value as it is.
    """
    if count < 1:
        raise ConfigError(f"the safe set takes at least 1 lap, got {count}")
    if rule not in SAFE_SET_FROM:
        raise ConfigError(f"unknown safe-set rule '{rule}' (choose from "
                          f"{', '.join(SAFE_SET_FROM)})")
    if not laps:
        raise ValueError("pick_laps: no lap to take a safe set from")
    newest_first = list(reversed(laps))
    if rule == "fastest":
        newest_first.sort(key=lambda lap: lap.finish_step)  # stable: newest of equals first
    chosen = newest_first[:count]
    return chosen + [chosen[0]] * (count - len(chosen))


class _LapWindow:
    """One lap's K points around the drone: its nearest-point search and where it stands."""

    def __init__(self, safe_set: SafeSet, K: int, N: int) -> None:
        if len(safe_set) < max(K, N + 1):
            raise ValueError(f"MultiLapParameters: a safe set has {len(safe_set)} points, "
                             f"fewer than K = {K} or N + 1 = {N + 1}")
        self.safe_set, self.start = safe_set, 0
        self.last_start = len(safe_set) - max(K, N + 1)
        self.search = tuple(SafeSetSearch(points=safe_set.positions, back=SEARCH_BACK,
                                          ahead=SEARCH_AHEAD, position=POSITION))

    def move(self, x: np.ndarray) -> None:
        """Start at the point nearest ``x`` (searched around the last start)."""
        self.start = min(nearest_around(*self.search, self.start, x), self.last_start)


class MultiLapParameters:
    """The safe set of several laps: K points of each, L * K weights in lambda.

    Each lap keeps its own cost-to-go (the time it still needed to its own finish) and its
    own nearest-point search; the track rows are linearised about the leading lap's points
    (the first of :func:`pick_laps`), as the one-lap safe set's are about its lap's. With
    one lap every QP is that of :class:`LMPCParameters`.
    """

    def __init__(self, formulation: LMPCFormulation, safe_sets: Sequence[SafeSet],
                 K: int) -> None:
        N = formulation.horizon.N
        if not safe_sets or formulation.K != K * len(safe_sets):
            raise ValueError(f"MultiLapParameters: the formulation has K = {formulation.K} "
                             f"weights, not {K} for each of {len(safe_sets)} laps")
        self.formulation, self.N, self.K = formulation, N, K
        self.windows = [_LapWindow(ss, K, N) for ss in safe_sets]
        lead = safe_sets[0].tube
        self._tube = tuple(np.ascontiguousarray(a, dtype=float)
                           for a in (lead.normals, lead.lower, lead.upper))
        self._points = np.empty((formulation.K, safe_sets[0].states.shape[1]))
        self._cost = np.empty(formulation.K)

    @property
    def safe_set(self) -> SafeSet:
        """The leading lap's safe set."""
        return self.windows[0].safe_set

    def reset(self) -> None:
        """Start a lap at every safe set's first point."""
        for window in self.windows:
            window.start = 0

    def initial_plan(self) -> np.ndarray:
        """The leading lap's own next N steps, ending on its point N (as one lap's)."""
        lead = self.windows[0]
        return lap_plan(self.formulation, lead.safe_set, lead.start, self.N, self.K)

    def write(self, x: np.ndarray, previous: np.ndarray | None) -> tuple[QPUpdate, int]:
        """Write x(t), each lap's K points from its nearest, their cost, the leading tube.

        The advance returned is the leading lap's: the warm start shifts all L * K
        weights by it (a hint only; backends that take none are not affected).
        """
        K, before = self.K, self.windows[0].start
        for j, window in enumerate(self.windows):
            window.move(x)
            block = slice(j * K, (j + 1) * K)
            self._points[block] = window.safe_set.states[window.start : window.start + K]
            self._cost[block] = window.safe_set.cost_to_go[window.start : window.start + K]
        tables = SafeSetTables(self._points, self._cost, *self._tube)
        start = self.windows[0].start
        update = self.formulation.update_window(x, tables, 0, start + 1)
        return update, start - before
