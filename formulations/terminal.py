r"""The terminal slack :math:`\mu` of the terminal rows :math:`x_N = \text{target} + \mu`.

Three forms (:class:`TerminalSlack`), each a cost :math:`\sum_i c_i(\mu_i)`:

``quadratic`` (the paper)
    one free block ``mu`` (1 x nx), :math:`c_i(\mu_i) = \tfrac12 W_i \mu_i^2`. Its
    marginal cost :math:`W_i \mu_i` grows without bound.
``l1``
    :math:`\mu = \mu^+ - \mu^-`, :math:`\mu^\pm \ge 0` (blocks ``mu_plus``, ``mu_minus``,
    bound rows ``mu_box``), cost :math:`w^\top(\mu^+ + \mu^-)`, which is
    :math:`w^\top\lvert\mu\rvert` at any optimum. An exact penalty: :math:`\mu = 0`
    whenever the target can be reached and :math:`w` exceeds the multipliers of the hard
    terminal rows.
``huber``
    :math:`\mu = \mu^q + \mu^+ - \mu^-` (blocks ``mu``, ``mu_plus``, ``mu_minus``), cost
    :math:`\tfrac12 \mu^{q\top} W \mu^q + w^\top(\mu^+ + \mu^-)`: at any optimum
    :math:`\tfrac12 W_i\mu_i^2` while :math:`\lvert\mu_i\rvert \le w_i / W_i`, then
    linear with slope :math:`w_i` (the Huber function). Curvature where the slack is
    small, as in the paper, with the marginal cost capped.

In ``l1`` and ``huber`` the marginal cost of :math:`\mu_i` is at most :math:`w_i`, so the
terminal rows' multipliers are confined to :math:`[-w_i, w_i]`, and with them those of the
rows the terminal state depends on, the track rows included: what lets a finite exact
track penalty be exact (docs/constraints.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from formulations.qp import Block, LayoutBuilder, PatternBuilder

TERMINAL_KINDS = ("quadratic", "l1", "huber")


@dataclass(frozen=True)
class TerminalSlack:
    """How the terminal rows are softened: ``quadratic`` (paper), ``l1`` or ``huber``."""

    kind: str
    weight: np.ndarray
    """Per state: W, the quadratic weight (``quadratic``, ``huber``), or w (``l1``)."""
    limit: np.ndarray | None = None
    """Per state (``huber`` only): w, the largest marginal cost, the slope beyond w / W."""

    def __post_init__(self) -> None:
        if self.kind not in TERMINAL_KINDS:
            raise ValueError(f"TerminalSlack.kind must be one of {', '.join(TERMINAL_KINDS)}, "
                             f"got {self.kind!r}")
        _check_vector("weight", self.weight)
        if (self.limit is None) != (self.kind != "huber"):
            raise ValueError(f"TerminalSlack.limit is given for kind 'huber' and only for it, "
                             f"got kind {self.kind!r} and limit {self.limit}")
        if self.limit is not None:
            _check_vector("limit", self.limit)
            if np.shape(self.limit) != np.shape(self.weight) or np.any(self.weight <= 0):
                raise ValueError(f"TerminalSlack.limit must match weight {np.shape(self.weight)}"
                                 f" and weight be > 0 for kind 'huber', got {self.limit} and "
                                 f"{self.weight}")


def _check_vector(name: str, value: np.ndarray) -> None:
    """Raise ``ValueError`` unless ``value`` is a vector of finite values >= 0."""
    if np.ndim(value) != 1 or not np.all(np.isfinite(value) & (np.asarray(value) >= 0)):
        raise ValueError(f"TerminalSlack.{name} must be a vector of finite values >= 0, "
                         f"got {value}")


class Terminal:
    """The terminal slack's blocks, structural entries, bounds and cost in one QP."""

    def __init__(self, slack: TerminalSlack, nx: int) -> None:
        if np.shape(slack.weight) != (nx,):
            raise ValueError(f"TerminalSlack.weight has shape {np.shape(slack.weight)}, "
                             f"expected ({nx},)")
        self.slack, self.nx = slack, nx
        self.box: Block | None = None
        self.quadratic: Block | None = None
        self.linear: list[tuple[Block, float]] = []

    def add_variables(self, layout: LayoutBuilder) -> None:
        """Append ``mu`` (quadratic, huber) and ``mu_plus``, ``mu_minus`` (l1, huber)."""
        if self.slack.kind != "l1":
            self.quadratic = layout.variable("mu", 1, self.nx)
        if self.slack.kind != "quadratic":
            self.linear = [(layout.variable("mu_plus", 1, self.nx), 1.0),
                           (layout.variable("mu_minus", 1, self.nx), -1.0)]

    def add_rows(self, layout: LayoutBuilder) -> None:
        """Append the bound rows of ``mu_plus`` and ``mu_minus`` (l1, huber)."""
        if self.linear:
            self.box = layout.rows("mu_box", 2, self.nx, "bounds")

    @property
    def parts(self) -> list[tuple[Block, float]]:
        """Each block of the slack with its sign in mu."""
        head = [] if self.quadratic is None else [(self.quadratic, 1.0)]
        return head + self.linear

    def add_entries(self, pattern: PatternBuilder, rows: np.ndarray) -> None:
        """The slack's entries in the terminal ``rows``: ``-mu``, so ``x_N - mu = target``."""
        for block, sign in self.parts:
            pattern.add(f"terminal_{block.name}", rows, block.index()[0], -sign)
        if self.box is not None:
            cols = np.stack([block.index()[0] for block, _ in self.linear])
            pattern.add("mu_box", self.box.index(), cols, 1.0)

    def constant_bounds(self, l: np.ndarray, u: np.ndarray) -> None:
        """``mu_plus, mu_minus >= 0`` (l1, huber)."""
        if self.box is not None:
            self.box.view(l)[:] = 0.0
            self.box.view(u)[:] = np.inf

    def cost(self, P_diag: np.ndarray, q: np.ndarray) -> None:
        """Write the quadratic weights into the diagonal of ``P``, the linear ones into ``q``."""
        s = self.slack
        if self.quadratic is not None:
            self.quadratic.view(P_diag)[0] = s.weight
        for block, _ in self.linear:
            block.view(q)[0] = s.weight if s.kind == "l1" else s.limit

    def value(self, z: np.ndarray) -> np.ndarray:
        """The slack mu of a solution, (nx,)."""
        mu = np.zeros(self.nx)
        for block, sign in self.parts:
            mu += sign * block.view(z)[0]
        return mu

    def write(self, z: np.ndarray, mu: np.ndarray) -> None:
        """Set the slack of ``z`` to ``mu``, split as an optimum would split it."""
        s, rest = self.slack, np.asarray(mu, dtype=float)
        if self.quadratic is not None:
            part = rest
            if s.kind == "huber":
                cap = s.limit / s.weight  # type: ignore[operator]
                part = np.clip(rest, -cap, cap)
            self.quadratic.view(z)[0] = part
            rest = rest - part
        for block, sign in self.linear:
            block.view(z)[0] = np.maximum(sign * rest, 0.0)
