"""The error budget and the navigation profiles: how they are chosen, what they set, and that
the ideal budget is the twin as it was (its golden run is in tests/golden)."""

import math

import numpy as np
import pytest

from twin import ConfigFileError, ModeConfig, PathConfig, Twin, TwinConfig, scenario_from_tree
from twin.config import IDEAL_BUDGET, PAPER_PROFILE
from twin.heading_filter import paper_noise
from twin.nails import NailMap, NailMapConfig
from twin.noise import SOURCES, spawn_generators
from twin.paths import Path
from twin.sensors import DEG, EncoderConfig, GyroConfig
from twin.vehicle import VehicleConfig

#: The error sources' values before the budget existed, as the ideal budget must keep them.
BEFORE = {
    ("nails", "placement_sigma_m"): 0.001,
    ("vehicle", "wheel_diameter_ratio"): 1.001,
    ("vehicle", "track_width_ratio"): 1.005,
    ("magnets", "sum_tolerance_fraction"): 0.05,
}


def field(config: TwinConfig, section: str, name: str) -> object:
    return getattr(getattr(config, section), name)


def test_the_realistic_budget_is_the_default_and_every_source_is_on() -> None:
    config = TwinConfig()
    assert config.budget == "realistic" and config.profile == "extended"
    for section, fields in IDEAL_BUDGET.items():
        for name, ideal in fields.items():
            assert field(config, section, name) != ideal, f"{section}.{name}"


def test_the_ideal_budget_keeps_the_values_before_it() -> None:
    ideal = TwinConfig.ideal()
    assert ideal.budget == "ideal"
    for (section, name), value in BEFORE.items():
        assert field(ideal, section, name) == value
    for section, fields in IDEAL_BUDGET.items():
        for name, value in fields.items():
            assert field(ideal, section, name) == value
    assert TwinConfig(budget="ideal") == ideal


def test_a_budget_lies_beneath_what_is_given() -> None:
    config = TwinConfig.ideal(nails={"spacing_m": 2.0}, motor={"backlash_deg": 1.0})
    assert config.nails.spacing_m == 2.0 and config.nails.placement_sigma_m == 0.001
    assert config.motor.backlash_deg == 1.0 and config.motor.deadband_v == 0.0
    # A record given whole is taken as given.
    whole = TwinConfig(budget="ideal", nails=NailMapConfig())
    assert whole.nails.placement_sigma_m == NailMapConfig().placement_sigma_m
    # A dump reloads as itself, whichever budget made it.
    for config in (TwinConfig(), TwinConfig.ideal(), TwinConfig.preset("ideal", "paper")):
        assert TwinConfig.model_validate(config.model_dump()) == config


def test_a_scenario_file_chooses_the_budget_and_the_profile() -> None:
    scenario = scenario_from_tree({"budget": "ideal", "nails": {"spacing_m": 2.0}})
    assert scenario.config == TwinConfig.ideal(nails={"spacing_m": 2.0})
    scenario = scenario_from_tree({"profile": "paper", "nails": {"heading_fix": True}})
    assert scenario.config.heading_filter.drift_state is False
    assert scenario.config.nails.heading_fix is True  # the file's value over the profile's
    with pytest.raises(ConfigFileError, match="budget"):
        scenario_from_tree({"budget": "perfect"}, source="s.yaml")
    with pytest.raises(ConfigFileError, match="profile"):
        scenario_from_tree({"profile": "both"}, source="s.yaml")


def test_the_paper_profile_is_the_paper_only() -> None:
    paper = TwinConfig(profile="paper")
    assert paper.heading_filter.drift_state is False
    assert paper.nails.heading_fix is False
    assert paper.nails.drift_learning_gain == 0.0
    assert paper.nails.learn_scale_factor is False
    # Eq. 12's reading of ΔU, not the normalised difference.
    assert paper.nail_navigation.reading == "difference"
    assert paper.budget == "realistic"
    extended = TwinConfig()
    assert extended.heading_filter.drift_state and extended.nails.heading_fix
    assert extended.nail_navigation.reading == "normalised"
    assert set(PAPER_PROFILE) == {"heading_filter", "nails", "nail_navigation"}


def test_the_paper_q_and_r_come_from_the_sensors() -> None:
    """Q from the encoders' quantisation and the slip over a 10 ms step at 0.5 m/s; R such that
    the filter's time constant is where the gyro's error (ARW and residual bias) and the
    odometry's are equal (twin.heading_filter's docstring)."""
    vehicle, encoder, gyro = VehicleConfig(), EncoderConfig(), GyroConfig()
    step, speed = 0.01, 0.5
    count = 2 * math.pi * 0.05 / 1920
    q = 2 * (count**2 / 6 + 2e-6 * speed * step) / 0.3**2
    bias2 = (0.3 * DEG) ** 2 + (4.6 * DEG / 3600) ** 2
    crossover = (q / step - (0.005 * DEG) ** 2) / bias2
    noise = paper_noise(vehicle, encoder, gyro, step, speed)
    assert noise.q_heading_rad2 == pytest.approx(q, rel=1e-12)
    assert noise.q_heading_rad2 == pytest.approx(3.21e-7, rel=0.01)
    assert noise.crossover_s == pytest.approx(crossover, rel=1e-12)
    assert noise.crossover_s == pytest.approx(1.17, abs=0.01)
    assert noise.r_gyro_angle_rad2 == pytest.approx(q * (crossover / step) ** 2, rel=1e-12)
    paper = TwinConfig(profile="paper").heading_filter
    assert paper.q_heading_rad2 == noise.q_heading_rad2
    assert paper.r_gyro_angle_rad2 == noise.r_gyro_angle_rad2
    # The filter's time constant at these Q and R is the crossover (K ≈ √(Q/R)).
    assert step * math.sqrt(paper.r_gyro_angle_rad2 / paper.q_heading_rad2) == pytest.approx(
        noise.crossover_s
    )
    # A calibrated gyro hands over later; a gyro without bias is trusted wholly.
    calibrated = paper_noise(vehicle, encoder, GyroConfig.profile("calibrated"), step, speed)
    assert calibrated.crossover_s > 100 * noise.crossover_s
    unbiased = GyroConfig(turn_on_bias_sigma_dps=0.0, bias_instability_dph=0.0)
    assert math.isinf(paper_noise(vehicle, encoder, unbiased, step, speed).crossover_s)


def test_new_streams_leave_the_old_ones_as_they_were() -> None:
    """The streams are spawned in SOURCES order; the budget's were appended, so the first nine
    draw what they drew when they were all there was."""
    old = np.random.SeedSequence(7).spawn(9)
    gens = spawn_generators(7)
    for name, child in zip(SOURCES[:9], old, strict=True):
        assert gens[name].standard_normal(3).tolist() == (
            np.random.default_rng(child).standard_normal(3).tolist()
        )
    assert set(SOURCES[9:]) == {
        "nail_strength",
        "floor_height",
        "bar_drive_noise",
        "wheel_tolerances",
        "instrument",
    }


def test_the_nails_differ_by_strength_and_floor_height() -> None:
    path = Path(PathConfig(preset="trapezoid"))
    config = NailMapConfig()
    gens = spawn_generators(3)
    nails = NailMap(
        config, path, gens["nail_placement"], gens["nail_strength"], gens["floor_height"]
    )
    assert nails.varies and len(nails) == 11
    assert 0.0 < float(np.std(nails.moment_scale - 1.0)) < 0.06
    assert 0.0 < float(np.std(nails.height_offset_m)) < 0.006
    x, y = nails.true_position(4)
    assert nails.nail_under(x + 0.01, y, 0.15) == (nails.moment_scale[4], nails.height_offset_m[4])
    assert nails.nail_under(x + 0.5, y + 0.5, 0.15) == (1.0, 0.0)
    flat_config = NailMapConfig(strength_sigma=0.0, floor_height_sigma_m=0.0)
    flat = NailMap(flat_config, path, np.random.default_rng(0), gens["nail_strength"])
    assert not flat.varies


def test_the_snapshot_names_the_profile_and_the_conventional_mode_ignores_it() -> None:
    conventional = ModeConfig.conventional()
    snaps = {}
    for profile in ("extended", "paper"):
        twin = Twin(TwinConfig(profile=profile, mode=conventional), seed=2)  # type: ignore[arg-type]
        snaps[profile] = twin.run_for(12.0)
        assert snaps[profile].profile == profile
    assert snaps["paper"].true_pose == snaps["extended"].true_pose
    assert snaps["paper"].metrics == snaps["extended"].metrics


def test_the_realistic_twin_draws_its_own_vehicle_per_seed() -> None:
    ratios = {Twin(TwinConfig(), seed=seed)._truth.diameter_ratio for seed in range(4)}
    assert len(ratios) == 4
    assert Twin(TwinConfig.ideal(), seed=1)._truth.diameter_ratio == 1.001
