"""MCAP files of the twin that Foxglove and Lichtblick open as they are.

One :class:`TwinMcapWriter` writes one file through the Foxglove SDK (its own logging
context, so that several files may be written at once in one process). What goes in, per twin
(``main``, ``compare``, or a mode's name in an experiment):

- ``/{twin}/tf``: ``foxglove.FrameTransforms``, ``world`` → ``{twin}/true``,
  ``{twin}/estimate`` and ``{twin}/dead_reckoning``;
- ``/{twin}/pose/true``, ``/{twin}/pose/estimate``, ``/{twin}/pose/dead_reckoning``:
  ``foxglove.PoseInFrame`` in ``world``;
- ``/{twin}/log``: ``foxglove.Log``, events in words;
- JSON channels the caller names (``/{twin}/telemetry`` …), each with its JSON Schema inlined
  (:func:`inline_refs`: Foxglove does not follow ``$ref``);

and ``/scene``: ``foxglove.SceneUpdate`` with the path (a line) and the nails (spheres).

Poses are in the REP-103 frame (x, y on the floor, z up); a yaw ψ is the quaternion
(0, 0, sin(ψ/2), cos(ψ/2)). Every message is stamped by the caller, in nanoseconds
(``log_time`` = ``publish_time``); on each channel a stamp earlier than the previous one is
raised to it, so that every channel is in time order.

The service (``server.recording``) and the experiments (``experiments.recording``) both write
with it, so it lives where both can import it without pulling in the other: this package's
``__init__`` imports nothing heavy, and the twin itself stays pure (no I/O).
"""

import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Literal

import foxglove
from foxglove.channels import (
    FrameTransformsChannel,
    LogChannel,
    PoseInFrameChannel,
    SceneUpdateChannel,
)
from foxglove.messages import (
    Color,
    FrameTransform,
    FrameTransforms,
    LinePrimitive,
    LinePrimitiveLineType,
    Log,
    LogLevel,
    Point3,
    PoseInFrame,
    Quaternion,
    SceneEntity,
    SceneUpdate,
    SpherePrimitive,
    Timestamp,
    Vector3,
)
from foxglove.messages import Pose as FoxglovePose

from twin import Layout
from twin import Pose as TwinPose

#: The fixed frame of the floor.
WORLD = "world"
#: The bodies of each twin, as frames ``{twin}/{body}``.
BODIES = ("true", "estimate", "dead_reckoning")
#: Diameter of a nail's sphere and thickness of the path's line in the scene, m.
NAIL_DIAMETER_M = 0.04
PATH_THICKNESS_M = 0.02

LogLevelName = Literal["debug", "info", "warning", "error"]
_LEVELS = {
    "debug": LogLevel.Debug,
    "info": LogLevel.Info,
    "warning": LogLevel.Warning,
    "error": LogLevel.Error,
}


def stamp(ns: int) -> Timestamp:
    """A Foxglove timestamp of ``ns`` nanoseconds."""
    sec, nsec = divmod(ns, 1_000_000_000)
    return Timestamp(sec, nsec)


def yaw_quaternion(yaw_rad: float) -> Quaternion:
    return Quaternion(x=0.0, y=0.0, z=math.sin(yaw_rad / 2.0), w=math.cos(yaw_rad / 2.0))


def inline_refs(schema: Mapping[str, Any]) -> dict[str, Any]:
    """``schema`` with every local ``$ref`` (``#/$defs/…``) replaced by what it names, and
    without ``$defs``. The models behind it are not recursive (a cycle raises ValueError)."""
    defs: Mapping[str, Any] = schema.get("$defs", {})

    def resolve(node: Any, seen: tuple[str, ...]) -> Any:
        if isinstance(node, dict):
            ref = node.get("$ref")
            if isinstance(ref, str) and ref.startswith("#/$defs/"):
                name = ref.removeprefix("#/$defs/")
                if name in seen:
                    raise ValueError(f"the schema is recursive through {name}")
                target = resolve(defs[name], (*seen, name))
                rest = {k: resolve(v, seen) for k, v in node.items() if k != "$ref"}
                return {**target, **rest}
            return {k: resolve(v, seen) for k, v in node.items() if k != "$defs"}
        if isinstance(node, list):
            return [resolve(item, seen) for item in node]
        return node

    resolved: dict[str, Any] = resolve(dict(schema), ())
    return resolved


class TwinMcapWriter:
    """One MCAP file being written. Not thread-safe: one thread writes it."""

    def __init__(self, path: Path, *, allow_overwrite: bool = False) -> None:
        self.path = path
        self._context = foxglove.Context()
        self._writer = foxglove.open_mcap(
            path, allow_overwrite=allow_overwrite, context=self._context
        )
        self._tf: dict[str, FrameTransformsChannel] = {}
        self._poses: dict[tuple[str, str], PoseInFrameChannel] = {}
        self._logs: dict[str, LogChannel] = {}
        self._json: dict[str, foxglove.Channel] = {}
        self._scene: SceneUpdateChannel | None = None
        self._last: dict[str, int] = {}
        self.messages = 0
        self.first_ns: int | None = None
        self.last_ns: int | None = None
        self.closed = False

    def _time(self, topic: str, ns: int) -> int:
        ns = max(ns, self._last.get(topic, 0), 0)
        self._last[topic] = ns
        self.messages += 1
        if self.first_ns is None or ns < self.first_ns:
            self.first_ns = ns
        if self.last_ns is None or ns > self.last_ns:
            self.last_ns = ns
        return ns

    # ------------------------------------------------------------------------------ content

    def metadata(self, name: str, values: Mapping[str, str]) -> None:
        """An MCAP metadata record (string keys and values)."""
        self._writer.write_metadata(name, dict(values))

    def poses(
        self, twin: str, true: TwinPose, estimate: TwinPose, dead_reckoning: TwinPose, ns: int
    ) -> None:
        """One instant of a twin: its three bodies as transforms and as poses."""
        when = stamp(ns)
        bodies = dict(zip(BODIES, (true, estimate, dead_reckoning), strict=True))
        tf = self._tf.get(twin)
        if tf is None:
            tf = self._tf[twin] = FrameTransformsChannel(f"/{twin}/tf", context=self._context)
        transforms = [
            FrameTransform(
                timestamp=when,
                parent_frame_id=WORLD,
                child_frame_id=f"{twin}/{body}",
                translation=Vector3(x=pose.x_m, y=pose.y_m, z=0.0),
                rotation=yaw_quaternion(pose.yaw_rad),
            )
            for body, pose in bodies.items()
        ]
        topic = f"/{twin}/tf"
        tf.log(FrameTransforms(transforms=transforms), log_time=self._time(topic, ns))
        for body, pose in bodies.items():
            channel = self._poses.get((twin, body))
            topic = f"/{twin}/pose/{body}"
            if channel is None:
                channel = self._poses[twin, body] = PoseInFrameChannel(topic, context=self._context)
            message = PoseInFrame(
                timestamp=when,
                frame_id=WORLD,
                pose=FoxglovePose(
                    position=Vector3(x=pose.x_m, y=pose.y_m, z=0.0),
                    orientation=yaw_quaternion(pose.yaw_rad),
                ),
            )
            channel.log(message, log_time=self._time(topic, ns))

    def json(
        self, topic: str, schema_name: str, schema: Mapping[str, Any], data: bytes, ns: int
    ) -> None:
        """A JSON message (``data``, already serialised) on ``topic``, whose JSON Schema
        (refs inlined) is registered under ``schema_name`` with the channel."""
        channel = self._json.get(topic)
        if channel is None:
            channel = self._json[topic] = foxglove.Channel(
                topic,
                schema=foxglove.Schema(
                    name=schema_name,
                    encoding="jsonschema",
                    data=json.dumps(inline_refs(schema)).encode(),
                ),
                message_encoding="json",
                context=self._context,
            )
        channel.log(data, log_time=self._time(topic, ns))

    def log(self, twin: str, level: LogLevelName, name: str, message: str, ns: int) -> None:
        """A line of ``/{twin}/log``."""
        topic = f"/{twin}/log"
        channel = self._logs.get(twin)
        if channel is None:
            channel = self._logs[twin] = LogChannel(topic, context=self._context)
        channel.log(
            Log(timestamp=stamp(ns), level=_LEVELS[level], message=message, name=name),
            log_time=self._time(topic, ns),
        )

    def scene(self, layout: Layout, ns: int) -> None:
        """The floor: the planned path and the surveyed nails (replacing what was shown)."""
        if self._scene is None:
            self._scene = SceneUpdateChannel("/scene", context=self._context)
        when = stamp(ns)
        line = LinePrimitive(
            type=LinePrimitiveLineType.LineLoop
            if layout.closed
            else LinePrimitiveLineType.LineStrip,
            pose=FoxglovePose(position=Vector3(), orientation=yaw_quaternion(0.0)),
            thickness=PATH_THICKNESS_M,
            points=[Point3(x=x, y=y, z=0.0) for x, y in layout.waypoints],
            color=Color(r=0.2, g=0.5, b=1.0, a=1.0),
        )
        size = Vector3(x=NAIL_DIAMETER_M, y=NAIL_DIAMETER_M, z=NAIL_DIAMETER_M)
        nail_colour = Color(r=0.9, g=0.6, b=0.1, a=1.0)
        spheres = [
            SpherePrimitive(
                pose=FoxglovePose(
                    position=Vector3(x=x, y=y, z=0.0), orientation=yaw_quaternion(0.0)
                ),
                size=size,
                color=nail_colour,
            )
            for x, y in layout.nails
        ]
        update = SceneUpdate(
            entities=[
                SceneEntity(timestamp=when, frame_id=WORLD, id="path", lines=[line]),
                SceneEntity(timestamp=when, frame_id=WORLD, id="nails", spheres=spheres),
            ]
        )
        self._scene.log(update, log_time=self._time("/scene", ns))

    # ----------------------------------------------------------------------------- closing

    def flush(self) -> None:
        self._writer.flush()

    def close(self) -> None:
        """Finish the file (its summary and footer); idempotent."""
        if self.closed:
            return
        self.closed = True
        self._writer.close()
