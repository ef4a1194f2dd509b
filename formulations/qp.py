r"""The canonical sparse QP, its layout of named blocks, and its fixed sparsity pattern.

Every problem is

.. math::

    \min_z \tfrac12 z^\top P z + q^\top z \quad \text{s.t.} \quad l \le A z \le u,

with equality rows written as ``l == u`` and one-sided rows with an infinite bound
(``numpy.inf``). Variable boxes are rows of ``A`` too: identity rows collected in row
blocks marked ``bounds``, so a backend that takes variable bounds (qpsolvers' lb/ub,
PIQP's x_l/x_u) can lift them out with :class:`formulations.split.Split`.

``P`` is stored as its upper triangle (the form OSQP, PIQP and Clarabel take). Both
matrices are CSC with a pattern fixed at build time: every entry that can ever be
nonzero is a structural entry, stored explicitly even while its value is zero.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import NamedTuple

import numpy as np
import scipy.sparse as sp


@dataclass(frozen=True)
class Block:
    """A named, contiguous range of variables or rows, ``steps x width`` of them."""

    name: str
    start: int
    steps: int
    width: int
    kind: str = "general"
    """For row blocks: ``equality``, ``bounds`` (identity rows) or ``general``."""
    stop: int = field(init=False, repr=False, compare=False)
    """One past the last index."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "stop", self.start + self.steps * self.width)

    @property
    def slice(self) -> slice:
        """The block as a slice of the whole vector."""
        return slice(self.start, self.stop)

    def index(self) -> np.ndarray:
        """Indices of the block as a (steps, width) array."""
        return np.arange(self.start, self.stop).reshape(self.steps, self.width)

    def view(self, vector: np.ndarray) -> np.ndarray:
        """A (steps, width) view of this block in ``vector``."""
        return vector[self.start : self.stop].reshape(self.steps, self.width)


@dataclass(frozen=True)
class Layout:
    """Where every named variable block and row block lives."""

    variables: dict[str, Block]
    rows: dict[str, Block]

    @cached_property
    def n(self) -> int:
        """Number of variables."""
        return max((b.stop for b in self.variables.values()), default=0)

    @cached_property
    def m(self) -> int:
        """Number of constraint rows."""
        return max((b.stop for b in self.rows.values()), default=0)

    def var(self, name: str) -> Block:
        """The variable block called ``name``."""
        return self.variables[name]

    def row(self, name: str) -> Block:
        """The row block called ``name``."""
        return self.rows[name]

    def rows_of_kind(self, kind: str) -> np.ndarray:
        """All row indices in blocks of the given kind, ascending."""
        picked = [np.arange(b.start, b.stop) for b in self.rows.values() if b.kind == kind]
        return np.concatenate(picked) if picked else np.zeros(0, dtype=np.intp)


class LayoutBuilder:
    """Appends variable and row blocks one after the other."""

    def __init__(self) -> None:
        self._vars: dict[str, Block] = {}
        self._rows: dict[str, Block] = {}

    def variable(self, name: str, steps: int, width: int) -> Block:
        """Append a variable block."""
        block = Block(name, sum(b.steps * b.width for b in self._vars.values()), steps, width)
        self._vars[name] = block
        return block

    def rows(self, name: str, steps: int, width: int, kind: str = "general") -> Block:
        """Append a row block."""
        start = sum(b.steps * b.width for b in self._rows.values())
        block = Block(name, start, steps, width, kind)
        self._rows[name] = block
        return block

    def build(self) -> Layout:
        """The finished layout."""
        return Layout(dict(self._vars), dict(self._rows))


class PatternBuilder:
    """Collects structural entries ``(row, col)`` in groups and builds a fixed CSC pattern.

    Each group comes back as the positions of its entries in the matrix's ``data`` array,
    so later updates write values straight into the pattern.
    """

    def __init__(self, shape: tuple[int, int]) -> None:
        self.shape = shape
        self._rows: list[np.ndarray] = []
        self._cols: list[np.ndarray] = []
        self._vals: list[np.ndarray] = []
        self._groups: dict[str, tuple[int, int, tuple[int, ...]]] = {}
        self._count = 0

    def add(
        self, group: str, rows: np.ndarray, cols: np.ndarray, values: np.ndarray | float
    ) -> None:
        """Add entries (broadcast to one shape); ``values`` may be zero: they stay structural."""
        rows, cols, values = np.broadcast_arrays(rows, cols, np.asarray(values, dtype=float))
        if group in self._groups:
            raise ValueError(f"PatternBuilder.add: group '{group}' added twice")
        size = rows.size
        self._rows.append(rows.ravel())
        self._cols.append(cols.ravel())
        self._vals.append(values.ravel())
        self._groups[group] = (self._count, self._count + size, rows.shape)
        self._count += size

    def build(self) -> tuple[sp.csc_matrix, dict[str, np.ndarray]]:
        """The CSC matrix and, per group, its entries' positions in ``data`` (group's shape)."""
        rows = np.concatenate(self._rows) if self._rows else np.zeros(0, dtype=np.intp)
        cols = np.concatenate(self._cols) if self._cols else np.zeros(0, dtype=np.intp)
        vals = np.concatenate(self._vals) if self._vals else np.zeros(0)
        order = np.lexsort((rows, cols))
        r, c = rows[order], cols[order]
        if np.any((np.diff(c) == 0) & (np.diff(r) == 0)):
            raise ValueError("PatternBuilder.build: an entry was added twice")
        if r.size and (r.max() >= self.shape[0] or c.max() >= self.shape[1] or r.min() < 0):
            raise ValueError(f"PatternBuilder.build: entry outside the shape {self.shape}")
        indptr = np.searchsorted(c, np.arange(self.shape[1] + 1)).astype(np.int32)
        matrix = sp.csc_matrix((vals[order], r.astype(np.int32), indptr), shape=self.shape)
        position = np.empty_like(order)
        position[order] = np.arange(order.size)
        groups = {
            name: position[a:b].reshape(shape) for name, (a, b, shape) in self._groups.items()
        }
        return matrix, groups


@dataclass
class SparseQP:
    """A QP in the canonical form, with a fixed pattern and named blocks.

    ``P`` (upper triangle) and ``A`` are CSC; their ``data`` arrays may change between
    solves, their ``indices`` and ``indptr`` never do. Values are written into the arrays
    in place and the arrays are never rebound, so references to them stay valid.
    """

    P: sp.csc_matrix
    q: np.ndarray
    A: sp.csc_matrix
    l: np.ndarray
    u: np.ndarray
    layout: Layout
    A_changing: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.intp))
    """Positions in ``A.data`` of the entries that per-step updates rewrite, ascending."""
    P_changes: bool = False
    """Whether per-step updates rewrite ``P.data`` (all of it, as
    :attr:`QPUpdate.P_values`). The canonical sparse QP's ``P`` never changes; a form's may
    (the condensed form of time-varying stages whose states carry cost)."""

    def __post_init__(self) -> None:
        n, m = self.layout.n, self.layout.m
        checks = {
            "P": (self.P.shape, (n, n)), "A": (self.A.shape, (m, n)),
            "q": (self.q.shape, (n,)), "l": (self.l.shape, (m,)), "u": (self.u.shape, (m,)),
        }
        for name, (got, want) in checks.items():
            if got != want:
                raise ValueError(f"SparseQP.{name} has shape {got}, expected {want}")

    @cached_property
    def n(self) -> int:
        """Number of variables."""
        return self.layout.n

    @cached_property
    def m(self) -> int:
        """Number of constraint rows."""
        return self.layout.m

    def P_full(self) -> sp.csc_matrix:
        """The symmetric ``P`` (both triangles)."""
        upper = self.P
        return (upper + sp.triu(upper, 1).T).tocsc()

    def objective(self, z: np.ndarray) -> float:
        """The objective ``1/2 z'Pz + q'z``."""
        return float(0.5 * z @ (self.P_full() @ z) + self.q @ z)

    def apply(self, update: QPUpdate) -> None:
        """Write a per-step update into this QP's vectors, ``A.data`` and, if given, ``P.data``."""
        self.q[:] = update.q
        self.l[:] = update.l
        self.u[:] = update.u
        self.A.data[self.A_changing] = update.A_values
        if update.P_values is not None:
            self.P.data[:] = update.P_values


class QPUpdate(NamedTuple):
    """The values one step changes: whole ``q``, ``l``, ``u``, the changing ``A`` entries.

    And, for a QP whose ``P`` changes (:attr:`SparseQP.P_changes`), the whole ``P.data``.
    ``A_values[i]`` belongs at ``A.data[qp.A_changing[i]]`` (pattern order), which is what
    OSQP's ``update(Ax=, Ax_idx=)`` takes. ``P_values`` is None where ``P`` is constant, as
    the canonical sparse QP's always is (so traces of sparse updates keep none).

    A formulation's writes all return the same update: read-only views of its QP's
    ``q``, ``l`` and ``u`` and of a buffer of the changing entries, so that a step copies
    nothing and allocates nothing. It is current until the next write; to keep one step's
    values, keep :meth:`copy`. A named tuple rather than a frozen dataclass, as is
    :class:`WarmStart`: they are built inside the harness's timed step.
    """

    q: np.ndarray
    l: np.ndarray
    u: np.ndarray
    A_values: np.ndarray
    P_values: np.ndarray | None = None

    def copy(self) -> QPUpdate:
        """An update of the same values that later writes leave alone."""
        P = None if self.P_values is None else self.P_values.copy()
        return QPUpdate(self.q.copy(), self.l.copy(), self.u.copy(), self.A_values.copy(), P)


class WarmStart(NamedTuple):
    """Hints for the next solve: a primal guess and, when known, a dual guess (``y``)."""

    x: np.ndarray
    y: np.ndarray | None = None
