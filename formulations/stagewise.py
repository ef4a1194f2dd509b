r"""The stage-wise form: the sparse QP's variables and rows reordered stage by stage.

An OCP solver (HPIPM's Riccati recursion) takes a QP whose variables are
:math:`(x_0, u_0, x_1, u_1, \dots, x_{S}, u_{S})` and whose rows are, stage after stage,
the dynamics into the next stage then the stage's general rows,

.. math::

    x_{k+1} = A_k x_k + B_k u_k + b_k, \qquad
    \underline g_k \le C_k x_k + D_k u_k \le \overline g_k,

each touching only its own stage (and, for the dynamics, the next stage's state through a
diagonal). The receding-horizon QP of :mod:`formulations.receding` is put in that order
by a permutation alone, with no variable or row added:

- stage ``k < N``: state :math:`x_k`; inputs :math:`u_k` and the track slack
  :math:`\eta_{k-1}` of the tube rows on :math:`x_k` (none at stage 0), so that those rows
  are stage ``k``'s general rows;
- stage ``N``: state :math:`x_N`; inputs :math:`\eta_{N-1}`, then LMPC's safe-set weights
  :math:`\lambda` and every terminal-slack part but the first; general rows: the tube
  rows on :math:`x_N` and :math:`\mathbf 1^\top\lambda = 1`;
- stage ``N+1``: state the first terminal-slack part (``mu``, or ``mu_plus`` for the l1
  slack), which the terminal rows :math:`x_N - X\lambda - \mu = \text{target}` define:
  the terminal mismatch :math:`x_N - X\lambda` (less the other parts). Those rows are the
  dynamics from stage N, with the diagonal :math:`-1` on stage N+1's state.

The tube slacks are stage inputs rather than HPIPM's own soft constraints because
CasADi's interface sets HPIPM's slack dimensions to zero; as inputs they keep the sparse
problem's cost (quadratic or linear) and rows exactly. Every ``bounds`` row of the sparse
QP, and the initial-state rows (:math:`x_0 = x(t)`, identity rows), come after the stage
rows as one ``bounds`` block, one identity row per bounded variable in stage order: an
OCP solver takes them as its box bounds.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from formulations.qp import Layout, LayoutBuilder, PatternBuilder, QPUpdate, SparseQP, WarmStart

TERMINAL_PARTS = ("mu", "mu_plus", "mu_minus")
"""The terminal slack's variable blocks, in the order the first present is stage N+1's state."""
KNOWN_VARIABLES = ("x", "u", "eta", "lambda", *TERMINAL_PARTS)
KNOWN_ROWS = ("initial", "dynamics", "state_box", "input_box", "track", "slack_box",
              "terminal", "simplex", "lambda_box", "mu_box")


@dataclass(frozen=True)
class Stages:
    """Per-stage dimensions of a stage-wise QP, ``N + 1`` entries each (HPIPM's N, nx, nu, ng)."""

    nx: tuple[int, ...]
    nu: tuple[int, ...]
    ng: tuple[int, ...]

    def __post_init__(self) -> None:
        if not len(self.nx) == len(self.nu) == len(self.ng) >= 2:
            raise ValueError(f"Stages.nx, nu and ng must have one entry per stage (at least 2), "
                             f"got {len(self.nx)}, {len(self.nu)} and {len(self.ng)}")

    @property
    def N(self) -> int:
        """The number of stage transitions (stages less one)."""
        return len(self.nx) - 1

    @property
    def n(self) -> int:
        """Number of variables."""
        return sum(self.nx) + sum(self.nu)

    @property
    def m(self) -> int:
        """Number of stage rows (dynamics and general), bound rows not counted."""
        return sum(self.nx[1:]) + sum(self.ng)


@dataclass
class StagewiseQP(SparseQP):
    """A :class:`SparseQP` in stage order, with its per-stage dimensions.

    Rows ``0 .. stages.m`` are the stage rows; the rest is the ``bounds`` block, one
    identity row per bounded variable (:attr:`bounded`).
    """

    stages: Stages | None = None
    bounded: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.intp))
    """The variable of each bound row, in row order."""


@dataclass(frozen=True)
class _Order:
    """Where each stage-wise variable and row comes from in the sparse problem."""

    variables: np.ndarray
    rows: np.ndarray
    stages: Stages
    bounded: np.ndarray
    """The stage-order variable of each bound row."""


class StagewiseForm:
    """The sparse receding-horizon QP reordered stage by stage (module docstring).

    Built once from the sparse QP's layout; every per-step map is a gather with a fixed
    index, and :meth:`expand` is the inverse permutation.
    """

    name = "stagewise"

    def __init__(self, sparse: SparseQP) -> None:
        order = _order(sparse)
        self._var, self._row = order.variables, order.rows
        self._var_inverse = np.argsort(self._var)
        self._row_inverse = np.argsort(self._row)
        self.qp: SparseQP = self._build(sparse, order)
        """The stage-wise QP (a :class:`StagewiseQP`, which carries its stages)."""
        self.stages: Stages = order.stages

    def _build(self, sparse: SparseQP, order: _Order) -> StagewiseQP:
        """The permuted QP: its pattern, values, and the map of its changing entries."""
        n, m = sparse.n, sparse.m
        A = sparse.A.tocoo()
        pattern = PatternBuilder((m, n))
        pattern.add("A", self._row_inverse[A.row], self._var_inverse[A.col], A.data)
        matrix, groups = pattern.build()
        self._A_position = groups["A"]
        """Where each entry of the sparse ``A.data`` lives in this form's ``A.data``."""
        changing = self._A_position[sparse.A_changing]
        self._values_order = np.argsort(changing)
        A_changing = changing[self._values_order]
        layout = stage_layout(order.stages, order.bounded.size)
        qp = StagewiseQP(_permuted_P(sparse, self._var, self._var_inverse), sparse.q[self._var],
                         matrix, sparse.l[self._row], sparse.u[self._row], layout, A_changing,
                         stages=order.stages, bounded=order.bounded)
        self._values = matrix.data[A_changing]
        self._update = QPUpdate(*(_read_only(a) for a in (qp.q, qp.l, qp.u, self._values)))
        return qp

    def update(self, update: QPUpdate) -> QPUpdate:
        """Write one step's sparse values into this form's QP; views of them (as QPUpdate)."""
        qp = self.qp
        np.take(update.q, self._var, out=qp.q)
        np.take(update.l, self._row, out=qp.l)
        np.take(update.u, self._row, out=qp.u)
        np.take(update.A_values, self._values_order, out=self._values)
        qp.A.data[qp.A_changing] = self._values
        return self._update

    def hint(self, hint: WarmStart) -> WarmStart:
        """The sparse problem's hint in stage order."""
        return WarmStart(hint.x[self._var], None if hint.y is None else hint.y[self._row])

    def expand(self, x: np.ndarray, y: np.ndarray | None
               ) -> tuple[np.ndarray, np.ndarray | None]:
        """The sparse problem's primal and row multipliers: the inverse permutation."""
        return x[self._var_inverse], None if y is None else y[self._row_inverse]


def _order(sparse: SparseQP) -> _Order:
    """The stage order of the sparse QP's variables and rows, from its named blocks."""
    layout = sparse.layout
    unknown = sorted(set(layout.variables) - set(KNOWN_VARIABLES)) + sorted(
        set(layout.rows) - set(KNOWN_ROWS))
    if unknown:
        raise ValueError(f"StagewiseForm: blocks {', '.join(unknown)} have no stage "
                         f"(known: {', '.join(KNOWN_VARIABLES + KNOWN_ROWS)})")
    stage_vars, nx, nu = _stage_variables(layout)
    variables = np.concatenate(stage_vars)
    rows, ng = _stage_rows(layout)
    bounds, bounded = _bound_rows_in_order(sparse, variables)
    every = np.concatenate([*rows, bounds])
    for what, index, size in (("variable", variables, sparse.n), ("row", every, sparse.m)):
        if not np.array_equal(np.sort(index), np.arange(size)):
            raise ValueError(f"StagewiseForm: the stages do not hold every {what} once")
    return _Order(variables, every, Stages(tuple(nx), tuple(nu), tuple(ng)), bounded)


def _stage_variables(layout: Layout) -> tuple[list[np.ndarray], list[int], list[int]]:
    """Each stage's variables (state first), and the stages' state and input counts."""
    x, u, eta = (layout.var(name).index() for name in ("x", "u", "eta"))
    N = u.shape[0]
    parts = [layout.var(name).index()[0] for name in TERMINAL_PARTS if name in layout.variables]
    if not parts or "terminal" not in layout.rows:
        raise ValueError("StagewiseForm: the QP has no terminal rows and slack to end on")
    lam = [layout.var("lambda").index()[0]] if "lambda" in layout.variables else []
    stages = [np.concatenate([x[k], u[k], *([eta[k - 1]] if k else [])]) for k in range(N)]
    stages.append(np.concatenate([x[N], eta[N - 1], *lam, *parts[1:]]))
    stages.append(parts[0])
    nx = [x.shape[1]] * (N + 1) + [parts[0].size]
    return stages, nx, [s.size - w for s, w in zip(stages, nx)]


def _stage_rows(layout: Layout) -> tuple[list[np.ndarray], list[int]]:
    """The stage rows in HPIPM's order (stage k's gap into k+1, then its general rows), each ng.

    The gap out of stage ``N`` is the terminal rows; stage 0 has no general rows (the tube
    rows start at :math:`x_1`), nor has stage N+1.
    """
    dynamics, track = layout.row("dynamics").index(), layout.row("track").index()
    N = dynamics.shape[0]
    simplex = [layout.row("simplex").index()[0]] if "simplex" in layout.rows else []
    rows: list[np.ndarray] = []
    ng = []
    for k in range(N + 1):
        gap = dynamics[k] if k < N else layout.row("terminal").index()[0]
        general = (np.zeros(0, dtype=np.intp) if k == 0 else
                   track[k - 1] if k < N else np.concatenate([track[N - 1], *simplex]))
        rows += [gap, general]
        ng.append(general.size)
    return rows, [*ng, 0]


def _bound_rows_in_order(sparse: SparseQP, variables: np.ndarray
                         ) -> tuple[np.ndarray, np.ndarray]:
    """The ``bounds`` and initial-state rows sorted by the stage order of their variable.

    Also the stage-order index of each one's variable.
    """
    layout = sparse.layout
    rows = np.concatenate([layout.rows_of_kind("bounds"), layout.row("initial").index()[0]])
    A = sparse.A.tocsr()
    counts = np.diff(A.indptr)[rows]
    if np.any(counts != 1) or np.any(A.data[A.indptr[rows]] != 1.0):
        raise ValueError("StagewiseForm: every bound row must be one identity entry")
    var = A.indices[A.indptr[rows]]
    if np.unique(var).size != var.size:
        raise ValueError("StagewiseForm: a variable has two bound rows")
    stage_position = np.argsort(variables)[var]
    order = np.argsort(stage_position)
    return rows[order], stage_position[order]


def stage_layout(stages: Stages, bound_rows: int) -> Layout:
    """Named blocks of the stage-wise QP: ``stage{k}`` variables, ``gap{k}``/``general{k}`` rows."""
    layout = LayoutBuilder()
    for k, (nx, nu) in enumerate(zip(stages.nx, stages.nu)):
        layout.variable(f"stage{k}", 1, nx + nu)
    for k in range(stages.N + 1):
        if k < stages.N:
            layout.rows(f"gap{k}", 1, stages.nx[k + 1], "equality")
        layout.rows(f"general{k}", 1, stages.ng[k])
    layout.rows("bounds", 1, bound_rows, "bounds")
    return layout.build()


def _permuted_P(sparse: SparseQP, var: np.ndarray, inverse: np.ndarray) -> sp.csc_matrix:
    """The upper triangle of ``P`` in stage order, every structural entry kept."""
    full = sparse.P_full().tocoo()
    rows, cols = inverse[full.row], inverse[full.col]
    keep = rows <= cols
    pattern = PatternBuilder((var.size, var.size))
    pattern.add("P", rows[keep], cols[keep], full.data[keep])
    return pattern.build()[0]


def _read_only(a: np.ndarray) -> np.ndarray:
    """A view of ``a`` that cannot be written through."""
    view = a.view()
    view.flags.writeable = False
    return view
