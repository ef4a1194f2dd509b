"""Reading never blocks and never explodes (issue 32, class 3).

A named pipe, a device, a directory or a link to one of them, given wherever a command
reads a file (directly, or as a file inside a run directory it reads), is refused in one
line with exit code 2, and nothing waits for a writer: a watchdog opens each pipe's
writing end if a command is still in its ``open`` after a generous wait, so that a
command that blocks ends and the test fails instead of hanging. A grid of more points
than :data:`~qpbench.run.sweep_file.MAX_GRID_POINTS` is refused before one is made.
"""

import os
import shutil
import tempfile
import threading
from contextlib import contextmanager
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from support import one_error

from qpbench.errors import ConfigError
from qpbench.run import sweep_file
from qpbench.run.sweep_file import MAX_GRID_POINTS, grid_points, load_sweep
from qpbench.run.tradeoff import TradeoffSpec, plan_points
from qpbench.untrusted import NotRegularFile, open_regular

SMALL_RUN = Path(__file__).parent / "data" / "small-run"
BLOCKED_S = 60.0
"""How long a command may sit in an ``open`` before the watchdog lets it go (and fails)."""

KINDS = ("fifo", "device", "directory", "link to a fifo")
FILE_SLOTS = {
    # a command and where in it a file is read: F is the hostile file, O an output place
    "track": ["track", "F", "--out", "O/t.png"],
    "run --track": ["run", "--track", "F", "--out", "O/run", "--no-replay"],
    "run --plant-file": ["run", "--plant", "nonlinear", "--plant-file", "F", "--out", "O/run"],
    "replay": ["replay", "F", "--solvers", "osqp", "--out", "O/replay"],
    "export": ["export", "F", "--step", "0", "--out", "O/qp.npz"],
    "sweep": ["sweep", "F", "--out", "O/sweep"],
    "compare base": ["compare", "F", str(SMALL_RUN)],
    "compare new": ["compare", str(SMALL_RUN), "F"],
    "history": ["history", "F", "--out", "O/h.png"],
}
TAKES_DIRS = {"compare base", "compare new", "history"}
"""Slots where a directory is a run directory: an empty one holds no results.json."""
DIR_SLOTS = {
    # a command reading a run directory D, one of whose files is the hostile one
    "report": (["report", "D"], ("results.json", "solves.csv", "laps.npz")),
    "compare": (["compare", "D", str(SMALL_RUN)], ("results.json",)),
    "history": (["history", "D", "--out", "O/h.png"], ("results.json",)),
    "run --resume": (["run", "--resume", "D"], ("results.json",)),
    "optimal --from": (["optimal", "--from", "D", "--out", "O/o.npz"],
                       ("results.json", "laps.npz")),
    "merge": (["merge", "D", str(SMALL_RUN), "--out", "O/merged"], ("results.json",)),
    "tradeoff --resume": (["tradeoff", "--resume", "D"], ("results.json",)),
}


def _make(path, kind):
    """A file at ``path`` that is not a regular one."""
    if kind == "fifo":
        os.mkfifo(path)
    elif kind == "device":
        os.symlink("/dev/zero", path)  # reads without end
    elif kind == "directory":
        path.mkdir()
    else:
        os.mkfifo(path.with_name(path.name + ".pipe"))
        os.symlink(path.name + ".pipe", path)


@contextmanager
def _watchdog(place):
    """Let go of any reader still waiting in a pipe of ``place`` after :data:`BLOCKED_S`."""
    released = []

    def release():
        for pipe in place.rglob("*"):
            if pipe.is_fifo():
                try:  # succeeds only where a reader waits
                    os.close(os.open(pipe, os.O_WRONLY | os.O_NONBLOCK))
                    released.append(pipe.name)
                except OSError:
                    pass

    timer = threading.Timer(BLOCKED_S, release)
    timer.start()
    try:
        yield released
    finally:
        timer.cancel()


def _argv(template, hostile, place):
    return [str(hostile) if a == "F" else str(place / "run-dir") if a == "D"
            else a.replace("O/", f"{place}/") for a in template]


@settings(max_examples=120, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(slot=st.sampled_from(sorted(FILE_SLOTS) + [f"dir:{k}" for k in sorted(DIR_SLOTS)]),
       kind=st.sampled_from(KINDS), which=st.integers(0, 2))
def test_a_file_that_is_not_regular_is_refused_in_one_line_without_blocking(
        capsys, slot, kind, which):
    with tempfile.TemporaryDirectory() as tmp:
        place = Path(tmp)
        if slot.startswith("dir:"):
            template, files = DIR_SLOTS[slot[4:]]
            run_dir = place / "run-dir"
            shutil.copytree(SMALL_RUN, run_dir)
            hostile = run_dir / files[which % len(files)]
            hostile.unlink()
        else:
            template, hostile = FILE_SLOTS[slot], place / "input.toml"
        _make(hostile, kind)
        with _watchdog(place) as released:
            err = one_error(capsys, _argv(template, hostile, place))
        assert not released, f"{slot} blocked in open({released})"
        if kind == "directory" and slot in TAKES_DIRS:
            assert "results.json': No such file" in err, err
        else:
            assert "not a regular file" in err, err


def test_open_regular_judges_the_opened_file_not_its_name(tmp_path):
    """No check-then-open race: what is refused is what the descriptor is."""
    pipe = tmp_path / "p"
    os.mkfifo(pipe)
    with pytest.raises(NotRegularFile, match="a named pipe, not a regular file"):
        open_regular(pipe)
    with pytest.raises(NotRegularFile, match="a character device"):
        open_regular("/dev/zero")
    plain = tmp_path / "f"
    plain.write_bytes(b"x")
    with open_regular(plain) as fh:
        assert fh.read() == b"x"
    with pytest.raises(FileNotFoundError):
        open_regular(tmp_path / "none")


# ---- grids: counted before they are made -------------------------------------------------

VALUES = {"horizon": st.integers(1, 40), "safe_set_points": st.integers(1, 80),
          "laps": st.integers(1, 5), "safe_set_laps": st.integers(1, 3),
          "mpc_lead": st.sampled_from([10.0, 20.0, 30.0]),
          "modes": st.sampled_from(["hot", "cold", "warm"]),
          "profiles": st.sampled_from(["default", "low", "high"]),
          "constraints": st.sampled_from(["paper", "safe"]),
          "forms": st.sampled_from(["sparse", "condensed"]),
          "solvers": st.sampled_from(["osqp", "piqp", "proxqp", "proxsuite"])}


@settings(max_examples=60, deadline=None)
@given(controllers=st.lists(st.sampled_from(["lqr", "mpc", "lmpc"]), min_size=1, max_size=3),
       grid=st.fixed_dictionaries({k: st.lists(v, min_size=1, max_size=3)
                                   for k, v in VALUES.items()}))
def test_a_grid_is_counted_as_it_is_made(controllers, grid):
    """:func:`grid_points` is the length of the points' list, repeated values and all."""
    grid = {**grid, "tracks": ["loop"], "solvers": [sweep_file.resolve(s) for s in grid["solvers"]]}
    assert grid_points(controllers, grid) == len(sweep_file._points(controllers, grid))


def _no_points(*args):
    raise AssertionError("the grid's points were made before it was counted")


def test_a_sweep_past_the_cap_is_refused_before_its_points_are_made(tmp_path, monkeypatch,
                                                                     capsys):
    monkeypatch.setattr(sweep_file, "_points", _no_points)
    path = tmp_path / "big.toml"
    horizons = ", ".join(str(n) for n in range(1, 1001))
    path.write_text(f'[sweep]\ncontrollers = ["lmpc"]\n[grid]\nsolvers = ["osqp", "piqp"]\n'
                    f'horizon = [{horizons}]\nsafe_set_points = [{horizons}]\n'
                    'tracks = ["loop"]\n')
    with pytest.raises(ConfigError, match=f"makes 2000000 points, more than {MAX_GRID_POINTS}"):
        load_sweep(path)
    one_error(capsys, ["sweep", str(path), "--out", str(tmp_path / "out")], "2000000 points")


def test_a_tradeoff_past_the_cap_is_refused_before_its_points_are_made(monkeypatch):
    import qpbench.run.tradeoff as tradeoff

    monkeypatch.setattr(tradeoff, "_point", _no_points)
    rungs = tuple(10.0 ** -(1 + k / 1000) for k in range(3000))
    with pytest.raises(ConfigError, match=f"more than {MAX_GRID_POINTS}"):
        TradeoffSpec(("osqp", "piqp"), tolerances=rungs, forms=("sparse", "condensed"))
    with pytest.raises(ConfigError, match="no readable tradeoff grid: .*more than"):
        TradeoffSpec.from_data({"solvers": ["osqp"] * 2000, "tolerances": [1e-3] * 10}, "r")
    small = TradeoffSpec(("osqp", "piqp"), forms=("sparse",))
    monkeypatch.undo()
    assert len(plan_points(small)) <= small.most_points  # the count bounds what is made
