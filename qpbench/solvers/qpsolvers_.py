"""The generic backend: any solver qpsolvers reaches, through ``qpsolvers.solve_problem``.

Every step converts the QP to qpsolvers' form (``Gx <= h``, ``Ax = b``, ``lb <= x <= ub``;
dense arrays for a solver that only takes dense ones) before the clock starts, then
times one ``solve_problem`` call, which sets the solver up and solves. There is no
persistent workspace, so the generic path runs ``cold`` and, for solvers whose qpsolvers
interface passes ``initvals`` on, ``warm`` (primal hint only). Its ``setup_ns`` is 0:
the solver's own setup is inside the timed call. That is the point of the comparison
with the native backends, named ``qpsolvers:NAME``.

qpsolvers reports whether a solution was found, not why not, nor the iteration count
uniformly: a solve that is not found has status ``not_found`` and iterations are -1
(unknown).

Solvers that take dense matrices (``qpsolvers.dense_solvers``) take the condensed form
too, as dense arrays, its variable bounds as rows (its matrices are full, so no row is
a lone identity entry). Those whose method needs ``P`` positive definite
(:data:`NEEDS_POSITIVE_DEFINITE`) report a condensed QP with a singular ``P`` (LMPC's)
as unsupported, with the reason, rather than fail at every step (judged on the first
step's ``P``: where ``P`` changes, as in the condensed form of time-varying stages, what
makes it singular is which variables carry no quadratic cost, the same at every step).
Every step is converted afresh, ``P`` with the rest, so a changing ``P`` needs nothing more.
"""

from __future__ import annotations

import warnings
from typing import Any, ClassVar

import numpy as np
import qpsolvers

from formulations.qp import QPUpdate, WarmStart
from formulations.split import Split, to_qpsolvers
from qpbench.errors import Unsupported
from qpbench.solvers.base import Backend, Capabilities, SolveResult, Status, timed
from qpbench.solvers.forms import DenseParts
from qpbench.solvers.settings import captured_output, defaults_of, reason_of, solver_values, tiny_qp

PREFIX = "qpsolvers:"
WARM_START = frozenset({"cvxopt", "hpipm", "kvxopt", "nppro", "osqp", "pdhcg", "proxqp",
                        "pyqpmad", "qpalm", "scs"})
"""Solvers whose qpsolvers interface passes ``initvals`` on (read in qpsolvers 4.13's
sources; the others warn that they ignore it)."""
BOXES_AS_ROWS = frozenset({"clarabel", "cvxopt", "ecos", "jaxopt_osqp", "kvxopt", "qpax",
                           "qpswift", "qtqp", "quadprog"})
"""Solvers whose qpsolvers interface turns ``lb <= x <= ub`` into inequality rows, the
infinite ones included, which most of them reject. For these the variable bounds are
handed over as rows with their finite sides only: the same problem, no infinite data."""
INSTALL: dict[str, tuple[str, str]] = {
    "clarabel": ("clarabel", ""), "osqp": ("osqp", ""), "piqp": ("piqp", ""),
    "proxqp": ("proxsuite", ""),
    "cvxopt": ("cvxopt", "all"), "daqp": ("daqp", "all"), "ecos": ("ecos", "all"),
    "highs": ("highspy", "all"), "kvxopt": ("kvxopt", "all"), "pyqpmad": ("pyqpmad", "all"),
    "qpalm": ("qpalm", "all"), "qtqp": ("qtqp", "all"), "quadprog": ("quadprog", "all"),
    "scs": ("scs", "all"), "sip": ("sip-qp-python", "all"),
    "jaxopt_osqp": ("jaxopt", "jax"), "qpax": ("qpax", "jax"),
    "copt": ("coptpy", "commercial"), "gurobi": ("gurobipy", "commercial"),
    "mosek": ("mosek", "commercial"),
    "pdhcg": ("pdhcg", ""),
}
"""The distribution of each qpsolvers solver and the qpbench extra that brings it ("" for
none: core, or not in any extra). ``jax`` is about 400 MB; ``commercial`` solvers need a
license (Gurobi's bundled one stops at 200 variables); pdhcg builds from source against a
system BLAS. hpipm, nppro, qpoases and qpswift are not on PyPI."""


NEEDS_POSITIVE_DEFINITE = frozenset({"quadprog", "pyqpmad"})
"""Dense solvers of the Goldfarb-Idnani dual method, which factorises ``P`` (Cholesky):
``P`` must be positive definite."""


def install_hint(solver: str) -> str:
    """How to install the solver qpsolvers calls ``solver``."""
    if solver not in INSTALL:
        return "not on PyPI: build it from source"
    package, extra = INSTALL[solver]
    if extra:
        return f"pip install '{package}' (or, in a qpbench checkout, pip install '.[{extra}]')"
    return f"pip install '{package}'"


def qpsolvers_names() -> list[str]:
    """Every solver qpsolvers has an interface for, installed or not."""
    suffix = "_solve_problem"
    return sorted(name[: -len(suffix)] for name in dir(qpsolvers.solvers)
                  if name.endswith(suffix) and name != "solve_problem")


def generic_backend(solver: str, twin: type[Backend] | None = None) -> type[Backend]:
    """The backend class ``qpsolvers:solver``.

    With a native ``twin`` (the same solver's native backend) it pins the same settings
    and rejects the same unknown ones; qpsolvers hands settings to the solver as they are.
    """
    sparse = solver in qpsolvers.sparse_solvers
    forms = {"sparse", "condensed"} if solver in qpsolvers.dense_solvers else {"sparse"}
    capabilities = Capabilities(sparse=sparse, warm_primal=solver in WARM_START,
                                forms=frozenset(forms))
    attrs: dict[str, Any] = {
        "name": PREFIX + solver, "solver": solver,
        "package": INSTALL.get(solver, (solver, ""))[0],
        "extra": INSTALL.get(solver, ("", ""))[1], "capabilities": capabilities, "twin": twin,
        "pinned": {} if twin is None else {
            k: v for k, v in twin.pinned.items()
            if k != "verbose" and k not in twin.workspace_settings
        },
    }
    return type(f"Qpsolvers_{solver}", (QpsolversBackend,), attrs)


class QpsolversBackend(Backend):
    """One ``qpsolvers.solve_problem`` call per step, on freshly converted data."""

    name: ClassVar[str] = PREFIX
    solver: ClassVar[str] = ""
    package: ClassVar[str] = "qpsolvers"
    extra: ClassVar[str] = "all"
    capabilities: ClassVar[Capabilities] = Capabilities()
    twin: ClassVar[type[Backend] | None] = None

    @classmethod
    def version(cls) -> str:  # type: ignore[override]
        """The solver's distribution version, and qpsolvers'."""
        from importlib.metadata import PackageNotFoundError, version

        try:
            own = version(cls.package)
        except PackageNotFoundError:
            own = "unknown"
        return f"{own} (qpsolvers {qpsolvers.__version__})"

    @classmethod
    def settings_object(cls) -> Any:
        """The native twin's settings object; without a twin, none is known."""
        return None if cls.twin is None else cls.twin.settings_object()

    @classmethod
    def rejects(cls, settings: dict[str, Any]) -> str | None:
        """The twin's validation, then a one-variable QP through ``qpsolvers.solve_problem``.

        qpsolvers hands the settings to the solver's own call, which may take fewer than
        the solver's settings object has, or check them itself: whatever it raises is why.
        """
        if cls.twin is not None:
            reason = cls.twin.rejects(settings)
            if reason is not None:
                return reason
        P, q, G, _, h = tiny_qp()
        problem = qpsolvers.Problem(P if cls.capabilities.sparse else P.toarray(), q,
                                    G if cls.capabilities.sparse else G.toarray(), h)
        with captured_output(), warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                qpsolvers.solve_problem(problem, cls.solver, **cls._solver_kwargs(settings))
            except Exception as exc:  # the solver's judgement, whatever it raises
                return reason_of(exc)
        return None

    @classmethod
    def _solver_kwargs(cls, settings: dict[str, Any]) -> dict[str, Any]:
        """``settings`` as the solver takes them (enum members by name, as the twin has them)."""
        obj = cls.settings_object()
        return settings if obj is None else solver_values(settings, defaults_of(obj))

    def __post_init__(self) -> None:
        super().__post_init__()
        self._kwargs = self._solver_kwargs(self.solver_settings)
        dense = self.form == "condensed"
        if dense and self.solver in NEEDS_POSITIVE_DEFINITE:
            if not DenseParts(self.qp).positive_definite():
                raise Unsupported(f"{self.name} needs a positive definite P, and this "
                                  f"condensed QP's P is singular (variables without a "
                                  f"quadratic cost: LMPC's inputs and safe-set weights, "
                                  f"the safe form's linear slacks)")
        self._split = Split(self.qp, boxes=self.solver not in BOXES_AS_ROWS and not dense)
        self._initvals: np.ndarray | None = None

    def _convert(self) -> None:
        problem, self._up, self._lo = to_qpsolvers(self._split, self.qp)
        matrices = [problem.P, problem.G, problem.A]
        if not self.capabilities.sparse or self.form == "condensed":
            # C order: a Fortran-ordered P would be factorised in place by some wrappers
            # (pyqpmad), which then return wrong multipliers.
            matrices = [None if m is None else np.ascontiguousarray(m.toarray()) for m in matrices]
        P, G, A = matrices
        self._problem = qpsolvers.Problem(P, problem.q, G, problem.h, A, problem.b,
                                          problem.lb, problem.ub)
        self._initvals = None

    def _setup(self) -> None:
        """Nothing to time: ``solve_problem`` sets the solver up inside the solve."""

    def _update(self, update: QPUpdate) -> None:  # pragma: no cover - no hot mode
        raise NotImplementedError

    def _warm_start(self, hint: WarmStart) -> None:
        self._initvals = hint.x

    def _solve(self) -> SolveResult:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # qpsolvers' notes on conversions and initvals
            solution, ns = timed(qpsolvers.solve_problem, self._problem, self.solver,
                                 initvals=self._initvals, **self._kwargs)
        if not solution.found or solution.x is None:
            return SolveResult(Status.NOT_FOUND, None, None, -1, solve_ns=ns,
                               message=f"{self.solver}: no solution found")
        x = np.asarray(solution.x, dtype=float)
        return SolveResult(Status.SOLVED, x, self._duals(solution), -1, solve_ns=ns,
                           message="found")

    def _duals(self, solution: qpsolvers.Solution) -> np.ndarray | None:
        """Canonical row multipliers from qpsolvers' ``y``, ``z`` and ``z_box``."""
        split = self._split
        needed = [(solution.y, split.eq_rows.size), (solution.z, self._up.size + self._lo.size),
                  (solution.z_box, split.box_rows.size)]
        if any(v is None and size for v, size in needed):
            return None
        y = np.zeros(self.qp.m)
        if split.eq_rows.size:
            y[split.eq_rows] = solution.y
        if split.general_rows.size:
            z = np.asarray(solution.z)
            general = np.zeros(split.general_rows.size)
            general[self._up] += z[: self._up.size]
            general[self._lo] -= z[self._up.size :]
            y[split.general_rows] = general
        if split.box_rows.size:
            y[split.box_rows] = np.asarray(solution.z_box)[split.box_vars]
        return y

