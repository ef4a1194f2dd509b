"""Cases (controller x solver x mode x profile x constraints, on one track) and their runs.

An LQR case flies one lap. An MPC case flies one lap with its backend. An LMPC case
starts from the LQR lap as its safe set and flies ``laps`` laps, each from rest at the
origin, each lap's closed-loop trajectory (with its extension past the finish line)
becoming the next lap's safe set. Failures inside a case become its recorded status;
they never stop the other cases.
"""

from __future__ import annotations

import contextlib
import json
import logging
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from qpbench.control.mpc import MPCParameters
from qpbench.control.receding import SOLVE_FIELDS, RecedingController
from qpbench.control.safe_set import LMPCParameters, SafeSet
from qpbench.control.scenario import ConstraintForm, World
from qpbench.errors import CaseStopped, QPBenchError, Unsupported
from qpbench.measure.stats import GEOMEAN_SHIFT_MS, collector_paused, summary
from qpbench.measure.trace import TraceRecorder
from qpbench.solvers import backend_class, make_backend
from qpbench.solvers.guard import SOLVE_LIMIT_S, GuardedBackend
from qpbench.world.drone import DT, INPUT_BOUND
from qpbench.world.sim import LapLimits, LapResult, fly_lap

log = logging.getLogger(__name__)

CONTROLLERS = ("lqr", "mpc", "lmpc")
LAPS = 30


@dataclass(frozen=True)
class Case:
    """One combination to run."""

    controller: str
    solver: str | None
    mode: str | None
    profile: str | None
    track: str
    constraints: str | None

    @property
    def id(self) -> str:
        """A short unique name, used as a key in the tables."""
        parts = [self.controller, self.solver, self.mode, self.profile, self.constraints]
        return "/".join(p for p in parts if p)


@dataclass(frozen=True)
class RunOptions:
    """Experiment-wide settings."""

    laps: int = LAPS
    settings: dict[str, dict[str, Any]] = field(default_factory=dict)
    """Per-solver settings (``--set osqp.max_iter=20000``)."""
    limits: LapLimits = LapLimits()
    """When an unfinished lap is ended as failed."""
    budget_ms: float | None = None
    """A real-time budget per backend call; the results count the calls over it."""
    record: bool = False
    """Record the case's QP sequence (:class:`qpbench.measure.trace.TraceRecorder`)."""
    solve_limit_s: float = SOLVE_LIMIT_S
    """How long a worker waits for one solve before it counts as hung (:mod:`.isolation`)."""
    guarded: bool = False
    """Run each solve in a guard process that stops it after ``solve_limit_s``."""


def plan_cases(
    controllers: list[str], solvers: list[str], modes: list[str], profiles: list[str],
    constraints: list[str], track: str,
) -> list[Case]:
    """Every case the options ask for; LQR once, the others per solver setting."""
    cases = []
    for controller in controllers:
        if controller == "lqr":
            cases.append(Case("lqr", None, None, None, track, None))
            continue
        for form in constraints:
            for solver in solvers:
                for mode in modes:
                    cases.extend(
                        Case(controller, solver, mode, profile, track, form)
                        for profile in profiles
                    )
    return cases


@dataclass
class CaseRun:
    """What a finished case leaves: its results entry, solve rows and lap traces."""

    entry: dict[str, Any]
    rows: list[tuple]
    traces: dict[str, np.ndarray]
    recorder: TraceRecorder | None = None
    """The QP sequence, when the options asked to record it."""


Lap = tuple[LapResult, list[tuple]]
"""One lap's result and its solve records."""


@dataclass
class CaseOutcome:
    """How a case ended, before its results are collected."""

    laps: list[Lap]
    status: str
    error: str | None
    recorder: TraceRecorder | None = None
    unfinished: list[tuple] = field(default_factory=list)
    """Solve records of the lap the case was flying when it ended (a crash, a timeout)."""
    guarded: str | None = None
    """Why the case was flown again with its solves in a guard process, if it was."""


ROW_CHUNK = 100
"""Steps between two hand-overs of an unfinished lap's solve records (:func:`fly_case`)."""


@dataclass
class Watch:
    """What a worker process tells its parent while a lap is in flight."""

    on_rows: Callable[[list[tuple]], None]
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


def _flown(controller: RecedingController,
           watch: Watch | None) -> RecedingController | _Streaming:
    """The controller a lap flies: streamed when someone watches, else as it is."""
    return controller if watch is None else _Streaming(controller, watch)


def run_case(
    world: World, case: Case, options: RunOptions,
    on_lap: Callable[[Case, LapResult, int], None] | None = None,
) -> CaseRun:
    """Run one case to its end in this process, whatever happens inside it."""
    def progress(lap: Lap, number: int) -> None:
        if on_lap is not None:
            on_lap(case, lap[0], number)

    return collect(case, fly_case(world, case, options, progress), options)


def fly_case(
    world: World, case: Case, options: RunOptions, on_lap: Callable[[Lap, int], None],
    watch: Watch | None = None,
) -> CaseOutcome:
    """Fly a case's laps, handing each to ``on_lap`` as it finishes; never raises.

    ``watch`` hears of every step and receives the solve records of the lap in flight
    every :data:`ROW_CHUNK` steps (a worker process sends them home, so a timeout does
    not lose them).
    """
    laps: list[Lap] = []
    recorders: list[TraceRecorder] = []
    flying: list[RecedingController | _Streaming] = []
    status, error = "ok", None
    try:
        for lap in _fly(world, case, options, recorders, flying, watch):
            laps.append(lap)
            on_lap(lap, len(laps))
            if not lap[0].completed:
                status, error = "failed", f"lap {len(laps)}: {lap[0].reason}"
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
    in_flight = len(flying) > len(laps)  # a controller whose lap was never handed over
    unfinished = list(flying[-1].records) if in_flight else []
    return CaseOutcome(laps, status, error, recorders[0] if recorders else None, unfinished)


def collect(case: Case, outcome: CaseOutcome, options: RunOptions) -> CaseRun:
    """The results entry, solve rows and lap traces of a case's outcome."""
    run = _collect(case, outcome.laps, outcome.status, outcome.error, options.budget_ms,
                   outcome.unfinished)
    run.entry["settings"] = case_settings(case, options)
    run.entry["guarded"] = outcome.guarded
    run.recorder = outcome.recorder
    return run


def case_settings(case: Case, options: RunOptions) -> dict[str, Any] | None:
    """The solver settings a case ran with (pinned, profile, user), or None without a solver."""
    if not case.solver:
        return None
    try:
        cls = backend_class(case.solver)
    except QPBenchError:
        return None  # not installed or unknown: the case's status says so
    settings = cls.effective_settings(case.profile or "default",
                                      options.settings.get(case.solver, {}))
    return json.loads(json.dumps(settings, default=str))  # plain JSON values, whatever was set


def _fly(  # type: ignore[no-untyped-def]
    world: World, case: Case, options: RunOptions, recorders: list[TraceRecorder],
    flying: list[RecedingController | _Streaming], watch: Watch | None,
):
    """Yield (lap result, solve records) for each lap of the case.

    Each lap's controller is appended to ``flying`` before the lap starts.
    """
    if case.controller == "lqr":
        yield world.lqr_lap, []
        return
    form = ConstraintForm.named(case.constraints or "safe")
    formulation = world.mpc(form) if case.controller == "mpc" else world.lmpc(form)
    native = make_backend(
        case.solver or "", formulation.qp, mode=case.mode or "hot",
        profile=case.profile or "default", settings=options.settings.get(case.solver or "", {}),
    )
    backend = GuardedBackend(native, options.solve_limit_s) if options.guarded else native
    recorder = TraceRecorder(formulation.qp) if options.record else None
    if recorder is not None:
        recorders.append(recorder)

    def fly(controller: RecedingController, extra_steps: int = 0) -> LapResult:
        """Fly a controller's lap, with no garbage collection inside a timed call."""
        flying.append(_flown(controller, watch))
        with collector_paused():
            return fly_lap(world.model, world.waypoints, flying[-1], extra_steps=extra_steps,
                           limits=options.limits)

    with contextlib.closing(backend):  # a guard's process ends with the case
        if case.controller == "mpc":
            params = MPCParameters(formulation, world.waypoints, margin=form.margin)  # type: ignore[arg-type]
            controller = RecedingController(params, backend, recorder=recorder)
            yield fly(controller), controller.records
            return
        previous = world.lqr_lap
        for _ in range(options.laps):
            safe_set = SafeSet.from_lap(previous.log.x, previous.log.u, previous.steps,
                                        world.waypoints, margin=form.margin)
            controller = RecedingController(LMPCParameters(formulation, safe_set), backend,  # type: ignore[arg-type]
                                            recorder=recorder)
            previous = fly(controller, world.K + world.N)
            yield previous, controller.records


_COL = {name: i for i, name in enumerate(SOLVE_FIELDS)}


def failure_kind(reason: str) -> str:
    """The reason of a failed solve without its numbers, for counting."""
    return reason.split(" (")[0].split(":")[0]


def _lap_entry(number: int, lap: LapResult, records: list[tuple]) -> dict[str, Any]:
    in_lap = [r for r in records if r[_COL["step"]] < lap.steps]
    failed = [r for r in in_lap if not r[_COL["ok"]]]
    kinds: dict[str, int] = {}
    for r in failed:
        kind = failure_kind(r[_COL["reason"]])
        kinds[kind] = kinds.get(kind, 0) + 1
    u = lap.log.u[: lap.steps]
    over_u = np.maximum(np.abs(u) - INPUT_BOUND, 0.0).max(initial=0.0)
    return {
        "lap": number,
        "completed": lap.completed,
        "lap_time_s": round(lap.lap_time_s, 10),
        "steps": lap.steps,
        "max_track_violation_m": lap.max_excursion_m,
        "max_lateral_violation_m": lap.max_lateral_m,
        "max_vertical_violation_m": lap.max_vertical_m,
        "time_outside_s": lap.time_outside_s,
        "steps_outside": lap.steps_outside,
        "max_input_violation": float(over_u),
        "solves": len(in_lap),
        "solver_failures": len(failed),
        "solves_outside_tolerance": sum(1 for r in failed
                                        if r[_COL["reason"]].startswith("residuals")),
        "failures_by_reason": kinds,
        "max_failure_streak": max((r[_COL["streak"]] for r in in_lap), default=0),
        "reason": lap.reason,
    }


def _collect(
    case: Case, laps: list[tuple[LapResult, list[tuple]]], status: str, error: str | None,
    budget_ms: float | None = None, unfinished: list[tuple] | None = None,
) -> CaseRun:
    entries: list[dict[str, Any]] = []
    rows: list[tuple] = []
    traces: dict[str, np.ndarray] = {}
    head = (case.id, case.controller, case.solver, case.mode, case.profile, case.constraints)
    for number, (lap, records) in enumerate(laps, start=1):
        entries.append(_lap_entry(number, lap, records))
        rows.extend((*head, number, *r) for r in records)
        n = lap.steps + 1
        for name in ("s", "e_l", "e_n"):
            traces[f"{case.id}/lap{number}/{name}"] = getattr(lap.log, name)[:n]
        traces[f"{case.id}/lap{number}/speed"] = lap.log.speed[: lap.steps]
        traces[f"{case.id}/lap{number}/position"] = lap.log.x[:n][:, [0, 4, 8]]
    if unfinished:  # the lap in flight when the case ended: its solves count too
        rows.extend((*head, len(laps) + 1, *r) for r in unfinished)
    entry = {**asdict(case), "id": case.id, "status": status, "error": error, "laps": entries,
             "unfinished_lap_solves": len(unfinished or ()),
             "solves": solve_summary(rows, budget_ms)}
    return CaseRun(entry, rows, traces)


def solve_summary(rows: list[tuple], budget_ms: float | None = None) -> dict[str, Any]:
    """The statistics of a case's solve rows (results' ``solves``)."""
    offset = 7  # the case columns and the lap number come first
    col = {name: offset + i for i, name in enumerate(SOLVE_FIELDS)}

    def values(name: str, scale: float = 1.0) -> np.ndarray:
        return np.array([r[col[name]] for r in rows], dtype=float) * scale

    call_ms = values("call_ns", 1e-6)
    iterations = values("iterations")
    iterations[iterations < 0] = np.nan  # the solver did not say
    found = np.isfinite(values("primal_residual"))
    ok = int(sum(1 for r in rows if r[col["ok"]]))
    shift = GEOMEAN_SHIFT_MS
    return {
        "count": len(rows),
        "failed": len(rows) - ok,
        "success_rate": ok / len(rows) if rows else None,
        "no_duals": int(np.sum(found & ~np.isfinite(values("dual_residual")))),
        "deadline_ms": DT * 1e3,
        "deadline_misses": int(np.sum(call_ms > DT * 1e3)),
        "budget_ms": budget_ms,
        "budget_misses": None if budget_ms is None else int(np.sum(call_ms > budget_ms)),
        "solve_ms": summary(values("solve_ns", 1e-6), shift),
        "call_ms": summary(call_ms, shift),
        "setup_ms": summary(values("setup_ns", 1e-6)),
        "update_ms": summary(values("update_ns", 1e-6)),
        "overhead_ms": summary(values("overhead_ns", 1e-6)),
        "iterations": summary(iterations),
        "primal_residual": summary(values("primal_residual")),
        "dual_residual": summary(values("dual_residual")),
        "duality_gap": summary(values("duality_gap")),
    }
