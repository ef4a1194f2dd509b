r"""What MPC and LMPC share: affine dynamics over N steps, boxes, and soft track rows.

Variables (blocks): ``x`` (N+1 states), ``u`` (N inputs), ``eta`` (the track slacks: one
per step, or one per hyperplane pair of each step, by the form). Rows: ``initial``
(:math:`x_0 = x(t)`), ``dynamics`` (:math:`x_{k+1} - A x_k - B u_k = C`), ``state_box``
(:math:`x_1 \dots x_N`), ``input_box``, and ``track`` for the predicted states
:math:`x_1 \dots x_N`, each linearised about its own point by the caller.

The dynamics are the model's at every stage, or, given a :class:`StagePattern`,
time-varying: :math:`x_{k+1} - A_k x_k - B_k u_k = c_k` with each stage's own values
written at every step (:meth:`Horizon.write_stages`) on one fixed pattern, the union of the
model's and the pattern's entries (an entry that is zero at some stage stays structural).

The track rows take one of two forms (:class:`TrackSlack`):

``quadratic`` (the paper's eq. 1e/2e, as the authors' experiment wrote it)
    :math:`l_k \le F_k p_k + \mathbf 1 \eta_k \le u_k` with one free scalar
    :math:`\eta_k` per step, shared by the lateral and the normal pair (the matrix E of
    eq. 1e is a column of ones), and the cost :math:`\tfrac12 Q_\eta \eta_k^2`.
``exact``
    :math:`F_k p_k + \eta_k \ge l_k`, :math:`F_k p_k - \eta_k \le u_k`, :math:`\eta_k \ge 0`
    with one slack per pair and the linear cost :math:`\rho \mathbf 1^\top \eta_k`: an
    exact penalty, so when :math:`\rho` exceeds the rows' multipliers the slacks stay at
    zero whenever the rows can hold. Four rows per step instead of two, and the slack
    bounds.

Every weight enters ``P`` as it is: the objective is :math:`\tfrac12 z^\top P z + q^\top z`
with ``P`` holding the weights (the authors' OSQP convention), not twice them.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from formulations._kernels import HorizonMaps, StageMaps
from formulations.qp import Block, LayoutBuilder, PatternBuilder

TRACK_PAIRS = 2
"""Hyperplane pairs per step: lateral (e_l) and normal (e_n)."""


@dataclass(frozen=True)
class AffineModel:
    """Dynamics ``x+ = A x + B u + C`` and which states are the position."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    position: np.ndarray
    """Indices of the three position components in the state."""

    def __post_init__(self) -> None:
        nx, nu = self.B.shape
        if self.A.shape != (nx, nx):
            raise ValueError(f"AffineModel.A has shape {self.A.shape}, expected {(nx, nx)}")
        if self.C.shape != (nx,):
            raise ValueError(f"AffineModel.C has shape {self.C.shape}, expected {(nx,)}")
        if self.position.shape != (3,) or np.any((self.position < 0) | (self.position >= nx)):
            raise ValueError(f"AffineModel.position must be 3 indices into the {nx} states, "
                             f"got {self.position}")

    @cached_property
    def nx(self) -> int:
        """Number of states."""
        return self.B.shape[0]

    @cached_property
    def nu(self) -> int:
        """Number of inputs."""
        return self.B.shape[1]


@dataclass(frozen=True)
class StagePattern:
    """Where a time-varying model's ``A_k`` and ``B_k`` may be nonzero, at any stage."""

    A: np.ndarray
    """(nx, nx) booleans."""
    B: np.ndarray
    """(nx, nu) booleans."""

    def __post_init__(self) -> None:
        if self.A.dtype != bool or self.B.dtype != bool or self.A.ndim != 2 or self.B.ndim != 2:
            raise ValueError("StagePattern.A and B must be 2-D boolean masks")
        nx = self.A.shape[0]
        if self.A.shape != (nx, nx) or self.B.shape[0] != nx:
            raise ValueError(f"StagePattern.A must be square and B have its {nx} rows, got "
                             f"{self.A.shape} and {self.B.shape}")


@dataclass(frozen=True)
class Boxes:
    """Constant bounds on every predicted state and every input."""

    x_lo: np.ndarray
    x_hi: np.ndarray
    u_lo: np.ndarray
    u_hi: np.ndarray

    def __post_init__(self) -> None:
        for lo, hi, what in ((self.x_lo, self.x_hi, "x"), (self.u_lo, self.u_hi, "u")):
            if lo.shape != hi.shape or np.any(lo > hi):
                raise ValueError(f"Boxes.{what}_lo must not exceed {what}_hi, shapes equal")


@dataclass(frozen=True)
class TrackSlack:
    """How the track rows are softened: ``quadratic`` (paper) or ``exact`` (linear)."""

    kind: str
    weight: float
    """Q_eta for ``quadratic``; the linear penalty rho per metre for ``exact``."""

    def __post_init__(self) -> None:
        if self.kind not in ("quadratic", "exact"):
            raise ValueError(f"TrackSlack.kind must be 'quadratic' or 'exact', got {self.kind!r}")
        if not (np.isfinite(self.weight) and self.weight >= 0):
            raise ValueError(f"TrackSlack.weight must be finite and >= 0, got {self.weight}")

    @property
    def rows_per_step(self) -> int:
        """Track rows per step."""
        return TRACK_PAIRS if self.kind == "quadratic" else 2 * TRACK_PAIRS

    @property
    def slacks_per_step(self) -> int:
        """Track slacks per step: one shared (``quadratic``) or one per pair (``exact``)."""
        return 1 if self.kind == "quadratic" else TRACK_PAIRS

    @property
    def slack_of_row(self) -> np.ndarray:
        """Which of its step's slacks each of a step's track rows takes."""
        return np.arange(self.rows_per_step) % self.slacks_per_step


class Horizon:
    """Adds the shared blocks to a layout and pattern, and writes their per-step values."""

    def __init__(self, model: AffineModel, N: int, boxes: Boxes, slack: TrackSlack,
                 varying: StagePattern | None = None) -> None:
        """The horizon of ``model``; its stages' dynamics vary where ``varying`` says."""
        if N < 1:
            raise ValueError(f"Horizon.N must be at least 1, got {N}")
        if boxes.x_lo.shape != (model.nx,) or boxes.u_lo.shape != (model.nu,):
            raise ValueError(f"Boxes must have {model.nx} state and {model.nu} input entries")
        if varying is not None and (varying.A.shape != model.A.shape
                                    or varying.B.shape != model.B.shape):
            raise ValueError(f"StagePattern must be {model.A.shape} and {model.B.shape}, got "
                             f"{varying.A.shape} and {varying.B.shape}")
        self.model, self.N, self.boxes, self.slack = model, N, boxes, slack
        self.varying = varying
        """Where the stages' dynamics may differ (None: the model's at every stage)."""
        A_mask, B_mask = model.A != 0, model.B != 0
        if varying is not None:
            A_mask, B_mask = A_mask | varying.A, B_mask | varying.B
        self._A_entries, self._B_entries = np.nonzero(A_mask), np.nonzero(B_mask)
        """The dynamics' structural entries of A and B, (rows, columns) each."""
        self._outside = (~A_mask, ~B_mask)
        """Where the stages' A and B must be zero."""

    def add_blocks(self, layout: LayoutBuilder) -> None:
        """Append the shared variable and row blocks."""
        N, nx, nu = self.N, self.model.nx, self.model.nu
        self.x = layout.variable("x", N + 1, nx)
        self.u = layout.variable("u", N, nu)
        self.eta = layout.variable("eta", N, self.slack.slacks_per_step)
        self.initial = layout.rows("initial", 1, nx, "equality")
        self.dynamics = layout.rows("dynamics", N, nx, "equality")
        self.state_box = layout.rows("state_box", N, nx, "bounds")
        self.input_box = layout.rows("input_box", N, nu, "bounds")
        self.track = layout.rows("track", N, self.slack.rows_per_step)
        self.slack_box: Block | None = None
        if self.slack.kind == "exact":
            self.slack_box = layout.rows("slack_box", N, TRACK_PAIRS, "bounds")

    def add_entries(self, pattern: PatternBuilder) -> None:
        """Add the shared structural entries of ``A``."""
        xi, ui = self.x.index(), self.u.index()
        pattern.add("initial", self.initial.index()[0], xi[0], 1.0)
        dyn = self.dynamics.index()  # (N, nx)
        pattern.add("dyn_next", dyn, xi[1:], 1.0)
        rows, cols = self._A_entries
        pattern.add("dyn_A", dyn[:, rows], xi[:-1][:, cols], -self.model.A[rows, cols])
        rows, cols = self._B_entries
        pattern.add("dyn_B", dyn[:, rows], ui[:, cols], -self.model.B[rows, cols])
        pattern.add("state_box", self.state_box.index(), xi[1:], 1.0)
        pattern.add("input_box", self.input_box.index(), ui, 1.0)
        self._add_track_entries(pattern)

    def _add_track_entries(self, pattern: PatternBuilder) -> None:
        track = self.track.index()  # (N, rows_per_step)
        pos = self.x.index()[1:, self.model.position]  # (N, 3)
        eta = self.eta.index()  # (N, slacks_per_step)
        rows = track[:, :, None]
        cols = np.tile(pos[:, None, :], (1, track.shape[1], 1))
        pattern.add("track_normals", rows, cols, 0.0)
        pairs = eta[:, self.slack.slack_of_row]
        signs = np.ones(track.shape[1])
        if self.slack.kind == "exact":
            signs[TRACK_PAIRS:] = -1.0
            pattern.add("slack_box", self.slack_box.index(), eta, 1.0)  # type: ignore[union-attr]
        pattern.add("track_slack", track, pairs, signs)

    def constant_bounds(self, l: np.ndarray, u: np.ndarray) -> None:
        """Write the bounds that never change (dynamics, boxes, slack bounds)."""
        self.dynamics.view(l)[:] = self.model.C
        self.dynamics.view(u)[:] = self.model.C
        self.state_box.view(l)[:] = self.boxes.x_lo
        self.state_box.view(u)[:] = self.boxes.x_hi
        self.input_box.view(l)[:] = self.boxes.u_lo
        self.input_box.view(u)[:] = self.boxes.u_hi
        if self.slack_box is not None:
            self.slack_box.view(l)[:] = 0.0
            self.slack_box.view(u)[:] = np.inf
        if self.slack.kind == "exact":
            self.track.view(l)[:, TRACK_PAIRS:] = -np.inf
            self.track.view(u)[:, :TRACK_PAIRS] = np.inf

    def slack_cost(self, P_diag: np.ndarray, q: np.ndarray) -> None:
        """Write the slack costs into the diagonal of ``P`` and into ``q``."""
        if self.slack.kind == "quadratic":
            self.eta.view(P_diag)[:] = self.slack.weight
        else:
            self.eta.view(q)[:] = self.slack.weight

    def bind(self, positions: dict[str, np.ndarray]) -> None:
        """Keep the index maps of the per-step writes, once the pattern is built.

        ``maps`` (:class:`~formulations._kernels.HorizonMaps`) are the horizon's arguments of
        :func:`formulations._kernels.write_horizon`: the initial-state rows, the rows taking
        the track's lower and upper bounds, and where the normals live in ``A.data`` (the
        exact form repeats them in its upper rows).
        """
        pos = positions["track_normals"]  # (N, rows_per_step, 3)
        normal_pos = [pos[:, :TRACK_PAIRS]]
        track = self.track.index()
        lower_rows = upper_rows = track[:, :TRACK_PAIRS]
        if self.slack.kind == "exact":
            normal_pos.append(pos[:, TRACK_PAIRS:])
            upper_rows = track[:, TRACK_PAIRS:]
        self.maps = HorizonMaps(
            initial_rows=_int_index(self.initial.index()[0]), lower_rows=_int_index(lower_rows),
            upper_rows=_int_index(upper_rows), normal_pos=_int_index(np.stack(normal_pos)))
        self.last_state = self.x.stop - self.model.nx
        self.last_input = self.u.stop - self.model.nu
        self.stage_maps: StageMaps | None = None
        if self.varying is not None:
            self.stage_maps = StageMaps(
                dynamics_rows=_int_index(self.dynamics.index()),
                A_pos=_int_index(positions["dyn_A"]), A_rows=_int_index(self._A_entries[0]),
                A_cols=_int_index(self._A_entries[1]), B_pos=_int_index(positions["dyn_B"]),
                B_rows=_int_index(self._B_entries[0]), B_cols=_int_index(self._B_entries[1]))

    def changing_groups(self) -> list[str]:
        """The pattern groups whose values a step rewrites: the normals, and varying dynamics."""
        return ["track_normals"] + (["dyn_A", "dyn_B"] if self.varying is not None else [])

    def check_stages(self, A: np.ndarray, B: np.ndarray, c: np.ndarray) -> None:
        """Raise ``ValueError`` unless ``A``, ``B``, ``c`` are N stages' finite dynamics that fit.

        Every entry outside the pattern must be zero: the pattern is fixed when it is built.
        """
        N, nx, nu = self.N, self.model.nx, self.model.nu
        if self.varying is None:
            raise ValueError("Horizon.write_stages: this horizon's dynamics do not vary")
        if A.shape != (N, nx, nx) or B.shape != (N, nx, nu) or c.shape != (N, nx):
            raise ValueError(f"stages must be A {(N, nx, nx)}, B {(N, nx, nu)} and c "
                             f"{(N, nx)}, got {A.shape}, {B.shape} and {c.shape}")
        if not (np.isfinite(A).all() and np.isfinite(B).all() and np.isfinite(c).all()):
            raise ValueError("stages must be finite")
        if np.any(A[:, self._outside[0]]) or np.any(B[:, self._outside[1]]):
            raise ValueError("stages have entries outside the horizon's StagePattern")

    def check_step(
        self, x0: np.ndarray, normals: np.ndarray, lower: np.ndarray, upper: np.ndarray
    ) -> None:
        """Raise ``ValueError`` unless one step's state and track rows have their shapes."""
        expected = (self.N, TRACK_PAIRS, 3)
        if (x0.shape != (self.model.nx,) or normals.shape != expected
                or lower.shape != expected[:2] or upper.shape != expected[:2]):
            raise ValueError(f"x0 must be ({self.model.nx},), track normals {expected} and "
                             f"bounds {expected[:2]}, got {x0.shape}, {normals.shape}, "
                             f"{lower.shape} and {upper.shape}")

    def shifted_variable_blocks(self) -> list[Block]:
        """Variable blocks indexed by prediction step, which shift with the solution."""
        return [self.x, self.u, self.eta]

    def shifted_row_blocks(self) -> list[Block]:
        """Row blocks indexed by prediction step, whose duals shift with the solution."""
        blocks = [self.dynamics, self.state_box, self.input_box, self.track]
        return blocks + ([self.slack_box] if self.slack_box is not None else [])


def _int_index(a: np.ndarray) -> np.ndarray:
    """``a`` as a contiguous int64 index map, as the kernels take them."""
    return np.ascontiguousarray(a, dtype=np.int64)
