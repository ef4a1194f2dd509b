"""Output locations claimed before any work: one writer per directory, every path writable.

A command that writes into a directory first claims it (:func:`claim`): the directory is
made if needed, proved writable by a file created and removed in it, and locked with
``fcntl.flock`` on :data:`LOCK_NAME` for as long as the command runs. A second command on
the same directory is refused in one line while the first holds it; the operating system
releases the lock when its holder dies, however it dies, so a lock left by a killed run
never blocks the next (the file stays, the lock does not). A holder that ends normally
removes the file; a claimant that locked a file removed meanwhile tries again.

A file the command will write elsewhere (``--record TRACE``) is checked by
:func:`check_target`: its directory exists and takes a new file.
"""

from __future__ import annotations

import fcntl
import os
import tempfile
from pathlib import Path
from types import TracebackType

from qpbench.errors import ResultsError
from qpbench.untrusted import escaped, shown

LOCK_NAME = ".qpbench.lock"
"""The lock file in a claimed directory (it holds the holder's process id)."""
_TRIES = 5
"""Attempts at a lock whose file a finishing holder removes as it is opened."""


def _reason(exc: OSError) -> str:
    return exc.strerror or type(exc).__name__


def probe_writable(directory: Path, what: str) -> None:
    """Raise :class:`ResultsError` unless a file can be created (and removed) in ``directory``."""
    try:
        with tempfile.NamedTemporaryFile(dir=directory, prefix=".qpbench-probe-"):
            pass
    except OSError as exc:
        raise ResultsError(f"cannot write in {what} {shown(directory)}: {_reason(exc)}") from exc


def make_dir(out: Path, what: str = "--out") -> None:
    """Make ``out`` (and its parents) unless it exists; one-line errors otherwise."""
    if out.exists() and not out.is_dir():
        raise ResultsError(f"{what} {shown(out)} exists and is not a directory")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ResultsError(f"cannot create {what} {shown(out)}: {_reason(exc)}") from exc


class Claim:
    """A directory this process writes in alone, until :meth:`release` (or the end of ``with``)."""

    def __init__(self, out: Path, fd: int, created: bool = False) -> None:
        """Hold ``out``, whose lock file is open as ``fd`` and locked.

        ``created`` says that the claim made ``out``: released empty (a command refused
        after its claim), it is removed again.
        """
        self.out, self._fd, self.created = out, fd, created

    @property
    def lock_path(self) -> Path:
        """The lock file."""
        return self.out / LOCK_NAME

    def release(self) -> None:
        """Remove the lock file, then let the lock go (a second call does nothing)."""
        if self._fd < 0:
            return
        try:
            self.lock_path.unlink()
        except OSError:
            pass  # gone, or the directory went read-only: the lock still ends below
        os.close(self._fd)
        self._fd = -1
        if self.created:
            try:
                self.out.rmdir()  # only when empty: nothing of a refused command stays
            except OSError:
                pass

    def __enter__(self) -> Claim:
        """The claim itself."""
        return self

    def __exit__(self, kind: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        """Release the claim, whatever ended the block."""
        self.release()


def claim(out: Path, what: str = "--out") -> Claim:
    """Make, prove writable and lock the directory ``out``.

    Raises
    ------
    ResultsError
        When ``out`` cannot be made or written, or another process holds it (the message
        names its process id).

    """
    created = not out.exists()
    make_dir(out, what)
    try:
        probe_writable(out, what)
    except ResultsError:
        if created:
            out.rmdir()
        raise
    for _ in range(_TRIES):
        fd = _open_lock(out / LOCK_NAME, what)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            holder = _holder(fd)
            os.close(fd)  # held by another: the directory existed, nothing to remove
            raise ResultsError(f"{what} {shown(out)} is in use by another qpbench command{holder}: "
                               "wait for it to end, or choose another directory") from None
        if _is_current(fd, out / LOCK_NAME):
            _write_pid(fd)
            return Claim(out, fd, created)
        os.close(fd)  # its holder removed it as it finished: lock the new one
    raise ResultsError(f"{what} {shown(out)}: its lock file keeps changing; is another qpbench "
                       "starting and ending there?")


def _open_lock(path: Path, what: str) -> int:
    try:
        return os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as exc:
        raise ResultsError(f"cannot write in {what} {shown(path.parent)}: {_reason(exc)}") from exc


def _is_current(fd: int, path: Path) -> bool:
    """Whether the open lock ``fd`` is still the file at ``path`` (not one removed meanwhile)."""
    try:
        here, there = os.fstat(fd), os.stat(path)
    except OSError:
        return False
    return (here.st_dev, here.st_ino) == (there.st_dev, there.st_ino)


def _write_pid(fd: int) -> None:
    try:
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
    except OSError:
        pass  # the pid is for messages only


def _holder(fd: int) -> str:
    """`` (process N)`` for the message of a refused claim, when the holder wrote its pid.

    A lock outlives its process only in a child that process forked (a worker still
    running): the message says so rather than name a process that is gone.
    """
    try:
        text = os.pread(fd, 32, 0).decode(errors="replace").strip()
    except OSError:
        return ""
    if not text.isdigit():
        return ""
    try:
        os.kill(int(text), 0)
    except ProcessLookupError:
        return f" (process {text}, which has ended: a process it started still runs)"
    except OSError:
        pass  # alive, someone else's
    return f" (process {text})"


def check_target(path: Path, what: str, replace: bool) -> None:
    """Raise :class:`ResultsError` unless the file ``path`` can be written, before any work.

    Its directory must exist and take a new file of that name (created and removed
    here); ``path`` must not be a directory, nor (unless ``replace``) a file already there.
    """
    try:
        _check_target(path, what, replace)
    except OSError as exc:  # a name too long, a directory that cannot be read, ...
        raise ResultsError(f"cannot write {what} {shown(path)}: {_reason(exc)}") from exc


def _check_target(path: Path, what: str, replace: bool) -> None:
    parent = path.parent
    if path.is_dir():
        raise ResultsError(f"{what} {shown(path)} is a directory")
    if not parent.is_dir():
        state = "is not a directory" if parent.exists() else "does not exist"
        raise ResultsError(f"the directory of {what} {shown(path)} {state}")
    if path.exists():
        if not replace:
            raise ResultsError(f"{what} {shown(path)} exists: --overwrite replaces it")
        probe_writable(parent, f"{what}'s directory")  # replaced through a new file
        return
    with open(path, "xb"):  # the name itself, in that directory
        pass
    path.unlink()


def check_dir_target(path: Path, what: str) -> None:
    """Raise :class:`ResultsError` when the directory ``path``, if it exists, cannot be written."""
    if path.exists() and not path.is_dir():
        raise ResultsError(f"{what} {shown(path)} exists and is not a directory")
    if path.exists():
        probe_writable(path, what)


def check_fresh(out: Path, overwrite: bool, stale: tuple[str, ...]) -> None:
    """Raise :class:`ResultsError` unless a new run may write in the claimed ``out``.

    ``out`` may be empty (its lock file aside), or hold a run's ``results.json`` that
    ``overwrite`` replaces: that run's files named in ``stale`` (a replay, a trace) are
    removed then, so that nothing of it mixes into the new run's report. Any other
    content (a report, figures, files of the user's) is kept unless ``overwrite``.
    """
    if (out / "results.json").exists():
        if not overwrite:
            raise ResultsError(f"{shown(out)} already holds a run's results: --resume "
                               f"{shown(out)} "
                               "finishes it, --overwrite replaces it")
        for name in stale:
            (out / name).unlink(missing_ok=True)
        return
    others = sorted(e.name for e in out.iterdir() if e.name != LOCK_NAME)
    if others and not overwrite:
        listed = ", ".join(escaped(n) for n in others[:3]) + (", ..." if len(others) > 3 else "")
        raise ResultsError(f"{shown(out)} is not empty ({listed}) and holds no qpbench results: "
                           "choose an empty or new --out, or --overwrite to write there anyway")
