"""``qpbench run``: plan the cases, run each in its worker, write results, replay, report."""

from __future__ import annotations

import argparse
from dataclasses import dataclass, field, replace
from typing import Any

from threadpoolctl import threadpool_limits

from qpbench.cli import options as opt
from qpbench.cli.progress import OnLap, RunProgress
from qpbench.control.scenario import CONSTRAINTS, World
from qpbench.errors import UsageError
from qpbench.measure.replay import run_replay
from qpbench.measure.trace import TraceRecorder
from qpbench.report.markdown import write_report
from qpbench.results.files import ResultsWriter, metadata
from qpbench.run.cases import CONTROLLERS, Case, RunOptions, plan_cases
from qpbench.run.flight import run_case
from qpbench.run.isolation import run_isolated, run_parallel
from qpbench.run.summary import SOLVES_COLUMNS
from qpbench.solvers import MODES, PROFILES, backend_class
from qpbench.world.sim import LapLimits
from qpbench.world.track import Track
from qpbench.world.track_file import load_track


@dataclass(frozen=True)
class Plan:
    """What the options ask for, checked before anything runs."""

    cases: list[Case]
    solvers: list[str]
    modes: list[str]
    profiles: list[str]
    settings: dict[str, dict[str, Any]]
    versions: dict[str, str]
    track: Track


def plan(args: argparse.Namespace) -> Plan:
    """Check every option; the cases to run."""
    controllers = opt.choices(args.controllers, CONTROLLERS, "controllers")
    solvers = opt.solvers(args.solvers)
    modes = opt.choices(args.modes, MODES, "modes")
    profiles = opt.choices(args.profiles, PROFILES, "profiles")
    forms = opt.choices(args.constraints, CONSTRAINTS, "constraints")
    settings = opt.settings(args.set)
    track = load_track(args.track)
    needs_solver = any(c != "lqr" for c in controllers)
    versions = {name: backend_class(name).version() for name in solvers} if needs_solver else {}
    for name, values in settings.items():
        backend_class(name).check_settings(values)
    cases = plan_cases(controllers, solvers if needs_solver else [], modes, profiles, forms,
                       track.name)
    solver_cases = [c for c in cases if c.solver is not None]
    if args.record is not None and len(solver_cases) != 1:
        raise UsageError(f"--record needs exactly one MPC or LMPC case, the options make "
                             f"{len(solver_cases)}")
    return Plan(cases, solvers, modes, profiles, settings, versions, track)


def run_command(args: argparse.Namespace, argv: list[str]) -> int:
    """Run the experiment the options describe; 0 when it ran to its end."""
    p = plan(args)
    world = World(p.track, args.horizon, args.safe_set_points)
    writer = _writer(args, argv, p.versions, p.track)
    options = RunOptions(laps=args.laps, settings=p.settings,
                         limits=LapLimits(max_excursion_m=args.max_excursion),
                         budget_ms=args.budget_ms, solve_limit_s=args.solve_timeout)
    replay_case = next((c for c in p.cases if c.controller == "mpc"), None)
    progress = RunProgress(args.quiet)
    todo = _todo(args, p.cases, writer.finished, options, replay_case)
    done = _CaseDone(args, writer, progress, replay_case)
    _fly(args, world, todo, progress, done)
    _replay_and_report(args, argv, p, writer, done)
    return 0


def _todo(args: argparse.Namespace, cases: list[Case], finished: set[str], options: RunOptions,
          replay_case: Case | None) -> list[tuple[Case, RunOptions]]:
    """The cases still to fly, each with its options; a case finished before is kept."""
    todo = []
    for case in cases:
        if case.id in finished:
            print(f"{case.id}: finished before, kept")
            continue
        record = args.record is not None or (args.replay and case == replay_case)
        todo.append((case, replace(options, record=record)))
    return todo


@dataclass
class _CaseDone:
    """What happens as each case ends: its results saved, its line said, its trace kept."""

    args: argparse.Namespace
    writer: ResultsWriter
    progress: RunProgress
    replay_case: Case | None
    replayed: list[TraceRecorder] = field(default_factory=list)
    """The recorded QP sequence of ``replay_case``, once it has flown with one."""

    def __call__(self, case: Case, run: Any) -> None:
        """Save ``run``, the outcome of ``case``, and the traces the options ask for."""
        self.writer.add(run.entry, run.rows, run.traces)
        self.progress.say(_case_line(run.entry))
        record = self.args.record
        if run.recorder is not None and record is not None:
            run.recorder.save(record, _case_meta(run.entry))
            self.progress.say(f"recorded {len(run.recorder.updates)} QPs in {record}")
        if case == self.replay_case and run.recorder is not None and run.recorder.updates:
            run.recorder.save(self.args.out / "mpc.trace.npz", _case_meta(run.entry))
            self.replayed.append(run.recorder)


def _fly(args: argparse.Namespace, world: World, todo: list[tuple[Case, RunOptions]],
         progress: RunProgress, done: _CaseDone) -> None:
    """Fly the cases, in worker processes side by side when ``--jobs`` asks for it."""
    with threadpool_limits(limits=1), progress.running():  # BLAS, OpenMP: one thread
        if args.jobs > 1 and not args.in_process:
            jobs = [(case, o, progress.case(case, _laps(args, case))) for case, o in todo]
            run_parallel(world, jobs, args.jobs, args.case_timeout, done)
        else:
            for case, o in todo:
                done(case, _run_one(args, world, case, o, progress.case(case, _laps(args, case))))


def _replay_and_report(args: argparse.Namespace, argv: list[str], p: Plan,
                       writer: ResultsWriter, done: _CaseDone) -> None:
    """Say what was written, replay the MPC lap's QPs across the backends, write the report."""
    print(f"wrote {writer.results_path}, {args.out / 'solves.csv'} and {args.out / 'laps.npz'}")
    if done.replayed and args.replay and done.replay_case is not None:
        print(f"replaying the {len(done.replayed[0].updates)} QPs of {done.replay_case.id} "
              "with every backend of the run")
        run_replay(args.out / "mpc.trace.npz", args.out, argv, p.solvers, p.modes, p.profiles,
                   p.settings, repeats=1, say=print)
    print(f"report: {write_report(args.out)}")


def _writer(args: argparse.Namespace, argv: list[str], versions: dict[str, str],
            track: Track) -> ResultsWriter:
    """A writer for a new run, or one that goes on with the run being resumed."""
    if args.resume is not None:
        writer = ResultsWriter.resume(args.out, SOLVES_COLUMNS)
        writer.meta.setdefault("resumed", []).append(metadata([], {})["start_time"])
        return writer
    if (args.out / "results.json").exists() and not args.overwrite:
        raise UsageError(f"'{args.out}' already holds a run's results: --resume "
                             f"{args.out} finishes it, --overwrite replaces it")
    meta = {**metadata(["qpbench", *argv], versions), "threads": 1, "track": track.as_data(),
            "jobs": args.jobs, "parallel_load": args.jobs > 1 and not args.in_process,
            "solve_timeout_s": None if args.in_process else args.solve_timeout}
    return ResultsWriter(args.out, meta, SOLVES_COLUMNS)


def _run_one(args: argparse.Namespace, world: World, case: Case, options: RunOptions,
             on_lap: OnLap | None) -> Any:
    if args.in_process:
        return run_case(world, case, options, on_lap=on_lap)
    return run_isolated(world, case, options, args.case_timeout, on_lap=on_lap)


def _laps(args: argparse.Namespace, case: Case) -> int:
    return int(args.laps) if case.controller == "lmpc" else 1


def _case_meta(entry: dict[str, Any]) -> dict[str, Any]:
    keys = ("id", "controller", "solver", "mode", "profile", "track", "constraints")
    return {k: entry[k] for k in keys} | {"laps": len(entry["laps"])}


def _case_line(entry: dict[str, Any]) -> str:
    laps = entry["laps"]
    times = ", ".join(f"{lap['lap_time_s']:.2f}" for lap in laps[-3:])
    worst = max((lap["max_track_violation_m"] for lap in laps), default=0.0)
    head = f"{entry['id']}: {entry['status']}"
    if entry["error"]:
        head += f" ({entry['error']})"
    if not laps:
        return head
    more = f"last laps {times} s" if len(laps) > 1 else f"lap time {laps[0]['lap_time_s']:.2f} s"
    solves = entry["solves"]
    tail = ""
    if solves["count"]:
        tail = (f"; {solves['count']} solves, {solves['failed']} failed, median "
                f"{solves['solve_ms']['median']:.2f} ms")
    return f"{head}; {len(laps)} lap(s), {more}, at most {worst:.3f} m outside the tube{tail}"
