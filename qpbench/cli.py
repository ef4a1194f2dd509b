"""The ``qpbench`` command: thin argparse subcommands over the library.

``qpbench [run] ...`` runs the paper's experiment; ``qpbench list`` shows the backends.
Bad input gets one line on stderr and exit code 2; nothing here prompts.
"""

from __future__ import annotations

import argparse
import logging
import math
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

from threadpoolctl import threadpool_limits

from qpbench import __version__
from qpbench.commands import COMMANDS
from qpbench.controllers.receding import SOLVE_FIELDS
from qpbench.errors import QPBenchError
from qpbench.experiment import CONTROLLERS, LAPS, RunOptions, plan_cases, run_case
from qpbench.replay import run_replay
from qpbench.report import write_report
from qpbench.results import ResultsWriter, metadata
from qpbench.sim import LapLimits
from qpbench.solvers import MODES, PROFILES, available, backend_class, resolve
from qpbench.trace import TraceRecorder
from qpbench.track import load_track
from qpbench.world import CONSTRAINTS, World

SUBCOMMANDS = ("run", "list", "replay", "export", "report", "compare", "track")
log = logging.getLogger("qpbench")


class UsageError(QPBenchError):
    """Bad command-line input."""


def _choices(text: str, allowed: tuple[str, ...] | list[str], what: str) -> list[str]:
    items = [t.strip() for t in text.split(",") if t.strip()]
    if not items:
        raise UsageError(f"--{what} needs at least one value")
    for item in items:
        if item not in allowed:
            raise UsageError(f"unknown {what[:-1]} '{item}' (choose from {', '.join(allowed)})")
    return list(dict.fromkeys(items))


def _solvers(text: str) -> list[str]:
    """Backend names, canonical; ``all`` is every installed backend."""
    items = [t.strip() for t in text.split(",") if t.strip()]
    if not items:
        raise UsageError("--solvers needs at least one value")
    names: list[str] = []
    for item in items:
        names.extend(available() if item == "all" else [resolve(item)])
    return list(dict.fromkeys(names))


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got '{text}'") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"must be a positive finite number, got {text}")
    return value


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got '{text}'") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def _setting_value(text: str) -> Any:
    lowered = text.lower()
    if lowered in ("true", "false"):
        return lowered == "true"
    for kind in (int, float):
        try:
            value = kind(text)
        except ValueError:
            continue
        if isinstance(value, float) and not math.isfinite(value):
            raise UsageError(f"--set value must be finite, got '{text}'")
        return value
    return text


def _settings(pairs: list[str]) -> dict[str, dict[str, Any]]:
    out: dict[str, dict[str, Any]] = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        solver, dot, name = key.partition(".")
        if not sep or not dot or not solver or not name:
            raise UsageError(f"--set takes SOLVER.SETTING=VALUE, got '{pair}'")
        out.setdefault(resolve(solver), {})[name] = _setting_value(value)
    return out


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every subcommand."""
    parser = argparse.ArgumentParser(prog="qpbench", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"qpbench {__version__}")
    sub = parser.add_subparsers(dest="command")
    run = sub.add_parser("run", help="run the paper's experiment (the default subcommand)")
    run.add_argument("--solvers", default="osqp",
                     help="comma-separated backends, 'qpsolvers:NAME' for the generic path, "
                          "'all' for every installed one (default osqp)")
    run.add_argument("--controllers", default=",".join(CONTROLLERS),
                     help="lqr, mpc, lmpc (default all three)")
    run.add_argument("--track", default="paper", help="a bundled track name or a TOML file")
    run.add_argument("--laps", type=_positive_int, default=LAPS, help="LMPC laps (default 30)")
    run.add_argument("--modes", default="hot", help=f"of {', '.join(MODES)} (default hot)")
    run.add_argument("--profiles", default="default", help=f"of {', '.join(PROFILES)}")
    run.add_argument("--constraints", default="safe",
                     help="track constraint form(s): paper, safe (default safe)")
    run.add_argument("--max-excursion", type=_positive_float, default=LapLimits().max_excursion_m,
                     metavar="M", help="a lap fails when the drone is M metres outside the "
                                       f"tube (default {LapLimits().max_excursion_m})")
    run.add_argument("--budget-ms", type=_positive_float, default=None, metavar="MS",
                     help="a real-time budget per solve; results count the solves over it "
                          "(the 50 ms sampling period is always counted)")
    run.add_argument("--set", action="append", default=[], metavar="SOLVER.KEY=VALUE",
                     help="a solver setting, repeatable")
    run.add_argument("--out", type=Path, default=Path("qpbench-results"),
                     help="output directory (default ./qpbench-results)")
    run.add_argument("--record", type=Path, default=None, metavar="TRACE",
                     help="record the QP sequence of the run's one MPC or LMPC case")
    run.add_argument("--no-replay", dest="replay", action="store_false",
                     help="skip replaying the MPC lap's QPs across the run's backends")
    run.add_argument("-q", "--quiet", action="store_true", help="only the final summary")
    sub.add_parser("list", help="backends known, installed, versions and capabilities")
    rep = sub.add_parser("replay", help="solve a recorded QP sequence with each backend")
    rep.add_argument("trace", type=Path, help="a trace written by 'qpbench run --record'")
    rep.add_argument("--solvers", default="osqp", help="comma-separated backends")
    rep.add_argument("--modes", default="hot", help=f"of {', '.join(MODES)} (default hot)")
    rep.add_argument("--profiles", default="default", help=f"of {', '.join(PROFILES)}")
    rep.add_argument("--repeats", type=_positive_int, default=2,
                     help="times the sequence is solved (default 2)")
    rep.add_argument("--set", action="append", default=[], metavar="SOLVER.KEY=VALUE",
                     help="a solver setting, repeatable")
    rep.add_argument("--out", type=Path, default=Path("qpbench-replay"),
                     help="output directory (default ./qpbench-replay)")
    rpt = sub.add_parser("report", help="render report.md and its figures from a run's files")
    rpt.add_argument("dir", type=Path, help="the run's output directory")
    trk = sub.add_parser("track", help="validate a track file and draw it (PNG)")
    trk.add_argument("file", help="a TOML track file or a bundled track name")
    trk.add_argument("--out", type=Path, default=None,
                     help="the PNG to write (default: the track's name, .png)")
    cmp = sub.add_parser("compare", help="per-case ratios of two runs; exit 1 on a regression")
    cmp.add_argument("base", type=Path, help="the baseline run (directory or results.json)")
    cmp.add_argument("new", type=Path, help="the run to check")
    cmp.add_argument("--max-slowdown", type=_positive_float, default=1.25,
                     help="largest ratio of median call times (default 1.25)")
    cmp.add_argument("--no-timing", dest="timing", action="store_false",
                     help="check only the deterministic figures (runs on other machines)")
    cmp.add_argument("--lap-tol", type=float, default=0.0, metavar="S",
                     help="lap times may differ by this many seconds (default 0)")
    cmp.add_argument("--iter-tol", type=float, default=0.0, metavar="R",
                     help="median iterations may differ by this share (default 0)")
    cmp.add_argument("--format", choices=("text", "github"), default="text",
                     help="github: github-action-benchmark's customSmallerIsBetter JSON of NEW")
    exp = sub.add_parser("export", help="write one QP of a trace as a sparse qpsolvers .npz")
    exp.add_argument("trace", type=Path)
    exp.add_argument("--step", type=int, default=0, help="which QP (default 0, the first)")
    exp.add_argument("--out", type=Path, required=True, help="the .npz file to write")
    return parser


def _run(args: argparse.Namespace, argv: list[str]) -> int:
    controllers = _choices(args.controllers, CONTROLLERS, "controllers")
    solvers = _solvers(args.solvers)
    modes = _choices(args.modes, MODES, "modes")
    profiles = _choices(args.profiles, PROFILES, "profiles")
    forms = _choices(args.constraints, CONSTRAINTS, "constraints")
    settings = _settings(args.set)
    track = load_track(args.track)
    needs_solver = any(c != "lqr" for c in controllers)
    versions = {name: backend_class(name).version() for name in solvers} if needs_solver else {}
    for name, values in settings.items():
        backend_class(name).check_settings(values)
    world = World(track)
    cases = plan_cases(controllers, solvers if needs_solver else [], modes, profiles, forms,
                       track.name)
    solver_cases = [c for c in cases if c.solver is not None]
    if args.record is not None and len(solver_cases) != 1:
        raise UsageError(f"--record needs exactly one MPC or LMPC case, the options make "
                         f"{len(solver_cases)}")
    meta = {**metadata(["qpbench", *argv], versions), "threads": 1,
            "track": track.as_data()}
    writer = ResultsWriter(args.out, meta, SOLVE_FIELDS)
    options = RunOptions(laps=args.laps, settings=settings,
                         limits=LapLimits(max_excursion_m=args.max_excursion),
                         budget_ms=args.budget_ms)
    replay_case = next((c for c in solver_cases if c.controller == "mpc"), None)
    replayed: TraceRecorder | None = None
    with threadpool_limits(limits=1):  # BLAS and OpenMP: one thread while measuring
        for case in cases:
            record = args.record is not None or (args.replay and case == replay_case)
            run = run_case(world, case, replace(options, record=record),
                           on_lap=None if args.quiet else _progress)
            writer.add(run.entry, run.rows, run.traces)
            print(_case_line(run.entry))
            if run.recorder is not None and args.record is not None:
                run.recorder.save(args.record, _case_meta(run.entry))
                print(f"recorded {len(run.recorder.updates)} QPs in {args.record}")
            if case == replay_case and run.recorder is not None and run.recorder.updates:
                replayed = run.recorder
                replayed.save(args.out / "mpc.trace.npz", _case_meta(run.entry))
    print(f"wrote {writer.results_path}, {args.out / 'solves.csv'} and {args.out / 'laps.npz'}")
    if replayed is not None and args.replay:
        print(f"replaying the {len(replayed.updates)} QPs of {replay_case.id} "  # type: ignore[union-attr]
              "with every backend of the run")
        run_replay(args.out / "mpc.trace.npz", args.out, argv, solvers, modes, profiles,
                   settings, repeats=1)
    print(f"report: {write_report(args.out)}")
    return 0


def _case_meta(entry: dict[str, Any]) -> dict[str, Any]:
    keys = ("id", "controller", "solver", "mode", "profile", "track", "constraints")
    return {k: entry[k] for k in keys} | {"laps": len(entry["laps"])}


def _progress(case: Any, lap: Any, number: int) -> None:
    log.info("%s lap %d: %.2f s, %.3f m outside", case.id, number, lap.lap_time_s,
             lap.max_excursion_m)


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


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``qpbench`` command."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or (argv[0] not in SUBCOMMANDS and argv[0] not in ("-h", "--help", "--version")):
        argv = ["run", *argv]
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s", stream=sys.stderr)
    try:
        if args.command in COMMANDS:
            return COMMANDS[args.command](args)
        if args.command == "replay":
            return run_replay(args.trace, args.out, argv, _solvers(args.solvers),
                              _choices(args.modes, MODES, "modes"),
                              _choices(args.profiles, PROFILES, "profiles"),
                              _settings(args.set), args.repeats)
        return _run(args, argv)
    except QPBenchError as exc:
        print(f"qpbench: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("qpbench: interrupted; finished cases are saved", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
