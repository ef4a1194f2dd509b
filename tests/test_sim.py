import dataclasses

import numpy as np
import pytest

from qpbench.control.lqr import LQRController, affine_lqr
from qpbench.world.drone import DT, N_INPUTS, N_STATES, POSITION, DroneModel, S, U
from qpbench.world.sim import LapLimits, LapResult, fly_lap
from qpbench.world.track_file import load_track
from qpbench.world.waypoints import Waypoints

PAPER_LQR_LAP_S = 130.35


class Hover:
    def __init__(self, model):
        self.u = model.hover_input
        self.resets = 0

    def reset(self):
        self.resets += 1

    def control(self, x):
        return self.u


@pytest.fixture(scope="module")
def model():
    return DroneModel.paper()


@pytest.fixture(scope="module")
def waypoints():
    return Waypoints(load_track("paper"))


@pytest.fixture(scope="module")
def gain(model):
    return affine_lqr(model, np.eye(10), np.eye(3))


def lqr_lap(model, waypoints, gain, **kwargs):
    return fly_lap(model, waypoints, LQRController(model, waypoints, gain), **kwargs)


@pytest.fixture(scope="module")
def lap(model, waypoints, gain):
    return lqr_lap(model, waypoints, gain)


def test_lqr_lap_completes_in_paper_time(lap):
    assert lap.completed
    assert lap.reason == ""
    assert lap.lap_time_s == pytest.approx(PAPER_LQR_LAP_S, rel=0.03)
    assert lap.steps == round(lap.lap_time_s / DT)


def test_lqr_lap_stays_in_the_tube(lap):
    assert lap.max_excursion_m <= 0.5
    assert lap.max_excursion_m == max(lap.max_lateral_m, lap.max_vertical_m)
    assert lap.time_outside_s == lap.steps_outside * DT
    assert lap.steps_outside == int((~lap.log.inside).sum())


def test_log_shapes_are_consistent(lap):
    log = lap.log
    n = len(log.u)
    assert n == lap.steps
    assert log.x.shape == (n + 1, N_STATES)
    assert log.u.shape == (n, N_INPUTS)
    for name in ("t", "s", "e_l", "e_n", "inside"):
        assert getattr(log, name).shape == (n + 1,), name
    assert log.speed.shape == (n,)
    np.testing.assert_allclose(log.t, np.arange(n + 1) * DT)


def test_log_starts_at_rest_at_the_origin(lap):
    assert lap.log.s[0] == 0.0
    assert lap.log.e_l[0] == 0.0 and lap.log.e_n[0] == 0.0
    assert not lap.log.x[0].any()


def test_log_is_the_plant_trajectory(model, waypoints, lap):
    log = lap.log
    np.testing.assert_allclose(log.x[1:], log.x[:-1] @ model.A.T + log.u @ model.B.T + model.C,
                               atol=1e-12)
    coords = waypoints.project(log.x[:, POSITION])
    np.testing.assert_allclose(log.e_l, coords.e_l, atol=1e-9)
    np.testing.assert_allclose(log.e_n, coords.e_n, atol=1e-9)
    step = np.linalg.norm(np.diff(log.x[:, POSITION], axis=0), axis=1)
    np.testing.assert_allclose(log.speed, step / DT)


def test_lap_ends_where_progress_reaches_one_length(waypoints, lap):
    s = lap.log.s
    progress = np.cumsum((np.diff(s) + waypoints.length / 2) % waypoints.length
                         - waypoints.length / 2)
    assert progress[-1] >= waypoints.length
    assert progress[-2] < waypoints.length
    assert s[-1] < 0.05 * waypoints.length  # just across s = 0
    assert s[len(s) // 2] == pytest.approx(waypoints.length / 2, rel=0.25)


def test_extra_steps_extend_the_log_not_the_lap(model, waypoints, gain, lap):
    longer = lqr_lap(model, waypoints, gain, extra_steps=60)
    assert longer.completed
    assert len(longer.log.u) == longer.steps + 60
    assert len(longer.log.x) == longer.steps + 61
    assert longer.steps == lap.steps
    assert longer.lap_time_s == lap.lap_time_s
    assert longer.max_excursion_m == lap.max_excursion_m
    np.testing.assert_array_equal(longer.log.x[: lap.steps + 1], lap.log.x)
    assert longer.log.s[-1] > lap.log.s[-1]


def test_hover_forever_does_not_finish(model, waypoints):
    hover = Hover(model)
    result = fly_lap(model, waypoints, hover, limits=LapLimits(max_steps=200, stall_steps=200))
    assert not result.completed
    assert result.steps == 200
    assert "200 steps" in result.reason
    assert len(result.log.u) == 200
    assert hover.resets == 1
    np.testing.assert_allclose(result.log.x[:, POSITION[:2]], 0.0, atol=0)
    assert result.log.inside.all()


def test_hover_with_extra_steps_still_stops_at_max_steps(model, waypoints):
    result = fly_lap(model, waypoints, Hover(model), extra_steps=30, limits=LapLimits(max_steps=50))
    assert not result.completed
    assert len(result.log.u) == 50
    assert result.reason == "no finish within 50 steps"


def test_lqr_lap_is_deterministic(model, waypoints, gain, lap):
    again = lqr_lap(model, waypoints, gain)
    assert isinstance(again, LapResult)
    assert again.steps == lap.steps
    for f in dataclasses.fields(lap.log):
        np.testing.assert_array_equal(getattr(again.log, f.name), getattr(lap.log, f.name),
                                      err_msg=f.name)
    summary = [f.name for f in dataclasses.fields(LapResult) if f.name != "log"]
    assert [getattr(again, n) for n in summary] == [getattr(lap, n) for n in summary]


class Climb(Hover):
    """Hover thrust plus a little more: the drone rises straight out of the tube."""

    def __init__(self, model):
        super().__init__(model)
        self.u = self.u.copy()
        self.u[U.THRUST] += 2.0


def test_a_lap_that_stops_making_progress_fails(model, waypoints):
    result = fly_lap(model, waypoints, Hover(model), limits=LapLimits(max_steps=1000))
    assert not result.completed
    assert result.steps == 201 and len(result.log.u) == 201
    assert result.reason.startswith("stalled: less than 1.0 m of progress in 200 steps")


def test_a_lap_that_leaves_the_tube_fails(model, waypoints):
    result = fly_lap(model, waypoints, Climb(model), limits=LapLimits(max_excursion_m=2.0))
    assert not result.completed
    assert result.reason.startswith("left the tube by 2.")
    assert "limit 2.0 m" in result.reason
    above = result.log.x[-1, S.X3] - waypoints.bound[1]
    assert 2.0 < above < 2.5  # it stopped at the first step beyond the limit
    assert result.max_vertical_m == pytest.approx(above, abs=1e-9)


@pytest.mark.parametrize(("field", "value"), [
    ("max_steps", 0), ("stall_steps", -1), ("max_excursion_m", np.nan), ("stall_m", -1.0),
])
def test_lap_limits_are_validated(field, value):
    with pytest.raises(ValueError, match=f"LapLimits.{field}"):
        LapLimits(**{field: value})


def test_a_lap_limit_in_seconds_is_whole_steps_rounded_up_within_an_hour():
    from qpbench.world.sim import MAX_LAP_S, LapLimits, lap_steps

    assert lap_steps(300.0) == 6000 and lap_steps(5.0) == 100 and lap_steps(0.01) == 1
    assert lap_steps(0.07) == 2
    assert LapLimits(max_steps=lap_steps(MAX_LAP_S)).max_steps == 72_000
    for bad in (0.0, -1.0, float("nan"), MAX_LAP_S + 1):
        with pytest.raises(ValueError, match="lap limit"):
            lap_steps(bad)
    with pytest.raises(ValueError, match="LapLimits.max_steps must be at most 72000"):
        LapLimits(max_steps=72_001)
