"""Wheel odometry from the encoders' counts, and the dead reckoning on it alone.

At each navigation step the two encoders' counts since the last step give the wheels' travel
L = Δcount·2πR/N (nominal radius R, N counts per wheel revolution); the paper's eq. 1 turns them
into the midpoint's travel d and the heading change Δyaw (:func:`twin.frames.odometry_increments`),
and eqs. 13–15 (:func:`twin.frames.dead_reckoning_step`) integrate them into the dead-reckoned
pose: what the encoders alone would say, kept beside the navigation estimate. The odometer sums
|d|: the distance the navigation believes it has covered, which the nail correction measures its
chords by.
"""

from twin.frames import dead_reckoning_step, odometry_increments


class WheelOdometry:
    """The encoders' odometry (eq. 1) and the pose dead-reckoned from it (eqs. 13–15)."""

    __slots__ = (
        "_count_left",
        "_count_right",
        "_metres_per_count",
        "_track_m",
        "odometer_m",
        "x",
        "y",
        "yaw",
    )

    def __init__(
        self, metres_per_count: float, track_m: float, x: float, y: float, yaw: float
    ) -> None:
        self._metres_per_count = metres_per_count
        self._track_m = track_m
        self._count_left = 0
        self._count_right = 0
        self.x = x
        self.y = y
        self.yaw = yaw
        self.odometer_m = 0.0

    def update(self, count_left: int, count_right: int) -> tuple[float, float]:
        """Take the encoders' counts now; the travel d and heading change Δyaw since the last."""
        d_left = (count_left - self._count_left) * self._metres_per_count
        d_right = (count_right - self._count_right) * self._metres_per_count
        self._count_left = count_left
        self._count_right = count_right
        ds, dyaw = odometry_increments(d_left, d_right, self._track_m)
        self.x, self.y, self.yaw = dead_reckoning_step(self.x, self.y, self.yaw, ds, dyaw)
        self.odometer_m += abs(ds)
        return ds, dyaw
