"""Targets and ``--fit`` refused with a message naming the file's line or field, and what reads.

Nothing here runs the twin: every refusal comes before the first run.
"""

import json
from pathlib import Path

import pytest

from calibration import cli
from calibration.parameters import FitParameter, FitSpec, ParameterError, resolve
from calibration.problem import observations_of
from calibration.targets import (
    MAX_TRAJECTORY_POINTS,
    TableTarget,
    TargetError,
    TrajectoryTarget,
    load_target,
)
from server.cli import main as agv_twin
from twin.scenario import build_config

GOOD_CSV = "path,mode,x_cm,y_cm,x_sd_cm,y_sd_cm,runs\ntrapezoid,conventional,3.2,3.8,,,1\n"


def _write(tmp_path: Path, name: str, text: str) -> Path:
    file = tmp_path / name
    file.write_text(text, encoding="utf-8")
    return file


def test_a_table_reads_from_csv_json_and_yaml(tmp_path: Path) -> None:
    table = load_target(_write(tmp_path, "t.csv", GOOD_CSV))
    assert isinstance(table, TableTarget)
    assert table.rows[0].x_cm == 3.2 and table.rows[0].x_sd_cm is None and table.rows[0].runs == 1
    rows = [{"path": "curve", "mode": "improved", "x_cm": 2.2, "y_cm": 2.4, "x_sd_cm": 0.5}]
    as_json = load_target(_write(tmp_path, "t.json", json.dumps(rows)))
    assert isinstance(as_json, TableTarget) and as_json.rows[0].x_sd_cm == 0.5
    yaml_text = (
        "name: hall 3\n"
        "paths: {loop: {waypoints: [[0, 0], [3, 0], [3, 2], [0, 2]], closed: true}}\n"
        "rows:\n  - {path: loop, mode: improved, x_cm: 0.8, y_cm: 0.9, runs: 5}\n"
    )
    as_yaml = load_target(_write(tmp_path, "t.yaml", yaml_text))
    assert isinstance(as_yaml, TableTarget)
    assert as_yaml.name == "hall 3" and as_yaml.path_config("loop").closed
    assert as_yaml.rows[0].runs == 5 and as_yaml.rows[0].stopped == 0


def test_a_table_counts_the_runs_that_stopped_and_its_figures_are_of_the_others(
    tmp_path: Path,
) -> None:
    text = "path,mode,x_cm,y_cm,x_sd_cm,y_sd_cm,runs,stopped\ntrapezoid,improved,0.4,0.6,0.2,0.3,10,1\n"
    table = load_target(_write(tmp_path, "t.csv", text))
    assert isinstance(table, TableTarget)
    assert table.rows[0].runs == 10 and table.rows[0].stopped == 1
    assert table.describe()["rows"][0]["stopped"] == 1
    obs = observations_of(table)
    # The means are over the 9 runs that finished.
    assert obs.runs.tolist() == [9.0, 9.0]


def test_a_long_log_is_thinned_evenly_and_extra_columns_are_allowed(tmp_path: Path) -> None:
    rows = "\n".join(f"{0.01 * k:.2f},{0.005 * k},0,0,{k}" for k in range(2000))
    log = load_target(_write(tmp_path, "log.csv", "t_s,x_m,y_m,yaw_rad,left_counts\n" + rows))
    assert isinstance(log, TrajectoryTarget)
    assert log.logged_rows == 2000 and log.t_s.size <= MAX_TRAJECTORY_POINTS
    assert log.t_s[0] == 0.0 and log.t_s[-1] == pytest.approx(19.99)
    assert log.yaw_rad is not None


@pytest.mark.parametrize(
    ("name", "text", "message"),
    [
        ("a.csv", "", "empty file"),
        ("a.csv", "path,mode,x_cm\ntrapezoid,improved,1\n", "line 1: missing column y_cm"),
        ("a.csv", "path,mode,x_cm,y_cm,z\n", "line 1: unknown column z"),
        ("a.csv", "speed,heading\n1,2\n", "line 1: neither a table"),
        (
            "a.csv",
            "path,mode,x_cm,y_cm\ntrapezoid,improved,1,2\ncurve,improved,1,x\n",
            "line 3: y_cm: not a number",
        ),
        ("a.csv", "path,mode,x_cm,y_cm\ncircle,improved,1,2\n", "line 2: path: 'circle'"),
        ("a.csv", "path,mode,x_cm,y_cm\ntrapezoid,best,1,2\n", "line 2: mode: 'best'"),
        ("a.csv", "path,mode,x_cm,y_cm\ntrapezoid,improved,-1,2\n", "line 2: x_cm: -1 cm"),
        (
            "a.csv",
            "path,mode,x_cm,y_cm,x_sd_cm\ntrapezoid,improved,1,2,0\n",
            "line 2: x_sd_cm: a spread of 0",
        ),
        (
            "a.csv",
            "path,mode,x_cm,y_cm,runs\ntrapezoid,improved,1,2,1.5\n",
            "line 2: runs: a whole number",
        ),
        (
            "a.csv",
            "path,mode,x_cm,y_cm,runs,stopped\ntrapezoid,improved,1,2,3,3\n",
            "line 2: stopped: a whole number from 0 to runs − 1",
        ),
        (
            "a.csv",
            "path,mode,x_cm,y_cm,stopped\ntrapezoid,improved,1,2,1\n",
            "line 2: stopped: a whole number from 0 to runs − 1",
        ),
        (
            "a.csv",
            "path,mode,x_cm,y_cm,runs,stopped\ntrapezoid,improved,1,2,4,0.5\n",
            "line 2: stopped: a whole number",
        ),
        (
            "a.csv",
            "path,mode,x_cm,y_cm\ntrapezoid,improved,1,2\ntrapezoid,improved,1,2\n",
            "line 3: trapezoid improved repeats",
        ),
        ("a.csv", "t_s,x_m,y_m\n0,0,0\n1,0,0\n1,0,0\n", "line 4: t_s: 1 s does not increase"),
        ("a.csv", "t_s,x_m,y_m\n0,0,0\n1,0,nan\n", "line 3: y_m: not a finite number"),
        ("a.csv", "t_s,x_m,y_m\n0,0,0\n1,2500,0\n2,0,0\n", "line 3: x_m: 2500 m is beyond"),
        ("a.csv", "t_s,x_m,y_m\n0,0,0\n1,0,0\n", "2 rows: a trajectory needs at least 3"),
        ("a.json", '{"rows": [', "line 1: not valid JSON"),
        ("a.json", '{"rows": [], "laps": 2}', "laps: not a key of a target"),
        ("a.json", '{"rows": []}', "rows: a non-empty list"),
        (
            "a.yaml",
            "rows:\n  - {path: curve, mode: improved, x_cm: 1, y_cm: 2}\n"
            "  - {path: curve, mode: conventional, x_cm: one, y_cm: 2}\n",
            "rows[1].x_cm: a number is needed",
        ),
        (
            "a.yaml",
            "rows:\n  - {path: loop, mode: improved, x_cm: 1, y_cm: 2}\n",
            "rows[0].path: 'loop' is not one of",
        ),
        ("a.yaml", "paths: {loop: {waypoints: [[0, 0]], closed: true}}\nrows: []\n", "paths.loop"),
        ("a.yaml", "rows: [\n", "not valid YAML"),
    ],
)
def test_a_bad_target_is_refused_naming_the_line_or_field(
    tmp_path: Path, name: str, text: str, message: str
) -> None:
    file = _write(tmp_path, name, text)
    with pytest.raises(TargetError) as caught:
        load_target(file)
    assert str(file) in str(caught.value) and message in str(caught.value)


def test_the_command_refuses_a_bad_target_with_exit_2_before_any_run(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    target = _write(tmp_path, "bad.csv", "path,mode,x_cm,y_cm\ntrapezoid,improved,1,oops\n")
    out = tmp_path / "out"
    code = agv_twin(
        [
            "calibrate",
            "--target",
            str(target),
            "--fit",
            "gyro.scale_factor_sigma",
            "--out",
            str(out),
        ]
    )
    assert code == 2
    err = capsys.readouterr().err
    assert "agv-twin calibrate: error:" in err and "line 2: y_cm: not a number" in err
    assert not (out / "runs").exists()
    missing = cli.main(
        ["--target", str(tmp_path / "nowhere.csv"), "--fit", "gyro.scale_factor_sigma"]
    )
    assert missing == 2 and "cannot read it" in capsys.readouterr().err


def _resolve(text: str) -> FitParameter:
    return resolve(FitSpec.parse(text), {}, lambda tree: build_config(tree))


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("gyro.no_such_field", "gyro has no field 'no_such_field'"),
        ("gyro", "a record of fields"),
        ("encoder.counts_per_wheel_rev", "type int cannot be fitted"),
        ("heading_filter.drift_state", "type bool cannot be fitted"),
        ("vehicle.wheel_radius_m", "its limits are open (> 0.0)"),
        ("gyro.scale_factor_sigma=0:0.5", "beyond the field's limits"),
        ("guidance.cruise_speed_m_s=0.1:2", "not valid at 2"),
        ("gyro.scale_factor_sigma=0.1:0", "finite LO < HI"),
        ("gyro.scale_factor_sigma=0:0.1:log", "a log scale needs LO > 0"),
        ("gyro.scale_factor_sigma=a:b", "LO and HI must be numbers"),
        ("gyro..x", "give a field's dotted name"),
    ],
)
def test_a_bad_fit_is_refused_naming_the_field(spec: str, message: str) -> None:
    with pytest.raises(ParameterError) as caught:
        _resolve(spec)
    assert message in str(caught.value)


def test_bounds_come_from_the_field_and_wide_positive_ranges_are_searched_on_a_log_scale() -> None:
    sigma = _resolve("gyro.scale_factor_sigma")
    assert (sigma.low, sigma.high, sigma.log, sigma.bounds_from) == (0.0, 0.1, False, "field")
    assert sigma.start == 0.01
    r = _resolve("heading_filter.r_gyro_angle_rad2=1e-8:1e-4")
    assert r.log and r.bounds_from == "given"
    for u in (0.0, 0.3, 1.0):
        assert r.unit(r.value(u)) == pytest.approx(u)
    assert r.value(0.5) == pytest.approx(1e-6)
