"""A reader that goes away is not an error: ``qpbench list | head -1`` ends quietly.

When the reader of stdout (or stderr) closes its end of the pipe, a write fails with
``EPIPE`` (Python ignores SIGPIPE, which would end the process). qpbench then sends what
it still prints to ``/dev/null`` and goes on to the end of its command, so that the
command's work (a run's files) and its exit code (``compare``'s 1 on a regression) are
what they would have been; nothing is said about the closed pipe, and the interpreter's
last flush at exit finds nothing to complain of.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any, TextIO


class ReaderMayLeave:
    """A text stream whose writes and flushes survive the reader closing the pipe."""

    def __init__(self, stream: TextIO) -> None:
        self._stream = stream
        self.gone = False
        """Whether the reader has left (what is written since goes nowhere)."""

    def write(self, text: str) -> int:
        """Write ``text``; once the reader has left, let it go."""
        if not self.gone:
            try:
                return self._stream.write(text)
            except BrokenPipeError:
                self._left()
        return len(text)

    def flush(self) -> None:
        """Flush, unless the reader has left."""
        if not self.gone:
            try:
                self._stream.flush()
            except BrokenPipeError:
                self._left()

    def __getattr__(self, name: str) -> Any:
        return getattr(self._stream, name)

    def _left(self) -> None:
        """Point the stream's descriptor at ``/dev/null``: its buffer drains there."""
        self.gone = True
        try:
            fd = self._stream.fileno()
        except (OSError, ValueError, AttributeError):
            return  # not a descriptor (a test's capture): the flag alone drops the rest
        null = os.open(os.devnull, os.O_WRONLY)
        try:
            os.dup2(null, fd)
        finally:
            os.close(null)


@contextmanager
def readers_may_leave() -> Iterator[None]:
    """Within the block, ``sys.stdout`` and ``sys.stderr`` are :class:`ReaderMayLeave`."""
    before = sys.stdout, sys.stderr
    sys.stdout = ReaderMayLeave(before[0])  # type: ignore[assignment]
    sys.stderr = ReaderMayLeave(before[1])  # type: ignore[assignment]
    try:
        yield
    finally:
        sys.stdout, sys.stderr = before
