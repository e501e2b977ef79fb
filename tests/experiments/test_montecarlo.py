"""The Monte Carlo experiment and the statistics it reports.

The statistics are checked against their definitions and textbook values; the command on a
handful of seeds (a Monte Carlo's numbers need hundreds, its plumbing does not).
"""

import json
import math
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import scipy.stats

from experiments import main
from experiments.montecarlo import bin_edges
from experiments.stats import (
    bootstrap_mean_interval,
    ecdf,
    percentiles,
    proportion,
    wilson_interval,
)

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
SEEDS = 4
FIGURES = {
    "x_dev_cm": "mean_abs_x_dev_m",
    "y_dev_cm": "mean_abs_y_dev_m",
    "max_cross_track_cm": "max_cross_track_m",
}


def _run(*argv: str | Path) -> int:
    return main([str(a) for a in argv])


def _load(file: Path) -> dict[str, Any]:
    data: dict[str, Any] = json.loads(file.read_text(encoding="utf-8"))
    return data


# --- statistics -----------------------------------------------------------------------------------


def test_wilson_interval_against_textbook_values() -> None:
    # Newcombe (1998), table I: 0/10 → [0, 0.2775]; 5/10 → [0.2366, 0.7634]; 81/263.
    assert wilson_interval(0, 10) == pytest.approx((0.0, 0.2775), abs=5e-5)
    assert wilson_interval(5, 10) == pytest.approx((0.2366, 0.7634), abs=5e-5)
    assert wilson_interval(81, 263) == pytest.approx((0.2553, 0.3662), abs=5e-5)
    low, high = wilson_interval(10, 10)
    assert high == 1.0 and low == pytest.approx(1.0 - 0.2775, abs=5e-5)
    assert all(math.isnan(v) for v in wilson_interval(0, 0))
    with pytest.raises(ValueError):
        wilson_interval(3, 2)
    p = proportion(3, 12)
    assert (p.count, p.n, p.share) == (3, 12, 0.25) and p.ci_low < 0.25 < p.ci_high


def test_percentiles_ecdf_and_bootstrap() -> None:
    rng = np.random.default_rng(3)
    values = list(rng.lognormal(size=301))
    found = percentiles([*values, math.nan])
    assert list(found) == ["50", "90", "95", "99"]
    assert found["90"] == pytest.approx(float(np.percentile(values, 90)))
    x, share = ecdf(values)
    assert np.all(np.diff(x) >= 0) and share[0] == pytest.approx(1 / 301) and share[-1] == 1.0
    low, high = bootstrap_mean_interval(values)
    assert low < float(np.mean(values)) < high
    assert (low, high) == bootstrap_mean_interval(values)  # a fixed seed: reproducible
    # Close to the t interval for a sample this size, though the data are skewed.
    t_half = scipy.stats.t.ppf(0.975, 300) * np.std(values, ddof=1) / math.sqrt(301)
    assert high - low == pytest.approx(2 * t_half, rel=0.15)
    assert all(math.isnan(v) for v in bootstrap_mean_interval([1.0]))


def test_bins_are_shared_and_cover_every_value() -> None:
    edges = bin_edges([[1.0, 2.0, 3.0], [2.5, 7.0]])
    assert edges[0] == 1.0 and edges[-1] == 7.0 and len(edges) == 6  # at least five bins
    ratios = np.asarray(edges[1:]) / np.asarray(edges[:-1])
    assert ratios == pytest.approx(np.full(5, 7.0 ** (1 / 5)))  # even on a log scale
    with_zero = bin_edges([[0.0, 1.0], [2.0]])
    assert np.diff(with_zero) == pytest.approx(np.full(5, 0.4))  # no log scale through 0
    constant = bin_edges([[2.0, 2.0]])
    assert (constant[0], constant[-1]) == (1.5, 2.5)
    assert bin_edges([[], []]) == [0.0, 1.0]


# --- the command ----------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def montecarlo_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Four seeds on the trapezoid, a tolerance of 1 cm, two processes."""
    out = tmp_path_factory.mktemp("montecarlo")
    code = _run(
        "montecarlo", "--seeds", str(SEEDS), "--paths", "trapezoid", "--tolerance-cm", "1",
        "--out", out, "--jobs", "2", "--no-progress",
    )  # fmt: skip
    assert code == 0
    return out


def test_montecarlo_reports_the_distributions_it_was_given(montecarlo_dir: Path) -> None:
    data = _load(montecarlo_dir / "montecarlo.json")
    assert data["experiment"] == "montecarlo"
    assert data["tolerance_cm"] == 1.0
    assert "--tolerance-cm 1" in data["command"]
    assert data["seeds"] == list(range(SEEDS))
    runs = data["runs"]
    assert len(runs) == 2 * SEEDS
    entry = data["summary"]["trapezoid"]
    for mode in ("improved", "conventional"):
        mine = [r for r in runs if r["mode"] == mode]
        assert [r["seed"] for r in mine] == list(range(SEEDS))
        assert entry[mode]["runs"] == SEEDS
        for name, key in FIGURES.items():
            values = [100.0 * r[key] for r in mine]
            figure = entry[mode][name]
            assert figure["spread"]["mean"] == pytest.approx(float(np.mean(values)))
            for level in ("50", "90", "95", "99"):
                assert figure["percentiles"][level] == pytest.approx(
                    float(np.percentile(values, int(level)))
                )
            over = figure["over_tolerance"]
            assert over["count"] == sum(v > 1.0 for v in values) and over["n"] == SEEDS
            assert (over["ci_low"], over["ci_high"]) == pytest.approx(
                wilson_interval(over["count"], SEEDS)
            )
            boot = figure["mean_bootstrap_ci"]
            assert boot["low"] <= figure["spread"]["mean"] <= boot["high"]
        # The histograms count every run once, on bins shared by both modes.
        for name in FIGURES:
            histogram = entry["histograms"][name]
            assert sum(histogram["counts"][mode]) == SEEDS
    # The conventional mode leaves the plan by decimetres: every run is over 1 cm.
    assert entry["conventional"]["max_cross_track_cm"]["over_tolerance"]["share"] == 1.0


def test_montecarlo_writes_its_table_and_figures(montecarlo_dir: Path) -> None:
    md = (montecarlo_dir / "montecarlo.md").read_text()
    assert "| trapezoid | improved | max cross-track offset |" in md
    assert "Wilson" in md
    for name in ("montecarlo_ecdf_trapezoid", "montecarlo_hist_trapezoid"):
        assert (montecarlo_dir / f"{name}.png").read_bytes()[:8] == PNG_MAGIC
        assert f"({name}.png)" in md


def test_montecarlo_drives_the_runs_table3_drives(
    montecarlo_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The same seeds give the same runs as table3's; resumed in table3's directory, the runs
    table3 stored are read, not driven again (all but the first seed's, which carry traces)."""
    out = tmp_path / "shared"
    args = ["--paths", "trapezoid", "--out", out, "--jobs", "1", "--no-progress"]
    # One lap of the extended profile, as the Monte Carlo drives (table3 drives both, 5 laps).
    one_lap = ["--profile", "extended", "--laps", "1"]
    assert _run("table3", "--seeds", "2", *one_lap, *args) == 0
    capsys.readouterr()
    assert _run("montecarlo", "--seeds", str(SEEDS), "--tolerance-cm", "1", *args, "--resume") == 0
    assert f"runs: {2 * (SEEDS - 1)} computed, 2 read from" in capsys.readouterr().out
    table3 = _load(out / "table3.json")["runs"]
    # table3's rows also say which profile ran and give the lap; the runs' figures are the same.
    assert _load(out / "montecarlo.json")["runs"][:2] == [
        {k: v for k, v in r.items() if k not in ("profile", "per_lap")}
        for r in table3
        if r["mode"] == "improved"
    ]
    mine = _load(montecarlo_dir / "montecarlo.json")
    again = _load(out / "montecarlo.json")
    assert again["summary"] == mine["summary"] and again["runs"] == mine["runs"]


def test_montecarlo_takes_a_scenario_file_and_checks_its_tolerance(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    scenario = tmp_path / "fleet.yaml"
    scenario.write_text("gyro:\n  turn_on_bias_sigma_dps: 0.05\nnails:\n  spacing_m: 2.0\n")
    out = tmp_path / "out"
    code = _run(
        "montecarlo", "--seeds", "2", "--paths", "curve", "--config", scenario, "--out", out,
        "--jobs", "1", "--no-progress",
    )  # fmt: skip
    assert code == 0
    data = _load(out / "montecarlo.json")
    assert data["overrides"] == {
        "gyro": {"turn_on_bias_sigma_dps": 0.05},
        "nails": {"spacing_m": 2.0},
    }
    assert data["tolerance_cm"] == 2.0  # the default
    assert list(data["summary"]) == ["curve"]
    for bad in ("0", "-1", "nan", "two"):
        assert _run("montecarlo", "--tolerance-cm", bad, "--out", tmp_path / "bad") == 2
        assert "--tolerance-cm" in capsys.readouterr().err
    assert not (tmp_path / "bad").exists()
    shutil.rmtree(out)
