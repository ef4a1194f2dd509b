"""Pure QP emission for receding-horizon drone racing: no solver, no track, no simulation.

Everything here takes arrays and writes values into sparse QPs whose sparsity pattern is
fixed when they are built. See :mod:`formulations.qp` for the canonical form.
"""

from formulations.qp import Block, Layout, PatternBuilder, QPUpdate, SparseQP, WarmStart

__all__ = ["Block", "Layout", "PatternBuilder", "QPUpdate", "SparseQP", "WarmStart"]
