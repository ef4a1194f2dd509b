"""The part of every receding-horizon QP that is not the horizon itself.

:class:`RecedingQP` owns the fixed-pattern :class:`~formulations.qp.SparseQP`, the working
copies of its changing values, and the warm-start shift. MPC and LMPC subclass it with
their own terminal blocks, costs and per-step parameters.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from formulations._kernels import ShiftArrays, shift, write_stages
from formulations.horizon import Horizon
from formulations.qp import Block, LayoutBuilder, PatternBuilder, QPUpdate, SparseQP, WarmStart


class RecedingQP:
    """Base of the receding-horizon formulations: build once, then write values per step.

    ``step_cost`` is what one step of lap time is worth in the objective's units, for a
    formulation whose objective counts lap time (None, the default, where it does not):
    it lets a judge of an answer state its suboptimality in steps of lap time.
    """

    def __init__(self, horizon: Horizon, *, step_cost: float | None = None) -> None:
        if step_cost is not None and not (np.isfinite(step_cost) and step_cost > 0):
            raise ValueError(f"RecedingQP.step_cost must be positive and finite or None, "
                             f"got {step_cost}")
        self.step_cost: float | None = step_cost
        """Objective units per step of lap time; None where the objective has no such unit."""
        self.horizon = horizon
        layout = LayoutBuilder()
        horizon.add_blocks(layout)
        self._add_blocks(layout)
        self.layout = layout.build()
        n, m = self.layout.n, self.layout.m
        pattern = PatternBuilder((m, n))
        horizon.add_entries(pattern)
        self._add_entries(pattern)
        A, self._positions = pattern.build()
        horizon.bind(self._positions)
        changing = [self._positions[g].ravel() for g in self._changing_groups()]
        A_changing = np.sort(np.concatenate(changing))
        l, u, q = np.zeros(m), np.zeros(m), np.zeros(n)
        horizon.constant_bounds(l, u)
        self._constant_bounds(l, u)
        P = self._cost(q)
        self.qp = SparseQP(P, q, A, l, u, self.layout, A_changing)
        A_values = A.data[A_changing]
        self._qp_arrays = {"q": q, "l": l, "u": u, "A_data": A.data,
                           "A_changing": self.qp.A_changing, "A_values": A_values}
        """The arrays the write kernels write in place at every step, by parameter name."""
        self._update = QPUpdate(*(_read_only(a) for a in (q, l, u, A_values)))
        """The update every write returns: views of the QP's values (see QPUpdate)."""
        self._shift_arrays = self._bind_shift()
        self._empty = np.zeros(0)

    def _bind_shift(self) -> ShiftArrays:
        """The constant arguments of :func:`formulations._kernels.shift`.

        With time-varying stages the last state is predicted with the last stage's
        dynamics, copies that :meth:`write_stages` rewrites in place.
        """
        horizon, model = self.horizon, self.horizon.model
        A, B, C = model.A, model.B, model.C
        if horizon.varying is not None:
            A, B, C = A.copy(), B.copy(), C.copy()
        self._last_stage = (A, B, C)
        return ShiftArrays(
            primal_index=_shift_index(self.layout.n, horizon.shifted_variable_blocks()),
            dual_index=_shift_index(self.layout.m, horizon.shifted_row_blocks()),
            A=A, B=B, C=C, first_state=horizon.x.start,
            last_state=horizon.last_state, last_input=horizon.last_input,
            simplex_vars=np.ascontiguousarray(self._simplex(), dtype=np.int64),
        )

    # --- what subclasses add -----------------------------------------------------
    def _add_blocks(self, layout: LayoutBuilder) -> None:
        raise NotImplementedError

    def _add_entries(self, pattern: PatternBuilder) -> None:
        raise NotImplementedError

    def _changing_groups(self) -> list[str]:
        return self.horizon.changing_groups()

    def _constant_bounds(self, l: np.ndarray, u: np.ndarray) -> None:
        raise NotImplementedError

    def _cost(self, q: np.ndarray) -> sp.csc_matrix:
        raise NotImplementedError

    def _simplex(self) -> np.ndarray:
        """Variables of the block that shifts with the safe set, renormalised (none here)."""
        return np.zeros(0, dtype=np.int64)

    # --- shared machinery ----------------------------------------------------------
    def _diagonal_P(self, diag: np.ndarray, dense: list[tuple[Block, np.ndarray]]) -> sp.csc_matrix:
        """Upper-triangular ``P`` from a diagonal and dense blocks (the weights as they are)."""
        n = self.layout.n
        pattern = PatternBuilder((n, n))
        covered = np.zeros(n, dtype=bool)
        for i, (block, matrix) in enumerate(dense):
            idx = block.index().ravel()
            r, c = np.triu_indices(idx.size)
            pattern.add(f"dense{i}", idx[r], idx[c], matrix[r, c])
            covered[idx] = True
        keep = np.flatnonzero((diag != 0) & ~covered)
        pattern.add("diag", keep, keep, diag[keep])
        return pattern.build()[0]

    def write_stages(self, A: np.ndarray, B: np.ndarray, c: np.ndarray) -> None:
        r"""Write the N stages' dynamics :math:`x_{k+1} = A_k x_k + B_k u_k + c_k`.

        For a horizon with a :class:`~formulations.horizon.StagePattern` only, before the
        step's own update (MPC's or LMPC's), which gathers them into the step's
        :class:`~formulations.qp.QPUpdate`. The warm start's last state is predicted with
        the last stage's. One compiled call (:func:`formulations._kernels.write_stages`).
        """
        self.horizon.check_stages(A, B, c)
        write_stages(*self.horizon.stage_maps, self.qp.l, self.qp.u,  # type: ignore[misc]
                     self.qp.A.data, A, B, c)
        last_A, last_B, last_C = self._last_stage
        last_A[:], last_B[:], last_C[:] = A[-1], B[-1], c[-1]

    def warm_start(
        self, z: np.ndarray, y: np.ndarray | None = None, advance: int = 0,
        x0: np.ndarray | None = None,
    ) -> WarmStart:
        """The previous solution shifted one step; duals shifted likewise when given.

        Blocks indexed by prediction step move one step forward and repeat their last
        entry, except the last state, which is the model's step from the last state and
        input. ``advance`` is how many points the LMPC safe set moved along the previous
        lap: its weights move back by as many places and are renormalised. ``x0``, when
        given, is the new step's initial state, which the hint's first state takes. One
        compiled call (:func:`formulations._kernels.shift`).
        """
        empty = self._empty
        if x0 is None:
            x0 = empty
        elif x0.shape != (self.horizon.model.nx,):
            raise ValueError(f"x0 must be ({self.horizon.model.nx},), got {x0.shape}")
        if z.shape != (self.qp.n,) or (y is not None and y.shape != (self.qp.m,)):
            raise ValueError(f"z and y must be ({self.qp.n},) and ({self.qp.m},), got "
                             f"{z.shape} and {None if y is None else y.shape}")
        x, y_shifted = np.empty(self.qp.n), None if y is None else np.empty(self.qp.m)
        shift(*self._shift_arrays, z, empty if y is None else y, x0, advance, x,
              empty if y_shifted is None else y_shifted)
        return WarmStart(x, y_shifted)

    def states(self, z: np.ndarray) -> np.ndarray:
        """Planned states x_0 ... x_N of a solution, (N+1, nx)."""
        return self.horizon.x.view(z)

    def inputs(self, z: np.ndarray) -> np.ndarray:
        """Planned inputs u_0 ... u_{N-1} of a solution, (N, nu)."""
        return self.horizon.u.view(z)


def _read_only(a: np.ndarray) -> np.ndarray:
    """A view of ``a`` that cannot be written through."""
    view = a.view()
    view.flags.writeable = False
    return view


def _shift_index(size: int, blocks: list[Block]) -> np.ndarray:
    """The gather index that moves each block's steps one forward, repeating the last."""
    index = np.arange(size)
    for block in blocks:
        steps = block.index()
        block.view(index)[:] = steps[np.minimum(np.arange(block.steps) + 1, block.steps - 1)]
    return index
