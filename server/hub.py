"""Fan-out of frames to the WebSocket clients, each behind its own bounded buffer.

The loop publishes a frame once, serialised once, and :meth:`Hub.publish` only appends it to
every client's buffer: it never waits on a socket, so a stalled client cannot slow the loop or
the other clients. Each client's own task drains its buffer onto its socket.

A buffer has two lanes. Telemetry frames are superseded by the next one, so that lane keeps only
the newest few and drops the stale ones. Nail, event, ack and error frames each say something
the next frame will not repeat, so they have a larger lane of their own; it drops its oldest
only when a client has stopped reading for long. Frames leave in the order they were published,
whichever lane they wait in.
"""

import asyncio
import time
from collections import deque
from dataclasses import dataclass

#: A client whose current send has waited this long counts as stalled in the health report.
STALLED_AFTER_S = 1.0


class ChannelClosedError(Exception):
    """The channel was closed while its client waited for a frame."""


class ClientChannel:
    """One client's buffer."""

    def __init__(self, client_id: int, telemetry_slots: int, event_slots: int) -> None:
        self.client_id = client_id
        self._telemetry: deque[tuple[int, str]] = deque()
        self._other: deque[tuple[int, str]] = deque()
        self._telemetry_slots = telemetry_slots
        self._event_slots = event_slots
        self._wake = asyncio.Event()
        self.closed = False
        #: The WebSocket close code once the channel is closed and drained (1001: going away).
        self.close_code = 1001
        self.sent = 0
        self.dropped = 0
        #: Monotonic time at which the send in progress began (None when not sending).
        self.sending_since: float | None = None

    def push(self, order: int, text: str, telemetry: bool) -> None:
        lane, slots = (
            (self._telemetry, self._telemetry_slots)
            if telemetry
            else (self._other, self._event_slots)
        )
        if len(lane) >= slots:
            lane.popleft()
            self.dropped += 1
        lane.append((order, text))
        self._wake.set()

    @property
    def pending(self) -> int:
        return len(self._telemetry) + len(self._other)

    def _pop(self) -> str:
        tel, other = self._telemetry, self._other
        if tel and (not other or tel[0][0] < other[0][0]):
            return tel.popleft()[1]
        return other.popleft()[1]

    async def get(self) -> str:
        """The oldest frame waiting, once there is one."""
        while not (self._telemetry or self._other):
            if self.closed:
                raise ChannelClosedError
            self._wake.clear()
            await self._wake.wait()
        return self._pop()

    def close(self) -> None:
        self.closed = True
        self._wake.set()


@dataclass(frozen=True, slots=True)
class HubStats:
    clients: int
    published: int
    sent: int
    dropped: int
    stalled: int


class Hub:
    """All connected clients."""

    def __init__(self, telemetry_slots: int, event_slots: int) -> None:
        self._telemetry_slots = telemetry_slots
        self._event_slots = event_slots
        self._channels: dict[int, ClientChannel] = {}
        self._next_id = 1
        self._order = 0
        self.published = 0
        #: WebSocket connections whose handler is still running (closing ones included).
        self.sockets = 0
        # Counters of channels already gone, so the totals do not fall when clients leave.
        self._gone_sent = 0
        self._gone_dropped = 0

    def connect(self) -> ClientChannel:
        channel = ClientChannel(self._next_id, self._telemetry_slots, self._event_slots)
        self._next_id += 1
        self._channels[channel.client_id] = channel
        return channel

    def disconnect(self, channel: ClientChannel) -> None:
        if self._channels.pop(channel.client_id, None) is not None:
            self._gone_sent += channel.sent
            self._gone_dropped += channel.dropped
        channel.close()

    def publish(self, text: str, telemetry: bool) -> None:
        """Queue one serialised frame for every client."""
        self._order += 1
        self.published += 1
        order = self._order
        for channel in self._channels.values():
            channel.push(order, text, telemetry)

    def send_to(self, channel: ClientChannel, text: str) -> None:
        """Queue a frame for one client only (its hello, acks and errors)."""
        self._order += 1
        channel.push(self._order, text, telemetry=False)

    def close_all(self) -> None:
        for channel in list(self._channels.values()):
            self.disconnect(channel)

    def stats(self) -> HubStats:
        now = time.monotonic()
        channels = list(self._channels.values())
        return HubStats(
            clients=len(channels),
            published=self.published,
            sent=self._gone_sent + sum(c.sent for c in channels),
            dropped=self._gone_dropped + sum(c.dropped for c in channels),
            stalled=sum(
                1
                for c in channels
                if c.sending_since is not None and now - c.sending_since > STALLED_AFTER_S
            ),
        )
