"""Sanity checks of a QP: P symmetric PSD, l <= u, finite values, a fixed pattern."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from formulations.qp import SparseQP


class QPCheckError(ValueError):
    """A QP failed a sanity check."""


def check_qp(qp: SparseQP, pattern: tuple[np.ndarray, np.ndarray] | None = None) -> None:
    """Raise :class:`QPCheckError` naming the first broken rule.

    ``pattern`` is ``(A.indices, A.indptr)`` of an earlier step, to prove it unchanged.
    """
    if not sp.isspmatrix_csc(qp.P) or not sp.isspmatrix_csc(qp.A):
        raise QPCheckError("P and A must be CSC matrices")
    if sp.tril(qp.P, -1).nnz:
        raise QPCheckError("P must be stored as its upper triangle")
    for name, values in (("P", qp.P.data), ("q", qp.q), ("A", qp.A.data)):
        if not np.all(np.isfinite(values)):
            raise QPCheckError(f"{name} has non-finite values")
    if np.any(np.isnan(qp.l)) or np.any(np.isnan(qp.u)):
        raise QPCheckError("l or u has NaN values")
    bad = np.flatnonzero(qp.l > qp.u)
    if bad.size:
        raise QPCheckError(f"l > u on {bad.size} rows, first row {bad[0]}")
    eigmin = float(np.linalg.eigvalsh(qp.P_full().toarray()).min())
    if eigmin < -1e-9 * max(1.0, abs(qp.P.data).max(initial=0.0)):
        raise QPCheckError(f"P is not positive semidefinite (smallest eigenvalue {eigmin:.3g})")
    if pattern is not None:
        indices, indptr = pattern
        if not (np.array_equal(indices, qp.A.indices) and np.array_equal(indptr, qp.A.indptr)):
            raise QPCheckError("the sparsity pattern of A changed")
