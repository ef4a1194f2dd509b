r"""The waypoint table, the projection ``p -> (s, e_l, e_n)`` and the tube hyperplanes.

Appendix B of the paper: a table of waypoints :math:`[s_j, p_j, A_{track,j}]` along the
centreline; a point is projected by finding its nearest waypoint and expressing
:math:`p - p_j` in that waypoint's frame. Two refinements keep this fast and exact:

* the nearest waypoint is searched in a short window around a hint (the last known
  waypoint); when there is no hint or the window's minimum sits on its edge, a k-d tree
  answers (a single point's search scans the table instead, in the same compiled call);
* on an arc the local coordinates are corrected by the arc's curvature (a closed form),
  so the inverse is exact inside a segment, not just to the waypoint spacing.

The tube about waypoint *j* is two double-sided hyperplanes,

.. math::

    e_{l,j}^\top p_j - b_l \le e_{l,j}^\top p \le e_{l,j}^\top p_j + b_l, \qquad
    e_{n,j}^\top p_j - b_n \le e_{n,j}^\top p \le e_{n,j}^\top p_j + b_n .
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from scipy.spatial import cKDTree

from qpbench.world._kernels import (
    ProjectionTables,
    SearchTables,
    nearest_waypoint,
    project_many,
    project_near,
)
from qpbench.world.geometry import Centreline, frames
from qpbench.world.track import Track

WAYPOINTS = 5000
"""Waypoints along the centreline (NOTES: about 0.13 m apart on the paper track)."""
WINDOW = 24
"""Waypoints searched on either side of a hint before falling back to the k-d tree."""


@dataclass(frozen=True)
class TrackCoords:
    """Track coordinates of points: path length, lateral and normal deviation."""

    s: np.ndarray
    e_l: np.ndarray
    e_n: np.ndarray
    index: np.ndarray
    """The nearest waypoint of each point."""


@dataclass(frozen=True)
class Tube:
    r"""Linearised tube constraints ``lower <= normals @ p <= upper`` for each point.

    ``normals`` has shape (n, 2, 3): row 0 is :math:`e_l`, row 1 is :math:`e_n`.
    """

    normals: np.ndarray
    lower: np.ndarray
    upper: np.ndarray


class Waypoints:
    """The waypoint table of a track, with projection and linearisation."""

    def __init__(self, track: Track, count: int = WAYPOINTS, window: int = WINDOW) -> None:
        if count < 4 * window + 2:
            raise ValueError(f"Waypoints.count must be at least {4 * window + 2}, got {count}")
        self.track = track
        self.centreline = Centreline(track)
        self.length = self.centreline.length
        self.count = count
        self.window = window
        self.spacing = self.length / count
        self.s = np.arange(count) * self.spacing
        self.p, self.theta, self.phi = self.centreline.evaluate(self.s)
        self.frame = frames(self.theta, self.phi)
        self.frame_t = np.ascontiguousarray(np.swapaxes(self.frame, 1, 2))
        self.kappa = np.stack(self.centreline.curvature(self.s), axis=1)  # lateral, normal
        self.bound = np.array([track.half_width, track.half_height])
        self._tree = cKDTree(self.p)
        padded = np.concatenate([self.p[-window:], self.p, self.p[:window]])
        windows = sliding_window_view(padded, 2 * window + 1, axis=0)[:count]
        self._windows = np.ascontiguousarray(np.swapaxes(windows, 1, 2))  # (count, 2w+1, 3)
        self._offsets = np.einsum("nij,nj->ni", self.frame_t[:, 1:, :], self.p)
        self.search_tables = SearchTables(padded=padded, window=window, n_waypoints=count)
        """The tables the hinted search reads (:func:`~qpbench.world._kernels.window_nearest`)."""
        self.projection_tables = self._projection_tables()
        """The tables the projection kernels read (:func:`~qpbench.world._kernels.project_at`)."""

    def _projection_tables(self) -> ProjectionTables:
        """The waypoints' frames, with each one's segment and the neighbours across its ends."""
        seg = self.centreline.segment_index(self.s)
        starts = self.centreline.segment_starts
        ends = np.append(starts[1:], self.length)
        first_after = np.searchsorted(seg, seg, side="right") % self.count
        last_before = (np.searchsorted(seg, seg, side="left") - 1) % self.count
        return ProjectionTables(
            p=self.p, frame_t=self.frame_t, s=self.s, kappa=self.kappa,
            segment=np.stack([starts[seg], ends[seg]], axis=1),
            neighbour=np.stack([first_after, last_before], axis=1).astype(np.int64),
            length=self.length,
        )

    # nearest waypoint -------------------------------------------------------------
    def nearest(
        self, points: np.ndarray, hint: np.ndarray | None = None, local: bool = False
    ) -> np.ndarray:
        """Index of the nearest waypoint of each point, shape (n,).

        With a hint, the search looks ``window`` waypoints either side of it; when the
        window's minimum sits on its edge the k-d tree decides, unless ``local`` asks to
        stay on the hint's branch of the track (the edge is then taken as it is).
        """
        points = np.atleast_2d(points)
        if hint is None:
            return self._tree.query(points)[1]
        hint = np.broadcast_to(np.asarray(hint, dtype=np.intp) % self.count, (len(points),))
        diff = self._windows[hint] - points[:, None, :]  # (n, 2w+1, 3)
        d2 = np.einsum("nwk,nwk->nw", diff, diff)
        j = d2.argmin(axis=1)
        index = (hint + j - self.window) % self.count
        edge = (j == 0) | (j == 2 * self.window)
        if not local and edge.any():
            index[edge] = self._tree.query(points[edge])[1]
        return index

    def nearest_one(self, point: np.ndarray, hint: int) -> int:
        """Nearest waypoint of one point, searched around ``hint`` (all of them if need be)."""
        return nearest_waypoint(*self.search_tables, self.p, point, hint)

    # projection ----------------------------------------------------------------------
    def project(self, points: np.ndarray, hint: np.ndarray | None = None) -> TrackCoords:
        """Track coordinates of points (n, 3), exact inside a segment."""
        points = np.atleast_2d(np.asarray(points, dtype=float))
        i = self.nearest(points, hint)
        out = project_many(*self.projection_tables, np.ascontiguousarray(points),
                           i.astype(np.int64))
        return TrackCoords(out[:, 0], out[:, 1], out[:, 2], i)

    def project_one(self, point: np.ndarray, hint: int) -> tuple[float, float, float, int]:
        """Track coordinates ``(s, e_l, e_n, index)`` of one point, searched around ``hint``.

        One compiled call (:func:`qpbench.world._kernels.project_near`): the simulation and MPC
        project the drone at every step.
        """
        return project_near(*self.search_tables, *self.projection_tables, point, hint)

    # tube --------------------------------------------------------------------------
    def tube(self, index: np.ndarray, margin: float = 0.0) -> Tube:
        """The tube hyperplanes at waypoints ``index`` (Appendix B), ``margin`` m inside."""
        index = np.atleast_1d(index)
        centre = self._offsets[index]
        half = self.bound - margin
        return Tube(self.frame_t[index, 1:, :], centre - half, centre + half)

    def linearise(self, points: np.ndarray, hint: np.ndarray | None = None) -> Tube:
        """The tube hyperplanes about the nearest waypoints of points (n, 3)."""
        return self.tube(self.nearest(points, hint))

    def excursion(self, coords: TrackCoords) -> np.ndarray:
        """How far each point lies beyond the tube, laterally and vertically (n, 2), m."""
        dev = np.abs(np.stack([coords.e_l, coords.e_n], axis=-1))
        return np.maximum(dev - self.bound, 0.0)

    def inside(self, points: np.ndarray) -> np.ndarray:
        """Whether each point lies inside the true tube."""
        return ~np.any(self.excursion(self.project(points)) > 0, axis=-1)
