"""``qpbench tradeoff``: its options, and the command over :mod:`qpbench.run.tradeoff_run`.

``qpbench merge RUN RUN... --out DIR`` makes one map of tradeoffs flown in parts
(:mod:`qpbench.run.tradeoff_merge`).

``--quick`` is the preset CI runs (:data:`qpbench.run.tradeoff.QUICK`): each of its values
applies unless the option is given. ``--resume DIR`` goes on with the grid stored in DIR
and takes no grid option (where the points fly, ``--jobs`` and ``--scheduler``, may change).
"""

from __future__ import annotations

import argparse
from dataclasses import asdict
from pathlib import Path
from typing import Any

from formulations.forms import FORMS
from qpbench.cli import options as opt
from qpbench.control.scenario import CONSTRAINTS, check_tracks
from qpbench.errors import UsageError
from qpbench.report.tradeoff import write_tradeoff_report
from qpbench.results.outdir import check_dir_target, check_fresh, claim
from qpbench.run.cases import DEFAULTS, ON_FAILURE
from qpbench.run.tradeoff import (
    BUDGETS,
    DEFAULT_FORMS,
    LADDERS,
    QUICK,
    TOLERANCES,
    TradeoffSpec,
    check_grid,
    check_settings,
    parse_budgets,
    parse_tolerances,
    reference_solver,
)
from qpbench.run.tradeoff_merge import merge_tradeoffs
from qpbench.run.tradeoff_run import Execution, stored_spec, tradeoff_command
from qpbench.untrusted import shown
from qpbench.world.track_file import load_track

GRID = ("solvers", "tolerances", "budgets", "ladders", "constraints", "track", "laps", "quick",
        "reference", "on_failure", "forms", "horizon", "safe_set_points", "set", "out",
        "overwrite")
"""The options that make the grid or choose its directory (refused with ``--resume``)."""
OUT = Path("qpbench-tradeoff")
"""The default ``--out``."""


def add_tradeoff(sub: Any, jobs: Any) -> None:
    """``qpbench tradeoff``; ``jobs`` is the type of ``--jobs``."""
    tr = sub.add_parser("tradeoff", help="lap time against each solver's tolerance and "
                                         "iteration budget, with the solver in the loop")
    tr.add_argument("--solvers", default=None, help="comma-separated backends (needed)")
    tr.add_argument("--tolerances", default=None, help="the tolerance ladder (default "
                    f"{','.join(f'{t:g}' for t in TOLERANCES)})")
    tr.add_argument("--budgets", default=None, help="the ladder of iteration budgets per "
                    f"step (default {','.join(map(str, BUDGETS))})")
    tr.add_argument("--ladders", default=None, help=f"the ladder(s) to fly, of "
                    f"{', '.join(LADDERS)} (default both; a map flown in parts may fly one "
                    "per command, see qpbench merge)")
    tr.add_argument("--constraints", default=None, help="track constraint form(s): paper, "
                    f"safe (default {','.join(DEFAULTS.constraints)})")
    tr.add_argument("--forms", default=None, help=f"QP form(s) of {', '.join(FORMS)}: each "
                    "solver flies its ladders on those it takes (default "
                    f"{','.join(DEFAULT_FORMS)})")
    tr.add_argument("--track", default=None,
                    help=f"bundled name or TOML file (default {DEFAULTS.track})")
    tr.add_argument("--laps", type=opt.positive_int, default=None,
                    help=f"LMPC laps per point (default {DEFAULTS.laps})")
    tr.add_argument("--horizon", type=opt.int_up_to(1000, "steps"), default=None, metavar="N")
    tr.add_argument("--safe-set-points", type=opt.int_up_to(10_000, "states"), default=None,
                    metavar="K")
    tr.add_argument("--reference", default=None, metavar="SOLVER",
                    help="the exact reference's solver, at profile high (default: piqp, "
                         "else clarabel)")
    tr.add_argument("--on-failure", choices=ON_FAILURE, default=None,
                    help=f"what a failed step applies (default {DEFAULTS.on_failure})")
    tr.add_argument("--quick", action="store_true",
                    help=f"the CI preset: track {QUICK['track']}, {QUICK['laps']} laps, short "
                         "ladders (options given win)")
    add_execution(tr, jobs, "a solver setting the ladders leave alone, repeatable", OUT)


def add_execution(tr: argparse.ArgumentParser, jobs: Any, set_help: str, out: Path) -> None:
    """Where a grid's points fly, and where the results go (``tradeoff``, ``budget``).

    ``set_help`` says what ``--set`` may set; ``out`` is the default ``--out``.
    """
    tr.add_argument("--jobs", type=jobs, default=2, help="local worker processes (default 2)")
    tr.add_argument("--scheduler", default=None, metavar="ADDRESS",
                    help="a Dask distributed scheduler, tcp://HOST:PORT, instead of local jobs")
    tr.add_argument("--set", action="append", default=None, metavar="SOLVER.KEY=VALUE",
                    help=set_help)
    tr.add_argument("--out", type=Path, default=None,
                    help=f"output directory (default ./{out})")
    tr.add_argument("--resume", type=Path, default=None, metavar="DIR",
                    help="finish the interrupted grid in DIR, keeping its finished points")
    tr.add_argument("--overwrite", action="store_true", help="replace results in --out")
    tr.add_argument("--case-timeout", type=opt.timeout_s, default=DEFAULTS.case_timeout_s,
                    metavar="S", help="wall-clock limit of one point on the local pool")
    tr.add_argument("--solve-timeout", type=opt.timeout_s, default=DEFAULTS.solve_limit_s,
                    metavar="S", help="a step longer than S seconds gets its point flown "
                                      "again with guarded solves")


def add_merge(sub: Any) -> None:
    """``qpbench merge``."""
    mg = sub.add_parser("merge", help="one tradeoff map from maps flown in parts")
    mg.add_argument("parts", nargs="+", type=Path, metavar="RUN",
                    help="tradeoff directories (two or more) of one track, laps, reference "
                         "and machine")
    mg.add_argument("--out", type=Path, required=True, help="the merged map's directory")
    mg.add_argument("--overwrite", action="store_true", help="replace results in --out")
    mg.add_argument("--across-machines", action="store_true",
                    help="merge parts flown on different CPUs (laps and iterations compare; "
                         "each part's machine and the shared points' calls are recorded)")


def merge(args: argparse.Namespace, argv: list[str]) -> int:
    """``qpbench merge``: write the united map and its report."""
    parts: list[Path] = args.parts
    if len(parts) < 2:
        raise UsageError("merge needs two tradeoff directories or more")
    seen = [p.resolve() for p in parts]
    twice = next((p for i, p in enumerate(parts) if seen[i] in seen[:i]), None)
    if twice is not None:
        raise UsageError(f"merge: {shown(twice)} is given twice")
    if args.out.resolve() in seen:
        raise UsageError(f"merge: --out {shown(args.out)} is one of the parts; name a new "
                         "directory")
    with claim(args.out):
        check_dir_target(args.out / "figures", "the report's figures directory")
        check_fresh(args.out, args.overwrite, ("solves.csv", "laps.npz"))  # tables or none
        writer = merge_tradeoffs(parts, args.out, argv, args.across_machines)
        info = writer.meta["tradeoff"]
        left = sum(part["left_out"] for part in info["parts"])
        aside = f"; {left} case(s) of no part's grid left out" if left else ""
        print(f"merged {len(writer.cases)} of the united grid's {info['points']} points into "
              f"{writer.results_path} (tables: {info['tables']}{aside})")
        print(f"report: {write_tradeoff_report(args.out)}")
    return 0


def tradeoff(args: argparse.Namespace, argv: list[str]) -> int:
    """``qpbench tradeoff``: fly the grid (or finish it), then write its report."""
    resume = args.resume is not None
    out, spec, settings = _grid(args)
    with claim(out):
        check_dir_target(out / "figures", "the report's figures directory")
        if not resume:
            check_fresh(out, args.overwrite, ())
        how = Execution(args.jobs, args.scheduler, settings, args.case_timeout,
                        args.solve_timeout)
        tradeoff_command(spec, out, argv, how, print, resume)
        print(f"report: {write_tradeoff_report(out)}")
    return 0


def _grid(args: argparse.Namespace) -> tuple[Path, TradeoffSpec, dict[str, dict[str, Any]]]:
    """Where the tradeoff writes, its grid and its solver settings: new, or stored."""
    for name, value in vars(args).items():
        if isinstance(value, list) and name != "set":  # argparse's value of ``--opt=--``
            raise UsageError(f"--{name.replace('_', '-')} needs a value, got '--'")
    if args.resume is None:
        settings = opt.settings(args.set or [])
        check_settings(settings)
        return args.out or OUT, spec_of(args), settings
    opt.no_grid_options(args, GRID, "the tradeoff")
    return (args.resume, *stored_spec(args.resume))


def spec_of(args: argparse.Namespace) -> TradeoffSpec:
    """The grid the options ask for; every value checked, one line for the first fault.

    With ``--quick`` each value of :data:`QUICK` applies unless its option is given.
    """
    if args.solvers is None:
        raise UsageError("tradeoff needs --solvers")
    base: dict[str, Any] = {"tolerances": TOLERANCES, "budgets": BUDGETS,
                            **asdict(DEFAULTS), **(QUICK if args.quick else {})}
    pick = {name: getattr(args, name) if getattr(args, name) is not None else base[name]
            for name in ("track", "laps", "horizon", "safe_set_points", "on_failure")}
    track = load_track(pick["track"])  # a bad track is an error now, not in a worker
    spec = TradeoffSpec(
        solvers=tuple(opt.solvers(args.solvers)),
        tolerances=base["tolerances"] if args.tolerances is None else
        parse_tolerances(args.tolerances),
        budgets=base["budgets"] if args.budgets is None else parse_budgets(args.budgets),
        constraints=DEFAULTS.constraints if args.constraints is None else
        tuple(opt.choices(args.constraints, CONSTRAINTS, "constraints")),
        forms=DEFAULT_FORMS if args.forms is None else
        tuple(opt.choices(args.forms, FORMS, "forms")),
        ladders=LADDERS if args.ladders is None else
        tuple(opt.choices(args.ladders, LADDERS, "ladders")),
        reference=reference_solver(args.reference), quick=args.quick, **pick)
    check_grid(spec)
    check_tracks([track], spec.constraints)
    return spec
