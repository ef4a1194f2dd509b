"""A backend in a guard process, so that a solve that never returns costs one step.

Some solvers can loop for ever inside one solve whatever their iteration limits say (ProxQP
0.8's sparse solver does, once a NaN reaches its line search: see docs/backends.md). In the
closed loop such a solve would stall the case until its wall-clock limit. A
:class:`GuardedBackend` runs the real backend in a forked child process and waits for each
answer at most ``limit_s`` seconds. A solve that does not answer in time ends as
``time_limit``; the child is killed, and the next solve starts a fresh child, whose first
solve is a setup (a hot workspace is lost with its process). A solve that kills its
process (a segfault, an abort) ends as ``error`` in the same way, and the case goes on.

The limit is a safety net, not a stopping rule: a solve that answers within it is never
touched, so while every solve returns well within the limit, results do not depend on the
machine's speed.
The child times the backend call itself (:attr:`SolveResult.call_ns`); the round trip
through the pipe is the harness's own time. Processes are forked, so the guard exists
where ``os.fork`` does (Linux, macOS). A guard process never outlives the process that
forked it (:func:`die_with_parent`, which a case's worker uses too).
"""

from __future__ import annotations

import ctypes
import gc
import os
import signal
import sys
import threading
import time
from dataclasses import replace
from multiprocessing.connection import Connection, Pipe
from typing import Any

from formulations.qp import QPUpdate, WarmStart
from qpbench import interrupts
from qpbench.solvers.base import Backend, SolveResult, Status

SOLVE_LIMIT_S = 60.0
"""Default wall-clock wait for one step's solve (the slowest capped ProxQP solve seen took
3 s, the slowest with its shipped caps that returned 18 s)."""
PR_SET_PDEATHSIG = 1
"""``prctl`` option: the signal a process gets when its parent dies (linux/prctl.h)."""
WATCH_EVERY_S = 0.5
"""Seconds between two looks at the parent's pid, where the kernel cannot watch it."""
COLLECT_EVERY = 100
"""Solves between two garbage collections in the child (after an answer is sent)."""


class GuardedBackend:
    """The backend ``backend``, each of its solves run in a child process under ``limit_s``.

    It reads like the backend it guards (name, mode, capabilities, tolerance, its QP); only
    :meth:`solve` crosses into the child. The parent's copy of the backend is never set
    up: each child is forked from it and brought up to date by the update it is sent.
    """

    def __init__(self, backend: Backend, limit_s: float = SOLVE_LIMIT_S) -> None:
        if limit_s <= 0:
            raise ValueError(f"limit_s must be positive, got {limit_s}")
        self.backend = backend
        self.limit_s = limit_s
        self._child: tuple[int, Connection] | None = None

    def __getattr__(self, name: str) -> Any:
        if name.startswith("_") or name == "backend":
            raise AttributeError(name)  # not the guarded backend's (and no recursion)
        return getattr(self.backend, name)

    @property
    def accept_tolerance(self) -> float:
        """The guarded backend's tolerance."""
        return self.backend.accept_tolerance

    @property
    def takes_hint(self) -> bool:
        """Whether the guarded backend starts from its hint."""
        return self.backend.takes_hint

    def solve(self, update: QPUpdate, hint: WarmStart | None) -> SolveResult:
        """Solve in the child; a late or lost answer becomes a failed solve."""
        _, conn = self._child or self._start()
        try:
            conn.send((update, hint))
            if conn.poll(self.limit_s):
                kind, payload = conn.recv()
                if kind == "memory":
                    raise MemoryError(payload)
                return payload  # type: ignore[no-any-return]
            self._stop()
            return SolveResult(Status.TIME_LIMIT, None, None, 0, message=(
                f"no answer within {self.limit_s:g} s: the solver's process was killed"))
        except (EOFError, OSError):
            how = self._stop()
            return SolveResult(Status.ERROR, None, None, 0,
                               message=f"the solver's process died ({how})")

    def close(self) -> None:
        """End the child, if one runs."""
        if getattr(self, "_child", None) is not None:
            self._stop()

    def __del__(self) -> None:
        self.close()

    def _start(self) -> tuple[int, Connection]:
        ours, theirs = Pipe()
        parent = os.getpid()
        pid = os.fork()
        if pid == 0:  # the child: serve until the pipe closes or the parent dies
            code = 0
            try:
                follow_parent(parent)
                ours.close()  # the parent's end: only the parent may hold it
                _serve(self.backend, theirs)
            except BaseException:  # noqa: BLE001 - the child must never return into the caller
                code = 1
            os._exit(code)
        theirs.close()
        self._child = (pid, ours)
        return self._child

    def _stop(self) -> str:
        """Kill and reap the child; how it ended."""
        assert self._child is not None
        pid, conn = self._child
        self._child = None
        conn.close()
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        _, status = os.waitpid(pid, 0)
        if os.WIFSIGNALED(status):
            return f"signal {signal.Signals(os.WTERMSIG(status)).name}"
        return f"exit code {os.WEXITSTATUS(status)}"


def follow_parent(parent: int) -> None:
    """In a forked process: end when ``parent`` does, and leave stopping a run to it.

    Ctrl-C reaches the whole process group, and a handler the parent installed for
    SIGTERM is inherited through the fork: here SIGINT is ignored and SIGTERM ends the
    process at once, so that only the parent says how a run stopped and it ends its
    children itself.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    interrupts.clear()  # a note the parent had at the fork is the parent's
    die_with_parent(parent)


def die_with_parent(parent: int) -> None:
    """Have this process killed when ``parent`` dies, or exit now if it already has.

    A worker or guard process must not outlive the process that forked it: a solve that
    spins for ever would keep a core and its memory, and a worker would keep flying a case
    nobody will read. On Linux the kernel sends SIGKILL when the forking thread ends
    (``prctl(PR_SET_PDEATHSIG)``); elsewhere, or where ``prctl`` fails, a watchdog thread
    polls the parent's pid. Either way the parent may have died before the request took
    effect, hence the check after it.
    """
    if not _parent_death_signal():
        _watch_parent(parent)
    if os.getppid() != parent:
        os._exit(1)


def _parent_death_signal() -> bool:
    """Ask the kernel for SIGKILL when the parent dies; whether the request took."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        prctl = ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):
        return False
    return int(prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL))) == 0


def _watch_parent(parent: int) -> None:
    """A daemon thread that ends this process once its parent is no longer ``parent``."""
    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(WATCH_EVERY_S)
        os._exit(1)

    threading.Thread(target=watch, name="qpbench-parent-watch", daemon=True).start()


def _serve(backend: Backend, conn: Connection) -> None:
    """The child's loop: apply each update to its copy of the QP, solve, answer."""
    gc.disable()  # as in the parent's laps: no collection inside a timed call
    served = 0
    while True:
        try:
            update, hint = conn.recv()
        except EOFError:
            return
        backend.qp.apply(update)
        t0 = time.perf_counter_ns()
        try:
            result = backend.solve(update, hint)
        except MemoryError as exc:
            conn.send(("memory", str(exc)))
            return
        except Exception as exc:  # a backend crash is one failed step
            result = SolveResult.crashed(exc)
        conn.send(("result", replace(result, call_ns=time.perf_counter_ns() - t0)))
        served += 1
        if served % COLLECT_EVERY == 0:
            gc.collect()
