"""The experiments of the error budget and the profiles: several laps, both profiles, endurance,
the budget's shares, the filter's consistency, Table 2 and Fig. 2 revisited, the instrument.

Small forms only (a seed or two, a few laps); the measured numbers are in docs/reproduction.md.
"""

import json
import math
from pathlib import Path
from typing import Any

import pytest
import scipy.stats

from experiments import main
from experiments.budget import SOURCES, variants, with_sources_ideal
from experiments.consistency import bounds
from experiments.drive import drive
from experiments.endurance import path_configs
from twin import MeasuringInstrument, PathConfig, TwinConfig
from twin import Path as PlannedPath
from twin.config import IDEAL_BUDGET

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _run(*argv: str | Path) -> int:
    return main([str(a) for a in argv])


def _load(file: Path) -> dict[str, Any]:
    data: dict[str, Any] = json.loads(file.read_text(encoding="utf-8"))
    return data


@pytest.fixture(scope="module")
def table3_laps(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """table3 on the trapezoid, two laps, both profiles, with an instrument."""
    out = tmp_path_factory.mktemp("table3_laps")
    code = _run(
        "table3", "--seeds", "2", "--paths", "trapezoid", "--laps", "2", "--instrument-cm", "1",
        "--out", out, "--jobs", "2", "--no-progress",
    )  # fmt: skip
    assert code == 0
    return out


def test_table3_drives_laps_for_each_profile(table3_laps: Path) -> None:
    data = _load(table3_laps / "table3.json")
    assert data["profiles"] == ["paper", "extended"] and data["laps"] == 2
    assert data["config"]["budget"] == "realistic"
    assert "--profile both --laps 2 --instrument-cm 1" in data["command"]
    entry = data["summary"]["trapezoid"]
    assert set(entry["profiles"]) == {"paper", "extended"}
    assert entry["profile"] == "paper"  # the first profile's at the top, as one table reads
    assert entry["improved"] == entry["profiles"]["paper"]["improved"]
    # One conventional run per seed serves both profiles; every run drove two laps.
    runs = data["runs"]
    assert len(runs) == (2 + 1) * 2
    assert sorted(r["profile"] for r in runs if r["mode"] == "improved") == [
        "extended",
        "extended",
        "paper",
        "paper",
    ]
    for run in runs:
        if run["mode"] == "improved" and run["profile"] == "paper":
            # The paper's method loses the line after the first corner and stops with the alarm
            # raised (docs/reproduction.md): the run ends there, its lap unfinished.
            assert run["stopped_by_alarm"] and not run["completed"]
            assert run["line_lost"] >= 1 and run["silent_losses"] == 0
            assert run["laps"] == len(run["per_lap"]) < 2
            continue
        assert run["laps"] == 2 and len(run["per_lap"]) == 2
        assert [lap["lap"] for lap in run["per_lap"]] == [1, 2]
    # A lap that never ended has no lap-1 figure.
    paper = entry["profiles"]["paper"]["improved"]
    assert paper["lap1_x_dev_cm"]["n"] == 0 and paper["stops"]["stopped_by_alarm_seeds"] == [0, 1]
    for system in (entry["conventional"], entry["profiles"]["extended"]["improved"]):
        assert len(system["per_lap"]) == 2
        assert system["lap1_x_dev_cm"]["mean"] == pytest.approx(
            system["per_lap"][0]["x_dev_cm"]["mean"]
        )
    # The conventional mode drifts, lap after lap; the extended profile holds.
    conventional = entry["conventional"]["per_lap"]
    assert conventional[1]["y_dev_cm"]["mean"] > conventional[0]["y_dev_cm"]["mean"]
    extended = entry["profiles"]["extended"]["lap1_reduction"]
    assert extended["x"]["of_means_percent"] > 60.0


def test_table3_reports_the_targets_and_the_instrument(table3_laps: Path) -> None:
    md = (table3_laps / "table3.md").read_text()
    assert "| trapezoid | improved, paper |" in md and "| trapezoid | reduction, extended |" in md
    assert "lap 1" in md and "lap 2" in md
    assert "target 40–60 %" in md and "target ≥ 60 %" in md and "within ×1.5" in md
    assert "an option of the metric, not of the vehicle" in md
    assert "stopped with the alarm raised" in md
    data = _load(table3_laps / "table3.json")
    for run in data["runs"]:
        assert run["measured_mean_abs_x_dev_m"] >= 0.0
        if run["per_lap"]:
            assert "measured_mean_abs_y_dev_m" in run["per_lap"][0]
    assert (table3_laps / "laps_trapezoid.png").read_bytes()[:8] == PNG_MAGIC


def test_drive_several_laps_and_its_limits() -> None:
    config = TwinConfig.ideal(path=PathConfig(preset="trapezoid"))
    two = drive(config, 4, laps=2)
    one = drive(config, 4)
    assert len(two.laps) == 2 and len(one.laps) == 1
    # The first lap of a two-lap run is the one-lap run.
    assert two.laps[0]["mean_abs_x_dev_m"] == pytest.approx(one.figures["mean_abs_x_dev_m"])
    samples_1 = one.figures["samples"]
    total = two.figures["mean_abs_y_dev_m"] * two.figures["samples"]
    laps = two.laps[0]["mean_abs_y_dev_m"] * samples_1 + two.laps[1]["mean_abs_y_dev_m"] * (
        two.figures["samples"] - samples_1
    )
    assert laps == pytest.approx(total, rel=1e-9)
    with pytest.raises(ValueError, match="open path"):
        drive(TwinConfig(path=PathConfig(preset="curve")), 0, laps=2)


def test_the_instrument_is_the_metrics_option_only() -> None:
    path = PlannedPath(PathConfig(preset="trapezoid"))
    exact = MeasuringInstrument(path, 0.0, seed=1)
    noisy = MeasuringInstrument(path, 0.01, seed=1)
    again = MeasuringInstrument(path, 0.01, seed=1)
    for s in [0.1 + 0.002 * k for k in range(1800)]:  # 3.6 m along the first, straight leg
        x, y = path.point_at(s)
        for instrument in (exact, noisy, again):
            instrument.sample(x, y + 0.003)
    assert exact.mean_abs_y_dev_m == pytest.approx(0.003, abs=1e-12)
    assert exact.mean_abs_x_dev_m == pytest.approx(0.0, abs=1e-12)
    # A 1 cm instrument reads a 3 mm offset as E|0.003 + e| (folded normal), not as 3 mm.
    sigma, mu = 0.01, 0.003
    folded = sigma * math.sqrt(2 / math.pi) * math.exp(-(mu**2) / (2 * sigma**2)) + mu * (
        1 - 2 * scipy.stats.norm.cdf(-mu / sigma)
    )
    assert noisy.mean_abs_y_dev_m == pytest.approx(folded, rel=0.06)
    assert noisy.sums == again.sums  # its own stream, by the seed
    # Nothing of the twin draws from it: a run is the same with or without an instrument.
    config = TwinConfig(path=PathConfig(preset="trapezoid"))
    plain = drive(config, 2)
    measured = drive(config, 2, instrument_sigma_m=0.01)
    assert plain.figures["mean_abs_x_dev_m"] == measured.figures["mean_abs_x_dev_m"]
    assert "measured_mean_abs_x_dev_m" in measured.figures


def test_budget_variants_switch_one_source_at_a_time() -> None:
    base = TwinConfig()
    all_off = with_sources_ideal(base, tuple(SOURCES))
    for section, fields in IDEAL_BUDGET.items():
        for name, value in fields.items():
            if (section, name) == ("magnets", "sum_tolerance_fraction"):
                # A design value, not a source: it stays the configuration's.
                assert getattr(all_off.magnets, name) == base.magnets.sum_tolerance_fraction
            else:
                assert getattr(getattr(all_off, section), name) == value
    named = variants(base)
    assert len(named) == 2 + 2 * len(SOURCES)
    only = named["only nail placement"]
    assert only.nails.placement_sigma_m == base.nails.placement_sigma_m
    assert only.nails.strength_sigma == 0.0 and only.motor.backlash_deg == 0.0
    without = named["without gearbox backlash"]
    assert without.motor.backlash_deg == 0.0 and without.motor.deadband_v == 0.25


def test_budget_writes_its_table_and_chart(tmp_path: Path) -> None:
    code = _run(
        "budget", "--seeds", "1", "--paths", "trapezoid", "--profile", "extended",
        "--out", tmp_path, "--jobs", "2", "--no-progress",
    )  # fmt: skip
    assert code == 0
    data = _load(tmp_path / "budget.json")
    entry = data["summary"]["trapezoid"]["extended"]
    assert set(entry["shares"]) == set(SOURCES)
    assert {"all on", "all off"} <= set(entry["variants"])
    assert len(data["runs"]) == 2 + 2 * len(SOURCES)
    assert (tmp_path / "budget_extended.png").read_bytes()[:8] == PNG_MAGIC
    assert "nail placement" in (tmp_path / "budget.md").read_text()


def test_consistency_bounds_and_report(tmp_path: Path) -> None:
    low, high = bounds(30)
    assert (low, high) == pytest.approx(
        (scipy.stats.chi2.ppf(0.025, 30) / 30, scipy.stats.chi2.ppf(0.975, 30) / 30)
    )
    assert low < 1.0 < high
    code = _run(
        "consistency", "--seeds", "2", "--paths", "trapezoid", "--profile", "extended",
        "--out", tmp_path, "--jobs", "2", "--no-progress",
    )  # fmt: skip
    assert code == 0
    summary = _load(tmp_path / "consistency.json")["summary"]["trapezoid"]["extended"]
    heading = summary["heading"]
    assert heading["reported"] and heading["time_average"] > 0.0
    shares = heading["share_above_upper"] + heading["share_below_lower"] + heading["share_within"]
    assert shares == pytest.approx(1.0)
    assert (tmp_path / "nees_trapezoid.png").read_bytes()[:8] == PNG_MAGIC


def test_endurance_paths_and_a_short_run(tmp_path: Path) -> None:
    configs = path_configs(TwinConfig())
    assert set(configs) == {"trapezoid", "curve there and back", "waypoint loop"}
    for config in configs.values():
        assert PlannedPath(config.path).closed
    back = configs["curve there and back"]
    assert back.nails.nails is not None and len(back.nails.nails) == 10  # the curve's, once
    code = _run(
        "endurance", "--seeds", "1", "--laps", "2", "--profile", "extended",
        "--out", tmp_path, "--jobs", "2", "--no-progress",
    )  # fmt: skip
    assert code == 0
    data = _load(tmp_path / "endurance.json")
    assert data["laps"] == 2
    for by_system in data["summary"].values():
        assert set(by_system) == {"conventional", "improved, extended"}
        for entry in by_system.values():
            assert len(entry["per_lap"]) == 2
            assert entry["line_state_reported"] in (True, False)
    for index in (1, 2, 3):
        assert (tmp_path / f"endurance_{index}.png").read_bytes()[:8] == PNG_MAGIC


def test_revisit_tunes_both_controllers_apart(tmp_path: Path) -> None:
    code = _run(
        "revisit", "--seeds", "1", "--profile", "extended", "--out", tmp_path, "--no-progress"
    )
    assert code == 0
    data = _load(tmp_path / "revisit.json")
    bench = data["table2_independent"]
    assert set(bench) == {"fuzzy PID", "plain PID"}
    for entry in bench.values():
        assert entry["itae"] > 0.0 and entry["rise_time_s"] > 0.0
    assert bench["fuzzy PID"]["gains"] != bench["plain PID"]["gains"]
    heading = data["heading"]
    assert set(heading) == {"bias-dominated", "fluctuating"}
    # The fluctuating gyro's error comes from turning: far larger with it than its bias allows.
    fluctuating = heading["fluctuating"]["extended"]["inertial"]["max_deg"]["mean"]
    assert fluctuating > 1.0


def test_budget_and_profile_options(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert _run("table2", "--budget", "ideal", "--out", tmp_path, "--no-progress") == 0
    data = _load(tmp_path / "table2.json")
    assert data["config"]["budget"] == "ideal" and data["config"]["motor"]["deadband_v"] == 0.0
    assert data["command"].endswith("--budget ideal")
    assert _run("table3", "--budget", "perfect") == 2
    assert _run("table3", "--profile", "paperish") == 2
    assert _run("table3", "--laps", "0") == 2
    assert _run("table3", "--instrument-cm", "-1") == 2
    capsys.readouterr()
    # A config file's budget is taken unless --budget overrides it.
    file = tmp_path / "ideal.yaml"
    file.write_text("budget: ideal\nmotor: {backlash_deg: 1.0}\n", encoding="utf-8")
    assert _run("table2", "--config", file, "--out", tmp_path / "a", "--no-progress") == 0
    config = _load(tmp_path / "a" / "table2.json")["config"]
    assert config["budget"] == "ideal" and config["motor"]["backlash_deg"] == 1.0
    assert config["motor"]["deadband_v"] == 0.0
    args = ("table2", "--config", file, "--budget", "realistic", "--no-progress")
    assert _run(*args, "--out", tmp_path / "b") == 0
    config = _load(tmp_path / "b" / "table2.json")["config"]
    assert config["budget"] == "realistic" and config["motor"]["deadband_v"] == 0.25
    assert config["motor"]["backlash_deg"] == 1.0
