"""What a flown case leaves: its results entry, its ``solves.csv`` rows and its lap traces.

Every figure here is read from the solve records by field name
(:class:`~qpbench.measure.record.SolveRecord`); ``solves.csv`` is the case's columns, the
lap number and the record's fields, in that order (:data:`SOLVES_COLUMNS`).
"""

from __future__ import annotations

import os
import time
from collections import Counter
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from qpbench.control.scenario import ConstraintForm
from qpbench.measure.acceptance import failure_kind, outside_tolerance
from qpbench.measure.record import SOLVE_FIELDS, SolveRecord
from qpbench.measure.stats import GEOMEAN_SHIFT_MS, summary
from qpbench.measure.trace import TraceRecorder
from qpbench.run.cases import CASE_COLUMNS, Case, InputRange, RunOptions, case_settings
from qpbench.world.drone import DT, INPUT_BOUND, POSITION, S, U
from qpbench.world.sim import LapResult

SOLVES_COLUMNS = (*CASE_COLUMNS, "lap", *SOLVE_FIELDS)
"""The header of ``solves.csv``."""

Lap = tuple[LapResult, list[SolveRecord]]
"""One lap's result and its solve records."""


@dataclass
class CaseRun:
    """What a finished case leaves: its results entry, solve rows and lap traces."""

    entry: dict[str, Any]
    rows: list[tuple]
    """Rows of :data:`SOLVES_COLUMNS`."""
    traces: dict[str, np.ndarray]
    recorder: TraceRecorder | None = None
    """The QP sequence, when the options asked to record it."""


def case_run(
    case: Case, laps: list[Lap], status: str, error: str | None,
    budget_ms: float | None = None, unfinished: Sequence[SolveRecord] = (),
    input_bounds: InputRange | None = None,
) -> CaseRun:
    """The results entry, rows and traces of a case's laps (and of the lap in flight)."""
    rows: list[tuple] = []
    traces: dict[str, np.ndarray] = {}
    records: list[SolveRecord] = []
    for number, (lap, lap_records) in enumerate(laps, start=1):
        rows.extend((*case.columns, number, *r) for r in lap_records)
        records.extend(lap_records)
        traces.update(lap_traces(f"{case.id}/lap{number}", lap))
    # the lap in flight when the case ended: its solves count too
    rows.extend((*case.columns, len(laps) + 1, *r) for r in unfinished)
    records.extend(unfinished)
    entry = {**asdict(case), "id": case.id, "status": status, "error": error,
             "laps": [lap_entry(n, lap, recs, input_bounds)
                      for n, (lap, recs) in enumerate(laps, start=1)],
             "unfinished_lap_solves": len(unfinished),
             "solves": solve_summary(records, budget_ms)}
    return CaseRun(entry, rows, traces)


def lap_traces(prefix: str, lap: LapResult) -> dict[str, np.ndarray]:
    """A lap's track coordinates, speed and positions, for ``laps.npz``."""
    n = lap.steps + 1
    traces = {f"{prefix}/{name}": getattr(lap.log, name)[:n] for name in ("s", "e_l", "e_n")}
    traces[f"{prefix}/speed"] = lap.log.speed[: lap.steps]
    traces[f"{prefix}/position"] = lap.log.x[:n][:, POSITION]
    return traces


def lap_entry(number: int, lap: LapResult, records: Sequence[SolveRecord],
              input_bounds: InputRange | None = None) -> dict[str, Any]:
    """A lap's results entry; its solve counts cover the steps before the finish line.

    Its inputs are judged against ``input_bounds`` (the paper's ``|u| <= (15, 5, 20)``
    when None), each input's excess relative to its larger bound; its attitude and thrust
    are what the vehicle flew (:func:`attitude_entry`).
    """
    in_lap = [r for r in records if r.step < lap.steps]
    failed = [r for r in in_lap if not r.ok]
    u = lap.log.u[: lap.steps]
    lo, hi = (-INPUT_BOUND, INPUT_BOUND) if input_bounds is None else map(np.asarray,
                                                                         input_bounds)
    over = np.maximum(np.maximum(u - hi, lo - u), 0.0)
    scale = np.maximum(np.abs(lo), np.abs(hi))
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
        "max_input_violation": float(over.max(initial=0.0)),
        "max_input_violation_rel": float((over / scale).max(initial=0.0)),
        **attitude_entry(lap),
        "solves": len(in_lap),
        "solver_failures": len(failed),
        "solves_outside_tolerance": sum(1 for r in failed if outside_tolerance(r.reason)),
        "failures_by_reason": dict(Counter(failure_kind(r.reason) for r in failed)),
        "failed_answers_applied": sum(1 for r in failed if r.applied == "answer"),
        "max_failure_streak": max((r.streak for r in in_lap), default=0),
        "reason": lap.reason,
    }


def attitude_entry(lap: LapResult) -> dict[str, float]:
    """The largest tilt (pitch or roll) and tilt rate, and the least and most thrust, flown.

    Over the lap's states up to its finish and the inputs applied before it.
    """
    x, u = lap.log.x[: lap.steps + 1], lap.log.u[: lap.steps]
    thrust = u[:, U.THRUST]
    return {"max_tilt_rad": float(np.abs(x[:, [S.TH1, S.TH2]]).max(initial=0.0)),
            "max_tilt_rate_rad_s": float(np.abs(x[:, [S.DTH1, S.DTH2]]).max(initial=0.0)),
            "min_thrust": float(thrust.min(initial=np.inf)) if thrust.size else 0.0,
            "max_thrust": float(thrust.max(initial=-np.inf)) if thrust.size else 0.0}


def solve_summary(
    records: Sequence[SolveRecord], budget_ms: float | None = None
) -> dict[str, Any]:
    """The statistics of a case's solve records (results' ``solves``)."""
    def values(name: str, scale: float = 1.0) -> np.ndarray:
        return np.array([getattr(r, name) for r in records], dtype=float) * scale

    call_ms = values("call_ns", 1e-6)
    step_ms = call_ms + values("form_ns", 1e-6)  # the solver's share of a step
    iterations = values("iterations")
    iterations[iterations < 0] = np.nan  # the solver did not say
    found = np.isfinite(values("primal_residual"))
    ok = sum(1 for r in records if r.ok)
    shift = GEOMEAN_SHIFT_MS
    return {
        "count": len(records),
        "failed": len(records) - ok,
        "failures_by_reason": dict(Counter(failure_kind(r.reason) for r in records if not r.ok)),
        "failed_answers_applied": sum(1 for r in records if not r.ok and r.applied == "answer"),
        "success_rate": ok / len(records) if records else None,
        "no_duals": int(np.sum(found & ~np.isfinite(values("dual_residual")))),
        "deadline_ms": DT * 1e3,
        "deadline_misses": int(np.sum(step_ms > DT * 1e3)),
        "budget_ms": budget_ms,
        "budget_misses": None if budget_ms is None else int(np.sum(step_ms > budget_ms)),
        "solve_ms": summary(values("solve_ns", 1e-6), shift),
        "call_ms": summary(call_ms, shift),
        "setup_ms": summary(values("setup_ns", 1e-6)),
        "update_ms": summary(values("update_ns", 1e-6)),
        "overhead_ms": summary(values("overhead_ns", 1e-6)),
        "form_ms": summary(values("form_ns", 1e-6)),
        "step_ms": summary(step_ms, shift),
        "iterations": summary(iterations),
        "primal_residual": summary(values("primal_residual")),
        "dual_residual": summary(values("dual_residual")),
        "duality_gap": summary(values("duality_gap")),
        **{name: summary(values(name)) for name in ("row_violation", "stationarity",
                                                    "gap_steps")},
        **_own_residuals(values),
    }


SOLVER_RESIDUALS = ("solver_res_stat", "solver_res_eq", "solver_res_ineq", "solver_res_comp")
"""The solver's own residuals a record keeps (NaN where it reports none)."""


def _own_residuals(values: Any) -> dict[str, Any]:
    """The summaries of the solver's own residuals, where it reported any (HPIPM)."""
    out = {name: summary(values(name)) for name in SOLVER_RESIDUALS}
    return out if any(s["n"] for s in out.values()) else {}


@dataclass(frozen=True)
class CaseClock:
    """When a case started (wall clock) and the machine's load then (1, 5, 15 min averages)."""

    started_s: float = field(default_factory=lambda: time.perf_counter())
    load_start: list[float] | None = field(default_factory=lambda: machine_load())

    def entry(self) -> dict[str, Any]:
        """The case's ``clock`` entry in ``results.json``: wall time, load at start and end."""
        return {"wall_s": time.perf_counter() - self.started_s,
                "load_start": self.load_start, "load_end": machine_load()}


def machine_load() -> list[float] | None:
    """``os.getloadavg()`` as a list, None where the system does not report it."""
    try:
        return [float(x) for x in os.getloadavg()]
    except (AttributeError, OSError):  # not on this platform
        return None


@dataclass
class CaseOutcome:
    """How a case ended, before its results are collected."""

    laps: list[Lap]
    status: str
    error: str | None
    recorder: TraceRecorder | None = None
    unfinished: list[SolveRecord] = field(default_factory=list)
    """Solve records of the lap the case was flying when it ended (a crash, a timeout)."""
    guarded: str | None = None
    """Why the case was flown again with its solves in a guard process, if it was."""
    clock: CaseClock | None = None
    """When the case started, in the process that waited for it (its wall time counts
    a worker's start and a guarded second flight)."""


def collect(case: Case, outcome: CaseOutcome, options: RunOptions) -> CaseRun:
    """The results entry, solve rows and lap traces of a case's outcome."""
    run = case_run(case, outcome.laps, outcome.status, outcome.error, options.budget_ms,
                   outcome.unfinished, options.input_bounds)
    run.entry["settings"] = case_settings(case, options)
    run.entry["on_failure"] = options.on_failure if case.solver else None
    run.entry["guarded"] = outcome.guarded
    run.entry["clock"] = outcome.clock.entry() if outcome.clock is not None else None
    run.entry["margin_m"] = (ConstraintForm.named(case.constraints).margin
                             if case.constraints else None)
    run.entry["safe_set_from"] = options.safe_set_from if case.controller == "lmpc" else None
    run.recorder = outcome.recorder
    return run
