import dataclasses
import re

import numpy as np
import pytest

from qpbench.world.drone import (
    DT,
    N_INPUTS,
    N_STATES,
    POSITION,
    VELOCITY,
    DroneModel,
    S,
    U,
)

# Appendix A of the paper, with the NOTES errata (stable sign of A_theta).
A_T = [[1.0, 0.025], [0.0, 1.0]]
BT_C_THETA = [[0.0031, 0.0], [0.2453, 0.0]]
A_THETA = [[0.7969, 0.0225], [-1.7976, 0.9767]]
A_THETA_AS_PRINTED = [[0.7969, 0.0225], [1.7976, 0.9767]]
B_L = [0.0, 0.0, 0.01, 0.9921]
B_Z = [0.00021875, 0.0175]
K_Z = [-0.0031, -0.2453]


def spectral_radius(m):
    return float(np.max(np.abs(np.linalg.eigvals(np.asarray(m)))))


def expected_matrices():
    horizontal = np.zeros((4, 4))
    horizontal[0:2, 0:2] = A_T
    horizontal[0:2, 2:4] = BT_C_THETA
    horizontal[2:4, 2:4] = A_THETA
    a = np.zeros((10, 10))
    a[0:4, 0:4] = horizontal
    a[4:8, 4:8] = horizontal
    a[8:10, 8:10] = A_T
    b = np.zeros((10, 3))
    b[0:4, 0] = B_L
    b[4:8, 1] = B_L
    b[8:10, 2] = B_Z
    c = np.zeros(10)
    c[8:10] = K_Z
    return a, b, c


@pytest.fixture(scope="module")
def model():
    return DroneModel.paper()


def test_dimensions_and_sampling_time():
    assert (N_STATES, N_INPUTS) == (10, 3)
    assert DT == 0.05


def test_paper_matrices_match_appendix_a_with_errata(model):
    a, b, c = expected_matrices()
    np.testing.assert_array_equal(model.A, a)
    np.testing.assert_array_equal(model.B, b)
    np.testing.assert_array_equal(model.C, c)


@pytest.mark.parametrize(
    ("rows", "cols", "block"),
    [
        (slice(0, 2), slice(0, 2), A_T),
        (slice(0, 2), slice(2, 4), BT_C_THETA),
        (slice(2, 4), slice(2, 4), A_THETA),
        (slice(4, 6), slice(4, 6), A_T),
        (slice(4, 6), slice(6, 8), BT_C_THETA),
        (slice(6, 8), slice(6, 8), A_THETA),
        (slice(8, 10), slice(8, 10), A_T),
    ],
)
def test_a_blocks(model, rows, cols, block):
    np.testing.assert_array_equal(model.A[rows, cols], block)


def test_a_theta_lower_left_is_the_negative_erratum(model):
    assert model.A[S.DTH1, S.TH1] == -1.7976
    assert model.A[S.DTH2, S.TH2] == -1.7976


def test_axes_are_decoupled(model):
    a, b, _ = expected_matrices()
    mask = np.ones((10, 10), dtype=bool)
    for lo, hi in [(0, 4), (4, 8), (8, 10)]:
        mask[lo:hi, lo:hi] = False
    assert not model.A[mask].any()
    assert np.count_nonzero(model.B) == 6


@pytest.mark.parametrize(
    ("matrix", "index", "value"),
    [
        ("A", (S.X1, S.VX1), 0.025),
        ("A", (S.X2, S.VX2), 0.025),
        ("A", (S.X3, S.VX3), 0.025),
        ("A", (S.X1, S.TH1), 0.0031),
        ("A", (S.VX1, S.TH1), 0.2453),
        ("A", (S.VX2, S.TH2), 0.2453),
        ("A", (S.TH1, S.DTH1), 0.0225),
        ("A", (S.DTH2, S.DTH2), 0.9767),
        ("B", (S.TH1, U.PITCH), 0.01),
        ("B", (S.DTH1, U.PITCH), 0.9921),
        ("B", (S.TH2, U.ROLL), 0.01),
        ("B", (S.DTH2, U.ROLL), 0.9921),
        ("B", (S.X3, U.THRUST), 0.00021875),
        ("B", (S.VX3, U.THRUST), 0.0175),
        ("C", (S.X3,), -0.0031),
        ("C", (S.VX3,), -0.2453),
    ],
)
def test_state_names_index_the_right_components(model, matrix, index, value):
    assert getattr(model, matrix)[index] == value


def test_state_enum_order():
    assert [s.name for s in S] == [
        "X1", "VX1", "TH1", "DTH1", "X2", "VX2", "TH2", "DTH2", "X3", "VX3",
    ]
    assert list(S) == list(range(10))
    assert [u.name for u in U] == ["PITCH", "ROLL", "THRUST"]
    np.testing.assert_array_equal(POSITION, [0, 4, 8])
    np.testing.assert_array_equal(VELOCITY, [1, 5, 9])


@pytest.mark.parametrize("th", [S.TH1, S.TH2])
def test_attitude_loop_is_stable_with_erratum_sign(model, th):
    block = model.A[th : th + 2, th : th + 2]
    assert spectral_radius(block) < 1.0


def test_attitude_loop_as_printed_would_be_unstable():
    rho = spectral_radius(A_THETA_AS_PRINTED)
    assert rho > 1.0
    assert rho == pytest.approx(1.107, abs=1e-3)


def test_hover_input(model):
    u = model.hover_input
    assert u[U.THRUST] == 0.2453 / 0.0175
    assert u[U.PITCH] == 0.0 and u[U.ROLL] == 0.0


def test_hover_holds_vertical_velocity_at_exactly_zero(model):
    u = model.hover_input
    x = np.zeros(N_STATES)
    for _ in range(100):
        x = model.step(x, u)
        assert x[S.VX3] == 0.0
    mask = np.ones(N_STATES, dtype=bool)
    mask[S.X3] = False
    assert not x[mask].any()


def test_hover_x3_residual_is_the_rounding_of_the_paper(model):
    u3 = model.hover_input[U.THRUST]
    x = model.step(np.zeros(N_STATES), model.hover_input)
    assert x[S.X3] == 0.00021875 * u3 - 0.0031
    assert x[S.X3] < 0.0


def test_step_is_affine(model):
    rng = np.random.default_rng(0)
    x, u = rng.normal(size=N_STATES), rng.normal(size=N_INPUTS)
    np.testing.assert_allclose(model.step(x, u), model.A @ x + model.B @ u + model.C)


@pytest.mark.parametrize(
    ("name", "bad"),
    [
        ("A", np.eye(9)),
        ("A", np.zeros((10, 3))),
        ("B", np.zeros((3, 10))),
        ("B", np.zeros(10)),
        ("C", np.zeros((10, 1))),
        ("C", np.zeros(9)),
    ],
)
def test_wrong_shapes_are_rejected_naming_the_field(model, name, bad):
    fields = {"A": model.A, "B": model.B, "C": model.C, name: bad}
    message = re.escape(f"DroneModel.{name} has shape {bad.shape}")
    with pytest.raises(ValueError, match=message):
        DroneModel(**fields)


@pytest.mark.parametrize("name", ["A", "B", "C"])
def test_non_finite_entries_are_rejected(model, name):
    bad = getattr(model, name).copy()
    bad.flat[0] = np.nan
    fields = {"A": model.A, "B": model.B, "C": model.C, name: bad}
    with pytest.raises(ValueError, match=rf"DroneModel\.{name} has non-finite"):
        DroneModel(**fields)


def test_model_is_frozen(model):
    with pytest.raises(dataclasses.FrozenInstanceError):
        model.A = np.eye(10)
