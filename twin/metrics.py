"""The running figures of a run: the paper's Table 3 metric and a few more.

The paper reports the "mean x and y deviation" from the planned path without defining it; the twin
uses the mean over samples of |x_true − x_ref| and |y_true − y_ref|, where (x_ref, y_ref) is the
point of the planned path nearest to the true position (PAPER.md). Samples are taken at the
guidance rate while the vehicle is on its way (not after it has finished an open path).
"""

import math
from dataclasses import dataclass

from twin.frames import wrap_angle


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
