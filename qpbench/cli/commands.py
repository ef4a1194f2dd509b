"""The small subcommands: ``list``, ``report``, ``export``, ``compare`` and ``history``."""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path
from typing import TextIO

from formulations.forms import FORMS
from qpbench.errors import QPBenchError, UsageError
from qpbench.measure.trace import export_qp, load_trace
from qpbench.report import figures, lap_figures
from qpbench.report import history as trend
from qpbench.report.budget import is_budget, write_budget_report
from qpbench.report.compare import Comparison, Limits, compare, github_benchmark
from qpbench.report.markdown import write_report
from qpbench.report.timing_check import find_timing, load_timing
from qpbench.report.tradeoff import is_tradeoff, write_tradeoff_report
from qpbench.results.files import load_results
from qpbench.results.outdir import check_target
from qpbench.solvers import available, backend_class, known
from qpbench.untrusted import shown
from qpbench.world.track_file import load_track


def list_backends(args: argparse.Namespace) -> int:
    """``qpbench list``: every backend, installed or not, with what installs it."""
    installed = set(available())
    rows = [("backend", "version", "modes", "warm start", "update", "data", "forms", "install")]
    for name in known():
        if name not in installed:
            rows.append((name, "not installed", "", "", "", "", "", _install_hint(name)))
            continue
        cls = backend_class(name)
        caps = cls.capabilities
        warm = "primal+dual" if caps.warm_dual else "primal" if caps.warm_primal else "no"
        rows.append((name, cls.version(), ",".join(caps.modes), warm,
                     "".join(sorted(caps.update)) or "-", "sparse" if caps.sparse else "dense",
                     ",".join(f for f in FORMS if f in caps.forms), "installed"))
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    for row in rows:
        print("  ".join(cell.ljust(w) for cell, w in zip(row, widths)).rstrip())
    print()
    print("modes: cold (fresh setup each step), warm (fresh setup + the previous plan as a "
          "hint), hot (one workspace updated in place)")
    print("update: what a hot workspace takes in place each step: A (the constraint "
          "matrix's values), P (the cost matrix's), l and u (the row bounds), q (the linear "
          "cost); '-' is none")
    print("a plain qpsolvers name without a native backend (scs) picks 'qpsolvers:scs'")
    return 0


def _install_hint(name: str) -> str:
    """What installs a backend that is missing."""
    try:
        backend_class(name)
    except QPBenchError as exc:
        return str(exc).split(": ", 1)[-1]
    return ""


def report(args: argparse.Namespace) -> int:
    """``qpbench report DIR`` (a run's report, a tradeoff's or a budget map's)."""
    write = write_tradeoff_report if is_tradeoff(args.dir) else \
        write_budget_report if is_budget(args.dir) else write_report
    print(f"report: {write(args.dir)}")
    return 0


def _output_file(path: Path, overwrite: bool) -> None:
    """Refuse an ``--out`` file that cannot be written, or that exists (unless ``overwrite``).

    Checked before any work, so that a command fails in one line before it has done any;
    a file of the user's is never replaced unasked.
    """
    check_target(path, "--out", replace=overwrite)


HISTORY_FIGURE = "qpbench-history.png"
"""The figure ``qpbench history`` draws without ``--out``, in the current directory."""


def written(path: Path, asked: bool) -> str:
    """``path`` for the line saying it was written; where no ``--out`` named it, also where.

    A file written where the user did not ask (the current directory) is said so, with
    the directory in full, on the command's one line.
    """
    if asked:
        return shown(path)
    return f"{shown(path)} (in the current directory {shown(Path.cwd())}; --out chooses)"


def export(args: argparse.Namespace) -> int:
    """``qpbench export TRACE --step K --out FILE``."""
    _output_file(args.out, args.overwrite)
    export_qp(load_trace(args.trace), args.step, args.out)
    print(f"wrote QP {args.step} of {args.trace} to {args.out}")
    return 0


def file_stem(name: str) -> str:
    """``name`` made a safe file name: letters, digits, ``-`` and ``_``, never a path.

    A track's name is its file's content: ``../x`` must not choose where qpbench writes.
    """
    stem = "_".join(re.findall(r"[A-Za-z0-9_-]+", name))[:100].lstrip("-")
    return stem or "track"


def compare_runs(args: argparse.Namespace) -> int:
    """``qpbench compare BASE NEW``: exit 1 on a regression, in either format.

    With ``--format github`` the JSON goes to stdout (for github-action-benchmark) and
    the verdict to stderr, so that the exit code and the file are both there.
    """
    limits = Limits(args.max_slowdown, args.lap_tol, args.iter_tol, args.excursion_tol,
                    args.timing, args.timing_limit)
    base, new = load_results(args.base), load_results(args.new)
    timings = [None if (found := find_timing(path)) is None else load_timing(found)
               for path in (args.base, args.new)]
    result = compare(base, new, limits, *timings)
    if args.format == "github":
        print(github_benchmark(new, timings[1]))
        _verdict(result, sys.stderr)
    else:
        for line in result.lines:
            print(line)
        _verdict(result, sys.stdout)
    return 1 if result.regressions else 0


def _verdict(result: Comparison, stream: TextIO) -> None:
    """The improvements, then the regressions (or that there is none), on ``stream``."""
    if result.improvements:
        print(f"{len(result.improvements)} improvement(s) (not a failure; the baseline "
              "is out of date):", file=stream)
        for line in result.improvements:
            print(f"  {line}", file=stream)
    if result.regressions:
        print(f"{len(result.regressions)} regression(s):", file=stream)
        for line in result.regressions:
            print(f"  {line}", file=stream)
    else:
        print("no regression", file=stream)


def history_trend(args: argparse.Namespace) -> int:
    """``qpbench history DIR...``: a metric's trend, as a table and a figure."""
    out = args.out if args.out is not None else Path(HISTORY_FIGURE)
    if out.suffix[1:].lower() not in figures.image_formats():
        raise UsageError(f"--out {shown(out)}: a trend is drawn as "
                         f"{', '.join(figures.image_formats())}; name a file ending in one")
    _output_file(out, args.overwrite)
    h = trend.history(args.dirs, args.metric)
    for line in trend.table(h):
        print(line)
    print(f"drawn in {written(trend.draw(h, out), args.out is not None)}")
    return 0


def draw_track(args: argparse.Namespace) -> int:
    """``qpbench track FILE``: validate, describe and draw a track."""
    if args.out is not None and args.out.suffix[1:].lower() not in figures.image_formats():
        raise UsageError(f"--out {shown(args.out)}: a track is drawn as "
                         f"{', '.join(figures.image_formats())}; name a file ending in one")
    track = load_track(args.file)
    out = args.out if args.out is not None else Path(f"{file_stem(track.name)}.png")
    _output_file(out, args.overwrite)
    lap_figures.track_3d(track, [], {}, None, out)
    arcs = sum(1 for seg in track.segments if seg.is_arc)
    print(f"track {shown(track.name)}: {track.length:.2f} m, {len(track.segments)} segments "
          f"({arcs} arcs), tube {track.width:g} x {track.height:g} m, closes; drawn in "
          f"{written(out, args.out is not None)}")
    return 0


COMMANDS = {"list": list_backends, "report": report, "export": export,
            "compare": compare_runs, "history": history_trend, "track": draw_track}
