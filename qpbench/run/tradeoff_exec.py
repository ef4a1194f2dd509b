"""Flying a grid's points on the sweep's machinery, with the grid's choice on failure.

A tradeoff or budget point is a sweep point (:mod:`qpbench.run.sweep`) flown with its
grid's ``--on-failure`` choice; everything else (the world per worker, the local pool of
forked workers with each point in its own child process, Dask, a crash as a result) is
the sweep's.

On the local pool the LQR lap of each world (N, K_SS) is flown once, in this process,
before the workers fork: every worker inherits it with the world. Dask's workers are other
processes (other machines, maybe): each flies its own, the same lap, since the LQR lap is
deterministic.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from qpbench.run import sweep
from qpbench.run.cases import DEFAULTS
from qpbench.run.summary import CaseRun
from qpbench.run.sweep_file import Point

Settings = dict[str, dict[str, Any]]
OnDone = Callable[[Point, CaseRun], None]


def execute(points: list[Point], settings: Settings, on_failure: str, jobs: int,
            scheduler: str | None, on_done: OnDone, timeout_s: float = DEFAULTS.case_timeout_s,
            solve_limit_s: float = DEFAULTS.solve_limit_s) -> None:
    """Fly every point, handing each finished :class:`CaseRun` to ``on_done``."""
    if not points:
        return
    if scheduler is None:  # each world's LQR lap, before the fork (as many as are kept)
        worlds = {sweep.world_key(p): p for p in points}
        for point in list(worlds.values())[:sweep.WORLDS_KEPT]:
            _ = sweep.world_of(point).lqr_lap
    sweep.execute(list(points), settings, jobs, scheduler, on_done, timeout_s, solve_limit_s,
                  on_failure)
