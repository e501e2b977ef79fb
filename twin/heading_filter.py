"""The paper's heading Kalman filter (eqs. 2–9), on filterpy's ``KalmanFilter``.

State X = [ψ, β]ᵀ: ψ the heading (yaw, counter-clockwise from +x, unwrapped) predicted from the
differential-drive odometry, β the inertial unit's accumulated drift. The paper's matrices:

    X_k = A·X_{k−1} + B·U_{k−1}                 (2)
    A = [[1, 0], [0, 1]]                        (3)
    B = [[T, 0], [0, 0]]                        (4)
    U_{k−1} = [(R/D)(ω_R − ω_L), 0]ᵀ            (5)   (yaw convention: Δψ = −Δθ, see frames.py)
    P_k = A·P_{k−1}·Aᵀ + Q                      (6)
    K_k = P_k·Hᵀ·(H·P_k·Hᵀ + R)⁻¹               (7)
    X_k = X_k + K_k·(Z_k − H·X_k)               (8)   Z_k = the inertial unit's angle
    P = (I − K·H)·P                             (9)

The paper leaves the second state unused (its B and U zero it, and its H reads only ψ). With
``drift_state`` on, the twin uses it for the inertial unit's accumulated drift, H = [1, 1]: the
gyro's angle is read as heading plus drift. Alone that changes nothing that can be observed (only
the sum is measured), but a heading fix from the magnetic nails (``reset_heading``) then
separates the two, and the drift is removed from every later gyro reading. With
``drift_state`` off, H = [1, 0] is the paper's filter exactly.

Q and R are per filter step. The paper gives no values; the defaults (the ``extended``
profile's) and why are in the configuration's descriptions.

**Q and R from the sensors' specifications** (the ``paper`` profile, :func:`paper_noise`). The
paper's filter integrates the odometry (the state) and reads the inertial unit's angle (the
observation); neither is white noise, so both are put in terms of the error each accumulates
over a horizon τ, and the filter is set to hand over from one to the other where they are equal.

- *Q, the odometric heading increment over one step T* (at cruise speed v): each wheel's count
  is the floor of its angle, so its travel over a step is off by the difference of two
  quantisation errors, uniform over one count q = 2πr/N: variance q²/6; the wheels slip with a
  variance σ_s² per metre rolled, σ_s²·v·T over the step; Δψ = (ΔL_R − ΔL_L)/D, so

      Q = 2·(q²/6 + σ_s²·v·T)/D².

  With N = 1920, r = 50 mm (q = 0.164 mm), σ_s² = 2e-6 m²/m, v = 0.5 m/s, T = 10 ms,
  D = 0.30 m: Q = 9.9e-8 + 2.2e-7 = 3.2e-7 rad². Over τ the odometric heading wanders by
  σ_o²(τ) = Q·τ/T.
- *The inertial unit's angle over τ*: its white rate noise integrates to the angle random walk,
  ARW²·τ (ARW = the noise density, 0.005 °/s/√Hz ≡ 0.3 °/√h), and its residual bias b (the
  turn-on bias left after calibration, 1σ, with the bias instability beside it) to b·τ:
  σ_g²(τ) = ARW²·τ + b²·τ².
- *The crossover*: the gyro is the better source over short horizons (its white noise is far
  below the odometry's), the odometry over long ones (no bias); they are equal at
  τ_c = (Q/T − ARW²)/b². With b = 0.3 °/s, τ_c = 1.17 s.
- *R*: with a random-walk state and a white observation, the steady-state gain is
  K ≈ √(Q/R) for Q ≪ R: the filter is a first-order low-pass on the gyro's angle (and a
  high-pass on the odometry's) with time constant T/K = T·√(R/Q). Setting it to τ_c gives

      R = Q·(τ_c/T)²,

  4.4e-3 rad² (3.8°)² with the numbers above. Nothing of Table 3 enters; the filter still
  follows the gyro's angle at horizons beyond τ_c, as eqs. 2–9 must (their state has no bias):
  that is the paper's method, not a tuning choice.
"""

import math
from dataclasses import dataclass

import numpy as np
from filterpy.kalman import KalmanFilter
from pydantic import Field

from twin.frames import wrap_angle
from twin.frozen import FrozenModel
from twin.sensors import DEG, EncoderConfig, GyroConfig
from twin.snapshot import FilterState
from twin.vehicle import VehicleConfig

#: The largest measurement noise a configuration takes, rad².
R_MAX_RAD2 = 1.0


class HeadingFilterConfig(FrozenModel):
    """Noise model of the heading filter."""

    drift_state: bool = Field(
        True,
        description=(
            "Use the paper's unused second state for the inertial unit's drift (H = [1, 1]); off "
            "is the paper's filter as printed (H = [1, 0])."
        ),
    )
    q_heading_rad2: float = Field(
        2e-7,
        ge=0.0,
        le=1.0,
        description=(
            "Process noise of the odometric heading per step, rad². Wheel slip of 2e-6 m² per metre "
            "per wheel over a 5 mm step (10 ms at 0.5 m/s) on a 0.30 m track gives "
            "2·2e-6·0.005/0.3² ≈ 2.2e-7."
        ),
    )
    q_drift_rad2: float = Field(
        3e-9,
        ge=0.0,
        le=1.0,
        description=(
            "Process noise of the inertial unit's drift per step, rad²: a 0.3 °/s bias moves the "
            "drift by 5.2e-5 rad in 10 ms, so (5.2e-5)² ≈ 3e-9."
        ),
    )
    r_gyro_angle_rad2: float = Field(
        1e-6,
        gt=0.0,
        le=R_MAX_RAD2,
        description="Measurement noise of the inertial unit's angle, rad² (≈ (0.06°)²).",
    )
    r_nail_heading_rad2: float = Field(
        4e-6,
        gt=0.0,
        le=1.0,
        description=(
            "Measurement noise of a heading fix from two consecutive nails, rad²: σ_d = 1 mm at "
            "each of two nails 1 m apart gives σ ≈ 1.4 mrad (PARAMETERS.md)."
        ),
    )
    p0_heading_rad2: float = Field(1e-6, gt=0.0, le=10.0, description="Initial heading variance.")
    p0_drift_rad2: float = Field(1e-8, gt=0.0, le=10.0, description="Initial drift variance.")


class HeadingFilter:
    """The heading filter of the improved mode."""

    def __init__(self, config: HeadingFilterConfig, step_s: float, initial_yaw_rad: float) -> None:
        kf = KalmanFilter(dim_x=2, dim_z=1, dim_u=2)
        kf.x = np.array([[initial_yaw_rad], [0.0]])
        kf.F = np.eye(2)  # A, eq. 3
        # eq. 4; the drift state, when used, integrates the learnt drift rate
        kf.B = np.array([[step_s, 0.0], [0.0, step_s if config.drift_state else 0.0]])
        kf.H = np.array([[1.0, 1.0 if config.drift_state else 0.0]])
        kf.P = np.diag([config.p0_heading_rad2, config.p0_drift_rad2])
        kf.Q = np.diag([config.q_heading_rad2, config.q_drift_rad2])
        kf.R = np.array([[config.r_gyro_angle_rad2]])
        # S = H·P·Hᵀ + R is 1×1: its inverse is its reciprocal, as LAPACK's solve gives it
        # (bit for bit), without a general inverse at every step (and, as a ufunc, without a
        # Python call).
        kf.inv = np.reciprocal
        self.kf = kf
        self._H = kf.H
        self._u = np.zeros((2, 1))
        # The input U as a flat view, and the filter's two steps, looked up once: they run at
        # every navigation step.
        self._u_flat = self._u.reshape(2)
        self._kf_predict = kf.predict
        self._kf_update = kf.update
        self._heading_r = np.array([[config.r_nail_heading_rad2]])
        # Before the first update the innovation is 0 and its variance R.
        kf.S = kf.R.copy()

    def predict(self, odometry_yaw_rate_rad_s: float, drift_rate_rad_s: float = 0.0) -> None:
        """Eqs. 2 and 6 with U = [(R/D)(ω_R − ω_L), β̇]ᵀ.

        The first input is the encoders' yaw rate, as in the paper. The second is the drift rate
        learnt at the nails (zero until then); it only acts with ``drift_state`` on, where B
        carries it into β (with the paper's B = [[T, 0], [0, 0]] it is dropped).
        """
        u = self._u_flat
        u[0] = odometry_yaw_rate_rad_s
        u[1] = drift_rate_rad_s
        self._kf_predict(self._u)

    def update_gyro(self, gyro_angle_rad: float) -> None:
        """Eqs. 7–9 with Z = the inertial unit's angle."""
        # Z is one number (dim_z = 1): given H, filterpy takes it as is, with no reshaping.
        self._kf_update(gyro_angle_rad, H=self._H)

    @property
    def last_innovation_rad(self) -> float:
        """The innovation of the last update, Z − H·X⁻, rad."""
        return float(self.kf.y[0, 0])

    @property
    def last_innovation_var_rad2(self) -> float:
        """Its variance S = H·P⁻·Hᵀ + R, rad²."""
        return float(self.kf.S[0, 0])

    def reset_heading(self, heading_rad: float) -> None:
        """Set the heading to a fix, and move the difference into the drift state.

        The gyro's angle reads ψ + β; moving the correction from ψ into β keeps that reading
        consistent with the new heading, so the next gyro update does not pull the heading back
        towards the drifted angle: the accumulated drift is removed. P[0, 0] becomes the fix's
        variance. Used instead of a Kalman update with the fix (Z = ψ, H = [1, 0]) because the
        filter's white-noise model of the gyro angle understates a bias ramp, so its own P would
        give a fix too little weight.
        """
        x = self.kf.x
        delta = heading_rad - float(x[0, 0])
        x[0, 0] = heading_rad
        if self.kf.H[0, 1] != 0.0:
            x[1, 0] -= delta
        self.kf.P[0, 0] = self._heading_r[0, 0]
        self.kf.P[0, 1] = 0.0
        self.kf.P[1, 0] = 0.0

    @property
    def heading_rad(self) -> float:
        """The filtered heading ψ, unwrapped."""
        return self.kf.x.item(0)

    @property
    def drift_rad(self) -> float:
        """The estimated drift β of the inertial unit's angle."""
        return float(self.kf.x[1, 0])

    @property
    def heading_variance_rad2(self) -> float:
        """P[0, 0]."""
        return float(self.kf.P[0, 0])

    @property
    def covariance(self) -> tuple[float, float, float]:
        """P[0, 0], P[0, 1], P[1, 1]."""
        P = self.kf.P
        return float(P[0, 0]), float(P[0, 1]), float(P[1, 1])

    def diagnostics(self) -> FilterState:
        """The state, the last innovation and the covariance, as the snapshot shows them."""
        kf = self.kf
        heading, drift = kf.x.ravel().tolist()
        p00, p01, _p10, p11 = kf.P.ravel().tolist()
        return FilterState(
            heading_rad=wrap_angle(heading),
            drift_rad=drift,
            innovation_rad=self.last_innovation_rad,
            innovation_variance_rad2=self.last_innovation_var_rad2,
            p_heading_rad2=p00,
            p_cross_rad2=p01,
            p_drift_rad2=p11,
        )


@dataclass(frozen=True, slots=True)
class PaperNoise:
    """Q and R of eqs. 6–7 derived from the sensors' specifications (:func:`paper_noise`), with
    the terms they are made of."""

    q_heading_rad2: float
    r_gyro_angle_rad2: float
    q_quantisation_rad2: float
    q_slip_rad2: float
    angle_random_walk_rad2_per_s: float
    residual_bias_rad_s: float
    crossover_s: float


def paper_noise(
    vehicle: VehicleConfig,
    encoder: EncoderConfig,
    gyro: GyroConfig,
    step_s: float,
    speed_m_s: float,
) -> PaperNoise:
    """Q and R for the paper's filter from the encoders, the wheels' slip and the gyro (see the
    module's docstring for the derivation); ``step_s`` is the filter's step T, ``speed_m_s``
    the cruise speed v."""
    if not (step_s > 0.0 and speed_m_s > 0.0):
        raise ValueError("step_s and speed_m_s must be > 0")
    track = vehicle.track_width_m
    count_m = 2.0 * math.pi * vehicle.wheel_radius_m / encoder.counts_per_wheel_rev
    q_quantisation = 2.0 * (count_m * count_m / 6.0) / (track * track)
    q_slip = 2.0 * vehicle.slip_variance_m2_per_m * speed_m_s * step_s / (track * track)
    q = q_quantisation + q_slip
    arw2 = (gyro.noise_density_dps_rt_hz * DEG) ** 2
    bias = math.hypot(gyro.turn_on_bias_sigma_dps * DEG, gyro.bias_instability_dph * DEG / 3600.0)
    if bias > 0.0 and q / step_s > arw2:
        crossover = max((q / step_s - arw2) / (bias * bias), step_s)
    else:
        # No bias, or odometry noisier than the gyro at every horizon: trust the gyro wholly.
        crossover = step_s if bias > 0.0 else math.inf
    r = q * (crossover / step_s) ** 2 if math.isfinite(crossover) else R_MAX_RAD2
    return PaperNoise(
        q_heading_rad2=q,
        r_gyro_angle_rad2=min(r, R_MAX_RAD2),
        q_quantisation_rad2=q_quantisation,
        q_slip_rad2=q_slip,
        angle_random_walk_rad2_per_s=arw2,
        residual_bias_rad_s=bias,
        crossover_s=crossover,
    )
