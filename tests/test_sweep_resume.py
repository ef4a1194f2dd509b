"""An interrupted sweep resumes (issue 32, class 5): ``qpbench sweep --resume DIR``.

The sweep is stopped by Ctrl-C after its first point is saved; ``--resume`` flies the
others with the grid and settings the results stored (from another directory, its file
gone), keeps the finished point as it was, and refuses what would make another sweep.
"""

import json
import shutil
from importlib import resources

import pytest
from support import one_error

from qpbench.cli.main import main
from qpbench.results.files import load_results
from qpbench.run import sweep

GRID = """
[sweep]
controllers = ["lqr"]
[grid]
solvers = ["osqp"]
horizon = [10, 20, 30]
tracks = ["{track}"]
"""


@pytest.fixture
def interrupted(tmp_path, monkeypatch, capsys):
    """A sweep of three points, stopped by Ctrl-C once its first point is saved."""
    track = tmp_path / "loop.toml"
    track.write_text((resources.files("qpbench.world.tracks") / "loop.toml").read_text())
    grid = tmp_path / "grid" / "sweep.toml"
    grid.parent.mkdir()
    grid.write_text(GRID.format(track=track))
    real = sweep.execute

    def stopped_after_one(points, settings, jobs, scheduler, on_done, *args):
        def done(point, run):
            on_done(point, run)
            raise KeyboardInterrupt  # Ctrl-C, as the first point is saved

        real(points, settings, jobs, scheduler, done, *args)

    monkeypatch.setattr(sweep, "execute", stopped_after_one)
    out = tmp_path / "out"
    assert main(["sweep", str(grid), "--jobs", "1", "--set", "osqp.max_iter=777",
                 "--out", str(out)]) == 130
    monkeypatch.setattr(sweep, "execute", real)
    capsys.readouterr()
    return out, grid, track


def test_an_interrupted_sweep_resumes_keeping_its_finished_point(
        interrupted, tmp_path, monkeypatch, capsys):
    out, grid, _ = interrupted
    first = load_results(out)["cases"]
    assert len(first) == 1
    shutil.rmtree(grid.parent)  # the sweep file is gone: the results hold its grid
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    assert main(["sweep", "--resume", str(out), "--jobs", "1"]) == 0
    said = capsys.readouterr().out
    assert f"{first[0]['id']}: finished before, kept" in said
    assert "2 of 3 points on 1 local worker(s)" in said
    doc = load_results(out)
    assert [c["id"] for c in doc["cases"]][0] == first[0]["id"]
    assert doc["cases"][0] == first[0]  # kept as it was
    assert sorted(c["params"]["horizon"] for c in doc["cases"]) == [10, 20, 30]
    assert doc["meta"]["sweep"]["settings"] == {"osqp": {"max_iter": 777}}
    assert len(doc["meta"]["resumed"]) == 1
    rows = (out / "solves.csv").read_text().splitlines()
    assert rows[0].startswith("case,")
    assert (out / "report.md").is_file()


def test_a_resume_refuses_what_would_make_another_sweep(interrupted, tmp_path, capsys):
    out, grid, track = interrupted
    one_error(capsys, ["sweep", str(grid), "--resume", str(out)], "takes no a sweep file")
    one_error(capsys, ["sweep", "--resume", str(out), "--set", "osqp.max_iter=5"], "--set")
    one_error(capsys, ["sweep", "--resume", str(out), "--overwrite"], "--overwrite")
    one_error(capsys, ["sweep", "--resume", str(out), "--out", str(tmp_path / "x")],
              "another --out")
    one_error(capsys, ["sweep"], "needs a sweep file")


def test_a_changed_track_or_another_commands_results_are_not_resumed(interrupted, tmp_path,
                                                                    capsys):
    out, _, track = interrupted
    text = track.read_text()
    assert "width = 15.0" in text
    track.write_text(text.replace("width = 15.0", "width = 14.0", 1))
    one_error(capsys, ["sweep", "--resume", str(out)], "changed since the")
    run = tmp_path / "run"
    shutil.copytree(out, run)
    path = run / "results.json"
    doc = json.loads(path.read_text())
    del doc["meta"]["sweep"]
    path.write_text(json.dumps(doc))
    one_error(capsys, ["sweep", "--resume", str(run)], "holds no sweep to resume")
