"""The viser scene's gate (:mod:`server.scene_access`) against a real viser server and real
WebSocket clients: a foreign origin or host is disconnected with 1008 and never steers; with a
token only a client that proved it in its WebSocket URL steers; the others watch."""

import asyncio
import socket
from collections.abc import Iterator
from typing import Any
from urllib.parse import urlsplit

import pytest
import viser
import websockets

from server.origin import OriginPolicy
from server.scene_access import POLICY_VIOLATION, SceneGate
from tests.server.conftest import free_port, wait_for

TOKEN = "a-scene-token-for-tests"


@pytest.fixture(params=[None, TOKEN], ids=["open", "token"])
def scene(request: pytest.FixtureRequest) -> Iterator[tuple[Any, SceneGate]]:
    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    gate = SceneGate(OriginPolicy(), request.param)
    gate.install(server)
    try:
        yield server, gate
    finally:
        server.stop()


async def _session(
    url: str, headers: dict[str, str], hold_s: float = 1.0, host: str | None = None
) -> int | None:
    """Connect as viser's page does (to ``url``, or naming ``host`` while reaching ``url``'s
    address, as a rebound name does); the close code if the server closed it within hold_s."""
    protocol = websockets.Subprotocol(f"viser-v{viser.__version__}")
    address = urlsplit(url)
    sock = None
    if host is not None:
        sock = socket.create_connection((address.hostname, address.port))
        url = url.replace(f"{address.hostname}:{address.port}", f"{host}:{address.port}")
    async with websockets.connect(
        url, subprotocols=[protocol], additional_headers=headers, max_size=None, sock=sock
    ) as ws:
        try:
            async with asyncio.timeout(hold_s):
                while True:
                    await ws.recv()
        except TimeoutError:
            return None
        except websockets.ConnectionClosed as closed:
            return closed.rcvd.code if closed.rcvd else -1


def _url(server: Any, query: str = "") -> str:
    return f"ws://127.0.0.1:{server.get_port()}/{query}"


@pytest.mark.parametrize(
    ("headers", "host"),
    [
        ({"Origin": "http://evil.example"}, None),
        ({"Origin": "null"}, None),
        ({}, "evil.example"),
        ({"Host": "evil.example"}, None),
    ],
    ids=["foreign origin", "null origin", "rebound host", "two hosts"],
)
def test_a_foreign_client_is_disconnected_and_never_steers(
    scene: tuple[Any, SceneGate], headers: dict[str, str], host: str | None
) -> None:
    server, gate = scene
    url = _url(server, f"?token={TOKEN}")
    code = asyncio.run(_session(url, headers, hold_s=10, host=host))
    assert code == POLICY_VIOLATION
    assert gate.steering == frozenset()


def test_the_own_origin_watches_and_steers_only_with_the_token(
    scene: tuple[Any, SceneGate],
) -> None:
    server, gate = scene
    port = server.get_port()
    own = {"Origin": f"http://127.0.0.1:{port}"}

    async def watch_then_prove() -> None:
        assert await _session(_url(server), own) is None  # stays connected
        if gate.token:
            assert gate.steering == frozenset()  # without the token it only watched
        else:
            # The open gate let it steer; gone, it is forgotten (viser's disconnect callback
            # may run after the client has closed, later on a loaded machine).
            await asyncio.to_thread(
                wait_for, lambda: not gate.steering, 10, "the closed client forgotten"
            )
        protocol = websockets.Subprotocol(f"viser-v{viser.__version__}")
        async with websockets.connect(
            _url(server, f"?token={TOKEN}"), subprotocols=[protocol], additional_headers=own
        ):
            await asyncio.to_thread(wait_for, lambda: gate.steering, 10, "a steering client")
            assert len(gate.steering) == 1
            assert gate.may_steer(next(iter(gate.steering)))

    asyncio.run(watch_then_prove())
    assert not gate.may_steer(None)


@pytest.mark.parametrize("scene", [None], ids=["open"], indirect=True)
def test_without_a_token_a_client_of_the_own_origin_steers(scene: tuple[Any, SceneGate]) -> None:
    server, gate = scene
    assert gate.token is None

    async def connect() -> None:
        protocol = websockets.Subprotocol(f"viser-v{viser.__version__}")
        async with websockets.connect(_url(server), subprotocols=[protocol]):
            await asyncio.to_thread(wait_for, lambda: gate.steering, 10, "a steering client")

    asyncio.run(connect())
