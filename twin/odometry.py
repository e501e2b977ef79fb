"""Wheel odometry from the encoders' counts, and the dead reckoning on it alone.

At each navigation step the two encoders' counts since the last step give the wheels' travel
L = Δcount·2πR/N (nominal radius R, N counts per wheel revolution); the paper's eq. 1 turns them
into the midpoint's travel d and the heading change Δyaw (:func:`twin.frames.odometry_increments`),
and eqs. 13–15 (:func:`twin.frames.dead_reckoning_step`) integrate them into the dead-reckoned
pose: what the encoders alone would say, kept beside the navigation estimate. The odometer sums
|d|: the distance the navigation believes it has covered, which the nail correction measures its
chords by.
"""

import numpy as np

from twin import kernels


class WheelOdometry:
    """The encoders' odometry (eq. 1) and the pose dead-reckoned from it (eqs. 13–15), stepped by
    :func:`twin.kernels.odometry_step`."""

    __slots__ = ("_metres_per_count", "_s", "_track_m")

    def __init__(
        self, metres_per_count: float, track_m: float, x: float, y: float, yaw: float
    ) -> None:
        self._metres_per_count = metres_per_count
        self._track_m = track_m
        self._s = np.zeros(kernels.ODOMETRY_STATE)
        self._s[kernels.ODOMETRY_X] = x
        self._s[kernels.ODOMETRY_Y] = y
        self._s[kernels.ODOMETRY_YAW] = yaw

    def update(self, count_left: int, count_right: int) -> tuple[float, float]:
        """Take the encoders' counts now; the travel d and heading change Δyaw since the last."""
        return kernels.odometry_step(
            self._s, count_left, count_right, self._metres_per_count, self._track_m
        )

    @property
    def x(self) -> float:
        """The dead-reckoned position, m."""
        return self._s.item(kernels.ODOMETRY_X)

    @property
    def y(self) -> float:
        return self._s.item(kernels.ODOMETRY_Y)

    @property
    def yaw(self) -> float:
        """The dead-reckoned heading, unwrapped, rad."""
        return self._s.item(kernels.ODOMETRY_YAW)

    @property
    def odometer_m(self) -> float:
        """The distance covered, |d| summed, m."""
        return self._s.item(kernels.ODOMETRY_ODOMETER)
