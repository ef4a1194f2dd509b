"""Small things a new user meets (issue 32, class 7).

A reader that closes the pipe (``qpbench list | head -1``) ends no command: each gets its
stdout's reading end closed before it writes a byte, and still ends with its own exit
code, nothing on stderr, and its work done. A file written where the user did not ask
is said so on the command's one line.
"""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from qpbench.cli.main import main

ROOT = Path(__file__).resolve().parents[1]
SMALL_RUN = ROOT / "tests" / "data" / "small-run"
COMMANDS = {
    # argv (O: a fresh directory), the exit code, its stderr (None: its logging), a file
    # the command must still write
    "list": (["list"], 0, "", None),
    "help": (["--help"], 0, "", None),
    "track": (["track", "loop", "--out", "O/loop.png"], 0, "", "loop.png"),
    "compare": (["compare", str(SMALL_RUN), str(SMALL_RUN)], 0, "", None),
    "compare, github": (["compare", str(SMALL_RUN), str(SMALL_RUN), "--format", "github"], 0,
                        "no regression\n", None),  # its verdict goes to stderr
    "history": (["history", str(SMALL_RUN), str(SMALL_RUN), "--out", "O/h.png"], 0, "",
                "h.png"),
    "report": (["report", "O/run"], 0, "", "run/report.md"),
    "run": (["run", "--controllers", "lqr", "--track", "loop", "--no-replay",
             "--out", "O/lqr"], 0, None, "lqr/results.json"),
    "bad input": (["run", "--laps", "0"], 2, None, None),
}


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_a_closed_stdout_ends_no_command(tmp_path, name):
    argv, code, err, made = COMMANDS[name]
    shutil.copytree(SMALL_RUN, tmp_path / "run")
    argv = [a.replace("O/", f"{tmp_path}/") for a in argv]
    read, write = os.pipe()
    os.close(read)  # the reader has gone before the first line
    try:
        done = subprocess.run([sys.executable, "-m", "qpbench", *argv], stdout=write,
                              stderr=subprocess.PIPE, stdin=subprocess.DEVNULL, text=True,
                              cwd=tmp_path, env={**os.environ, "PYTHONPATH": str(ROOT)},
                              timeout=600)
    finally:
        os.close(write)
    assert done.returncode == code, done.stderr
    assert "Broken pipe" not in done.stderr and "Traceback" not in done.stderr, done.stderr
    if err is not None:
        assert done.stderr == err
    if code == 2:
        assert len(done.stderr.splitlines()) == 1, done.stderr
    if made is not None:
        assert (tmp_path / made).is_file()


def test_a_closed_stderr_ends_no_command_either(tmp_path):
    read, write = os.pipe()
    os.close(read)
    try:
        done = subprocess.run([sys.executable, "-m", "qpbench", "run", "--laps", "0"],
                              stdout=subprocess.PIPE, stderr=write, text=True, cwd=tmp_path,
                              env={**os.environ, "PYTHONPATH": str(ROOT)}, timeout=600)
    finally:
        os.close(write)
    assert done.returncode == 2 and done.stdout == ""


def test_a_track_drawn_where_no_one_asked_says_where(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert main(["track", "loop"]) == 0
    out = capsys.readouterr().out
    assert len(out.splitlines()) == 1
    assert f"drawn in 'loop.png' (in the current directory '{tmp_path}'" in out
    assert (tmp_path / "loop.png").is_file()
    assert main(["track", "loop", "--out", str(tmp_path / "asked.png")]) == 0
    assert "current directory" not in capsys.readouterr().out  # asked for: no more said
