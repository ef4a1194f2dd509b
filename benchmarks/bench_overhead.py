"""Harness overhead per closed-loop LMPC step, and the whole experiment's wall time.

Overhead is everything in a step except the backend call: gathering the safe set and the
tube, writing the QP's values, shifting the warm start, checking the solution's residuals
(the controller's part), the form's work around the call (condensing the step's values
into the condensed or stage-wise QP, its hint, expanding the answer to the sparse one;
nothing on the sparse form), plus the plant step and the lap-progress projection (the
simulation's part). Each lap is flown twice: live, and replayed with the solver's answers
handed back in order, which isolates the harness from the solver's effect on the caches.
Each solver flies the same laps from the LQR lap; a solver that takes no warm start (PIQP)
is given no hint, so its steps skip the shift except after a failed solve, and one that
does (OSQP) pays for it. Each solver flies each of ``--forms`` it takes (a form it does not
take is said and skipped). Then, for each solver and form it flies, the whole experiment
(LQR, MPC and ``--experiment-laps`` LMPC laps, hot) is flown in this process and timed:
its floor, the sum of the solver's own calls, beside its wall time, and the harness's share
(everything but the calls). Run as
``python benchmarks/bench_overhead.py [--solvers piqp,osqp] [--forms sparse,condensed] [--laps 3]
[--experiment-laps 30] [--laps-only | --experiment-only]``.
"""

from __future__ import annotations

import argparse
import itertools
import time

import numpy as np
from threadpoolctl import threadpool_limits

from formulations.forms import FORMS
from qpbench.cli.options import positive_int
from qpbench.control.receding import RecedingController
from qpbench.control.scenario import ConstraintForm, World
from qpbench.errors import QPBenchError
from qpbench.measure.stats import collector_paused
from qpbench.solvers import backend_class, make_backend
from qpbench.solvers.forms import build_form, with_form
from qpbench.world.sim import fly_lap
from qpbench.world.track_file import load_track


class StepTimer:
    """Wraps a controller to time each whole simulation step from outside."""

    def __init__(self, controller: RecedingController) -> None:
        self.controller = controller
        self.marks: list[int] = []

    def reset(self) -> None:
        self.controller.reset()

    def control(self, x: np.ndarray) -> np.ndarray:
        self.marks.append(time.perf_counter_ns())
        return self.controller.control(x)


class Replay:
    """A backend that hands back another backend's answers, in order, without solving.

    Run after a real lap, the closed loop repeats it exactly (the simulation is
    deterministic), so what the step costs besides these answers is the harness alone,
    with no solver running between steps to evict its code and data from the caches.
    """

    def __init__(self, backend) -> None:
        self.backend, self.results = backend, []
        self.accept_tolerance = backend.accept_tolerance
        self.takes_hint = backend.takes_hint

    def solve(self, update, hint):
        result = self.backend.solve(update, hint)
        self.results.append(result)
        return result

    def close(self):
        self.backend.close()

    def replaying(self):
        answers = iter(self.results)
        self.solve = lambda update, hint: next(answers)
        return self


def fly(world, constraints, formulation, backend, previous):
    params = world.lmpc_parameters(formulation, previous, constraints)
    controller = RecedingController(params, backend)
    timer = StepTimer(controller)
    with collector_paused():  # as the experiment flies its laps
        lap = fly_lap(world.model, world.waypoints, timer, extra_steps=world.K + world.N)
    steps = np.diff(np.array(timer.marks))
    records = controller.records[:-1]
    calls = np.array([r.call_ns for r in records])
    ctrl = np.array([r.overhead_ns for r in records])
    form = np.array([r.form_ns for r in records])
    return lap, ctrl, form, steps - calls - ctrl - form, calls


def table(title, ctrl, form, sim, calls):
    ctrl, form, sim, calls = (np.concatenate(a) / 1e3 for a in (ctrl, form, sim, calls))
    print(f"{title}, {ctrl.size} steps")
    print(f"  {'part':34s} {'median us':>10s} {'p99 us':>10s}")
    parts = (("controller (params, hint, check)", ctrl),
             ("form (condense, hint, expand)", form),
             ("simulation (plant, progress)", sim),
             ("harness overhead, total", ctrl + form + sim), ("backend call", calls))
    for name, v in parts:
        print(f"  {name:34s} {np.median(v):10.1f} {np.percentile(v, 99):10.1f}")


def overhead(world, constraints, solver, form_name, laps):
    """Fly ``laps`` LMPC laps from the LQR lap, live and replayed; print both tables.

    The replay sits between the form and the solver, so that the replayed laps still
    condense each step and expand each answer.
    """
    formulation = world.lmpc(constraints)
    previous = world.lqr_lap
    live, replayed = ([], [], [], []), ([], [], [], [])
    for _ in range(laps):
        form = build_form(form_name, formulation.qp)
        replay = Replay(make_backend(solver, form.qp, form=form.name))
        lap, *parts = fly(world, constraints, formulation, with_form(replay, form), previous)
        for acc, part in zip(live, parts):
            acc.append(part)
        again, *parts = fly(world, constraints, formulation,
                            with_form(replay.replaying(), form), previous)
        assert again.steps == lap.steps and np.array_equal(again.log.x, lap.log.x)
        for acc, part in zip(replayed, parts):
            acc.append(part)
        previous = lap
    hint = "takes a hint" if replay.takes_hint else "takes no hint"
    print(f"LMPC, {solver} ({hint}) on the {form_name} form, {constraints.name} constraints, "
          f"{laps} laps, threads pinned to 1; target: harness overhead at most 50 us median")
    table("closed loop with the solver", *live)
    table("the same laps replayed (solver answers handed back, no solve between steps)",
          *replayed)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--solvers", default="piqp,osqp")
    parser.add_argument("--forms", default="sparse")
    parser.add_argument("--constraints", default="paper")
    parser.add_argument("--laps", type=positive_int, default=3)
    parser.add_argument("--laps-only", action="store_true", help="skip the whole experiment")
    parser.add_argument("--experiment-only", action="store_true",
                        help="skip the per-step tables, fly the whole experiment only")
    parser.add_argument("--experiment-laps", type=positive_int, default=30,
                        help="LMPC laps of the whole experiment (default 30, the paper's)")
    args = parser.parse_args()
    solvers, forms = args.solvers.split(","), args.forms.split(",")
    try:  # an unknown or missing solver, or unknown constraints: say so before any lap
        constraints = ConstraintForm.named(args.constraints)
        takes = {solver: backend_class(solver).capabilities.forms for solver in solvers}
        for name in forms:
            if name not in FORMS:
                raise QPBenchError(f"unknown form '{name}' (choose from {', '.join(FORMS)})")
    except QPBenchError as exc:
        parser.error(str(exc))
    flown = [(solver, name) for solver in solvers for name in forms if name in takes[solver]]
    for solver, name in sorted(set(itertools.product(solvers, forms)) - set(flown)):
        print(f"{solver} does not take the {name} form: skipped")
    world = World(load_track("paper"))
    with threadpool_limits(1):
        for solver, name in flown if not args.experiment_only else ():
            overhead(world, constraints, solver, name, args.laps)
        for solver, name in flown if not args.laps_only else ():
            experiment(solver, name, args.constraints, args.experiment_laps)


def experiment(solver, form_name, constraints, laps):
    """The whole experiment (LQR lap, MPC lap, ``laps`` LMPC laps) in this process, timed.

    Its floor is the sum of the solver's own calls (each step's ``call_ns``); everything
    else (the LQR lap, building and judging each step, the form's work, the plant) is the
    harness's share of the wall time.
    """
    from qpbench.run.cases import Case, RunOptions
    from qpbench.run.flight import run_case
    from qpbench.run.summary import SOLVES_COLUMNS, machine_load

    call, form = SOLVES_COLUMNS.index("call_ns"), SOLVES_COLUMNS.index("form_ns")
    load = machine_load()
    t0 = time.perf_counter()
    world = World(load_track("paper"))
    world.lqr_lap  # noqa: B018 - flown here, inside the wall time, as the experiment does
    calls_ns = form_ns = solves = 0
    for controller_name in ("mpc", "lmpc"):
        run = run_case(world, Case(controller_name, solver, "hot", "default", "paper",
                                   constraints, form=form_name), RunOptions(laps=laps))
        calls_ns += sum(int(row[call]) for row in run.rows)
        form_ns += sum(int(row[form]) for row in run.rows)
        solves += len(run.rows)
    wall = time.perf_counter() - t0
    floor, form_s = calls_ns / 1e9, form_ns / 1e9
    print(f"whole experiment (LQR, MPC, {laps} LMPC lap(s)), {solver} on the {form_name} form, "
          f"{constraints} constraints, {solves} solves: wall {wall:.1f} s; floor (the "
          f"solver's own calls) {floor:.1f} s; the form's work {form_s:.1f} s; the harness's "
          f"share (everything but the calls) {100 * (wall - floor) / wall:.1f} % of the wall "
          f"time; load average {_load(load)} before, {_load(machine_load())} after")


def _load(load):
    return "unknown" if load is None else f"{load[0]:.1f}"

if __name__ == "__main__":
    main()
