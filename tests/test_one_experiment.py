"""An experiment is everything that defines it (issue 32, class 4).

``run --resume`` refuses a plant file whose parameters changed (by its content: a
comment is no change) and finds it from any directory; ``compare`` refuses two runs whose
plants, or whose cases' safe sets, differ, naming what differs; ``optimal --from`` takes
a ``--track`` by its content, not its name.
"""

import json
import shutil
from importlib import resources
from pathlib import Path

import pytest
from support import one_error

from qpbench.cli.main import main

SMALL_RUN = Path(__file__).parent / "data" / "small-run"
LQR = ["--controllers", "lqr", "--track", "loop", "--no-replay", "-q"]


def _plant_file(where):
    path = where / "plant.toml"
    path.write_text((resources.files("qpbench.world.plants") / "nonlinear.toml").read_text())
    return path


@pytest.fixture
def plant_run(tmp_path, monkeypatch):
    """An LQR run on a plant file named by a relative path, from ``tmp_path/here``."""
    here = tmp_path / "here"
    here.mkdir()
    plant = _plant_file(here)
    monkeypatch.chdir(here)
    assert main([*LQR, "--plant", "nonlinear", "--plant-file", "plant.toml",
                 "--out", "run"]) == 0
    return here / "run", plant


def test_a_resume_finds_its_plant_file_from_any_directory(plant_run, tmp_path, monkeypatch):
    run, plant = plant_run
    plant.write_text(plant.read_text() + "\n# a comment changes no parameter\n")
    monkeypatch.chdir(tmp_path)  # plant.toml is not here
    assert main(["--resume", str(run)]) == 0


def test_a_resume_refuses_a_plant_whose_parameters_changed(plant_run, capsys):
    run, plant = plant_run
    plant.write_text(plant.read_text().replace("drag = [0.05, 0.05, 0.05]",
                                               "drag = [0.05, 0.05, 0.06]"))
    one_error(capsys, ["--resume", str(run)], "its plant changed since the run began",
              "params.drag[2]: 0.05 against 0.06")


@pytest.fixture
def pair(tmp_path):
    base, new = tmp_path / "base", tmp_path / "new"
    for place in (base, new):
        shutil.copytree(SMALL_RUN, place)
    return base, new


def _edit(run, change):
    path = run / "results.json"
    doc = json.loads(path.read_text())
    change(doc)
    path.write_text(json.dumps(doc))


def test_compare_refuses_runs_on_plants_of_other_parameters(pair, capsys):
    base, new = pair
    plant = {"name": "nonlinear", "params": {"gravity": 9.812, "drag": [0.05, 0.05, 0.05]}}
    _edit(base, lambda d: d["meta"].update(plant=plant))
    other = {**plant, "params": {**plant["params"], "drag": [0.05, 0.05, 0.0]}}
    _edit(new, lambda d: d["meta"].update(plant=other))
    one_error(capsys, ["compare", str(base), str(new)], "different plants",
              "plant.params.drag[2]: 0.05 against 0.0")
    _edit(new, lambda d: d["meta"].update(plant=plant))
    assert main(["compare", str(base), str(new)]) == 0


def test_compare_refuses_a_case_whose_safe_set_was_chosen_otherwise(pair, capsys):
    base, new = pair
    lmpc = next(c["id"] for c in json.loads((base / "results.json").read_text())["cases"]
                if c["controller"] == "lmpc")

    def rule(name):
        def change(doc):
            for case in doc["cases"]:
                if case["id"] == lmpc:
                    case["safe_set_from"] = name
        return change

    _edit(base, rule("last"))
    _edit(new, rule("fastest"))
    one_error(capsys, ["compare", str(base), str(new)], f"flew {lmpc} differently",
              "safe_set_from is 'last' in BASE, 'fastest' in NEW")


def test_optimal_takes_a_track_by_its_content_not_its_name(tmp_path, capsys):
    track = tmp_path / "loop.toml"
    text = (resources.files("qpbench.world.tracks") / "loop.toml").read_text()
    assert "width = 15.0" in text
    track.write_text(text.replace("width = 15.0", "width = 14.0"))  # its name, other tube
    one_error(capsys, ["optimal", "--from", str(SMALL_RUN), "--track", str(track),
                       "--out", str(tmp_path / "o.npz")],
              "is not the track of the run", "other geometry")
