"""The planned path: a polyline on the floor, with arc length, headings and nearest-point queries.

Frame: REP-103, x and y on the floor in metres, yaw counter-clockwise from +x in radians.

A path is a polyline of N waypoints p_0 … p_{N−1}; an open path has M = N − 1 segments, a closed
one M = N (the last segment joins p_{N−1} back to p_0). For segment i from a_i = p_i with vector
d_i = p_{i+1} − a_i and length l_i = |d_i|:

- arc length at the vertices: s_0 = 0, s_{i+1} = s_i + l_i, length L = s_M;
- the point at station s on segment i: p(s) = a_i + ((s − s_i)/l_i)·d_i;
- segment heading ψ_i = atan2(d_i,y, d_i,x); the turn angle at a vertex is the wrapped change
  φ_i = wrap(ψ_i − ψ_{i−1}) (positive = turning left; zero at the two ends of an open path);
- the nearest point to q on segment i: t = clamp(((q − a_i)·d_i)/l_i², 0, 1), n = a_i + t·d_i,
  and the signed cross-track offset e = sign(d_i × (q − n))·|q − n|, positive when q lies LEFT of
  the direction of travel (for a counter-clockwise loop: inside it).

Nearest-point search is global (all segments, vectorised) without a hint, or local over the
stations s ∈ [hint − w, hint + w] (wrapping on a closed path) with one: the local search is what
keeps the progress along a closed path from jumping across to another leg where two legs come
close. The searches run compiled (:mod:`twin.kernels`), one call per query.

The two presets (PAPER.md gives no dimensions; PARAMETERS.md "Paths"):

- ``trapezoid``: a closed isosceles trapezoid, 4 m base, 2 m top, 2 m high, counter-clockwise
  from the origin along +x: (0, 0) → (4, 0) → (3, 2) → (1, 2) → back; L = 6 + 2√5 ≈ 10.472 m.
- ``curve``: an open S curve from the origin heading +x whose curvature is one period of a sine
  in arc length, κ(s) = κ_max·sin(2πs/S), so the heading ψ(s) = (Ψ/2)·(1 − cos(2πs/S)) swings
  smoothly from 0 to Ψ = π at mid-length and back to 0 (left then right: an S), with
  κ_max = πΨ/S. S = 10.5 m gives a smallest radius S/π² ≈ 1.06 m. Curvature is continuous and
  zero at both ends. It is sampled every S/525 = 2 cm of arc (chord sag below 0.05 mm), and that
  polyline *is* the path.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pydantic import Field, field_validator, model_validator

from twin import kernels
from twin.frames import wrap_angle, wrap_angles
from twin.frozen import FrozenModel
from twin.records import slot_init

FloatArray = NDArray[np.float64]

#: Largest number of waypoints a path may have.
MAX_WAYPOINTS = 10_000
#: Largest |x| or |y| of a waypoint, metres.
MAX_COORDINATE_M = 1000.0
#: Shortest segment allowed, metres: shorter ones are treated as repeated points.
MIN_SEGMENT_M = 1e-4

#: Trapezoid preset: base, top and height, metres (PARAMETERS.md "Paths").
TRAPEZOID_BASE_M = 4.0
TRAPEZOID_TOP_M = 2.0
TRAPEZOID_HEIGHT_M = 2.0

#: Curve preset: arc length, peak heading swing and sampling chord (see the module docstring).
CURVE_LENGTH_M = 10.5
CURVE_HEADING_SWING_RAD = math.pi
CURVE_SAMPLES = 525

#: How near (relative to the path length) an in-lap station must be to a vertex to be taken
#: for it: rounding of k·L + s grows with k, and 1e-10 of a 10 m loop (0.001 µm) stays far
#: below anything physical for millions of laps.
_VERTEX_SNAP = 1e-10


def trapezoid_waypoints() -> FloatArray:
    """The trapezoid preset's four corners, counter-clockwise from the origin along +x."""
    b, t, h = TRAPEZOID_BASE_M, TRAPEZOID_TOP_M, TRAPEZOID_HEIGHT_M
    inset = 0.5 * (b - t)
    return np.array([[0.0, 0.0], [b, 0.0], [b - inset, h], [inset, h]], dtype=float)


def curve_heading(s: ArrayLike) -> FloatArray:
    """The curve preset's heading ψ(s) = (Ψ/2)·(1 − cos(2πs/S)), radians."""
    s_arr = np.asarray(s, dtype=float)
    return 0.5 * CURVE_HEADING_SWING_RAD * (1.0 - np.cos(2.0 * math.pi * s_arr / CURVE_LENGTH_M))


def curve_curvature(s: ArrayLike) -> FloatArray:
    """The curve preset's curvature κ(s) = κ_max·sin(2πs/S), 1/m (positive = turning left)."""
    s_arr = np.asarray(s, dtype=float)
    kappa_max = math.pi * CURVE_HEADING_SWING_RAD / CURVE_LENGTH_M
    return kappa_max * np.sin(2.0 * math.pi * s_arr / CURVE_LENGTH_M)


def curve_waypoints() -> FloatArray:
    """The curve preset sampled every S/525 of arc, integrated on a grid 32 times finer."""
    sub = 32
    n_fine = CURVE_SAMPLES * sub
    s_fine = np.linspace(0.0, CURVE_LENGTH_M, n_fine + 1)
    psi = curve_heading(s_fine)
    h = CURVE_LENGTH_M / n_fine
    # Cumulative trapezoid rule: error ≈ S·h²·max|ψ''|/12, about 1e-7 m here.
    x = np.concatenate(([0.0], np.cumsum(0.5 * h * (np.cos(psi[1:]) + np.cos(psi[:-1])))))
    y = np.concatenate(([0.0], np.cumsum(0.5 * h * (np.sin(psi[1:]) + np.sin(psi[:-1])))))
    return np.column_stack((x[::sub], y[::sub]))


def _preset_waypoints(preset: str) -> tuple[FloatArray, bool]:
    if preset == "trapezoid":
        return trapezoid_waypoints(), True
    if preset == "curve":
        return curve_waypoints(), False
    raise ValueError(f"unknown path preset {preset!r}")


def validate_waypoints(points: FloatArray, closed: bool) -> None:
    """Raise ValueError naming what is wrong with a polyline, or return if it is usable."""
    if points.ndim != 2 or points.shape[1] != 2:
        raise ValueError(f"waypoints must be a sequence of (x, y) pairs, got shape {points.shape}")
    n = points.shape[0]
    needed = 3 if closed else 2
    if n < needed:
        kind = "a closed" if closed else "an open"
        raise ValueError(f"{kind} path needs at least {needed} waypoints, got {n}")
    if n > MAX_WAYPOINTS:
        raise ValueError(f"a path may have at most {MAX_WAYPOINTS} waypoints, got {n}")
    finite = np.isfinite(points).all(axis=1)
    if not finite.all():
        k = int(np.argmin(finite))
        raise ValueError(f"waypoint {k} is not finite: {points[k].tolist()}")
    outside = (np.abs(points) > MAX_COORDINATE_M).any(axis=1)
    if outside.any():
        k = int(np.argmax(outside))
        raise ValueError(
            f"waypoint {k} {points[k].tolist()} lies outside |x|, |y| <= {MAX_COORDINATE_M:g} m"
        )
    lengths = np.hypot(*np.diff(points, axis=0).T)
    short = lengths < MIN_SEGMENT_M
    if short.any():
        k = int(np.argmax(short))
        raise ValueError(
            f"waypoints {k} and {k + 1} repeat the same point (a zero-length segment, "
            f"shorter than {MIN_SEGMENT_M:g} m)"
        )
    if closed and math.hypot(*(points[0] - points[-1]).tolist()) < MIN_SEGMENT_M:
        raise ValueError(
            "the last waypoint repeats the first: a closed path joins them already, "
            "leave the repeated point out"
        )


class PathConfig(FrozenModel):
    """Which path to follow: a named preset or a list of waypoints (exactly one of the two)."""

    preset: Literal["trapezoid", "curve"] | None = Field(
        None,
        description=(
            "A preset path (the paper's two experiments, dimensions from PARAMETERS.md): "
            "'trapezoid' (closed, ≈10.47 m) or 'curve' (open S curve, 10.5 m). "
            "The trapezoid when neither preset nor waypoints is given."
        ),
    )
    waypoints: tuple[tuple[float, float], ...] | None = Field(
        None,
        min_length=2,
        max_length=MAX_WAYPOINTS,
        description=(
            "Polyline vertices (x, y) in metres, in the order of travel; the vehicle starts at the "
            f"first. 2 to {MAX_WAYPOINTS} points (3 for a closed path), |x|, |y| <= "
            f"{MAX_COORDINATE_M:g} m, no repeated consecutive points."
        ),
    )
    closed: bool | None = Field(
        None,
        description=(
            "Whether the last waypoint joins the first (a loop driven lap after lap). "
            "None: the preset's own (trapezoid closed, curve open), or open for waypoints."
        ),
    )

    @model_validator(mode="before")
    @classmethod
    def _default_preset(cls, data: Any) -> Any:
        if isinstance(data, dict) and data.get("preset") is None and data.get("waypoints") is None:
            return {**data, "preset": "trapezoid"}
        return data

    @field_validator("waypoints")
    @classmethod
    def _check_points(
        cls, value: tuple[tuple[float, float], ...] | None
    ) -> tuple[tuple[float, float], ...] | None:
        if value is not None:
            # Closed-path checks need `closed`; they run in the model validator below.
            validate_waypoints(np.asarray(value, dtype=float), closed=False)
        return value

    @model_validator(mode="after")
    def _exactly_one(self) -> PathConfig:
        if self.preset is not None and self.waypoints is not None:
            raise ValueError("give exactly one of preset or waypoints, not both")
        if self.preset is not None:
            _, preset_closed = _preset_waypoints(self.preset)
            if self.closed is not None and self.closed != preset_closed:
                shape = "closed" if preset_closed else "open"
                raise ValueError(
                    f"the {self.preset!r} preset is {shape}; leave closed unset for a preset"
                )
        elif self.waypoints is not None:
            validate_waypoints(np.asarray(self.waypoints, dtype=float), self.is_closed)
        return self

    @property
    def is_closed(self) -> bool:
        """Whether the configured path is a loop."""
        if self.preset is not None:
            return _preset_waypoints(self.preset)[1]
        return bool(self.closed)

    def points(self) -> tuple[FloatArray, bool]:
        """The waypoints as an (N, 2) array and whether the path is closed."""
        if self.preset is not None:
            return _preset_waypoints(self.preset)
        return np.asarray(self.waypoints, dtype=float), self.is_closed


@slot_init
@dataclass(frozen=True, slots=True)
class NearestPoint:
    """The point of the path nearest to a query point."""

    s: float
    """Arc-length station of the nearest point, m (in [0, L) on a closed path)."""
    x: float
    """Nearest point, x, m."""
    y: float
    """Nearest point, y, m."""
    cross_track_m: float
    """Signed distance from the path to the query point, m: positive = query lies left of the
    direction of travel."""
    heading: float
    """Heading of the segment holding the nearest point, rad."""
    segment: int
    """Index of that segment (segment i runs from waypoint i to waypoint i + 1)."""


class Path:
    """A polyline path with arc length, built from a :class:`PathConfig` or from arrays.

    Attributes:
        waypoints: (N, 2) vertices, m (read-only).
        closed: whether the last vertex joins the first.
        n_segments: M = N − 1 (open) or N (closed).
        segment_starts: (M, 2) start point of each segment, m.
        segment_vectors: (M, 2) vector from the start to the end of each segment, m.
        segment_lengths: (M,) lengths, m.
        segment_headings: (M,) headings, rad.
        s: (M + 1,) arc-length station of each segment start, and L last, m.
        length: L, m.
        turn_angles: (N,) signed turn angle at each vertex, rad (0 at the ends of an open path).
    """

    def __init__(self, source: PathConfig | ArrayLike, closed: bool | None = None) -> None:
        if isinstance(source, PathConfig):
            if closed is not None:
                raise ValueError("closed comes from the PathConfig; do not pass it as well")
            points, is_closed = source.points()
        else:
            points = np.array(source, dtype=float)
            is_closed = bool(closed)
            validate_waypoints(points, is_closed)
        points = np.array(points, dtype=float)
        points.setflags(write=False)
        self.waypoints: FloatArray = points
        self.closed: bool = is_closed
        ends = np.roll(points, -1, axis=0) if is_closed else points[1:]
        starts = points if is_closed else points[:-1]
        vectors = ends - starts
        lengths = np.hypot(vectors[:, 0], vectors[:, 1])
        self.n_segments: int = int(lengths.shape[0])
        self.segment_starts: FloatArray = starts.copy()
        self.segment_vectors: FloatArray = vectors
        self.segment_lengths: FloatArray = lengths
        self.segment_headings: FloatArray = np.arctan2(vectors[:, 1], vectors[:, 0])
        self.s: FloatArray = np.concatenate(([0.0], np.cumsum(lengths)))
        self.length: float = float(self.s[-1])
        turns = np.zeros(points.shape[0])
        h = self.segment_headings
        turns[1 : h.shape[0]] = wrap_angles(np.diff(h))
        if is_closed:
            turns[0] = wrap_angle(float(h[0] - h[-1]))
        self.turn_angles: FloatArray = turns
        for array in (
            self.segment_starts,
            self.segment_vectors,
            self.segment_lengths,
            self.segment_headings,
            self.s,
            self.turn_angles,
        ):
            array.setflags(write=False)
        # Plain-float copies for the per-call hot paths, and the arrays the compiled search
        # takes (twin.kernels).
        self._ax: list[float] = starts[:, 0].tolist()
        self._ay: list[float] = starts[:, 1].tolist()
        self._dx: list[float] = vectors[:, 0].tolist()
        self._dy: list[float] = vectors[:, 1].tolist()
        self._len: list[float] = lengths.tolist()
        self._heading: list[float] = h.tolist()
        self._s: list[float] = self.s.tolist()
        segments = np.zeros((kernels.SEGMENT_ROWS, self.n_segments))
        segments[kernels.SEGMENT_AX] = starts[:, 0]
        segments[kernels.SEGMENT_AY] = starts[:, 1]
        segments[kernels.SEGMENT_DX] = vectors[:, 0]
        segments[kernels.SEGMENT_DY] = vectors[:, 1]
        segments[kernels.SEGMENT_LENGTH] = lengths
        segments[kernels.SEGMENT_INV_LENGTH2] = 1.0 / lengths**2
        self._segments: FloatArray = segments
        self._stations: FloatArray = self.s.copy()
        self._snap = _VERTEX_SNAP * max(1.0, self.length)

    @classmethod
    def from_config(cls, config: PathConfig) -> Path:
        """The path a configuration describes."""
        return cls(config)

    def __repr__(self) -> str:
        kind = "closed" if self.closed else "open"
        return f"Path({self.waypoints.shape[0]} waypoints, {kind}, {self.length:.3f} m)"

    # ------------------------------------------------------------------ stations

    def wrap_s(self, s: float) -> float:
        """A station brought onto the path: modulo L when closed, clamped to [0, L] when open."""
        if self.closed:
            wrapped = s % self.length
            return 0.0 if wrapped >= self.length else wrapped
        return min(max(s, 0.0), self.length)

    def segment_at(self, s: float) -> int:
        """Index of the segment holding station s (the outgoing one at a vertex)."""
        s = self.wrap_s(s)
        i = bisect.bisect_right(self._s, s) - 1
        return min(max(i, 0), self.n_segments - 1)

    def point_at(self, s: float) -> tuple[float, float]:
        """The point at station s (wrapped on a closed path, clamped on an open one)."""
        s = self.wrap_s(s)
        i = self.segment_at(s)
        t = (s - self._s[i]) / self._len[i]
        return self._ax[i] + t * self._dx[i], self._ay[i] + t * self._dy[i]

    def points_at(self, s: ArrayLike) -> FloatArray:
        """The points at an array of stations, shape (..., 2)."""
        s_arr = np.asarray(s, dtype=float)
        s_arr = np.mod(s_arr, self.length) if self.closed else np.clip(s_arr, 0.0, self.length)
        i = np.clip(np.searchsorted(self.s, s_arr, side="right") - 1, 0, self.n_segments - 1)
        t = (s_arr - self.s[i]) / self.segment_lengths[i]
        return self.segment_starts[i] + t[..., None] * self.segment_vectors[i]

    def heading_at(self, s: float) -> float:
        """Heading of the segment holding station s, rad (the outgoing segment at a vertex)."""
        return self._heading[self.segment_at(s)]

    def vertex_s(self, index: int) -> float:
        """Station of waypoint ``index``, m."""
        return self._s[index]

    def turn_angle_ahead(self, s: float, distance: float) -> float:
        """Sum of the signed turn angles at the vertices with stations in (s, s + distance], rad.

        On a closed path the window wraps (and may cover more than one lap).
        """
        if distance <= 0.0:
            return 0.0
        vertex_s = self._s[: self.waypoints.shape[0]]
        turns = self.turn_angles
        if not self.closed:
            lo = bisect.bisect_right(vertex_s, s)
            hi = bisect.bisect_right(vertex_s, s + distance)
            return float(turns[lo:hi].sum())
        total = 0.0
        start = s % self.length
        end = start + distance
        base = 0.0
        while base <= end:
            lo = bisect.bisect_right(vertex_s, start - base)
            hi = bisect.bisect_right(vertex_s, end - base)
            total += float(turns[lo:hi].sum())
            base += self.length
        return total

    def stations_every(self, spacing: float, start: float = 0.0) -> FloatArray:
        """Stations start, start + spacing, … along the path (one lap when closed), m.

        Open path: those in [start, L]. Closed path: k·spacing < L, wrapped into [0, L).
        """
        count = self.count_every(spacing, start)
        if self.closed:
            return np.mod(start + spacing * np.arange(count), self.length)
        return np.minimum(start + spacing * np.arange(count), self.length)

    def count_every(self, spacing: float, start: float = 0.0) -> int:
        """How many stations :meth:`stations_every` gives, without making them."""
        if not (spacing > 0.0 and math.isfinite(spacing)):
            raise ValueError(f"spacing must be positive and finite, got {spacing}")
        tol = 1e-9
        if self.closed:
            return math.floor((self.length - tol) / spacing) + 1
        if start < 0.0 or start > self.length + tol:
            return 0
        return math.floor((self.length - start + tol) / spacing) + 1

    def points_every(self, spacing: float, start: float = 0.0) -> FloatArray:
        """Points every ``spacing`` metres of path from station ``start``, shape (K, 2).

        These are where nails are laid; :meth:`stations_every` gives their stations.
        """
        return self.points_at(self.stations_every(spacing, start))

    # ------------------------------------------------------------------ nearest point

    def nearest(
        self,
        x: float,
        y: float,
        hint_s: float | None = None,
        window_m: float | None = None,
    ) -> NearestPoint:
        """The nearest point of the path to (x, y).

        Without ``hint_s`` the whole path is searched. With it, only stations within
        ``window_m`` (default 0.5 m) of ``hint_s`` are, wrapping on a closed path: the result
        follows the leg the hint is on even where another leg passes closer.
        """
        s, nx, ny, cross_track, heading, segment = self.nearest_fields(x, y, hint_s, window_m)
        return NearestPoint(
            s=s, x=nx, y=ny, cross_track_m=cross_track, heading=heading, segment=segment
        )

    def nearest_fields(
        self,
        x: float,
        y: float,
        hint_s: float | None = None,
        window_m: float | None = None,
    ) -> tuple[float, float, float, float, float, int]:
        """:meth:`nearest`'s fields as a tuple (s, x, y, cross_track_m, heading, segment),
        without building the record (for the callers that sample it at every step).
        (:func:`twin.kernels.path_point`.)"""
        if hint_s is None:
            hint = 0.0
            w = -1.0  # the whole path
        else:
            hint = float(hint_s)
            w = 0.5 if window_m is None else float(window_m)
            if not (w >= 0.0):
                raise ValueError(f"window_m must be non-negative, got {window_m}")
        s, nx, ny, cross, i = kernels.path_point(
            float(x),
            float(y),
            hint,
            w,
            self.closed,
            self.length,
            self._segments,
            self._stations,
            self._snap,
        )
        return s, nx, ny, cross, self._heading[i], i

    def distance(self, x: float, y: float) -> float:
        """The distance from (x, y) to the nearest point of the whole path, m (the magnitude
        of :meth:`nearest`'s cross-track offset without a hint)."""
        return math.sqrt(
            kernels.path_nearest(float(x), float(y), self._segments, self._stations)[1]
        )

    def search(
        self, x: float, y: float, s_lo: float, s_hi: float
    ) -> tuple[float, float, int, float]:
        """Nearest point among the stations s ∈ [s_lo, s_hi].

        On a closed path the stations may lie outside [0, L) (unwrapped, laps apart) and the
        returned station is in the same unwrapped frame; on an open path they are clamped to
        [0, L]. Returns (s, squared distance, segment, distance along the segment).
        (:func:`twin.kernels.path_search`.)
        """
        return kernels.path_search(
            float(x),
            float(y),
            float(s_lo),
            float(s_hi),
            self.closed,
            self.length,
            self._segments,
            self._stations,
            self._snap,
        )

    @property
    def search_arrays(self) -> tuple[bool, float, FloatArray, FloatArray, float]:
        """What the compiled searches of :mod:`twin.kernels` take after the query: whether the
        path is closed, its length, its segments, its vertex stations and the snap of a station
        onto a vertex (:meth:`lap_and_station`)."""
        return self.closed, self.length, self._segments, self._stations, self._snap

    def lap_and_station(self, s_unwrapped: float) -> tuple[float, float]:
        """The start k·L of the lap an unwrapped station of a closed path lies in, and its
        station within the lap (0 ≤ s < L), put back on a vertex that rounding missed.

        An unwrapped station k·L + s_i comes back as s_i less a few ulps once k grows (on the
        trapezoid, s_2 at the fifth lap, and L itself at the tenth): a window that starts at a
        corner would then start on the leg before it, so that a vehicle turning on the spot
        there is measured against that leg one tick and the next leg the other, and a stop at
        the corner would be found again after it was passed. (:func:`twin.kernels.lap_and_station`.)
        """
        return kernels.lap_and_station(float(s_unwrapped), self.length, self._stations, self._snap)

    # ------------------------------------------------------------------ export

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready description: closed, length, waypoints and vertex stations."""
        return {
            "closed": self.closed,
            "length_m": self.length,
            "waypoints": self.waypoints.tolist(),
            "vertex_s_m": self.s[: self.waypoints.shape[0]].tolist(),
        }
