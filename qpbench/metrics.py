r"""Accuracy of a solution, judged by the harness with the same formulas for every solver.

For :math:`l \le Az \le u` with multipliers :math:`y` (positive at an active upper bound):

.. math::

    r_p = \lVert \max(Az - u, 0) + \max(l - Az, 0) \rVert_\infty, \quad
    r_d = \lVert Pz + q + A^\top y \rVert_\infty, \quad
    g = \lvert z^\top P z + q^\top z + u^\top y_+ - l^\top y_- \rvert,

with :math:`y_\pm = \max(\pm y, 0)` (terms with an infinite bound and a zero multiplier
drop out). These are qpbenchmark's absolute residuals. The relative variants divide by
the scale of the data they compare: :math:`\max(1, \lVert Az\rVert, \lVert b\rVert)` for
the primal residual, :math:`\max(1, \lVert Pz\rVert, \lVert A^\top y\rVert, \lVert q\rVert)` for the
dual residual and :math:`\max(1, \lvert z^\top Pz\rvert, \lvert q^\top z\rvert)` for the gap,
where :math:`\lVert b\rVert` is the largest finite bound.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from formulations.qp import SparseQP


@dataclass(frozen=True)
class Residuals:
    """Absolute and relative primal residual, dual residual and duality gap."""

    primal: float
    dual: float
    gap: float
    primal_rel: float
    dual_rel: float
    gap_rel: float
    objective: float

    def within(self, tol: float) -> bool:
        """Whether the relative primal and dual residuals are both within ``tol``."""
        return self.primal_rel <= tol and self.dual_rel <= tol


NO_DUALS = float("nan")


class ResidualChecker:
    """Computes :class:`Residuals` for a QP's current values.

    The products use the matrices' fixed patterns directly (``bincount`` over the
    entries), which reads the current ``A.data`` and costs no new matrix per check.
    """

    def __init__(self, qp: SparseQP) -> None:
        self.qp = qp
        P = qp.P_full().tocoo()
        self._P = (P.row, P.col, P.data)
        A = qp.A
        self._A_cols = np.repeat(np.arange(A.shape[1]), np.diff(A.indptr))

    def __call__(self, z: np.ndarray, y: np.ndarray | None) -> Residuals:
        """Residuals of primal ``z`` and duals ``y`` (``None`` when the solver gave none)."""
        qp = self.qp
        A, (p_row, p_col, p_val) = qp.A, self._P
        n, m = qp.n, qp.m
        Az = np.bincount(A.indices, weights=A.data * z[self._A_cols], minlength=m)
        r_p = max(float(np.maximum(Az - qp.u, qp.l - Az).max()), 0.0)
        l_finite, u_finite = np.isfinite(qp.l), np.isfinite(qp.u)  # bounds change per step
        l_fin, u_fin = qp.l[l_finite], qp.u[u_finite]
        scale_p = max(1.0, _inf(Az), _inf(l_fin), _inf(u_fin))
        Pz = np.bincount(p_row, weights=p_val * z[p_col], minlength=n)
        objective = 0.5 * float(z @ Pz) + float(qp.q @ z)
        if y is None:
            return Residuals(r_p, NO_DUALS, NO_DUALS, r_p / scale_p, NO_DUALS, NO_DUALS, objective)
        Aty = np.bincount(self._A_cols, weights=A.data * y[A.indices], minlength=n)
        r_d = float(np.max(np.abs(Pz + qp.q + Aty), initial=0.0))
        scale_d = max(1.0, _inf(Pz), _inf(Aty), _inf(qp.q))
        zPz, qz = float(z @ Pz), float(qp.q @ z)
        y_u, y_l = y[u_finite], y[l_finite]
        gap = zPz + qz + float(u_fin @ np.maximum(y_u, 0.0)) + float(l_fin @ np.minimum(y_l, 0.0))
        scale_g = max(1.0, abs(zPz), abs(qz))
        return Residuals(
            r_p, r_d, abs(gap), r_p / scale_p, r_d / scale_d, abs(gap) / scale_g, objective
        )


def _inf(v: np.ndarray) -> float:
    return float(np.max(np.abs(v), initial=0.0))
