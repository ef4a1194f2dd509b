"""The ``qpbench`` command: thin argparse subcommands over the library.

``qpbench [run] ...`` runs the paper's experiment; ``qpbench list`` shows the backends.
Bad input gets one line on stderr and exit code 2; nothing here prompts.
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path
from typing import NoReturn

from qpbench import __version__
from qpbench.cli import options as opt
from qpbench.cli.commands import COMMANDS
from qpbench.cli.runner import run_command
from qpbench.errors import QPBenchError, UsageError
from qpbench.measure.replay import run_replay
from qpbench.report.markdown import write_report
from qpbench.results.files import load_results
from qpbench.run.cases import DEFAULTS
from qpbench.run.sweep import sweep_command
from qpbench.solvers import MODES, PROFILES
from qpbench.world.sim import LapLimits

SUBCOMMANDS = ("run", "list", "replay", "export", "report", "compare", "track", "sweep")
log = logging.getLogger("qpbench")


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line and exit code 2."""

    def error(self, message: str) -> NoReturn:
        """Print ``qpbench: error: MESSAGE`` and exit with 2 (no usage block)."""
        self.exit(2, f"qpbench: error: {message} (see 'qpbench {self._sub()} --help')\n")

    def _sub(self) -> str:
        return self.prog.split(maxsplit=1)[1] if " " in self.prog else ""


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every subcommand."""
    parser = _Parser(prog="qpbench", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"qpbench {__version__}")
    sub = parser.add_subparsers(dest="command")
    run = sub.add_parser("run", help="run the paper's experiment (the default subcommand)")
    run.add_argument("--solvers", default="osqp",
                     help="comma-separated backends, 'qpsolvers:NAME' for the generic path, "
                          "'all' for every installed one (default osqp)")
    run.add_argument("--controllers", default=",".join(DEFAULTS.controllers),
                     help="lqr, mpc, lmpc (default all three)")
    run.add_argument("--track", default="paper", help="a bundled track name or a TOML file")
    run.add_argument("--laps", type=opt.positive_int, default=DEFAULTS.laps,
                     help=f"LMPC laps (default {DEFAULTS.laps})")
    run.add_argument("--horizon", type=opt.positive_int, default=DEFAULTS.horizon, metavar="N",
                     help=f"MPC and LMPC horizon (default {DEFAULTS.horizon})")
    run.add_argument("--safe-set-points", type=opt.positive_int, default=DEFAULTS.safe_set_points,
                     metavar="K", help=f"LMPC's K_SS (default {DEFAULTS.safe_set_points})")
    run.add_argument("--modes", default="hot", help=f"of {', '.join(MODES)} (default hot)")
    run.add_argument("--profiles", default="default", help=f"of {', '.join(PROFILES)}")
    run.add_argument("--constraints", default="safe",
                     help="track constraint form(s): paper, safe (default safe)")
    run.add_argument("--max-excursion", type=opt.positive_float,
                     default=LapLimits().max_excursion_m, metavar="M",
                     help="a lap fails when the drone is M metres outside the tube "
                          f"(default {LapLimits().max_excursion_m})")
    run.add_argument("--budget-ms", type=opt.positive_float, default=None, metavar="MS",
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
    run.add_argument("--case-timeout", type=opt.positive_float, default=DEFAULTS.case_timeout_s,
                     metavar="S", help="wall-clock limit of one case, in its worker process "
                                       f"(default {DEFAULTS.case_timeout_s:g})")
    run.add_argument("--solve-timeout", type=opt.positive_float, default=DEFAULTS.solve_limit_s,
                     metavar="S", help="a step longer than S seconds counts as hung: its case "
                                       "is flown again with each solve in a guard process "
                                       "that stops it after S "
                                       f"(default {DEFAULTS.solve_limit_s:g})")
    run.add_argument("--jobs", type=opt.positive_int, default=1,
                     help="cases run side by side in worker processes (default 1: timings "
                          "from a loaded machine are marked as such)")
    run.add_argument("--in-process", action="store_true",
                     help="run the cases in this process (no isolation, no time limit)")
    run.add_argument("--resume", type=Path, default=None, metavar="DIR",
                     help="finish the interrupted run in DIR, keeping its finished cases")
    run.add_argument("--overwrite", action="store_true",
                     help="replace the results already in --out")
    run.add_argument("-q", "--quiet", action="store_true", help="only the final summary")
    sub.add_parser("list", help="backends known, installed, versions and capabilities")
    rep = sub.add_parser("replay", help="solve a recorded QP sequence with each backend")
    rep.add_argument("trace", type=Path, help="a trace written by 'qpbench run --record'")
    rep.add_argument("--solvers", default="osqp", help="comma-separated backends")
    rep.add_argument("--modes", default="hot", help=f"of {', '.join(MODES)} (default hot)")
    rep.add_argument("--profiles", default="default", help=f"of {', '.join(PROFILES)}")
    rep.add_argument("--repeats", type=opt.positive_int, default=2,
                     help="times the sequence is solved (default 2)")
    rep.add_argument("--set", action="append", default=[], metavar="SOLVER.KEY=VALUE",
                     help="a solver setting, repeatable")
    rep.add_argument("--out", type=Path, default=Path("qpbench-replay"),
                     help="output directory (default ./qpbench-replay)")
    rpt = sub.add_parser("report", help="render report.md and its figures from a run's files")
    rpt.add_argument("dir", type=Path, help="the run's output directory")
    swp = sub.add_parser("sweep", help="run a grid of parameters from a TOML sweep file")
    swp.add_argument("file", type=Path, help="the sweep file")
    swp.add_argument("--jobs", type=opt.positive_int, default=2,
                     help="local worker processes (default 2)")
    swp.add_argument("--scheduler", default=None, metavar="ADDRESS",
                     help="a Dask distributed scheduler, tcp://HOST:PORT, instead of local jobs")
    swp.add_argument("--set", action="append", default=[], metavar="SOLVER.KEY=VALUE",
                     help="a solver setting, repeatable")
    swp.add_argument("--out", type=Path, default=Path("qpbench-sweep"),
                     help="output directory (default ./qpbench-sweep)")
    swp.add_argument("--overwrite", action="store_true", help="replace results in --out")
    swp.add_argument("--case-timeout", type=opt.positive_float, default=DEFAULTS.case_timeout_s,
                     metavar="S", help="wall-clock limit of one point on the local pool "
                                       f"(default {DEFAULTS.case_timeout_s:g})")
    swp.add_argument("--solve-timeout", type=opt.positive_float, default=DEFAULTS.solve_limit_s,
                     metavar="S", help="on the local pool, a step longer than S seconds gets "
                                       "its point flown again with guarded solves "
                                       f"(default {DEFAULTS.solve_limit_s:g})")
    trk = sub.add_parser("track", help="validate a track file and draw it (PNG)")
    trk.add_argument("file", help="a TOML track file or a bundled track name")
    trk.add_argument("--out", type=Path, default=None,
                     help="the PNG to write (default: the track's name, .png)")
    cmp = sub.add_parser("compare", help="per-case ratios of two runs; exit 1 on a regression")
    cmp.add_argument("base", type=Path, help="the baseline run (directory or results.json)")
    cmp.add_argument("new", type=Path, help="the run to check")
    cmp.add_argument("--max-slowdown", type=opt.positive_float, default=1.25,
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


def _resumed(parser: argparse.ArgumentParser, argv: list[str], out: Path) -> argparse.Namespace:
    """The options of the run in ``out``, to finish it."""
    others = [a for a in argv[1:] if not a.startswith("--resume") and a != str(out)]
    if others:
        raise UsageError(f"--resume DIR takes no other options (got {' '.join(others)}): "
                             "the run goes on with its own")
    stored = load_results(out)["meta"]["command"][1:]
    args = parser.parse_args([*stored, "--out", str(out)])
    args.resume, args.overwrite = out, False
    return args


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``qpbench`` command."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or (argv[0] not in SUBCOMMANDS and argv[0] not in ("-h", "--help", "--version")):
        argv = ["run", *argv]
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s", stream=sys.stderr)
    if hasattr(sys.stdout, "reconfigure"):  # a line as soon as a case ends, even in a pipe
        sys.stdout.reconfigure(line_buffering=True)
    try:
        if args.command == "run" and args.resume is not None:
            args = _resumed(parser, argv, args.resume)
        if args.command in COMMANDS:
            return COMMANDS[args.command](args)
        if args.command == "sweep":
            code = sweep_command(args.file, args.out, argv, args.jobs, args.scheduler,
                                 opt.settings(args.set), args.overwrite, print,
                                 args.case_timeout, args.solve_timeout)
            print(f"report: {write_report(args.out)}")
            return code
        if args.command == "replay":
            return run_replay(args.trace, args.out, argv, opt.solvers(args.solvers),
                              opt.choices(args.modes, MODES, "modes"),
                              opt.choices(args.profiles, PROFILES, "profiles"),
                              opt.settings(args.set), args.repeats, print)
        return run_command(args, argv)
    except QPBenchError as exc:
        print(f"qpbench: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("qpbench: interrupted; finished cases are saved", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
