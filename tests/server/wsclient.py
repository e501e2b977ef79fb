"""A small WebSocket test client for /ws/telemetry (the ``websockets`` library)."""

import asyncio
import itertools
import json
import time
from collections.abc import Callable
from typing import Any

import websockets

Frame = dict[str, Any]

_ids = itertools.count(1)


class Stream:
    """One connection: waits for frames that match, sends commands and waits for the answer."""

    def __init__(self, ws: websockets.ClientConnection) -> None:
        self.ws = ws

    async def recv(self, timeout: float) -> Frame:
        frame: Frame = json.loads(await asyncio.wait_for(self.ws.recv(), timeout))
        frame["_received"] = time.time()
        return frame

    async def next(self, match: Callable[[Frame], bool], timeout: float = 20.0) -> Frame:
        """The first frame from now on for which ``match`` is true."""
        end = time.monotonic() + timeout
        while True:
            left = end - time.monotonic()
            if left <= 0:
                raise AssertionError("no matching frame arrived in time")
            frame = await self.recv(left)
            if match(frame):
                return frame

    async def telemetry(self, match: Callable[[Frame], bool] = lambda f: True) -> Frame:
        return await self.next(lambda f: f["type"] == "telemetry" and match(f))

    async def collect(self, seconds: float, kind: str = "telemetry") -> list[Frame]:
        """Every frame of ``kind`` received over the next ``seconds``."""
        out: list[Frame] = []
        end = time.monotonic() + seconds
        while (left := end - time.monotonic()) > 0:
            try:
                frame = await self.recv(left)
            except TimeoutError:
                break
            if frame["type"] == kind:
                out.append(frame)
        return out

    async def command(self, name: str, args: dict[str, Any] | None = None) -> Frame:
        """Send a command; its ack or error frame."""
        command_id = f"c{next(_ids)}"
        message: Frame = {"type": "command", "id": command_id, "name": name}
        if args is not None:
            message["args"] = args
        await self.ws.send(json.dumps(message))
        return await self.raw_answer(command_id)

    async def raw_answer(self, command_id: Any) -> Frame:
        return await self.next(
            lambda f: f["type"] in ("ack", "error") and f.get("id") == command_id
        )


def connect(url: str) -> Any:
    """``async with connect(url) as ws: stream = Stream(ws)``."""
    return websockets.connect(url, max_size=2**22, open_timeout=20)
