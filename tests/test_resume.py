"""``--resume``: the paths users type, what the run depends on, and what it left undone.

Fault injection: an interruption (KeyboardInterrupt, as Ctrl-C) during the replay and
before the first case; inputs changed between the interruption and the resume (the
track file edited, a solver or qpbench upgraded); a stored command that is not a run's.
"""

import json
from importlib import resources
from pathlib import Path

import pytest
from support import one_error

import qpbench.cli.runner as runner
import qpbench.measure.replay as replay_module
from qpbench.cli.main import main
from qpbench.results.files import load_results
from qpbench.results.inputs import track_digest
from qpbench.world.track_file import load_track

LQR = ["--controllers", "lqr", "--track", "loop", "-q"]
TRACK = "loop"


def one_line_exit_2(argv, capsys):
    """Run ``argv``: exit code 2, one line on stderr and no warning; that line."""
    return one_error(capsys, argv).strip()


@pytest.fixture
def lqr_run(tmp_path):
    out = tmp_path / "run"
    assert main([*LQR, "--out", str(out)]) == 0
    return out


def edit_meta(out, **changes):
    path = out / "results.json"
    doc = json.loads(path.read_text())
    for key, value in changes.items():
        if value is None:
            doc["meta"].pop(key, None)
        else:
            doc["meta"][key] = value
    path.write_text(json.dumps(doc))
    return path.read_bytes()


# --- paths as users type them (class 6) --------------------------------------------------

@pytest.mark.parametrize("spell", [
    lambda out: ["--resume", f"{out}/"],
    lambda out: ["--resume", f"./{out.name}"],
    lambda out: ["--resume", f"./{out.name}/"],
    lambda out: [f"--resume={out}/"],
    lambda out: ["--res", str(out)],
    lambda out: ["--resume", str(out), "--out", f"./{out.name}/"],
    lambda out: [f"--out={out}", "--resume", out.name],
])
def test_resume_takes_the_directory_however_it_is_spelled(lqr_run, monkeypatch, capsys, spell):
    monkeypatch.chdir(lqr_run.parent)
    before = load_results(lqr_run)["cases"]
    assert main(spell(lqr_run)) == 0, capsys.readouterr().err
    assert "lqr: finished before, kept" in capsys.readouterr().out
    assert load_results(lqr_run)["cases"] == before


@pytest.mark.parametrize("extra", [["-q"], ["--laps", "3"], ["--out", "elsewhere"],
                                   ["--overwrite"], ["--controllers=mpc"]])
def test_resume_still_takes_no_other_options(lqr_run, capsys, extra):
    err = one_line_exit_2(["--resume", str(lqr_run), *extra], capsys)
    assert f"--resume DIR takes no other options (got {' '.join(extra)})" in err


# --- what the run depends on (class 3) ---------------------------------------------------

def test_a_run_stores_the_digest_of_its_track(lqr_run):
    inputs = load_results(lqr_run)["meta"]["inputs"]
    assert inputs == {"track": TRACK, "track_file": None, "plant_file": None,
                      "track_sha256": track_digest(load_track(TRACK).as_data())}


def test_a_run_with_a_relative_track_path_resumes_from_another_directory(tmp_path,
                                                                         monkeypatch):
    (tmp_path / "here").mkdir()
    _track_file(tmp_path / "here")
    monkeypatch.chdir(tmp_path / "here")
    assert main(["--controllers", "lqr", "--track", "loop.toml", "-q", "--out", "run"]) == 0
    assert load_results(Path("run"))["meta"]["inputs"]["track_file"] == str(
        tmp_path / "here" / "loop.toml")
    monkeypatch.chdir(tmp_path)
    assert main(["--resume", "here/run"]) == 0  # loop.toml is not in this directory


def _track_file(tmp_path):
    path = tmp_path / "loop.toml"
    path.write_text((resources.files("qpbench.world.tracks") / "loop.toml").read_text())
    return path


def test_resume_refuses_a_track_file_edited_since_the_run_began(tmp_path, capsys):
    track, out = _track_file(tmp_path), tmp_path / "run"
    assert main(["--controllers", "lqr", "--track", str(track), "-q", "--out", str(out)]) == 0
    before = (out / "results.json").read_bytes()
    track.write_text(track.read_text() + "# a comment changes no number\n")
    assert main(["--resume", str(out)]) == 0  # the same track: resumable
    track.write_text(track.read_text().replace("width = 15.0", "width = 16.0"))
    err = one_line_exit_2(["--resume", str(out)], capsys)
    assert f"the track '{track}' changed since the run began" in err
    assert json.loads((out / "results.json").read_bytes())["cases"] == json.loads(
        before)["cases"]


def test_a_run_from_before_inputs_were_stored_is_checked_by_its_track_data(lqr_run, capsys):
    edit_meta(lqr_run, inputs=None)
    assert main(["--resume", str(lqr_run)]) == 0
    doc = json.loads((lqr_run / "results.json").read_text())
    assert "inputs" not in doc["meta"]  # a resume keeps the run's metadata as it was
    doc["meta"]["track"]["width"] = 99.0
    (lqr_run / "results.json").write_text(json.dumps(doc))
    assert "the track 'loop' changed" in one_line_exit_2(["--resume", str(lqr_run)], capsys)


def test_resume_refuses_other_solver_or_qpbench_versions(lqr_run, capsys):
    command = ["qpbench", "run", "--controllers", "lqr,mpc", "--solvers", "osqp", "--track",
               TRACK, "--no-replay", "-q", "--out", str(lqr_run)]
    before = edit_meta(lqr_run, command=command, solver_versions={"osqp": "0.0.1"})
    err = one_line_exit_2(["--resume", str(lqr_run)], capsys)
    assert "osqp is" in err and "the run began with 0.0.1" in err
    assert (lqr_run / "results.json").read_bytes() == before  # nothing flew
    edit_meta(lqr_run, command=command, solver_versions=None, qpbench_version="0.0.0")
    assert "it began with qpbench 0.0.0" in one_line_exit_2(["--resume", str(lqr_run)], capsys)


# --- only a run is resumed (class 3) ------------------------------------------------------

@pytest.mark.parametrize("command", [
    ["qpbench", "sweep", "grid.toml"], ["qpbench", "replay", "t.npz"], ["qpbench"], [],
    "qpbench run", ["qpbench", "run", 5], [1, 2], None, {"run": True},
    ["python", "run", "--controllers", "lqr"],
])
def test_resume_refuses_a_stored_command_that_is_not_a_run(lqr_run, capsys, command):
    before = edit_meta(lqr_run, command=command)  # None: no command stored at all
    assert refused_as_no_run(one_line_exit_2(["--resume", str(lqr_run)], capsys))
    assert (lqr_run / "results.json").read_bytes() == before


def refused_as_no_run(err):
    """The refusal of a stored command: not a run, or (a wrong type) a damaged results file."""
    return "holds no resumable run" in err or (
        "results.json' is damaged: results.meta" in err)


def test_resume_refuses_results_without_metadata(lqr_run, capsys):
    doc = json.loads((lqr_run / "results.json").read_text())
    doc["meta"] = ["not", "a", "mapping"]
    (lqr_run / "results.json").write_text(json.dumps(doc))
    assert refused_as_no_run(one_line_exit_2(["--resume", str(lqr_run)], capsys))


# --- what an interruption left undone (class 3) ------------------------------------------

def test_resume_after_an_interruption_in_the_replay_replays_and_reports(tmp_path,
                                                                        monkeypatch):
    out = tmp_path / "run"

    def interrupted(self, passes, repeat):
        raise KeyboardInterrupt

    with monkeypatch.context() as patch:
        patch.setattr(replay_module._Replay, "take_turns", interrupted)
        assert main(["--controllers", "mpc", "--solvers", "osqp", "--track", TRACK, "-q",
                     "--out", str(out)]) == 130
    doc = load_results(out)
    assert [c["id"] for c in doc["cases"]] == ["mpc/osqp/hot/default/safe"]
    assert "replayed" not in doc["meta"] and not (out / "report.md").exists()
    assert (out / "mpc.trace.npz").is_file()  # kept until it is replayed
    assert main(["--resume", str(out)]) == 0
    doc = load_results(out)
    assert doc["meta"]["replayed"] is True and (out / "report.md").exists()
    assert not (out / "mpc.trace.npz").exists()  # replayed: the report does not read it
    replay = json.loads((out / "replay.json").read_text())
    assert [e["id"] for e in replay["entries"]] == ["osqp/hot/default"]
    assert replay["meta"]["qps"] == doc["cases"][0]["solves"]["count"]

    def not_again(*args, **kwargs):
        raise AssertionError("the replay ran to its end already")

    monkeypatch.setattr(runner, "run_replay", not_again)
    assert main(["--resume", str(out)]) == 0


def test_an_interruption_before_the_first_case_leaves_a_run_to_resume(tmp_path, capsys,
                                                                      monkeypatch):
    out = tmp_path / "run"

    def interrupted(*args):
        raise KeyboardInterrupt

    with monkeypatch.context() as patch:
        patch.setattr(runner, "_fly", interrupted)
        assert main([*LQR, "--out", str(out)]) == 130
    assert "interrupted" in capsys.readouterr().err
    assert load_results(out)["cases"] == []
    assert "already holds a run's results" in one_line_exit_2([*LQR, "--out", str(out)],
                                                              capsys)
    assert main(["--resume", str(out)]) == 0
    assert [c["id"] for c in load_results(out)["cases"]] == ["lqr"]


# --- a stored --record never chooses where a resume writes (class 7) ------------------------

@pytest.mark.parametrize("where", ["ABSOLUTE", "../outside.npz", "run/../x.npz", "x.npz"])
def test_resume_refuses_a_stored_record_outside_the_run(lqr_run, capsys, monkeypatch, where):
    monkeypatch.chdir(lqr_run.parent)
    if where == "ABSOLUTE":
        where = str(lqr_run.parent / "elsewhere" / "trace.npz")
    command = ["qpbench", "run", "--controllers", "mpc", "--solvers", "piqp", "--track",
               TRACK, "--no-replay", "-q", "--record", where, "--out", str(lqr_run)]
    before = edit_meta(lqr_run, command=command)
    err = one_line_exit_2(["--resume", str(lqr_run)], capsys)
    assert "records its trace to" in err and "outside its directory" in err
    assert (lqr_run / "results.json").read_bytes() == before
    assert not (lqr_run.parent / where).exists()


def test_resume_takes_a_stored_record_inside_the_run(lqr_run, monkeypatch):
    from qpbench.cli.main import _check_stored_record

    monkeypatch.chdir(lqr_run.parent)
    _check_stored_record(Path("run/trace.npz"), lqr_run)  # inside: no error
    _check_stored_record(None, lqr_run)
