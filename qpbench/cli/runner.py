"""``qpbench run``: plan the cases, run each in its worker, write results, replay, report."""

from __future__ import annotations

import argparse
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

from threadpoolctl import threadpool_limits

from formulations.forms import FORMS
from qpbench import __version__
from qpbench.cli import options as opt
from qpbench.cli.parser import MAX_SAFE_SET_LAPS, MAX_SAFE_SET_POINTS
from qpbench.cli.progress import OnLap, RunProgress
from qpbench.control.ltv import SAFE_SET_DEFAULTS, check_model
from qpbench.control.scenario import (
    CONSTRAINTS,
    World,
    check_lead,
    check_tracks,
    input_range,
)
from qpbench.errors import UsageError
from qpbench.measure.replay import run_replay
from qpbench.report.markdown import write_report
from qpbench.results.files import ResultsWriter, metadata
from qpbench.results.inputs import check_plant_unchanged, check_unchanged, run_inputs
from qpbench.results.laps import lap_time
from qpbench.results.outdir import (
    LOCK_NAME,
    check_dir_target,
    check_fresh,
    check_target,
    claim,
)
from qpbench.run.cases import CONTROLLERS, Case, RunOptions, plan_cases
from qpbench.run.flight import run_case
from qpbench.run.isolation import run_isolated, run_parallel
from qpbench.run.replays import REPLAY_LAPS, REPLAY_REPEATS, ReplayPlan, replay_cases, replay_files
from qpbench.run.summary import SOLVES_COLUMNS
from qpbench.solvers import MODES, PROFILES, builds
from qpbench.solvers import versions as solver_versions
from qpbench.untrusted import shown
from qpbench.world.drone import DroneModel
from qpbench.world.plant import NonlinearPlant
from qpbench.world.plant_file import load_plant
from qpbench.world.sim import LapLimits, lap_steps
from qpbench.world.track import Track
from qpbench.world.track_file import bundled_tracks, load_track

RUN_FILES = ("results.json", "solves.csv", "laps.npz", *replay_files(), "report.md",
             LOCK_NAME)
"""The files a run writes in its directory."""
REPLAYED = "replayed"
"""The key of ``meta`` that says the run's replay ran to its end."""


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
    plant: NonlinearPlant | None = None
    """The plant the laps are flown on, None for the controllers' model (the paper's)."""

    @property
    def replays(self) -> dict[Case, ReplayPlan]:
        """The cases whose QPs the run replays across its backends (:mod:`.replays`)."""
        return {p.case: p for p in replay_cases(self.cases)}


def plan(args: argparse.Namespace) -> Plan:
    """Check every option; the cases to run."""
    controllers = opt.choices(args.controllers, CONTROLLERS, "controllers")
    solvers = opt.solvers(args.solvers)
    modes = opt.choices(args.modes, MODES, "modes")
    profiles = opt.choices(args.profiles, PROFILES, "profiles")
    forms = opt.choices(args.constraints, CONSTRAINTS, "constraints")
    qp_forms = opt.choices(args.forms, FORMS, "forms")
    settings = opt.settings(args.set)  # each checked by its solver
    track = load_track(args.track)
    plant = load_plant(args.plant, DroneModel.paper(), args.plant_file)
    check_model(args.model, plant)
    needs_solver = any(c != "lqr" for c in controllers)
    if needs_solver:  # LQR has no tube
        check_tracks([track], forms)
    check_lead(args.mpc_lead, track, "--mpc-lead")
    versions = solver_versions(solvers) if needs_solver else {}
    _model_defaults(args)
    laps = opt.whole_numbers(args.safe_set_laps, "safe-set-laps", MAX_SAFE_SET_LAPS)
    if max(laps) * args.safe_set_points > MAX_SAFE_SET_POINTS:
        raise UsageError(f"--safe-set-laps {max(laps)} with --safe-set-points "
                         f"{args.safe_set_points} makes more than {MAX_SAFE_SET_POINTS} "
                         "safe-set points")
    cases = plan_cases(controllers, solvers if needs_solver else [], modes, profiles, forms,
                       track.name, safe_set_laps=laps, plant=args.plant, forms=qp_forms,
                       model=args.model)
    solver_cases = [c for c in cases if c.solver is not None]
    if args.record is not None and len(solver_cases) != 1:
        raise UsageError(f"--record needs exactly one MPC or LMPC case, the options make "
                             f"{len(solver_cases)}")
    return Plan(cases, solvers, modes, profiles, settings, versions, track, plant)


def _model_defaults(args: argparse.Namespace) -> None:
    """The safe set's laps and rule where the options leave them: the model's defaults."""
    laps, rule = SAFE_SET_DEFAULTS[args.model]
    if args.safe_set_laps is None:
        args.safe_set_laps = str(laps)
    if args.safe_set_from is None:
        args.safe_set_from = rule


def run_command(args: argparse.Namespace, argv: list[str]) -> int:
    """Run the experiment the options describe; 0 when it ran to its end.

    Every output location is claimed and checked before the first case
    (:mod:`qpbench.results.outdir`): ``--out`` is locked for the whole run.
    """
    p = plan(args)
    with claim(args.out):
        if args.record is not None:
            _check_record(args)
        check_dir_target(args.out / "figures", "the report's figures directory")
        writer = _writer(args, argv, p)
        _run_cases(args, p, writer)
        _replay_and_report(args, argv, p, writer)
    return 0


def _check_record(args: argparse.Namespace) -> None:
    """Refuse a ``--record`` path the run cannot write, or one of its own files."""
    record = args.record
    if record.resolve().parent == args.out.resolve() and record.name in RUN_FILES:
        raise UsageError(f"--record {shown(record)} is a file the run itself writes in --out")
    resuming = args.resume is not None  # its recorded case may have finished
    check_target(record, "--record", replace=args.overwrite or resuming)


def _run_cases(args: argparse.Namespace, p: Plan, writer: ResultsWriter) -> None:
    """Fly every case not finished yet, each saved as it ends."""
    limits = LapLimits(max_excursion_m=args.max_excursion,
                       max_steps=lap_steps(args.max_lap_time))
    world = World(p.track, args.horizon, args.safe_set_points, p.plant, args.mpc_lead,
                  args.model, lap_limits=limits)
    options = RunOptions(laps=args.laps, settings=p.settings, limits=limits,
                         budget_ms=args.budget_ms, solve_limit_s=args.solve_timeout,
                         on_failure=args.on_failure, safe_set_from=args.safe_set_from,
                         input_bounds=input_range(args.model, p.plant))
    slots = args.jobs if args.jobs > 1 and not args.in_process else 1
    progress = RunProgress(args.quiet, slots=slots)
    todo = _todo(args, p.cases, writer.finished, options, p.replays)
    _fly(args, world, todo, progress, _CaseDone(args, writer, progress, p.replays))


def _todo(args: argparse.Namespace, cases: list[Case], finished: set[str], options: RunOptions,
          replays: dict[Case, ReplayPlan]) -> list[tuple[Case, RunOptions]]:
    """The cases still to fly, each with its options; a case finished before is kept."""
    todo = []
    for case in cases:
        if case.id in finished:
            print(f"{case.id}: finished before, kept")
            continue
        if args.record is not None:
            todo.append((case, replace(options, record=True)))
        else:
            replayed = args.replay and case in replays
            todo.append((case, replace(options, record=replayed,
                                       record_laps=REPLAY_LAPS if replayed else None)))
    return todo


@dataclass
class _CaseDone:
    """What happens as each case ends: its results saved, its line said, its trace kept."""

    args: argparse.Namespace
    writer: ResultsWriter
    progress: RunProgress
    replays: dict[Case, ReplayPlan]

    def __call__(self, case: Case, run: Any) -> None:
        """Save ``run``, the outcome of ``case``, and the traces the options ask for.

        The traces are written before the case's results, so that a case that counts
        as finished always has its traces (an interruption between the two flies it again).
        """
        record = self.args.record
        if run.recorder is not None and record is not None:
            run.recorder.save(record, _case_meta(run.entry))
        plan = self.replays.get(case)
        if plan is not None and run.recorder is not None and run.recorder.updates:
            laps = None if record is not None else REPLAY_LAPS  # as _todo asked
            run.recorder.save(self.args.out / plan.trace_name, _case_meta(run.entry, laps))
        self.writer.add(run.entry, run.rows, run.traces)
        self.progress.finished(case)
        self.progress.say(_case_line(run.entry))
        if run.recorder is not None and record is not None:
            self.progress.say(f"recorded {len(run.recorder.updates)} QPs in {record}")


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
                       writer: ResultsWriter) -> None:
    """Say what was written, replay the recorded laps' QPs across the backends, report.

    Each replay runs once its case has finished with a trace, unless the run's metadata
    says the replays ran to their end: a run resumed after an interruption during a
    replay replays again. Their files are the run's own, in the run's own directory.
    """
    print(f"wrote {writer.results_path}, {args.out / 'solves.csv'} and {args.out / 'laps.npz'}")
    ready = [(case, plan) for case, plan in p.replays.items()
             if case.id in writer.finished and (args.out / plan.trace_name).is_file()]
    if args.replay and ready and not writer.meta.get(REPLAYED):
        for case, plan in ready:
            print(f"replaying the QPs of {case.id} with every backend of the run")
            run_replay(args.out / plan.trace_name, args.out, argv, p.solvers, p.modes,
                       p.profiles, p.settings, repeats=REPLAY_REPEATS, say=print,
                       claimed=True, stem=plan.stem)
        writer.meta[REPLAYED] = True
        writer.save()
    if writer.meta.get(REPLAYED) and not args.keep_traces:
        _drop_replayed_traces(args.out, p)
    print(f"report: {write_report(args.out)}")


def _drop_replayed_traces(out: Path, p: Plan) -> None:
    """Remove the traces the run recorded for its replays, once the replays are written.

    The report reads the replays' results, not the traces (about 10 MB a lap each), so
    they are kept only when ``--keep-traces`` asks for them (to replay them again with
    other solvers or settings). A trace that ``--record`` asked for is another file.
    """
    for plan in p.replays.values():
        (out / plan.trace_name).unlink(missing_ok=True)


def _writer(args: argparse.Namespace, argv: list[str], p: Plan) -> ResultsWriter:
    """A writer for a new run, or one that goes on with the run being resumed.

    A new run's (empty) results are written at once, so that ``--out`` holds this run's
    results from its start: an interruption before its first case leaves a run to resume.
    """
    track = p.track.as_data()
    if args.resume is not None:
        writer = ResultsWriter.resume(args.out, SOLVES_COLUMNS)
        check_unchanged(writer.meta, track, p.versions, __version__, str(args.out))
        check_plant_unchanged(writer.meta, _plant_meta(args, p), str(args.out))
        writer.meta.setdefault("resumed", []).append(metadata([], {})["start_time"])
        return writer
    check_fresh(args.out, args.overwrite, replay_files())
    meta = {**metadata(["qpbench", *argv], p.versions, builds(list(p.versions))),
            "threads": 1, "track": track,
            "inputs": {**run_inputs(track, args.track, _track_file(args.track)),
                       "plant_file": None if args.plant_file is None
                       else str(Path(args.plant_file).resolve())},
            "jobs": args.jobs, "parallel_load": args.jobs > 1 and not args.in_process,
            "world": {"horizon": args.horizon, "safe_set_points": args.safe_set_points,
                      "mpc_lead_m": args.mpc_lead, "model": args.model},
            "solve_timeout_s": None if args.in_process else args.solve_timeout,
            "limits": {"max_excursion_m": args.max_excursion, "max_lap_s": args.max_lap_time},
            "plant": _plant_meta(args, p)}
    writer = ResultsWriter(args.out, meta, SOLVES_COLUMNS)
    writer.save()
    return writer


def _plant_meta(args: argparse.Namespace, p: Plan) -> dict[str, Any]:
    """What ``meta.plant`` holds: the plant's name and parameters (None: the model's own)."""
    return {"name": args.plant, "params": None if p.plant is None else asdict(p.plant.params)}


def _track_file(track: str) -> str | None:
    """The absolute path of the track file ``--track`` names; None for a bundled track."""
    return None if track in bundled_tracks() else str(Path(track).resolve())


def _run_one(args: argparse.Namespace, world: World, case: Case, options: RunOptions,
             on_lap: OnLap | None) -> Any:
    if args.in_process:
        return run_case(world, case, options, on_lap=on_lap)
    return run_isolated(world, case, options, args.case_timeout, on_lap=on_lap)


def _laps(args: argparse.Namespace, case: Case) -> int:
    return int(args.laps) if case.controller == "lmpc" else 1


def _case_meta(entry: dict[str, Any], recorded_laps: int | None = None) -> dict[str, Any]:
    """What a trace says of the case it was recorded from; ``laps``: the laps it holds."""
    keys = ("id", "controller", "solver", "mode", "profile", "track", "constraints")
    laps = len(entry["laps"])
    held = laps if recorded_laps is None else min(laps, recorded_laps)
    return {k: entry[k] for k in keys} | {"laps": held}


def _case_line(entry: dict[str, Any]) -> str:
    laps = entry["laps"]
    times = ", ".join(f"{lap['lap_time_s']:.2f} s" + ("" if lap_time(lap) is not None else
                                                     " (not finished)") for lap in laps[-3:])
    worst = max((lap["max_track_violation_m"] for lap in laps), default=0.0)
    head = f"{entry['id']}: {entry['status']}"
    if entry["error"]:
        head += f" ({entry['error']})"
    if not laps:
        return head
    more = f"last laps {times}" if len(laps) > 1 else f"lap time {times}"
    solves = entry["solves"]
    tail = ""
    if solves["count"]:
        step = (solves.get("step_ms") or solves.get("call_ms") or solves["solve_ms"])["median"]
        form = " (call + form)" if (entry.get("form") or "sparse") != "sparse" else ""
        tail = (f"; {solves['count']} solves, {solves['failed']} failed, median call{form} "
                f"{step:.2f} ms")
    return f"{head}; {len(laps)} lap(s), {more}, at most {worst:.3f} m outside the tube{tail}"
