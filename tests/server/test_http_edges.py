"""Regression tests for what the HTTP fuzzer found (see docs/reliability.md)."""

from tests.server.conftest import TestClient


def test_a_wrong_method_gets_the_routes_405_with_every_allowed_method(client: TestClient) -> None:
    response = client.options("/api/mode")
    assert response.status_code == 405
    assert response.headers["allow"] == "GET, HEAD, PUT"
    assert response.json()["errors"][0]["type"] == "http_405"
    assert client.post("/api/faults/gyro-drift").headers["allow"] == "DELETE, PUT"
    assert client.get("/api/sim/pause").headers["allow"] == "POST"


def test_a_body_that_is_not_utf8_is_refused_like_any_body_that_is_not_json(
    client: TestClient,
) -> None:
    response = client.put(
        "/api/sim/speed", content=b"\xe9\xff{", headers={"Content-Type": "application/json"}
    )
    assert response.status_code == 422
    assert response.json()["errors"][0] == {
        "field": "body",
        "reason": "the body is not valid JSON (not UTF-8 text)",
        "type": "json_invalid",
    }


def test_every_422_is_documented_in_the_service_error_shape(client: TestClient) -> None:
    document = client.get("/openapi.json").json()
    for path, operations in document["paths"].items():
        for method, operation in operations.items():
            answer = operation["responses"].get("422")
            if answer is not None:
                ref = answer["content"]["application/json"]["schema"]["$ref"]
                assert ref.endswith("/ErrorBody"), (method, path, ref)
    response = client.get("/api/events?since=-1")
    assert response.status_code == 422 and response.json()["errors"][0]["field"] == "query.since"


def test_without_a_token_the_document_declares_no_security(client: TestClient) -> None:
    document = client.get("/openapi.json").json()
    assert "securitySchemes" not in document.get("components", {})
    assert all("security" not in op for ops in document["paths"].values() for op in ops.values())
