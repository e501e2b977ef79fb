"""``agv-twin calibrate`` on synthetic targets: a twin with hidden values plays the vehicle.

Small settings, so that the whole module takes a few tens of seconds on two quiet cores: a log
of 9 s on a 3 m straight (three parameters and one that does nothing), and a table of one row
on a short loop (one parameter, validated on a held-out row). The straight has no pivot: a
pivot's end varies from run to run, which the mean trajectory over seeds smears
(docs/calibration.md). The hidden twin runs on
seeds of its own (other vehicles than the fit's seeds, as a real vehicle is).
"""

import contextlib
import io
import json
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from calibration import cli, synthetic
from calibration.cli import load_base
from experiments.configfile import load_config
from experiments.runner import Runner
from server.commands import file_scenario_info
from server.settings import ServerSettings, load_scenario_for
from twin import PathConfig
from twin.scenario import build_config

with warnings.catch_warnings():
    warnings.filterwarnings("ignore", message=".*httpx2")
    from fastapi.testclient import TestClient

from server.app import create_app

#: The log's hidden values (the defaults are 0.5 m/s, 0 °/s and 0.6 m/s²) and the bounds
#: searched; nails.placement_sigma_m is fitted too and does nothing in the conventional mode.
HIDDEN_LOG = {
    "guidance.cruise_speed_m_s": (0.4, "0.2:0.7"),
    "gyro.drift.bias_dps": (0.3, "-1:1"),
    "guidance.max_accel_m_s2": (0.3, "0.1:1.5"),
}
DOES_NOTHING = "nails.placement_sigma_m"
BASE_SCENARIO = """\
path: {waypoints: [[0, 0], [3.0, 0]], closed: false}
mode: {heading_filter: false, fuzzy_pid: false, nail_correction: false}
gyro: {turn_on_bias_sigma_dps: 0.02}
"""
LOOP = PathConfig(waypoints=((0.0, 0.0), (2.0, 0.0), (2.0, 1.0), (0.0, 1.0)), closed=True)
HIDDEN_TABLE = {"gyro.turn_on_bias_sigma_dps": 0.1}


@dataclass
class Fit:
    out: Path
    code: int
    stdout: str
    stderr: str
    args: list[str]

    @property
    def record(self) -> dict[str, Any]:
        data: dict[str, Any] = json.loads((self.out / "calibration.json").read_text())
        return data

    def parameter(self, name: str) -> dict[str, Any]:
        (entry,) = [p for p in self.record["parameters"] if p["name"] == name]
        return entry


def _calibrate(args: list[str]) -> tuple[int, str, str]:
    stdout, stderr = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
        code = cli.main(args)
    return code, stdout.getvalue(), stderr.getvalue()


@pytest.fixture(scope="module")
def log_fit(tmp_path_factory: pytest.TempPathFactory) -> Fit:
    root = tmp_path_factory.mktemp("log-fit")
    base = root / "base.yaml"
    base.write_text(BASE_SCENARIO, encoding="utf-8")
    tree, _ = load_base(base)
    hidden = {name: value for name, (value, _) in HIDDEN_LOG.items()}
    log = root / "log.csv"
    synthetic.trajectory(log, tree, hidden, 100, list(np.arange(0.0, 9.0, 0.05)), build_config)
    args = ["--target", str(log), "--scenario", str(base), "--seeds", "5", "--jobs", "2"]
    args += ["--out", str(root / "out"), "--no-progress", "--max-evaluations", "25"]
    for name, (_, bounds) in HIDDEN_LOG.items():
        args += ["--fit", f"{name}={bounds}"]
    args += ["--fit", DOES_NOTHING]
    code, stdout, stderr = _calibrate(args)
    return Fit(root / "out", code, stdout, stderr, args)


def test_a_log_fit_recovers_three_parameters_within_their_reported_uncertainty(
    log_fit: Fit,
) -> None:
    assert log_fit.code == 0, log_fit.stderr
    record = log_fit.record
    assert record["optimiser"]["method"] == "least-squares"
    for name, (hidden, bounds) in HIDDEN_LOG.items():
        entry = log_fit.parameter(name)
        low, high = entry["interval_95"]
        assert entry["identified"], entry
        assert low <= hidden <= high, (name, hidden, entry)
        # An interval as wide as the bounds would contain anything: it must say something.
        span = float(bounds.split(":")[1]) - float(bounds.split(":")[0])
        assert high - low < 0.1 * span, (name, entry)
    objective = record["objective"]
    assert objective["fitted"] < 0.05 * objective["start"]
    assert objective["fitted"] < 1.5  # cm RMS over the log


def test_a_parameter_that_does_nothing_is_warned_of_and_left_alone(log_fit: Fit) -> None:
    entry = log_fit.parameter(DOES_NOTHING)
    assert not entry["identified"] and entry["effect_sigma"] == 0.0
    assert entry["value"] == entry["start"] == 0.003 and entry["sigma"] is None
    said = f"{DOES_NOTHING} does not change the objective within its bounds"
    assert any(said in w for w in log_fit.record["warnings"])
    assert said in log_fit.stderr
    assert said in (log_fit.out / "report.md").read_text()
    scenario = yaml.safe_load((log_fit.out / "scenario.yaml").read_text())
    assert "placement_sigma_m" not in scenario.get("nails", {})
    assert DOES_NOTHING not in scenario["scenario"]["fit"]["parameters"]


def test_resume_recomputes_nothing_and_finds_the_same_fit(log_fit: Fit) -> None:
    first = log_fit.record
    computed = int(log_fit.stdout.rsplit("runs: ", 1)[1].split(" computed")[0])
    assert computed > 0
    code, stdout, _ = _calibrate([*log_fit.args, "--resume"])
    assert code == 0
    assert f"runs: 0 computed, {computed} read from" in stdout
    again = log_fit.record
    assert again["fitted_values"] == first["fitted_values"]
    assert [e["values"] for e in again["history"]] == [e["values"] for e in first["history"]]


def test_the_output_has_the_report_the_figures_and_the_fit(log_fit: Fit) -> None:
    record = log_fit.record
    names = set(record["correlation"]["parameters"])
    assert names == set(HIDDEN_LOG)
    matrix = np.asarray(record["correlation"]["matrix"])
    assert np.allclose(np.diag(matrix), 1.0) and np.allclose(matrix, matrix.T)
    assert len(record["residuals"]) == 2 * record["target"]["points"]
    assert [e["phase"] for e in record["history"]][:3] == ["start", "screen", "screen"]
    report = (log_fit.out / "report.md").read_text()
    assert f"# Calibration {record['id']}" in report and "## Fitted parameters" in report
    for figure in ("objective_history.png", "measured_vs_fitted.png", "trajectory.png"):
        assert (log_fit.out / figure).stat().st_size > 1000
        assert f"]({figure})" in report


def test_the_written_scenario_is_loaded_as_it_is_by_the_service(log_fit: Fit) -> None:
    file = log_fit.out / "scenario.yaml"
    document = yaml.safe_load(file.read_text())
    fit_id = log_fit.record["id"]
    settings = ServerSettings(log_level="warning", scene=False, recordings_dir=log_fit.out / "rec")
    with TestClient(create_app(settings), base_url="http://127.0.0.1") as client:
        before = client.get("/api/sim").json()["scenario"]
        assert before == {"name": "defaults", "origin": "defaults", "fit": None}
        response = client.put("/api/scenario", json=document)
        assert response.status_code == 200, response.text
        status = client.get("/api/sim").json()
        assert status["scenario"]["name"] == document["scenario"]["name"]
        assert status["scenario"]["origin"] == "api"
        assert status["scenario"]["fit"]["id"] == fit_id
        assert status["scenario"]["fit"]["source"] == "log.csv"
        # Each fitted field with its value in the run and the fit's σ, as calibration.json has it.
        view = client.get("/api/views/scenario").json()
        for item in view["fitted"]:
            entry = log_fit.parameter(item["name"])
            assert item["value"] == pytest.approx(entry["value"], rel=1e-12)
            assert item["sigma"] == entry["sigma"] and item["sigma"] > 0.0
        assert {item["name"] for item in view["fitted"]} == set(HIDDEN_LOG)
        assert client.get("/api/path").json()["waypoints"] == [[0, 0], [3, 0]]
        with client.websocket_connect("ws://127.0.0.1/ws/telemetry") as ws:
            hello = ws.receive_json()
            assert hello["type"] == "hello" and hello["status"]["scenario"]["fit"]["id"] == fit_id
        unnamed = client.put("/api/scenario", json={"seed": 3}).json()
        assert unnamed["scenario"] == {"name": "unnamed", "origin": "api", "fit": None}
    # agv-twin serve --config takes it too, and says which it is.
    served = ServerSettings(config_file=file)
    config, _ = load_scenario_for(served)
    fitted = log_fit.record["fitted_values"]
    assert config.guidance.cruise_speed_m_s == fitted["guidance.cruise_speed_m_s"]
    assert config.gyro.drift.bias_dps == fitted["gyro.drift.bias_dps"]
    info = file_scenario_info(served)
    assert info.origin == "file" and info.fit is not None and info.fit.id == fit_id


@pytest.fixture(scope="module")
def table_fit(tmp_path_factory: pytest.TempPathFactory) -> Fit:
    root = tmp_path_factory.mktemp("table-fit")
    paths = {"loop": LOOP}
    with Runner(2, progress=False) as runner:
        for name, mode in (("fit.yaml", "conventional"), ("held_out.yaml", "improved")):
            synthetic.table(
                root / name,
                {},
                HIDDEN_TABLE,
                [("loop", mode)],
                (200, 201, 202, 203),
                build_config,
                runner,
                paths=paths,
            )
    args = ["--target", str(root / "fit.yaml"), "--validate", str(root / "held_out.yaml")]
    args += ["--fit", "gyro.turn_on_bias_sigma_dps=0:1", "--seeds", "3", "--jobs", "2"]
    args += ["--out", str(root / "out"), "--no-progress", "--max-evaluations", "12"]
    code, stdout, stderr = _calibrate(args)
    return Fit(root / "out", code, stdout, stderr, args)


def test_a_table_fit_recovers_the_bias_and_predicts_the_held_out_row(table_fit: Fit) -> None:
    assert table_fit.code == 0, table_fit.stderr
    record = table_fit.record
    assert record["optimiser"]["method"] == "cobyqa"
    entry = table_fit.parameter("gyro.turn_on_bias_sigma_dps")
    low, high = entry["interval_95"]
    assert entry["identified"] and low <= HIDDEN_TABLE["gyro.turn_on_bias_sigma_dps"] <= high
    assert high - low < 0.5, entry  # of a range of 1 °/s
    assert [r["label"] for r in record["residuals"]] == [
        "loop conventional x",
        "loop conventional y",
    ]
    (validation,) = record["validation"]
    assert [r["label"] for r in validation["rows"]] == ["loop improved x", "loop improved y"]
    for row in validation["rows"]:
        assert abs(row["z"]) < 3.0, row
    report = (table_fit.out / "report.md").read_text()
    assert "## Validation on" in report and "(validation.png)" in report


def test_a_table_fit_scenario_feeds_the_experiments(table_fit: Fit) -> None:
    file = table_fit.out / "scenario.yaml"
    document = yaml.safe_load(file.read_text())
    assert "path" not in document and "mode" not in document  # each experiment chooses them
    config, overrides = load_config(file)
    fitted = table_fit.record["fitted_values"]["gyro.turn_on_bias_sigma_dps"]
    assert config.gyro.turn_on_bias_sigma_dps == fitted
    assert "scenario" not in overrides
