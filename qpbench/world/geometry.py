r"""Track geometry: the centreline (Algorithm 1), its frames and its closure gap.

It reads the track data of :mod:`qpbench.world.track`; the track files, which check the
closure, are in :mod:`qpbench.world.track_file`, and the waypoint table, the projection
and the tube in :mod:`qpbench.world.waypoints`.

The frame of the track at heading :math:`\theta` and climb :math:`\phi` is

.. math::

    A_{track} = [e_s, e_l, e_n] =
    \begin{bmatrix}
    \cos\theta\cos\phi & -\sin\theta & -\cos\theta\sin\phi \\
    \sin\theta\cos\phi & \cos\theta & -\sin\theta\sin\phi \\
    \sin\phi & 0 & \cos\phi
    \end{bmatrix}

A horizontal arc turns :math:`\theta` with :math:`\phi` held (a helix when
:math:`\phi \ne 0`, so e_l stays horizontal and the track never twists): at ``1/radius``
per metre, and at ``-1/radius`` while the track is upside down (:math:`\cos\phi < 0`), so
that a positive radius always curves toward the track's own lateral axis e_l, whichever
way up the track is (as the authors' tracks are written). A vertical arc turns
:math:`\phi` with :math:`\theta` held, through the vertical and upside down if it must.
The exact map is :math:`p(s, e_l, e_n) = c(s) + e_l e_l(s) + e_n e_n(s)`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from qpbench.world.track import Track


def frames(theta: np.ndarray, phi: np.ndarray) -> np.ndarray:
    """Frames ``[e_s, e_l, e_n]`` as columns, shape ``theta.shape + (3, 3)``."""
    ct, st, cp, sp = np.cos(theta), np.sin(theta), np.cos(phi), np.sin(phi)
    zero = np.zeros_like(ct)
    rows = [
        [ct * cp, -st, -ct * sp],
        [st * cp, ct, -st * sp],
        [sp, zero, cp],
    ]
    return np.stack([np.stack(r, axis=-1) for r in rows], axis=-2)


@dataclass(frozen=True)
class SegmentStarts:
    """Where each segment starts: path length, position, heading and climb."""

    s: np.ndarray
    p: np.ndarray
    theta: np.ndarray
    phi: np.ndarray
    radius: np.ndarray
    vertical: np.ndarray
    end_p: np.ndarray
    end_theta: float
    end_phi: float


def segment_starts(track: Track) -> SegmentStarts:
    """Walk the segments once (Algorithm 1) and record where each one starts."""
    n = len(track.segments)
    s, p = np.zeros(n), np.zeros((n, 3))
    theta, phi = np.zeros(n), np.zeros(n)
    pos, th, ph, sc = np.zeros(3), 0.0, 0.0, 0.0
    for i, seg in enumerate(track.segments):
        s[i], p[i], theta[i], phi[i] = sc, pos, th, ph
        pos, th, ph = _advance(pos, th, ph, seg.length, seg.radius, seg.vertical)
        sc += seg.length
    radius = np.array([seg.radius for seg in track.segments])
    vertical = np.array([seg.vertical for seg in track.segments])
    return SegmentStarts(s, p, theta, phi, radius, vertical, pos, th, ph)


def _advance(
    pos: np.ndarray, th: float, ph: float, d: float, radius: float, vertical: bool
) -> tuple[np.ndarray, float, float]:
    """Position, heading and climb after ``d`` metres along one segment."""
    p, t, f = _along(
        pos[None, :], np.array([th]), np.array([ph]), np.array([d]),
        np.array([radius]), np.array([vertical]),
    )
    return p[0], float(t[0]), float(f[0])


def _along(
    p0: np.ndarray, th0: np.ndarray, ph0: np.ndarray, d: np.ndarray,
    radius: np.ndarray, vertical: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vectorised closed-form motion of ``d`` metres from segment starts."""
    straight = radius == 0
    r = np.where(straight, 1.0, radius)
    horiz = ~straight & ~vertical
    vert = ~straight & vertical
    ct0, st0, cp0, sp0 = np.cos(th0), np.sin(th0), np.cos(ph0), np.sin(ph0)
    turn = np.where(cp0 < 0, -r, r)  # metres per radian of heading: negative upside down
    th = np.where(horiz, th0 + d / turn, th0)
    ph = np.where(vert, ph0 + d / r, ph0)
    step = np.empty_like(p0)
    # straight: d * e_s
    step[:, 0] = d * ct0 * cp0
    step[:, 1] = d * st0 * cp0
    step[:, 2] = d * sp0
    # horizontal arc (a helix when phi != 0), toward e_l whichever way up
    hx = turn * cp0 * (np.sin(th) - st0)
    hy = -turn * cp0 * (np.cos(th) - ct0)
    # vertical arc
    dv = r * (np.sin(ph) - sp0)
    vz = -r * (np.cos(ph) - cp0)
    step[:, 0] = np.where(horiz, hx, np.where(vert, ct0 * dv, step[:, 0]))
    step[:, 1] = np.where(horiz, hy, np.where(vert, st0 * dv, step[:, 1]))
    step[:, 2] = np.where(vert, vz, step[:, 2])
    return p0 + step, th, ph


def closure_gap(track: Track) -> tuple[float, float]:
    """Distance (m) and heading difference (deg) between the centreline's end and start."""
    starts = segment_starts(track)
    end = frames(np.array(starts.end_theta), np.array(starts.end_phi))
    cos_angle = (np.trace(end) - 1.0) / 2.0  # start frame is the identity
    angle = float(np.degrees(np.arccos(np.clip(cos_angle, -1.0, 1.0))))
    return float(np.linalg.norm(starts.end_p)), angle


def tube_reach(track: Track, samples: int = 20_000) -> np.ndarray:
    """How far the tube reaches from the origin along x, y and z (3,), m, from above.

    Its corners ``c(s) +- w/2 e_l(s) +- h/2 e_n(s)`` sampled at ``samples`` path lengths
    ``h`` apart, plus what they can move between samples: a corner moves at most
    ``1 + (w/2 + h/2) / r_min`` metres per metre of path (the frame turns at 1/r on an arc
    of radius r), so no point of the tube lies more than half that times ``h`` beyond the
    sampled reach.
    """
    radii = [abs(seg.radius) for seg in track.segments if seg.is_arc]
    rate = 1.0 + (track.half_width + track.half_height) / min(radii, default=np.inf)
    spacing = track.length / samples
    c, theta, phi = Centreline(track).evaluate(np.arange(samples) * spacing)
    frame = frames(theta, phi)
    corners = (np.abs(c) + track.half_width * np.abs(frame[:, :, 1])
               + track.half_height * np.abs(frame[:, :, 2]))
    return corners.max(axis=0) + rate * spacing / 2


class Centreline:
    """The exact centreline of a track and the exact map ``(s, e_l, e_n) -> p``."""

    def __init__(self, track: Track) -> None:
        self.track = track
        self.length = track.length
        self._starts = segment_starts(track)

    @property
    def segment_starts(self) -> np.ndarray:
        """Path length at which each segment starts."""
        return self._starts.s

    def segment_index(self, s: np.ndarray) -> np.ndarray:
        """Index of the segment holding each path length (taken modulo the length)."""
        s = np.mod(s, self.length)
        idx = np.searchsorted(self._starts.s, s, side="right") - 1
        return np.clip(idx, 0, len(self._starts.s) - 1)

    def evaluate(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Centreline position (n, 3), heading and climb at path lengths ``s``."""
        s = np.mod(np.atleast_1d(np.asarray(s, dtype=float)), self.length)
        i = self.segment_index(s)
        st = self._starts
        return _along(st.p[i], st.theta[i], st.phi[i], s - st.s[i], st.radius[i], st.vertical[i])

    def curvature(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Signed lateral and normal curvature (1/m) at ``s``; a helix gets |cos(phi)|/r.

        A horizontal arc curves toward e_l (upside down too, where its heading turns the
        other way), so its lateral curvature has the radius's sign.
        """
        s = np.atleast_1d(np.asarray(s, dtype=float))
        i = self.segment_index(s)
        st = self._starts
        radius = st.radius[i]
        inv = np.divide(1.0, radius, out=np.zeros_like(radius), where=radius != 0)
        _, _, phi = self.evaluate(s)
        kappa_l = np.where(st.vertical[i], 0.0, inv * np.abs(np.cos(phi)))
        kappa_n = np.where(st.vertical[i], inv, 0.0)
        return kappa_l, kappa_n

    def to_world(self, s: np.ndarray, e_l: np.ndarray, e_n: np.ndarray) -> np.ndarray:
        """The exact map ``p = c(s) + e_l e_l(s) + e_n e_n(s)``, shape (n, 3)."""
        c, theta, phi = self.evaluate(s)
        frame = frames(theta, phi)
        return c + frame[:, :, 1] * np.atleast_1d(e_l)[:, None] + (
            frame[:, :, 2] * np.atleast_1d(e_n)[:, None]
        )
