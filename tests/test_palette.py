"""One colour per solver across every figure: the palette, and every figure module using it."""

import re
from pathlib import Path

import pytest
from matplotlib.colors import to_hex

from qpbench import solvers
from qpbench.report import figures, palette, tradeoff_figures
from qpbench.report.palette import LQR_COLOUR, label_solver, line_styles, solver_colour

REPORT = Path(palette.__file__).parent
DRAWS = re.compile(r"\.(plot|step|scatter|errorbar)\(")


def test_every_registered_backend_has_a_colour_of_its_own():
    native = sorted(solvers._KNOWN)
    colours = [palette.SOLVER_COLOURS.get(name) for name in native]
    assert None not in colours, [n for n, c in zip(native, colours) if c is None]
    assert len({to_hex(c) for c in colours} | {to_hex(LQR_COLOUR)}) == len(native) + 1


def test_a_solver_keeps_its_colour_whatever_else_the_run_has():
    alone = solver_colour("piqp")
    assert line_styles(["lmpc/piqp/hot/default/paper"])["lmpc/piqp/hot/default/paper"][0] \
        == alone
    many = line_styles(["lmpc/osqp/hot/default/paper", "lmpc/clarabel/hot/default/safe",
                        "lmpc/piqp/hot/default/paper", "lmpc/piqp/hot/default/safe"])
    assert many["lmpc/piqp/hot/default/paper"][0] == many["lmpc/piqp/hot/default/safe"][0] \
        == alone
    assert many["lmpc/piqp/hot/default/paper"][1] != many["lmpc/piqp/hot/default/safe"][1]


@pytest.mark.parametrize("label, solver", [
    ("lmpc/piqp/hot/default/paper", "piqp"), ("lqr", None), ("mpc/osqp/hot/default/safe", "osqp"),
    ("qpsolvers:daqp/cold/default", "qpsolvers:daqp"), ("piqp/hot/high", "piqp"),
])
def test_the_solver_is_read_from_case_ids_and_replay_labels(label, solver):
    assert label_solver(label) == solver


def test_the_generic_route_takes_its_native_twins_colour_and_others_a_stable_one():
    assert solver_colour("qpsolvers:osqp") == solver_colour("osqp")
    assert solver_colour("qpsolvers:proxqp") == solver_colour("proxqp") == solver_colour(
        "proxsuite")
    assert solver_colour(None) == LQR_COLOUR
    spare = solver_colour("qpsolvers:scs")
    assert spare in palette.SPARE_COLOURS and spare == solver_colour("scs")


def test_every_module_that_draws_takes_its_colours_from_the_palette():
    drawing = [p for p in REPORT.glob("*.py") if DRAWS.search(p.read_text())]
    assert len(drawing) >= 5
    for path in drawing:
        source = path.read_text()
        assert "qpbench.report.palette import" in source, path.name


@pytest.fixture
def drawn(monkeypatch):
    kept = {}
    monkeypatch.setattr(figures, "_save", lambda fig, path: kept.setdefault(path.name, fig))
    return kept


def _colours(fig):
    return {line.get_label(): to_hex(line.get_color()) for ax in fig.axes
            for line in ax.get_lines() if not line.get_label().startswith("_")}


def test_the_learning_curves_and_the_profile_draw_each_solver_in_its_colour(drawn, tmp_path):
    curves = {"lmpc/osqp/hot/default/paper": [60.0, 50.0],
              "lmpc/piqp/hot/default/paper": [56.0, 41.0],
              "lmpc/piqp/hot/default/safe": [57.0, 42.0]}
    figures.learning_curves(curves, 130.0, tmp_path / "learning.png")
    figures.performance_profile([1.0, 2.0], {"piqp/hot/default": [0.5, 1.0],
                                             "osqp/hot/default": [0.2, 0.9]},
                                tmp_path / "profile.png")
    learning, profile = _colours(drawn["learning.png"]), _colours(drawn["profile.png"])
    for label in curves:
        assert learning[label] == to_hex(solver_colour(label_solver(label)))
    assert profile["piqp/hot/default"] == learning["lmpc/piqp/hot/default/paper"]
    assert profile["osqp/hot/default"] == learning["lmpc/osqp/hot/default/paper"]


def test_the_tradeoff_marks_a_solvers_forms_apart_in_its_colour():
    assert tradeoff_figures._dash("paper") != tradeoff_figures._dash("safe")
