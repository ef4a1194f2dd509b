r"""HPIPM's partial condensing: the OCP QP's ``N`` stages in ``N2`` blocks, and back.

HPIPM's ``d_part_cond_qp_*`` eliminates the states inside each block of consecutive stages
(:math:`x_{k+1} = A_k x_k + B_k u_k + b_k` substituted), so that the IPM's Riccati
recursion runs over ``N2`` stages, each with a block's inputs and its first state; a
state's bounds inside a block become the block's general rows. The block sizes are
HPIPM's own choice for ``N`` and ``N2`` (``d_part_cond_qp_compute_block_size``: as even
as they can be). The IPM solves the condensed QP; its answer is expanded back to every
stage (``d_part_cond_qp_expand_sol``: states, inputs and every multiplier), so the
backend hands the harness the same answer it would without condensing.

The condensed QP is condensed again from the full one at every solve
(``d_part_cond_qp_cond``), since the stage data a step changes (the tube rows, the
``ltv`` model's dynamics) feed every block; that work is HPIPM's and is timed with its
solve. A starting point given for the full QP is condensed (``d_part_cond_qp_cond_sol``).
"""

from __future__ import annotations

import ctypes

from qpbench.solvers import hpipm_c as c

_STRUCT_BYTES = 64
"""``struct d_part_cond_qp_arg`` and ``_ws`` are a pointer and one or two numbers each
(``hpipm_d_part_cond.h``), and HPIPM has no ``_strsize`` for them: room enough."""


class _Raw:
    """A part-condensing struct (``_STRUCT_BYTES``) and its memory (its ``memsize``)."""

    def __init__(self, memsize: int) -> None:
        self.struct = ctypes.create_string_buffer(_STRUCT_BYTES)
        self.memory = ctypes.create_string_buffer(memsize)
        self.ptr = ctypes.cast(self.struct, ctypes.c_void_p).value
        self.mem = ctypes.cast(self.memory, ctypes.c_void_p).value


class PartCond:
    """The condensed QP's dimensions, data and solution beside the full QP's, and the maps.

    Parameters
    ----------
    dim
        The full OCP QP's ``d_ocp_qp_dim`` (its ``N`` stage transitions).
    N
        Its number of stage transitions.
    N2
        The number of blocks, from 1 to ``N``.

    """

    def __init__(self, dim: c.Struct, N: int, N2: int) -> None:
        if not 1 <= N2 <= N:
            raise ValueError(f"cond_horizon must be from 1 to the QP's {N} stages, got {N2}")
        self.N2 = N2
        self.block_size = (ctypes.c_int * (N2 + 1))()
        c.LIB.d_part_cond_qp_compute_block_size(N, N2, self.block_size)
        self.dim = c.Struct("_dim", N2)
        c.LIB.d_ocp_qp_dim_create(N2, self.dim.ptr, self.dim.mem)
        c.LIB.d_part_cond_qp_compute_dim(dim.ptr, self.block_size, self.dim.ptr)
        self.arg = _Raw(c.LIB.d_part_cond_qp_arg_memsize(N2))
        c.LIB.d_part_cond_qp_arg_create(N2, self.arg.ptr, self.arg.mem)
        c.LIB.d_part_cond_qp_arg_set_default(self.arg.ptr)
        self.ws = _Raw(c.LIB.d_part_cond_qp_ws_memsize(dim.ptr, self.block_size, self.dim.ptr,
                                                       self.arg.ptr))
        c.LIB.d_part_cond_qp_ws_create(dim.ptr, self.block_size, self.dim.ptr, self.arg.ptr,
                                       self.ws.ptr, self.ws.mem)
        self.qp = c.Struct("", self.dim.ptr)
        c.LIB.d_ocp_qp_create(self.dim.ptr, self.qp.ptr, self.qp.mem)
        self.sol = c.Struct("_sol", self.dim.ptr)
        c.LIB.d_ocp_qp_sol_create(self.dim.ptr, self.sol.ptr, self.sol.mem)

    @property
    def blocks(self) -> list[int]:
        """How many stages each block holds (HPIPM's choice)."""
        return list(self.block_size[:self.N2])

    def condense(self, qp: c.Struct) -> None:
        """The condensed QP from the full one's current data."""
        c.LIB.d_part_cond_qp_cond(qp.ptr, self.qp.ptr, self.arg.ptr, self.ws.ptr)

    def condense_start(self, qp: c.Struct, sol: c.Struct) -> None:
        """The full QP's starting point ``sol`` as the condensed QP's."""
        c.LIB.d_part_cond_qp_cond_sol(qp.ptr, self.qp.ptr, sol.ptr, self.sol.ptr,
                                      self.arg.ptr, self.ws.ptr)

    def expand(self, qp: c.Struct, sol: c.Struct) -> None:
        """The condensed QP's answer as the full QP's, written into ``sol``."""
        c.LIB.d_part_cond_qp_expand_sol(qp.ptr, self.sol.ptr, sol.ptr, self.arg.ptr,
                                        self.ws.ptr)
