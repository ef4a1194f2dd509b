"""The argument parser of ``qpbench``: one small function per subcommand.

Options that several subcommands share (``--set``, ``--out``, ``--modes``/``--profiles``,
``--case-timeout``/``--solve-timeout``) are added by one helper each, so that they read
and parse the same wherever they appear. Values are checked further in
:mod:`qpbench.cli.options`; dispatch is in :mod:`qpbench.cli.main`.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any, NoReturn, TypeAlias

from qpbench import __version__
from qpbench.cli import optimal
from qpbench.cli import options as opt
from qpbench.cli.budget import add_budget
from qpbench.cli.texts import DESCRIPTION, EPILOG, RUN_DESCRIPTION, RUN_EPILOG
from qpbench.cli.tradeoff import add_merge, add_tradeoff
from qpbench.control.mpc import MPC_LEAD_M
from qpbench.control.safe_set import SAFE_SET_FROM
from qpbench.report.history import METRICS
from qpbench.report.timing_check import DEFAULT_LIMIT as TIMING_LIMIT
from qpbench.run.cases import DEFAULTS, ON_FAILURE
from qpbench.solvers import MODES, PROFILES
from qpbench.untrusted import escaped
from qpbench.world.drone import DT
from qpbench.world.sim import MAX_LAP_S, LapLimits

SUBCOMMANDS = ("run", "list", "replay", "export", "report", "compare", "history", "track",
               "sweep", "tradeoff", "merge", "optimal", "budget")
"""The subcommands; any other first argument is an option of ``run``, the default."""
MAX_HORIZON = 1000
"""The longest horizon: 50 s ahead (the paper's is 30 steps, 1.5 s); far longer ones
build QPs that no longer fit in memory, found only when the case starts."""
JOBS_PER_CORE = 4
"""The most worker processes per core that ``--jobs`` starts."""
MAX_SAFE_SET_POINTS = 10_000
"""The most safe-set points: 500 s of one lap's states (the paper takes 60)."""
MAX_SAFE_SET_LAPS = 64
"""The most laps in LMPC's safe set (the paper takes 1)."""


class _Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line and exit code 2."""

    def error(self, message: str) -> NoReturn:
        """Print ``qpbench: error: MESSAGE`` and exit with 2 (no usage block)."""
        self.exit(2, f"qpbench: error: {escaped(message)} (see '{self.prog} --help')\n")

    def parse_args(self, args: Any = None, namespace: Any = None) -> Any:
        """Parse, naming the subcommand whose help lists the options when one is unknown.

        (The top-level parser reports unknown options, but it is the subcommand's help that
        lists the known ones.)
        """
        argv = sys.argv[1:] if args is None else list(args)
        where = f"qpbench {argv[0]}" if argv and argv[0] in SUBCOMMANDS else self.prog
        for arg in argv:  # argparse hands '--opt=--' to the option's type as a list
            if arg.startswith("-") and arg.partition("=")[2] == "--":
                name = escaped(arg.partition("=")[0])
                self.exit(2, f"qpbench: error: argument {name}: expected a value, got '--' "
                             f"(see '{where} --help')\n")
        parsed, extra = self.parse_known_args(argv, namespace)
        if extra:
            self.exit(2, f"qpbench: error: unrecognized arguments: {escaped(' '.join(extra))} "
                         f"(see '{where} --help')\n")
        return parsed


_Subparsers: TypeAlias = "argparse._SubParsersAction[_Parser]"


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every subcommand."""
    parser = _Parser(prog="qpbench", description=DESCRIPTION, epilog=EPILOG,
                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--version", action="version", version=f"qpbench {__version__}")
    sub = parser.add_subparsers(dest="command")
    for add in (_add_run, _add_list, _add_replay, _add_report, _add_sweep, _add_track,
                _add_compare, _add_history, _add_export, optimal.add_parser):
        add(sub)
    add_tradeoff(sub, _jobs())
    add_budget(sub, _jobs())
    add_merge(sub)
    return parser


def _add_settings(parser: argparse.ArgumentParser) -> None:
    """``--set SOLVER.KEY=VALUE``, repeatable."""
    parser.add_argument("--set", action="append", default=[], metavar="SOLVER.KEY=VALUE",
                        help="a solver setting, repeatable")


def _add_out_dir(parser: argparse.ArgumentParser, default: str) -> None:
    """``--out DIR``, the output directory, ``./DEFAULT`` unless given."""
    parser.add_argument("--out", type=Path, default=Path(default),
                        help=f"output directory (default ./{default})")


def _add_modes_profiles(parser: argparse.ArgumentParser) -> None:
    """``--modes`` and ``--profiles``, comma-separated."""
    modes, profiles = ",".join(DEFAULTS.modes), ",".join(DEFAULTS.profiles)
    parser.add_argument("--modes", default=modes, help=f"of {', '.join(MODES)} (default {modes})")
    parser.add_argument("--profiles", default=profiles, help=f"of {', '.join(PROFILES)}")


def _add_timeouts(parser: argparse.ArgumentParser, case_help: str, solve_help: str) -> None:
    """``--case-timeout S`` and ``--solve-timeout S``; each help gets its default appended."""
    case_s, solve_s = DEFAULTS.case_timeout_s, DEFAULTS.solve_limit_s
    parser.add_argument("--case-timeout", type=opt.timeout_s, default=case_s,
                        metavar="S", help=f"{case_help} (default {case_s:g})")
    parser.add_argument("--solve-timeout", type=opt.timeout_s, default=solve_s,
                        metavar="S", help=f"{solve_help} (default {solve_s:g})")


def _jobs() -> Callable[[str], int]:
    """The type of ``--jobs``: 1 to :data:`JOBS_PER_CORE` worker processes per core.

    A local pool starts all its workers at once (one process of about 200 MB each), so
    a mistyped count would fork the machine to a halt before the first case.
    """
    most = JOBS_PER_CORE * (os.cpu_count() or 1)
    return opt.int_up_to(most, f"{JOBS_PER_CORE} worker processes per core")


def _add_run(sub: _Subparsers) -> None:
    """``qpbench run``: the paper's experiment."""
    run = sub.add_parser("run", help="run the paper's experiment (the default subcommand)",
                         description=RUN_DESCRIPTION, epilog=RUN_EPILOG,
                         formatter_class=argparse.RawDescriptionHelpFormatter)
    _add_run_cases(run)
    _add_run_limits(run)
    _add_settings(run)
    _add_out_dir(run, "qpbench-results")
    run.add_argument("--record", type=Path, default=None, metavar="TRACE",
                     help="record the QP sequence of the run's one MPC or LMPC case")
    run.add_argument("--no-replay", dest="replay", action="store_false",
                     help="skip replaying the MPC lap's and the first LMPC lap's QPs across "
                          "the run's backends")
    run.add_argument("--keep-traces", action="store_true",
                     help="keep the QP traces the replays were made from (mpc.trace.npz, "
                          "lmpc.trace.npz; about 10 MB a lap), removed once replayed")
    _add_timeouts(run, "wall-clock limit of one case, in its worker process",
                  "a step longer than S seconds counts as hung: its case is flown again "
                  "with each solve in a guard process that stops it after S")
    _add_run_execution(run)


def _add_run_cases(run: argparse.ArgumentParser) -> None:
    """What ``run`` flies: solvers, controllers, track, laps, horizon, modes, constraints."""
    d, solvers, forms = DEFAULTS, ",".join(DEFAULTS.solvers), ",".join(DEFAULTS.constraints)
    run.add_argument("--solvers", default=solvers,
                     help="comma-separated backends, 'qpsolvers:NAME' for the generic path, "
                          f"'all' for every installed one (default {solvers})")
    run.add_argument("--controllers", default=",".join(d.controllers),
                     help="lqr, mpc, lmpc (default all three)")
    run.add_argument("--track", default=d.track, help="a bundled track name or a TOML file")
    run.add_argument("--laps", type=opt.positive_int, default=d.laps,
                     help=f"LMPC laps (default {d.laps})")
    _add_run_world(run)
    _add_modes_profiles(run)
    run.add_argument("--constraints", default=forms,
                     help=f"track constraint form(s): paper, safe (default {forms})")
    qp_forms = ",".join(DEFAULTS.forms)
    run.add_argument("--forms", default=qp_forms,
                     help="the QP form(s) handed to the solvers: sparse, condensed (states "
                          "eliminated, dense), stagewise (per-stage, for OCP solvers); a "
                          "solver that does not take a form records its case as "
                          f"unsupported (default {qp_forms})")


def _add_run_world(run: argparse.ArgumentParser) -> None:
    """The world the cases fly in: horizon, MPC's lead, LMPC's safe set, the plant."""
    d = DEFAULTS
    run.add_argument("--horizon", type=opt.int_up_to(MAX_HORIZON, "steps of 50 ms: 50 s ahead"),
                     default=d.horizon, metavar="N",
                     help=f"MPC and LMPC horizon, 1 to {MAX_HORIZON} (default {d.horizon})")
    run.add_argument("--mpc-lead", type=opt.positive_float, default=MPC_LEAD_M, metavar="M",
                     help="how far ahead of the drone MPC's target sits along the centreline, "
                          f"m (default {MPC_LEAD_M:g}, tuned to the paper's track; tighter "
                          "U-turns may need less)")
    run.add_argument("--safe-set-points", default=d.safe_set_points, metavar="K",
                     type=opt.int_up_to(MAX_SAFE_SET_POINTS, "states of one lap, 50 ms apart"),
                     help=f"LMPC's K_SS, 1 to {MAX_SAFE_SET_POINTS} "
                          f"(default {d.safe_set_points})")
    run.add_argument("--safe-set-laps", default=None, metavar="L[,L...]",
                     help="laps in LMPC's safe set, K_SS points of each; a list makes a case "
                          "per value (default 1, the paper's; 2 with --model ltv)")
    run.add_argument("--safe-set-from", choices=SAFE_SET_FROM, default=None,
                     help="which laps a safe set of several takes (default last; fastest "
                          "with --model ltv)")
    run.add_argument("--plant", default="affine", metavar="PLANT",
                     help="what the laps are flown on: affine (the controllers' model, the "
                          "paper's) or nonlinear (default affine)")
    run.add_argument("--plant-file", type=Path, default=None, metavar="FILE",
                     help="the nonlinear plant's parameters and bounds, TOML (default: the "
                          "bundled nonlinear.toml)")
    run.add_argument("--model", default="affine", metavar="MODEL",
                     help="what MPC and LMPC predict with: affine (the paper's model at "
                          "every stage) or ltv (the nonlinear plant linearised along the "
                          "plan at every step, within the plant file's tilt and thrust "
                          "bounds; needs --plant nonlinear) (default affine)")


def _add_run_limits(run: argparse.ArgumentParser) -> None:
    """How far a lap may stray and how long a solve may take before it counts."""
    excursion = LapLimits().max_excursion_m
    run.add_argument("--max-excursion", type=opt.positive_float, default=excursion,
                     metavar="M", help="a lap fails when the drone is M metres outside the "
                                       f"tube (default {excursion})")
    lap_s = LapLimits().max_steps * DT
    run.add_argument("--max-lap-time", type=opt.float_up_to(MAX_LAP_S, "an hour of flight"),
                     default=lap_s, metavar="S",
                     help="a lap fails when it has not finished after S seconds of flight, "
                          f"for a track longer than the paper's (default {lap_s:g})")
    run.add_argument("--budget-ms", type=opt.positive_float, default=None, metavar="MS",
                     help="a real-time budget per solve; results count the solves over it "
                          "(the 50 ms sampling period is always counted)")
    run.add_argument("--on-failure", choices=ON_FAILURE, default=DEFAULTS.on_failure,
                     help="what a failed step applies: 'answer', the solver's answer when "
                          "its status is solved, inaccurate or max_iter and its planned "
                          "inputs hold their bounds, else the shifted plan; 'shifted', always "
                          f"the shifted previous plan (default {DEFAULTS.on_failure})")


def _add_run_execution(run: argparse.ArgumentParser) -> None:
    """Where and how ``run`` flies its cases: workers, resume, output."""
    run.add_argument("--jobs", type=_jobs(), default=1,
                     help="cases run side by side in worker processes (default 1: timings "
                          "from a loaded machine are marked as such)")
    run.add_argument("--in-process", action="store_true",
                     help="run the cases in this process (no isolation, no time limit)")
    run.add_argument("--resume", type=Path, default=None, metavar="DIR",
                     help="finish the interrupted run in DIR, keeping its finished cases")
    run.add_argument("--overwrite", action="store_true",
                     help="replace the results already in --out")
    run.add_argument("-q", "--quiet", action="store_true", help="only the final summary")


def _add_list(sub: _Subparsers) -> None:
    """``qpbench list``."""
    sub.add_parser("list", help="backends known, installed, versions and capabilities")


def _add_replay(sub: _Subparsers) -> None:
    """``qpbench replay TRACE``."""
    rep = sub.add_parser("replay", help="solve a recorded QP sequence with each backend")
    rep.add_argument("trace", type=Path, help="a trace written by 'qpbench run --record'")
    rep.add_argument("--solvers", default=",".join(DEFAULTS.solvers),
                     help="comma-separated backends")
    _add_modes_profiles(rep)
    rep.add_argument("--repeats", type=opt.positive_int, default=2,
                     help="times the sequence is solved (default 2)")
    _add_settings(rep)
    _add_out_dir(rep, "qpbench-replay")
    rep.add_argument("--overwrite", action="store_true",
                     help="replace a replay already in --out (replay.json, replay.csv)")


def _add_report(sub: _Subparsers) -> None:
    """``qpbench report DIR``."""
    rpt = sub.add_parser("report", help="render report.md and its figures from a run's files")
    rpt.add_argument("dir", type=Path, help="the run's output directory")


SWEEP_OUT = "qpbench-sweep"
"""Where a sweep writes unless ``--out`` says."""


def _add_sweep(sub: _Subparsers) -> None:
    """``qpbench sweep FILE``."""
    swp = sub.add_parser("sweep", help="run a grid of parameters from a TOML sweep file")
    swp.add_argument("file", type=Path, nargs="?", default=None,
                     help="the sweep file (none with --resume)")
    swp.add_argument("--jobs", type=_jobs(), default=2,
                     help="local worker processes (default 2)")
    swp.add_argument("--scheduler", default=None, metavar="ADDRESS",
                     help="a Dask distributed scheduler, tcp://HOST:PORT, instead of local jobs")
    _add_settings(swp)
    swp.add_argument("--out", type=Path, default=None,
                     help=f"output directory (default ./{SWEEP_OUT})")
    swp.add_argument("--overwrite", action="store_true", help="replace results in --out")
    swp.add_argument("--resume", type=Path, default=None, metavar="DIR",
                     help="finish the interrupted sweep in DIR with its own grid and "
                          "settings, keeping its finished points")
    _add_timeouts(swp, "wall-clock limit of one point on the local pool",
                  "on the local pool, a step longer than S seconds gets its point flown "
                  "again with guarded solves")


def _add_track(sub: _Subparsers) -> None:
    """``qpbench track FILE``."""
    trk = sub.add_parser("track", help="validate a track file and draw it (PNG)")
    trk.add_argument("file", help="a TOML track file or a bundled track name")
    trk.add_argument("--out", type=Path, default=None,
                     help="the PNG to write (default: the track's name, .png)")
    trk.add_argument("--overwrite", action="store_true", help="replace the image if it exists")


def _add_compare(sub: _Subparsers) -> None:
    """``qpbench compare BASE NEW``."""
    cmp = sub.add_parser("compare", help="per-case ratios of two runs; exit 1 on a regression")
    cmp.add_argument("base", type=Path, help="the baseline run (directory or results.json)")
    cmp.add_argument("new", type=Path, help="the run to check")
    cmp.add_argument("--max-slowdown", type=opt.positive_float, default=1.25,
                     help="largest ratio of closed-loop median call times, judged only when "
                          "the runs have no timing.json (default 1.25)")
    cmp.add_argument("--timing-limit", type=opt.positive_float, default=TIMING_LIMIT,
                     metavar="R", help="largest ratio of normalised best-of-repeats calls "
                                       "when both runs have a timing.json (default "
                                       f"{TIMING_LIMIT:g}, from the measured spread)")
    cmp.add_argument("--no-timing", dest="timing", action="store_false",
                     help="check only the deterministic figures (runs on other machines)")
    cmp.add_argument("--lap-tol", type=float, default=0.0, metavar="S",
                     help="lap times may differ by this many seconds (default 0)")
    cmp.add_argument("--iter-tol", type=float, default=0.0, metavar="R",
                     help="median iterations may differ by this share (default 0)")
    cmp.add_argument("--excursion-tol", type=float, default=0.0, metavar="M",
                     help="the largest excursion may differ by this many metres (default 0)")
    cmp.add_argument("--format", choices=("text", "github"), default="text",
                     help="github: github-action-benchmark's customSmallerIsBetter JSON of NEW "
                          "on stdout, the verdict on stderr, the same exit code")


def _add_history(sub: _Subparsers) -> None:
    """``qpbench history DIR...``."""
    his = sub.add_parser("history", help="a metric's trend over results files, in order")
    his.add_argument("dirs", type=Path, nargs="+", metavar="DIR",
                     help="run directories (or results.json files), oldest first")
    his.add_argument("--metric", choices=list(METRICS), default="median-call",
                     help="what to follow (default median-call)")
    his.add_argument("--out", type=Path, default=None,
                     help="the figure to write (default ./qpbench-history.png)")
    his.add_argument("--overwrite", action="store_true", help="replace the figure if it exists")


def _add_export(sub: _Subparsers) -> None:
    """``qpbench export TRACE --step K --out FILE``."""
    exp = sub.add_parser("export", help="write one QP of a trace as a sparse qpsolvers .npz")
    exp.add_argument("trace", type=Path)
    exp.add_argument("--step", type=int, default=0, help="which QP (default 0, the first)")
    exp.add_argument("--out", type=Path, required=True, help="the .npz file to write")
    exp.add_argument("--overwrite", action="store_true", help="replace the file if it exists")
