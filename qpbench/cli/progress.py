"""Progress of a run: a rich progress bar per case on a terminal, log lines elsewhere.

Nothing here prompts; without a terminal (CI, a pipe, a file) each finished lap is one
log line on stderr.
"""

from __future__ import annotations

import logging
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

log = logging.getLogger("qpbench")
OnLap = Callable[[Any, Any, int], None]


class RunProgress:
    """Reports each case's laps as they finish."""

    def __init__(self, quiet: bool, terminal: bool | None = None,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.quiet = quiet
        self.terminal = sys.stderr.isatty() if terminal is None else terminal
        self._bar: Progress | None = None
        self._clock = clock

    @contextmanager
    def running(self) -> Iterator[RunProgress]:
        """Show the bars while the cases run."""
        if self.quiet or not self.terminal:
            yield self
            return
        self._bar = Progress(TextColumn("{task.description}"), BarColumn(),
                             MofNCompleteColumn(), TextColumn("laps"), TimeElapsedColumn(),
                             TextColumn("left"), TimeRemainingColumn(),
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
            return _LapLog(laps, self._clock)
        bar = self._bar
        task = bar.add_task(case.id, total=laps, last="")

        def on_lap(case: Any, lap: Any, number: int) -> None:
            bar.update(task, completed=number, last=f"{_lap_time(lap)}, "
                                                     f"{lap.max_excursion_m:.3f} m out")
        return on_lap


def _lap_time(lap: Any) -> str:
    """A finished lap's time; for one that did not finish, how long it flew and why not."""
    if getattr(lap, "completed", True):
        return f"{lap.lap_time_s:.2f} s"
    return f"not finished after {lap.lap_time_s:.2f} s ({lap.reason})"


class _LapLog:
    """One log line per finished lap: ``lap k of N``, with the case's time left.

    From the second lap on, the estimate is the mean of the case's laps so far; its clock
    starts at its first lap, as a case may wait in a queue behind others.
    """

    def __init__(self, laps: int, clock: Callable[[], float]) -> None:
        self.laps = laps
        self.clock = clock
        self.first: tuple[int, float] | None = None

    def __call__(self, case: Any, lap: Any, number: int) -> None:
        now = self.clock()
        if self.first is None:
            self.first = (number, now)
        log.info("%s lap %d of %d: %s, %.3f m outside%s", case.id, number, self.laps,
                 _lap_time(lap), lap.max_excursion_m, self._left(number, now))

    def _left(self, number: int, now: float) -> str:
        assert self.first is not None
        done, since = number - self.first[0], now - self.first[1]
        if number >= self.laps or done < 1:
            return ""
        return f" (about {_duration(since / done * (self.laps - number))} left)"


def _duration(seconds: float) -> str:
    """``40 s``, ``3 min``, ``1.5 h``: a rough duration."""
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 5400:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"
