"""``agv-twin experiment … --record DIR``: one MCAP file per seed, path and mode."""

import json
from pathlib import Path

from mcap.reader import make_reader

from experiments.cli import main
from experiments.drive import drive
from twin import ModeConfig, PathConfig, TwinConfig


def test_record_writes_one_file_per_seed_and_mode(tmp_path: Path) -> None:
    out, record = tmp_path / "out", tmp_path / "rec"
    argv = ["table3", "--seeds", "2", "--paths", "curve", "--jobs", "1", "--no-progress"]
    assert main([*argv, "--out", str(out), "--record", str(record)]) == 0
    names = sorted(p.name for p in record.iterdir())
    assert names == [
        "curve-conventional-seed0.mcap",
        "curve-conventional-seed1.mcap",
        "curve-improved-seed0.mcap",
        "curve-improved-seed1.mcap",
    ]
    with (record / "curve-improved-seed1.mcap").open("rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        schemas = {s.name for s in summary.schemas.values()}
        assert {
            "foxglove.FrameTransforms",
            "foxglove.PoseInFrame",
            "foxglove.SceneUpdate",
        } <= schemas
        counts = {
            c.topic: summary.statistics.channel_message_counts[c.id]
            for c in summary.channels.values()
        }
        assert counts["/main/tf"] == counts["/main/telemetry"] > 100
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
        assert metadata["run-1"]["seed"] == "1" and metadata["run-1"]["mode"] == "improved"
        stamps, last = [], None
        for _schema, _channel, message in reader.iter_messages(topics=["/main/telemetry"]):
            last = json.loads(message.data)
            stamps.append(message.log_time)
            assert message.log_time == round(last["t_s"] * 1e9)
        assert stamps == sorted(stamps) and last is not None and last["finished"] is True
    # The recorded run is the experiment's run: the same figures at its end.
    config = TwinConfig().model_copy(
        update={"path": PathConfig(preset="curve"), "mode": ModeConfig.improved()}
    )
    figures = drive(config, 1).figures
    assert last["metrics"]["mean_abs_x_dev_m"] == figures["mean_abs_x_dev_m"]
    assert last["metrics"]["mean_abs_y_dev_m"] == figures["mean_abs_y_dev_m"]
