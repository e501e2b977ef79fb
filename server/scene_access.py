"""Who may steer through the viser scene: its clients' origin, host and token.

viser serves its page and its WebSocket on a port of its own, outside the FastAPI app, so the
app's Host and Origin checks (:mod:`server.origin`) do not see its clients. This gate looks at
each scene client's WebSocket handshake as it connects:

- a client whose ``Host`` the service does not serve, or whose ``Origin`` is foreign (a page of
  another site opening ``ws://127.0.0.1:8080``), is disconnected at once (close 1008) and may
  never steer;
- with a token configured, a client steers only if it proved the token in its WebSocket URL:
  viser's page connects to the address named by its ``websocket`` query parameter, so the scene
  opened as ``http://HOST:8080/?websocket=ws://HOST:8080/?token=TOKEN`` proves it (the
  dashboard embeds the scene so once it holds the token). Every other client only watches.

:meth:`SceneGate.may_steer` is what the panel's callbacks ask before they act; a client the
gate has not seen (not yet checked) may not steer either.

The handshake is read from viser's WebSocket server (``ViserServer._websock_server``'s live
connections, the ``websockets`` library's ``ServerConnection.request``): viser has no public
API for it. If a future viser moves it, every client is refused steering, never granted it.
"""

import hmac
import logging
from typing import Any
from urllib.parse import parse_qs, urlsplit

from server.origin import OriginPolicy

log = logging.getLogger(__name__)

#: WebSocket close code for a refused client (policy violation).
POLICY_VIOLATION = 1008


class SceneGate:
    """Checks each scene client at connect; answers whether a client may steer."""

    def __init__(self, policy: OriginPolicy, token: str | None) -> None:
        self.policy = policy
        self.token = token
        self._steering: set[int] = set()

    def install(self, server: Any) -> None:
        """Attach to a started ``viser.ViserServer``.

        The gate hooks viser's WebSocket layer, whose connect callbacks run as the socket
        opens: the public ``on_client_connect`` fires only after the client's first camera
        message, and a script need never send one."""
        websock = getattr(server, "_websock_server", None)
        if websock is None:
            log.warning("the scene's WebSocket layer cannot be reached; no scene client steers")
            return

        async def on_connect(connection: Any) -> None:
            await self.check(server, connection.client_id)

        async def on_disconnect(connection: Any) -> None:
            self.forget(connection.client_id)

        websock.on_client_connect(on_connect)
        websock.on_client_disconnect(on_disconnect)

    async def check(self, server: Any, client_id: int) -> None:
        """Look at one client's handshake: refuse it, let it watch, or let it steer."""
        connection = _connection(server, client_id)
        request = getattr(connection, "request", None)
        if request is None:
            log.warning("scene client %d: its handshake cannot be read; it only watches", client_id)
            return
        hosts = request.headers.get_all("Host")
        origins = request.headers.get_all("Origin")
        host = hosts[0] if len(hosts) == 1 else None
        # A repeated Host or Origin is a forgery: no browser sends two.
        if (
            len(hosts) != 1
            or len(origins) > 1
            or not self.policy.host_allowed(host)
            or (origins and not self.policy.origin_allowed(origins[0], host, "http"))
        ):
            log.info("scene client %d refused: foreign host or origin", client_id)
            await connection.close(POLICY_VIOLATION, "foreign origin")
            return
        if self.token is None or self._token_in(request.path):
            self._steering.add(client_id)

    def _token_in(self, path: str) -> bool:
        assert self.token is not None
        given = parse_qs(urlsplit(path).query).get("token", [])
        return any(
            hmac.compare_digest(self.token.encode(), value.encode("utf-8", "surrogatepass"))
            for value in given
        )

    def may_steer(self, client_id: int | None) -> bool:
        """Whether the client may change anything (False for a client not checked yet)."""
        return client_id is not None and client_id in self._steering

    def forget(self, client_id: int) -> None:
        self._steering.discard(client_id)

    @property
    def steering(self) -> frozenset[int]:
        """The clients that may steer now."""
        return frozenset(self._steering)


def _connection(server: Any, client_id: int) -> Any:
    websock = getattr(server, "_websock_server", None)
    live = getattr(websock, "_live_connections", None)
    return live.get(client_id) if isinstance(live, dict) else None
