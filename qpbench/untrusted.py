"""Paths and text from outside: opened without blocking, shown on one line.

Every file qpbench reads is named by a user or by a file's content, and every message
quotes what it was given. Two rules hold for all of them:

- :func:`open_regular` opens a file to read only if it is a regular file. A named pipe
  with no writer would block ``open`` for ever, a device such as ``/dev/zero`` or
  ``/dev/tty`` reads without end or waits for a key: the file is opened with
  ``O_NONBLOCK`` (an open that never waits) and judged by ``fstat`` of the opened
  descriptor, so that a file swapped for a pipe between a check and the open is still
  refused (no check-then-use race).
- :func:`shown` quotes a path or a piece of user text for a message: a newline, a
  control character, a character that does not print or a byte that is not text is shown
  escaped, so that every message stays one line whatever its input holds. The command
  line passes each whole message through :func:`escaped` too, for text quoted otherwise.
"""

from __future__ import annotations

import errno
import os
import stat
from typing import BinaryIO

KINDS = ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a named pipe"),
         (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
         (stat.S_ISSOCK, "a socket"))
"""What a file that is not regular is, as a message names it."""


class NotRegularFile(OSError):
    """A path that names a directory, a pipe, a device or a socket where a file is read.

    An ``OSError``, so that every reader's handling of a file it cannot open (its
    ``strerror`` in a one-line message) covers it too.
    """


def open_regular(path: str | os.PathLike[str]) -> BinaryIO:
    """``path`` opened to read in binary, if it is a regular file (following symlinks).

    Raises
    ------
    NotRegularFile
        When it is anything else (its ``strerror`` says what it is).
    OSError
        When it cannot be opened at all (missing, no permission).

    """
    flags = os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_NOCTTY", 0) | getattr(os, "O_CLOEXEC", 0)
    try:
        fd = os.open(path, flags)
    except ValueError:  # a NUL in the name: no file has it (a file's content may hold one)
        raise OSError(errno.EINVAL, "no file name holds a NUL character", os.fspath(path)) \
            from None
    try:
        mode = os.fstat(fd).st_mode
        if not stat.S_ISREG(mode):
            what = next((name for test, name in KINDS if test(mode)), "not a regular file")
            raise NotRegularFile(errno.EINVAL, f"{what}, not a regular file", os.fspath(path))
        os.set_blocking(fd, True)  # a regular file's reads never wait; plain reads from here
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise


def shown(value: object) -> str:
    r"""``value`` (a path or user text) quoted for a message, on one line.

    Printable characters stand as they are; any other (a newline, a tab, an escape, a
    line or paragraph separator, a byte that is not UTF-8, kept as a surrogate) is written
    as its Python escape (``\n``, ``\x1b``, ``\udcff``).
    """
    text = os.fsdecode(value) if isinstance(value, (os.PathLike, bytes)) else str(value)
    return f"'{escaped(text)}'"


def escaped(text: str) -> str:
    """``text`` with every character that does not print escaped, as :func:`shown` does.

    The command line passes each message through it, so that a message that quotes its
    input some other way is one line too.
    """
    return "".join(c if c.isprintable() else _escape(c) for c in text)


def _escape(char: str) -> str:
    code = ord(char)
    if char in "\n\r\t":
        return {"\n": "\\n", "\r": "\\r", "\t": "\\t"}[char]
    if code < 0x100:
        return f"\\x{code:02x}"
    return f"\\u{code:04x}" if code < 0x10000 else f"\\U{code:08x}"

