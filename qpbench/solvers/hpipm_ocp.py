r"""The stage-wise QP as HPIPM's OCP QP data: index maps built once, values gathered per step.

HPIPM poses stage ``k`` on :math:`(u_k, x_k)` as

.. math::

    \min \sum_k \tfrac12 \begin{bmatrix} u_k \\ x_k \end{bmatrix}^\top
    \begin{bmatrix} R_k & S_k \\ S_k^\top & Q_k \end{bmatrix}
    \begin{bmatrix} u_k \\ x_k \end{bmatrix} + r_k^\top u_k + q_k^\top x_k
    \quad\text{s.t.}\quad x_{k+1} = A_k x_k + B_k u_k + b_k,\;
    \underline b_k \le (u_k, x_k)_{\text{idxb}} \le \overline b_k,\;
    \underline g_k \le C_k x_k + D_k u_k \le \overline g_k .

A gap row of :mod:`formulations.stagewise` is :math:`d_i x_{k+1,i} + F_i (x_k, u_k) = l_i`
(``l = u``), so :math:`A_k, B_k = -F/d` and :math:`b_k = l/d`; its general rows are
:math:`C_k, D_k`; its ``bounds`` rows are the box bounds (``idxbx``, ``idxbu``). Every
HPIPM array is a *slot* of one flat value vector: a step gathers the vector from the QP's
arrays with fixed indices, and only the slots whose values changed are set again. An
infinite bound is masked off (HPIPM's ``*_mask``, 0) with value 0. Rows whose bounds are
equal when the map is built are HPIPM's equalities (``idxe``); :meth:`OCPMap.same_equalities`
tells a step whose are not, which then needs new dimensions.

The answer comes back the same way: HPIPM's per-stage ``u, x, pi, lam_lb, lam_ub, lam_lg,
lam_ug`` land in one flat buffer, and the stage-wise QP's primal and row multipliers are
gathers from it: :math:`y = \lambda_u - \lambda_l` on bounds and general rows (positive at an
active upper bound, qpbench's sign) and :math:`y = -\pi / d` on a gap row (HPIPM's
Lagrangian takes :math:`\pi^\top(A x + B u + b - x^+)`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from formulations.stagewise import Stages, StagewiseQP
from qpbench.errors import Unsupported

VALUE_SLOTS = ("A", "B", "b", "Q", "S", "R", "q", "r", "lbx", "lbx_mask", "ubx", "ubx_mask",
               "lbu", "lbu_mask", "ubu", "ubu_mask", "C", "D", "lg", "lg_mask", "ug", "ug_mask")
SOLUTION_FIELDS = ("u", "x", "ls", "us", "pi", "lam_lb", "lam_ub", "lam_lg", "lam_ug",
                   "lam_ls", "lam_us")
"""``d_ocp_qp_sol_get_all``'s arguments, in its order."""


@dataclass(frozen=True)
class Slot:
    """One HPIPM array: its setter's field, its stage, where it lives in the value vector."""

    field: str
    stage: int
    start: int
    size: int


class _Builder:
    """Slots laid out one after another, and the gathers that fill them."""

    def __init__(self) -> None:
        self.slots: list[Slot] = []
        self.size = 0
        self.where: dict[tuple[str, int], int] = {}
        self.gathers: dict[str, list[tuple[np.ndarray, np.ndarray, np.ndarray]]] = {}

    def slot(self, field: str, stage: int, size: int) -> None:
        if size:
            self.where[field, stage] = self.size
            self.slots.append(Slot(field, stage, self.size, size))
            self.size += size

    def gather(self, source: str, field: str, stage: int, at: np.ndarray, src: np.ndarray,
               scale: np.ndarray | float = 1.0) -> None:
        if src.size:
            dst = self.where[field, stage] + np.asarray(at, dtype=np.intp)
            scale = np.broadcast_to(np.asarray(scale, dtype=float), src.shape)
            self.gathers.setdefault(source, []).append((dst, np.asarray(src, np.intp), scale))


@dataclass
class StageRows:
    """One stage's variables and rows in the stage-wise QP."""

    first: int
    """Its first variable (the state comes first, then the inputs)."""
    nx: int
    nu: int
    gap: np.ndarray
    general: np.ndarray
    bx_rows: np.ndarray
    bx_index: np.ndarray
    bu_rows: np.ndarray
    bu_index: np.ndarray


class OCPMap:
    """The maps between a :class:`StagewiseQP` and HPIPM's OCP QP (module docstring)."""

    def __init__(self, qp: StagewiseQP, ns: list[int] | None = None) -> None:
        if qp.stages is None:
            raise Unsupported("hpipm needs the stage-wise form's dimensions")
        self.stages: Stages = qp.stages
        self.m = qp.m
        self.ns = ns or [0] * (self.stages.N + 1)
        """Each stage's soft constraints (HPIPM's slacks: :mod:`qpbench.solvers.hpipm_soft`)."""
        self.stage = _stage_rows(qp, self.stages)
        self._build_values(qp)
        self.mark_equalities(qp)
        self._build_solution()

    # -- values ---------------------------------------------------------------------------

    def _build_values(self, qp: StagewiseQP) -> None:
        b = _Builder()
        S = self.stage
        N = self.stages.N
        for k, s in enumerate(S):
            nx1 = S[k + 1].nx if k < N else 0
            ng, nbx, nbu = s.general.size, s.bx_rows.size, s.bu_rows.size
            for field, size in (("A", nx1 * s.nx), ("B", nx1 * s.nu), ("b", nx1),
                                ("Q", s.nx * s.nx), ("S", s.nu * s.nx), ("R", s.nu * s.nu),
                                ("q", s.nx), ("r", s.nu), ("C", ng * s.nx), ("D", ng * s.nu)):
                b.slot(field, k, size)
            for side in ("l", "u"):
                for field, size in ((f"{side}bx", nbx), (f"{side}bu", nbu), (f"{side}g", ng)):
                    b.slot(field, k, size)
                    b.slot(f"{field}_mask", k, size)
        self.slots = b.slots
        self.size = b.size
        self._where = b.where
        self._fill_matrices(qp, b)
        self._fill_vectors(b)
        self._gathers = {k: tuple(np.concatenate(p) for p in zip(*v))
                         for k, v in b.gathers.items()}
        self.starts = np.array([s.start for s in self.slots], dtype=np.intp)

    def _fill_matrices(self, qp: StagewiseQP, b: _Builder) -> None:
        """``A, B, C, D`` from ``A.data``, ``Q, S, R`` from ``P.data``, and each gap's diagonal."""
        cols = np.repeat(np.arange(qp.n), np.diff(qp.A.indptr))
        rows, data_at = qp.A.indices, np.arange(qp.A.nnz)
        owner, local = self._variable_stage(qp.n)
        self._diag = np.zeros(qp.m)
        changing = np.zeros(qp.A.nnz, dtype=bool)
        changing[qp.A_changing] = True
        for k, s in enumerate(self.stage):
            for row_set, kind in ((s.gap, "gap"), (s.general, "general")):
                if not row_set.size:
                    continue
                pick = np.isin(rows, row_set)
                r, c, at = rows[pick], cols[pick], data_at[pick]
                i = r - row_set[0]  # a stage's gap and general rows are each contiguous
                own = owner[c] == k
                if kind == "gap":
                    nxt = ~own
                    if np.any(owner[c[nxt]] != k + 1) or np.any(local[c[nxt]] != i[nxt]):
                        raise Unsupported("hpipm: a gap row touches more than its stage and "
                                          "the next state's diagonal")
                    if np.any(changing[at[nxt]]):
                        raise Unsupported("hpipm: a gap row's diagonal changes")
                    self._diag[r[nxt]] = qp.A.data[at[nxt]]
                elif not np.all(own):
                    raise Unsupported("hpipm: a general row touches another stage")
                r, c, at, i = r[own], c[own], at[own], i[own]
                j = local[c]
                height = row_set.size
                x, u = j < s.nx, j >= s.nx
                scale = -1.0 / self._diag[r] if kind == "gap" else np.ones(r.size)
                names = ("A", "B") if kind == "gap" else ("C", "D")
                b.gather("A", names[0], k, i[x] + height * j[x], at[x], scale[x])
                b.gather("A", names[1], k, i[u] + height * (j[u] - s.nx), at[u], scale[u])
        if np.any(self._gap_rows() & (self._diag == 0)):
            raise Unsupported("hpipm: a gap row has no diagonal on the next state")
        self._fill_cost(qp, b, owner, local)

    def _gap_rows(self) -> np.ndarray:
        mark = np.zeros(self.m, dtype=bool)
        for s in self.stage:
            mark[s.gap] = True
        return mark

    def _fill_cost(self, qp: StagewiseQP, b: _Builder, owner: np.ndarray,
                   local: np.ndarray) -> None:
        """``Q, S, R`` from ``P``'s upper triangle in stage order (x before u in a stage)."""
        P = qp.P
        cols = np.repeat(np.arange(qp.n), np.diff(P.indptr))
        rows, at = P.indices, np.arange(P.nnz)
        if np.any(owner[rows] != owner[cols]):
            raise Unsupported("hpipm: the cost couples two stages")
        for k, s in enumerate(self.stage):
            pick = owner[cols] == k
            r, c, a = local[rows[pick]], local[cols[pick]], at[pick]
            xx, uu, xu = (r < s.nx) & (c < s.nx), r >= s.nx, (r < s.nx) & (c >= s.nx)
            b.gather("P", "Q", k, r[xx] + s.nx * c[xx], a[xx])
            b.gather("P", "Q", k, c[xx] + s.nx * r[xx], a[xx])  # the diagonal twice: same value
            ru, cu = r[uu] - s.nx, c[uu] - s.nx
            b.gather("P", "R", k, ru + s.nu * cu, a[uu])
            b.gather("P", "R", k, cu + s.nu * ru, a[uu])
            b.gather("P", "S", k, (c[xu] - s.nx) + s.nu * r[xu], a[xu])

    def _fill_vectors(self, b: _Builder) -> None:
        """``q, r`` from ``q``; ``b`` from the gap rows' ``l``; bounds and masks from ``l, u``."""
        self._bound_dst: dict[str, list[np.ndarray]] = {"l": [], "u": []}
        self._bound_src: list[np.ndarray] = []
        for k, s in enumerate(self.stage):
            x = np.arange(s.nx) + s.first
            b.gather("q", "q", k, np.arange(s.nx), x)
            b.gather("q", "r", k, np.arange(s.nu), np.arange(s.nu) + s.first + s.nx)
            b.gather("l", "b", k, np.arange(s.gap.size), s.gap, 1.0 / self._diag[s.gap])
            for field, rows in (("bx", s.bx_rows), ("bu", s.bu_rows), ("g", s.general)):
                if rows.size:
                    self._bound_src.append(rows)
                    for side in ("l", "u"):
                        start = self._where[f"{side}{field}", k]
                        self._bound_dst[side].append(start + np.arange(rows.size))
        src = (np.concatenate(self._bound_src) if self._bound_src
               else np.zeros(0, dtype=np.intp))
        self._bound_rows = src
        self._bound_value = {side: np.concatenate(v) if v else src
                             for side, v in self._bound_dst.items()}
        # each mask slot follows its value slot, with the same size
        sizes = {s.start: s.size for s in self.slots}
        self._bound_mask = {side: np.concatenate([d + sizes[int(d[0])] for d in v]) if v else src
                            for side, v in self._bound_dst.items()}

    def _variable_stage(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """Each variable's stage and its place in the stage (state first)."""
        owner, local = np.empty(n, dtype=np.intp), np.empty(n, dtype=np.intp)
        for k, s in enumerate(self.stage):
            size = s.nx + s.nu
            owner[s.first:s.first + size] = k
            local[s.first:s.first + size] = np.arange(size)
        return owner, local

    def values(self, qp: StagewiseQP, out: np.ndarray) -> None:
        """The current value vector of ``qp`` written into ``out`` (every entry)."""
        out[:] = 0.0
        sources = {"A": qp.A.data, "P": qp.P.data, "q": qp.q, "l": qp.l}
        for name, (dst, src, scale) in self._gathers.items():
            out[dst] = sources[name][src] * scale
        for side, bound in (("l", qp.l), ("u", qp.u)):
            value = bound[self._bound_rows]
            finite = np.isfinite(value)
            out[self._bound_value[side]] = np.where(finite, value, 0.0)
            out[self._bound_mask[side]] = finite

    def changed(self, old: np.ndarray, new: np.ndarray) -> list[Slot]:
        """The slots whose values differ between two value vectors."""
        differs = np.add.reduceat((old != new).astype(np.intp), self.starts) > 0
        return [self.slots[i] for i in np.flatnonzero(differs)]

    # -- equalities -------------------------------------------------------------------------

    def mark_equalities(self, qp: StagewiseQP) -> None:
        """Bounds and general rows whose bounds are equal now: HPIPM's ``idxe`` per stage."""
        self.idxe: list[np.ndarray] = []
        self.ne: list[tuple[int, int, int]] = []
        eq_rows = []
        for s in self.stage:
            marks = []
            counts = []
            offset = 0
            for rows in (s.bu_rows, s.bx_rows, s.general):
                equal = np.flatnonzero(qp.l[rows] == qp.u[rows])
                marks.append(offset + equal)
                counts.append(equal.size)
                eq_rows.append(rows[equal])
                offset += rows.size
            self.idxe.append(np.concatenate(marks).astype(np.int32))
            self.ne.append((counts[1], counts[0], counts[2]))  # nbxe, nbue, nge
        self._eq_rows = np.concatenate(eq_rows)

    def same_equalities(self, qp: StagewiseQP) -> bool:
        """Whether every row marked an equality still has equal bounds."""
        rows = self._eq_rows
        return bool(np.array_equal(qp.l[rows], qp.u[rows]))

    # -- the answer -------------------------------------------------------------------------

    def _build_solution(self) -> None:
        """The flat buffer of HPIPM's answer and the gathers to the stage-wise QP's."""
        sizes: dict[str, list[int]] = {f: [] for f in SOLUTION_FIELDS}
        N = self.stages.N
        for k, s in enumerate(self.stage):
            nb, ng = s.bx_rows.size + s.bu_rows.size, s.general.size
            nx1 = self.stage[k + 1].nx if k < N else 0
            ns = self.ns[k]
            for field, size in (("u", s.nu), ("x", s.nx), ("ls", ns), ("us", ns), ("pi", nx1),
                                ("lam_lb", nb), ("lam_ub", nb), ("lam_lg", ng),
                                ("lam_ug", ng), ("lam_ls", ns), ("lam_us", ns)):
                sizes[field].append(size)
        offsets: dict[str, np.ndarray] = {}
        total = 0
        for field in SOLUTION_FIELDS:
            offsets[field] = total + np.concatenate([[0], np.cumsum(sizes[field])[:-1]])
            total += sum(sizes[field])
        self.solution_size = total + 1  # a last 0, gathered where a row has no second term
        self.solution_offsets = offsets
        zero = total
        n = sum(s.nx + s.nu for s in self.stage)
        self._x_from = np.empty(n, dtype=np.intp)
        y_pos, y_neg = np.full(self.m, zero), np.full(self.m, zero)
        y_scale = np.ones(self.m)
        for k, s in enumerate(self.stage):
            self._x_from[s.first:s.first + s.nx] = offsets["x"][k] + np.arange(s.nx)
            self._x_from[s.first + s.nx:s.first + s.nx + s.nu] = offsets["u"][k] + np.arange(s.nu)
            if s.gap.size:
                y_pos[s.gap] = offsets["pi"][k] + np.arange(s.gap.size)
                y_scale[s.gap] = -1.0 / self._diag[s.gap]
            nbu = s.bu_rows.size
            for rows, first, name in ((s.bu_rows, 0, "b"), (s.bx_rows, nbu, "b"),
                                      (s.general, 0, "g")):
                at = first + np.arange(rows.size)
                y_pos[rows] = offsets[f"lam_u{name}"][k] + at
                y_neg[rows] = offsets[f"lam_l{name}"][k] + at
        self._y_pos, self._y_neg, self._y_scale = y_pos, y_neg, y_scale

    def answer(self, buffer: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The stage-wise QP's primal and row multipliers from HPIPM's flat answer."""
        y = buffer[self._y_pos] * self._y_scale - buffer[self._y_neg]
        return buffer[self._x_from], y

    def row_duals(self, rows: np.ndarray, buffer: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """HPIPM's lower and upper multipliers of general or bound ``rows`` (both >= 0)."""
        return buffer[self._y_neg[rows]], buffer[self._y_pos[rows]]

    def slacks(self, stage: np.ndarray, rank: np.ndarray, buffer: np.ndarray) -> np.ndarray:
        """HPIPM's ``ls + us`` of each soft constraint (its stage, its place in the stage)."""
        o = self.solution_offsets
        return buffer[o["ls"][stage] + rank] + buffer[o["us"][stage] + rank]

    def hint(self, x: np.ndarray, y: np.ndarray | None, buffer: np.ndarray) -> None:
        """A stage-wise hint written into HPIPM's flat answer layout (duals where given)."""
        buffer[:] = 0.0
        buffer[self._x_from] = x
        if y is None:
            return
        gap = self._y_neg == self.solution_size - 1
        gap &= self._y_pos != self.solution_size - 1
        buffer[self._y_pos[gap]] = y[gap] / self._y_scale[gap]
        rest = ~gap & (self._y_pos != self.solution_size - 1)
        buffer[self._y_pos[rest]] = np.maximum(y[rest], 0.0)
        buffer[self._y_neg[rest]] = np.maximum(-y[rest], 0.0)
        buffer[-1] = 0.0


def _stage_rows(qp: StagewiseQP, stages: Stages) -> list[StageRows]:
    """Each stage's variables, gap and general rows, and its bound rows split into x and u."""
    first = np.concatenate([[0], np.cumsum([x + u for x, u in zip(stages.nx, stages.nu)])])
    row = 0
    out = []
    bound_rows = np.arange(stages.m, qp.m)
    for k in range(stages.N + 1):
        nx, nu = stages.nx[k], stages.nu[k]
        gap_size = stages.nx[k + 1] if k < stages.N else 0
        gap = np.arange(row, row + gap_size)
        general = np.arange(row + gap_size, row + gap_size + stages.ng[k])
        row += gap_size + stages.ng[k]
        mine = (qp.bounded >= first[k]) & (qp.bounded < first[k + 1])
        local = qp.bounded[mine] - first[k]
        rows = bound_rows[mine]
        is_x = local < nx
        out.append(StageRows(int(first[k]), nx, nu, gap, general, rows[is_x],
                             local[is_x].astype(np.int32), rows[~is_x],
                             (local[~is_x] - nx).astype(np.int32)))
    return out
