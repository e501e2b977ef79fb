"""The experiments command: the paper's claims as directions, its outputs, determinism, errors.

A few seeds only (the report gives the full figures); every run goes through ``main`` as the
console script calls it, on one or two processes.
"""

import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import scipy.stats

from experiments import main
from experiments.configfile import ConfigFileError, build_config
from experiments.heading import ARC_CHORD_M, COURSE, course_waypoints
from experiments.stats import paired_reductions, reduction_percent, spread
from twin import Path as PlannedPath
from twin import PathConfig, TwinConfig

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _run(*argv: str | Path) -> int:
    return main([str(a) for a in argv])


def _load(file: Path) -> dict[str, Any]:
    data: dict[str, Any] = json.loads(file.read_text(encoding="utf-8"))
    return data


#: What these tests pin the experiments to: the ideal budget, the extended profile, one lap (the
#: paper's claims as the twin met them before its error budget; test_budget_experiments.py
#: drives the realistic budget, both profiles and several laps).
PIN = ("--budget", "ideal", "--profile", "extended", "--laps", "1")


@pytest.fixture(scope="module")
def table3_dirs(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """table3 with three seeds, on two processes and on one."""
    two = tmp_path_factory.mktemp("table3_jobs2")
    one = tmp_path_factory.mktemp("table3_jobs1")
    args = ("table3", "--seeds", "3", *PIN, "--no-progress")
    assert _run(*args, "--out", two, "--jobs", "2") == 0
    assert _run(*args, "--out", one, "--jobs", "1") == 0
    return two, one


@pytest.fixture(scope="module")
def all_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Everything, small: two seeds, the trapezoid, a two-point grid each."""
    out = tmp_path_factory.mktemp("all")
    code = _run(
        "all", "--seeds", "2", "--paths", "trapezoid", "--spacings", "1,4", "--drifts", "0,0.5",
        *PIN, "--out", out, "--jobs", "2", "--no-progress",
    )  # fmt: skip
    assert code == 0
    return out


# --- Table 3 ------------------------------------------------------------------------------------


def test_table3_improved_at_least_40_percent_below_conventional(
    table3_dirs: tuple[Path, Path],
) -> None:
    data = _load(table3_dirs[0] / "table3.json")
    assert data["seeds"] == [0, 1, 2]
    for path in ("trapezoid", "curve"):
        entry = data["summary"][path]
        for mode in ("improved", "conventional"):
            assert entry[mode]["completed"]
        for axis in ("x", "y"):
            assert entry["reduction"][axis]["of_means_percent"] >= 40.0, (path, axis)
        # Magnitudes: the conventional mode drifts by centimetres, as in the paper.
        for axis in ("x_dev_cm", "y_dev_cm"):
            assert 1.0 < entry["conventional"][axis]["mean"] < 15.0
    # Paired, seed by seed: the improved mode is better on every seed.
    runs = data["runs"]
    assert len(runs) == 2 * 2 * 3
    for path in ("trapezoid", "curve"):
        for key in ("mean_abs_x_dev_m", "mean_abs_y_dev_m"):
            improved = [r[key] for r in runs if r["path"] == path and r["mode"] == "improved"]
            conventional = [
                r[key] for r in runs if r["path"] == path and r["mode"] == "conventional"
            ]
            assert all(a < b for a, b in zip(improved, conventional, strict=True))


def test_table3_same_numbers_on_any_number_of_jobs(table3_dirs: tuple[Path, Path]) -> None:
    two, one = table3_dirs
    assert (two / "table3.json").read_bytes() == (one / "table3.json").read_bytes()
    assert (two / "table3.md").read_text() == (one / "table3.md").read_text()


def test_table3_json_holds_every_per_seed_figure(table3_dirs: tuple[Path, Path]) -> None:
    data = _load(table3_dirs[0] / "table3.json")
    for run in data["runs"]:
        assert run["seed"] in (0, 1, 2)
        for key in ("mean_abs_x_dev_m", "mean_abs_y_dev_m", "max_cross_track_m", "completed"):
            assert key in run
    seeds = [r["seed"] for r in data["runs"] if r["path"] == "curve" and r["mode"] == "improved"]
    assert seeds == sorted(seeds)
    assert data["paper_cm"]["trapezoid"]["improved"] == [1.5, 1.7]
    assert data["config"] == json.loads(
        TwinConfig.ideal().model_dump_json(exclude={"path", "mode"})
    )
    # The summary's spread is the spread of the runs' figures.
    x = [r["mean_abs_x_dev_m"] * 100 for r in data["runs"] if r["path"] == "trapezoid"][:3]
    assert data["summary"]["trapezoid"]["improved"]["x_dev_cm"]["mean"] == pytest.approx(
        float(np.mean(x))
    )


def test_table3_writes_its_table_and_figures(table3_dirs: tuple[Path, Path]) -> None:
    out = table3_dirs[0]
    md = (out / "table3.md").read_text()
    assert "| trapezoid | conventional |" in md and "| curve | reduction, extended |" in md
    for name in (
        "trajectories_trapezoid",
        "trajectories_curve",
        "offset_trapezoid",
        "offset_curve",
    ):
        assert (out / f"{name}.png").read_bytes()[:8] == PNG_MAGIC
        assert f"({name}.png)" in md


# --- Table 2 ------------------------------------------------------------------------------------


def test_table2_fuzzy_pid_overshoots_less_and_settles_sooner(tmp_path: Path) -> None:
    assert _run("table2", "--out", tmp_path, "--no-progress") == 0
    data = _load(tmp_path / "table2.json")
    for test in ("bench", "loaded_wheel"):
        fuzzy, plain = data[test]["fuzzy PID"], data[test]["plain PID"]
        assert fuzzy["overshoot_percent"] < plain["overshoot_percent"]
        assert fuzzy["settling_time_s"] < plain["settling_time_s"]
        # On this plant the fuzzy tuner's soft start lengthens the rise time (unlike the paper).
        assert fuzzy["rise_time_s"] > plain["rise_time_s"]
    bench = data["bench"]
    assert bench["plain PID"]["target_rad_s"] == pytest.approx(1000 * 2 * math.pi / 60 / 30)
    assert 5.0 < bench["plain PID"]["overshoot_percent"] < 15.0
    assert (tmp_path / "step_responses.png").read_bytes()[:8] == PNG_MAGIC


# --- heading, ablation, sweep, report -------------------------------------------------------------


def test_heading_filter_with_nails_beats_the_inertial_unit(all_dir: Path) -> None:
    summary = _load(all_dir / "heading.json")["summary"]
    inertial = summary["inertial"]
    with_nails = summary["filter_nails"]
    assert inertial["max_deg"]["mean"] > 2.0  # the inertial unit alone: several degrees
    assert with_nails["rms_deg"]["mean"] < 1.0
    assert with_nails["max_deg"]["mean"] < inertial["max_deg"]["mean"] / 3


def test_ablation_nails_carry_the_improvement(all_dir: Path) -> None:
    summary = _load(all_dir / "ablation.json")["summary"]["trapezoid"]
    improved = summary["improved"]["y_dev_cm"]["mean"]
    assert summary["no nail correction"]["y_dev_cm"]["mean"] > 2 * improved
    assert summary["conventional"]["y_dev_cm"]["mean"] > 2 * improved
    assert set(summary) >= {"no heading filter", "no fuzzy PID", "paper's filter as printed"}


def test_sweep_covers_the_named_grid(all_dir: Path) -> None:
    data = _load(all_dir / "sweep.json")
    assert data["spacings_m"] == [1.0, 4.0]
    assert data["drifts_dps"] == [0.0, 0.5]
    entry = data["summary"]["trapezoid"]
    assert [p["spacing_m"] for p in entry["spacing"]["improved"]] == [1.0, 4.0]
    for improved, conventional in zip(
        entry["drift"]["improved"], entry["drift"]["conventional"], strict=True
    ):
        assert improved["y_dev_cm"]["mean"] < conventional["y_dev_cm"]["mean"]
    # Fewer nails, fewer readings.
    reads = [p["nails_read"]["mean"] for p in entry["spacing"]["improved"]]
    assert reads[0] > reads[1]
    # The same seeds give the same run whichever experiment asked for it.
    table3 = _load(all_dir / "table3.json")["runs"]
    sweep_runs = data["runs"]
    conv_t3 = [r for r in table3 if r["mode"] == "conventional"]
    conv_sw = [r for r in sweep_runs if r["sweep"] == "drift" and r["mode"] == "conventional"]
    assert [r["mean_abs_y_dev_m"] for r in conv_t3] == [
        r["mean_abs_y_dev_m"] for r in conv_sw if r["value"] == 0.0
    ]


def test_all_writes_a_report_with_its_figures(all_dir: Path) -> None:
    report = (all_dir / "report.md").read_text()
    for heading in ("Table 3", "Table 2", "Fig. 2", "Ablation", "Sweeps", "error budget", "NEES"):
        assert heading in report
    assert "MET" in report
    figures = [line.split("(")[1].rstrip(")") for line in report.splitlines() if "![" in line]
    assert len(figures) >= 8
    for name in figures:
        assert (all_dir / name).read_bytes()[:8] == PNG_MAGIC


def test_python_dash_m_runs_the_command() -> None:
    done = subprocess.run(
        [sys.executable, "-m", "experiments", "--help"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert done.returncode == 0
    for name in (
        "table3",
        "table2",
        "heading",
        "ablation",
        "sweep",
        "endurance",
        "budget",
        "consistency",
        "revisit",
        "all",
    ):
        assert name in done.stdout


# --- the --config file and bad options --------------------------------------------------------


@pytest.mark.parametrize(
    ("name", "text", "expected"),
    [
        ("bad.json", '{"gyro": {"turn_on_bias_sigma_dps": -1}}', "gyro.turn_on_bias_sigma_dps"),
        ("typo.yaml", "gyro:\n  turn_on_bias_sigma: 0.02\n", "gyro.turn_on_bias_sigma"),
        ("kind.yaml", "rates:\n  guidance_every: 7\n", "rates"),
        ("type.json", '{"vehicle": {"mass_kg": "heavy"}}', "vehicle.mass_kg"),
        ("broken.yaml", "gyro: [unclosed\n", "not valid YAML"),
        ("broken.json", '{"gyro": ', "not valid JSON"),
        ("list.yaml", "- 1\n- 2\n", "top level must be a mapping"),
        ("path.json", '{"path": {"preset": "curve"}}', "path: the path is chosen"),
    ],
)
def test_bad_config_file_is_refused_naming_the_field(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], name: str, text: str, expected: str
) -> None:
    file = tmp_path / name
    file.write_text(text, encoding="utf-8")
    assert _run("table3", "--config", file, "--out", tmp_path / "out", "--no-progress") == 2
    err = capsys.readouterr().err
    assert expected in err
    assert str(file) in err
    assert not (tmp_path / "out").exists()  # nothing ran


def test_missing_config_file_and_bad_options(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert _run("table3", "--config", tmp_path / "nowhere.yaml") == 2
    assert "cannot read" in capsys.readouterr().err
    assert _run("sweep", "--spacings", "0.01,1", "--out", tmp_path) == 2
    assert "nails.spacing_m" in capsys.readouterr().err
    assert _run("sweep", "--drifts", "0,99", "--out", tmp_path) == 2
    assert "gyro.drift.bias_dps" in capsys.readouterr().err
    assert _run("table3", "--seeds", "0") == 2
    assert _run("table3", "--paths", "circle") == 2
    assert _run("nothing") == 2
    capsys.readouterr()


def test_config_override_merges_into_the_defaults(tmp_path: Path) -> None:
    config = build_config({"speed_control": {"fuzzy": {"e_max_rad_s": 3.0}}})
    # The wheel loop's default re-tunes every 10 samples, not the tuner record's own default.
    assert config.speed_control.fuzzy.tuning_period == 10
    assert config.speed_control.fuzzy.e_max_rad_s == 3.0
    assert config.model_copy(update={"speed_control": TwinConfig().speed_control}) == TwinConfig()
    with pytest.raises(ConfigFileError, match="mode"):
        build_config({"mode": {"fuzzy_pid": False}})
    # A YAML file is applied and recorded.
    file = tmp_path / "motor.yaml"
    file.write_text("motor:\n  supply_v: 24.0\n", encoding="utf-8")
    assert _run("table2", "--config", file, "--out", tmp_path, "--no-progress") == 0
    data = _load(tmp_path / "table2.json")
    assert data["overrides"] == {"motor": {"supply_v": 24.0}}
    assert data["config"]["motor"]["supply_v"] == 24.0
    assert data["config"]["motor"]["gear_ratio"] == 30.0


# --- pieces -------------------------------------------------------------------------------------


def test_spread_and_reductions() -> None:
    s = spread([1.0, 2.0, 3.0])
    half = scipy.stats.t.ppf(0.975, 2) / math.sqrt(3)
    assert (s.n, s.mean, s.std) == (3, 2.0, 1.0)
    assert (s.ci_low, s.ci_high) == pytest.approx((2.0 - half, 2.0 + half))
    assert spread([4.0]).mean == 4.0 and math.isnan(spread([4.0]).std)
    assert s.scaled(100.0).mean == 200.0
    assert reduction_percent(1.5, 3.0) == pytest.approx(50.0)
    assert paired_reductions([1.0, 3.0], [2.0, 4.0]) == pytest.approx([50.0, 25.0])


def test_heading_course_has_slow_turns_sharp_turns_and_straights() -> None:
    points = course_waypoints()
    path = PlannedPath(PathConfig(waypoints=points))
    assert not path.closed
    turns = np.degrees(np.abs(path.turn_angles))
    corners = sorted(turns[turns > 15.0].round(6).tolist())
    assert corners == [90.0, 90.0, 120.0]  # the sharp turns, turned on the spot
    # The arcs: 2 cm chords, each vertex turning far less than the follower's corner threshold.
    lengths = path.segment_lengths
    assert np.sum(lengths <= ARC_CHORD_M + 1e-9) > 300
    assert np.all(turns[(turns > 0.0) & (turns <= 15.0)] < 2.0)
    straight = sum(c[1] for c in COURSE if c[0] == "straight")
    assert straight == pytest.approx(11.4)
    assert path.length == pytest.approx(straight + math.pi / 2 * 2.5 + 2 * math.pi / 3, abs=0.01)
