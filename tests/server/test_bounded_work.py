"""Work per request is bounded: a path that would lay more nails than a map may hold, an
explicit nail list or a nail-map CSV over the limit, are refused with 422 before any twin is
built, naming the field, and change nothing."""

import math
import threading
import time
from typing import Any

import pytest

from server.app import create_app
from server.settings import ServerSettings
from tests.server.conftest import TestClient, local_client, observable
from twin import MAX_NAILS, Twin, TwinConfig


def long_path(length_km: float) -> list[list[float]]:
    """An open zig-zag of about ``length_km`` within the twin's ±1000 m."""
    legs = max(2, math.ceil(length_km * 1000 / 1900))
    return [[-950.0 + 1900.0 * (i % 2), -950.0 + 1900.0 * i / legs] for i in range(legs + 1)]


@pytest.mark.parametrize(
    ("body", "field"),
    [
        ({"waypoints": long_path(198), "closed": False, "nail_spacing_m": 0.1}, "nail_spacing_m"),
        ({"waypoints": long_path(11), "closed": False}, "nail_spacing_m"),  # 1 m spacing
        (
            {"preset": "trapezoid", "nails": [[0.01 * i, 0.0] for i in range(MAX_NAILS + 1)]},
            "nails",
        ),
    ],
    ids=["198 km at 0.1 m", "11 km at 1 m", "an explicit list"],
)
def test_a_path_with_too_many_nails_is_refused(
    client: TestClient, body: dict[str, Any], field: str
) -> None:
    before = observable(client)
    response = client.put("/api/path", json=body)
    assert response.status_code == 422, response.text
    errors = response.json()["errors"]
    assert any(e["field"].startswith(field) for e in errors), errors
    assert observable(client) == before


def test_a_path_at_the_limit_is_laid(client: TestClient) -> None:
    body = {"waypoints": [[0.0, 0.0], [999.0, 0.0]], "closed": False, "nail_spacing_m": 0.1}
    response = client.put("/api/path", json=body)
    assert response.status_code == 200, response.text
    # From the first nail at 0.5 m, every 0.1 m to 999 m.
    assert len(client.get("/api/path").json()["nails"]) == 9986


def test_a_scenario_or_csv_with_too_many_nails_is_refused(client: TestClient) -> None:
    before = observable(client)
    dense = {"path": {"waypoints": long_path(5), "closed": False}, "nails": {"spacing_m": 0.1}}
    response = client.put("/api/scenario", json=dense)
    assert response.status_code == 422, response.text
    rows = "\n".join(f"{0.01 * i:.2f},0" for i in range(MAX_NAILS + 1))
    response = client.put("/api/scenario", json={"nail_map_csv": "x_m,y_m\n" + rows + "\n"})
    assert response.status_code == 422, response.text
    assert f"more than {MAX_NAILS} nails" in response.text
    assert observable(client) == before


def test_a_command_that_times_out_is_cancelled_and_changes_nothing() -> None:
    """A path change whose twins take longer to build than the command may wait: the answer is
    503 "cancelled", and once the build ends nothing was installed."""
    built = threading.Event()
    slow = threading.Event()

    def factory(config: TwinConfig, seed: int) -> Twin:
        twin = Twin(config, seed=seed)
        if slow.is_set():
            time.sleep(1.5)  # longer than the command timeout below
            built.set()
        return twin

    settings = ServerSettings(log_level="warning", command_timeout_s=0.5)
    with local_client(create_app(settings, twin_factory=factory)) as client:
        before = observable(client)
        slow.set()
        response = client.put("/api/path", json={"preset": "curve"})
        assert response.status_code == 503, response.text
        assert "cancelled" in response.json()["detail"]
        assert built.wait(10)
        slow.clear()
        # The loop has served the cancelled command by the time the next one is answered.
        assert client.put("/api/sim/speed", json={"speed": 1.0}).status_code == 200
        assert observable(client) == before
