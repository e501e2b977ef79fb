"""Whether the vehicle still has its guide line: ``locked``, ``degraded``, ``lost`` or ``off``.

Magnetic-spot AGV controllers report the guide as a state and act on its loss (stop with an
alarm, as a rule); the twin does the same from two signs:

- the map nails passed in a row without a fix (missed, clipped, gated, unmatched): ``degraded``
  from the first, ``lost`` at ``lost_after_missed``;
- the estimate's 1σ across its heading at the sensor bar, σ_c: ``degraded`` beyond
  ``degraded_sigma_fraction`` of the bar's calibrated range r (the next nail may well be read
  beyond it, coarsely), ``lost`` beyond ``lost_sigma_fraction`` of its capture range r_c (how
  far across the bar a nail is still detected at all: a nail further off goes by unseen).

A fresh fix window (the nail correction switched on mid-run, a search after a loss) is
``degraded`` until its first :data:`WINDOW_FIXES` fixes, and only nails missed end it as
``lost``: σ_c is then large on purpose. The first nail within the bar's reach fixes the position
across the path; the heading, as uncertain as the drive before the window left it, is fixed by
the chord to the next one. Until that second nail σ_c grows with the heading's σ (from a
conventional drive, degrees: a metre on, beyond the capture range) and says only that the nail
*may* go by unseen; whether it does is what the window waits to see, for that one nail: a map
nail passed without a fix after the window's first fix ends it as ``lost`` at once (the vehicle
is then off by at most the heading's error over one nail spacing). Where that error may well
carry the next nail beyond the bar's reach (on the switch, or after the first fix), the
window's response is ``standstill`` for a moment: the vehicle stops while the gyro's drift is
read at rest, which fixes most of the heading's error after a conventional drive
(``window_standstill_s``).

On entering ``lost`` the response is the configured one (``stop``, ``sweep`` or ``none`` for
``continue``); a fix that locks the line again ends it. Each change is recorded as a
:class:`~twin.snapshot.LineEvent`.
"""

from collections.abc import Callable

from twin.snapshot import LineEvent, LineStatus, Pose

LOCKED = "locked"
DEGRADED = "degraded"
LOST = "lost"
OFF = "off"

#: The fixes a fresh window waits for before σ_c is judged: the position, then the chord's
#: heading.
WINDOW_FIXES = 2

#: What the vehicle does about a lost line, by the configured ``on_lost``.
RESPONSES = {"stop": "stop", "sweep": "sweep", "continue": "none"}
#: The response of a fix window whose first fix left the heading uncertain: the vehicle stops
#: while the gyro's drift is read at rest (:class:`twin.nail_navigation.NailNavigation`).
STANDSTILL = "standstill"


class LineWatch:
    """The line state, updated at the guidance rate and at every nail."""

    __slots__ = (
        "_degraded_sigma",
        "_events",
        "_lost_after",
        "_lost_response",
        "_lost_sigma",
        "_window_fixes_left",
        "cross_sigma_m",
        "missed_in_row",
        "response",
        "since_t_s",
        "state",
    )

    def __init__(
        self,
        reach_m: float,
        capture_m: float,
        degraded_sigma_fraction: float,
        lost_sigma_fraction: float,
        lost_after_missed: int,
        on_lost: str,
        enabled: bool,
    ) -> None:
        self._degraded_sigma = degraded_sigma_fraction * reach_m
        self._lost_sigma = lost_sigma_fraction * capture_m
        self._lost_after = lost_after_missed
        self._lost_response = RESPONSES[on_lost]
        self._events: list[LineEvent] = []
        self.state = LOCKED if enabled else OFF
        self.missed_in_row = 0
        self.cross_sigma_m = 0.0
        self.since_t_s = 0.0
        self.response = "none"
        self._window_fixes_left = 0

    @property
    def window_open(self) -> bool:
        """A fresh fix window waits for its fixes."""
        return self._window_fixes_left > 0

    @property
    def lost_by_sigma_m(self) -> float:
        """σ_c beyond which the line is lost, m."""
        return self._lost_sigma

    @property
    def degraded_by_sigma_m(self) -> float:
        """σ_c beyond which the line is degraded, m."""
        return self._degraded_sigma

    def status(self) -> LineStatus:
        return LineStatus(
            state=self.state,
            missed_in_row=self.missed_in_row,
            cross_sigma_m=self.cross_sigma_m,
            since_t_s=self.since_t_s,
            response=self.response,
            window_open=self.window_open,
        )

    def take_events(self) -> tuple[LineEvent, ...]:
        events = tuple(self._events)
        self._events.clear()
        return events

    def switch_off(self, t: float, estimate: Pose) -> None:
        """The nail correction is off: no line to keep."""
        self.missed_in_row = 0
        self._window_fixes_left = 0
        self.response = "none"
        self._enter(OFF, t, "nail correction off", estimate)

    def open_window(self, t: float, estimate: Pose, reason: str) -> None:
        """A fresh fix window: ``degraded`` until its first :data:`WINDOW_FIXES` fixes."""
        self.missed_in_row = 0
        self._window_fixes_left = WINDOW_FIXES
        self._enter(DEGRADED, t, reason, estimate)

    def fixed(self, t: float, estimate: Pose) -> None:
        """A fix was applied."""
        self.missed_in_row = 0
        if self.window_open:
            self._window_fixes_left -= 1
        self.response = "none"
        self.judge(t, estimate, "nail fix applied")

    def passed_without_fix(self, t: float, estimate: Pose, why: str) -> None:
        """A map nail went by without a fix (``why``: missed, clipped, gated, unmatched)."""
        self.missed_in_row += 1
        self.judge(t, estimate, f"nail {why} ({self.missed_in_row} in a row)")

    def give_up(self, t: float, estimate: Pose, reason: str) -> None:
        """The search found no line: stop with the alarm raised."""
        self._window_fixes_left = 0
        self.response = "stop"
        self.missed_in_row = max(self.missed_in_row, self._lost_after)
        self._enter(LOST, t, reason, estimate)

    def judge(self, t: float, estimate: Pose | Callable[[], Pose], reason: str = "") -> None:
        """Work out the state from the misses and σ_c (set before); ``estimate`` is the
        estimate now, or what gives it (asked only when the state changes)."""
        if self.state == OFF:
            return
        sigma = self.cross_sigma_m
        # window_open, read once: this runs at every guidance step.
        window_open = self._window_fixes_left > 0
        if self.missed_in_row >= self._lost_after:
            state = LOST
            why = reason or f"{self.missed_in_row} nails in a row without a fix"
        elif window_open and self.missed_in_row and self._window_fixes_left < WINDOW_FIXES:
            # The chord had its chance: the nail after the window's first fix went by unread.
            state = LOST
            why = f"{reason or 'no fix'} at the nail after the fix window's first fix"
        elif window_open:
            state = DEGRADED
            why = reason or "fix window open"
        elif sigma > self._lost_sigma:
            state = LOST
            why = f"σ across the path {sigma * 1000:.1f} mm beyond {self._lost_sigma * 1000:.1f} mm"
        elif self.missed_in_row > 0 or sigma > self._degraded_sigma:
            state = DEGRADED
            why = reason or (
                f"σ across the path {sigma * 1000:.1f} mm beyond "
                f"{self._degraded_sigma * 1000:.1f} mm"
            )
        else:
            state = LOCKED
            why = reason or "σ across the path back within the bar's reach"
        if state == LOST:
            self._window_fixes_left = 0  # a window that ends as lost is over
        if state == LOST and self.state != LOST:
            self.response = self._lost_response
        elif state != LOST and self.response not in ("sweep", STANDSTILL):
            self.response = "none"
        if state != self.state:
            self._enter(state, t, why, estimate)

    def _enter(
        self, state: str, t: float, reason: str, estimate: Pose | Callable[[], Pose]
    ) -> None:
        if state == self.state:
            return
        self._events.append(
            LineEvent(
                t_s=t,
                state=state,
                previous=self.state,
                reason=reason,
                missed_in_row=self.missed_in_row,
                cross_sigma_m=self.cross_sigma_m,
                estimate=estimate if isinstance(estimate, Pose) else estimate(),
            )
        )
        self.state = state
        self.since_t_s = t
