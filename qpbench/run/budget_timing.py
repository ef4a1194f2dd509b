"""The budget's timing on a shared machine: closed-loop calls, or best-of-repeats replays.

A closed-loop call time is one sample of a machine that other work shares: where the
points flew side by side (``--jobs`` above 1, or a Dask cluster) or the machine's load
average per core exceeded :data:`NOISY_LOAD` when the grid began, its p99 and its largest
call say more of the load than of the solver. There the budget's verdict is taken from
``run``'s open-loop replay (:mod:`qpbench.measure.replay`): the point's first LMPC lap is
flown again here (the laps are deterministic, so it is the same lap), its QPs recorded
and solved :data:`~qpbench.run.replays.REPLAY_REPEATS` times by the same solver, mode,
profile and form, with the grid's workers gone; each QP's fastest call over the repeats
(``best_call_ms``) is the figure least moved by the machine. Each pass's first solve (a
hot backend's setup) is kept apart, as in every replay.

Per solver, QP form and constraint form, the counted points are replayed fastest lap first
(:func:`~qpbench.results.budget_rule.ranked`) until one fits the budget, at most
:data:`MAX_REPLAYS` of them: the answer is the first that fits. Each replay is stored in the
results' metadata as it ends (``meta.budget.replays``), so a resumed map keeps it.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

from threadpoolctl import threadpool_limits

from qpbench.measure.replay import reference, replay
from qpbench.measure.trace import load_trace
from qpbench.results.budget_rule import group_of, inside, ranked
from qpbench.results.files import ResultsWriter
from qpbench.run.budget import BudgetPoint, BudgetSpec
from qpbench.run.cases import RunOptions
from qpbench.run.flight import fly_case
from qpbench.run.replays import REPLAY_LAPS, REPLAY_REPEATS
from qpbench.run.sweep import world_of

NOISY_LOAD = 0.5
"""Load average per core (one minute, as the grid began) above which the closed-loop
timing counts as noisy."""
MAX_REPLAYS = 3
"""Most points replayed per solver, QP form and constraint form."""


def machine_load() -> dict[str, Any]:
    """The machine's load now: the one-minute load average and the cores (the metadata's)."""
    try:
        load = os.getloadavg()[0]
    except OSError:  # pragma: no cover - no load average on this system
        load = None
    return {"load_average": load, "cores": os.cpu_count() or 1}


def noisy(info: dict[str, Any]) -> str | None:
    """Why a grid's closed-loop timing is noisy (its metadata ``info``), or None."""
    if info.get("parallel_load"):
        return f"its points flew side by side ({info.get('ran_on', 'several workers')})"
    load, cores = info.get("load_average"), info.get("cores") or 1
    if isinstance(load, (int, float)) and load > NOISY_LOAD * cores:
        return (f"the machine's load average was {load:.2f} on {cores} cores as the grid "
                f"began (more than {NOISY_LOAD:g} per core)")
    return None


def time_by_replay(spec: BudgetSpec, points: list[BudgetPoint], writer: ResultsWriter,
                   settings: dict[str, dict[str, Any]], say: Callable[[str], None]) -> None:
    """Replay each group's counted points, fastest first, until one fits the budget."""
    replays = writer.meta["budget"].setdefault("replays", {})
    by_id = {p.id: p for p in points}
    groups: dict[tuple[str, str, str], list[dict[str, Any]]] = {}
    for entry in writer.cases:
        if entry["id"] in by_id:
            groups.setdefault(group_of(entry), []).append(entry)
    for entries in groups.values():
        for entry in ranked(entries, spec.laps)[:MAX_REPLAYS]:
            if entry["id"] not in replays:
                say(f"replaying {entry['id']} ({REPLAY_REPEATS} repeats) for its timing")
                replays[entry["id"]] = replay_point(by_id[entry["id"]], settings)
                writer.save(tables=False)
            best = replays[entry["id"]].get("best_call_ms") or {}
            if inside(best.get("p99"), best.get("max"), spec.budget_ms):
                break


def replay_point(point: BudgetPoint, settings: dict[str, dict[str, Any]]) -> dict[str, Any]:
    """The best-of-repeats call times of the point's first LMPC lap, replayed here."""
    case, solver = point.case, point.case.solver or ""
    options = RunOptions(laps=REPLAY_LAPS, settings=settings, record=True,
                         record_laps=REPLAY_LAPS)
    with threadpool_limits(limits=1):
        outcome = fly_case(world_of(point), case, options, lambda lap, number: None)
        recorder = outcome.recorder
        if recorder is None or not recorder.updates:
            return {"error": outcome.error or "no QP recorded"}
        with tempfile.TemporaryDirectory(prefix="qpbench-budget-") as tmp:
            path = Path(tmp) / "lap.trace.npz"
            recorder.save(path, {"id": point.id, "solver": solver, "laps": REPLAY_LAPS})
            trace = load_trace(path)
        ref = reference(trace)
        _, summary = replay(trace, ref, solver, case.mode or "hot", case.profile or "default",
                            settings.get(solver), REPLAY_REPEATS, form=point.form)
    return {"lap": 1, "qps": len(trace), "repeats": REPLAY_REPEATS,
            "reference": ref.solver, "success_rate": summary["success_rate"],
            "best_call_ms": summary["best_call_ms"], "call_ms": summary["call_ms"],
            "repeat_spread": summary["repeat_spread"], "warning": summary["warning"]}
