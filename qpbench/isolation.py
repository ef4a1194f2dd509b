"""Each case in its own worker process, under a hard wall-clock limit.

A solver that segfaults, aborts, hangs or exhausts memory takes only its worker down: the
case ends as ``crashed`` (with the signal or exit code) or ``timeout``, keeping the laps
it finished, and the run goes on. The worker sends each lap as it finishes, so nothing a
case measured before it died is lost.

Workers are forked (on Linux), so they share the parent's world (track, waypoints, LQR
lap) and any backend registered at run time. The wall-clock limit only stops a case; it
never changes what a case computes.
"""

from __future__ import annotations

import multiprocessing as mp
import signal
import time
from collections.abc import Callable
from multiprocessing.connection import Connection
from typing import Any

from qpbench.experiment import Case, CaseOutcome, CaseRun, Lap, RunOptions, collect, fly_case
from qpbench.sim import LapResult
from qpbench.world import World

CASE_TIMEOUT_S = 3600.0
"""Default wall-clock limit of one case."""


def _context() -> Any:
    methods = mp.get_all_start_methods()
    return mp.get_context("fork" if "fork" in methods else "spawn")


def _worker(conn: Connection, world: World, case: Case, options: RunOptions) -> None:
    def on_lap(lap: Lap, number: int) -> None:
        conn.send(("lap", lap))

    outcome = fly_case(world, case, options, on_lap)
    conn.send(("done", outcome.status, outcome.error, outcome.recorder))
    conn.close()


def run_isolated(
    world: World, case: Case, options: RunOptions, timeout_s: float = CASE_TIMEOUT_S,
    on_lap: Callable[[Case, LapResult, int], None] | None = None,
) -> CaseRun:
    """Run ``case`` in a worker process; it ends within ``timeout_s`` seconds, whatever happens."""
    ctx = _context()
    receiver, sender = ctx.Pipe(duplex=False)
    worker = ctx.Process(target=_worker, args=(sender, world, case, options), daemon=True)
    worker.start()
    sender.close()
    outcome = _listen(receiver, worker, case, timeout_s, on_lap)
    receiver.close()
    return collect(case, outcome, options)


def _listen(
    receiver: Connection, worker: Any, case: Case, timeout_s: float,
    on_lap: Callable[[Case, LapResult, int], None] | None,
) -> CaseOutcome:
    laps: list[Lap] = []
    deadline = time.monotonic() + timeout_s
    while True:
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            _stop(worker)
            return CaseOutcome(laps, "timeout", f"no end within {timeout_s:g} s: the worker "
                               f"was killed after {len(laps)} lap(s)")
        try:
            ready = receiver.poll(min(remaining, 1.0))
            message = receiver.recv() if ready else None
        except (EOFError, OSError):
            return _died(worker, laps)
        if message is None:
            continue
        if message[0] == "lap":
            laps.append(message[1])
            if on_lap is not None:
                on_lap(case, message[1][0], len(laps))
            continue
        _, status, error, recorder = message
        worker.join(timeout=10)
        return CaseOutcome(laps, status, error, recorder)


def _died(worker: Any, laps: list[Lap]) -> CaseOutcome:
    worker.join(timeout=10)
    code = worker.exitcode
    if code is not None and code < 0:
        how = f"signal {signal.Signals(-code).name}"
    else:
        how = f"exit code {code}"
    return CaseOutcome(laps, "crashed", f"the worker died ({how}) after {len(laps)} lap(s)")


def _stop(worker: Any) -> None:
    worker.kill()
    worker.join(timeout=10)
