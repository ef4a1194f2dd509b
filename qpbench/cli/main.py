"""The ``qpbench`` command: thin argparse subcommands over the library.

``qpbench [run] ...`` runs the paper's experiment; ``qpbench list`` shows the backends.
Bad input gets one line on stderr and exit code 2; nothing here prompts.
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

from qpbench.cli import options as opt
from qpbench.cli.commands import COMMANDS
from qpbench.cli.parser import SUBCOMMANDS, build_parser
from qpbench.cli.runner import run_command
from qpbench.errors import QPBenchError, UsageError
from qpbench.measure.replay import run_replay
from qpbench.report.markdown import write_report
from qpbench.results.files import load_results
from qpbench.run.sweep import sweep_command
from qpbench.solvers import MODES, PROFILES


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``qpbench`` command."""
    argv = _with_default_command(list(sys.argv[1:] if argv is None else argv))
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s", stream=sys.stderr)
    if hasattr(sys.stdout, "reconfigure"):  # a line as soon as a case ends, even in a pipe
        sys.stdout.reconfigure(line_buffering=True)
    try:
        if args.command == "run" and args.resume is not None:
            args = _resumed(parser, argv, args.resume)
        return _dispatch(args, argv)
    except QPBenchError as exc:
        print(f"qpbench: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # a file or directory the command writes: full, read-only, gone
        where = f": '{exc.filename}'" if exc.filename else ""
        print(f"qpbench: error: {exc.strerror or exc}{where}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("qpbench: interrupted; finished cases are saved", file=sys.stderr)
        return 130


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
    return run_command(args, argv)


def _replay(args: argparse.Namespace, argv: list[str]) -> int:
    """``qpbench replay TRACE``: solve the recorded sequence with each backend."""
    return run_replay(args.trace, args.out, argv, opt.solvers(args.solvers),
                      opt.choices(args.modes, MODES, "modes"),
                      opt.choices(args.profiles, PROFILES, "profiles"),
                      opt.settings(args.set), args.repeats, print)


def _sweep(args: argparse.Namespace, argv: list[str]) -> int:
    """``qpbench sweep FILE``: run the grid, then write its report."""
    code = sweep_command(args.file, args.out, argv, args.jobs, args.scheduler,
                         opt.settings(args.set), args.overwrite, print,
                         args.case_timeout, args.solve_timeout)
    print(f"report: {write_report(args.out)}")
    return code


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


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
