"""The ``qpbench`` command: thin argparse subcommands over the library.

``qpbench [run] ...`` runs the paper's experiment; ``qpbench list`` shows the backends.
Bad input gets one line on stderr and exit code 2; nothing here prompts.
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path
from typing import Any

from qpbench.cli import options as opt
from qpbench.cli.budget import budget
from qpbench.cli.commands import COMMANDS
from qpbench.cli.optimal import optimal_command
from qpbench.cli.parser import SUBCOMMANDS, SWEEP_OUT, build_parser
from qpbench.cli.pipes import readers_may_leave
from qpbench.cli.runner import run_command
from qpbench.cli.signals import interrupted, interrupts_raised
from qpbench.cli.tradeoff import merge, tradeoff
from qpbench.errors import QPBenchError, UsageError
from qpbench.measure.replay import run_replay
from qpbench.report.markdown import write_report
from qpbench.results.files import load_results
from qpbench.results.inputs import stored_track_file
from qpbench.results.outdir import check_fresh, claim
from qpbench.run.sweep import sweep_command
from qpbench.solvers import MODES, PROFILES
from qpbench.untrusted import escaped, shown


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``qpbench`` command.

    A reader of its output that goes away (``qpbench list | head -1``) ends nothing: the
    rest of the output is dropped and the command ends as it would have
    (:mod:`qpbench.cli.pipes`).
    """
    with readers_may_leave():
        return _main(argv)


def _main(argv: list[str] | None) -> int:
    argv = _with_default_command(list(sys.argv[1:] if argv is None else argv))
    parser = build_parser()
    nul = next((a for a in argv if "\x00" in a), None)
    if nul is not None:  # no path holds one, and the system refuses it (a ValueError)
        print(f"qpbench: error: the argument {shown(nul)} holds a NUL character",
              file=sys.stderr)
        return 2
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s", stream=sys.stderr)
    if hasattr(sys.stdout, "reconfigure"):  # a line as soon as a case ends, even in a pipe
        sys.stdout.reconfigure(line_buffering=True)
    try:
        if args.command == "run" and args.resume is not None:
            args = _resumed(parser, argv, args.resume)
        with interrupts_raised():
            return _dispatch(args, argv)
    except QPBenchError as exc:
        print(f"qpbench: error: {escaped(str(exc))}", file=sys.stderr)
        return 2
    except OSError as exc:  # a file or directory the command writes: full, read-only, gone
        where = f": {shown(exc.filename)}" if exc.filename else ""
        print(f"qpbench: error: {escaped(str(exc.strerror or exc))}{where}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:  # Ctrl-C, or SIGTERM (qpbench.cli.signals)
        return interrupted(exc, args.command)


def _with_default_command(argv: list[str]) -> list[str]:
    """``argv`` with ``run`` in front unless it names a subcommand or asks for help."""
    if not argv or (argv[0] not in SUBCOMMANDS and argv[0] not in ("-h", "--help", "--version")):
        return ["run", *argv]
    return argv


def _dispatch(args: argparse.Namespace, argv: list[str]) -> int:
    """Run the subcommand ``args`` names; its exit code."""
    if args.command in COMMANDS:
        return COMMANDS[args.command](args)
    if args.command == "sweep":
        return _sweep(args, argv)
    if args.command == "replay":
        return _replay(args, argv)
    if args.command == "tradeoff":
        return tradeoff(args, argv)
    if args.command == "merge":
        return merge(args, argv)
    if args.command == "budget":
        return budget(args, argv)
    if args.command == "optimal":
        return optimal_command(args, argv)
    return run_command(args, argv)


def _replay(args: argparse.Namespace, argv: list[str]) -> int:
    """``qpbench replay TRACE``: solve the recorded sequence with each backend."""
    return run_replay(args.trace, args.out, argv, opt.solvers(args.solvers),
                      opt.choices(args.modes, MODES, "modes"),
                      opt.choices(args.profiles, PROFILES, "profiles"),
                      opt.settings(args.set), args.repeats, print, overwrite=args.overwrite)


def _sweep(args: argparse.Namespace, argv: list[str]) -> int:
    """``qpbench sweep FILE`` (or ``--resume DIR``): run the grid, then write its report.

    ``--out`` is claimed as a run claims it: locked while the sweep runs, and refused
    when it holds anything but a run's results that ``--overwrite`` replaces. A resumed
    sweep takes its grid and settings from its results: a file, ``--set`` or
    ``--overwrite`` beside ``--resume`` is refused.
    """
    out = _sweep_out(args)
    settings = opt.settings(args.set)
    with claim(out):
        if args.resume is None:
            check_fresh(out, args.overwrite, ())
        code = sweep_command(args.file, out, argv, args.jobs, args.scheduler, settings,
                             args.overwrite, print, args.case_timeout, args.solve_timeout)
        print(f"report: {write_report(out)}")
    return code


def _sweep_out(args: argparse.Namespace) -> Path:
    """The sweep's directory: ``--out`` (default ./qpbench-sweep), or the one resumed."""
    if args.resume is None:
        if args.file is None:
            raise UsageError("sweep needs a sweep file (or --resume DIR)")
        return args.out or Path(SWEEP_OUT)
    given = [name for name, on in (("a sweep file", args.file is not None),
                                   ("--set", bool(args.set)), ("--overwrite", args.overwrite),
                                   ("another --out", args.out is not None
                                    and not _same_dir(args.out, args.resume))) if on]
    if given:
        raise UsageError(f"sweep --resume DIR takes no {given[0]}: the sweep goes on with "
                         "its own grid and settings")
    return args.resume


def _resumed(parser: argparse.ArgumentParser, argv: list[str], out: Path) -> argparse.Namespace:
    """The options of the run in ``out``, to finish it: its stored ``qpbench run`` command."""
    others = _other_options(argv[1:], out)
    if others:
        raise UsageError(f"--resume DIR takes no other options (got {' '.join(others)}): "
                             "the run goes on with its own")
    meta = load_results(out).get("meta")
    stored = _stored_run(out, meta)
    if any("\x00" in a for a in stored):
        raise UsageError(f"the run in {shown(out)} stores a command holding a NUL character")
    args = parser.parse_args([*stored, "--out", str(out)])
    args.resume, args.overwrite = out, False
    args.track = stored_track_file(meta, args.track) or args.track  # from any directory
    args.plant_file = _stored_plant_file(meta, args.plant_file)
    _check_stored_record(args.record, out)
    return args


def _stored_plant_file(meta: Any, given: Path | None) -> Path | None:
    """The plant file a run stored as an absolute path, so that it resumes from anywhere."""
    inputs = meta.get("inputs") if isinstance(meta, dict) else None
    stored = inputs.get("plant_file") if isinstance(inputs, dict) else None
    return Path(stored) if given is not None and isinstance(stored, str) else given


def _check_stored_record(record: Path | None, out: Path) -> None:
    """Refuse a stored ``--record`` outside the run directory: a file must not choose.

    The stored command is the results file's content; resuming it may write the trace
    again, so only a path inside the run's own directory is taken from it.
    """
    if record is not None and not record.resolve().is_relative_to(out.resolve()):
        raise UsageError(f"the run in {shown(out)} records its trace to {shown(record)}, "
                         "outside its directory: resuming it would write there; run it again "
                         "instead")


def _other_options(tokens: list[str], out: Path) -> list[str]:
    """``tokens`` (after ``run``) but ``--resume DIR`` and an ``--out`` naming DIR too.

    Taken by position, not compared as text, so that ``DIR/`` and ``./DIR`` are DIR;
    a unique abbreviation (``--res``) is argparse's and counts as the option.
    """
    others, skip = [], False
    for i, token in enumerate(tokens):
        if skip:
            skip = False
            continue
        name, eq, value = token.partition("=")
        if _names("--resume", name):
            skip = not eq
            continue
        given = value if eq else (tokens[i + 1] if i + 1 < len(tokens) else "")
        if _names("--out", name) and given and _same_dir(Path(given), out):
            skip = not eq
            continue
        others.append(token)
    return others


def _names(option: str, token: str) -> bool:
    """Whether ``token`` is ``option`` or an abbreviation of it that argparse took."""
    return len(token) > 2 and token.startswith("--") and option.startswith(token)


def _same_dir(a: Path, b: Path) -> bool:
    return a.resolve() == b.resolve()


def _stored_run(out: Path, meta: Any) -> list[str]:
    """The arguments of the ``qpbench run`` command stored in ``meta``, ``out``'s metadata.

    Only a run is resumed: a stored command that is not a list of text starting with
    ``qpbench run`` (a sweep's, or a damaged one) is refused in one line.
    """
    command = meta.get("command") if isinstance(meta, dict) else None
    if not (isinstance(command, list) and all(isinstance(a, str) for a in command)
            and command[:2] == ["qpbench", "run"]):
        begins = repr(command[:2] if isinstance(command, list) else command)[:60]
        raise UsageError(f"{shown(out)} holds no resumable run: its stored command is not "
                         f"'qpbench run ...' (it begins {begins})")
    return command[1:]


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
