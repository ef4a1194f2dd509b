"""Interrupts that native code must not swallow.

While a command runs, its handlers of SIGINT and SIGTERM (:mod:`qpbench.cli.signals`) note
the signal here and then raise. Where that exception is raised inside native code that
calls back into Python, the native code may catch it: CasADi checks for signals between
IPOPT's iterations and, when the check raises, stops IPOPT and returns a status
(``NonIpopt_Exception_Thrown``, ``User_Requested_Stop``) as if the solve had ended, or
raises an error of its own that a harness records as a failed solve. So every caller of a
native solver calls :func:`raise_pending` after it: an interrupt noted during the call
stops the command there, and nothing the interrupted call returned is used.

The note stays until :func:`clear` (the command's end): once interrupted, every later
native call raises again, so that no wind-down path can carry on solving.
"""

from __future__ import annotations

import signal


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised where the main thread is, like Ctrl-C's ``KeyboardInterrupt``."""


_pending: int | None = None
"""The signal noted since the last :func:`clear` (None: none)."""


def note(signum: int) -> None:
    """Record that ``signum`` (SIGINT or SIGTERM) arrived; called by the signal handlers."""
    global _pending
    if _pending is None:
        _pending = signum


def clear() -> None:
    """Forget a noted signal (a command starts or ends; a forked worker starts)."""
    global _pending
    _pending = None


def pending() -> int | None:
    """The signal noted since the last :func:`clear`, or None."""
    return _pending


def raise_pending() -> None:
    """Raise the noted interrupt again, if there is one: call it after every native call.

    SIGTERM raises :class:`Terminated`, SIGINT ``KeyboardInterrupt``, so that the command
    line gives each its exit code (143, 130).
    """
    if _pending is None:
        return
    if _pending == signal.SIGTERM:
        raise Terminated
    raise KeyboardInterrupt
