"""Tracks the experiment cannot fly are refused up front, not flown into laps that stall.

A track's tube must lie inside the model's state box, which bounds every MPC and LMPC plan
(|x|, |y|, |z| <= 200 m), and the safe form's tube, 0.5 m inside the track's, must be
left: both are one line and exit code 2 (tests/test_bad_input.py has the command lines).
"""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from qpbench.cli.main import main
from qpbench.control.scenario import SAFE_MARGIN_M, ConstraintForm, World
from qpbench.errors import ConfigError, TrackError
from qpbench.world.geometry import tube_reach
from qpbench.world.track_file import load_track, parse_track

SAMPLES = 20_000
"""The samples of :func:`tube_reach`'s default."""


def circle(radius: float, width: float, height: float, vertical: bool = False) -> dict:
    """A circle through the start, in two halves, as a track file's data."""
    half = {"radius": radius, "angle": 180.0, "vertical": vertical}
    return {"name": "c", "width": width, "height": height, "segments": [half, dict(half)]}


def circle_reach(radius: float, width: float, height: float) -> np.ndarray:
    """The exact reach of a horizontal circle's tube: its centre is (0, r), its outer edge
    r + w/2 from the centre, its height h/2 either side."""
    return np.array([radius + width / 2, 2 * radius + width / 2, height / 2])


def slack(radius: float, width: float, height: float) -> float:
    """How far above the exact reach :func:`tube_reach` may sit (its docstring)."""
    rate = 1 + (width / 2 + height / 2) / radius
    return rate * (2 * math.pi * radius / SAMPLES) / 2


tubes = st.tuples(st.floats(8.0, 200.0), st.floats(0.5, 15.0), st.floats(0.5, 15.0)).filter(
    lambda t: t[0] > max(t[1], t[2]) / 2)


@settings(max_examples=60, deadline=None)
@given(tubes)
def test_reach_bounds_the_tube_from_above_and_tightly(tube):
    radius, width, height = tube
    reach = tube_reach(parse_track(circle(*tube), flown=False))
    exact = circle_reach(*tube)
    assert np.all(reach >= exact - 1e-9)
    assert np.all(reach <= exact + slack(*tube) + 1e-9)


@settings(max_examples=60, deadline=None)
@given(tubes)
def test_a_track_is_refused_exactly_when_its_tube_leaves_the_box(tube):
    radius, width, height = tube
    outer = circle_reach(*tube)[1]
    if outer > 200.0:
        with pytest.raises(TrackError) as info:
            parse_track(circle(*tube), "'c.toml'")
        message = str(info.value)
        assert message.startswith("track 'c.toml': its tube reaches ") and "\n" not in message
        assert "along y, outside the model's state box (|x|, |y|, |z| <= 200 m)" in message
    elif outer + slack(*tube) <= 200.0:
        parse_track(circle(*tube))  # inside, with the bound's own slack to spare


@pytest.mark.parametrize(("radius", "refused"), [(90.0, False), (100.0, True)])
def test_a_vertical_loop_is_held_to_the_box_along_z(radius, refused):
    data = circle(radius, 10.0, 10.0, vertical=True)  # up through a loop: z reaches 2r + 5
    if refused:
        with pytest.raises(TrackError, match="reaches 205 m from the start along z"):
            parse_track(data)
    else:
        assert tube_reach(parse_track(data))[2] == pytest.approx(185.0, abs=0.1)


def test_bundled_tracks_lie_inside_the_box():
    for name in ("paper", "loop"):
        assert np.all(tube_reach(load_track(name)) <= 200.0)


def test_a_stored_track_past_the_box_is_still_drawn():
    """A report reads the track of laps flown before the rule (``flown`` false)."""
    track = parse_track(circle(150.0, 15.0, 15.0), flown=False)
    assert tube_reach(track)[1] == pytest.approx(307.5, abs=0.1)
    with pytest.raises(TrackError, match="307.5 m from the start along y"):
        parse_track(circle(150.0, 15.0, 15.0))


def thin(width: float, height: float) -> dict:
    """A stadium of two 40 m straights and two U-turns of radius 8 m."""
    return {"name": "thin", "width": width, "height": height,
            "segments": [{"length": 40.0}, {"radius": 8.0, "angle": 180.0},
                         {"length": 40.0}, {"radius": 8.0, "angle": 180.0}]}


@settings(max_examples=60, deadline=None)
@given(st.floats(0.01, 4.0), st.floats(0.01, 4.0))
def test_the_safe_form_refuses_a_track_that_leaves_it_no_tube(width, height):
    track = parse_track(thin(width, height))
    ConstraintForm.named("paper").check_track(track)  # soft rows, no margin: any width
    safe = ConstraintForm.named("safe")
    if min(width, height) <= 2 * SAFE_MARGIN_M:
        with pytest.raises(ConfigError) as info:
            safe.check_track(track)
        message = str(info.value)
        assert "\n" not in message and "track 'thin' is " in message
        assert "leaves no tube" in message and "--constraints paper" in message
        assert ("wide" if width <= height else "high") in message
    else:
        safe.check_track(track)


def test_an_lqr_run_needs_no_tube(tmp_path):
    path = tmp_path / "thin.toml"
    path.write_text('name = "thin"\nwidth = 0.8\nheight = 15.0\n'
                    "[[segments]]\nlength = 40.0\n[[segments]]\nradius = 8.0\nangle = 180.0\n"
                    "[[segments]]\nlength = 40.0\n[[segments]]\nradius = 8.0\nangle = 180.0\n")
    assert main(["--controllers", "lqr", "--track", str(path), "-q",
                 "--out", str(tmp_path / "out")]) == 0
    assert main(["--controllers", "mpc", "--solvers", "piqp", "--track", str(path),
                 "--out", str(tmp_path / "out2")]) == 2
    assert not (tmp_path / "out2").exists()  # refused before anything was written


TIGHT = {"name": "tight", "width": 15.0, "height": 15.0,
         "segments": [{"length": 30.0}, {"radius": 7.6, "angle": 180.0},
                      {"length": 30.0}, {"radius": 7.6, "angle": 180.0}]}
"""U-turns of radius 7.6 m in a 15 m tube: tighter than the paper's (10 m)."""


def test_mpc_stalls_on_tight_u_turns_at_the_papers_lead_and_says_what_to_try():
    from qpbench.run.cases import Case, RunOptions
    from qpbench.run.flight import run_case

    track = parse_track(TIGHT)
    case = Case("mpc", "piqp", "hot", "default", "tight", "safe")
    at_30 = run_case(World(track), case, RunOptions(laps=1)).entry
    assert at_30["status"] == "failed" and "stalled" in at_30["error"]
    assert "leads the drone by 30 m along the centreline (--mpc-lead)" in at_30["error"]
    at_20 = run_case(World(track, mpc_lead=20.0), case, RunOptions(laps=1)).entry
    assert at_20["status"] == "ok" and at_20["laps"][0]["max_track_violation_m"] == 0.0


@pytest.mark.parametrize("lead", [0.0, -1.0, math.nan, math.inf])
def test_the_mpc_lead_is_a_positive_distance(lead):
    with pytest.raises(ConfigError, match="MPC's lead must be a positive number"):
        World(parse_track(TIGHT), mpc_lead=lead)
