"""Property-based fuzzing of the whole HTTP API from its own OpenAPI document (schemathesis).

Every operation gets a bounded number of generated requests, valid and invalid, against a real
``agv-twin serve`` of its own. After each: no 5xx, the answer matches the documented schema
(status, content type, body), and the twin is still sound (``GET /api/state`` is a telemetry
frame with finite numbers).
"""

import math
from collections.abc import Iterator
from typing import Any

import httpx
import pytest
import schemathesis
from hypothesis import HealthCheck, settings

from server.schemas import TelemetryFrame
from tests.server.procs import Served, serve

#: Generated requests per operation (and generation mode); the whole module stays well under
#: a minute with it.
CASES_PER_OPERATION = 80


#: The fuzzer sends writes back to back: a throttle that let it through would spend most of
#: its cases on 429s (the throttle has tests of its own, in test_http_limits.py).
UNTHROTTLED = {"AGV_TWIN_REST_WRITE_RATE_HZ": "10000", "AGV_TWIN_REST_WRITE_BURST": "100000"}


@pytest.fixture(scope="module")
def fuzz_server() -> Iterator[Served]:
    with serve(["--no-scene", "--log-level", "warning", "--seed", "1"], env=UNTHROTTLED) as served:
        yield served


@pytest.fixture(scope="module")
def fuzz_http(fuzz_server: Served) -> Iterator[httpx.Client]:
    with httpx.Client(base_url=fuzz_server.base, timeout=10) as client:
        yield client


@pytest.fixture(scope="module")
def api_schema(fuzz_server: Served) -> Any:
    return schemathesis.openapi.from_url(f"{fuzz_server.base}/openapi.json")


schema = schemathesis.pytest.from_fixture("api_schema")

#: Requests sent, by status (printed at the end of the module: run with ``-s`` to see it).
SENT: dict[int, int] = {}


@pytest.fixture(scope="module", autouse=True)
def _report() -> Iterator[None]:
    yield
    if SENT:
        statuses = ", ".join(f"{code}: {n}" for code, n in sorted(SENT.items()))
        print(f"\nHTTP fuzz: {sum(SENT.values())} cases ({statuses})")


def finite_numbers(value: Any, where: str = "") -> None:
    if isinstance(value, float):
        assert math.isfinite(value), f"{where} is {value}"
    elif isinstance(value, dict):
        for key, item in value.items():
            finite_numbers(item, f"{where}.{key}")
    elif isinstance(value, list):
        for i, item in enumerate(value):
            finite_numbers(item, f"{where}.{i}")


def assert_sound(http: httpx.Client, server: Served) -> None:
    assert server.process.poll() is None, server.output()
    response = http.get("/api/state")
    assert response.status_code == 200, response.text
    frame = TelemetryFrame.model_validate_json(response.content)
    finite_numbers(frame.model_dump(), "state")
    assert http.get("/healthz").json()["status"] in ("ok", "fault")


@schema.parametrize()
@settings(
    max_examples=CASES_PER_OPERATION,
    deadline=None,
    suppress_health_check=list(HealthCheck),
    derandomize=True,
)
def test_the_api_holds_up_under_generated_requests(
    case: Any, fuzz_server: Served, fuzz_http: httpx.Client
) -> None:
    response = case.call_and_validate(
        base_url=fuzz_server.base,
        timeout=10,
        # The schema is the structural contract. Cross-field rules (a preset or waypoints, not
        # both; no repeated points; a mode or a switch) are in its descriptions and answered
        # with a documented 422, which this check would count as a valid request refused.
        excluded_checks=[schemathesis.checks.positive_data_acceptance],
    )
    SENT[response.status_code] = SENT.get(response.status_code, 0) + 1
    assert_sound(fuzz_http, fuzz_server)


# ----------------------------------------------------------------------- with a token configured

TOKEN = "fuzzing-token-0123"
#: Fewer cases: this pass is about the token, not the bodies.
GUARDED_CASES = 8


@pytest.fixture(scope="module")
def guarded_server() -> Iterator[Served]:
    args = ["--no-scene", "--log-level", "warning"]
    with serve(args, env={"AGV_TWIN_TOKEN": TOKEN, **UNTHROTTLED}) as served:
        yield served


@pytest.fixture(scope="module")
def guarded_schema(guarded_server: Served) -> Any:
    return schemathesis.openapi.from_url(f"{guarded_server.base}/openapi.json")


guarded = schemathesis.pytest.from_fixture("guarded_schema")


@guarded.parametrize()
@settings(
    max_examples=GUARDED_CASES,
    deadline=None,
    suppress_health_check=list(HealthCheck),
    derandomize=True,
)
def test_the_guarded_api_needs_the_token_for_writes_only(case: Any, guarded_server: Served) -> None:
    """The document marks the writes as secured; schemathesis checks that they refuse a call
    without the token (and a wrong one), and that the token it is given is accepted."""
    documented = case.operation.method.upper()
    is_write = documented not in ("GET", "HEAD", "OPTIONS")
    headers = {"Authorization": f"Bearer {TOKEN}"} if is_write else None
    response = case.call_and_validate(
        base_url=guarded_server.base,
        headers=headers,
        timeout=10,
        excluded_checks=[schemathesis.checks.positive_data_acceptance],
    )
    SENT[response.status_code] = SENT.get(response.status_code, 0) + 1
    if is_write and case.method.upper() == documented:
        bare = httpx.request(case.method, f"{guarded_server.base}{case.formatted_path}", timeout=10)
        assert bare.status_code == 401, bare.text
