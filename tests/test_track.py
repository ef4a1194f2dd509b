import math

import pytest

from qpbench.errors import QPBenchError, TrackError
from qpbench.world.geometry import closure_gap
from qpbench.world.track import Segment, Track
from qpbench.world.track_file import bundled_tracks, load_track, parse_track

HEADER = 'name = "t"\nwidth = 15.0\nheight = 15.0\n'
GOOD_SEGMENT = "[[segments]]\nradius = 10.0\nangle = 180.0\n"
# A circle of radius 10 in two halves: closes exactly.
CIRCLE = HEADER + GOOD_SEGMENT + GOOD_SEGMENT


def second_segment(body):
    """A track whose first segment is valid and whose second one is ``body``."""
    return HEADER + GOOD_SEGMENT + "[[segments]]\n" + body + "\n" + GOOD_SEGMENT


def write(tmp_path, text, name="t.toml"):
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def paper():
    return load_track("paper")


def test_paper_track_length(paper):
    assert paper.length == pytest.approx(651.42, abs=0.01)
    assert len(paper.segments) == 25


def test_paper_track_closes(paper):
    gap_m, gap_deg = closure_gap(paper)
    assert gap_m < 1e-5
    assert gap_deg < 1e-5


def test_paper_track_dimensions(paper):
    assert paper.name == "paper"
    assert (paper.width, paper.height) == (15.0, 15.0)
    assert (paper.half_width, paper.half_height) == (7.5, 7.5)
    assert sum(seg.vertical for seg in paper.segments) == 4


def test_paper_segment_lengths_follow_notes(paper):
    pi = math.pi
    expected = [
        50, 5 * pi, 100, 10 * pi, 60, 7.5 * pi, 30 * math.sqrt(2), 7.5 * pi, 10, 5 * pi,
        10, 5 * pi, 60, 5 * pi, 10, 2.5 * pi, 15, 2.5 * pi, 80 - 70 / math.sqrt(2),
        2.5 * pi, 15, 2.5 * pi, 10, 5 * pi, 50,
    ]
    assert [seg.length for seg in paper.segments] == pytest.approx(expected, abs=1e-12)


def test_bundled_names():
    names = bundled_tracks()
    assert {"paper", "loop"} <= set(names)
    assert names == sorted(names)


def test_loop_track_closes():
    loop = load_track("loop")
    gap_m, gap_deg = closure_gap(loop)
    assert gap_m < 1e-5 and gap_deg < 1e-5
    assert loop.length == pytest.approx(100 + 20 * math.pi)


def test_load_by_path_defaults_name_to_stem(tmp_path):
    track = load_track(write(tmp_path, CIRCLE.replace('name = "t"\n', ""), "ring.toml"))
    assert track.name == "ring"
    assert track.length == pytest.approx(20 * math.pi)


def test_angle_and_length_forms_agree(tmp_path):
    by_length = CIRCLE.replace("angle = 180.0", f"length = {10 * math.pi!r}")
    a = load_track(write(tmp_path, CIRCLE, "a.toml"))
    b = load_track(write(tmp_path, by_length, "b.toml"))
    assert a.segments == b.segments


SEG2 = "segment 2"
INVALID = [
    ("invalid-toml", HEADER + "width = = 3\n", ["not valid TOML"]),
    ("unknown-top-key", CIRCLE + "colour = 'red'\n", ["unknown key(s) ['colour']"]),
    ("name-not-string", CIRCLE.replace('"t"', "3"), ["'name' must be a string"]),
    ("missing-width", CIRCLE.replace("width = 15.0\n", ""), ["missing 'width'"]),
    ("missing-height", CIRCLE.replace("height = 15.0\n", ""), ["missing 'height'"]),
    ("width-string", CIRCLE.replace("15.0", '"15"', 1), ["'width' must be a number, got str"]),
    ("width-bool", CIRCLE.replace("15.0", "true", 1), ["'width' must be a number, got bool"]),
    ("width-inf", CIRCLE.replace("15.0", "inf", 1), ["'width' must be finite, got inf"]),
    ("width-zero", CIRCLE.replace("15.0", "0.0", 1), ["width and height must be positive"]),
    ("height-negative", CIRCLE.replace("height = 15.0", "height = -1"),
     ["width and height must be positive"]),
    ("segments-missing", HEADER, ["'segments' must be a non-empty array of tables"]),
    ("segments-empty", HEADER + "segments = []\n",
     ["'segments' must be a non-empty array of tables"]),
    ("segment-not-table", HEADER + "segments = [1]\n", ["segment 1: must be a table"]),
    ("unknown-segment-key", second_segment("length = 5.0\ncolour = 1"),
     [SEG2, "unknown key(s) ['colour']"]),
    ("vertical-not-bool", second_segment("radius = 10.0\nangle = 9.0\nvertical = 1"),
     [SEG2, "'vertical' must be true or false"]),
    ("radius-string", second_segment("radius = 'big'\nangle = 9.0"),
     [SEG2, "'radius' must be a number, got str"]),
    ("length-string", second_segment("length = '5'"),
     [SEG2, "'length' must be a number, got str"]),
    ("length-bool", second_segment("length = true"),
     [SEG2, "'length' must be a number, got bool"]),
    ("straight-missing-length", second_segment("radius = 0.0"), [SEG2, "missing 'length'"]),
    ("length-zero", second_segment("length = 0.0"), [SEG2, "'length' must be positive, got 0"]),
    ("length-negative", second_segment("length = -5.0"),
     [SEG2, "'length' must be positive, got -5"]),
    ("arc-length-negative", second_segment("radius = 10.0\nlength = -1.0"),
     [SEG2, "'length' must be positive, got -1"]),
    ("length-nan", second_segment("length = nan"), [SEG2, "'length' must be finite, got nan"]),
    ("angle-zero", second_segment("radius = 10.0\nangle = 0.0"),
     [SEG2, "'angle' must be positive (degrees), got 0.0"]),
    ("angle-negative", second_segment("radius = 10.0\nangle = -90.0"),
     [SEG2, "'angle' must be positive (degrees), got -90.0"]),
    ("arc-both", second_segment("radius = 10.0\nangle = 90.0\nlength = 5.0"),
     [SEG2, "an arc needs exactly one of 'length' or 'angle'"]),
    ("arc-neither", second_segment("radius = 10.0"),
     [SEG2, "an arc needs exactly one of 'length' or 'angle'"]),
    ("angle-without-radius", second_segment("angle = 90.0"),
     [SEG2, "'angle' needs a nonzero 'radius'"]),
    ("angle-zero-radius", second_segment("radius = 0.0\nangle = 90.0"),
     [SEG2, "'angle' needs a nonzero 'radius'"]),
    ("vertical-on-straight", second_segment("length = 5.0\nvertical = true"),
     [SEG2, "'vertical' applies to arcs only"]),
    ("radius-equals-half-width", second_segment("radius = 7.5\nangle = 90.0"),
     [SEG2, "radius 7.5 m must exceed the half-width 7.5 m"]),
    ("radius-below-half-width-right", second_segment("radius = -5.0\nangle = 90.0"),
     [SEG2, "radius 5 m must exceed the half-width 7.5 m"]),
    ("radius-below-half-height", HEADER.replace("height = 15.0", "height = 30.0")
     + GOOD_SEGMENT + "[[segments]]\nradius = 12.0\nangle = 45.0\nvertical = true\n",
     [SEG2, "radius 12 m must exceed the half-height 15 m"]),
    ("not-closed", HEADER + "[[segments]]\nlength = 100.0\n" + GOOD_SEGMENT.replace("180", "90"),
     ["does not close on itself", "110.5 m from the start", "off by 90 deg"]),
]


@pytest.mark.parametrize(("text", "fragments"), [c[1:] for c in INVALID],
                         ids=[c[0] for c in INVALID])
def test_invalid_track_files(tmp_path, text, fragments):
    path = write(tmp_path, text)
    with pytest.raises(TrackError) as info:
        load_track(path)
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(f"track '{path}'")
    for fragment in fragments:
        assert fragment in message
    assert isinstance(info.value, QPBenchError) and isinstance(info.value, ValueError)


def test_radius_just_above_half_height_is_accepted(tmp_path):
    text = second_segment("radius = 7.51\nangle = 45.0\nvertical = true")
    with pytest.raises(TrackError, match="does not close"):
        load_track(write(tmp_path, text))


def test_missing_file_lists_bundled_tracks(tmp_path):
    missing = tmp_path / "nope.toml"
    with pytest.raises(TrackError) as info:
        load_track(missing)
    message = str(info.value)
    assert "no such file and no bundled track" in message
    assert f"(bundled: {', '.join(bundled_tracks())})" in message
    assert "paper" in message and "loop" in message


def test_unreadable_file(tmp_path):
    path = tmp_path / "t.toml"
    path.write_bytes(b"name = '\xff\xfe'\n")
    with pytest.raises(TrackError, match=r"cannot read"):
        load_track(path)


def test_parse_track_default_label():
    with pytest.raises(TrackError, match=r"^track <data>: missing 'width'$"):
        parse_track({"height": 1.0, "segments": [{"length": 1.0}]})


@pytest.mark.parametrize(
    ("kwargs", "fragment"),
    [
        ({"length": 0.0}, "Segment.length must be a positive number, got 0.0"),
        ({"length": -1.0}, "Segment.length must be a positive number"),
        ({"length": math.nan}, "Segment.length must be a positive number, got nan"),
        ({"length": math.inf}, "Segment.length must be a positive number, got inf"),
        ({"length": 1.0, "radius": math.inf}, "Segment.radius must be finite, got inf"),
        ({"length": 1.0, "vertical": True}, "Segment.vertical applies to arcs only"),
    ],
)
def test_segment_post_init(kwargs, fragment):
    with pytest.raises(ValueError) as info:
        Segment(**kwargs)
    assert fragment in str(info.value)


@pytest.mark.parametrize(
    ("width", "height", "segments", "fragment"),
    [
        (0.0, 1.0, (Segment(1.0),), "Track.width must be a positive number, got 0.0"),
        (math.nan, 1.0, (Segment(1.0),), "Track.width must be a positive number, got nan"),
        (1.0, -2.0, (Segment(1.0),), "Track.height must be a positive number, got -2.0"),
        (1.0, 1.0, (), "Track.segments must not be empty"),
    ],
)
def test_track_post_init(width, height, segments, fragment):
    with pytest.raises(ValueError) as info:
        Track("x", width, height, segments)
    assert fragment in str(info.value)


def test_segment_angle():
    assert Segment(5 * math.pi, -10.0).angle == pytest.approx(-math.pi / 2)
    assert Segment(3.0).angle == 0.0 and not Segment(3.0).is_arc
