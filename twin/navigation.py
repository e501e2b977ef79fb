"""The navigation estimate: the pose the guidance steers by.

Its position is advanced by eqs. 13–14 (:func:`twin.frames.advance_along_heading`) with the
odometry's travel d and the heading held over the step; its heading is not the odometry's
(eq. 15) but the heading in use, which depends on the mode:

- with the heading filter, the filter's heading ψ (eqs. 2–9, :mod:`twin.heading_filter`);
- without it (the conventional system), the inertial unit's angle ψ0 + ∫ω_gyro, less the drift
  removed so far: the drift rate learnt at the nails, integrated, and the heading fixes taken.

The filter runs in every mode, so a mode change switches the source without a jump in the
filter's state. Switched off, the filter hands over to the inertial unit: its angle is taken
from the heading in use at the switch on, so that the conventional system drifts from there,
as a vehicle whose filter failed would, rather than jumping to the gyro's angle integrated
since the start. A heading fix from the nails goes to whichever source is in use.
"""

from twin.frames import advance_along_heading, wrap_angle
from twin.heading_filter import HeadingFilter
from twin.sensors import Gyro
from twin.snapshot import Pose


class NavigationEstimate:
    """The estimated pose (x, y in m, yaw in rad, unwrapped) and the heading in use."""

    __slots__ = (
        "_filter",
        "_filter_in_use",
        "_gyro",
        "_gyro_offset",
        "_step_s",
        "_yaw0",
        "x",
        "y",
        "yaw",
    )

    def __init__(
        self,
        heading_filter: HeadingFilter,
        gyro: Gyro,
        step_s: float,
        x: float,
        y: float,
        yaw: float,
    ) -> None:
        self._filter = heading_filter
        self._gyro = gyro
        self._step_s = step_s
        self._gyro_offset = 0.0
        self._filter_in_use = True
        self.x = x
        self.y = y
        self.yaw = yaw
        # The inertial unit's angle counts from the start heading.
        self._yaw0 = yaw

    @property
    def filter_in_use(self) -> bool:
        """Whether the heading in use is the filter's (else the inertial unit's angle, less the
        drift removed)."""
        return self._filter_in_use

    @filter_in_use.setter
    def filter_in_use(self, on: bool) -> None:
        if self._filter_in_use and not on:
            # The hand-over: the inertial source goes on from the heading in use.
            self._gyro_offset = self._yaw0 + self._gyro.angle_rad - self.yaw
        self._filter_in_use = on

    @property
    def inertial_yaw_rad(self) -> float:
        """The inertial unit's heading: the start heading plus the gyro's integrated angle."""
        return self._yaw0 + self._gyro.angle_rad

    def advance(self, distance_m: float, drift_rate_rad_s: float) -> None:
        """One navigation step: move by ``distance_m`` along the old heading, take the new one.

        ``drift_rate_rad_s`` is the gyro drift rate learnt so far; without the filter it is
        integrated and removed from the inertial unit's angle here (the filter takes it as its
        second input).
        """
        if self._filter_in_use:
            yaw_new = self._filter.heading_rad
        else:
            self._gyro_offset += drift_rate_rad_s * self._step_s
            yaw_new = self._yaw0 + self._gyro.angle_rad - self._gyro_offset
        self.x, self.y = advance_along_heading(self.x, self.y, self.yaw, distance_m)
        self.yaw = yaw_new

    def fix_heading(self, delta_rad: float) -> float:
        """Turn the heading in use by ``delta_rad``; return the change made to the estimate."""
        if self._filter_in_use:
            heading_filter = self._filter
            before = heading_filter.heading_rad
            heading_filter.reset_heading(before + delta_rad)
            self.yaw = heading_filter.heading_rad
            return self.yaw - before
        self._gyro_offset -= delta_rad
        self.yaw += delta_rad
        return delta_rad

    def pose(self) -> Pose:
        """The estimate as a pose, yaw wrapped."""
        return Pose(self.x, self.y, wrap_angle(self.yaw))
