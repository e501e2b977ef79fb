"""The true motion of the vehicle: differential-drive kinematics with systematic and random
odometry errors.

Each drive wheel rolls a ground distance ΔL = r_i·Δφ_i + ε_i, where r_i is that wheel's true
radius and ε_i the random slip. The vehicle moves (paper eq. 1 in the twin's frame,
:func:`twin.frames.odometry_increments`)

    Δs = (ΔL_R + ΔL_L)/2,    Δψ = (ΔL_R − ΔL_L)/D_true

and the pose advances along the mean heading of the step (exact for a constant-curvature step to
second order). The odometry of the navigation system assumes the nominal radius r and track D;
the truth differs from it by Borenstein's two systematic errors (UMBmark):

    E_d = D_R/D_L  →  r_L = 2r/(E_d + 1),  r_R = 2r·E_d/(E_d + 1)
    E_b            →  D_true = E_b·D

and by the non-systematic slip, a variance that grows with the distance each wheel rolls,
ε_i ~ N(0, σ²·|r_i·Δφ_i|).

E_d and E_b are a vehicle's, not a model's: with their σ above zero each seed draws its own
vehicle, E_d ~ N(E_d,0, σ_d²) and E_b ~ N(E_b,0, σ_b²), from its own stream (tyre diameter
tolerances and wear, and the width of the tyres' contact patches).
"""

import numpy as np
from pydantic import Field

from twin import kernels
from twin.frozen import FrozenModel
from twin.kernels import FloatArray
from twin.noise import NormalStream


class VehicleConfig(FrozenModel):
    """Geometry, mass and odometry errors of the AGV."""

    wheel_radius_m: float = Field(0.05, gt=0.0, le=1.0, description="Drive wheel radius (assumed).")
    track_width_m: float = Field(
        0.30, gt=0.0, le=5.0, description="Distance D between the drive wheels (assumed)."
    )
    mass_kg: float = Field(10.0, gt=0.0, le=5000.0, description="Vehicle mass (assumed).")
    wheel_diameter_ratio: float = Field(
        1.0,
        ge=0.9,
        le=1.1,
        description="E_d = D_R/D_L, the unequal wheel diameters (UMBmark), or its mean over "
        "vehicles when drawn per seed (wheel_diameter_ratio_sigma). The ideal budget fixes one "
        "vehicle at 1.001 (PARAMETERS: 1 ± 0.002).",
    )
    track_width_ratio: float = Field(
        1.0,
        ge=0.9,
        le=1.1,
        description="E_b, true over nominal effective track width (UMBmark), or its mean when "
        "drawn per seed (track_width_ratio_sigma). The ideal budget fixes 1.005 (PARAMETERS: "
        "1 ± 0.01).",
    )
    wheel_diameter_ratio_sigma: float = Field(
        0.002,
        ge=0.0,
        le=0.02,
        description="1σ of E_d over vehicles, drawn once per seed. Tyres of one kind differ in "
        "diameter by tenths of a per cent and wear unevenly (PARAMETERS: E_d = 1 ± 0.002, "
        "Borenstein's UMBmark). The ideal budget fixes E_d (0).",
    )
    track_width_ratio_sigma: float = Field(
        0.01,
        ge=0.0,
        le=0.05,
        description="1σ of E_b over vehicles, drawn once per seed: where across its 20–30 mm "
        "wide contact patch each tyre bears moves the effective track by millimetres of the "
        "0.30 m (PARAMETERS: E_b = 1 ± 0.01, UMBmark). The ideal budget fixes E_b (0).",
    )
    slip_variance_m2_per_m: float = Field(
        2e-6,
        ge=0.0,
        le=1e-2,
        description=(
            "Random slip: variance of each wheel's rolled distance per metre it rolls, m²/m "
            "(assumed: 1.4 mm/√m per wheel, a smooth workshop floor). PARAMETERS.md's 1e-4 m per "
            "metre, read per wheel, would make the odometric heading wander 2.7°/√m."
        ),
    )

    @property
    def wheel_load_inertia_kgm2(self) -> float:
        """Each wheel's share of the vehicle's inertia, m/2·r², seen at the wheel."""
        return 0.5 * self.mass_kg * self.wheel_radius_m**2


class VehicleTruth:
    """The vehicle's true pose, advanced from the wheels' true rotations.

    Its state and constants are small arrays (laid out in :mod:`twin.kernels`, whose
    :func:`~twin.kernels.truth_move` moves it).
    """

    __slots__ = (
        "_p",
        "_s",
        "_slip_left",
        "_slip_right",
        "diameter_ratio",
        "r_left",
        "r_right",
        "track_m",
        "track_ratio",
    )

    def __init__(
        self,
        config: VehicleConfig,
        slip_left: NormalStream,
        slip_right: NormalStream,
        x: float,
        y: float,
        yaw: float,
        tolerances: np.random.Generator | None = None,
    ) -> None:
        e_d = config.wheel_diameter_ratio
        e_b = config.track_width_ratio
        if tolerances is not None:
            # Drawn in a fixed order (E_d, then E_b), each only when its σ is above zero.
            if config.wheel_diameter_ratio_sigma > 0.0:
                e_d += config.wheel_diameter_ratio_sigma * float(tolerances.standard_normal())
            if config.track_width_ratio_sigma > 0.0:
                e_b += config.track_width_ratio_sigma * float(tolerances.standard_normal())
        #: This vehicle's E_d and E_b.
        self.diameter_ratio = e_d
        self.track_ratio = e_b
        self.r_left = 2.0 * config.wheel_radius_m / (e_d + 1.0)
        self.r_right = 2.0 * config.wheel_radius_m * e_d / (e_d + 1.0)
        self.track_m = config.track_width_m * e_b
        p = np.zeros(kernels.TRUTH_PARAMS)
        p[kernels.TRUTH_R_LEFT] = self.r_left
        p[kernels.TRUTH_R_RIGHT] = self.r_right
        p[kernels.TRUTH_TRACK] = self.track_m
        p[kernels.TRUTH_SLIP_VARIANCE] = config.slip_variance_m2_per_m
        self._p: FloatArray = p
        self._slip_left = slip_left
        self._slip_right = slip_right
        state = np.zeros(kernels.TRUTH_STATE)
        state[kernels.TRUTH_X] = x
        state[kernels.TRUTH_Y] = y
        state[kernels.TRUTH_YAW] = yaw
        self._s: FloatArray = state

    @property
    def x(self) -> float:
        """True x of the drive axle's midpoint, m."""
        return self._s.item(kernels.TRUTH_X)

    @x.setter
    def x(self, value: float) -> None:
        self._s[kernels.TRUTH_X] = value

    @property
    def y(self) -> float:
        """True y of the drive axle's midpoint, m."""
        return self._s.item(kernels.TRUTH_Y)

    @y.setter
    def y(self, value: float) -> None:
        self._s[kernels.TRUTH_Y] = value

    @property
    def yaw(self) -> float:
        """True yaw, rad (unwrapped)."""
        return self._s.item(kernels.TRUTH_YAW)

    @yaw.setter
    def yaw(self, value: float) -> None:
        self._s[kernels.TRUTH_YAW] = value

    @property
    def xy_yaw(self) -> tuple[float, float, float]:
        """(x, y, yaw) in one read."""
        state = self._s.tolist()
        return state[kernels.TRUTH_X], state[kernels.TRUTH_Y], state[kernels.TRUTH_YAW]

    @property
    def distance_m(self) -> float:
        """Distance driven (|Δs| summed), m."""
        return self._s.item(kernels.TRUTH_DISTANCE)

    @property
    def last_slip_draws(self) -> tuple[float, float]:
        """The standard normal draws of the wheels' slip at the last step (left, right)."""
        return float(self._s[kernels.TRUTH_DRAW_LEFT]), float(self._s[kernels.TRUTH_DRAW_RIGHT])

    @property
    def slip_streams(self) -> tuple[NormalStream, NormalStream]:
        """The streams of the left and the right wheel's slip."""
        return self._slip_left, self._slip_right

    def _keep_in(
        self, state: FloatArray, state_at: int, params: FloatArray, params_at: int
    ) -> None:
        """Keep the state from ``state[state_at]`` on and the constants from
        ``params[params_at]`` on (a drive train's arrays), with the values they hold now."""
        self._s = kernels.kept_in(state, state_at, self._s)
        self._p = kernels.kept_in(params, params_at, self._p)

    def move(self, dphi_left: float, dphi_right: float) -> float:
        """Roll the wheels by the given angles; return the heading change Δψ."""
        # Both streams are drawn every step, moving or not, so the noise stays aligned in time.
        draw_left = self._slip_left.next()
        draw_right = self._slip_right.next()
        return float(
            kernels.truth_move(
                self._s, self._p, float(dphi_left), float(dphi_right), draw_left, draw_right
            )
        )
