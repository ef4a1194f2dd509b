import functools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from qpbench.world.geometry import frames
from qpbench.world.track_file import load_track
from qpbench.world.waypoints import WAYPOINTS, Waypoints

TOL = 1e-9
TRACKS = ["paper", "loop"]


@functools.cache
def waypoints(name):
    return Waypoints(load_track(name))


def circular(ds, length):
    return (ds + length / 2) % length - length / 2


@st.composite
def tube_points(draw, name):
    w = waypoints(name)
    s = draw(st.floats(0.0, w.length, exclude_max=True))
    bl, bn = w.bound
    e_l = draw(st.floats(-bl, bl, exclude_min=True, exclude_max=True))
    e_n = draw(st.floats(-bn, bn, exclude_min=True, exclude_max=True))
    return s, e_l, e_n


def true_index(w, s):
    return int(round(s / w.spacing)) % w.count


def assert_coords(w, coords, s, e_l, e_n):
    assert abs(circular(coords[0] - s, w.length)) <= TOL
    assert abs(coords[1] - e_l) <= TOL
    assert abs(coords[2] - e_n) <= TOL


@pytest.mark.parametrize("name", TRACKS)
@settings(max_examples=300, deadline=None)
@given(data=st.data())
def test_round_trip_inside_the_tube(name, data):
    w = waypoints(name)
    s, e_l, e_n = data.draw(tube_points(name))
    offset = data.draw(st.integers(-5, 5))
    p = w.centreline.to_world(np.array([s]), np.array([e_l]), np.array([e_n]))
    unhinted = w.project(p)
    hinted = w.project(p, np.array([true_index(w, s) + offset]))
    for c in (unhinted, hinted):
        assert_coords(w, (c.s[0], c.e_l[0], c.e_n[0]), s, e_l, e_n)
        assert 0.0 <= c.s[0] < w.length
    assert hinted.index[0] == unhinted.index[0]
    one = w.project_one(p[0], true_index(w, s) + offset)
    assert one == pytest.approx((hinted.s[0], hinted.e_l[0], hinted.e_n[0], hinted.index[0]),
                                abs=1e-12)
    assert one[3] == hinted.index[0]


@pytest.mark.parametrize("name", TRACKS)
def test_round_trip_batch(name):
    w = waypoints(name)
    rng = np.random.default_rng(7)
    n = 20_000
    s = rng.uniform(0.0, w.length, n)
    e_l = rng.uniform(-1, 1, n) * w.bound[0] * (1 - 1e-9)
    e_n = rng.uniform(-1, 1, n) * w.bound[1] * (1 - 1e-9)
    p = w.centreline.to_world(s, e_l, e_n)
    hint = (np.round(s / w.spacing).astype(int) + rng.integers(-5, 6, n)) % w.count
    for c in (w.project(p), w.project(p, hint)):
        assert np.max(np.abs(circular(c.s - s, w.length))) <= TOL
        assert np.max(np.abs(c.e_l - e_l)) <= TOL
        assert np.max(np.abs(c.e_n - e_n)) <= TOL


@pytest.mark.parametrize("name", TRACKS)
@settings(max_examples=200, deadline=None)
@given(data=st.data())
def test_nearest_with_hint_matches_kd_tree(name, data):
    w = waypoints(name)
    s, e_l, e_n = data.draw(tube_points(name))
    p = w.centreline.to_world(np.array([s]), np.array([e_l]), np.array([e_n]))
    tree = w.nearest(p)
    brute = np.argmin(np.sum((w.p - p[0]) ** 2, axis=1))
    assert tree[0] == brute
    for offset in (data.draw(st.integers(-5, 5)), data.draw(st.integers(-40, 40))):
        hint = true_index(w, s) + offset  # beyond the window (24) the k-d tree takes over
        assert w.nearest(p, np.array([hint]))[0] == tree[0]
        assert w.nearest_one(p[0], hint) == tree[0]


def test_project_known_points_on_inverted_straight():
    w = waypoints("loop")
    top = 50.0 + 10 * math.pi + 25.0  # the middle of the upper straight, flown inverted
    s, e_l, e_n, _ = w.project_one(np.array([25.0, 2.0, 21.0]), true_index(w, top))
    assert (s, e_l, e_n) == pytest.approx((top, 2.0, -1.0), abs=TOL)


def test_tube_normals_and_bounds():
    w = waypoints("paper")
    idx = np.arange(0, w.count, 37)
    tube = w.tube(idx)
    assert tube.normals.shape == (len(idx), 2, 3)
    np.testing.assert_array_equal(tube.normals[:, 0], w.frame[idx, :, 1])
    np.testing.assert_array_equal(tube.normals[:, 1], w.frame[idx, :, 2])
    expected = frames(w.theta[idx], w.phi[idx])
    np.testing.assert_allclose(tube.normals[:, 0], expected[:, :, 1], atol=1e-15)
    np.testing.assert_allclose(tube.normals[:, 1], expected[:, :, 2], atol=1e-15)
    h = 1e-4
    tangent = (w.centreline.evaluate(w.s[idx] + h)[0]
               - w.centreline.evaluate(w.s[idx] - h)[0]) / (2 * h)
    assert np.max(np.abs(np.einsum("nk,nrk->nr", tangent, tube.normals))) < 1e-6
    centre = np.einsum("nrk,nk->nr", tube.normals, w.p[idx])
    np.testing.assert_allclose((tube.lower + tube.upper) / 2, centre, atol=1e-12)
    np.testing.assert_allclose((tube.upper - tube.lower) / 2,
                               np.broadcast_to([7.5, 7.5], centre.shape), atol=1e-12)


@pytest.mark.parametrize("name", TRACKS)
def test_centreline_points_satisfy_their_tube(name):
    w = waypoints(name)
    s = np.random.default_rng(3).uniform(0, w.length, 2000)
    p = w.centreline.evaluate(s)[0]
    for tube in (w.tube(w.nearest(p)), w.linearise(p), w.linearise(p, w.nearest(p) + 3)):
        value = np.einsum("nrk,nk->nr", tube.normals, p)
        assert np.all(tube.lower <= value) and np.all(value <= tube.upper)


@pytest.mark.parametrize(
    ("e_l", "e_n", "row", "side"),
    [(7.6, 0.0, 0, "upper"), (-7.6, 0.0, 0, "lower"), (0.0, 7.6, 1, "upper"),
     (0.0, -7.6, 1, "lower")],
)
def test_point_beyond_the_tube_violates_it_on_a_straight(e_l, e_n, row, side):
    w = waypoints("paper")
    p = w.centreline.to_world(np.array([25.0]), np.array([e_l]), np.array([e_n]))
    np.testing.assert_allclose(p[0], [25.0, e_l, e_n], atol=1e-12)
    tube = w.linearise(p)
    value = tube.normals[0] @ p[0]
    if side == "upper":
        assert value[row] > tube.upper[0, row]
    else:
        assert value[row] < tube.lower[0, row]
    other = 1 - row
    assert tube.lower[0, other] <= value[other] <= tube.upper[0, other]


@pytest.mark.parametrize(
    ("point", "excursion"),
    [
        ((25.0, 0.0, 0.0), (0.0, 0.0)),
        ((25.0, 7.4, -7.4), (0.0, 0.0)),
        ((25.0, 7.6, 0.0), (0.1, 0.0)),
        ((25.0, 0.0, -8.0), (0.0, 0.5)),
        ((25.0, -9.0, 9.0), (1.5, 1.5)),
    ],
)
def test_excursion_and_inside_on_known_points(point, excursion):
    w = waypoints("paper")
    p = np.array([point])
    np.testing.assert_allclose(w.excursion(w.project(p))[0], excursion, atol=1e-12)
    assert w.inside(p)[0] == (max(excursion) == 0)


@pytest.mark.parametrize("name", TRACKS)
def test_excursion_beyond_the_tube(name):
    w = waypoints(name)
    rng = np.random.default_rng(11)
    n = 5000
    s = rng.uniform(0, w.length, n)
    out = w.bound[0] + rng.uniform(0.01, 1.0, n)
    e_l = out * rng.choice([-1.0, 1.0], n)
    e_n = rng.uniform(-1, 1, n) * w.bound[1] * 0.99
    p = w.centreline.to_world(s, e_l, e_n)
    np.testing.assert_allclose(w.excursion(w.project(p)), np.stack(
        [out - w.bound[0], np.zeros(n)], axis=1), atol=1e-9)
    assert not w.inside(p).any()
    e_l_in = rng.uniform(-1, 1, n) * w.bound[0] * 0.99
    assert w.inside(w.centreline.to_world(s, e_l_in, e_n)).all()


@settings(max_examples=300, deadline=None)
@given(theta=st.floats(-20.0, 20.0), phi=st.floats(-20.0, 20.0))
def test_frames_are_right_handed_orthonormal(theta, phi):
    f = frames(np.array(theta), np.array(phi))
    np.testing.assert_allclose(f.T @ f, np.eye(3), atol=1e-12)
    assert np.linalg.det(f) == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(np.cross(f[:, 0], f[:, 1]), f[:, 2], atol=1e-12)
    assert f[2, 1] == 0.0  # e_l stays horizontal: the track never twists


def test_frames_shape_and_identity():
    assert frames(np.zeros((4, 5)), np.zeros((4, 5))).shape == (4, 5, 3, 3)
    np.testing.assert_array_equal(frames(np.array(0.0), np.array(0.0)), np.eye(3))


def test_waypoint_table():
    w = waypoints("paper")
    assert w.count == WAYPOINTS == 5000
    assert w.spacing == pytest.approx(0.1303, abs=1e-4)
    assert w.s[0] == 0.0 and w.s[-1] < w.length
    np.testing.assert_allclose(w.p[0], 0.0, atol=1e-15)


def test_too_few_waypoints_are_rejected():
    with pytest.raises(ValueError, match=r"Waypoints\.count must be at least 98, got 50"):
        Waypoints(load_track("loop"), count=50)
