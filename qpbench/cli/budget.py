"""``qpbench budget``: its options, and the command over :mod:`qpbench.run.budget_run`.

``--quick`` is a small preset (:data:`qpbench.run.budget.QUICK`): each of its values
applies unless the option is given. ``--resume DIR`` goes on with the grid stored in DIR
and takes no grid option (where the points fly, ``--jobs`` and ``--scheduler``, may
change). ``--optimal FILE`` copies a time-optimal lap (``qpbench optimal``) into the map's
directory, where the report finds it; one already there is used as it is.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from formulations.forms import FORMS
from qpbench.cli import options as opt
from qpbench.cli.tradeoff import add_execution
from qpbench.control.scenario import CONSTRAINTS, check_tracks
from qpbench.errors import UsageError
from qpbench.report.budget import FIGURE, write_budget_report
from qpbench.report.budget_answers import answers, config
from qpbench.results.files import atomic_write
from qpbench.results.optimal_file import FILE_NAME, read_optimal
from qpbench.results.outdir import LOCK_NAME, check_dir_target, check_fresh, claim
from qpbench.run.budget import (
    BUDGET_MS,
    HORIZONS,
    MAX_BUDGET_MS,
    QUICK,
    SAFE_SET_LAPS,
    SAFE_SET_POINTS,
    BudgetSpec,
    check_grid,
)
from qpbench.run.budget_run import budget_command, stored_spec
from qpbench.run.cases import DEFAULTS
from qpbench.run.grid_run import Execution
from qpbench.run.sweep_file import GRID_LIMITS
from qpbench.world.track_file import load_track

GRID = ("solvers", "budget_ms", "horizons", "safe_set_points", "safe_set_laps", "forms",
        "constraints", "track", "laps", "quick", "set", "out", "overwrite")
"""The options that make the grid or choose its directory (refused with ``--resume``)."""
OUT = Path("qpbench-budget")
"""The default ``--out``."""


def _listed(values: tuple[int, ...]) -> str:
    return ",".join(map(str, values))


def add_budget(sub: Any, jobs: Any) -> None:
    """``qpbench budget``; ``jobs`` is the type of ``--jobs``."""
    bp = sub.add_parser("budget", help="the best lap each solver flies with every call "
                                       "inside a real-time budget, over N, K_SS and safe-set laps")
    bp.add_argument("--solvers", default=None, help="comma-separated backends (needed)")
    bp.add_argument("--budget-ms", type=opt.positive_float, default=None, metavar="MS",
                    help=f"the budget per call, ms (default {BUDGET_MS:g}, the sampling period)")
    bp.add_argument("--horizons", default=None, metavar="N[,N...]",
                    help=f"horizons N (default {_listed(HORIZONS)})")
    bp.add_argument("--safe-set-points", default=None, metavar="K[,K...]",
                    help=f"K_SS values (default {_listed(SAFE_SET_POINTS)})")
    bp.add_argument("--safe-set-laps", default=None, metavar="L[,L...]",
                    help=f"laps in the safe set (default {_listed(SAFE_SET_LAPS)})")
    bp.add_argument("--forms", default=None, help=f"QP form(s) of {', '.join(FORMS)}: each "
                    "solver flies those it takes (default all)")
    bp.add_argument("--constraints", default=None, help="track constraint form(s): paper, "
                    f"safe (default {','.join(DEFAULTS.constraints)})")
    bp.add_argument("--track", default=None,
                    help=f"bundled name or TOML file (default {DEFAULTS.track})")
    bp.add_argument("--laps", type=opt.int_up_to(GRID_LIMITS["laps"], "laps a point flies"),
                    default=None, help=f"LMPC laps per point (default {DEFAULTS.laps})")
    bp.add_argument("--quick", action="store_true",
                    help=f"a small preset: track {QUICK['track']}, {QUICK['laps']} laps, N "
                         f"{_listed(QUICK['horizons'])}, K_SS "
                         f"{_listed(QUICK['safe_set_points'])}, safe-set laps "
                         f"{_listed(QUICK['safe_set_laps'])}, sparse QPs (options given win)")
    bp.add_argument("--optimal", type=Path, default=None, metavar="FILE",
                    help=f"a time-optimal lap (qpbench optimal) to measure the answers "
                         f"against (default: {FILE_NAME} in the directory, if there)")
    add_execution(bp, jobs, "a solver setting, repeatable (the same for every point)", OUT)


def budget(args: argparse.Namespace, argv: list[str]) -> int:
    """``qpbench budget``: fly the grid (or finish it), then write and show its answers."""
    resume = args.resume is not None
    out, spec, settings = _grid(args)
    optimal = None if args.optimal is None else _optimal_bytes(args.optimal)
    with claim(out):
        check_dir_target(out / "figures", "the report's figures directory")
        if not resume and _holds_more_than_optimal(out):
            check_fresh(out, args.overwrite, ())
        if optimal is not None:
            atomic_write(out / FILE_NAME, optimal)
        how = Execution(args.jobs, args.scheduler, settings, args.case_timeout,
                        args.solve_timeout)
        writer = budget_command(spec, out, argv, how, print, resume)
        report = write_budget_report(out)
        _say_answers(writer.cases, writer.meta["budget"], spec)
        print(f"figure: {out / FIGURE}")
        print(f"report: {report}")
    return 0


def _optimal_bytes(path: Path) -> bytes:
    """The optimal lap's file, checked before anything flies."""
    read_optimal(path)
    return path.read_bytes()


def _holds_more_than_optimal(out: Path) -> bool:
    """Whether ``out`` holds anything but a time-optimal lap (and the lock)."""
    if not out.is_dir():
        return False
    return any(e.name not in (LOCK_NAME, FILE_NAME) for e in out.iterdir())


def _say_answers(cases: list[dict[str, Any]], info: dict[str, Any], spec: BudgetSpec) -> None:
    """The answers' table, as the report has it, in lines."""
    source = (info.get("timing") or {}).get("source", "closed loop")
    found = answers([c for c in cases if c.get("solver")], spec.laps, spec.budget_ms, source,
                    info.get("replays") or {})
    print(f"best last lap with every call inside {spec.budget_ms:g} ms ({source} timing, "
          "measured on this machine):")
    for a in found:
        head = f"  {a.solver}/{a.form}/{a.constraints}: "
        if a.entry is None or a.timing is None or a.lap_s is None:
            print(f"{head}none ({a.why_none})")
            continue
        print(f"{head}{a.lap_s:.2f} s at {config(a.entry)}; p99 {a.timing.p99_ms:.1f} ms, "
              f"max {a.timing.max_ms:.1f} ms")


def _grid(args: argparse.Namespace) -> tuple[Path, BudgetSpec, dict[str, dict[str, Any]]]:
    """Where the map writes, its grid and its solver settings: new, or stored."""
    for name, value in vars(args).items():
        if isinstance(value, list) and name != "set":  # argparse's value of ``--opt=--``
            raise UsageError(f"--{name.replace('_', '-')} needs a value, got '--'")
    if args.resume is None:
        return args.out or OUT, spec_of(args), opt.settings(args.set or [])
    opt.no_grid_options(args, GRID, "the map")
    return (args.resume, *stored_spec(args.resume))


def spec_of(args: argparse.Namespace) -> BudgetSpec:
    """The grid the options ask for; every value checked, one line for the first fault.

    With ``--quick`` each value of :data:`QUICK` applies unless its option is given.
    """
    if args.solvers is None:
        raise UsageError("budget needs --solvers")
    base: dict[str, Any] = {"horizons": HORIZONS, "safe_set_points": SAFE_SET_POINTS,
                            "safe_set_laps": SAFE_SET_LAPS, "forms": FORMS,
                            "track": DEFAULTS.track, "laps": DEFAULTS.laps,
                            **(QUICK if args.quick else {})}
    numbers = {name: base[name] if getattr(args, name) is None else
               opt.whole_numbers(getattr(args, name), name.replace("_", "-"), most)
               for name, most in (("horizons", GRID_LIMITS["horizon"]),
                                  ("safe_set_points", GRID_LIMITS["safe_set_points"]),
                                  ("safe_set_laps", GRID_LIMITS["safe_set_laps"]))}
    track_name = args.track or base["track"]
    track = load_track(track_name)  # a bad track is an error now, not in a worker
    spec = BudgetSpec(
        solvers=tuple(opt.solvers(args.solvers)),
        budget_ms=BUDGET_MS if args.budget_ms is None else _budget(args.budget_ms),
        forms=tuple(base["forms"]) if args.forms is None else
        tuple(opt.choices(args.forms, FORMS, "forms")),
        constraints=DEFAULTS.constraints if args.constraints is None else
        tuple(opt.choices(args.constraints, CONSTRAINTS, "constraints")),
        track=track_name, laps=args.laps or base["laps"], quick=args.quick, **numbers)
    check_grid(spec)
    check_tracks([track], spec.constraints)
    return spec


def _budget(value: float) -> float:
    if value > MAX_BUDGET_MS:
        raise UsageError(f"--budget-ms must be at most {MAX_BUDGET_MS:g} (an hour), got "
                         f"{value:g}")
    return value
