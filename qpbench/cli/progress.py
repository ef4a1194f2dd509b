"""Progress of a run: a rich progress bar per case on a terminal, log lines elsewhere.

Nothing here prompts; without a terminal (CI, a pipe, a file) each finished lap is one
log line on stderr.
"""

from __future__ import annotations

import logging
import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

log = logging.getLogger("qpbench")
OnLap = Callable[[Any, Any, int], None]


class RunProgress:
    """Reports each case's laps as they finish."""

    def __init__(self, quiet: bool, terminal: bool | None = None) -> None:
        self.quiet = quiet
        self.terminal = sys.stderr.isatty() if terminal is None else terminal
        self._bar: Progress | None = None

    @contextmanager
    def running(self) -> Iterator[RunProgress]:
        """Show the bars while the cases run."""
        if self.quiet or not self.terminal:
            yield self
            return
        self._bar = Progress(TextColumn("{task.description}"), BarColumn(),
                             MofNCompleteColumn(), TextColumn("laps"), TimeElapsedColumn(),
                             TextColumn("{task.fields[last]}"),
                             console=Console(stderr=True), transient=False)
        with self._bar:
            yield self
        self._bar = None

    def say(self, text: str) -> None:
        """A line of the run's output (above the bars while they show)."""
        if self._bar is not None:
            self._bar.console.print(text, markup=False, highlight=False)
        else:
            print(text)

    def case(self, case: Any, laps: int) -> OnLap | None:
        """The lap callback of one case (None when quiet)."""
        if self.quiet:
            return None
        if self._bar is None:
            return _log_lap
        bar = self._bar
        task = bar.add_task(case.id, total=laps, last="")

        def on_lap(case: Any, lap: Any, number: int) -> None:
            bar.update(task, completed=number, last=f"{lap.lap_time_s:.2f} s, "
                                                     f"{lap.max_excursion_m:.3f} m out")
        return on_lap


def _log_lap(case: Any, lap: Any, number: int) -> None:
    log.info("%s lap %d: %.2f s, %.3f m outside", case.id, number, lap.lap_time_s,
             lap.max_excursion_m)
