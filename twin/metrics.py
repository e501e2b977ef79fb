"""The running figures of a run: the paper's Table 3 metric and a few more.

The paper reports the "mean x and y deviation" from the planned path without defining it; the twin
uses the mean over samples of |x_true − x_ref| and |y_true − y_ref|, where (x_ref, y_ref) is the
point of the planned path nearest to the true position (PAPER.md). Samples are taken at the
guidance rate while the vehicle is on its way (not after it has finished an open path).

The reference point is found by :class:`PathReference`, the one implementation of it that the
twin's metrics, its snapshot and the experiments share: the nearest point is searched in a window
of ±:data:`TRUTH_SEARCH_WINDOW_M` around the previous one (so that where two legs of the path come
close the truth stays on the leg it is driving), and the whole path is searched beside it; where
the whole path has a point nearer than the window's, by more than :data:`RESEAT_SLACK_M`, the
reference is re-seated there. A window alone loses its leg once the truth is some decimetres off
the plan at a corner or at the close of a lap (it stays on the leg it came in on and reads the
next leg's driving as an offset of metres); the global search alone would be right for the offset
too, but the window keeps the progress along the path. That progress only moves forward
(modulo a lap on a closed path): a nearest point behind it gives the sample its right reference
and offset, but the next window is still searched around the progress, so that near a
trapezoid's corners, where the legs before and after the corner are nearly as near, the search
does not swap legs back and forth, and on a path that comes back along itself (the curve there
and back) a tie between the two passes keeps the one being driven.

:class:`MeasuringInstrument` is the same metric as read through a measuring instrument with an
error of its own: a labelled option of the metric, for comparing with a measured table.
"""

import math
from dataclasses import dataclass

import numpy as np

from twin import kernels
from twin.noise import NormalStream, spawn_generators
from twin.paths import Path
from twin.records import slot_init

#: How far the progress along the path may move between two metric samples when the nearest
#: point to the truth is searched (a window around the last one keeps laps apart).
TRUTH_SEARCH_WINDOW_M = 0.5
#: The nearest point of the whole path replaces the window's when it is nearer by more than this,
#: m (a tie, as at a corner vertex both searches reach, keeps the window's).
RESEAT_SLACK_M = 1e-6


class PathReference:
    """The point of a planned path nearest to a moving position (see the module's docstring):
    searched in a window around the progress so far, re-seated on the nearest point of the whole
    path where that is nearer, the progress kept monotonic."""

    __slots__ = ("_closed", "_length", "_segments", "_snap", "_stations", "reseated", "s")

    def __init__(self, path: Path) -> None:
        self._closed, self._length, self._segments, self._stations, self._snap = path.search_arrays
        #: The progress along the path, m (in [0, L) on a closed path).
        self.s = 0.0
        #: How many samples were re-seated on the nearest point of the whole path.
        self.reseated = 0

    def nearest(self, x: float, y: float) -> tuple[float, float, float]:
        """The reference point for (x, y) and the signed offset from it: (x_ref, y_ref,
        cross_track_m), cross-track positive left of the direction of travel.
        (:func:`twin.kernels.path_reference`.)"""
        self.s, ref_x, ref_y, cross, reseated = kernels.path_reference(
            float(x),
            float(y),
            self.s,
            TRUTH_SEARCH_WINDOW_M,
            RESEAT_SLACK_M,
            self._closed,
            self._length,
            self._segments,
            self._stations,
            self._snap,
        )
        if reseated:
            self.reseated += 1
        return ref_x, ref_y, cross


@slot_init
@dataclass(frozen=True, slots=True)
class Metrics:
    """A snapshot of the running figures."""

    samples: int
    mean_abs_x_dev_m: float
    mean_abs_y_dev_m: float
    heading_rms_error_rad: float
    inertial_heading_rms_error_rad: float
    max_cross_track_m: float
    max_heading_error_rad: float
    laps: int
    distance_m: float


class MetricsAccumulator:
    """Sums that give the running figures (kept in an array laid out in :mod:`twin.kernels`,
    which :func:`~twin.kernels.metrics_add` adds a sample to)."""

    __slots__ = ("_m", "laps")

    def __init__(self) -> None:
        self._m: kernels.FloatArray = np.zeros(kernels.METRICS_STATE)
        self.laps = 0

    @property
    def samples(self) -> int:
        return int(self._m[kernels.METRICS_SAMPLES])

    @property
    def max_cross_track(self) -> float:
        return float(self._m[kernels.METRICS_MAX_CROSS_TRACK])

    @property
    def max_heading_error(self) -> float:
        return float(self._m[kernels.METRICS_MAX_HEADING_ERROR])

    def add(
        self,
        dx: float,
        dy: float,
        cross_track: float,
        heading_error: float,
        inertial_heading_error: float,
    ) -> None:
        """One sample: deviations from the nearest path point, and the two heading errors."""
        kernels.metrics_add(
            self._m,
            float(dx),
            float(dy),
            float(cross_track),
            float(heading_error),
            float(inertial_heading_error),
        )

    def snapshot(self, distance_m: float) -> Metrics:
        """The figures so far."""
        sum_dx, sum_dy, sum_h2, sum_i2, samples, max_cross_track, max_heading_error = (
            self._m.tolist()
        )
        n = max(int(samples), 1)
        return Metrics(
            samples=int(samples),
            mean_abs_x_dev_m=sum_dx / n,
            mean_abs_y_dev_m=sum_dy / n,
            heading_rms_error_rad=math.sqrt(sum_h2 / n),
            inertial_heading_rms_error_rad=math.sqrt(sum_i2 / n),
            max_cross_track_m=max_cross_track,
            max_heading_error_rad=max_heading_error,
            laps=self.laps,
            distance_m=distance_m,
        )


class PathTracking:
    """The true position against the planned path: the reference point, the cross-track offset
    and the running figures, sampled at the guidance rate."""

    __slots__ = ("_path", "cross_track_m", "metrics", "ref_x", "ref_y", "reference")

    def __init__(self, path: Path, x: float, y: float) -> None:
        self._path = path
        self.reference = PathReference(path)
        #: The path point nearest to the truth at the last sample, m.
        self.ref_x = x
        self.ref_y = y
        #: The truth's signed offset from the path at the last sample, m (positive = left).
        self.cross_track_m = 0.0
        self.metrics = MetricsAccumulator()

    def sample(
        self,
        x: float,
        y: float,
        heading_error: float,
        inertial_heading_error: float,
        progress_m: float,
    ) -> None:
        """One sample at the true position (x, y), with the two heading errors against the
        truth and the guidance's progress along the path (which counts the laps)."""
        path = self._path
        ref_x, ref_y, cross_track = self.reference.nearest(x, y)
        self.metrics.add(x - ref_x, y - ref_y, cross_track, heading_error, inertial_heading_error)
        self.ref_x, self.ref_y, self.cross_track_m = ref_x, ref_y, cross_track
        if path.closed:
            self.metrics.laps = int(progress_m // path.length)


class MeasuringInstrument:
    """The Table 3 metric as an instrument would measure it: an option of the metric, never part
        of the vehicle (nothing the twin does depends on it).

        The paper does not say how it measured the deviation; any floor marking or tracking system
        has an error of its own. Each sample of the true position is read as
        (x + e_x, y + e_y), e ~ N(0, σ²) per axis and sample, from the run's own ``instrument``
        stream, and the deviation is taken against the path point nearest to that reading
        (:class:`PathReference`). The mean |x − x_ref| then grows with σ, most where the true
        deviation is small: a 1 cm instrument alone reads a perfect straight run as √(2/π)·σ = 0.8 cm
    across it (the error along the path moves the reference point, not the deviation).
    """

    __slots__ = ("_draw", "_reference", "_sum_dx", "_sum_dy", "label", "samples", "sigma_m")

    def __init__(self, path: Path, sigma_m: float, seed: int, label: str = "") -> None:
        if not (math.isfinite(sigma_m) and sigma_m >= 0.0):
            raise ValueError("sigma_m must be finite and >= 0")
        self._reference = PathReference(path)
        self.sigma_m = sigma_m
        self.label = label or f"instrument σ = {100.0 * sigma_m:g} cm per axis"
        self._draw = NormalStream(spawn_generators(seed)["instrument"])
        self._sum_dx = 0.0
        self._sum_dy = 0.0
        self.samples = 0

    def sample(self, x: float, y: float) -> None:
        """Measure the true position (x, y) once."""
        sigma = self.sigma_m
        mx = x + sigma * self._draw.next()
        my = y + sigma * self._draw.next()
        ref_x, ref_y, _cross = self._reference.nearest(mx, my)
        self._sum_dx += abs(mx - ref_x)
        self._sum_dy += abs(my - ref_y)
        self.samples += 1

    @property
    def sums(self) -> tuple[float, float]:
        """Σ|x − x_ref| and Σ|y − y_ref| as measured so far, m."""
        return self._sum_dx, self._sum_dy

    @property
    def mean_abs_x_dev_m(self) -> float:
        return self._sum_dx / max(self.samples, 1)

    @property
    def mean_abs_y_dev_m(self) -> float:
        return self._sum_dy / max(self.samples, 1)
