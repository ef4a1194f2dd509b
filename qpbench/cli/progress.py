"""Progress of a run: one live line per case on a terminal, log lines elsewhere.

Nothing here prompts; without a terminal (CI, a pipe, a file) each finished lap is one
log line on stderr. On a terminal each case's line fits the terminal's width
(:func:`status_line`): the case's id, a bar, its laps, the time it has flown, the time it
has left and its last lap, the least useful dropped first where they do not all fit.

The time left comes from the laps the case has flown, from its first lap on: a case
starts flying when a worker takes it, which with ``--jobs N`` is when an earlier case
ends (the workers take the cases in order, :func:`qpbench.run.isolation.run_parallel`).
"""

from __future__ import annotations

import logging
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

from rich.console import Console
from rich.progress import Progress, ProgressColumn, Task
from rich.text import Text

log = logging.getLogger("qpbench")
OnLap = Callable[[Any, Any, int], None]
ELLIPSIS = "…"
MIN_ID = 12
"""The fewest characters a case's id is cut to before the line gives up a column."""
MIN_LAST = 14
"""The fewest characters of the last lap's text worth showing, cut."""
MIN_BAR = 10
"""The narrowest bar worth drawing."""


@dataclass
class CaseClock:
    """When one case started flying and how far it has come."""

    laps: int
    start: float | None = None
    start_lap: int = 0
    """The laps it had flown when :attr:`start` was taken (0 unless it was timed late)."""
    done: int = 0
    last_at: float | None = None
    last: str = ""
    end: float | None = None
    """When the case ended (its time flown stops there)."""

    def lap(self, number: int, now: float, text: str) -> None:
        """Lap ``number`` ended at ``now``."""
        if self.start is None or number <= self.done:
            # no word of its start, or its laps counted again (a case flown again guarded
            # after a hang): time it from this lap on
            self.start, self.start_lap = now, number
        self.done, self.last_at, self.last = number, now, text

    def elapsed(self, now: float) -> float | None:
        """Seconds the case has flown (None while it waits for a worker)."""
        if self.start is None:
            return None
        return max(0.0, (now if self.end is None else self.end) - self.start)

    def left(self, now: float) -> float | None:
        """Seconds it has left: its laps so far, each as long as their mean, counted down."""
        timed = self.done - self.start_lap
        if (self.start is None or self.last_at is None or self.end is not None
                or self.done >= self.laps or timed < 1):
            return None
        per_lap = (self.last_at - self.start) / timed
        return max(0.0, per_lap * (self.laps - self.done) - (now - self.last_at))


def clock_text(seconds: float) -> str:
    """``0:03:07``: hours, minutes and seconds."""
    s = int(seconds + 0.5)
    return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}"


def abbreviate(case_id: str, room: int) -> str:
    """A case's id in at most ``room`` characters: its head and its last part, cut between."""
    if len(case_id) <= room:
        return case_id
    tail = case_id.rsplit("/", 1)[-1] if "/" in case_id else ""
    keep = min(len(tail) + 1, (room - 1) // 2) if tail else 0
    return cut(case_id[: len(case_id) - keep], room - keep) + case_id[len(case_id) - keep:]


def cut(text: str, room: int) -> str:
    """``text`` in at most ``room`` characters, an ellipsis where it was cut."""
    if len(text) <= room:
        return text
    return text[: max(room - 1, 0)] + ELLIPSIS if room > 0 else ""


def _bar(done: int, total: int, width: int) -> str:
    filled = 0 if total <= 0 else round(width * min(done, total) / total)
    return "━" * filled + "─" * (width - filled)


def status_line(case_id: str, done: int, total: int, elapsed: float | None,
                left: float | None, last: str, width: int) -> str:
    """One case's progress in at most ``width`` characters.

    ``ID BAR 3/30 laps 0:04:10 0:37:30 left 56.05 s, 0.000 m out``: the case, a bar, its
    laps, the time it has flown, the time it has left, its last lap. Where they do not all
    fit, the least useful goes first: the bar, then the last lap (cut, then dropped); then
    the id is cut (to :data:`MIN_ID` at most), then the time flown and the time left go.
    """
    laps = f"{done}/{total} laps"
    left_text = ("done" if done >= total else
                 f"{clock_text(left)} left" if left is not None else "left ?")
    times = [laps, "queued" if elapsed is None else clock_text(elapsed), left_text]
    whole = " ".join([*times, last] if last else times)
    bar_room = width - len(case_id) - len(whole) - 2
    if bar_room >= MIN_BAR:
        return f"{case_id} {_bar(done, total, min(bar_room, 40))} {whole}"
    if last:
        last_room = width - len(case_id) - len(" ".join(times)) - 2
        if last_room >= min(len(last), MIN_LAST):
            return f"{case_id} {' '.join(times)} {cut(last, last_room)}"
    for fields in (times, [laps, left_text], [laps]):
        tail = " ".join(fields)
        room = width - len(tail) - 1
        if room >= min(len(case_id), MIN_ID):
            return f"{abbreviate(case_id, room)} {tail}"
    return cut(f"{case_id} {laps}", width)


class _LineColumn(ProgressColumn):
    """The whole of a case's line, fitted to the console's width at every refresh."""

    def __init__(self, console: Console, clock: Callable[[], float]) -> None:
        super().__init__()
        self.console, self.clock = console, clock

    def render(self, task: Task) -> Text:
        c: CaseClock = task.fields["clock"]
        now = self.clock()
        return Text(status_line(task.description, c.done, c.laps, c.elapsed(now), c.left(now),
                                c.last, self.console.width - 1), no_wrap=True,
                    overflow="crop")


class RunProgress:
    """Reports each case's laps as they finish.

    ``slots`` is how many cases fly at once (``--jobs``): the first ``slots`` cases start
    when they are handed over, each later one when an earlier one ends (:meth:`finished`).
    """

    def __init__(self, quiet: bool, terminal: bool | None = None,
                 clock: Callable[[], float] = time.monotonic, slots: int = 1,
                 console: Console | None = None) -> None:
        self.quiet = quiet
        self.terminal = sys.stderr.isatty() if terminal is None else terminal
        self._bar: Progress | None = None
        self._clock = clock
        self._slots = max(1, slots)
        self._console = console
        self._waiting: list[CaseClock] = []
        self._flying = 0
        self._clocks: dict[str, CaseClock] = {}

    @contextmanager
    def running(self) -> Iterator[RunProgress]:
        """Show the lines while the cases run."""
        if self.quiet or not self.terminal:
            yield self
            return
        console = self._console or Console(stderr=True)
        self._bar = Progress(_LineColumn(console, self._clock), console=console,
                             transient=False)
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
        clock = self._clocks[case.id] = self._arm(CaseClock(laps))
        if self._bar is None:
            return _LapLog(clock, self._clock)
        bar = self._bar
        task = bar.add_task(case.id, total=laps, clock=clock)

        def on_lap(case: Any, lap: Any, number: int) -> None:
            clock.lap(number, self._clock(), f"{_lap_time(lap)}, {lap.max_excursion_m:.3f} m out")
            bar.update(task, completed=number)
        return on_lap

    def finished(self, case: Any) -> None:
        """A case ended: its time stops, a worker is free, and the next case waiting starts."""
        clock = self._clocks.get(case.id)
        if clock is not None and clock.end is None:
            clock.end = self._clock()
        if self._flying > 0:
            self._flying -= 1
        self._start_waiting()

    def _arm(self, clock: CaseClock) -> CaseClock:
        self._waiting.append(clock)
        self._start_waiting()
        return clock

    def _start_waiting(self) -> None:
        while self._waiting and self._flying < self._slots:
            self._waiting.pop(0).start = self._clock()
            self._flying += 1


def _lap_time(lap: Any) -> str:
    """A finished lap's time; for one that did not finish, how long it flew and why not."""
    if getattr(lap, "completed", True):
        return f"{lap.lap_time_s:.2f} s"
    return f"not finished after {lap.lap_time_s:.2f} s ({lap.reason})"


class _LapLog:
    """One log line per finished lap: ``lap k of N``, with the case's time left."""

    def __init__(self, clock: CaseClock, now: Callable[[], float]) -> None:
        self.clock, self.now = clock, now

    def __call__(self, case: Any, lap: Any, number: int) -> None:
        now = self.now()
        self.clock.lap(number, now, _lap_time(lap))
        left = self.clock.left(now)
        tail = "" if left is None else f" (about {_duration(left)} left)"
        log.info("%s lap %d of %d: %s, %.3f m outside%s", case.id, number, self.clock.laps,
                 _lap_time(lap), lap.max_excursion_m, tail)


def _duration(seconds: float) -> str:
    """``40 s``, ``3 min``, ``1.5 h``: a rough duration."""
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 5400:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"
