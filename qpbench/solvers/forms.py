"""A backend posed on another form of the QP, seen by the harness as one on the sparse QP.

The controller and the harness pass sparse updates and hints and judge sparse answers,
whatever form the solver sees (:mod:`formulations.forms`). :func:`with_form` wraps a
backend built on a form's QP so that each solve turns the sparse update and hint into the
form's (:meth:`~formulations.forms.Form.update`, :meth:`~formulations.forms.Form.hint`),
calls the backend, and expands its answer to the sparse problem
(:meth:`~formulations.forms.Form.expand`). That work is timed apart, as the result's
``form_ns``; the backend call alone is its ``call_ns``. The sparse form is not wrapped:
it costs nothing per step.

:class:`DenseParts` is what the dense backends share on the condensed form: its rows
apart (equalities, general rows, variable bounds) as dense arrays in the order their
solvers take, refreshed in place where a step changes them.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import replace
from typing import Protocol

import numpy as np

from formulations.condensed_varying import condensed_form
from formulations.forms import FORMS, Form, SparseForm
from formulations.qp import QPUpdate, SparseQP, WarmStart
from formulations.stagewise import StagewiseForm
from qpbench.errors import ConfigError, Unsupported
from qpbench.solvers.base import SolveResult
from qpbench.untrusted import shown

FORM_BUILDERS: dict[str, Callable[[SparseQP], Form]] = {
    "sparse": SparseForm, "condensed": condensed_form, "stagewise": StagewiseForm,
}
"""How each form is built from the canonical sparse QP (a form not here is not built yet).

The condensed form of time-varying stages is condensed anew at every step
(:class:`~formulations.condensed_varying.VaryingCondensedForm`), that of constant ones
once (:class:`~formulations.condensed.CondensedForm`)."""


def build_form(name: str, qp: SparseQP) -> Form:
    """The form ``name`` of the QP sequence of ``qp``.

    Raises
    ------
    ConfigError
        For a name that is no form.
    Unsupported
        For a form this installation cannot build.

    """
    if name not in FORMS:
        raise ConfigError(f"unknown form {shown(name)} (choose from {', '.join(FORMS)})")
    builder = FORM_BUILDERS.get(name)
    if builder is None:
        raise Unsupported(f"the {name} form is not available in this qpbench")
    return builder(qp)


class Solving(Protocol):
    """What is wrapped: a backend, or one in a guard process."""

    @property
    def accept_tolerance(self) -> float:
        """The share of its own scale by which a row or variable may be off."""

    @property
    def takes_hint(self) -> bool:
        """Whether :meth:`solve` starts from the hint it is given."""

    def solve(self, update: QPUpdate, hint: WarmStart | None) -> SolveResult:
        """Solve the step's QP."""

    def close(self) -> None:
        """Let the workspace go."""


class FormBackend:
    """A backend on a form's QP, solving the sparse problem's sequence (module docstring)."""

    def __init__(self, backend: Solving, form: Form) -> None:
        self.backend, self.form = backend, form

    @property
    def accept_tolerance(self) -> float:
        """The wrapped backend's."""
        return self.backend.accept_tolerance

    @property
    def takes_hint(self) -> bool:
        """The wrapped backend's."""
        return self.backend.takes_hint

    def close(self) -> None:
        """Close the wrapped backend."""
        self.backend.close()

    def solve(self, update: QPUpdate, hint: WarmStart | None) -> SolveResult:
        """The sparse answer of the step, the form's work timed as ``form_ns``.

        The hint is translated into the form only for a backend that takes one.
        """
        form = self.form
        t0 = time.perf_counter_ns()
        own = form.update(update)
        own_hint = None if hint is None or not self.takes_hint else form.hint(hint)
        t1 = time.perf_counter_ns()
        result = self.backend.solve(own, own_hint)
        t2 = time.perf_counter_ns()
        x, y = result.x, result.y
        if x is not None and x.shape == (form.qp.n,):
            if y is not None and y.shape != (form.qp.m,):
                y = None  # not this form's multipliers: judged without duals
            x, y = form.expand(x, y)
        t3 = time.perf_counter_ns()
        call = t2 - t1 if result.call_ns is None else result.call_ns
        return replace(result, x=x, y=y, call_ns=call, form_ns=(t1 - t0) + (t3 - t2))


def replay_form(forms: frozenset[str], qp: SparseQP) -> Form:
    """The form a replay of sparse QPs hands a backend taking ``forms``: sparse if it can.

    Else the first of its forms that this installation builds (DAQP: the condensed one).
    """
    for name in FORMS:
        if name in forms and name in FORM_BUILDERS:
            return build_form(name, qp)
    raise Unsupported(f"none of the forms {', '.join(sorted(forms))} is available")


def with_form(backend: Solving, form: Form) -> Solving:
    """``backend`` (built on ``form.qp``) as one on the sparse QP; the sparse form as it is."""
    if isinstance(form, SparseForm):
        return backend
    return FormBackend(backend, form)


class DenseParts:
    """A full-pattern QP's rows apart, as dense (Fortran-ordered) arrays.

    ``A_eq z = b``, ``h_l <= G z <= h_u`` (every row that is neither an equality nor a
    variable bound) and ``x_l <= z <= x_u`` (the ``bounds`` rows, one variable each).
    ``P`` is the symmetric matrix; :meth:`refresh` rewrites it too where the QP's ``P``
    changes (:attr:`~formulations.qp.SparseQP.P_changes`), else it is constant.
    """

    def __init__(self, qp: SparseQP) -> None:
        m, n = qp.m, qp.n
        if qp.A.nnz != m * n or qp.P.nnz != n * (n + 1) // 2:
            raise ConfigError("a dense backend needs a full-pattern QP (the condensed form)")
        self.eq = qp.layout.rows_of_kind("equality")
        self.box = qp.layout.rows_of_kind("bounds")
        self.general = np.setdiff1d(np.arange(m), np.concatenate([self.eq, self.box]))
        A = self.dense_A(qp)
        if self.box.size and not np.all(np.count_nonzero(A[self.box], axis=1) == 1):
            raise ConfigError("a 'bounds' row of the condensed form has other entries")
        self.box_vars = np.argmax(np.abs(A[self.box]), axis=1) if self.box.size else self.box
        P = qp.P.toarray()
        self.P = np.asfortranarray(P + np.triu(P, 1).T)
        self.P_changes = qp.P_changes
        """Whether :meth:`refresh` rewrites ``P`` (from ``qp.P.data``, its upper triangle)."""
        cols = np.repeat(np.arange(n), np.diff(qp.P.indptr))
        self._P_flat = self.P.reshape(-1, order="F")  # a view: P is Fortran-ordered
        self._P_at = (qp.P.indices + cols * n, cols + qp.P.indices * n)
        """Where each entry of ``qp.P.data`` lands in ``P``'s memory, and its mirror."""
        self.A_eq = np.asfortranarray(A[self.eq])
        self.G = np.asfortranarray(A[self.general])
        self.changing_rows = np.unique(np.asarray(qp.A_changing) % max(m, 1))
        """The rows of ``A`` a step changes (the others are constant)."""
        self._eq_changing = self.changing_among(self.eq)
        self._g_changing = self.changing_among(self.general)
        self.b, self.h_l, self.h_u = (np.zeros(self.eq.size), np.zeros(self.general.size),
                                      np.zeros(self.general.size))
        self.x_l, self.x_u = np.full(n, -np.inf), np.full(n, np.inf)
        self.refresh(qp)

    def changing_among(self, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Which of ``rows`` a step changes: their places among ``rows``, and the rows."""
        local = np.flatnonzero(np.isin(rows, self.changing_rows))
        return local, rows[local]

    @staticmethod
    def dense_A(qp: SparseQP) -> np.ndarray:
        """``qp.A`` as a dense array without a copy (its full pattern is column order)."""
        return qp.A.data.reshape(qp.n, qp.m).T

    def refresh(self, qp: SparseQP) -> None:
        """The current values of ``qp``, in place: ``A``'s changing rows, ``P`` if it changes."""
        A = self.dense_A(qp)
        local, rows = self._eq_changing
        self.A_eq[local] = A[rows]
        local, rows = self._g_changing
        self.G[local] = A[rows]
        np.take(qp.l, self.eq, out=self.b)
        np.take(qp.l, self.general, out=self.h_l)
        np.take(qp.u, self.general, out=self.h_u)
        self.x_l[self.box_vars] = qp.l[self.box]
        self.x_u[self.box_vars] = qp.u[self.box]
        if self.P_changes:
            self.refresh_P(qp)

    def refresh_P(self, qp: SparseQP) -> None:
        """``P`` from ``qp.P.data`` (its upper triangle), in place."""
        upper, lower = self._P_at
        self._P_flat[upper] = qp.P.data
        self._P_flat[lower] = qp.P.data

    def duals(self, y_eq: np.ndarray, z_general: np.ndarray, z_box: np.ndarray,
              m: int) -> np.ndarray:
        """Row multipliers of the QP from the parts' (+ at an upper bound)."""
        y = np.zeros(m)
        y[self.eq] = y_eq
        y[self.general] = z_general
        y[self.box] = z_box[self.box_vars]
        return y

    def positive_definite(self) -> bool:
        """Whether ``P`` is positive definite (its Cholesky factorisation exists)."""
        try:
            np.linalg.cholesky(self.P)
        except np.linalg.LinAlgError:
            return False
        return True
