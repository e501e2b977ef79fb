"""The twin's whole configuration: one frozen, validated, JSON-loadable record.

Every physical default is the one of PARAMETERS.md, with its source in the field's description.
A change builds a new record (``config.model_copy(update=...)`` or ``TwinConfig.model_validate``)
and the twin is reset with it.

**Error budget.** ``budget`` chooses the defaults of the error sources (the fields' own
defaults are the ``realistic`` budget):

- ``realistic``: every source at a magnitude from a datasheet, a standard or PARAMETERS.md
  (each field says which): nail placement 3 mm, nail strength 2 %, the floor's height at each
  nail 2 mm (DIN 18202), the drives' interference on the sensor bar 0.03 gauss, E_d and E_b
  drawn per seed (σ 0.2 % and 1 %), a drive deadband of 0.25 V, 2° of gearbox backlash, and the
  inertial unit's 4.8 ms output latency; and the one design value that must follow the floor:
  the sensor bar's sum check admits the nails' own spread (``magnets.sum_tolerance_fraction``);
- ``ideal``: the twin as it was before the budget: 1 mm placement, identical nails, a flat
  floor, no drive interference, one fixed vehicle (E_d = 1.001, E_b = 1.005), an ideal drive and
  gearbox, no latency, and a sum check as tight as identical nails allow (:data:`IDEAL_BUDGET`).

The gyro, the wheels' slip and the bar's own read noise and offsets are the same in both. The
error of the instrument that measures the deviation is an option of the Table 3 metric, never
the vehicle's (:class:`twin.metrics.MeasuringInstrument`).

**Profile.** ``profile`` chooses the navigation method of the improved mode:

- ``extended`` (the default): the twin's additions to the paper: the filter's second state for
  the inertial unit's drift, the heading fix from the chord between two nails, and the gyro's
  bias and scale-factor error learnt at the fixes;
- ``paper``: only what the paper describes: eqs. 2–9 as printed (H = [1, 0]), with Q and R
  derived from the sensors' specifications (:func:`twin.heading_filter.paper_noise`, derivation
  in that module), the lateral nail correction (eqs. 11–12) and the fuzzy PID
  (:data:`PAPER_PROFILE`).

Both choose *defaults*: a budget's or profile's values lie beneath what is given, field by
field, so ``TwinConfig(budget="ideal", nails={"spacing_m": 2.0})`` is the ideal budget with
2 m spacing, and a scenario file's ``budget``/``profile`` keys do the same for the rest of the
file (:func:`twin.scenario.build_config`). They apply when a record is built
(``TwinConfig(...)``, ``model_validate``); ``model_copy(update={"budget": ...})`` changes the
label only, so build a new record to change them: :meth:`TwinConfig.preset`.
"""

from collections.abc import Mapping
from typing import Any, Literal

from pydantic import Field, model_validator

from twin.control import SpeedControllerConfig
from twin.frozen import FrozenModel
from twin.guidance import GuidanceConfig
from twin.heading_filter import HeadingFilterConfig, paper_noise
from twin.magnets import MagnetConfig
from twin.motor import MotorConfig
from twin.nail_navigation import NailNavigationConfig
from twin.nails import NailMapConfig, check_nail_count
from twin.paths import PathConfig
from twin.sensors import EncoderConfig, GyroConfig
from twin.vehicle import VehicleConfig

ModeName = Literal["improved", "conventional", "custom"]
BudgetName = Literal["realistic", "ideal"]
ProfileName = Literal["extended", "paper"]

BUDGET_NAMES: tuple[BudgetName, ...] = ("realistic", "ideal")
PROFILE_NAMES: tuple[ProfileName, ...] = ("extended", "paper")

#: The ideal budget: the error sources as they were before the budget, field by field.
IDEAL_BUDGET: dict[str, dict[str, Any]] = {
    "nails": {"placement_sigma_m": 0.001, "strength_sigma": 0.0, "floor_height_sigma_m": 0.0},
    "magnets": {"drive_noise_gauss": 0.0, "sum_tolerance_fraction": 0.05},
    "vehicle": {
        "wheel_diameter_ratio": 1.001,
        "track_width_ratio": 1.005,
        "wheel_diameter_ratio_sigma": 0.0,
        "track_width_ratio_sigma": 0.0,
    },
    "motor": {"deadband_v": 0.0, "backlash_deg": 0.0},
    "gyro": {"latency_s": 0.0},
}


class ModeConfig(FrozenModel):
    """Which of the paper's three improvements are on.

    ``conventional``: the inertial unit's angle is the heading, the wheel speed loop is a plain
    incremental PID, and the nails are not read. ``improved``: all three improvements. Any other
    combination is an ablation.
    """

    heading_filter: bool = Field(True, description="Heading from the Kalman filter (eqs. 2–9).")
    fuzzy_pid: bool = Field(True, description="Fuzzy self-tuning of the wheel-speed PID gains.")
    nail_correction: bool = Field(True, description="Drift removal at the magnetic nails.")

    @classmethod
    def improved(cls) -> "ModeConfig":
        return cls(heading_filter=True, fuzzy_pid=True, nail_correction=True)

    @classmethod
    def conventional(cls) -> "ModeConfig":
        return cls(heading_filter=False, fuzzy_pid=False, nail_correction=False)

    @classmethod
    def named(cls, name: Literal["improved", "conventional"]) -> "ModeConfig":
        return cls.improved() if name == "improved" else cls.conventional()

    @property
    def name(self) -> ModeName:
        """``improved``, ``conventional``, or ``custom`` for an ablation."""
        flags = (self.heading_filter, self.fuzzy_pid, self.nail_correction)
        if all(flags):
            return "improved"
        if not any(flags):
            return "conventional"
        return "custom"


class RatesConfig(FrozenModel):
    """The loops inside one step, each at a whole multiple of the base step."""

    base_dt_s: float = Field(
        0.001,
        ge=1e-5,
        le=0.01,
        description="Base step: motor physics and the wheel-speed loop (1 kHz, PARAMETERS.md).",
    )
    navigation_every: int = Field(
        10,
        ge=1,
        le=1000,
        description=(
            "Base steps per gyro sample, heading-filter step and sensor-bar read: 100 Hz, within "
            "the 100–200 Hz of an MPU's filtered output; at 0.5 m/s the bar moves 5 mm between "
            "reads, small beside the 45 mm width of a nail's field."
        ),
    )
    guidance_every: int = Field(
        20,
        ge=1,
        le=10_000,
        description="Base steps per path-follower command and metrics sample (50 Hz).",
    )

    @model_validator(mode="after")
    def _guidance_on_navigation(self) -> "RatesConfig":
        if self.guidance_every % self.navigation_every:
            raise ValueError("guidance_every must be a whole multiple of navigation_every")
        return self

    @property
    def navigation_dt_s(self) -> float:
        return self.base_dt_s * self.navigation_every

    @property
    def guidance_dt_s(self) -> float:
        return self.base_dt_s * self.guidance_every


def _paper_profile() -> dict[str, dict[str, Any]]:
    """The paper profile: eqs. 2–9 as printed with Q and R from the default sensors, and the
    nails' lateral correction only."""
    noise = paper_noise(
        VehicleConfig(),
        EncoderConfig(),
        GyroConfig(),
        RatesConfig().navigation_dt_s,
        GuidanceConfig().cruise_speed_m_s,
    )
    return {
        "heading_filter": {
            "drift_state": False,
            "q_heading_rad2": noise.q_heading_rad2,
            "r_gyro_angle_rad2": noise.r_gyro_angle_rad2,
        },
        "nails": {"heading_fix": False, "drift_learning_gain": 0.0, "learn_scale_factor": False},
        "nail_navigation": {"reading": "difference"},
    }


#: The paper profile's settings (see the module's docstring). The nail correction's own
#: switches (weighted and gated updates) join it where the nail navigation has them.
PAPER_PROFILE: dict[str, dict[str, Any]] = _paper_profile()

BUDGETS: dict[BudgetName, dict[str, dict[str, Any]]] = {"realistic": {}, "ideal": IDEAL_BUDGET}
PROFILES: dict[ProfileName, dict[str, dict[str, Any]]] = {"extended": {}, "paper": PAPER_PROFILE}


def merge_beneath(beneath: Mapping[str, Any], given: Mapping[str, Any]) -> dict[str, Any]:
    """``given`` with ``beneath`` filling what it leaves out, mapping by mapping (a value that is
    not a mapping, a record for instance, is taken whole)."""
    merged = dict(beneath)
    for key, value in given.items():
        base = merged.get(key)
        if isinstance(value, Mapping) and isinstance(base, Mapping):
            merged[key] = merge_beneath(base, value)
        else:
            merged[key] = value
    return merged


class TwinConfig(FrozenModel):
    """Everything the twin needs to run, with the defaults a user gets."""

    budget: BudgetName = Field(
        "realistic",
        description="The error budget whose values are the defaults of the error sources: "
        "'realistic' (sourced magnitudes) or 'ideal' (the twin before the budget).",
    )
    profile: ProfileName = Field(
        "extended",
        description="The navigation method of the improved mode: 'extended' (drift state, "
        "chord heading fixes, bias and scale learning) or 'paper' (eqs. 2–9 as printed, "
        "Q and R from the sensors' specifications, lateral nail correction only).",
    )

    rates: RatesConfig = Field(default_factory=RatesConfig)
    vehicle: VehicleConfig = Field(default_factory=VehicleConfig)
    motor: MotorConfig = Field(default_factory=MotorConfig)
    encoder: EncoderConfig = Field(default_factory=EncoderConfig)
    speed_control: SpeedControllerConfig = Field(default_factory=SpeedControllerConfig)
    gyro: GyroConfig = Field(default_factory=GyroConfig)
    heading_filter: HeadingFilterConfig = Field(default_factory=HeadingFilterConfig)
    magnets: MagnetConfig = Field(default_factory=MagnetConfig)
    nails: NailMapConfig = Field(default_factory=NailMapConfig)
    nail_navigation: NailNavigationConfig = Field(default_factory=NailNavigationConfig)
    path: PathConfig = Field(default_factory=lambda: PathConfig(preset="trapezoid"))
    guidance: GuidanceConfig = Field(default_factory=GuidanceConfig)
    mode: ModeConfig = Field(default_factory=ModeConfig.improved)

    @model_validator(mode="before")
    @classmethod
    def _presets_beneath(cls, data: Any) -> Any:
        """Lay the budget's and the profile's values beneath what is given."""
        if not isinstance(data, Mapping):
            return data
        budget = BUDGETS.get(data.get("budget", "realistic"), {})
        profile = PROFILES.get(data.get("profile", "extended"), {})
        return merge_beneath(merge_beneath(budget, profile), data)

    @classmethod
    def preset(
        cls,
        budget: BudgetName = "realistic",
        profile: ProfileName = "extended",
        **fields: Any,
    ) -> "TwinConfig":
        """A configuration of ``budget`` and ``profile`` with ``fields`` given beside them."""
        return cls.model_validate({**fields, "budget": budget, "profile": profile})

    @classmethod
    def ideal(cls, **fields: Any) -> "TwinConfig":
        """The ideal budget (the twin's numbers before the budget), with ``fields`` beside it."""
        return cls.preset("ideal", **fields)

    @model_validator(mode="after")
    def _nails_within_bounds(self) -> "TwinConfig":
        check_nail_count(self.path, self.nails)
        return self
