"""Snapshots into frames, and frames out to everyone who follows the loop.

Frames are the models of :mod:`server.schemas` (the one contract: the JSON Schema, the viser
scene and the dashboard read the same fields). Each is serialised once per publication,
however many clients there are, and only at the stream rate. JSON has no NaN: a non-finite
number (a nail missed has no measured offset) is written as ``null``.

The publisher hands each serialised frame to the hub (which fans it out to the WebSocket
clients), keeps nail and event frames in the event log (which gives them their ids), keeps
the latest telemetry of each twin for ``GET /api/state``, and hands every frame of the first
twin, as a model, to the observers (the viser scene) on the event loop's thread. Taps (a
recorder) get every frame of every twin, with the JSON text the clients got.
"""

import logging
from collections.abc import Callable
from typing import Any, Literal, TypeVar

from server.events import EventLog
from server.hub import Hub
from server.schemas import (
    EventFrame,
    EventKind,
    FaultState,
    Guidance,
    GyroDriftInfo,
    Headings,
    LoggedFrame,
    ModeInfo,
    NailFrame,
    Navigation,
    TelemetryFrame,
    Wheels,
    dumps,
)
from twin import ModeConfig, NailEvent, Snapshot

log = logging.getLogger(__name__)

FrameState = Literal["running", "paused", "fault"]
#: What an observer is handed: every frame of the first twin.
ObservedFrame = TelemetryFrame | LoggedFrame
Observer = Callable[[ObservedFrame], None]
#: What a tap is handed: every frame of every twin, and its JSON text as sent.
Tap = Callable[[ObservedFrame, str], None]
F = TypeVar("F", NailFrame, EventFrame)


def mode_info(mode: ModeConfig) -> ModeInfo:
    return ModeInfo(
        name=mode.name,
        heading_filter=mode.heading_filter,
        fuzzy_pid=mode.fuzzy_pid,
        nail_correction=mode.nail_correction,
    )


def telemetry_frame(
    snap: Snapshot,
    *,
    seq: int,
    twin: str,
    wall_time: float,
    run: int,
    state: FrameState,
    speed: float,
    path_rev: int,
) -> TelemetryFrame:
    """A ``telemetry`` frame of one snapshot."""
    return TelemetryFrame(
        type="telemetry",
        seq=seq,
        twin=twin,
        wall_time=wall_time,
        t_s=snap.t_s,
        step=snap.step,
        run=run,
        seed=snap.seed,
        state=state,
        speed=speed,
        path_rev=path_rev,
        mode=ModeInfo(
            name=snap.mode,
            heading_filter=snap.heading_filter,
            fuzzy_pid=snap.fuzzy_pid,
            nail_correction=snap.nail_correction,
        ),
        true_pose=snap.true_pose,
        estimate=snap.estimate,
        dead_reckoning=snap.dead_reckoning,
        headings=Headings(
            true_rad=snap.true_yaw_rad,
            filtered_rad=snap.filtered_yaw_rad,
            inertial_rad=snap.inertial_yaw_rad,
        ),
        wheels=Wheels(left=snap.left, right=snap.right),
        faults=FaultState(
            gyro_drift=GyroDriftInfo.of(snap.injected_drift),
            gyro_bias_rad_s=snap.gyro_bias_rad_s,
            injected_drift_rad_s=snap.injected_drift_rad_s,
        ),
        guidance=Guidance(
            v_cmd_m_s=snap.v_cmd_m_s,
            omega_cmd_rad_s=snap.omega_cmd_rad_s,
            progress_m=snap.progress_m,
            cross_track_m=snap.cross_track_m,
            ref_x_m=snap.ref_x_m,
            ref_y_m=snap.ref_y_m,
            finished=snap.finished,
        ),
        filter=snap.filter,
        metrics=snap.metrics,
        navigation=Navigation(line=snap.line, stalled=snap.stalled),
    )


class Publisher:
    """Builds the frames of a loop's twins and hands them out."""

    def __init__(self, hub: Hub, events: EventLog, first_twin: str) -> None:
        self._hub = hub
        self._events = events
        self._first = first_twin
        self._observers: list[Observer] = []
        self._taps: list[Tap] = []
        self._seq: dict[str, int] = {}
        self._latest: dict[str, str] = {}

    def add_observer(self, observer: Observer) -> None:
        """Also hand every frame of the first twin (telemetry, nail, event) to ``observer``,
        as a model, on the event loop's thread. An observer that raises is logged, not fatal."""
        self._observers.append(observer)

    def add_tap(self, tap: Tap) -> None:
        """Also hand every frame of every twin and its JSON text to ``tap``, on the event
        loop's thread. A tap that raises is logged, not fatal."""
        self._taps.append(tap)

    def forget(self, twin: str) -> None:
        """Drop what is kept of a twin that no longer runs (its latest frame)."""
        self._latest.pop(twin, None)

    def _notify(self, frame: ObservedFrame, text: str) -> None:
        for tap in self._taps:
            try:
                tap(frame, text)
            except Exception:
                log.exception("a frame tap failed")
        if frame.twin != self._first:
            return
        for observer in self._observers:
            try:
                observer(frame)
            except Exception:
                log.exception("a frame observer failed")

    def telemetry(
        self,
        twin: str,
        snap: Snapshot,
        *,
        wall_time: float,
        run: int,
        state: FrameState,
        speed: float,
        path_rev: int,
    ) -> TelemetryFrame:
        """Publish the telemetry frame of one twin's snapshot (``seq`` counts per twin)."""
        seq = self._seq.get(twin, 0) + 1
        self._seq[twin] = seq
        frame = telemetry_frame(
            snap,
            seq=seq,
            twin=twin,
            wall_time=wall_time,
            run=run,
            state=state,
            speed=speed,
            path_rev=path_rev,
        )
        text = dumps(frame)
        self._latest[twin] = text
        self._hub.publish(text, telemetry=True)
        self._notify(frame, text)
        return frame

    def latest_json(self, twin: str) -> str | None:
        """The last telemetry frame of ``twin`` as it was sent (None before the first)."""
        return self._latest.get(twin)

    def nail(self, event: NailEvent, *, twin: str, wall_time: float, run: int) -> NailFrame:
        """Publish (and log) the frame of one nail event."""
        return self._logged(NailFrame.of(event, twin=twin, wall_time=wall_time, run=run))

    def event(
        self,
        kind: EventKind,
        data: dict[str, Any],
        *,
        twin: str | None = None,
        wall_time: float,
        t_s: float,
        run: int,
    ) -> EventFrame:
        """Publish (and log) an ``event`` frame."""
        frame = EventFrame(
            type="event",
            id=0,
            twin=twin or self._first,
            wall_time=wall_time,
            t_s=t_s,
            run=run,
            kind=kind,
            data=data,
        )
        return self._logged(frame)

    def _logged(self, frame: F) -> F:
        frame = self._events.append(frame)
        text = dumps(frame)
        self._hub.publish(text, telemetry=False)
        self._notify(frame, text)
        return frame
