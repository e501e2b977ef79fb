"""Long runs and changes mid-run, in small form: the deviation measured against the plan, the
silent-loss watch, a few laps of each profile, the correction switched on mid-run, a drift step,
and the new studies' JSON on any number of processes.

The measured figures, at the issue's sizes, are in docs/reproduction.md.
"""

import json
import math
from pathlib import Path
from typing import Any

import pytest

from experiments import main
from experiments.drive import MAX_OFFSET, X_DEV, Y_DEV, SilentLossWatch, drive
from experiments.endurance import path_configs
from experiments.midrun import SwitchRun, drift_step, switch_on, switch_summary
from twin import ModeConfig, PathConfig, Twin, TwinConfig
from twin import Path as PlannedPath

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _run(*argv: str | Path) -> int:
    return main([str(a) for a in argv])


def _load(file: Path) -> dict[str, Any]:
    data: dict[str, Any] = json.loads(file.read_text(encoding="utf-8"))
    return data


# ------------------------------------------------------------------- the deviation measured


def test_the_deviation_is_the_twins_own_where_its_search_holds() -> None:
    config = TwinConfig.ideal(path=PathConfig(preset="curve"))
    result = drive(config, 1)
    twin = Twin(config, 1)
    while not (snap := twin.advance(config.rates.guidance_every)).finished:
        pass
    metrics = snap.metrics
    figures = result.figures
    assert figures["tracking_reseated"] == 0
    assert figures[X_DEV] == figures["mean_abs_x_dev_m"] == metrics.mean_abs_x_dev_m
    assert figures[Y_DEV] == figures["mean_abs_y_dev_m"] == metrics.mean_abs_y_dev_m
    assert figures[MAX_OFFSET] == figures["max_cross_track_m"] == metrics.max_cross_track_m
    lap = result.laps[0]
    assert lap["plan_mean_abs_x_dev_m"] == lap["mean_abs_x_dev_m"] == metrics.mean_abs_x_dev_m


def test_a_lap_closed_decimetres_off_is_measured_against_the_plan() -> None:
    """The conventional mode closes its first lap some 20 cm off the start; the next lap is
    measured against the leg the vehicle drives, not the one it came in on."""
    config = TwinConfig(mode=ModeConfig.conventional())
    result = drive(config, 0, trace=True, laps=2)
    trace = result.trace
    assert trace is not None and result.figures["laps"] == 2
    path = PlannedPath(config.path)
    for x, y, offset in zip(trace.true_x_m, trace.true_y_m, trace.cross_track_m, strict=True):
        near = path.nearest(float(x), float(y))
        assert abs(offset) == pytest.approx(math.hypot(x - near.x, y - near.y), abs=1e-3)
    assert result.figures[MAX_OFFSET] < 0.5
    assert result.figures["max_cross_track_m"] == result.figures[MAX_OFFSET]


def test_a_many_lap_run_gives_the_same_figures_from_the_twin_and_the_experiment() -> None:
    """Three laps of the conventional mode, decimetres off by the end and re-seated many times:
    the twin's own metrics and the experiment's are the same reference, to the last bit."""
    config = TwinConfig(mode=ModeConfig.conventional())
    result = drive(config, 2, laps=3)
    figures = result.figures
    assert figures["laps"] == 3 and figures["tracking_reseated"] > 0
    assert figures[X_DEV] == figures["mean_abs_x_dev_m"]
    assert figures[Y_DEV] == figures["mean_abs_y_dev_m"]
    assert figures[MAX_OFFSET] == figures["max_cross_track_m"]
    for lap in result.laps:
        assert lap["plan_mean_abs_x_dev_m"] == lap["mean_abs_x_dev_m"]
        assert lap["plan_mean_abs_y_dev_m"] == lap["mean_abs_y_dev_m"]
        assert lap["plan_max_offset_m"] == lap["max_cross_track_m"]


def test_the_silent_loss_watch() -> None:
    watch = SilentLossWatch(capture_m=0.065, grace_s=1.0)
    samples = [(0.0, "locked", 0.01), (1.0, "locked", 0.07), (1.5, "locked", 0.08)]
    samples += [(1.9, "degraded", 0.09), (2.0, "locked", 0.07), (3.1, "locked", 0.07)]
    samples += [(3.5, "locked", 0.07), (4.0, "lost", 0.2), (5.0, "locked", 0.02)]
    counted = [watch.sample(t, state, offset) for t, state, offset in samples]
    # The first episode ends within its grace (the state left locked); the second outlasts it.
    assert counted == [False, False, False, False, False, True, False, False, False]
    assert watch.episodes == 2 and watch.silent == 1
    assert watch.longest_s == pytest.approx(1.5)
    assert watch.worst_locked_m == pytest.approx(0.08)
    unknown = SilentLossWatch(capture_m=None, grace_s=1.0)
    assert not unknown.sample(0.0, "locked", 1.0) and unknown.episodes == 0


# ---------------------------------------------------------------------------- long runs


@pytest.mark.parametrize("path", ["trapezoid", "waypoint loop"])
def test_the_extended_profile_holds_for_laps(path: str) -> None:
    config = path_configs(TwinConfig())[path]
    for seed in (0, 1):
        figures = drive(config, seed, laps=2).figures
        assert figures["completed"] and figures["laps"] == 2
        assert figures["stalls"] == 0 and figures["silent_losses"] == 0
        assert figures["line_lost"] == 0
        assert figures[MAX_OFFSET] <= 0.05


def test_the_paper_profile_stops_with_the_alarm_not_silently() -> None:
    """The paper's method on the trapezoid: without a heading fix the estimate's uncertainty
    across the path outgrows the bar's capture range after the first corner, the line is lost
    and the vehicle stops with the alarm raised, which ends the run."""
    figures = drive(TwinConfig(profile="paper"), 0).figures
    assert figures["stopped_by_alarm"] and not figures["completed"]
    assert figures["line_lost"] >= 1 and figures["silent_losses"] == 0
    assert figures["laps"] == 0 and figures["time_lost_s"] > 0.0


# ---------------------------------------------------------------------- changes mid-run


def test_switched_on_within_reach_the_vehicle_is_back_within_a_lap() -> None:
    config = TwinConfig(mode=ModeConfig.improved())
    run = switch_on(config, 0, 3.0)
    assert run.in_reach and run.first_fix_after_s < 5.0
    assert run.max_first_lap_m <= 0.05 and run.max_second_lap_m <= 0.05
    assert not run.line_lost and not run.silent_loss and run.end_state == "locked"


def test_the_switch_summary_counts_runs_met_and_settled_within_a_lap() -> None:
    """Met: within 5 cm over the lap from the first fix; settled: over the lap after it. A run
    that lost the line is neither; one beyond the bar's reach is not counted."""

    def run(
        seed: int, first: float, second: float, lost: bool = False, off: float = 0.02
    ) -> SwitchRun:
        return SwitchRun(
            seed,
            6.0,
            off,
            0.045,
            1.0,
            off,
            first,
            second,
            lost,
            lost,
            False,
            0.0,
            "lost" if lost else "locked",
        )

    summary = switch_summary(
        [
            run(0, 0.03, 0.01),
            run(1, 0.058, 0.012),  # switched on 4.5 cm off: above 5 cm as it steers back
            run(2, 0.09, 0.0, lost=True),
            run(3, 0.2, 0.01, off=0.08),  # beyond the reach
        ]
    )
    assert summary["in_reach"] == 3 and summary["met"] == 1 and summary["settled"] == 2
    assert [r["seed"] for r in summary["not_met"]] == [1, 2]


def test_switched_on_beyond_reach_the_line_is_lost_with_the_alarm() -> None:
    run = switch_on(TwinConfig(mode=ModeConfig.improved()), 9, 15.0)  # 12.5 cm off
    assert not run.in_reach
    assert run.line_lost and run.stopped_by_alarm and not run.silent_loss


def test_a_drift_step_keeps_the_line_or_stops_the_vehicle() -> None:
    """0.5 °/s at t = 15 s on the realistic floor: seeds 0, 4 and 6 keep the line (on seed 6 the
    nails after the step are read 30–40 mm off, beyond the differential's extremum, which the
    normalised difference reads); 1 °/s on seed 6 is learnt too slowly and the line is lost:
    the vehicle stops with the alarm raised, within the grace of a silent loss."""
    config = TwinConfig()
    for seed in (0, 4, 6):
        kept = drift_step(config, seed)
        assert not kept.line_lost and kept.max_after_step_m < 0.065
    lost = drift_step(config, 6, step_dps=1.0)
    assert lost.line_lost and lost.stopped_by_alarm and not lost.silent_loss
    assert lost.longest_beyond_capture_locked_s < 1.0


# ----------------------------------------------------------- the same JSON on any --jobs


@pytest.mark.parametrize(
    ("name", "args"),
    [
        ("midrun", ["--switch-times", "2,12", "--profile", "extended"]),
        ("consistency", ["--paths", "trapezoid", "--profile", "extended"]),
    ],
)
def test_the_new_studies_give_the_same_json_on_any_number_of_jobs(
    tmp_path: Path, name: str, args: list[str]
) -> None:
    for jobs in ("1", "2"):
        out = tmp_path / jobs
        code = _run(name, "--seeds", "2", *args, "--jobs", jobs, "--out", out, "--no-progress")
        assert code == 0
    one = (tmp_path / "1" / f"{name}.json").read_bytes()
    assert one == (tmp_path / "2" / f"{name}.json").read_bytes()
    for png in (tmp_path / "1").glob("*.png"):
        assert png.read_bytes()[:8] == PNG_MAGIC
    if name == "midrun":
        data = _load(tmp_path / "1" / "midrun.json")
        assert data["switch_times_s"] == [2.0, 12.0]
        assert "--switch-times 2,12" in data["command"]
        assert {"midrun_switch.png", "midrun_drift_step.png"} <= {
            p.name for p in (tmp_path / "1").glob("*.png")
        }


def test_bad_switch_times_are_refused(capsys: pytest.CaptureFixture[str]) -> None:
    assert _run("midrun", "--switch-times", "0") == 2
    assert "--switch-times 0" in capsys.readouterr().err
    assert _run("midrun", "--switch-times", "a,b") == 2
