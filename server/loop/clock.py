"""The loop's clock: where the simulated clock should be, and what the twin is short of it.

At a tick at wall time w the simulated clock should stand at

    k* = k_a + ⌊(w − w_a) · speed / dt⌋

base steps, from an anchor (w_a, k_a) set at the last resume, speed change or reset; the loop
advances the twins by the k* − k steps that are missing. Because the target comes from the
elapsed wall time and never from a sum of per-tick increments, rounding and late ticks do not
add up: the simulated clock tracks the wall clock without drift.

Slow machines. What the twin could not catch up in a tick is the lag, reported in /healthz. A
backlog of more than ``max_lag_s`` (wall) is given up rather than caught up later in a burst:
the anchor moves by the steps given up, and those are counted as slipped. The service then
runs at the speed the machine can give, and says so.

The clock also measures what the loop needs to slice its work: the wall time of one base step
(a moving average, refined as the loop runs) and the simulated rate over the last
:data:`RATE_WINDOW_S`. It keeps no time of its own: every wall time is handed in.

The step cost must recover from a stall. One advance that the OS paused for a second would
otherwise raise the estimate a thousandfold; the slices would shrink to one step, too short to
be timed, and the estimate would never come down again (the twin then ran at a third of its
speed for good). So short advances are timed together until they add up to
:data:`MIN_TIMED_STEPS`, and one sample may raise the estimate by at most
:data:`MAX_COST_RISE` (a real slow-down is still followed within a few samples).

A new run may step by another ``dt`` (a scenario's ``rates.base_dt_s``): :meth:`restart` takes
it, and the slipped time is kept in seconds, so it stays right across runs of either step.
"""

import math
from dataclasses import dataclass

#: A first guess of the wall time of one base step, refined as the loop runs.
INITIAL_STEP_COST_S = 20e-6
#: Window over which the simulated rate is measured for /healthz.
RATE_WINDOW_S = 1.0
#: Fewest steps timed together to refine the step cost (fewer are noise).
MIN_TIMED_STEPS = 10
#: Most one sample may multiply the step-cost estimate by (a stall is not the twin's cost).
MAX_COST_RISE = 4.0


@dataclass(slots=True)
class SimClock:
    """The simulated clock of one loop, in base steps of ``dt`` seconds."""

    dt: float
    step: int = 0
    anchor_wall: float = 0.0
    anchor_step: int = 0
    lag_steps: int = 0
    slipped_s: float = 0.0
    step_cost_s: float = INITIAL_STEP_COST_S
    sim_rate: float = 0.0
    _rate_wall: float = 0.0
    _rate_step: int = 0
    _timed_steps: int = 0
    _timed_s: float = 0.0

    @property
    def t_s(self) -> float:
        return self.step * self.dt

    @property
    def lag_s(self) -> float:
        return self.lag_steps * self.dt

    def reanchor(self, now: float) -> None:
        """Take the wall time ``now`` as the moment of the current step (resume, speed)."""
        self.anchor_wall = now
        self.anchor_step = self.step
        self.lag_steps = 0

    def restart(self, now: float, dt: float | None = None) -> None:
        """A new run: back to step 0 at ``now``, stepping by ``dt`` from now on if given."""
        if dt is not None:
            self.dt = dt
        self.step = 0
        self.reanchor(now)
        self._rate_wall, self._rate_step = now, 0
        self._timed_steps, self._timed_s = 0, 0.0

    def missing(self, now: float, speed: float) -> int:
        """Base steps the twin is short of the wall clock at ``now`` (≤ 0 when it is not)."""
        target = self.anchor_step + math.floor((now - self.anchor_wall) * speed / self.dt + 1e-6)
        return target - self.step

    def settle(self, missing: int, speed: float, max_lag_s: float) -> None:
        """What is still ``missing`` after a tick's catching up: keep at most ``max_lag_s`` of
        wall time as the lag, and give up (slip) the rest."""
        allowed = int(max_lag_s * speed / self.dt)
        if missing > allowed:
            slip = missing - allowed
            self.anchor_step -= slip
            self.slipped_s += slip * self.dt
            missing = allowed
        self.lag_steps = max(missing, 0)

    def advanced(self, steps: int, elapsed_s: float) -> None:
        """The twins advanced by ``steps`` in ``elapsed_s`` of wall time."""
        self.step += steps
        self._timed_steps += steps
        self._timed_s += elapsed_s
        if self._timed_steps >= MIN_TIMED_STEPS:
            sample = min(self._timed_s / self._timed_steps, MAX_COST_RISE * self.step_cost_s)
            self.step_cost_s = 0.8 * self.step_cost_s + 0.2 * sample
            self._timed_steps, self._timed_s = 0, 0.0

    def slice_steps(self, slice_s: float) -> int:
        """Steps that take about ``slice_s`` of wall time (at least one)."""
        return max(1, int(slice_s / self.step_cost_s))

    def measure_rate(self, now: float) -> None:
        span = now - self._rate_wall
        if span >= RATE_WINDOW_S:
            self.sim_rate = (self.step - self._rate_step) * self.dt / span
            self._rate_wall, self._rate_step = now, self.step
