"""The running figures of a run: the paper's Table 3 metric and a few more.

The paper reports the "mean x and y deviation" from the planned path without defining it; the twin
uses the mean over samples of |x_true − x_ref| and |y_true − y_ref|, where (x_ref, y_ref) is the
point of the planned path nearest to the true position (PAPER.md). Samples are taken at the
guidance rate while the vehicle is on its way (not after it has finished an open path).

The nearest point is searched in a window around the previous one (:class:`PathTracking`), so
that where two legs of the path come close the truth stays on the leg it is driving.

:class:`MeasuringInstrument` is the same metric as read through a measuring instrument with an
error of its own: a labelled option of the metric, for comparing with a measured table.
"""

import math
from dataclasses import dataclass

from twin.frames import wrap_angle
from twin.noise import NormalStream, spawn_generators
from twin.paths import Path

#: How far the progress along the path may move between two metric samples when the nearest
#: point to the truth is searched (a window around the last one keeps laps apart).
TRUTH_SEARCH_WINDOW_M = 0.5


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
    """Sums that give the running figures."""

    __slots__ = (
        "_sum_dx",
        "_sum_dy",
        "_sum_h2",
        "_sum_i2",
        "laps",
        "max_cross_track",
        "max_heading_error",
        "samples",
    )

    def __init__(self) -> None:
        self._sum_dx = 0.0
        self._sum_dy = 0.0
        self._sum_h2 = 0.0
        self._sum_i2 = 0.0
        self.samples = 0
        self.max_cross_track = 0.0
        self.max_heading_error = 0.0
        self.laps = 0

    def add(
        self,
        dx: float,
        dy: float,
        cross_track: float,
        heading_error: float,
        inertial_heading_error: float,
    ) -> None:
        """One sample: deviations from the nearest path point, and the two heading errors."""
        self._sum_dx += abs(dx)
        self._sum_dy += abs(dy)
        heading_error = wrap_angle(heading_error)
        inertial_heading_error = wrap_angle(inertial_heading_error)
        self._sum_h2 += heading_error * heading_error
        self._sum_i2 += inertial_heading_error * inertial_heading_error
        self.samples += 1
        self.max_cross_track = max(self.max_cross_track, abs(cross_track))
        self.max_heading_error = max(self.max_heading_error, abs(heading_error))

    def snapshot(self, distance_m: float) -> Metrics:
        """The figures so far."""
        n = max(self.samples, 1)
        return Metrics(
            samples=self.samples,
            mean_abs_x_dev_m=self._sum_dx / n,
            mean_abs_y_dev_m=self._sum_dy / n,
            heading_rms_error_rad=math.sqrt(self._sum_h2 / n),
            inertial_heading_rms_error_rad=math.sqrt(self._sum_i2 / n),
            max_cross_track_m=self.max_cross_track,
            max_heading_error_rad=self.max_heading_error,
            laps=self.laps,
            distance_m=distance_m,
        )


class PathTracking:
    """The true position against the planned path: the reference point, the cross-track offset
    and the running figures, sampled at the guidance rate."""

    __slots__ = ("_path", "_s", "cross_track_m", "metrics", "ref_x", "ref_y")

    def __init__(self, path: Path, x: float, y: float) -> None:
        self._path = path
        self._s = 0.0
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
        near = path.nearest(x, y, hint_s=self._s, window_m=TRUTH_SEARCH_WINDOW_M)
        self._s = near.s
        self.ref_x, self.ref_y, self.cross_track_m = near.x, near.y, near.cross_track_m
        self.metrics.add(
            x - near.x, y - near.y, near.cross_track_m, heading_error, inertial_heading_error
        )
        if path.closed:
            self.metrics.laps = int(progress_m // path.length)


class MeasuringInstrument:
    """The Table 3 metric as an instrument would measure it: an option of the metric, never part
        of the vehicle (nothing the twin does depends on it).

        The paper does not say how it measured the deviation; any floor marking or tracking system
        has an error of its own. Each sample of the true position is read as
        (x + e_x, y + e_y), e ~ N(0, σ²) per axis and sample, from the run's own ``instrument``
        stream, and the deviation is taken against the path point nearest to that reading (searched
        as :class:`PathTracking` does). The mean |x − x_ref| then grows with σ, most where the true
        deviation is small: a 1 cm instrument alone reads a perfect straight run as √(2/π)·σ = 0.8 cm
    across it (the error along the path moves the reference point, not the deviation).
    """

    __slots__ = ("_draw", "_path", "_s", "_sum_dx", "_sum_dy", "label", "samples", "sigma_m")

    def __init__(self, path: Path, sigma_m: float, seed: int, label: str = "") -> None:
        if not (math.isfinite(sigma_m) and sigma_m >= 0.0):
            raise ValueError("sigma_m must be finite and >= 0")
        self._path = path
        self.sigma_m = sigma_m
        self.label = label or f"instrument σ = {100.0 * sigma_m:g} cm per axis"
        self._draw = NormalStream(spawn_generators(seed)["instrument"])
        self._s = 0.0
        self._sum_dx = 0.0
        self._sum_dy = 0.0
        self.samples = 0

    def sample(self, x: float, y: float) -> None:
        """Measure the true position (x, y) once."""
        sigma = self.sigma_m
        mx = x + sigma * self._draw.next()
        my = y + sigma * self._draw.next()
        near = self._path.nearest(mx, my, hint_s=self._s, window_m=TRUTH_SEARCH_WINDOW_M)
        self._s = near.s
        self._sum_dx += abs(mx - near.x)
        self._sum_dy += abs(my - near.y)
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
