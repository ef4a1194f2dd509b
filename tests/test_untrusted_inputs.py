"""Traces, tracks and sweep files are untrusted; no file's content chooses where qpbench writes.

Each damaged or hostile file gives exit code 2 and one line naming the file and the fault,
for every subcommand that reads it; the files a command writes are checked before its work,
and a name taken from a file is sanitised before it becomes a file name.
"""

import json

import numpy as np
import pytest
from mutations import write_npz
from support import LOOP, one_error, record_small_trace

from qpbench.cli.commands import file_stem
from qpbench.cli.main import main
from qpbench.errors import TrackError
from qpbench.world.track_file import parse_track


@pytest.fixture(scope="module")
def trace(tmp_path_factory):
    """A valid trace's path and its arrays."""
    path = record_small_trace(tmp_path_factory.mktemp("trace") / "mpc.npz")
    return path, dict(np.load(path, allow_pickle=False))


def _meta(change):
    def edit(a):
        meta = json.loads(str(a["meta"]))
        change(meta)
        a["meta"] = np.array(json.dumps(meta))
    return edit


def _set(key, index, value):
    def edit(a):
        a[key] = a[key].copy()
        a[key][index] = value
    return edit


def _bounds_entry(a):
    """The position in A.data of the first entry of a 'bounds' row."""
    rows = next(b for b in json.loads(str(a["meta"]))["layout"]["rows"] if b[4] == "bounds")
    return int(np.flatnonzero(a["A_indices"] == rows[1])[0])


def _fixed_row(a):
    """A row whose bounds never change during the trace and whose upper bound is finite."""
    changing = set(a["l_cols"]) | set(a["u_cols"])
    return next(r for r in range(len(a["u0"])) if r not in changing and np.isfinite(a["u0"][r]))


def _change_bounds_entry(a):
    p = _bounds_entry(a)
    at = int(np.searchsorted(a["A_changing"], p))
    a["A_changing"] = np.insert(a["A_changing"], at, p)
    a["A_vals"] = np.insert(a["A_vals"], at, 1.0, axis=1)


def _rename_u(meta):
    meta["layout"]["variables"] = [["v" if b[0] == "u" else b[0], *b[1:]]
                                   for b in meta["layout"]["variables"]]


TRACE_DAMAGE = [
    (_set("q0", 3, np.nan), "q0 holds values that are not finite"),
    (_set("hint_x", (1, 0), np.inf), "hint_x holds values that are not finite"),
    (_set("l_vals", (0, 0), np.nan), "the bounds l, u hold NaN"),
    (lambda a: _set("l0", _fixed_row(a), a["u0"][_fixed_row(a)] + 1)(a),
     "the bounds l, u cross"),
    (_set("P_indices", 0, 5), "P holds entries below its diagonal"),
    (_set("A_indices", 0, 10**6), "A_indices holds positions outside 0 ... 164"),
    (_set("P_indptr", 3, 10**6), "P_indptr is not a column pointer"),
    (_set("A_changing", 1, 0), "A_changing is not strictly ascending"),
    (lambda a: a.update(hint_x=a["hint_x"][:, :-1]), "hint_x has the shape (3, 94), not (3, 95)"),
    (lambda a: a.update(has_hint=a["has_hint"].astype(float)), "has_hint is a 1-D array of f"),
    (lambda a: a.update(q0=a["q0"][None]), "q0 is a 2-D array"),
    (lambda a: a.pop("u_vals"), "lacks u_vals"),
    (lambda a: a.update(meta=np.array(5)), "is not a qpbench trace (no metadata)"),
    (lambda a: a.update(meta=np.array('{"steps": NaN}')), "its metadata is not JSON"),
    (_meta(lambda m: m.update(n="95")), "meta.n must be a whole number"),
    (_meta(lambda m: m.update(case=[])), "meta.case must be an object"),
    (_meta(_rename_u), "layout.variables has no input block 'u'"),
    (_meta(lambda m: m["layout"]["rows"][1].__setitem__(1, 5)), "overlaps another"),
    (_meta(lambda m: m["layout"]["rows"][1].__setitem__(4, "sideways")), "of the kind 'sideways'"),
    (_meta(lambda m: m["layout"]["variables"].pop()), "layout.variables ends at 85, not at 95"),
    (lambda a: _set("A_data", _bounds_entry(a), 2.0)(a), "every 'bounds' row must be one identity"),
    (_change_bounds_entry, "it changes entries of 'bounds' rows"),
    (lambda a: a.update(P_data=np.array([object()])), "not plain numbers or text"),
]


@pytest.mark.parametrize(("damage", "message"), TRACE_DAMAGE,
                         ids=[m[:24] for _, m in TRACE_DAMAGE])
def test_damaged_traces_are_one_line_in_replay_and_export(trace, tmp_path, capsys, damage,
                                                          message):
    arrays = {k: v.copy() for k, v in trace[1].items()}
    damage(arrays)
    path = tmp_path / "bad.npz"
    path.write_bytes(write_npz(arrays))
    one_error(capsys, ["export", str(path), "--out", str(tmp_path / "qp.npz")], message)
    one_error(capsys, ["replay", str(path), "--solvers", "osqp", "--out", str(tmp_path / "r")],
              message)
    assert not (tmp_path / "qp.npz").exists() and not (tmp_path / "r").exists()


def test_a_forged_trace_header_is_refused_before_allocation(trace, tmp_path, capsys):
    path = tmp_path / "forged.npz"
    path.write_bytes(write_npz(trace[1], forged={"hint_x": (10**12, 10**12)}))
    one_error(capsys, ["export", str(path), "--out", str(tmp_path / "qp.npz")],
              "is not a readable trace file", "claims the shape")


def test_the_valid_trace_exports_and_its_writers_are_checked_first(trace, tmp_path, capsys):
    assert main(["export", str(trace[0]), "--out", str(tmp_path / "qp.npz")]) == 0
    one_error(capsys, ["export", str(trace[0]), "--out", str(tmp_path / "no" / "qp.npz")],
              "--out", "does not exist")
    one_error(capsys, ["export", str(trace[0]), "--out", str(tmp_path)], "is a directory")


# ---- tracks --------------------------------------------------------------------------------

TRACK_HEAD = 'name = "t"\nwidth = 10\nheight = 10\n'
TRACK_DAMAGE = [
    (LOOP.replace("width = 15.0", "width = 1" + "0" * 400), "'width' is too large (401 digits)"),
    (LOOP.replace("width = 15.0", "width = " + "7" * 5000), "not valid TOML"),
    (LOOP.replace("width = 15.0", "width = inf"), "'width' must be finite"),
    (LOOP.replace("height = 15.0", "height = nan"), "'height' must be finite"),
    (TRACK_HEAD + "[[segments]]\nradius = 1e308\nangle = 1e10\n", "longer than any number"),
    (TRACK_HEAD + "[[segments]]\nlength = 1e308\n[[segments]]\nlength = 1e308\n",
     "does not close on itself"),
    (TRACK_HEAD + "segments = " + "[" * 5000, "not valid TOML"),
    (LOOP.replace('name = "loop"', 'name = "a\\nb"'), "'name' must be one line of printable"),
    (LOOP.replace('name = "loop"', 'name = "' + "x" * 300 + '"'), "at most 200 characters"),
    (TRACK_HEAD + "segments = [1]\n", "segment 1: must be a table"),
    (TRACK_HEAD + 'segments = "loop"\n', "'segments' must be a non-empty array"),
    (LOOP + "\n" + "# padding\n" * 500_000, "larger than 4194304 bytes"),
]


@pytest.mark.parametrize(("text", "message"), TRACK_DAMAGE, ids=[m[:24] for _, m in TRACK_DAMAGE])
def test_damaged_tracks_are_one_line_in_track_and_run(tmp_path, capsys, text, message):
    path = tmp_path / "track.toml"
    path.write_text(text)
    one_error(capsys, ["track", str(path), "--out", str(tmp_path / "t.png")], message)
    one_error(capsys, ["--track", str(path), "--out", str(tmp_path / "run")], message)
    assert not (tmp_path / "t.png").exists() and not (tmp_path / "run").exists()


@pytest.mark.parametrize("data", [[1], "loop", None, 3.0])
def test_track_data_that_is_not_a_table_is_a_track_error(data):
    with pytest.raises(TrackError, match="must be a table"):
        parse_track(data)


def test_written_files_of_the_user_are_replaced_only_with_overwrite(trace, tmp_path, capsys,
                                                                   monkeypatch):
    mine = tmp_path / "mine.png"
    mine.write_bytes(b"the user's")
    one_error(capsys, ["track", "loop", "--out", str(mine)], "exists: --overwrite replaces it")
    one_error(capsys, ["export", str(trace[0]), "--out", str(mine)], "exists: --overwrite")
    monkeypatch.chdir(tmp_path)  # the default name, from the track's own name
    (tmp_path / "loop.png").write_bytes(b"the user's too")
    one_error(capsys, ["track", "loop"], "'loop.png' exists")
    assert mine.read_bytes() == b"the user's"
    assert (tmp_path / "loop.png").read_bytes() == b"the user's too"
    assert main(["track", "loop", "--out", str(mine), "--overwrite"]) == 0
    assert main(["track", "loop", "--overwrite"]) == 0
    assert mine.read_bytes().startswith(b"\x89PNG")
    assert (tmp_path / "loop.png").read_bytes().startswith(b"\x89PNG")


def test_track_output_files_are_checked_before_drawing(tmp_path, capsys):
    one_error(capsys, ["track", "loop", "--out", str(tmp_path / "track.txt")],
              "a track is drawn as", "png", "pdf", "svg")
    one_error(capsys, ["track", "loop", "--out", str(tmp_path / "track")], "a track is drawn as")
    one_error(capsys, ["track", "loop", "--out", str(tmp_path / "no" / "t.png")],
              "does not exist")
    assert list(tmp_path.iterdir()) == []
    assert main(["track", "loop", "--out", str(tmp_path / "t.svg")]) == 0
    assert (tmp_path / "t.svg").read_text().lstrip().startswith("<?xml")


# ---- a file's content never chooses where qpbench writes -----------------------------------

@pytest.mark.parametrize(("name", "stem"), [
    ("loop", "loop"), ("../x", "x"), ("../../etc/passwd", "etc_passwd"), ("/tmp/x", "tmp_x"),
    ("..", "track"), (".", "track"), ("-rf", "rf"), ("my track", "my_track"), ("ü", "track"),
    ("a\\b", "a_b"), ("C:\\x", "C_x"), ("x" * 300, "x" * 100),
])
def test_file_stems_are_plain_names(name, stem):
    assert file_stem(name) == stem


def test_a_track_named_dot_dot_is_drawn_in_the_working_directory(tmp_path, capsys, monkeypatch):
    work = tmp_path / "work"
    work.mkdir()
    (tmp_path / "evil.toml").write_text(LOOP.replace('name = "loop"', 'name = "../x"'))
    monkeypatch.chdir(work)
    assert main(["track", str(tmp_path / "evil.toml")]) == 0
    assert "drawn in 'x.png' (in the current directory" in capsys.readouterr().out
    assert sorted(p.name for p in tmp_path.iterdir()) == ["evil.toml", "work"]
    assert [p.name for p in work.iterdir()] == ["x.png"]


# ---- sweep files ---------------------------------------------------------------------------

GRID = "[grid]\nsolvers = ['osqp']\ntracks = ['loop']\n"
SWEEP_DAMAGE = [
    ("sweep = 1\n" + GRID, "[sweep] must be a table holding at most 'controllers'"),
    ("[sweep]\ncolour = 1\n" + GRID, "[sweep] must be a table holding at most 'controllers'"),
    ("[sweep]\ncontrollers = [['mpc']]\n" + GRID, "controllers must be a list of"),
    (GRID + "horizon = [1" + "0" * 400 + "]\n", "at least 1 and at most 1000"),
    (GRID + "laps = [1001]\n", "'laps' values must be at least 1 and at most 1000"),
    (GRID + "safe_set_points = [" + "60, " * 1001 + "]\n", "(at most 1000), got a list of 1001"),
    (GRID + "horizon = [" + "7" * 5000 + "]\n", "not valid TOML"),
    (GRID.replace("'osqp'", '"os\\nqp"'), "'solvers' values must be one line of printable"),
    (GRID + "modes = [" * 5000, "not valid TOML"),
    ("grid = 'x'\n", "[grid] must be a table"),
    (GRID + "# padding\n" * 200_000, "larger than 1048576 bytes"),
]


@pytest.mark.parametrize(("text", "message"), SWEEP_DAMAGE, ids=[m[:24] for _, m in SWEEP_DAMAGE])
def test_damaged_sweep_files_are_one_line(tmp_path, capsys, text, message):
    path = tmp_path / "sweep.toml"
    path.write_text(text)
    one_error(capsys, ["sweep", str(path), "--out", str(tmp_path / "out")], message)
    assert not (tmp_path / "out").exists()


def test_a_sweep_file_that_is_not_utf8_is_one_line(tmp_path, capsys):
    path = tmp_path / "sweep.toml"
    path.write_bytes(GRID.encode() + b"# \xff\n")
    one_error(capsys, ["sweep", str(path), "--out", str(tmp_path / "out")],
              "cannot read sweep file")
