"""The view cursor: ``PUT /api/views/cursor`` makes the 3-D scene replay a recording at an
instant, ``DELETE`` (or the recording's deletion) brings the live twin back; the route is a
write like the others (token, Origin, content type, rate)."""

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient

from server.app import create_app
from server.scene import TRAIL_SPACING_M
from server.settings import ServerSettings
from tests.server.conftest import free_port, local_client, wait_for

TOKEN = "s3cret-token-for-tests"


@pytest.fixture
def with_scene(tmp_path: Path) -> Iterator[TestClient]:
    """An app with its viser scene (on a free port), recording to ``tmp_path``, at 4×."""
    settings = ServerSettings(
        log_level="warning",
        scene=True,
        viser_port=free_port(),
        recordings_dir=tmp_path,
        speed=4.0,
    )
    with local_client(create_app(settings)) as client:
        yield client


def scene_of(client: TestClient) -> Any:
    return client.app.state.runtime.scene.scene  # type: ignore[attr-defined]


def record(client: TestClient, seconds: float) -> dict[str, Any]:
    started = client.post("/api/recordings").json()
    t0 = client.get("/api/sim").json()["t_s"]
    wait_for(lambda: client.get("/api/sim").json()["t_s"] > t0 + seconds, what="a recording")
    stopped: dict[str, Any] = client.post(f"/api/recordings/{started['id']}/stop").json()
    assert stopped["state"] == "finished"
    return stopped


def recorded_mains(client: TestClient, rid: str, t_s: float) -> list[dict[str, Any]]:
    """The main twin's recorded telemetry messages up to ``t_s``, oldest first."""
    page = client.get(f"/api/recordings/{rid}/frames?to_s={t_s + 1e-6}&twin=main&limit=5000")
    return [f for f in page.json()["frames"] if f["topic"] == "/main/telemetry"]


def recorded_main(client: TestClient, rid: str, t_s: float) -> tuple[float, dict[str, Any]]:
    """The main twin's last recorded telemetry frame at or before ``t_s``, and its time."""
    last = recorded_mains(client, rid, t_s)[-1]
    return last["time_s"], last["frame"]


def test_the_scene_follows_the_cursor_and_comes_back_to_live(with_scene: TestClient) -> None:
    client = with_scene
    scene = scene_of(client)
    rec = record(client, 2.0)
    rid, start, end = rec["id"], rec["start_t_s"], rec["end_t_s"]
    assert client.get("/api/views/cursor").json() is None

    t = start + 0.6 * (end - start)
    put = client.put("/api/views/cursor", json={"recording": rid, "t_s": t})
    assert put.status_code == 200, put.text
    assert put.json()["recording"] == rid and put.json()["t_s"] == t
    shown = wait_for(
        lambda: (
            client.get("/api/views/cursor").json()["shown_t_s"] is not None
            and client.get("/api/views/cursor").json()
        ),
        what="the recording read",
    )
    time_s, frame = recorded_main(client, rid, t)
    assert shown["shown_t_s"] == pytest.approx(time_s)
    true_xy = (frame["true_pose"]["x_m"], frame["true_pose"]["y_m"])
    assert shown["shown_true_xy"] == pytest.approx(true_xy)
    assert np.allclose(scene.node("/agv").position[:2], true_xy, atol=1e-6)
    assert (
        scene.replaying and "REPLAY" in scene.markdown("replay") and rid in scene.markdown("replay")
    )
    # The true trail is drawn from the frames recorded up to the instant shown, not beyond it:
    # it starts at the first one, every point is one of them, and it ends at the one shown.
    # (How many frames a second of driving was recorded in depends on the machine's load.)
    recorded = np.array(
        [
            (m["frame"]["true_pose"]["x_m"], m["frame"]["true_pose"]["y_m"])
            for m in recorded_mains(client, rid, t)
        ]
    )
    trail = np.asarray(scene.node("/trails/true").points)[:, :2]
    assert len(trail) >= 2
    assert np.allclose(trail[0], recorded[0], atol=1e-5)
    gaps = np.hypot(*(trail[:, None, :] - recorded[None, :, :]).transpose(2, 0, 1))
    assert gaps.min(axis=1).max() <= 1e-5
    assert np.hypot(*(trail[-1] - true_xy)) <= TRAIL_SPACING_M + 1e-5

    # A later cursor on the same recording is drawn at once (no reading again).
    t2 = start + 0.2 * (end - start)
    again = client.put("/api/views/cursor", json={"recording": rid, "t_s": t2}).json()
    time_2, frame_2 = recorded_main(client, rid, t2)
    assert again["shown_t_s"] == pytest.approx(time_2)
    xy_2 = (frame_2["true_pose"]["x_m"], frame_2["true_pose"]["y_m"])
    assert np.allclose(scene.node("/agv").position[:2], xy_2, atol=1e-6)

    # Live again: the label goes, the vehicle follows the twin.
    assert client.delete("/api/views/cursor").status_code == 200
    assert client.get("/api/views/cursor").json() is None
    assert not scene.replaying and scene.markdown("replay") == ""

    def live_pose_shown() -> bool:
        state = client.get("/api/state").json()
        where = scene.node("/agv").position[:2]
        return bool(
            np.hypot(*(where - [state["true_pose"]["x_m"], state["true_pose"]["y_m"]])) < 0.05
        )

    wait_for(live_pose_shown, what="the live vehicle")

    # Deleting the recording replayed brings the live twin back too.
    assert client.put("/api/views/cursor", json={"recording": rid, "t_s": t}).status_code == 200
    assert client.delete(f"/api/recordings/{rid}").status_code == 200
    wait_for(lambda: client.get("/api/views/cursor").json() is None, what="back to live")
    wait_for(lambda: not scene.replaying, what="the scene live")


def test_the_cursor_is_validated(with_scene: TestClient) -> None:
    client = with_scene
    missing = client.put("/api/views/cursor", json={"recording": "nope", "t_s": 0.0})
    assert missing.status_code == 404
    for body in (
        {"recording": "../x", "t_s": 0.0},
        {"recording": "nope", "t_s": -1.0},
        {"recording": "nope"},
        {"recording": "nope", "t_s": 1.0, "extra": 1},
    ):
        assert client.put("/api/views/cursor", json=body).status_code == 422, body
    started = client.post("/api/recordings").json()
    busy = client.put("/api/views/cursor", json={"recording": started["id"], "t_s": 0.0})
    assert busy.status_code == 409
    client.post(f"/api/recordings/{started['id']}/stop")
    rec = client.get("/api/recordings").json()["recordings"][0]
    for t in (rec["end_t_s"] + 1.0, max(rec["start_t_s"] - 1.0, 0.0) if rec["start_t_s"] else None):
        if t is None:
            continue
        late = client.put("/api/views/cursor", json={"recording": rec["id"], "t_s": t})
        assert late.status_code == 422, late.text
        assert late.json()["errors"][0]["field"] == "t_s"
    assert client.get("/api/views/cursor").json() is None
    # Nothing to do when live already.
    assert client.delete("/api/views/cursor").status_code == 200


def test_without_a_scene_the_cursor_is_refused(client: TestClient) -> None:
    assert client.get("/api/views/cursor").json() is None
    refused = client.put("/api/views/cursor", json={"recording": "nope", "t_s": 0.0})
    assert refused.status_code == 409 and "--no-scene" in refused.json()["detail"]
    assert client.delete("/api/views/cursor").status_code == 200  # live already


def test_the_cursor_is_a_write_like_the_others(tmp_path: Path) -> None:
    settings = ServerSettings(
        log_level="warning", token=TOKEN, recordings_dir=tmp_path, rest_write_burst=3
    )
    body = {"recording": "nope", "t_s": 0.0}
    auth = {"Authorization": f"Bearer {TOKEN}"}
    with local_client(create_app(settings)) as client:
        for method in ("PUT", "DELETE"):
            refused = client.request(method, "/api/views/cursor", json=body)
            assert refused.status_code == 401, refused.text
        foreign = client.put(
            "/api/views/cursor", json=body, headers={**auth, "Origin": "http://evil.example"}
        )
        assert foreign.status_code == 403
        host = client.put("/api/views/cursor", json=body, headers={**auth, "Host": "evil.example"})
        assert host.status_code == 400
        text = client.put(
            "/api/views/cursor",
            content=b'{"recording": "nope", "t_s": 0}',
            headers={**auth, "Content-Type": "text/plain"},
        )
        assert text.status_code == 415
        answers = [
            client.put("/api/views/cursor", json=body, headers=auth).status_code for _ in range(8)
        ]
        assert 429 in answers
        assert client.get("/api/views/cursor").json() is None  # reading stays open


def test_each_run_of_a_recording_is_drawn_on_its_own_path(with_scene: TestClient) -> None:
    """A recording across a path change: at an instant of each run the scene draws that run's
    path (rebuilt from the recording's metadata), whatever the live twin drives meanwhile."""
    client = with_scene
    scene = scene_of(client)
    started = client.post("/api/recordings").json()
    t0 = client.get("/api/sim").json()["t_s"]
    wait_for(lambda: client.get("/api/sim").json()["t_s"] > t0 + 1.0, what="the first run")
    trapezoid = np.asarray(scene.node("/path").points).copy()
    assert client.put("/api/path", json={"preset": "curve"}).status_code == 200
    wait_for(lambda: client.get("/api/sim").json()["t_s"] > 1.0, what="the second run")
    rec = client.post(f"/api/recordings/{started['id']}/stop").json()
    curve = np.asarray(scene.node("/path").points).copy()
    assert trapezoid.shape != curve.shape or not np.allclose(trapezoid, curve)
    assert client.put("/api/path", json={"preset": "trapezoid"}).status_code == 200

    def shows(t_s: float, path: Any) -> bool:
        put = client.put("/api/views/cursor", json={"recording": rec["id"], "t_s": t_s})
        assert put.status_code == 200, put.text
        drawn = np.asarray(scene.node("/path").points)
        shown = client.get("/api/views/cursor").json()["shown_t_s"] is not None
        return shown and drawn.shape == path.shape and bool(np.allclose(drawn, path))

    wait_for(lambda: shows(rec["end_t_s"], curve), what="the curve at the end")
    assert shows(rec["start_t_s"] + 0.2, trapezoid)
    assert shows(rec["end_t_s"], curve)
    client.delete("/api/views/cursor")
    wait_for(lambda: np.allclose(np.asarray(scene.node("/path").points), trapezoid), what="live")
