"""The readings' table of the consistency study: each reading's error against its own σ."""

import math

import numpy as np

from experiments.consistency import NeesRun, reading_consistency

EMPTY = np.zeros(0)
PLACEMENT_M = 0.002


def _run(readings: np.ndarray) -> NeesRun:
    return NeesRun(0, EMPTY, EMPTY, EMPTY, EMPTY, EMPTY, EMPTY, EMPTY, EMPTY, readings)


def _readings(errors_over_sigma: float, count: int = 4000) -> np.ndarray:
    """Readings at |Δd| of 0–25 mm whose error is ``errors_over_sigma`` times the σ they
    claim without the placement; innovations of σ 1 (half of them beyond the weighed 1)."""
    rng = np.random.default_rng(7)
    delta_d = rng.uniform(-0.025, 0.025, count)
    sigma_r = 0.0005 + 0.1 * np.abs(delta_d)
    true = delta_d - errors_over_sigma * sigma_r * rng.standard_normal(count)
    reading_sigma = np.sqrt(sigma_r**2 + PLACEMENT_M**2)
    innovation = rng.standard_normal(count)
    return np.column_stack(
        (delta_d, true, reading_sigma, innovation, np.ones(count), np.zeros(count))
    )


def test_honest_readings_give_a_mean_z2_of_one_in_every_bin() -> None:
    table = reading_consistency([_run(_readings(1.0))], PLACEMENT_M)
    counted = [b for b in table["bins"] if b["readings"]]
    assert [b["bin"] for b in counted] == ["0–5 mm", "5–10 mm", "10–15 mm", "15–20 mm", "≥ 20 mm"]
    for entry in counted:
        assert 0.75 < entry["mean_z2"] < 1.3, entry
        assert entry["share_beyond_3_sigma"] < 0.02
    assert table["readings"] == 4000
    assert 0.9 < table["nis_mean"] < 1.1


def test_readings_off_by_twice_their_sigma_show_it() -> None:
    table = reading_consistency([_run(_readings(2.0))], PLACEMENT_M)
    for entry in table["bins"]:
        if entry["readings"]:
            assert 3.0 < entry["mean_z2"] < 5.3, entry
            assert entry["share_beyond_3_sigma"] > 0.05


def test_clipped_readings_and_unweighed_rows_are_kept_apart() -> None:
    rows = _readings(1.0, 10)
    rows[:3, 5] = 1.0  # clipped
    rows[3, 4] = 0.0  # not weighed: no innovation σ
    rows[4, 1] = math.nan  # no true offset
    table = reading_consistency([_run(rows), _run(np.zeros((0, 6)))], PLACEMENT_M)
    by_bin = {b["bin"]: b["readings"] for b in table["bins"]}
    assert by_bin["clipped"] == 3
    assert sum(by_bin.values()) == 9
    assert table["readings"] == 10
    # The innovations of the nine weighed rows only.
    nis = (rows[np.arange(10) != 3, 3]) ** 2
    assert math.isclose(table["nis_mean"], float(np.mean(nis)))
