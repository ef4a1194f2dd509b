"""Every file qpbench reads is untrusted, and no file's content chooses where it writes.

Damaged and hostile results directories, traces, tracks and sweep files each give exit
code 2 and one line naming the file and the fault; output names derived from a file are
sanitised; a full disk (a file-size limit, in a child process) gives one line, leaves no
temporary file and keeps the results already written.
"""

import json
import shutil
import zipfile
from pathlib import Path

import numpy as np
import pytest
from mutations import write_npz
from support import one_error

from qpbench.cli.main import main
from qpbench.results import readers
from qpbench.results.files import load_results
from qpbench.results.readers import Unreadable, read_npz

DATA = Path(__file__).parent / "data" / "small-run"


def edit_results(run_dir, change):
    path = run_dir / "results.json"
    doc = json.loads(path.read_text())
    change(doc)
    path.write_text(json.dumps(doc))


# ---- results.json: report, compare and resume read it -------------------------------------

def _lap(doc):
    return doc["cases"][1]["laps"][0]


RESULTS_DAMAGE = [
    (lambda d: d.pop("cases"), "results lacks 'cases'"),
    (lambda d: d.update(cases={}), "results.cases must be a list"),
    (lambda d: d["cases"][1].pop("solves"), "results.cases[1] lacks 'solves'"),
    (lambda d: _lap(d).update(lap_time_s="fast"), "lap_time_s must be a number, got 'fast'"),
    (lambda d: _lap(d).update(lap_time_s=-1), "lap_time_s must be at least 0"),
    (lambda d: _lap(d).update(max_failure_streak=1.5), "must be a whole number"),
    (lambda d: d["cases"][1]["solves"].update(count=True), "count must be a whole number"),
    (lambda d: d["meta"].update(command="qpbench run"), "results.meta.command must be a list"),
    (lambda d: d["meta"].update(command=[]), "must hold at least 1 item"),
    (lambda d: d["meta"]["machine"].pop("cpu"), "results.meta.machine lacks 'cpu'"),
    (lambda d: d["meta"].update(track=[1]), "results.meta.track must be an object"),
    (lambda d: d["cases"][1].update(params={"horizon": "ten"}), "params lacks"),
    (lambda d: d["cases"][1]["solves"]["solve_ms"].update(median=[]), "median must be a number"),
    (lambda d: d["meta"]["solver_versions"].update({"a\nb": 3}),
     "solver_versions['a\\nb'] must be a string"),
]


@pytest.mark.parametrize(("change", "message"), RESULTS_DAMAGE,
                         ids=[m[:24] for _, m in RESULTS_DAMAGE])
def test_damaged_results_json_is_one_line_in_report_and_compare(run_dir, capsys, change,
                                                                message):
    edit_results(run_dir, change)
    one_error(capsys, ["report", str(run_dir)], "is damaged", message)
    one_error(capsys, ["compare", str(DATA), str(run_dir)], message)
    assert not (run_dir / "figures").exists()


RESULTS_TEXT = [
    ('{"format": "qpbench-results", "version": 1, "x": NaN}', "holds NaN"),
    ('{"format": "qpbench-results", "version": Infinity}', "holds Infinity"),
    ('{"version": ' + "9" * 5000 + "}", "not valid JSON"),
    ("[" * 100_000, "nested too deeply"),
    (b"\xff\xfe{}", "not UTF-8 text"),
    ('{"format": "qpbench-results", "version": ' + "1" * 401 + "}", "format version 11111"),
    ('{"format": "qpbench-results", "version": 1, "meta": {}, "cases": []}', "meta lacks"),
]


@pytest.mark.parametrize(("text", "message"), RESULTS_TEXT, ids=range(len(RESULTS_TEXT)))
def test_results_json_that_is_not_results_is_one_line(run_dir, capsys, text, message):
    path = run_dir / "results.json"
    path.write_bytes(text if isinstance(text, bytes) else text.encode())
    one_error(capsys, ["report", str(run_dir)], message)
    one_error(capsys, ["compare", str(path), str(DATA)], message)


def test_a_results_file_past_the_size_limit_is_refused_unread(run_dir, capsys, monkeypatch):
    monkeypatch.setattr(readers, "MAX_TEXT_BYTES", 1000)
    one_error(capsys, ["report", str(run_dir)], "larger than 1000 bytes")
    if Path("/dev/zero").exists():  # a device: refused unread (tests/test_nothing_blocks.py)
        one_error(capsys, ["compare", "/dev/zero", str(DATA)], "a character device, not a "
                  "regular file")


def test_load_results_accepts_the_small_run_and_extra_keys(run_dir):
    edit_results(run_dir, lambda d: d["cases"][0].update(future_key={"any": [1, None]}))
    assert len(load_results(run_dir)["cases"]) == 5


# ---- the report's other inputs -------------------------------------------------------------

def cut(path, size):
    path.write_bytes(path.read_bytes()[:size])


def laps_with(path, change):
    arrays = dict(np.load(path, allow_pickle=False))
    change(arrays)
    path.write_bytes(write_npz(arrays))


LQR = "lqr/lap1/"
TABLE_DAMAGE = [
    ("solves.csv", lambda p: cut(p, 5005), "row 16 has 5 fields, not 30 (cut short?)"),
    ("solves.csv", lambda p: p.write_text("case,call_ns\nlqr,1\n"),
     "lacks the column(s) primal_residual_rel, dual_residual_rel"),
    ("solves.csv", lambda p: p.write_text(p.read_text().replace(",10312599,", ",fast,", 1)),
     "row 2 holds ['fast', "),
    ("solves.csv", lambda p: p.write_bytes(b"case\n\xff\n"), "not UTF-8 text"),
    ("solves.csv", lambda p: p.write_text("case," + "x" * 200_000 + "\n"), "not valid CSV"),
    ("laps.npz", lambda p: cut(p, 5000), "cannot read the lap traces"),
    ("laps.npz", lambda p: p.write_bytes(b""), "File is not a zip file"),
    ("laps.npz", lambda p: laps_with(p, lambda a: a.pop(LQR + "position")),
     "lacks position of lap 1 of 'lqr'"),
    ("laps.npz", lambda p: laps_with(p, lambda a: a.update({LQR + "s": a[LQR + "s"][:-1]})),
     "the traces of lap 1 of 'lqr' do not fit together"),
    ("laps.npz", lambda p: laps_with(p, lambda a: a[LQR + "e_l"].__setitem__(3, np.inf)),
     "e_l of lap 1 of 'lqr' must hold finite numbers"),
    ("laps.npz", lambda p: laps_with(p, lambda a: a.update({LQR + "s": a[LQR + "s"].astype(str)})),
     "s of lap 1 of 'lqr' must hold finite numbers"),
    ("laps.npz", lambda p: laps_with(p, lambda a: a.update(x=np.array([object()]))),
     "not plain numbers or text"),
    ("replay.json", lambda p: cut(p, 300), "not valid JSON"),
    ("replay.json", lambda p: p.write_text('{"format": "qpbench-replay", "version": 2}'),
     "is not a qpbench replay file of version 1"),
    ("replay.json", lambda p: p.write_text(p.read_text().replace('"entries"', '"entry"')),
     "replay lacks 'entries'"),
    ("replay.json", lambda p: p.write_text(p.read_text().replace('"success_rate": 1.0',
                                                                 '"success_rate": "all"', 1)),
     "replay.entries[0].success_rate must be a number"),
]


@pytest.mark.parametrize(("name", "damage", "message"), TABLE_DAMAGE,
                         ids=[f"{n}-{m[:20]}" for n, _, m in TABLE_DAMAGE])
def test_damaged_tables_are_one_line_naming_the_file(run_dir, capsys, name, damage, message):
    damage(run_dir / name)
    one_error(capsys, ["report", str(run_dir)], name, message)
    assert not (run_dir / "report.md").exists() and not (run_dir / "figures").exists()


def test_rows_of_cases_not_in_the_results_are_passed_over(run_dir, capsys):
    with open(run_dir / "solves.csv", "a") as fh:
        fh.write("gone/case" + ",0" * 29 + "\n")
    assert main(["report", str(run_dir)]) == 0
    assert "gone/case" not in (run_dir / "report.md").read_text()


def test_a_solver_case_without_constraints_still_reports(run_dir, capsys):
    edit_results(run_dir, lambda d: d["cases"][1].update(constraints=None))
    assert main(["report", str(run_dir)]) == 0
    assert "### MPC, `None` constraints" in (run_dir / "report.md").read_text()


def test_a_run_without_a_track_or_cases_is_one_line(run_dir, capsys):
    edit_results(run_dir, lambda d: (d["meta"].pop("track"), d.update(cases=[])))
    one_error(capsys, ["report", str(run_dir)], "names no track")


def test_resume_refuses_damaged_tables_before_flying(run_dir, capsys):
    cut(run_dir / "solves.csv", 5005)
    one_error(capsys, ["--resume", str(run_dir)], "row 16 of solves.csv has 5 fields")
    shutil.copy(DATA / "solves.csv", run_dir / "solves.csv")
    cut(run_dir / "laps.npz", 100)
    one_error(capsys, ["--resume", str(run_dir)], "laps.npz is unreadable")


# ---- npz archives: checked before they are allocated ---------------------------------------

def test_a_forged_array_header_is_refused_before_allocation(tmp_path):
    path = tmp_path / "forged.npz"
    path.write_bytes(write_npz({"a": np.arange(3.0)}, forged={"a": (2**40, 2**40)}))
    with pytest.raises(Unreadable, match=r"claims the shape \(1099511627776, 1099511627776\)"):
        read_npz(path)


def test_an_archive_past_the_size_limit_is_refused(tmp_path, monkeypatch):
    path = tmp_path / "big.npz"
    np.savez_compressed(path, a=np.zeros(10_000))
    monkeypatch.setattr(readers, "MAX_NPZ_BYTES", 1000)
    with pytest.raises(Unreadable, match="more than 1000 bytes"):
        read_npz(path)


@pytest.mark.parametrize(("members", "message"), [
    ({"a.txt": b"hello"}, "is not one array of its own"),
    ({"a.npy": b"\x93NUMPY\x03\x00" + b"\x00" * 20}, r"format \(3, 0\)"),
    ({"a.npy": b"not an array"}, "the magic string is not correct"),
])
def test_odd_archive_members_are_refused(tmp_path, members, message):
    path = tmp_path / "odd.npz"
    with zipfile.ZipFile(path, "w") as archive:
        for name, raw in members.items():
            archive.writestr(name, raw)
    with pytest.raises(Unreadable, match=message):
        read_npz(path)


def test_read_npz_reads_back_what_numpy_wrote(tmp_path):
    arrays = {"f": np.arange(6.0).reshape(2, 3), "i": np.arange(4, dtype=np.int32),
              "b": np.array([True, False]), "s": np.array("text"),
              "fortran": np.asfortranarray(np.arange(6.0).reshape(2, 3))}
    np.savez_compressed(tmp_path / "a.npz", **arrays)
    back = read_npz(tmp_path / "a.npz")
    assert set(back) == set(arrays)
    for key, value in arrays.items():
        assert back[key].dtype == value.dtype and np.array_equal(back[key], value)
