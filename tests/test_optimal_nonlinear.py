"""The time-optimal lap of the nonlinear plant: its step, its bounds, its file and report."""

import json
from dataclasses import asdict, replace

import numpy as np
import pytest
from support import one_error

ca = pytest.importorskip("casadi")

from qpbench.cli.main import main  # noqa: E402
from qpbench.control.optimal import CHECK_TOL, check_lap  # noqa: E402
from qpbench.control.optimal_dynamics import AffineLap, NonlinearLap  # noqa: E402
from qpbench.control.optimal_nlp import SOLVED, MaxProgress  # noqa: E402
from qpbench.control.scenario import World  # noqa: E402
from qpbench.errors import ResultsError  # noqa: E402
from qpbench.results.optimal_file import read_optimal, write_optimal  # noqa: E402
from qpbench.run.optimal import GUESS_TILT, centreline_lap  # noqa: E402
from qpbench.world.drone import (  # noqa: E402
    INPUT_BOUND,
    N_STATES,
    POSITION,
    STATE_BOUND,
    DroneModel,
    S,
    U,
)
from qpbench.world.plant import NonlinearPlant, PlantParameters  # noqa: E402
from qpbench.world.plant_file import load_plant  # noqa: E402
from qpbench.world.track_file import load_track  # noqa: E402

MODEL = DroneModel.paper()
PLANT = load_plant("nonlinear", MODEL)
"""The bundled plant: 3 % weaker thrust, drag, two RK4 substeps, tilt 0.5 rad."""
ODD = NonlinearPlant(MODEL, PlantParameters(thrust_map_error=0.1, drag=(0.4, 0.2, 0.1),
                                            substeps=5, max_tilt=0.3, max_thrust=30.0))
"""Another plant: every parameter away from the bundled one."""
GREEDY_STEPS = 240
"""A greedy lap of the loop that short of the finish (its optimal lap takes about 505)."""


def _random(rng, n):
    x = rng.uniform(-1, 1, (n, N_STATES)) * [150, 40, 1.5, 20, 150, 40, 1.5, 20, 150, 40]
    u = rng.uniform([-15, -5, 0], [15, 5, 30], (n, 3))
    return x, u


def _symbolic(dynamics, x, u):
    xs, us = ca.MX.sym("x", N_STATES, len(x)), ca.MX.sym("u", 3, len(x))
    return np.asarray(ca.Function("f", [xs, us], [dynamics.symbolic(xs, us)])(x.T, u.T)).T


@pytest.mark.parametrize("plant", [PLANT, ODD], ids=["bundled", "odd"])
def test_the_symbolic_step_is_the_plants(plant):
    x, u = _random(np.random.default_rng(3), 500)
    exact = np.stack([plant.step(xk, uk) for xk, uk in zip(x, u)])
    assert np.abs(_symbolic(NonlinearLap(plant), x, u) - exact).max() <= 1e-12
    assert np.array_equal(NonlinearLap(plant).step_rows(x, u), exact)


def test_the_affine_symbolic_step_is_the_model():
    x, u = _random(np.random.default_rng(4), 200)
    model = x @ MODEL.A.T + u @ MODEL.B.T + MODEL.C
    assert np.abs(_symbolic(AffineLap(MODEL), x, u) - model).max() <= 1e-12


@pytest.fixture(scope="module")
def loop():
    return World(load_track("loop"), plant=PLANT)


def test_the_affine_nlps_boxes_are_the_papers_to_the_bit(loop):
    """The NLP's variable bounds of the affine lap, as they were written before the plant."""
    n = 7
    bounds = MaxProgress(MODEL, loop.waypoints, n)._bounds()
    box = np.tile(STATE_BOUND, n + 1)
    box[:N_STATES] = 0.0
    ubar = np.tile(INPUT_BOUND, n)
    lbx, ubx = bounds["lbx"][: -(n + 1)], bounds["ubx"][: -(n + 1)]
    assert lbx.tobytes() == np.r_[-box, -ubar].tobytes()
    assert ubx.tobytes() == np.r_[box, ubar].tobytes()


def test_the_nonlinear_nlps_boxes_are_the_plants(loop):
    n = 7
    bounds = MaxProgress(PLANT, loop.waypoints, n)._bounds()
    vb = PLANT.params.bounds
    x_lo = bounds["lbx"][N_STATES : N_STATES * (n + 1)].reshape(n, N_STATES)
    u_hi = bounds["ubx"][N_STATES * (n + 1) : -(n + 1)].reshape(n, 3)
    u_lo = bounds["lbx"][N_STATES * (n + 1) : -(n + 1)].reshape(n, 3)
    assert (x_lo == vb.x_lo).all() and (u_hi == vb.u_hi).all() and (u_lo == vb.u_lo).all()
    assert x_lo[0, S.TH1] == -0.5 and x_lo[0, S.DTH2] == -5.0 and u_lo[0, U.THRUST] == 0.0


@pytest.fixture(scope="module")
def greedy(loop):
    """The plant's greedy lap of GREEDY_STEPS steps from the centreline guess."""
    guess = centreline_lap(loop).guess(GREEDY_STEPS)
    return MaxProgress(PLANT, loop.waypoints, GREEDY_STEPS, objective="sum").solve(*guess)


def test_a_greedy_lap_keeps_the_plants_bounds_and_the_tube(loop, greedy):
    assert greedy.status == SOLVED
    assert greedy.drift <= 1e-7  # IPOPT's states against the plant's flight of its inputs
    check = check_lap(PLANT, loop.waypoints, greedy.x, greedy.u)
    assert check.worst <= CHECK_TOL and check.finish_step is None
    vb = PLANT.params.bounds
    assert (greedy.x >= vb.x_lo - CHECK_TOL).all() and (greedy.x <= vb.x_hi + CHECK_TOL).all()
    assert (greedy.u >= vb.u_lo - CHECK_TOL).all() and (greedy.u <= vb.u_hi + CHECK_TOL).all()
    assert np.abs(greedy.x[:, [S.TH1, S.TH2]]).max() > 0.49  # the bound binds


def test_the_greedy_lap_flown_again_on_the_plant_is_that_lap(greedy):
    x = np.zeros_like(greedy.x)
    for k, u in enumerate(greedy.u):
        x[k + 1] = PLANT.step(x[k], u)
    assert np.abs(x - greedy.x).max() <= 1e-9


def test_the_check_holds_the_plants_bounds(loop, greedy):
    """Where the affine model's boxes are wider: a negative thrust, a tilt past 0.5 rad."""
    u = greedy.u.copy()
    u[5, U.THRUST] = -1e-3
    assert check_lap(PLANT, loop.waypoints, greedy.x, u).input_excess == pytest.approx(1e-3)
    assert check_lap(MODEL, loop.waypoints, greedy.x, u).input_excess < 1e-9  # u3 >= -20
    x = greedy.x.copy()
    x[9, S.TH2] = -0.5 - 2e-3
    assert check_lap(PLANT, loop.waypoints, x, greedy.u).state_excess == pytest.approx(2e-3)


def test_the_centreline_guess_leaves_the_symmetric_attitude(loop):
    guess = centreline_lap(loop)
    assert np.abs(guess.x[0, POSITION]).max() < 1e-12 and guess.x[0, S.TH1] == 0.0
    assert np.all(guess.x[1:, [S.TH1, S.TH2]] == GUESS_TILT * PLANT.params.max_tilt)
    assert guess.s[-1] >= loop.waypoints.length > guess.s[-2]


# --- the file and the report --------------------------------------------------------------


def _arrays(steps):
    return {"position": np.zeros((steps + 1, 3)), "s": np.zeros(steps + 1),
            "e_l": np.zeros(steps + 1), "e_n": np.zeros(steps + 1), "speed": np.zeros(steps),
            "x": np.zeros((steps + 1, 10)), "u": np.zeros((steps, 3))}


def _record(plant):
    return json.loads(json.dumps({"name": "nonlinear", "params": asdict(plant.params)}))


def _bounds(plant):
    vb = plant.params.bounds
    return {key: getattr(vb, key).tolist() for key in ("x_lo", "x_hi", "u_lo", "u_hi")}


def _meta(steps=300, **extra):
    return {"steps": steps, "lap_time_s": steps * 0.05, "track": "loop",
            "unreached_steps": steps - 1,
            "check": {"defect": 0.0, "input_excess": 0.0, "tube_excess_m": 0.0}, **extra}


def test_the_file_keeps_the_plant_and_its_bounds(tmp_path):
    path = tmp_path / "optimal.npz"
    write_optimal(path, _arrays(4), _meta(4, plant=_record(PLANT), bounds=_bounds(PLANT)))
    meta, _ = read_optimal(path)
    assert meta["version"] == 2 and meta["plant"] == _record(PLANT)
    assert meta["bounds"]["x_hi"][S.TH1] == 0.5 and meta["bounds"]["u_lo"][U.THRUST] == 0.0
    write_optimal(path, _arrays(4), _meta(4))
    assert read_optimal(path)[0]["plant"] == {"name": "affine", "params": None}


def _raw(path, meta):
    """An optimal file whose meta is written as given (NaN too)."""
    doc = {"format": "qpbench-optimal", "version": 2, **meta}
    np.savez(path, meta=np.array(json.dumps(doc)), **_arrays(meta["steps"]))


@pytest.mark.parametrize("field, value, message", [
    ("plant", {"name": 3, "params": None}, "plant.name must be a string"),
    ("plant", {"name": "nonlinear"}, "plant lacks 'params'"),
    ("plant", {"name": "nonlinear", "params": {"drag": [0.1, float("nan"), 0.1]}},
     "plant.params.drag must be a finite number"),
    ("plant", {"name": "nonlinear", "params": {"substeps": True}}, "plant.params.substeps"),
    ("plant", "nonlinear", "plant must be an object"),
    ("bounds", {"x_lo": [0.0] * 9, "x_hi": [0.0] * 10, "u_lo": [0.0] * 3, "u_hi": [0.0] * 3},
     "bounds.x_lo must be a list of 10 values"),
    ("bounds", {"x_lo": [0.0] * 10, "x_hi": [0.0] * 10, "u_lo": [0.0] * 3,
                "u_hi": [0.0, float("inf"), 0.0]}, r"bounds.u_hi\[1\] must be finite"),
    ("bounds", {"x_lo": [1.0] * 10, "x_hi": [0.0] * 10, "u_lo": [0.0] * 3, "u_hi": [0.0] * 3},
     "a lower bound is above its upper bound"),
])
def test_the_file_refuses_a_damaged_plant_or_bounds(tmp_path, field, value, message):
    path = tmp_path / "optimal.npz"
    _raw(path, _meta(4, **{field: value}))
    with pytest.raises(ResultsError, match=message) as exc:
        read_optimal(path)
    assert len(str(exc.value).splitlines()) == 1


def _run_plant(run_dir, record):
    path = run_dir / "results.json"
    doc = json.loads(path.read_text())
    doc["meta"]["plant"] = record
    path.write_text(json.dumps(doc))


def test_the_report_sets_laps_beside_an_optimal_lap_of_their_own_plant(run_dir):
    _run_plant(run_dir, _record(PLANT))
    write_optimal(run_dir / "optimal.npz", _arrays(300),
                  _meta(plant=_record(PLANT), bounds=_bounds(PLANT)))
    assert main(["report", str(run_dir)]) == 0
    text = (run_dir / "report.md").read_text()
    assert "of the same nonlinear plant, parameters, bounds (pitch and roll to 0.5 rad" in text
    assert "thrust 0 to 20) and tube (not relaxed)" in text and "Checked against the plant" in text
    assert "| 1 | +1.25 | +3.10 |" in text


@pytest.mark.parametrize("run_record, lap_plant, phrase", [
    (None, PLANT, "a lap of the plant 'nonlinear', not 'affine' (the run's)"),
    ("bundled", None, "a lap of the plant 'affine', not 'nonlinear' (the run's)"),
    ("bundled", replace(PLANT, params=replace(PLANT.params, drag=(0.1, 0.1, 0.1))),
     "a lap of the nonlinear plant with drag [0.1, 0.1, 0.1], not [0.05, 0.05, 0.05]"),
])
def test_the_report_refuses_an_optimal_lap_of_another_plant(run_dir, run_record, lap_plant,
                                                            phrase):
    if run_record is not None:
        _run_plant(run_dir, _record(PLANT))
    extra = {} if lap_plant is None else {"plant": _record(lap_plant)}
    write_optimal(run_dir / "optimal.npz", _arrays(300), _meta(**extra))
    assert main(["report", str(run_dir)]) == 0
    text = (run_dir / "report.md").read_text()
    line = next(t for t in text.splitlines() if t.startswith("optimal.npz is a lap of"))
    assert phrase in line and "no gap is given" in line
    assert "| lap |" not in text and "**15.00 s**" not in text


def test_the_report_refuses_a_damaged_run_plant(run_dir, capsys):
    _run_plant(run_dir, {"name": "nonlinear", "params": {"drag": "much"}})
    write_optimal(run_dir / "optimal.npz", _arrays(300), _meta())
    one_error(capsys, ["report", str(run_dir)], "results.json", "meta.plant.params.drag")


# --- the command line -----------------------------------------------------------------------


@pytest.mark.parametrize("run_record, options, phrase", [
    (None, ["--plant", "nonlinear"], "was flown on the plant 'affine', not 'nonlinear'"),
    ("bundled", [], "was flown on the plant 'nonlinear', not 'affine'"),
    ("odd", ["--plant", "nonlinear"], "was flown on the nonlinear plant with drag [0.4, 0.2, "
                                       "0.1], not [0.05, 0.05, 0.05]; max_thrust 30.0, not 20.0"),
])
def test_optimal_refuses_a_run_of_another_plant(run_dir, capsys, tmp_path, run_record, options,
                                                phrase):
    if run_record is not None:
        _run_plant(run_dir, _record(PLANT if run_record == "bundled" else ODD))
    one_error(capsys, ["optimal", "--from", str(run_dir), *options,
                       "--out", str(tmp_path / "o.npz")], phrase, "--plant")


def test_optimal_refuses_a_damaged_run_plant(run_dir, capsys, tmp_path):
    _run_plant(run_dir, {"name": "nonlinear", "params": {"drag": [0.1, "x", 0.1]}})
    one_error(capsys, ["optimal", "--from", str(run_dir), "--plant", "nonlinear",
                       "--out", str(tmp_path / "o.npz")], "results.json", "meta.plant")


def test_optimal_refuses_lmpc_options_on_the_plant(capsys, tmp_path):
    out = str(tmp_path / "o.npz")
    one_error(capsys, ["optimal", "--plant", "nonlinear", "--laps", "3", "--out", out],
              "--laps fly LMPC laps of the affine model", "--from DIR")
    one_error(capsys, ["optimal", "--plant", "nonlinear", "--solver", "osqp", "--out", out],
              "--solver")
    one_error(capsys, ["optimal", "--plant", "bumpy", "--out", out], "unknown plant 'bumpy'")
    one_error(capsys, ["optimal", "--plant-file", str(tmp_path / "p.toml"), "--out", out],
              "--plant-file is the nonlinear plant's")


@pytest.mark.slow
def test_the_optimal_lap_of_the_loop_on_the_plant(tmp_path, capsys):
    """End to end: within the plant's bounds and the tube, the plant's own flight, minimal."""
    out = tmp_path / "optimal.npz"
    assert main(["optimal", "--plant", "nonlinear", "--track", "loop", "--out", str(out)]) == 0
    assert "on the nonlinear plant" in capsys.readouterr().out
    meta, lap = read_optimal(out)
    assert meta["plant"] == _record(PLANT) and meta["bounds"] == _bounds(PLANT)
    assert meta["unreached_steps"] == meta["steps"] - 1
    assert max(meta["check"][k] for k in ("defect", "input_excess", "state_excess",
                                          "tube_excess_m")) <= CHECK_TOL
    x, u, vb = lap["x"], lap["u"], PLANT.params.bounds
    assert (x >= vb.x_lo - CHECK_TOL).all() and (x <= vb.x_hi + CHECK_TOL).all()
    assert (u >= vb.u_lo - CHECK_TOL).all() and (u <= vb.u_hi + CHECK_TOL).all()
    assert np.abs(lap["e_l"]).max() <= 7.5 and np.abs(lap["e_n"]).max() <= 7.5
    flown = np.zeros_like(x)
    for k in range(meta["steps"]):
        flown[k + 1] = PLANT.step(flown[k], u[k])
    assert np.abs(flown - x).max() <= 1e-9
