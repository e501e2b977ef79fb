"""The REST API under TestClient: what each endpoint answers, and every bad input refused.

A refusal is a 4xx whose body names the field and the reason, and it changes nothing: the path,
the mode, the faults, the speed and the run are what they were, and the run goes on (it is not
restarted).
"""

import json
import math
from collections.abc import Iterator
from typing import Any

import pytest

from server.app import create_app
from server.schemas import TelemetryFrame
from server.settings import ServerSettings
from tests.server.conftest import TestClient, local_client, observable, wait_for


@pytest.fixture(scope="module")
def shared() -> Iterator[TestClient]:
    """One app for the many bad-input cases (each checks that it changed nothing)."""
    with local_client(create_app(ServerSettings(log_level="warning"))) as test_client:
        yield test_client


def test_state_is_a_telemetry_frame(client: TestClient) -> None:
    state = client.get("/api/state")
    assert state.status_code == 200
    assert state.headers["content-type"] == "application/json"
    frame = TelemetryFrame.model_validate(state.json())
    assert frame.type == "telemetry" and frame.twin == "main"
    assert frame.mode.name == "improved"
    later = wait_for(lambda: (s := client.get("/api/state").json())["seq"] > frame.seq and s)
    assert later["t_s"] >= frame.t_s


def test_presets_and_path(client: TestClient) -> None:
    presets = {p["name"]: p for p in client.get("/api/paths").json()}
    assert set(presets) == {"trapezoid", "curve"}
    assert presets["trapezoid"]["closed"] is True
    assert presets["trapezoid"]["length_m"] == pytest.approx(6 + 2 * math.sqrt(5))
    path = client.get("/api/path").json()
    assert path["preset"] == "trapezoid"
    assert path["waypoints"] == presets["trapezoid"]["waypoints"]
    assert path["nail_spacing_m"] == 1.0 and len(path["nails"]) == 11

    curve = client.put("/api/path", json={"preset": "curve", "nail_spacing_m": 2.0}).json()
    assert curve["preset"] == "curve" and curve["closed"] is False
    assert curve["nail_spacing_m"] == 2.0
    assert curve["run"] == path["run"] + 1 and curve["path_rev"] == path["path_rev"] + 1

    nails = [[0.5, 0.0], [1.5, 0.0], [2.0, 1.5]]
    custom = client.put(
        "/api/path",
        json={"waypoints": [[0, 0], [3, 0], [3, 3]], "closed": True, "nails": nails},
    ).json()
    assert custom["preset"] is None and custom["nails"] == nails
    assert custom["nail_spacing_m"] is None
    assert client.get("/api/path").json() == custom


def test_mode(client: TestClient) -> None:
    assert client.get("/api/mode").json()["name"] == "improved"
    conventional = client.put("/api/mode", json={"mode": "conventional"}).json()
    assert conventional == {
        "name": "conventional",
        "heading_filter": False,
        "fuzzy_pid": False,
        "nail_correction": False,
    }
    # Switches apply over the current mode, or over a named one.
    one = client.put("/api/mode", json={"nail_correction": True}).json()
    assert one["name"] == "custom" and one["nail_correction"] and not one["fuzzy_pid"]
    two = client.put("/api/mode", json={"mode": "improved", "fuzzy_pid": False}).json()
    assert two["name"] == "custom" and two["heading_filter"] and not two["fuzzy_pid"]
    assert client.get("/api/mode").json() == two
    wait_for(lambda: client.get("/api/state").json()["mode"] == two)


def test_gyro_drift(client: TestClient) -> None:
    faults = client.get("/api/faults").json()
    assert faults["kinds"] == ["gyro-drift"] and faults["gyro_drift"]["active"] is False
    set_ = client.put("/api/faults/gyro-drift", json={"bias_dps": 1.5}).json()
    assert set_["gyro_drift"]["active"] and set_["gyro_drift"]["bias_dps"] == 1.5
    assert set_["gyro_drift"]["since_t_s"] >= 0.0
    state = client.get("/api/state").json()
    assert state["faults"]["injected_drift_rad_s"] == pytest.approx(math.radians(1.5))
    cleared = client.delete("/api/faults/gyro-drift").json()
    assert cleared["gyro_drift"] == {
        "bias_dps": 0.0,
        "ramp_dps_per_s": 0.0,
        "active": False,
        "since_t_s": None,
    }


def test_sim_controls(client: TestClient) -> None:
    paused = client.post("/api/sim/pause").json()
    assert paused["state"] == "paused" and paused["paused"]
    assert client.post("/api/sim/pause").json() == client.get("/api/sim").json()  # idempotent
    step = client.post("/api/sim/step", json={"steps": 100}).json()
    assert step["step"] == paused["step"] + 100
    assert step["t_s"] == pytest.approx(paused["t_s"] + 0.1)
    assert client.get("/api/state").json()["step"] == step["step"]  # read after write
    reset = client.post("/api/sim/reset").json()
    assert reset["step"] == 0 and reset["seed"] == paused["seed"]
    assert reset["run"] == paused["run"] + 1 and reset["state"] == "paused"
    reseeded = client.post("/api/sim/reset", json={"seed": 42}).json()
    assert reseeded["seed"] == 42
    speed = client.put("/api/sim/speed", json={"speed": 0.1}).json()
    assert speed["speed"] == 0.1
    resumed = client.post("/api/sim/resume").json()
    assert resumed["state"] == "running"
    wait_for(lambda: client.get("/api/sim").json()["step"] > 0)


def test_events_with_cursor(client: TestClient) -> None:
    first = client.get("/api/events").json()
    client.put("/api/mode", json={"mode": "conventional"})
    client.put("/api/faults/gyro-drift", json={"bias_dps": 1.0})
    client.post("/api/sim/pause")
    page = client.get(f"/api/events?since={first['next']}").json()
    # The switch to conventional also turns the guide line off: its event is tested below.
    kinds = [e["kind"] for e in page["events"] if e["type"] == "event" and e["kind"] != "line"]
    assert kinds == ["mode", "fault", "sim"]
    ids = [e["id"] for e in page["events"]]
    assert ids == sorted(ids) and ids[0] == first["next"] + 1
    assert page["next"] == ids[-1] and page["truncated"] is False
    assert client.get(f"/api/events?since={page['next']}").json()["events"] == []
    limited = client.get(f"/api/events?since={first['next']}&limit=1").json()
    assert len(limited["events"]) == 1 and limited["next"] == ids[0]


def test_metrics(client: TestClient) -> None:
    metrics = client.get("/api/metrics").json()["main"]
    assert metrics["twin"] == "main" and metrics["mode"]["name"] == "improved"
    assert {"mean_abs_x_dev_m", "mean_abs_y_dev_m", "heading_rms_error_rad", "laps"} <= set(
        metrics["metrics"]
    )


def test_health(client: TestClient) -> None:
    health = client.get("/healthz").json()
    assert health["status"] == "ok"
    assert health["loop"]["state"] == "running"
    assert health["loop"]["lag_s"] >= 0.0
    wait_for(lambda: client.get("/healthz").json()["loop"]["ticks"] > 10)


def test_health_shows_the_guide_line(client: TestClient) -> None:
    navigation = client.get("/healthz").json()["navigation"]
    assert navigation["twin"] == "main" and navigation["nail_correction"] is True
    line = navigation["line"]
    assert line["state"] in ("locked", "degraded")
    assert line["response"] == "none" and line["missed_in_row"] >= 0
    assert 0.0 <= line["cross_sigma_m"] < 0.1
    assert navigation["stalled"] is False


def test_the_guide_line_is_in_every_frame_and_its_changes_are_events(client: TestClient) -> None:
    frame = client.get("/api/state").json()
    assert frame["navigation"]["line"]["state"] in ("locked", "degraded")
    assert frame["navigation"]["stalled"] is False
    since = client.get("/api/events").json()["next"]
    client.put("/api/mode", json={"mode": "conventional"})
    wait_for(lambda: client.get("/api/state").json()["navigation"]["line"]["state"] == "off")
    client.put("/api/mode", json={"mode": "improved"})

    def line_events() -> list[dict[str, Any]]:
        page = client.get(f"/api/events?since={since}").json()
        return [e for e in page["events"] if e["type"] == "event" and e["kind"] == "line"]

    changes = wait_for(lambda: len(found := line_events()) >= 2 and found)
    assert changes[0]["data"]["state"] == "off" and changes[0]["twin"] == "main"
    switched_on = changes[1]["data"]
    assert switched_on["previous"] == "off" and switched_on["state"] == "degraded"
    assert switched_on["reason"] == "nail correction switched on"
    assert changes[1]["t_s"] >= changes[0]["t_s"]
    # The fresh fix window closes at the next nails.
    wait_for(lambda: client.get("/api/state").json()["navigation"]["line"]["state"] == "locked")


def test_ws_schema_is_published_and_versioned(client: TestClient) -> None:
    schema = client.get("/api/schema/ws").json()
    assert schema["version"] == 2 and schema["$id"].endswith(":v2")
    server = schema["$defs"]["ServerMessage"]
    assert set(server["discriminator"]["mapping"]) == {
        "hello",
        "telemetry",
        "nail",
        "event",
        "ack",
        "error",
    }
    client_side = schema["$defs"]["ClientMessage"]
    from server.commands import COMMANDS

    assert set(client_side["discriminator"]["mapping"]) == set(COMMANDS)


def test_openapi_lists_the_endpoints(client: TestClient) -> None:
    paths = client.get("/openapi.json").json()["paths"]
    for path in (
        "/api/state",
        "/api/paths",
        "/api/path",
        "/api/mode",
        "/api/faults",
        "/api/faults/gyro-drift",
        "/api/sim/pause",
        "/api/sim/resume",
        "/api/sim/step",
        "/api/sim/reset",
        "/api/sim/speed",
        "/api/events",
        "/api/metrics",
        "/api/schema/ws",
        "/healthz",
    ):
        assert path in paths, path


# ------------------------------------------------------------------------------ bad input

RAW = "raw"  # the body is sent as these bytes, as it is


def points(n: int) -> list[list[float]]:
    return [[0.001 * i, 0.0] for i in range(n)]


BAD: list[tuple[str, str, str, Any, int, str]] = [
    # (case, method, url, body, status, field)
    ("nan", "PUT", "/api/path", (RAW, '{"waypoints": [[0, 0], [NaN, 1]]}'), 422, "waypoints.1.0"),
    (
        "inf",
        "PUT",
        "/api/path",
        (RAW, '{"waypoints": [[0, 0], [1, -Infinity]]}'),
        422,
        "waypoints.1.1",
    ),
    ("overflow", "PUT", "/api/faults/gyro-drift", (RAW, '{"bias_dps": 1e999}'), 422, "bias_dps"),
    ("nan speed", "PUT", "/api/sim/speed", (RAW, '{"speed": NaN}'), 422, "speed"),
    (
        "nan nail",
        "PUT",
        "/api/path",
        (RAW, '{"preset": "curve", "nails": [[NaN, 0]]}'),
        422,
        "nails.0.0",
    ),
    ("one point", "PUT", "/api/path", {"waypoints": [[0, 0]]}, 422, "waypoints"),
    (
        "closed two",
        "PUT",
        "/api/path",
        {"waypoints": [[0, 0], [1, 0]], "closed": True},
        422,
        "waypoints",
    ),
    ("repeated", "PUT", "/api/path", {"waypoints": [[0, 0], [1, 0], [1, 0]]}, 422, "waypoints"),
    ("zero length", "PUT", "/api/path", {"waypoints": [[2, 2], [2, 2]]}, 422, "waypoints"),
    (
        "closed repeats first",
        "PUT",
        "/api/path",
        {"waypoints": [[0, 0], [1, 0], [1, 1], [0, 0]], "closed": True},
        422,
        "waypoints",
    ),
    ("too many points", "PUT", "/api/path", {"waypoints": points(20_000)}, 422, "waypoints"),
    ("huge coordinate", "PUT", "/api/path", {"waypoints": [[0, 0], [1e9, 0]]}, 422, "waypoints"),
    ("unknown preset", "PUT", "/api/path", {"preset": "circle"}, 422, "preset"),
    (
        "preset and waypoints",
        "PUT",
        "/api/path",
        {"preset": "curve", "waypoints": [[0, 0], [1, 0]]},
        422,
        "waypoints",
    ),
    ("no path", "PUT", "/api/path", {}, 422, "preset"),
    ("preset closed", "PUT", "/api/path", {"preset": "curve", "closed": True}, 422, "preset"),
    ("unknown field", "PUT", "/api/path", {"preset": "curve", "colour": "red"}, 422, "colour"),
    (
        "spacing and list",
        "PUT",
        "/api/path",
        {"preset": "curve", "nail_spacing_m": 1.0, "nails": [[0, 0]]},
        422,
        "nails",
    ),
    (
        "zero spacing",
        "PUT",
        "/api/path",
        {"preset": "curve", "nail_spacing_m": 0.0},
        422,
        "nail_spacing_m",
    ),
    (
        "repeated nails",
        "PUT",
        "/api/path",
        {"preset": "curve", "nails": [[1, 0], [1, 0]]},
        422,
        "nails",
    ),
    ("far nail", "PUT", "/api/path", {"preset": "curve", "nails": [[0, 5000]]}, 422, "nails.0.1"),
    (
        "too many nails",
        "PUT",
        "/api/path",
        {"preset": "curve", "nails": points(20_000)},
        422,
        "nails",
    ),
    ("waypoints string", "PUT", "/api/path", {"waypoints": "abc"}, 422, "waypoints"),
    (
        "coordinate string",
        "PUT",
        "/api/path",
        {"waypoints": [[0, 0], [1, "2"]]},
        422,
        "waypoints.1.1",
    ),
    ("triple", "PUT", "/api/path", {"waypoints": [[0, 0, 0], [1, 0, 0]]}, 422, "waypoints.0"),
    (
        "closed string",
        "PUT",
        "/api/path",
        {"waypoints": [[0, 0], [1, 0], [0, 1]], "closed": "yes"},
        422,
        "closed",
    ),
    ("unknown mode", "PUT", "/api/mode", {"mode": "turbo"}, 422, "mode"),
    ("custom mode", "PUT", "/api/mode", {"mode": "custom"}, 422, "mode"),
    ("empty mode", "PUT", "/api/mode", {}, 422, "mode"),
    ("switch not bool", "PUT", "/api/mode", {"heading_filter": 1}, 422, "heading_filter"),
    ("drift too big", "PUT", "/api/faults/gyro-drift", {"bias_dps": 1000.0}, 422, "bias_dps"),
    (
        "ramp too big",
        "PUT",
        "/api/faults/gyro-drift",
        {"ramp_dps_per_s": -100.0},
        422,
        "ramp_dps_per_s",
    ),
    ("drift string", "PUT", "/api/faults/gyro-drift", {"bias_dps": "fast"}, 422, "bias_dps"),
    ("speed zero", "PUT", "/api/sim/speed", {"speed": 0.0}, 422, "speed"),
    ("speed huge", "PUT", "/api/sim/speed", {"speed": 1000.0}, 422, "speed"),
    ("speed string", "PUT", "/api/sim/speed", {"speed": "2"}, 422, "speed"),
    ("no speed", "PUT", "/api/sim/speed", {}, 422, "speed"),
    ("step zero", "POST", "/api/sim/step", {"steps": 0}, 422, "steps"),
    ("step huge", "POST", "/api/sim/step", {"steps": 10**9}, 422, "steps"),
    ("step fraction", "POST", "/api/sim/step", {"steps": 1.5}, 422, "steps"),
    ("step running", "POST", "/api/sim/step", {"steps": 1}, 409, ""),
    ("negative seed", "POST", "/api/sim/reset", {"seed": -1}, 422, "seed"),
    ("seed string", "POST", "/api/sim/reset", {"seed": "x"}, 422, "seed"),
    ("not json", "PUT", "/api/path", (RAW, "{preset: curve"), 422, "body"),
    ("array body", "PUT", "/api/path", [1, 2], 422, "body"),
    ("truncated json", "PUT", "/api/mode", (RAW, '{"mode": "conv'), 422, "body"),
    ("oversized", "PUT", "/api/path", {"waypoints": points(100_000)}, 413, ""),
    ("million points", "PUT", "/api/path", {"waypoints": points(1_000_000)}, 413, ""),
    ("bad cursor", "GET", "/api/events?since=-1", None, 422, "query.since"),
    ("bad limit", "GET", "/api/events?limit=0", None, 422, "query.limit"),
]


@pytest.mark.parametrize(
    ("method", "url", "body", "status", "field"), [b[1:] for b in BAD], ids=[b[0] for b in BAD]
)
def test_bad_input_is_refused_and_changes_nothing(
    shared: TestClient, method: str, url: str, body: Any, status: int, field: str
) -> None:
    before = observable(shared)
    t_before = shared.get("/api/sim").json()["t_s"]
    if isinstance(body, tuple) and body[0] == RAW:
        kwargs: dict[str, Any] = {
            "content": body[1].encode(),
            "headers": {"content-type": "application/json"},
        }
    elif body is None:
        kwargs = {}
    else:
        kwargs = {"content": json.dumps(body), "headers": {"content-type": "application/json"}}
    response = shared.request(method, url, **kwargs)
    assert response.status_code == status, response.text
    answer = response.json()
    assert answer["errors"], answer
    assert answer["errors"][0]["field"] == field, answer
    assert answer["errors"][0]["reason"]
    assert answer["detail"]
    if field:
        assert answer["detail"].startswith(field)
    assert observable(shared) == before
    # The run went on: it was not restarted.
    assert shared.get("/api/sim").json()["t_s"] >= t_before


def test_refusals_name_the_reason(shared: TestClient) -> None:
    def reason(body: Any) -> str:
        answer = shared.put("/api/path", json=body).json()
        text: str = answer["errors"][0]["reason"]
        return text

    assert "at least 3 waypoints" in reason({"waypoints": [[0, 0], [1, 0]], "closed": True})
    assert "repeat" in reason({"waypoints": [[0, 0], [1, 0], [1, 0]]})
    assert "1000 m" in reason({"waypoints": [[0, 0], [1e9, 0]]})
    assert "10000" in reason({"waypoints": points(20_000)})
    drift = shared.put("/api/faults/gyro-drift", json={"bias_dps": 51}).json()
    assert "50" in drift["errors"][0]["reason"]


def test_a_body_without_length_is_counted(shared: TestClient) -> None:
    def chunks() -> Iterator[bytes]:
        yield b'{"waypoints": ['
        for _ in range(200):
            yield b"[0.0, 0.0], " * 1000
        yield b"[1, 1]]}"

    before = observable(shared)
    response = shared.put(
        "/api/path", content=chunks(), headers={"content-type": "application/json"}
    )
    assert response.status_code == 413
    assert "limit" in response.json()["detail"]
    assert observable(shared) == before


def test_unknown_route_and_method(shared: TestClient) -> None:
    assert shared.get("/api/nothing").status_code == 404
    answer = shared.post("/api/path")
    assert answer.status_code == 405 and answer.json()["errors"]


def test_a_scenario_restarts_the_run_with_its_config_seed_and_nails(client: TestClient) -> None:
    run = client.get("/api/sim").json()["run"]
    body = {
        "seed": 11,
        "path": {"waypoints": [[0, 0], [3, 0], [3, 2]], "closed": False},
        "mode": {"heading_filter": True, "fuzzy_pid": False, "nail_correction": True},
        "gyro": {"drift": {"bias_dps": 0.1}},
        "nail_map_csv": "id,x_m,y_m\na,0.5,0\nb,1.5,0\nc,3,1\n",
    }
    response = client.put("/api/scenario", json=body)
    assert response.status_code == 200, response.text
    sim = response.json()
    assert sim["seed"] == 11 and sim["run"] > run
    path = client.get("/api/path").json()
    assert path["nails"] == [[0.5, 0.0], [1.5, 0.0], [3.0, 1.0]] and not path["closed"]
    assert client.get("/api/mode").json()["name"] == "custom"
    assert client.get("/api/faults").json()["gyro_drift"]["bias_dps"] == 0.1


@pytest.mark.parametrize(
    "csv", ["x_m,y_m\r0.5,0\r1.5,0\r", "\ufeffx_m,y_m\r\n0.5,0\r\n1.5,0\r\n"], ids=["cr", "bom"]
)
def test_a_nail_map_reads_with_any_line_end_and_a_byte_order_mark(
    client: TestClient, csv: str
) -> None:
    response = client.put("/api/scenario", json={"nail_map_csv": csv})
    assert response.status_code == 200, response.text
    assert client.get("/api/path").json()["nails"] == [[0.5, 0.0], [1.5, 0.0]]


@pytest.mark.parametrize(
    ("body", "field"),
    [
        ({"gyro": {"turn_on_bias_sigma_dps": -1}}, "gyro.turn_on_bias_sigma_dps"),
        ({"gyro": {"no_such_field": 1}}, "gyro.no_such_field"),
        ({"seed": -1}, "seed"),
        ({"nail_map_csv": "x_m,y_m\n1,2\n1,2\n"}, "nail_map_csv"),
        ({"nail_map_csv": "x_m,y_m\n1500,2\n"}, "nail_map_csv"),
        ({"nail_map_csv": "x_m,y_m\n1," + "2" * 140_000 + "\n"}, "nail_map_csv"),
        ({"nail_map_csv": "x_m,y_m\r1,1_0\r"}, "nail_map_csv"),
        ({"nail_map_csv": 'x_m,y_m\n1,"2\n'}, "nail_map_csv"),
        ({"path": {"preset": "circle"}}, "path.preset"),
    ],
)
def test_a_bad_scenario_names_the_field_and_changes_nothing(
    shared: TestClient, body: dict[str, Any], field: str
) -> None:
    before = observable(shared)
    response = shared.put("/api/scenario", json=body)
    assert response.status_code == 422, response.text
    fields = [e["field"] for e in response.json()["errors"]]
    assert any(f.startswith(field) for f in fields), fields
    assert observable(shared) == before
