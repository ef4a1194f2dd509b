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
    """Computes :class:`Residuals` for a QP's current values, with matrices prepared once."""

    def __init__(self, qp: SparseQP) -> None:
        self.qp = qp
        self._P_full = qp.P_full().tocsr()

    def __call__(self, z: np.ndarray, y: np.ndarray | None) -> Residuals:
        """Residuals of primal ``z`` and duals ``y`` (``None`` when the solver gave none)."""
        qp = self.qp
        A = qp.A
        Az = A @ z
        r_p = float(np.max(np.maximum(Az - qp.u, 0.0) + np.maximum(qp.l - Az, 0.0), initial=0.0))
        bounds = np.concatenate([qp.l[np.isfinite(qp.l)], qp.u[np.isfinite(qp.u)]])
        scale_p = max(1.0, float(np.max(np.abs(Az), initial=0.0)),
                      float(np.max(np.abs(bounds), initial=0.0)))
        Pz = self._P_full @ z
        objective = float(0.5 * z @ Pz + qp.q @ z)
        if y is None:
            return Residuals(r_p, NO_DUALS, NO_DUALS, r_p / scale_p, NO_DUALS, NO_DUALS, objective)
        Aty = A.T @ y
        r_d = float(np.max(np.abs(Pz + qp.q + Aty), initial=0.0))
        scale_d = max(1.0, _inf(Pz), _inf(Aty), _inf(qp.q))
        y_plus, y_minus = np.maximum(y, 0.0), np.maximum(-y, 0.0)
        gap = float(z @ Pz + qp.q @ z + _dot(qp.u, y_plus) - _dot(qp.l, y_minus))
        scale_g = max(1.0, abs(float(z @ Pz)), abs(float(qp.q @ z)))
        return Residuals(
            r_p, r_d, abs(gap), r_p / scale_p, r_d / scale_d, abs(gap) / scale_g, objective
        )


def _inf(v: np.ndarray) -> float:
    return float(np.max(np.abs(v), initial=0.0))


def _dot(bound: np.ndarray, mult: np.ndarray) -> float:
    finite = np.isfinite(bound)
    return float(bound[finite] @ mult[finite])
