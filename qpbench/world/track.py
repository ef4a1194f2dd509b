"""Track data: the segments of a centreline and the tube around it (paper II-B).

A track is a name, the tube's full width and height, and a sequence of segments; a
segment is a straight or a circular arc, horizontal or vertical, of a given path length.
This module holds the data only: the TOML files and their validation are in
:mod:`qpbench.world.track_file`, the geometry (centreline, frames, closure) in
:mod:`qpbench.world.geometry`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class Segment:
    """One piece of centreline: a straight (``radius == 0``) or a circular arc.

    Attributes
    ----------
    length
        Path length in metres, positive.
    radius
        Signed radius in metres: 0 for a straight, positive curving left (or up when
        ``vertical``), negative curving right (or down).
    vertical
        Whether the arc curves up/down instead of left/right.

    """

    length: float
    radius: float = 0.0
    vertical: bool = False

    def __post_init__(self) -> None:
        if not (math.isfinite(self.length) and self.length > 0):
            raise ValueError(f"Segment.length must be a positive number, got {self.length}")
        if not math.isfinite(self.radius):
            raise ValueError(f"Segment.radius must be finite, got {self.radius}")
        if self.vertical and self.radius == 0:
            raise ValueError("Segment.vertical applies to arcs only (radius is 0)")

    @property
    def is_arc(self) -> bool:
        """Whether the segment curves."""
        return self.radius != 0

    @property
    def angle(self) -> float:
        """Signed turning angle in radians (0 for a straight)."""
        return self.length / self.radius if self.is_arc else 0.0


@dataclass(frozen=True)
class Track:
    """A track: a name, the tube's full width and height, and its segments."""

    name: str
    width: float
    height: float
    segments: tuple[Segment, ...]

    def __post_init__(self) -> None:
        for field_name in ("width", "height"):
            value = getattr(self, field_name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"Track.{field_name} must be a positive number, got {value}")
        if not self.segments:
            raise ValueError("Track.segments must not be empty")

    @property
    def half_width(self) -> float:
        """Half the tube's width: the bound on the lateral deviation e_l."""
        return self.width / 2

    @property
    def half_height(self) -> float:
        """Half the tube's height: the bound on the normal deviation e_n."""
        return self.height / 2

    @property
    def length(self) -> float:
        """Total centreline length in metres."""
        return math.fsum(seg.length for seg in self.segments)

    def as_data(self) -> dict[str, Any]:
        """The track as the data :func:`~qpbench.world.track_file.parse_track` reads.

        Results files keep it in this form.
        """
        segments = []
        for seg in self.segments:
            raw: dict[str, Any] = {"length": seg.length}
            if seg.is_arc:
                raw["radius"] = seg.radius
            if seg.vertical:
                raw["vertical"] = True
            segments.append(raw)
        return {"name": self.name, "width": self.width, "height": self.height,
                "segments": segments}
