"""Bad input everywhere: one line naming what is wrong, exit code 2, no traceback."""

import json

import numpy as np
import pytest

from qpbench.cli.main import main

TRACK_HEAD = 'name = "t"\nwidth = 10\nheight = 10\n'
BIG_CIRCLE = TRACK_HEAD + "[[segments]]\nradius = 100.0\nangle = 360.0\n"
"""A circle of 200 m across: its tube's outer edge is 205 m from the start."""
THIN = ('name = "t"\nwidth = 0.9\nheight = 10\n[[segments]]\nradius = 10.0\n'
        "angle = 360.0\n")
"""A track narrower than the safe form's two margins of 0.5 m."""


def track_file(tmp_path, text):
    path = tmp_path / "track.toml"
    path.write_text(text)
    return str(path)


def trace_file(tmp_path, kind):
    path = tmp_path / "trace.npz"
    if kind == "pickle":
        np.save(path.with_suffix(""), np.array([object()], dtype=object), allow_pickle=True)
        return str(path.with_suffix(".npy"))
    if kind == "empty":
        path.write_bytes(b"")
    if kind == "foreign":
        np.savez(path, meta=np.array(json.dumps({"format": "x"})))
    return str(path)


# (arguments, or a function of tmp_path giving them; the message the one line must hold)
CASES = [
    (["--solvers", "nope"], "unknown solver 'nope'"),
    (["--solvers", "qpsolvers:nope"], "unknown solver 'qpsolvers:nope'"),
    (["--solvers", ""], "--solvers needs at least one value"),
    (["--controllers", "pid"], "unknown controller 'pid'"),
    (["--modes", "lukewarm"], "unknown mode 'lukewarm'"),
    (["--profiles", "ultra"], "unknown profile 'ultra'"),
    (["--constraints", "loose"], "unknown constraint 'loose'"),
    (["--laps", "0"], "argument --laps: must be at least 1, got 0"),
    (["--laps", "two"], "argument --laps: expected a whole number, got 'two'"),
    (["--horizon", "-3"], "argument --horizon: must be at least 1, got -3"),
    (["--safe-set-points", "0"], "argument --safe-set-points: must be at least 1"),
    (["--budget-ms", "nan"], "argument --budget-ms: must be a positive finite number"),
    (["--max-excursion", "0"], "argument --max-excursion: must be a positive finite number"),
    (["--max-lap-time", "0"], "argument --max-lap-time: must be a positive finite number"),
    (["--max-lap-time", "7200"], "argument --max-lap-time: must be at most 3600 (an hour of "
                                 "flight), got 7200"),
    (["--case-timeout", "-1"], "argument --case-timeout: must be a positive finite number"),
    (["--set", "osqp.bogus=1"], "unknown setting(s) bogus"),
    (["--set", "osqp.eps_abs=nan"], "must be finite"),
    (["--set", "osqp.eps_abs=inf"], "must be finite"),
    (["--set", "nonsense"], "SOLVER.SETTING=VALUE"),
    (["--set", "nope.x=1"], "unknown solver 'nope'"),
    (["--bogus"], "unrecognized arguments: --bogus"),
    (["--track", "no/such/file.toml"], "no such file"),
    (lambda t: ["--track", track_file(t, "width = [")], "not valid TOML"),
    (lambda t: ["--track", track_file(t, 'name = "t"\nwidth = "wide"\nheight = 5\n'
                                      "[[segments]]\nlength = 1\n")], "width"),
    (lambda t: ["--track", track_file(t, TRACK_HEAD + "[[segments]]\nlength = -5\n")],
     "length"),
    (lambda t: ["--track", track_file(t, TRACK_HEAD + "[[segments]]\nlength = 10\n")],
     "does not close on itself"),
    (lambda t: ["--track", track_file(t, TRACK_HEAD + "colour = 1\n[[segments]]\n"
                                      "length = 1\n")], "unknown key"),
    (lambda t: ["--track", track_file(t, TRACK_HEAD)], "'segments' must be a non-empty"),
    (lambda t: ["--track", track_file(t, BIG_CIRCLE)], "outside the model's state box"),
    (lambda t: ["tradeoff", "--solvers", "piqp", "--track", track_file(t, BIG_CIRCLE)],
     "its tube reaches 205 m from the start along y"),
    (lambda t: ["--solvers", "piqp", "--track", track_file(t, THIN)], "leaves no tube"),
    (["--mpc-lead", "0"], "--mpc-lead: must be a positive finite number, got 0"),
    (["--mpc-lead", "5000"], "--mpc-lead 5000 m is longer than track 'paper'"),
    (lambda t: ["tradeoff", "--solvers", "piqp", "--track", track_file(t, THIN)],
     "track 't' is 0.9 m wide: it leaves no tube"),
    (lambda t: ["replay", str(t / "none.npz")], "no such trace file"),
    (lambda t: ["replay", trace_file(t, "empty")], "not a readable trace file"),
    (lambda t: ["replay", trace_file(t, "pickle")], "not a readable trace file"),
    (lambda t: ["replay", trace_file(t, "foreign")], "not a qpbench trace"),
    (lambda t: ["export", trace_file(t, "empty"), "--out", str(t / "x.npz")],
     "not a readable trace file"),
    (lambda t: ["--resume", str(t / "nowhere")], "cannot read results"),
    (lambda t: ["report", str(t)], "cannot read results"),
    (lambda t: ["compare", str(t), str(t)], "cannot read results"),
    (["compare", "a"], "the following arguments are required: new"),
    (["replay"], "the following arguments are required: trace"),
    (lambda t: ["track", track_file(t, "width = [")], "not valid TOML"),
]


@pytest.mark.parametrize(("args", "message"), CASES,
                         ids=[str(i) for i in range(len(CASES))])
def test_bad_input_gets_one_line_and_exit_2(tmp_path, capsys, args, message):
    argv = args(tmp_path) if callable(args) else args
    if argv and argv[0] not in ("replay", "export", "report", "compare", "track", "--resume"):
        argv = [*argv, "--out", str(tmp_path / "out")]
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse exits
        code = exc.code
    captured = capsys.readouterr()
    err = captured.err.strip()
    assert code == 2, err
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert err.startswith("qpbench: error: ") and message in err, err
