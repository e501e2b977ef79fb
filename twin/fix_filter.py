"""How far the navigation estimate may be off between nail fixes: an error-state Kalman filter.

The estimate itself (position, heading, the gyro errors learnt) lives elsewhere; this filter
keeps the covariance P of its errors, x = [e_x, e_y, φ, β, s]: the truth's position beyond the
estimate's (m, floor frame), the true heading less the heading in use (rad), the gyro's drift
rate not yet removed (rad/s) and its scale-factor error not yet removed. The mean of x is zero
after every fix, because each fix is applied to the estimate at once.

**Propagation.** Over a navigation step the estimate travels d along its heading ψ̂ (unit
vectors t = (cos ψ̂, sin ψ̂) and, to its left, n = (−sin ψ̂, cos ψ̂)) in a time T while the gyro
turns Δψ_g. The truth travels along ψ̂ + φ, and the heading in use integrates the gyro, whose
unremoved drift and scale-factor error turn it away from the truth:

    e += d·φ·n,        φ += −β·T − s·Δψ_g,        β, s constant        x = F·x
    P = F·P·Fᵀ + Q,    Q = q_t·|d|·t·tᵀ + q_n·|d|·n·nᵀ + diag(0, 0, q_φ·T, q_β·T, 0)

q_t and q_n are the odometry's variance per metre along and across the heading (slip, and the
unequal wheels an along-track error turns into at a pivot), q_φ the heading's own wander per
second, q_β the bias's. Steps are accumulated and applied together (:meth:`flush`): a few
steps' second-order terms (d·T·β) are far below the noise.

**A reading across the heading** (a nail under the sensor bar, a distance a ahead of the axle):
the bar's centre lies across the heading by z = n·e + a·φ beyond where the estimate puts it,
measured with variance R. For one scalar measurement z = H·x + ε:

    S = H·P·Hᵀ + R,          y = z (the innovation: x's mean is zero),     d² = y²/S
    K = P·Hᵀ/S,   with the rows of the states not to correct set to zero (a "consider" update)
    x̂ = K·y  (the correction to apply),    P = (I − K·H)·P·(I − K·H)ᵀ + K·R·Kᵀ

Joseph's form of the covariance update holds for any gain, the zeroed rows included.

**The gate, and a drift that changed.** A reading with d above the gate may be weighed once
more (when the caller asks: the nail correction does after a gated reading, even one within the
gate) against a second
hypothesis: that the gyro's drift changed at the last fix by as much as
``drift_change_sigma`` (a bias step the slow random walk of q_β cannot follow: a gyro warming,
or a fault). Its effect now is g·δβ, with the sensitivity g = ∂x/∂β since the last fix carried
along (g_e += d·g_φ·n, g_φ −= T, g_β = 1), so that hypothesis has P' = P + σ_δβ²·g·gᵀ. If the
innovation is likelier under P' (y²/S' + ln S' < y²/S + ln S) and within the gate there, the
reading is applied with P' (the drift is then learnt from it). A reading beyond the gate is
not applied, and P is widened by α = (y²/g² − R)/(H·P·Hᵀ) (α ≥ 1), so that a reading as far off
would lie on the gate: one outlier changes nothing but the weight of the next reading.
"""

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from twin import kernels
from twin.records import slot_init

FloatArray = npt.NDArray[np.float64]

#: Indices of the error state.
EX, EY, HEADING, BIAS, SCALE = range(5)
STATES = 5
#: The largest widening of P by one gated reading.
MAX_INFLATION = 1e4


@slot_init
@dataclass(frozen=True, slots=True)
class FixUpdate:
    """The outcome of one measurement: its innovation, its σ, the Mahalanobis distance, whether
    it was applied, and the correction of each state (zeros when gated)."""

    innovation: float
    sigma: float
    distance: float
    applied: bool
    correction: tuple[float, float, float, float, float]


class FixFilter:
    """The covariance P of the estimate's errors, propagated step by step and updated at fixes.

    Args:
        sigmas: the initial 1σ of e_x, e_y, φ, β and s.
        q_along_m2_per_m, q_across_m2_per_m: odometry variance per metre along and across the
            heading.
        q_heading_rad2_per_s: variance of the heading's wander per second.
        q_bias_rad2_per_s3: variance of the bias's random walk per second, (rad/s)²/s.
    """

    __slots__ = ("P", "_q", "_steps")

    def __init__(
        self,
        sigmas: tuple[float, float, float, float, float],
        q_along_m2_per_m: float,
        q_across_m2_per_m: float,
        q_heading_rad2_per_s: float,
        q_bias_rad2_per_s3: float,
    ) -> None:
        self.P: FloatArray = np.diag(np.square(np.asarray(sigmas, dtype=float)))
        # The constants and the steps accumulated, as the compiled steps take them
        # (laid out in twin.kernels).
        self._q: FloatArray = np.zeros(kernels.FIX_PARAMS)
        self._q[kernels.FIX_Q_ALONG] = q_along_m2_per_m
        self._q[kernels.FIX_Q_ACROSS] = q_across_m2_per_m
        self._q[kernels.FIX_Q_HEADING] = q_heading_rad2_per_s
        self._q[kernels.FIX_Q_BIAS] = q_bias_rad2_per_s3
        self._steps: FloatArray = np.zeros(kernels.FIX_STEPS)
        # Nothing to apply yet: this loads the compiled flush and variance (from numba's cache,
        # or compiles them) with the filter, not at the first fix in the middle of a run.
        self.flush()
        self.across_variance(0.0, 0.0)

    def mark_fix(self) -> None:
        """A fix was applied: a drift change is counted from here."""
        self._steps[kernels.FIX_G_EX : kernels.FIX_G_HEADING + 1] = 0.0

    def step(self, distance_m: float, dt_s: float, gyro_turn_rad: float, yaw_rad: float) -> None:
        """One navigation step of the estimate (accumulated until :meth:`flush`,
        :func:`twin.kernels.fix_step`)."""
        kernels.fix_step(self._steps, self._q, distance_m, dt_s, gyro_turn_rad, yaw_rad)

    def flush(self) -> None:
        """Apply the steps accumulated since the last flush: P = F·P·Fᵀ + Q
        (:func:`twin.kernels.fix_flush`)."""
        kernels.fix_flush(self.P, self._steps, self._q)

    def across_variance(self, yaw_rad: float, lever_m: float) -> float:
        """Variance of a point ``lever_m`` ahead of the axle, across the heading ``yaw_rad``,
        m² (the sensor bar's, with the bar's offset as the lever)."""
        return kernels.fix_across_variance(self.P, self._steps, self._q, yaw_rad, lever_m)

    def arrays(self) -> tuple[FloatArray, FloatArray]:
        """The steps accumulated since the last flush and the constants, as the compiled
        functions take them beside P (:func:`twin.kernels.fix_across_variance`): the filter's
        for its lifetime, changed in place. P is replaced at a fix: take it anew, :attr:`P`,
        for every call."""
        return self._steps, self._q

    @staticmethod
    def across_row(yaw_rad: float, lever_m: float) -> FloatArray:
        """H of a reading across the heading ``yaw_rad`` at ``lever_m`` ahead of the axle."""
        return _across_row(np.zeros(STATES), yaw_rad, lever_m)

    def update(
        self,
        h: FloatArray,
        innovation: float,
        variance: float,
        gate_sigmas: float,
        gains: FloatArray,
        drift_change_sigma: float = 0.0,
        drift_change_suspected: bool = False,
    ) -> FixUpdate:
        """One scalar measurement with row ``h``, innovation y and variance R, gated at
        ``gate_sigmas``; ``gains`` scales each state's row of K (0: the state is only
        considered, 1: corrected by the Kalman gain). With ``drift_change_sigma``, a reading
        beyond the gate (or any, if a change is ``drift_change_suspected``) is also weighed
        under a drift changed by that much since the last fix."""
        self.flush()
        P = self.P
        ph = P @ h
        predicted = float(h @ ph)
        S = predicted + variance
        sigma = math.sqrt(S)
        distance = abs(innovation) / sigma
        if drift_change_sigma > 0.0 and (distance > gate_sigmas or drift_change_suspected):
            steps = self._steps
            g = np.array(
                [
                    steps[kernels.FIX_G_EX],
                    steps[kernels.FIX_G_EY],
                    steps[kernels.FIX_G_HEADING],
                    1.0,
                    0.0,
                ]
            )
            widened = P + drift_change_sigma**2 * np.outer(g, g)
            ph_wide = widened @ h
            S_wide = float(h @ ph_wide) + variance
            y2 = innovation * innovation
            # The likelier of the two hypotheses: −2·ln p = y²/S + ln S (+ const).
            if y2 <= gate_sigmas * gate_sigmas * S_wide and y2 / S_wide + math.log(
                S_wide
            ) < y2 / S + math.log(S):
                P, ph, S = widened, ph_wide, S_wide
                predicted = S - variance
                sigma = math.sqrt(S)
                distance = abs(innovation) / sigma
        if distance > gate_sigmas:
            if predicted > 0.0:
                alpha = (
                    innovation * innovation / (gate_sigmas * gate_sigmas) - variance
                ) / predicted
                self.P = P * min(max(alpha, 1.0), MAX_INFLATION)
            return FixUpdate(innovation, sigma, distance, False, (0.0, 0.0, 0.0, 0.0, 0.0))
        K = gains * ph / S
        A = np.eye(STATES) - np.outer(K, h)
        P = A @ P @ A.T + variance * np.outer(K, K)
        self.P = 0.5 * (P + P.T)
        dx = K * innovation
        correction = (float(dx[0]), float(dx[1]), float(dx[2]), float(dx[3]), float(dx[4]))
        return FixUpdate(innovation, sigma, distance, True, correction)

    def widen_across(self, yaw_rad: float, lever_m: float, sigma_m: float) -> None:
        """Widen P so that the point ``lever_m`` ahead is known across the heading to no better
        than ``sigma_m`` (a fix window opened on a line that may be lost)."""
        self.flush()
        current = self.across_variance(yaw_rad, lever_m)
        target = sigma_m * sigma_m
        if current < target:
            if current > 0.0:
                self.P = self.P * min(target / current, MAX_INFLATION)
            else:
                n = self.across_row(yaw_rad, 0.0)[:2]
                self.P[:2, :2] += target * np.outer(n, n)

    def forget_gyro_errors(self, bias_sigma: float, scale_sigma: float) -> None:
        """The gyro's drift and scale factor are unknown again (what was learnt is dropped):
        their variances go back to the prior, uncorrelated with the rest."""
        self.flush()
        P = self.P
        for index, sigma in ((BIAS, bias_sigma), (SCALE, scale_sigma)):
            P[index, :] = 0.0
            P[:, index] = 0.0
            P[index, index] = sigma * sigma

    def sigma(self, index: int) -> float:
        """1σ of one state now (after the steps so far)."""
        self.flush()
        return math.sqrt(max(float(self.P[index, index]), 0.0))


def _across_row(h: FloatArray, yaw_rad: float, lever_m: float) -> FloatArray:
    """``h`` (zeros beyond the heading's entry) made H of a reading across the heading
    ``yaw_rad`` at ``lever_m`` ahead of the axle: [−sin ψ, cos ψ, a, 0, 0]."""
    h[EX] = -math.sin(yaw_rad)
    h[EY] = math.cos(yaw_rad)
    h[HEADING] = lever_m
    return h
