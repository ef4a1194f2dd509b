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
included), returns no solution, or returns one that the harness's rules reject
(:mod:`qpbench.measure.acceptance`: each row, each variable and the gap against its own
scale); a solver that returns no duals is judged on its rows alone and its dual residual
is left empty (not credited). What a failed step applies is a stated choice
(:data:`ON_FAILURE`), as a deployed controller would have it: with ``answer`` (the
default) the solver's own answer is applied when its status is solved, inaccurate or
max_iter, the answer is finite and every input it plans holds its bound within
:func:`actuator_tolerance` (a deployed controller trusts its solver's iterate, and checks
what it sends the actuators against a standard of its own, not the solver's); anything
else, and every failed step with ``shifted``, applies the
shifted previous plan. Without a plan the case stops, unless the parameters know one to
start from (LMPC: the previous lap itself). The record says which was applied, and
consecutive failed solves are counted as a streak either way.
The controller times the backend call apart from its own work (a guarded backend times
it in its own process: :mod:`qpbench.solvers.guard`).
"""

from __future__ import annotations

import math
import time
from dataclasses import replace
from typing import Protocol

import numpy as np

from formulations.qp import QPUpdate, WarmStart
from formulations.receding import RecedingQP
from qpbench.errors import CaseStopped
from qpbench.measure.acceptance import FEASIBLE_STATUSES, failure_reason
from qpbench.measure.record import SolveRecord
from qpbench.measure.residuals import ResidualChecker, Residuals
from qpbench.solvers import SolveResult, Status
from qpbench.solvers.profiles import DEFAULT_ACCEPT

ON_FAILURE = ("answer", "shifted")
"""What a failed step applies: the answer if its inputs hold, else the shifted plan; or
always the shifted plan."""


def actuator_tolerance(tolerance: float) -> float:
    """How far past their bounds a failed step's planned inputs may be applied, as a share.

    With answers judged at ``tolerance``: the ``default`` profile's share
    (:data:`~qpbench.solvers.profiles.DEFAULT_ACCEPT`), or ``tolerance`` where looser; a
    tighter tolerance asks more of the solver, never of the actuators. Held to
    ``tolerance`` itself, an unconverged iterate at 1e-9 would be refused for inputs 1e-8
    past a bound that the default accepts, the step flown on the shifted plan, and a
    tolerance ladder would measure the fallback, not the solver (OSQP's paper-form LMPC at
    its 4000 iterations on every step: applied at 1e-1 to 1e-3, mostly shifted at 1e-6 and
    tighter, where the drone left the tube in lap 1 or 2).
    """
    return max(tolerance, DEFAULT_ACCEPT)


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
        """The share of its own scale by which a row or variable may be off."""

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
        recorder: Recorder | None = None, on_failure: str = "answer",
    ) -> None:
        if on_failure not in ON_FAILURE:
            raise ValueError(f"on_failure must be one of {', '.join(ON_FAILURE)}, "
                             f"got {on_failure!r}")
        self.on_failure = on_failure
        self.params = params
        self.recorder = recorder
        self.formulation = params.formulation
        self.backend = backend
        self.tolerance = backend.accept_tolerance if tolerance is None else tolerance
        """Relative residual within which the harness accepts a solution."""
        self._actuator_tol = actuator_tolerance(self.tolerance)
        self._hint_first = backend.takes_hint or recorder is not None
        """Whether the hint is made before each solve (else only for a failed one)."""
        self.checker = ResidualChecker(self.formulation.qp, self.formulation.step_cost)
        self._layout = self.formulation.qp.layout
        self._n, self._m = self.formulation.qp.n, self.formulation.qp.m
        self._n_shape, self._m_shape = (self._n,), (self._m,)
        self.records: list[SolveRecord] = []
        h = self.formulation.horizon
        self._x0 = slice(h.x.start, h.x.start + h.model.nx)
        self._u0 = slice(h.u.start, h.u.start + h.model.nu)
        self._inputs = InputBounds(h.u.slice, h.boxes.u_lo, h.boxes.u_hi, h.N)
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
            result = SolveResult.crashed(exc)
        t2 = time.perf_counter_ns()
        result = self._well_formed(result)
        res = None if result.x is None else self.checker(result.x, result.y)
        reason = failure_reason(result, res, self.tolerance, self._layout)
        applied = self._apply(result, res, reason, hint, x, advance)
        u = self._z[self._u0].copy()  # type: ignore[index]
        t3 = time.perf_counter_ns()
        # a guard process times the call itself; its round trip is the harness's own time
        call = t2 - t1 if result.call_ns is None else result.call_ns
        self.records.append(SolveRecord.of(self._step, result, res, reason, self._streak, call,
                                           t3 - t0 - call - result.form_ns, applied))
        self._step += 1
        return u

    def _apply(self, result: SolveResult, res: Residuals | None, reason: str,
               hint: WarmStart | None, x: np.ndarray, advance: int) -> str:
        """Take the answer or the shifted plan as the step's plan; say which (``applied``)."""
        if not reason:
            self._z, self._y, self._streak = result.x, result.y, 0
            return "answer"
        self._streak += 1
        if (self.on_failure == "answer" and result.status in FEASIBLE_STATUSES
                and res is not None and math.isfinite(res.row_violation)
                and self._inputs.hold(result.x, self._actuator_tol)):
            self._z, self._y = result.x, result.y
            return "answer"
        hint = self._hint(x, advance) if hint is None else hint
        if hint is None:
            raise CaseStopped(f"first solve failed ({reason}) with no plan to fall back on")
        self._z, self._y = hint.x, hint.y
        return "shifted"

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
        if ((x is None or _float_vector(x, self._n_shape))
                and (y is None or _float_vector(y, self._m_shape))):
            return result  # the per-step path
        return self._malformed(result)

    def _malformed(self, result: SolveResult) -> SolveResult:
        """An error result naming the first of the result's vectors that does not fit."""
        checks = (("x", result.x, self._n_shape), ("y", result.y, self._m_shape))
        name, v, shape = next(c for c in checks if c[1] is not None
                              and not _float_vector(c[1], c[2]))
        got = getattr(v, "shape", type(v).__name__)
        return replace(result, status=Status.ERROR, x=None, y=None, solver_time_s=None,
                       message=f"malformed {name}: {got}, expected ({shape[0]},) floats")


class InputBounds:
    """Whether a plan's inputs hold their bounds, each within ``tol`` of its size.

    An input beyond a bound ``b`` by more than ``tol * max(1, |b|)`` (the row rule of
    :mod:`qpbench.measure.acceptance` on the input rows) does not hold; nor does a NaN.
    """

    def __init__(self, inputs: slice, lo: np.ndarray, hi: np.ndarray, steps: int) -> None:
        self.inputs = inputs
        self.lo, self.hi = np.tile(lo, steps), np.tile(hi, steps)
        self.lo_scale = np.maximum(1.0, np.abs(self.lo))
        self.hi_scale = np.maximum(1.0, np.abs(self.hi))

    def hold(self, z: np.ndarray | None, tol: float) -> bool:
        """Whether the inputs of plan ``z`` hold their bounds within ``tol``."""
        if z is None:
            return False
        u = z[self.inputs]
        return bool(np.all((u - self.hi) <= tol * self.hi_scale)
                    and np.all((self.lo - u) <= tol * self.lo_scale))


_FLOAT64 = np.dtype(np.float64)


def _float_vector(v: object, shape: tuple[int]) -> bool:
    """Whether ``v`` is a float64 NumPy vector of ``shape`` (a subclass does not count)."""
    return type(v) is np.ndarray and v.shape == shape and v.dtype == _FLOAT64
