"""The ltv model: MPC and LMPC linearise the nonlinear plant along their plan, within its bounds."""

import numpy as np
import pytest
from support import one_error

from qpbench.control.ltv import AlongThePlan, check_model
from qpbench.control.scenario import ConstraintForm, World, input_range
from qpbench.errors import ConfigError
from qpbench.run.cases import Case, RunOptions, plan_cases
from qpbench.run.flight import run_case
from qpbench.world.drone import DroneModel, S, U
from qpbench.world.plant import NonlinearPlant, PlantParameters
from qpbench.world.plant_file import load_plant
from qpbench.world.track_file import load_track

MODEL = DroneModel.paper()
PLANT = load_plant("nonlinear", MODEL)
BOUND_TOL = 1e-3
"""How far past a bound a flown state or input may be: the harness's row rule (1e-3 of the
bound's size), since the QPs hold their bounds to the solver's accuracy."""


@pytest.fixture(scope="module")
def loop_world():
    return World(load_track("loop"), plant=PLANT, model="ltv")


class Recording:
    """A plant that records the points it is linearised about, and linearises as ``PLANT``."""

    def __init__(self):
        self.points = []

    def linearise(self, xs, us, out=None):
        self.points.append((xs.copy(), us.copy()))
        return PLANT.linearise(xs, us, out)

    def jacobian_pattern(self):
        return PLANT.jacobian_pattern()


def test_the_stages_are_linearised_along_the_shifted_plan(loop_world):
    form = ConstraintForm.named("safe")
    mpc = loop_world.mpc(form)
    inner = loop_world.mpc_parameters(mpc, form).inner
    plant = Recording()
    params = AlongThePlan(inner, plant, MODEL.hover_input)
    x = np.zeros(10)
    params.write(x, None)  # no plan: hover at the drone's position
    xs, us = plant.points[-1]
    assert np.array_equal(xs, np.zeros((mpc.horizon.N, 10)))
    assert np.array_equal(us, np.tile(MODEL.hover_input, (mpc.horizon.N, 1)))
    rng = np.random.default_rng(1)
    plan = rng.normal(size=mpc.qp.n) * 0.1
    x = rng.normal(size=10) * 0.1
    params.write(x, plan)
    xs, us = plant.points[-1]
    states, inputs = mpc.states(plan), mpc.inputs(plan)
    assert np.array_equal(xs[0], x) and np.array_equal(us[0], inputs[1])
    assert np.array_equal(xs[1:-1], states[2:-1]) and np.array_equal(us[1:-1], inputs[2:])
    assert np.array_equal(xs[-1], states[-1]) and np.array_equal(us[-1], inputs[-1])
    A, B, c = PLANT.linearise(xs, us)
    dyn = mpc.horizon.dynamics.index()
    assert np.array_equal(mpc.qp.l[dyn], c)  # the stages reached the QP


def test_the_ltv_worlds_qps_carry_the_vehicles_bounds(loop_world):
    bounds = PLANT.params.bounds
    for f in (loop_world.mpc(ConstraintForm.named("safe")),
              loop_world.lmpc(ConstraintForm.named("paper"))):
        boxes = f.horizon.boxes
        assert np.array_equal(boxes.x_hi, bounds.x_hi) and np.array_equal(boxes.u_lo, bounds.u_lo)
        assert boxes.u_lo[U.THRUST] == 0.0 and boxes.x_hi[S.TH1] == PLANT.params.max_tilt
        assert f.horizon.varying is not None
    assert input_range("ltv", PLANT) == (tuple(bounds.u_lo), tuple(bounds.u_hi))
    assert input_range("affine", PLANT) is None
    paper = World(load_track("loop"), plant=PLANT)
    assert paper.mpc(ConstraintForm.named("safe")).horizon.varying is None
    assert paper.boxes.u_lo[U.THRUST] == -20.0


def test_the_saturated_lqr_lap_holds_the_vehicles_bounds(loop_world):
    lap = loop_world.lqr_lap
    x, u = lap.log.x[: lap.steps + 1], lap.log.u[: lap.steps]
    p = PLANT.params
    assert lap.completed and lap.max_excursion_m == 0.0
    assert np.abs(x[:, [S.TH1, S.TH2]]).max() <= p.max_tilt
    assert np.abs(x[:, [S.DTH1, S.DTH2]]).max() <= p.max_tilt_rate
    assert u[:, U.THRUST].min() >= 0.0 and u[:, U.THRUST].max() <= p.max_thrust
    cap = loop_world.lqr_controller().hi[U.PITCH]
    assert np.abs(u[:, [U.PITCH, U.ROLL]]).max() <= cap < 15.0


@pytest.mark.parametrize("controller", ["mpc", "lmpc"])
def test_an_ltv_lap_flies_inside_the_tube_and_the_bounds(loop_world, controller):
    case = Case(controller, "piqp", "hot", "default", "loop", "safe", plant="nonlinear",
                model="ltv")
    options = RunOptions(laps=2, input_bounds=input_range("ltv", PLANT))
    run = run_case(loop_world, case, options)
    assert run.entry["status"] == "ok", run.entry["error"]
    p = PLANT.params
    for lap in run.entry["laps"]:
        assert lap["completed"] and lap["max_track_violation_m"] == 0.0
        assert lap["max_tilt_rad"] <= p.max_tilt * (1 + BOUND_TOL)
        assert lap["max_tilt_rate_rad_s"] <= p.max_tilt_rate * (1 + BOUND_TOL)
        assert lap["min_thrust"] >= -BOUND_TOL * p.max_thrust
        assert lap["max_input_violation_rel"] <= BOUND_TOL
    assert run.entry["solves"]["failed"] == 0
    if controller == "lmpc":
        first, second = (lap["lap_time_s"] for lap in run.entry["laps"])
        assert second <= first


def test_the_model_names_the_case_and_needs_the_nonlinear_plant():
    cases = plan_cases(["lqr", "mpc"], ["piqp"], ["hot"], ["default"], ["safe"], "loop",
                       plant="nonlinear", model="ltv")
    assert [c.id for c in cases] == ["lqr/nonlinear/ltv", "mpc/piqp/hot/default/safe/nonlinear/ltv"]
    with pytest.raises(ConfigError, match="give --plant nonlinear"):
        World(load_track("loop"), model="ltv")
    with pytest.raises(ConfigError, match="unknown model 'rigid'"):
        check_model("rigid", PLANT)
    check_model("ltv", NonlinearPlant(MODEL, PlantParameters()))


def test_bad_model_options_are_one_line(capsys, tmp_path):
    out = ["--out", str(tmp_path / "o")]
    one_error(capsys, ["--model", "ltv", *out], "ltv model", "--plant nonlinear")
    one_error(capsys, ["--model", "rigid", "--plant", "nonlinear", *out],
              "unknown model 'rigid'", "affine, ltv")


def _solve_steps(world, form_name, solver, steps=4, mode="hot"):
    """Objectives of a few consecutive ltv MPC steps, each on freshly linearised stages."""
    import importlib.util

    from qpbench.solvers import make_backend
    from qpbench.solvers.forms import build_form, with_form

    package = {"hpipm": "casadi", "hpipm-casadi": "casadi", "daqp": "daqp"}.get(solver, solver)
    if importlib.util.find_spec(package) is None:
        pytest.skip(f"{solver} is not installed")
    tube = ConstraintForm.named("safe")
    mpc = world.mpc(tube)
    params = world.mpc_parameters(mpc, tube)
    form = build_form(form_name, mpc.qp)
    backend = with_form(make_backend(solver, form.qp, mode=mode, profile="high",
                                     form=form.name), form)
    x, plan, objectives = np.zeros(10), None, []
    for _ in range(steps):
        update, _ = params.write(x, plan)
        result = backend.solve(update, None)
        assert result.x is not None, result.message
        plan = result.x
        objectives.append(mpc.qp.objective(plan))
        x = PLANT.step(x, mpc.inputs(plan)[0])
    return np.array(objectives)


@pytest.mark.parametrize("form_name, solver", [("condensed", "piqp"), ("condensed", "daqp"),
                                               ("stagewise", "hpipm"),
                                               ("stagewise", "hpipm-casadi")])
def test_every_form_poses_the_same_time_varying_qps(loop_world, form_name, solver):
    """Consecutive steps on stages linearised along the plan: each form's optimum is the
    sparse one's (the stages change every step, so a form that kept stale ones would differ)."""
    reference = _solve_steps(loop_world, "sparse", "piqp")
    assert np.allclose(_solve_steps(loop_world, form_name, solver), reference, rtol=1e-6)


def test_the_report_sets_what_each_case_flew_beside_the_vehicles_bounds():
    from qpbench.report.vehicle import vehicle_section

    meta = {"world": {"model": "ltv"},
            "plant": {"name": "nonlinear", "params": {"max_tilt": 0.5, "max_tilt_rate": 5.0,
                                                       "max_thrust": 20.0}}}
    lap = {"max_tilt_rad": 0.5004, "max_tilt_rate_rad_s": 4.0, "min_thrust": -0.01,
           "max_thrust": 20.0}
    over = {**lap, "max_tilt_rad": 0.51}
    cases = [{"id": "held", "laps": [lap, lap]}, {"id": "over", "laps": [lap, over]},
             {"id": "old", "laps": [{"lap_time_s": 1.0}]}]
    text = "\n".join(vehicle_section(cases, meta))
    assert "| held | 0.5004 | 4.000 | -0.0100 | 20.000 | yes |" in text
    assert "| over | 0.5100 |" in text and text.count("| no |") == 1
    assert "| old | - | - | - | - | - |" in text
    assert vehicle_section(cases, {"world": {"model": "affine"}, "plant": meta["plant"]}) == []
    assert vehicle_section(cases, {}) == []
