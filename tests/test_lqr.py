import math

import numpy as np
import pytest
import scipy.linalg

from qpbench.control.lqr import (
    RICCATI_MAX_ITER,
    AffineGain,
    LQRController,
    TargetRule,
    affine_lqr,
)
from qpbench.errors import QPBenchError
from qpbench.world.drone import N_STATES, POSITION, DroneModel, S, U
from qpbench.world.track_file import load_track
from qpbench.world.waypoints import Waypoints

Q, R = np.eye(10), np.eye(3)


@pytest.fixture(scope="module")
def model():
    return DroneModel.paper()


@pytest.fixture(scope="module")
def gain(model):
    return affine_lqr(model, Q, R)


@pytest.fixture(scope="module")
def dare(model):
    p = scipy.linalg.solve_discrete_are(model.A, model.B, Q, R)
    b = model.B
    k = -np.linalg.solve(R + b.T @ p @ b, b.T @ p @ model.A)
    return k, p


def test_gain_shapes(gain):
    assert isinstance(gain, AffineGain)
    assert gain.K_lin.shape == (3, 10)
    assert gain.K_aff.shape == (3,)
    assert gain.P.shape == (10, 10)


def test_linear_gain_equals_dare_gain(gain, dare):
    np.testing.assert_allclose(gain.K_lin, dare[0], rtol=0, atol=1e-8)


def test_riccati_matrix_equals_dare_solution(gain, dare):
    np.testing.assert_allclose(gain.P, dare[1], rtol=1e-8, atol=1e-8)
    np.testing.assert_allclose(gain.P, gain.P.T, atol=0)


def test_converges_within_max_iter(gain):
    assert 1 <= gain.iterations < RICCATI_MAX_ITER


def test_too_few_iterations_raise(model):
    with pytest.raises(QPBenchError, match="did not converge in 3 iterations"):
        affine_lqr(model, Q, R, max_iter=3)


def test_a_looser_tolerance_stops_earlier(model, gain):
    loose = affine_lqr(model, Q, R, tol=1e-4)
    assert loose.iterations < gain.iterations


def test_affine_gain_is_the_hover_thrust(model, gain):
    assert gain.K_aff[U.THRUST] == pytest.approx(model.hover_input[U.THRUST], abs=0.01)
    assert abs(gain.K_aff[U.PITCH]) < 1e-9
    assert abs(gain.K_aff[U.ROLL]) < 1e-9


def test_closed_loop_is_stable(model, gain):
    rho = np.max(np.abs(np.linalg.eigvals(model.A + model.B @ gain.K_lin)))
    assert rho < 1.0


def test_policy_settles_at_the_models_fixed_point(model, gain):
    # The paper's rounded B_z, k_z leave no input with x3 and dx3 both still; the fixed
    # point hovers at x3 = 0 with the small dx3 that cancels the x3 row's residual.
    hover = model.hover_input
    drift = -(0.00021875 * hover[U.THRUST] - 0.0031) / 0.025
    x = np.zeros(N_STATES)
    x[POSITION] = [5.0, -3.0, 2.0]
    for _ in range(4000):
        u = gain.K_lin @ x + gain.K_aff
        x = model.step(x, u)
    np.testing.assert_allclose(x[POSITION], 0.0, atol=1e-8)
    np.testing.assert_allclose(x[[S.VX1, S.VX2]], 0.0, atol=1e-12)
    assert x[S.VX3] == pytest.approx(drift, rel=1e-9)
    np.testing.assert_allclose(u, hover, atol=1e-9)


@pytest.mark.parametrize(
    ("q", "r"),
    [(np.eye(9), np.eye(3)), (np.eye(10), np.eye(2)), (np.ones(10), np.eye(3)),
     (np.eye(10), np.eye(10))],
)
def test_wrong_cost_shapes_raise(model, q, r):
    with pytest.raises(ValueError, match=r"affine_lqr: Q must be \(10, 10\) and R \(3, 3\)"):
        affine_lqr(model, q, r)


@pytest.mark.parametrize("name", ["first", "advance", "reach"])
@pytest.mark.parametrize("value", [0.0, -1.0, math.nan])
def test_target_rule_rejects_non_positive(name, value):
    with pytest.raises(ValueError, match=rf"TargetRule\.{name} must be positive"):
        TargetRule(**{name: value})


def test_target_rule_defaults_follow_notes():
    rule = TargetRule()
    assert (rule.first, rule.advance, rule.reach) == (10.0, 15.0, 10.0)


def test_controller_moves_target_when_reached(model, gain):
    w = Waypoints(load_track("paper"))
    ctrl = LQRController(model, w, gain)
    assert ctrl.target_s == 10.0
    u = ctrl.control(np.zeros(N_STATES))  # 10 m from the first target: reached
    assert ctrl.target_s == 25.0
    x_ref = np.zeros(N_STATES)
    x_ref[S.X1] = 25.0  # still on the first straight, along x1
    np.testing.assert_allclose(u, gain.K_lin @ -x_ref + gain.K_aff, atol=1e-12)
    ctrl.reset()
    assert ctrl.target_s == 10.0
