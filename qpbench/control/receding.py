"""One receding-horizon controller for MPC and LMPC.

Each step the controller asks its :class:`StepParameters` (MPC's target and tube, or
LMPC's safe set and tube) to write the step's values into the formulation's QP, shifts
the previous solution into a warm-start hint, lets the backend solve, checks the solution
itself, and applies the first input.

The hint is made before the solve when something takes it: a backend that warm-starts
(``takes_hint``) or a recorder. Otherwise it is made only when a solve fails, from the
same previous solution, since then it is the plan the step applies; a backend that
ignores hints costs no shift on the steps it solves.

A solve fails when the backend raises, reports a status other than solved (a time limit
included), returns no solution, or returns one whose relative residuals are outside the
profile's tolerance; a solver that returns no duals is judged on its primal residual and
its dual residual is left empty (not credited). A failed step is recorded with its reason
and applies the shifted previous plan; without one the case stops, unless the parameters
know a plan to start from (LMPC: the previous lap itself). Consecutive failures are
counted as a streak. The controller times the backend call apart from its own work (a
guarded backend times it in its own process: :mod:`qpbench.solvers.guard`).
"""

from __future__ import annotations

import time
from typing import Protocol

import numpy as np

from formulations.qp import QPUpdate, WarmStart
from formulations.receding import RecedingQP
from qpbench.errors import CaseStopped
from qpbench.measure.residuals import ResidualChecker, Residuals
from qpbench.solvers import SolveResult, Status

SOLVE_FIELDS = (
    "step", "status", "ok", "reason", "streak", "iterations", "setup_ns", "update_ns",
    "solve_ns", "call_ns", "overhead_ns", "solver_time_s", "objective", "primal_residual",
    "dual_residual", "duality_gap", "primal_residual_rel", "dual_residual_rel",
    "duality_gap_rel",
)
"""Columns of the per-solve record; the last seven are the fields of :class:`Residuals`."""


class StepParameters(Protocol):
    """What differs between MPC and LMPC: the per-step values of their QPs."""

    @property
    def formulation(self) -> RecedingQP:
        """The formulation whose QP the parameters write."""

    def reset(self) -> None:
        """Prepare for a lap from rest at the origin."""

    def write(self, x: np.ndarray, previous: np.ndarray | None) -> tuple[QPUpdate, int]:
        """Write this step's values; return the update and how far the safe set moved.

        ``previous`` is the solution applied at the last step (None before the first).
        """

    def initial_plan(self) -> np.ndarray | None:
        """A known solution to start from before any solve succeeded, if there is one."""


class Solver(Protocol):
    """What the controller asks of a backend (:class:`Backend`, or one in a guard process)."""

    @property
    def accept_tolerance(self) -> float:
        """The relative residual within which a solution is accepted."""

    @property
    def takes_hint(self) -> bool:
        """Whether :meth:`solve` starts from the hint it is given."""

    def solve(self, update: QPUpdate, hint: WarmStart | None) -> SolveResult:
        """Solve the step's QP, whose values the formulation has written."""


class Recorder(Protocol):
    """Keeps the QP sequence (:class:`qpbench.measure.trace.TraceRecorder`)."""

    def record(self, update: QPUpdate, hint: WarmStart | None) -> None:
        """Keep one step's update and hint."""


class RecedingController:
    """Solve, check and apply the first input, one QP per step."""

    def __init__(
        self, params: StepParameters, backend: Solver, tolerance: float | None = None,
        recorder: Recorder | None = None,
    ) -> None:
        self.params = params
        self.recorder = recorder
        self.formulation = params.formulation
        self.backend = backend
        self.tolerance = backend.accept_tolerance if tolerance is None else tolerance
        """Relative residual within which the harness accepts a solution."""
        self._hint_first = backend.takes_hint or recorder is not None
        """Whether the hint is made before each solve (else only for a failed one)."""
        self.checker = ResidualChecker(self.formulation.qp)
        self._n, self._m = self.formulation.qp.n, self.formulation.qp.m
        self._n_shape, self._m_shape = (self._n,), (self._m,)
        self.records: list[tuple] = []
        h = self.formulation.horizon
        self._x0 = slice(h.x.start, h.x.start + h.model.nx)
        self._u0 = slice(h.u.start, h.u.start + h.model.nu)
        self.reset()

    def reset(self) -> None:
        """Forget the previous plan (a lap starts from rest)."""
        self.params.reset()
        self._z: np.ndarray | None = None
        self._y: np.ndarray | None = None
        self._step = 0
        self._streak = 0

    @property
    def plan(self) -> np.ndarray | None:
        """The states of the plan applied at the last step, (N+1, nx)."""
        return None if self._z is None else self.formulation.states(self._z)

    def control(self, x: np.ndarray) -> np.ndarray:
        """Solve this step's QP and return its first input."""
        t0 = time.perf_counter_ns()
        update, advance = self.params.write(x, self._z)
        hint = self._hint(x, advance) if self._hint_first else None
        if self.recorder is not None:
            self.recorder.record(update, hint)
        t1 = time.perf_counter_ns()
        try:
            result = self.backend.solve(update, hint)
        except MemoryError:
            raise  # the process is in trouble: the case ends as crashed
        except Exception as exc:  # a backend crash is one failed step, recorded as such
            message = f"{type(exc).__name__}: {exc}"
            result = SolveResult(Status.ERROR, None, None, 0, message=message)
        t2 = time.perf_counter_ns()
        result = self._well_formed(result)
        res = None if result.x is None else self.checker(result.x, result.y)
        reason = failure_reason(result, res, self.tolerance)
        if not reason:
            self._z, self._y, self._streak = result.x, result.y, 0
        else:
            if hint is None:
                hint = self._hint(x, advance)
            if hint is None:
                raise CaseStopped(f"first solve failed ({reason}) with no plan to fall back on")
            self._z, self._y, self._streak = hint.x, hint.y, self._streak + 1
        u = self._z[self._u0].copy()  # type: ignore[index]
        t3 = time.perf_counter_ns()
        # a guard process times the call itself; its round trip is the harness's own time
        call = t2 - t1 if result.call_ns is None else result.call_ns
        self.records.append(
            _record(self._step, result, res, reason, self._streak, call, t3 - t0 - call)
        )
        self._step += 1
        return u

    def _hint(self, x: np.ndarray, advance: int) -> WarmStart | None:
        """The step's hint: the last solution shifted, else the parameters' first plan."""
        if self._z is not None:
            return self.formulation.warm_start(self._z, self._y, advance, x)
        first = self.params.initial_plan()
        if first is None:
            return None
        first[self._x0] = x
        return WarmStart(first)

    def _well_formed(self, result: SolveResult) -> SolveResult:
        """The result, or an error result when its vectors have the wrong shape or type."""
        x, y = result.x, result.y
        if ((x is None or (type(x) is np.ndarray and x.shape == self._n_shape
                           and x.dtype is _FLOAT64))
                and (y is None or (type(y) is np.ndarray and y.shape == self._m_shape
                                   and y.dtype is _FLOAT64))):
            return result  # the per-step path, without a call per vector
        for name, size in (("x", self._n), ("y", self._m)):
            v = getattr(result, name)
            if not _fits(v, size):
                got = getattr(v, "shape", type(v).__name__)
                return SolveResult(Status.ERROR, None, None, result.iterations,
                                   result.setup_ns, result.update_ns, result.solve_ns,
                                   message=f"malformed {name}: {got}, expected ({size},) floats",
                                   call_ns=result.call_ns)
        return result


_FLOAT64 = np.dtype(np.float64)


def _fits(v: object, size: int) -> bool:
    """Whether ``v`` is None or a float64 vector of ``size`` entries."""
    return v is None or (type(v) is np.ndarray and v.shape == (size,) and v.dtype == _FLOAT64)


_EXPLAINED = (Status.ERROR, Status.TIME_LIMIT)
"""Failed statuses whose reason carries the backend's message (what broke, which limit)."""


def failure_reason(result: SolveResult, res: Residuals | None, tol: float) -> str:
    """Why a solution cannot be applied, or "" when it can (the harness's one rule).

    The status must be solved and the relative primal and dual residuals within ``tol``;
    a solver that returns no duals is judged on its primal residual alone.
    """
    if result.status is not Status.SOLVED:
        detail = f": {result.message}" if result.status in _EXPLAINED and result.message else ""
        return f"status {result.status.value}{detail}"
    if res is None:
        return "no solution returned"
    if res.primal_rel <= tol and (result.y is None or res.dual_rel <= tol):
        return ""
    return f"residuals outside {tol:g} (primal {res.primal_rel:.1e}, dual {res.dual_rel:.1e})"


_NO_ACCURACY = (float("nan"),) * len(Residuals._fields)


def _record(
    step: int, r: SolveResult, res: Residuals | None, reason: str, streak: int, call_ns: int,
    overhead_ns: int,
) -> tuple:
    """One row of :data:`SOLVE_FIELDS`, which ends with the fields of :class:`Residuals`."""
    solver_time = _NO_ACCURACY[0] if r.solver_time_s is None else r.solver_time_s
    # the member's own value attribute: ``.value`` is a property and hashing an Enum is a
    # Python-level call, each a few hundred ns here
    return (step, r.status._value_, not reason, reason, streak, r.iterations,
            r.setup_ns, r.update_ns, r.solve_ns, call_ns, overhead_ns, solver_time,
            ) + (_NO_ACCURACY if res is None else res)
