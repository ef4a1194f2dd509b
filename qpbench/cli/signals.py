"""Ctrl-C and SIGTERM stop every command, whatever native code is running.

A run stopped by Ctrl-C keeps every finished case (results are written after each one),
ends its workers and says so in one line, with exit code 130. SIGTERM, which is what
``kill``, ``timeout``, a CI runner or a service manager send, gets the same: while a
command runs, it is raised in the main thread as :class:`Terminated`, a
:class:`KeyboardInterrupt`, so it leaves through the same ``finally`` blocks (workers
killed) and ends with exit code 143, 128 + 15: what a shell reports for a process that
SIGTERM ended, so that a supervisor can tell it from Ctrl-C. A second SIGTERM while the
run winds down is ignored (SIGKILL still ends it, and its workers with it).

Both handlers note the signal (:mod:`qpbench.interrupts`) before they raise: native code
that catches the exception (CasADi's IPOPT turns it into a status) cannot lose it, since
every native call is followed by :func:`qpbench.interrupts.raise_pending`.
"""

from __future__ import annotations

import signal
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from types import FrameType

from qpbench import interrupts
from qpbench.interrupts import Terminated

__all__ = ["Terminated", "interrupted", "interrupts_raised"]


@contextmanager
def interrupts_raised() -> Iterator[None]:
    """Within the block, SIGTERM raises :class:`Terminated` and Ctrl-C ``KeyboardInterrupt``.

    Both are noted first, for :func:`qpbench.interrupts.raise_pending` (in the main thread
    only). The handlers before them are put back on the way out, so that a caller of the
    command's ``main`` (a test, a notebook) keeps its own; a SIGINT that is ignored (a
    background job's) or handled by the caller's own handler is left as it is.
    """
    if threading.current_thread() is not threading.main_thread():
        yield  # signals are the main thread's: nothing to install elsewhere
        return
    interrupts.clear()
    before = {signal.SIGTERM: signal.signal(signal.SIGTERM, _terminate)}
    if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
        before[signal.SIGINT] = signal.signal(signal.SIGINT, _interrupt)
    try:
        yield
    finally:
        for signum, handler in before.items():
            signal.signal(signum, handler)
        interrupts.clear()


def _terminate(signum: int, frame: FrameType | None) -> None:
    signal.signal(signal.SIGTERM, signal.SIG_IGN)  # once is enough: let the run wind down
    interrupts.note(signum)
    raise Terminated


def _interrupt(signum: int, frame: FrameType | None) -> None:
    interrupts.note(signum)
    raise KeyboardInterrupt


KEPT = {"run": "finished cases are saved", "sweep": "finished cases are saved",
        "tradeoff": "finished cases are saved", "budget": "finished cases are saved",
        "replay": "finished turns are saved",
        "optimal": "no lap is written"}
"""What an interrupted command keeps, as its one line says (the others keep nothing new)."""


def interrupted(exc: KeyboardInterrupt, command: str = "run") -> int:
    """Say that ``command`` stopped and what it kept; the exit code of a Ctrl-C or a SIGTERM."""
    how = " by SIGTERM" if isinstance(exc, Terminated) else ""
    kept = f"; {KEPT[command]}" if command in KEPT else ""
    print(f"qpbench: interrupted{how}{kept}", file=sys.stderr)
    return 128 + (signal.SIGTERM if isinstance(exc, Terminated) else signal.SIGINT)
