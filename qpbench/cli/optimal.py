"""``qpbench optimal``: the time-optimal lap of a track, the yardstick of LMPC's laps."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from qpbench.cli import options as opt
from qpbench.cli.commands import written
from qpbench.control.optimal import Reference, Solve
from qpbench.control.scenario import CONSTRAINTS, SAFE_MARGIN_M, ConstraintForm, World
from qpbench.errors import UsageError
from qpbench.results.files import load_results
from qpbench.results.optimal_file import FILE_NAME
from qpbench.results.outdir import check_target
from qpbench.run.optimal import (
    REFERENCE_LAPS,
    REFERENCE_SOLVER,
    best_lmpc_lap,
    centreline_lap,
    flown_lmpc_lap,
    optimal_lap,
    save_optimal,
)
from qpbench.untrusted import shown
from qpbench.world.drone import DroneModel
from qpbench.world.plant_file import load_plant
from qpbench.world.track import Track
from qpbench.world.track_file import load_track, parse_track


def add_parser(sub: Any) -> None:
    """``qpbench optimal [--track T] [--plant P [--plant-file F]] [--from DIR] [--out FILE]``."""
    opt_ = sub.add_parser("optimal", help="the time-optimal lap of a track (CasADi + IPOPT)")
    opt_.add_argument("--track", default=None,
                      help="a bundled track name or a TOML file (default: the run's with "
                           "--from, else paper)")
    opt_.add_argument("--from", dest="run_dir", type=Path, default=None, metavar="DIR",
                      help="start from the fastest LMPC lap of the run in DIR (default: fly "
                           "LMPC here)")
    opt_.add_argument("--plant", default="affine", metavar="PLANT",
                      help="what the lap is flown on: affine (the paper's model, its state box "
                           "and input bounds) or nonlinear (the nonlinear plant within its "
                           "tilt, tilt-rate and thrust bounds); default affine")
    opt_.add_argument("--plant-file", type=Path, default=None, metavar="FILE",
                      help="the nonlinear plant's parameters, TOML (default: the bundled "
                           "nonlinear.toml)")
    opt_.add_argument("--laps", type=opt.positive_int, default=None,
                      help=f"without --from, the LMPC laps flown for a start (affine plant; "
                           f"default {REFERENCE_LAPS})")
    opt_.add_argument("--solver", default=None,
                      help=f"without --from, the backend of those laps (affine plant; default "
                           f"{REFERENCE_SOLVER})")
    opt_.add_argument("--out", type=Path, default=None, metavar="FILE",
                      help=f"the lap's file (default DIR/{FILE_NAME} with --from, where the "
                           f"report finds it, else ./{FILE_NAME})")
    opt_.add_argument("--constraints", choices=CONSTRAINTS, default="paper",
                      help="the tube the lap keeps to: paper (the true tube, default) or safe "
                           f"({SAFE_MARGIN_M:g} m inside it, where the safe form flies)")
    opt_.add_argument("--overwrite", action="store_true", help="replace the file if it exists")


def optimal_command(args: argparse.Namespace, argv: list[str]) -> int:
    """Search the lap, check it, write it and say how it compares with its reference."""
    track = _track(args)
    out = args.out or (args.run_dir or Path(".")) / FILE_NAME
    check_target(out, "--out", replace=args.overwrite)
    plant = load_plant(args.plant, DroneModel.paper(), args.plant_file)
    if plant is not None and args.run_dir is None:
        _no_lmpc_start(args)
    world = World(track, plant=plant)
    reference = _reference(args, world)
    print(f"start: {reference.source}, {reference.steps} steps")
    margin = ConstraintForm.named(args.constraints).margin
    lap, check = optimal_lap(world, reference, _show, margin)
    save_optimal(out, world, lap, check, reference, ["qpbench", *argv], margin)
    fewest = (f"{lap.unreached} do not reach" if lap.unreached is not None
              else "not shown to be the fewest")
    on = ("" if plant is None else f" on the {plant.name} plant") + \
        (f", {margin:g} m inside the tube" if margin else "")
    print(f"optimal lap of {shown(track.name)}{on}: {lap.lap_time_s:.2f} s ({lap.steps} steps; "
          f"{fewest}), {reference.steps - lap.steps} steps faster than its start")
    print(f"check: model defect {check.defect:.1e}, input excess {check.input_excess:.1e}, "
          f"state excess {check.state_excess:.1e}, outside the tube {check.tube_excess_m:.1e} m")
    print(f"wrote {written(out, args.out is not None or args.run_dir is not None)}")
    return 0


def _reference(args: argparse.Namespace, world: World) -> Reference:
    """The search's start: the run's best LMPC lap, else LMPC flown here or the centreline."""
    if args.run_dir is not None:
        return best_lmpc_lap(args.run_dir, world)
    if world.plant is not None:
        return centreline_lap(world)
    laps, solver = args.laps or REFERENCE_LAPS, args.solver or REFERENCE_SOLVER
    print(f"flying {laps} LMPC laps with {solver} for a first guess")
    return flown_lmpc_lap(world, laps, opt.solvers(solver)[0])


def _no_lmpc_start(args: argparse.Namespace) -> None:
    """Refuse --laps and --solver on the nonlinear plant: they fly LMPC on the affine model."""
    given = [name for name, value in (("--laps", args.laps), ("--solver", args.solver))
             if value is not None]
    if given:
        raise UsageError(f"{' and '.join(given)} fly LMPC laps of the affine model for a "
                         f"start; the nonlinear plant starts from the centreline, or from "
                         f"a run of it with --from DIR")


def _show(solve: Solve) -> None:
    print(f"  {solve.steps} steps, {solve.objective}: {solve.progress_m:.3f} m ({solve.status}, "
          f"{solve.iterations} iterations, {solve.seconds:.1f} s)")


def _track(args: argparse.Namespace) -> Track:
    """The track: the run's with ``--from`` (a ``--track`` must then name the same)."""
    if args.run_dir is None:
        return load_track(args.track or "paper")
    meta = load_results(args.run_dir).get("meta", {})
    stored = meta.get("track") if isinstance(meta, dict) else None
    if not isinstance(stored, dict):
        if args.track is not None:
            return load_track(args.track)
        raise UsageError(f"{shown(args.run_dir)} does not store its track; give --track")
    track = parse_track(stored, f"'{args.run_dir}/results.json' (meta.track)")
    given = None if args.track is None else load_track(args.track)
    if given is not None and given.as_data() != track.as_data():  # by content, not name
        same = " (of its name, other geometry)" if given.name == track.name else ""
        raise UsageError(f"--track {shown(args.track)} is not the track of the run in "
                         f"{shown(args.run_dir)} ({shown(track.name)}){same}")
    return track
