"""A horizontal arc curves toward the track's own lateral axis, upside down too."""

import numpy as np
import pytest

from qpbench.world.geometry import Centreline, frames
from qpbench.world.track_file import parse_track
from qpbench.world.waypoints import Waypoints

R = 10.0


def inverted_u_turn(turn_radius=R):
    """Climb through a half loop, U-turn while inverted, dive back, U-turn home."""
    return {
        "name": "inverted-u-turn", "width": 6.0, "height": 6.0,
        "segments": [
            {"length": 20.0},
            {"radius": R, "angle": 180.0, "vertical": True},  # now upside down, heading -x
            {"radius": turn_radius, "angle": 180.0},          # the turn while inverted
            {"radius": R, "angle": 180.0, "vertical": True},  # upright again, heading -x
            {"length": 20.0},
            {"radius": R, "angle": 180.0},                    # the turn home, upright
        ],
    }


def test_a_track_that_turns_while_inverted_closes_as_designed():
    track = parse_track(inverted_u_turn(), "inverted")  # the closure check passes
    line = Centreline(track)
    starts = line.segment_starts
    c, theta, phi = line.evaluate(starts[2] + np.array([0.0, 5 * np.pi, 10 * np.pi - 1e-9]))
    # upside down, and curving toward e_l = +y (a right turn as the world sees it)
    assert np.cos(phi) == pytest.approx([-1.0, -1.0, -1.0])
    assert c[-1] == pytest.approx([20.0, 2 * R, 2 * R], abs=1e-6)
    assert c[1] == pytest.approx([20.0 - R, R, 2 * R], abs=1e-9)  # flying -x, turning to +y
    e_l = frames(theta[:1], phi[:1])[0][:, 1]
    assert e_l == pytest.approx([0.0, 1.0, 0.0], abs=1e-12)


def test_the_same_track_with_the_upright_rule_would_not_close():
    with pytest.raises(ValueError, match="does not close"):
        parse_track(inverted_u_turn(turn_radius=-R), "inverted")


@pytest.mark.parametrize("s", np.linspace(0.5, 124.0, 23))
def test_centreline_derivatives_match_frame_and_curvature_when_inverted(s):
    line = Centreline(parse_track(inverted_u_turn(), "inverted"))
    h = 1e-5
    c, theta, phi = line.evaluate(np.array([s - h, s, s + h]))
    frame = frames(theta, phi)[1]
    tangent = (c[2] - c[0]) / (2 * h)
    assert tangent == pytest.approx(frame[:, 0], abs=1e-6)
    kappa_l, kappa_n = line.curvature(np.array([s]))
    bend = (c[2] - 2 * c[1] + c[0]) / h**2
    expected = kappa_l[0] * frame[:, 1] + kappa_n[0] * frame[:, 2]
    assert bend == pytest.approx(expected, abs=2e-3)


def test_waypoints_project_back_onto_an_inverted_turn():
    waypoints = Waypoints(parse_track(inverted_u_turn(), "inverted"), count=2000)
    line = Centreline(waypoints.track)
    s = np.linspace(40.0, 110.0, 15)
    points = line.to_world(s, np.full(15, 1.5), np.full(15, -0.5))
    coords = waypoints.project(points)
    assert coords.s == pytest.approx(s, abs=1e-6)
    assert coords.e_l == pytest.approx(1.5, abs=1e-6)
    assert coords.e_n == pytest.approx(-0.5, abs=1e-6)
