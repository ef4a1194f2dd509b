"""Flying a case: its laps, each handed on as it finishes, whatever happens inside it.

An LQR case flies one lap. An MPC case flies one lap with its backend. An LMPC case
starts from the LQR lap as its safe set and flies ``laps`` laps, each from rest at the
origin, each lap's closed-loop trajectory (with its extension past the finish line)
becoming the next lap's safe set. Failures inside a case become its recorded status;
they never stop the other cases.
"""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np

from formulations.qp import SparseQP
from qpbench.control.receding import RecedingController, Solver, StepParameters
from qpbench.control.scenario import ConstraintForm, World
from qpbench.errors import CaseStopped, QPBenchError, Unsupported
from qpbench.measure.record import SolveRecord
from qpbench.measure.stats import collector_paused
from qpbench.measure.trace import TraceRecorder
from qpbench.run.cases import Case, RunOptions
from qpbench.run.summary import CaseClock, CaseOutcome, CaseRun, Lap, collect
from qpbench.solvers import make_backend
from qpbench.solvers.forms import build_form, with_form
from qpbench.solvers.guard import GuardedBackend
from qpbench.world.sim import LapResult, fly_lap

log = logging.getLogger(__name__)

ROW_CHUNK = 100
"""Steps between two hand-overs of an unfinished lap's solve records (:func:`fly_case`)."""


@dataclass
class Watch:
    """What a worker process tells its parent while a lap is in flight."""

    on_rows: Callable[[list[SolveRecord]], None]
    """Receives the new solve records every :data:`ROW_CHUNK` steps."""
    on_step: Callable[[], None]
    """Called after every step (a heartbeat: a solve that never returns stops it)."""


class _Streaming:
    """A controller that reports each step and its new solve records every :data:`ROW_CHUNK`.

    The hand-over happens between steps, outside the controller's timed spans, so a case
    that dies mid-lap still leaves the solves it made (``on_rows`` sends them home).
    """

    def __init__(self, controller: RecedingController, watch: Watch) -> None:
        self.controller, self.watch, self.sent = controller, watch, 0
        self.records = controller.records  # the same list, read every step

    def reset(self) -> None:
        self.controller.reset()

    def control(self, x: np.ndarray) -> np.ndarray:
        u = self.controller.control(x)
        self.watch.on_step()
        if len(self.records) - self.sent >= ROW_CHUNK:
            self.watch.on_rows(self.records[self.sent:])
            self.sent = len(self.records)
        return u


def run_case(
    world: World, case: Case, options: RunOptions,
    on_lap: Callable[[Case, LapResult, int], None] | None = None,
) -> CaseRun:
    """Run one case to its end in this process, whatever happens inside it."""
    def progress(lap: Lap, number: int) -> None:
        if on_lap is not None:
            on_lap(case, lap[0], number)

    clock = CaseClock()
    outcome = fly_case(world, case, options, progress)
    outcome.clock = clock
    return collect(case, outcome, options)


def fly_case(
    world: World, case: Case, options: RunOptions, on_lap: Callable[[Lap, int], None],
    watch: Watch | None = None,
) -> CaseOutcome:
    """Fly a case's laps, handing each to ``on_lap`` as it finishes; never raises.

    ``watch`` hears of every step and receives the solve records of the lap in flight
    every :data:`ROW_CHUNK` steps (a worker process sends them home, so a timeout does
    not lose them).
    """
    flight = _Flight(world, case, options, watch)
    laps: list[Lap] = []
    status, error = "ok", None
    try:
        for lap in flight.laps():
            laps.append(lap)
            on_lap(lap, len(laps))
            if not lap[0].completed:
                status, error = "failed", f"lap {len(laps)}: {_why(world, case, lap[0].reason)}"
                break
    except CaseStopped as exc:
        status, error = "failed", f"lap {len(laps) + 1}: {exc}"
    except Unsupported as exc:
        status, error = "unsupported", str(exc)
    except QPBenchError as exc:
        status, error = "failed", str(exc)
    except Exception as exc:  # the harness boundary: a crash becomes a result
        log.exception("case %s crashed", case.id)
        status, error = "crashed", f"{type(exc).__name__}: {exc}"
    return CaseOutcome(laps, status, error, flight.recorder, flight.unfinished(len(laps)))


def _why(world: World, case: Case, reason: str) -> str:
    """Why a lap did not finish, with what to try where MPC stalled.

    MPC's target leads the drone along the centreline by a distance tuned to the track, as
    the authors tuned theirs: past a U-turn tighter than the paper's it pulls the drone
    into the wall, where it stops (30 m stalled on U-turns of radius 7.6 m; 20 m flew).
    """
    if case.controller != "mpc" or not reason.startswith("stalled"):
        return reason
    return (f"{reason}; MPC's target leads the drone by {world.mpc_lead:g} m along the "
            "centreline (--mpc-lead), which a track with tighter U-turns than the paper's "
            "may need shorter")


class _Flight:
    """One case's laps in flight: its backend, its recorder and the controllers flown."""

    def __init__(self, world: World, case: Case, options: RunOptions,
                 watch: Watch | None) -> None:
        self.world, self.case, self.options, self.watch = world, case, options, watch
        self.recorder: TraceRecorder | None = None
        self.flying: list[RecedingController | _Streaming] = []
        """Each lap's controller, appended before its lap starts."""

    def unfinished(self, handed_over: int) -> list[SolveRecord]:
        """The solve records of a lap that started but was never handed over."""
        return list(self.flying[-1].records) if len(self.flying) > handed_over else []

    def laps(self) -> Iterator[Lap]:
        """Yield (lap result, solve records) for each lap of the case."""
        world, case = self.world, self.case
        if case.controller == "lqr":
            yield world.lqr_lap, []
            return
        form = ConstraintForm.named(case.constraints or "safe")
        if case.controller == "mpc":
            mpc = world.mpc(form)
            with self._backend(mpc.qp, mpc.step_cost) as backend:
                target = world.mpc_parameters(mpc, form)
                yield self._lap(self._controller(target, backend))
            return
        lmpc = world.lmpc(form, case.safe_set_laps)
        history = world.safe_set_history(lmpc, form, case.safe_set_laps,
                                         self.options.safe_set_from)
        with self._backend(lmpc.qp, lmpc.step_cost) as backend:
            previous = world.lqr_lap
            for _ in range(self.options.laps):
                params = history.next(previous)
                controller = self._controller(params, backend)
                lap = self._lap(controller, world.K + world.N)
                yield lap
                previous = lap[0]

    def _controller(self, params: StepParameters, backend: Solver) -> RecedingController:
        """A lap's controller, with the case's recorder and the options' choice on failure.

        A lap past the options' ``record_laps`` is flown without the recorder.
        """
        limit = self.options.record_laps
        recording = limit is None or len(self.flying) < limit
        return RecedingController(params, backend,
                                  recorder=self.recorder if recording else None,
                                  on_failure=self.options.on_failure)

    @contextlib.contextmanager
    def _backend(self, qp: SparseQP, step_cost: float | None) -> Iterator[Solver]:
        """The case's backend (in a guard process if asked), closed when the case ends.

        The backend is set up on the case's form of ``qp`` and sees the sparse problem
        through it (:mod:`qpbench.solvers.forms`). ``step_cost`` is the formulation's, kept
        with a recorded trace for its replay.
        """
        case, options = self.case, self.options
        form = build_form(case.form or "sparse", qp)
        native = make_backend(
            case.solver or "", form.qp, mode=case.mode or "hot",
            profile=case.profile or "default",
            settings=options.settings.get(case.solver or "", {}), form=form.name,
        )
        guarded = GuardedBackend(native, options.solve_limit_s) if options.guarded else native
        backend = with_form(guarded, form)
        if options.record:
            self.recorder = TraceRecorder(qp, step_cost)
        with contextlib.closing(backend):  # a guard's process ends with the case
            yield backend

    def _lap(self, controller: RecedingController, extra_steps: int = 0) -> Lap:
        """Fly a controller's lap, with no garbage collection inside a timed call."""
        flown = controller if self.watch is None else _Streaming(controller, self.watch)
        self.flying.append(flown)
        with collector_paused():
            lap = fly_lap(self.world.model, self.world.waypoints, flown,
                          extra_steps=extra_steps, limits=self.options.limits,
                          plant=self.world.plant)
        return lap, controller.records
