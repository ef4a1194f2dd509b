"""Track files: TOML loading and validation (paper II-B, Appendix B).

A track file has a ``width``, a ``height``, an optional ``name`` and an array of
``segments``. A segment is a straight (``length``) or an arc (``radius``, nonzero,
positive to the left or up, with ``length`` or ``angle`` in degrees), with
``vertical = true`` for arcs that curve up or down. A parsed track must close on itself,
checked on its centreline (:func:`qpbench.world.geometry.closure_gap`), and its tube must
lie inside the model's state box (:data:`qpbench.world.drone.STATE_BOUND`, 200 m from
the start along each axis; :func:`qpbench.world.geometry.tube_reach`); every broken rule
is a :class:`~qpbench.errors.TrackError` of one line naming the file, the segment and
the rule.
"""

from __future__ import annotations

import math
import sys
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from qpbench.errors import TrackError
from qpbench.untrusted import open_regular, shown
from qpbench.world.drone import POSITION, STATE_BOUND
from qpbench.world.geometry import closure_gap, tube_reach
from qpbench.world.track import Segment, Track
from qpbench.world.values import finite_number

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

CLOSURE_TOL_M = 1e-3
"""Largest gap between the centreline's end and start, in metres."""
CLOSURE_TOL_DEG = 0.01
"""Largest heading difference between the centreline's end and start, in degrees."""

MAX_TRACK_BYTES = 1 << 22
"""Largest track file read (4 MiB: tens of thousands of segments)."""
MAX_NAME = 200
"""Longest track name, in characters."""

_TRACK_KEYS = {"name", "width", "height", "segments"}
_SEGMENT_KEYS = {"length", "radius", "angle", "vertical"}


def bundled_tracks() -> list[str]:
    """Names of the tracks shipped with qpbench."""
    folder = resources.files("qpbench.world.tracks")
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".toml"))


def load_track(name_or_path: str | Path) -> Track:
    """Load a bundled track by name, or a TOML track file by path, and validate it.

    Raises
    ------
    TrackError
        With a one-line message naming the file, the segment and the rule broken.

    """
    text, label = _read_track_text(str(name_or_path))
    try:
        data = tomllib.loads(text)
    except RecursionError:
        raise TrackError(f"track {label}: not valid TOML: nested too deeply") from None
    except ValueError as exc:  # TOMLDecodeError, or an integer of too many digits
        raise TrackError(f"track {label}: not valid TOML: {' '.join(str(exc).split())}") \
            from exc
    return parse_track(data, label)


def _read_track_text(name_or_path: str) -> tuple[str, str]:
    if name_or_path in bundled_tracks():
        ref = resources.files("qpbench.world.tracks") / f"{name_or_path}.toml"
        return ref.read_text(encoding="utf-8"), f"{shown(name_or_path)}"
    path = Path(name_or_path)
    label = shown(path)
    try:
        with open_regular(path) as fh:
            data = fh.read(MAX_TRACK_BYTES + 1)
    except FileNotFoundError:
        known = ", ".join(bundled_tracks())
        raise TrackError(f"track {label}: no such file and no bundled track of that name "
                         f"(bundled: {known})") from None
    except OSError as exc:  # a directory, a pipe, a device, no permission
        raise TrackError(f"track {label}: cannot read: {exc.strerror or exc}") from exc
    if len(data) > MAX_TRACK_BYTES:
        raise TrackError(f"track {label}: larger than {MAX_TRACK_BYTES} bytes")
    try:
        return data.decode("utf-8"), label
    except UnicodeDecodeError:
        raise TrackError(f"track {label}: cannot read: not UTF-8 text") from None


def parse_track(data: dict[str, Any], label: str = "<data>", flown: bool = True) -> Track:
    """Build and validate a :class:`Track` from parsed TOML (or JSON) data.

    The data is untrusted: anything but a valid track is a :class:`TrackError`. A track
    only drawn (``flown`` false: a report of laps flown before the state-box rule) may
    leave the state box.
    """
    if not isinstance(data, dict):
        raise TrackError(f"track {label}: must be a table, got {type(data).__name__}")
    unknown = set(data) - _TRACK_KEYS
    if unknown:
        raise TrackError(f"track {label}: unknown key(s) {sorted(map(str, unknown))}")
    name = data.get("name", Path(label.strip("'\"")).stem)
    if not isinstance(name, str):
        raise TrackError(f"track {label}: 'name' must be a string")
    if not name.isprintable() or not 0 < len(name) <= MAX_NAME:
        raise TrackError(f"track {label}: 'name' must be one line of printable text, at most "
                         f"{MAX_NAME} characters")
    width = _number(data, "width", f"track {label}")
    height = _number(data, "height", f"track {label}")
    raw_segments = data.get("segments")
    if not isinstance(raw_segments, list) or not raw_segments:
        raise TrackError(f"track {label}: 'segments' must be a non-empty array of tables")
    if width <= 0 or height <= 0:
        raise TrackError(f"track {label}: width and height must be positive")
    segments = tuple(
        _parse_segment(raw, f"track {label}: segment {i}", width / 2, height / 2)
        for i, raw in enumerate(raw_segments, start=1)
    )
    track = Track(name, width, height, segments)
    _check_closure(track, f"track {label}")
    if flown:
        _check_state_box(track, f"track {label}")
    return track


def _number(table: dict[str, Any], key: str, where: str) -> float:
    if key not in table:
        raise TrackError(f"{where}: missing {shown(key)}")
    return finite_number(table[key], f"{where}: {shown(key)}", TrackError)


def _parse_segment(raw: Any, where: str, half_width: float, half_height: float) -> Segment:
    if not isinstance(raw, dict):
        raise TrackError(f"{where}: must be a table")
    unknown = set(raw) - _SEGMENT_KEYS
    if unknown:
        raise TrackError(f"{where}: unknown key(s) {sorted(unknown)}")
    vertical = raw.get("vertical", False)
    if not isinstance(vertical, bool):
        raise TrackError(f"{where}: 'vertical' must be true or false")
    radius = _number(raw, "radius", where) if "radius" in raw else 0.0
    if radius == 0:
        return _parse_straight(raw, where, vertical)
    if ("length" in raw) == ("angle" in raw):
        raise TrackError(f"{where}: an arc needs exactly one of 'length' or 'angle'")
    if "angle" in raw:
        angle = _number(raw, "angle", where)
        if angle <= 0:
            raise TrackError(f"{where}: 'angle' must be positive (degrees), got {angle}")
        length = math.radians(angle) * abs(radius)
        if not math.isfinite(length):
            raise TrackError(f"{where}: an arc of {angle:g} deg at radius {radius:g} m is "
                             "longer than any number")
    else:
        length = _positive_length(raw, where)
    half, what = (half_height, "half-height") if vertical else (half_width, "half-width")
    if abs(radius) <= half:
        raise TrackError(
            f"{where}: radius {abs(radius):g} m must exceed the {what} {half:g} m "
            "(the track map loses injectivity)"
        )
    return Segment(length, radius, vertical)


def _parse_straight(raw: dict[str, Any], where: str, vertical: bool) -> Segment:
    if "angle" in raw:
        raise TrackError(f"{where}: 'angle' needs a nonzero 'radius'")
    if vertical:
        raise TrackError(f"{where}: 'vertical' applies to arcs only (no radius given)")
    return Segment(_positive_length(raw, where))


def _positive_length(raw: dict[str, Any], where: str) -> float:
    length = _number(raw, "length", where)
    if length <= 0:
        raise TrackError(f"{where}: 'length' must be positive, got {length:g}")
    return length


def _check_state_box(track: Track, where: str) -> None:
    """The tube must lie inside the state box, which bounds every MPC and LMPC plan.

    Past it the box, not the tube, would hold the drone, and a plan that must cross it has
    no feasible QP: the drone would stop at the box (a lap that stalls), not race.
    """
    bound = STATE_BOUND[POSITION]
    with np.errstate(all="ignore"):  # a reach that overflows is inf or NaN: it fails below
        reach = tube_reach(track)
    if not np.all(reach <= bound):  # NaN fails too
        axis = int(np.argmax(np.nan_to_num(reach - bound, nan=np.inf)))  # the furthest out
        raise TrackError(
            f"{where}: its tube reaches {reach[axis]:.4g} m from the start along "
            f"{'xyz'[axis]}, outside the model's state box (|x|, |y|, |z| <= "
            f"{bound[axis]:g} m), which bounds every MPC and LMPC plan"
        )


def _check_closure(track: Track, where: str) -> None:
    with np.errstate(all="ignore"):  # a gap that overflows is NaN or inf: it fails below
        gap_m, gap_deg = closure_gap(track)
    if not (gap_m <= CLOSURE_TOL_M and gap_deg <= CLOSURE_TOL_DEG):  # NaN fails too
        raise TrackError(
            f"{where}: does not close on itself: the end is {gap_m:.4g} m from the start "
            f"and its heading is off by {gap_deg:.4g} deg "
            f"(allowed {CLOSURE_TOL_M:g} m, {CLOSURE_TOL_DEG:g} deg)"
        )
