"""The service's message schemas: REST requests and responses, WebSocket frames.

Requests are kept apart from responses. Request models are strict at the edge: no unknown
fields, no NaN or infinity (Python's ``json`` module reads ``NaN`` and ``1e999`` as floats, so
finiteness is checked here, where the field can be named), no strings for numbers or booleans,
and list lengths bounded before anything reaches the twin. The twin's own validation
(:class:`twin.PathConfig`, :class:`twin.GyroDrift`, :class:`twin.NailMapConfig`) then runs on
what passes, in :mod:`server.commands`.

The WebSocket frames are the one contract of what the service publishes: the service builds
them as these models (serialised once per publication, NaN and infinities as ``null``), the
viser scene reads them, and the JSON Schema at ``GET /api/schema/ws`` (:func:`ws_json_schema`)
is generated from them, versioned by :data:`WS_SCHEMA_VERSION`. The twin's own records
(:class:`twin.Pose`, :class:`twin.WheelState`, :class:`twin.FilterState`, :class:`twin.Metrics`,
:class:`twin.NailEvent`, :class:`twin.InjectedDrift`) are their field types as they are; where
the twin may hold a NaN (a filter before its first update, a nail that was missed), the wire
schema says ``null`` (:class:`NullWhenNotFinite`).
"""

import copy
import dataclasses
from collections.abc import Collection, Mapping
from typing import Annotated, Any, Literal

import pydantic
import pydantic_core
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    GetCoreSchemaHandler,
    StrictBool,
    StrictFloat,
    StrictInt,
    TypeAdapter,
    WithJsonSchema,
    computed_field,
)
from pydantic_core import CoreSchema, core_schema

from server.errors import FieldError
from server.settings import MAX_SPEED, MIN_SPEED
from twin import (
    MAX_COORDINATE_M,
    MAX_NAILS,
    MAX_WAYPOINTS,
    FilterState,
    InjectedDrift,
    LineStatus,
    Metrics,
    NailEvent,
    Pose,
    WheelState,
)

#: Version of the WebSocket message schema; a change that breaks a client bumps it
#: (2: the PID gains moved from ``gains`` into ``wheels``, beside the rest of each wheel).
WS_SCHEMA_VERSION = 2

#: Most base steps one single-step command may ask for (one simulated minute at 1 ms).
MAX_STEP_STEPS = 60_000

Point = tuple[StrictFloat, StrictFloat]
#: A point in an answer: [x, y] in metres. Documented as a plain two-number array rather than
#: with ``prefixItems``, which some OpenAPI tooling (schemathesis' response check) misreads.
XY = Annotated[
    tuple[float, float],
    WithJsonSchema(
        {"type": "array", "items": {"type": "number"}, "minItems": 2, "maxItems": 2},
        mode="serialization",
    ),
]
LoopState = Literal["running", "paused", "fault"]


class Request(BaseModel):
    """Base of the request bodies: frozen, no unknown fields, finite numbers only."""

    model_config = ConfigDict(frozen=True, extra="forbid", allow_inf_nan=False)


class Response(BaseModel):
    """Base of the response bodies and frames."""

    model_config = ConfigDict(frozen=True)


# ---------------------------------------------------------------------------------- requests


class PathRequest(Request):
    """A new path: a preset, or waypoints; optionally how the nails are laid along it."""

    preset: Literal["trapezoid", "curve"] | None = Field(
        None, description="A preset path: 'trapezoid' (closed) or 'curve' (open S curve)."
    )
    waypoints: list[Point] | None = Field(
        None,
        max_length=MAX_WAYPOINTS,
        description=(
            f"Polyline vertices [x, y] in metres, in the order of travel: 2 to {MAX_WAYPOINTS} "
            f"(3 for a closed path), |x|, |y| <= {MAX_COORDINATE_M:g} m, no repeated points."
        ),
    )
    closed: StrictBool | None = Field(
        None, description="Whether the last waypoint joins the first (waypoints only)."
    )
    nail_spacing_m: StrictFloat | None = Field(
        None, description="Lay a nail every this many metres of path (0.1 to 100)."
    )
    nail_first_at_m: StrictFloat | None = Field(
        None, description="Arc length of the first nail from the start (0 to 100)."
    )
    nails: list[Point] | None = Field(
        None,
        max_length=MAX_NAILS,
        description=f"An explicit nail map [x, y] in metres (at most {MAX_NAILS}); replaces spacing.",
    )


class ModeRequest(Request):
    """A mode by name, or switches over the current one (or over the named one)."""

    mode: Literal["improved", "conventional"] | None = Field(
        None, description="'improved' (all three improvements) or 'conventional' (none)."
    )
    heading_filter: StrictBool | None = Field(None, description="Heading from the Kalman filter.")
    fuzzy_pid: StrictBool | None = Field(None, description="Fuzzy self-tuning of the speed PID.")
    nail_correction: StrictBool | None = Field(None, description="Drift removal at the nails.")


class GyroDriftRequest(Request):
    """A gyro drift injected from now on: a bias step plus a ramp."""

    bias_dps: StrictFloat = Field(0.0, description="Bias step in °/s (|bias| <= 50).")
    ramp_dps_per_s: StrictFloat = Field(
        0.0, description="Bias ramp in °/s per second (|ramp| <= 5)."
    )


class SpeedRequest(Request):
    """The speed factor: simulated seconds per wall-clock second."""

    speed: StrictFloat = Field(ge=MIN_SPEED, le=MAX_SPEED, description="Speed factor.")


class StepRequest(Request):
    """Advance a paused simulation by whole base steps."""

    steps: StrictInt = Field(
        1, ge=1, le=MAX_STEP_STEPS, description="Base steps (1 ms each by default)."
    )


class ResetRequest(Request):
    """Restart the run from the start of the path, optionally with another seed."""

    seed: StrictInt | None = Field(None, ge=0, le=2**63 - 1, description="Seed of the new run.")


class FitInfo(BaseModel):
    """The calibration that made a scenario (``agv-twin calibrate``)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    id: str = Field(max_length=64, description="The fit's id (calibration.json, report.md).")
    source: str = Field(max_length=500, description="The target file the fit was made to.")
    parameters: list[str] = Field(
        default_factory=list, max_length=100, description="The fields it fitted, dotted."
    )
    sigma: dict[str, float] = Field(
        default_factory=dict,
        max_length=100,
        description=(
            "The 1σ uncertainty of each fitted field, in its own unit, from the objective's "
            "curvature (calibration.json has the intervals and correlations)."
        ),
    )


class ScenarioMeta(Request):
    """A scenario file's ``scenario`` block: its name and, if a calibration wrote it, the fit."""

    name: str = Field(min_length=1, max_length=200, description="What the scenario is.")
    fit: FitInfo | None = Field(None, description="The calibration that made it, if one did.")


class ScenarioRequest(BaseModel):
    """A scenario, as in a scenario file: configuration fields merged into the defaults (e.g.
    ``{"gyro": {"turn_on_bias_sigma_dps": 0.02}}``), an optional seed, an optional nail map
    as CSV text (header ``x_m,y_m[,id]``) and an optional ``scenario`` block naming it (the
    one ``agv-twin calibrate`` writes, with its fit). The run restarts with it."""

    model_config = ConfigDict(frozen=True, extra="allow", allow_inf_nan=False)

    seed: StrictInt | None = Field(None, ge=0, le=2**63 - 1, description="Seed of the new run.")
    nail_map_csv: str | None = Field(
        None, max_length=4_000_000, description="A nail map as CSV text: x_m,y_m[,id]."
    )
    scenario: ScenarioMeta | None = Field(
        None, description="The scenario's name and, for a calibrated one, its fit."
    )


class NoArgs(Request):
    """A command without arguments."""


# --------------------------------------------------------------------- the twin's records
# The twin's dataclasses are the field types as they are: pydantic generates their schema, and
# a snapshot's records go into a frame without a copy.


def _dataclass_fields(schema: CoreSchema) -> list[Any]:
    """The field schemas of a dataclass core schema (its ``dataclass-args``)."""
    args: Any = schema["schema"]
    fields: list[Any] = args["fields"]
    return fields


def _on_the_wire(
    schema: CoreSchema,
    nullable: Collection[str],
    choices: Mapping[str, tuple[str, ...]] | None = None,
) -> CoreSchema:
    """A dataclass schema whose ``nullable`` fields may be null (a NaN is sent as null) and
    whose ``choices`` fields take one of the given strings."""
    for field in _dataclass_fields(schema):
        name = field["name"]
        if name in nullable:
            field["schema"] = core_schema.nullable_schema(field["schema"])
        if choices and name in choices:
            field["schema"] = core_schema.literal_schema(list(choices[name]))
    return schema


class NullWhenNotFinite:
    """Marks the float fields of a twin dataclass that may hold a NaN: they are sent as null,
    and the schema says so (``Annotated[FilterState, NullWhenNotFinite("innovation_rad")]``)."""

    def __init__(self, *names: str) -> None:
        self.names = frozenset(names)

    def __get_pydantic_core_schema__(
        self, source: type[Any], handler: GetCoreSchemaHandler
    ) -> CoreSchema:
        # A copy without the shared definition's ref: the dataclass may be used elsewhere
        # without the marker.
        schema: Any = copy.deepcopy(handler.resolve_ref_schema(handler(source)))
        schema.pop("ref", None)
        return _on_the_wire(schema, self.names)


def record_fields(record: Any) -> dict[str, Any]:
    """The fields of a twin record by name (shallow: nested records stay as they are)."""
    return {field.name: getattr(record, field.name) for field in dataclasses.fields(record)}


# --------------------------------------------------------------------------------- responses


class ModeInfo(Response):
    name: Literal["improved", "conventional", "custom"] = Field(
        description="'custom' when only some of the improvements are on."
    )
    heading_filter: bool
    fuzzy_pid: bool
    nail_correction: bool


@pydantic.dataclasses.dataclass(frozen=True)
class GyroDriftInfo(InjectedDrift):
    """The gyro drift injected by the user (°/s and °/s per second), with whether one is."""

    @classmethod
    def of(cls, drift: InjectedDrift) -> "GyroDriftInfo":
        return cls(**record_fields(drift))

    @computed_field(description="Whether a non-zero drift is injected.")  # type: ignore[prop-decorator]
    @property
    def active(self) -> bool:
        return super().active


class FaultsInfo(Response):
    gyro_drift: GyroDriftInfo
    kinds: list[str] = Field(description="The fault kinds that can be injected.")


class ScenarioInfo(Response):
    """Which scenario the run uses: its name, where it came from and, if calibrated, the fit."""

    name: str = Field(
        description="The scenario block's name; else the file's name, 'defaults' or 'unnamed'."
    )
    origin: Literal["defaults", "file", "api"] = Field(
        description="The built-in defaults, the --config file, or PUT /api/scenario."
    )
    fit: FitInfo | None = Field(description="The calibration that made the scenario, if one did.")


#: The scenario of a service started without a --config file.
DEFAULT_SCENARIO = ScenarioInfo(name="defaults", origin="defaults", fit=None)


class SimStatus(Response):
    """Where the simulation stands."""

    state: LoopState
    paused: bool = Field(description="Paused by a command (the state may also be 'fault').")
    speed: float = Field(description="Speed factor.")
    t_s: float = Field(description="Simulated time since the reset.")
    step: int = Field(description="Base steps since the reset.")
    run: int = Field(description="Counts resets and path changes since start-up.")
    seed: int
    fault: str | None = Field(description="Why the loop is in the fault state.")
    lag_s: float = Field(description="Simulated seconds the twin is behind the wall clock.")
    scenario: ScenarioInfo = Field(
        DEFAULT_SCENARIO, description="The scenario the run uses (the last one loaded)."
    )


class PresetInfo(Response):
    name: str
    closed: bool
    length_m: float
    waypoints: list[XY]


class PathInfo(Response):
    """The path being driven and its nails."""

    preset: str | None
    closed: bool
    length_m: float
    waypoints: list[XY]
    vertex_s_m: list[float] = Field(description="Arc length of each waypoint from the start.")
    nails: list[XY] = Field(description="Surveyed nail positions [x, y], m.")
    nail_spacing_m: float | None = Field(description="Spacing, or null for an explicit list.")
    path_rev: int = Field(description="Counts path changes since start-up.")
    run: int


class MetricsInfo(Response):
    twin: str
    t_s: float
    run: int
    mode: ModeInfo
    metrics: Metrics = Field(description="The running figures (the paper's Table 3 and more).")


class AxisFigures(Response):
    """A figure on each floor axis (the paper's Table 3 gives mean |dx| and mean |dy|)."""

    x: float | None
    y: float | None


class Reduction(AxisFigures):
    """``1 − improved / conventional`` on mean |dx| and mean |dy| (a fraction; null while the
    denominator is 0), and which twin is which."""

    improved: Literal["main", "compare"]
    conventional: Literal["main", "compare"]


class PaperTable3(Response):
    """The paper's Table 3 for one path: mean deviations in cm, and their reduction."""

    path: Literal["trapezoid", "curve"]
    improved_cm: AxisFigures
    conventional_cm: AxisFigures
    reduction: AxisFigures


class MetricsReport(Response):
    """The running figures of each twin, and, with a compare twin, the live reduction beside
    the paper's."""

    main: MetricsInfo
    compare: MetricsInfo | None = Field(description="Null when no compare twin runs.")
    reduction: Reduction | None = Field(description="Null when no compare twin runs.")
    paper: PaperTable3 | None = Field(description="Null on a path the paper does not report.")


class CompareInfo(Response):
    """The compare twin: another mode on the same seed, path, nails and faults as main."""

    twin: Literal["compare"]
    mode: ModeInfo
    seed: int
    run: int
    t_s: float = Field(description="Simulated time of the run when it was added.")
    caught_up_steps: int = Field(description="Base steps it was advanced to join main.")


class LoopHealth(Response):
    state: Literal["starting", "running", "paused", "fault", "stopped"]
    ticks: int
    overruns: int = Field(description="Ticks that took longer than their period.")
    t_s: float
    speed: float
    lag_s: float = Field(description="Simulated seconds behind the wall clock now.")
    slipped_s: float = Field(description="Simulated seconds given up because the twin lagged.")
    sim_rate: float = Field(description="Measured simulated seconds per wall second (last 1 s).")
    step_cost_us: float = Field(description="Measured wall time of one base step.")
    fault: str | None
    uptime_s: float


class StreamHealth(Response):
    clients: int
    published: int = Field(description="Frames published to the hub since start-up.")
    sent: int = Field(description="Frames written to clients.")
    dropped: int = Field(description="Stale frames dropped for slow clients.")
    stalled: int = Field(description="Clients whose last send has waited over a second.")
    stream_rate_hz: float


class NavigationHealth(Response):
    """The first twin's guide line: a vehicle can run, and the loop be ``ok``, while it is
    lost (``line.state``), stopped with the alarm raised (``line.response``), or going
    nowhere (``stalled``)."""

    twin: str
    nail_correction: bool = Field(description="Whether the nails are read (else line is off).")
    line: LineStatus
    stalled: bool = Field(description="No progress along the path for the stall time.")


class Health(Response):
    status: Literal["ok", "fault", "down"]
    version: str
    loop: LoopHealth
    stream: StreamHealth
    navigation: NavigationHealth | None = Field(
        description="The first twin's guide line; null before the simulation has started."
    )


# ------------------------------------------------------------------------- websocket frames


class Headings(Response):
    true_rad: float = Field(description="True yaw.")
    filtered_rad: float = Field(description="The heading filter's estimate.")
    inertial_rad: float = Field(description="The inertial unit's integrated gyro angle.")


class Wheels(Response):
    """Each drive wheel: setpoint, encoder speed, true speed, voltage, current and the speed
    loop's PID gains (fuzzy-tuned or fixed)."""

    left: WheelState
    right: WheelState


class FaultState(Response):
    gyro_drift: GyroDriftInfo
    gyro_bias_rad_s: float = Field(description="The gyro's whole bias now (truth).")
    injected_drift_rad_s: float = Field(description="The injected part of it.")


class Guidance(Response):
    v_cmd_m_s: float
    omega_cmd_rad_s: float
    progress_m: float
    cross_track_m: float
    ref_x_m: float
    ref_y_m: float
    finished: bool = Field(description="The end of an open path is reached.")


class Navigation(Response):
    """The guide line of nails and the progress watch: what a driver's display would alarm on."""

    line: LineStatus
    stalled: bool = Field(description="No progress along the path for the stall time.")


class HelloFrame(Response):
    """Sent once on connection."""

    type: Literal["hello"]
    schema_version: int
    server_version: str
    twins: list[str]
    stream_rate_hz: float
    last_event_id: int = Field(description="Cursor for GET /api/events?since= to catch up.")
    status: SimStatus


class TelemetryFrame(Response):
    """The state of one twin, at the stream rate (and after every command)."""

    type: Literal["telemetry"]
    seq: int = Field(description="Increases by one per frame of this twin.")
    twin: str
    wall_time: float = Field(description="Unix time at which the frame's snapshot was taken.")
    t_s: float = Field(description="Simulated time since the reset.")
    step: int
    run: int
    seed: int
    state: LoopState
    speed: float = Field(description="Speed factor.")
    path_rev: int
    mode: ModeInfo
    true_pose: Pose
    estimate: Pose
    dead_reckoning: Pose
    headings: Headings
    wheels: Wheels
    faults: FaultState
    guidance: Guidance
    filter: Annotated[
        FilterState, NullWhenNotFinite("innovation_rad", "innovation_variance_rad2")
    ] = Field(
        description="The heading filter's diagnostics; the innovation is null before "
        "the first update."
    )
    metrics: Metrics = Field(description="The running figures (the paper's Table 3 and more).")
    navigation: Navigation


#: What a nail frame's ``kind`` can be (see :class:`twin.NailEvent`).
NAIL_KINDS = ("read", "ambiguous", "clipped", "unmatched", "missed")
#: Fields of a nail event that are NaN (null on the wire) when there is nothing to report:
#: the nail's position for an unmatched reading, the offsets for a missed nail.
NAIL_NULLABLE = ("nail_x_m", "nail_y_m", "delta_d_m", "true_bar_offset_m")


@pydantic.dataclasses.dataclass(frozen=True, kw_only=True)
class NailFrame(NailEvent):
    """One pass of the sensor bar over a nail, sent the tick it happens: the twin's
    :class:`twin.NailEvent`, and where it comes from. ``kind`` read: within the calibrated
    range; ambiguous: near the edge of the bar's reach; clipped: beyond the calibrated range,
    weighed as a coarse fix; unmatched: no map nail near (``nail_x_m``, ``nail_y_m`` null), not
    used; missed: not seen (``delta_d_m`` null). ``decision`` applied, gated or unused."""

    type: Literal["nail"]
    id: int = Field(description="Event-log id (GET /api/events).")
    twin: str
    wall_time: float
    run: int

    @classmethod
    def __get_pydantic_core_schema__(cls, source: Any, handler: GetCoreSchemaHandler) -> CoreSchema:
        schema = handler(source)
        # The class's own schema (behind its ref): the changes hold wherever it is used.
        _on_the_wire(handler.resolve_ref_schema(schema), NAIL_NULLABLE, {"kind": NAIL_KINDS})
        return schema

    @classmethod
    def of(cls, event: NailEvent, *, twin: str, wall_time: float, run: int) -> "NailFrame":
        """The frame of one event, without its id (the event log gives it one)."""
        return cls(
            **record_fields(event), type="nail", id=0, twin=twin, wall_time=wall_time, run=run
        )

    def with_id(self, event_id: int) -> "NailFrame":
        return dataclasses.replace(self, id=event_id)


EventKind = Literal[
    "mode",
    "path",
    "fault",
    "sim",
    "loop",
    "finished",
    "scenario",
    "compare",
    "recording",
    "line",
    "stall",
]


class EventFrame(Response):
    """A change of mode, path, fault or simulation state, or of the loop's health."""

    type: Literal["event"]
    id: int = Field(description="Event-log id (GET /api/events).")
    twin: str
    wall_time: float
    t_s: float
    run: int
    kind: EventKind
    data: dict[str, Any]

    def with_id(self, event_id: int) -> "EventFrame":
        return self.model_copy(update={"id": event_id})


#: Longest string id a command may carry.
MAX_ID_CHARS = 128

CommandId = Annotated[str, Field(max_length=MAX_ID_CHARS)] | StrictInt | None


class AckFrame(Response):
    """A command was carried out."""

    type: Literal["ack"]
    id: CommandId
    name: str
    result: dict[str, Any] | None = Field(
        description="What the matching REST call returns (null for clear_compare)."
    )


class ErrorFrame(Response):
    """A command or frame was refused; nothing changed."""

    type: Literal["error"]
    id: CommandId = Field(description="The command's id, or null if it could not be read.")
    code: int = Field(description="The HTTP status the same refusal gets over REST.")
    detail: str
    errors: list[FieldError] = Field(description="[{field, reason, type}, ...]")


#: A frame the event log keeps.
LoggedFrame = NailFrame | EventFrame


class EventsPage(Response):
    """Events with ids greater than ``since``, newest last."""

    events: list[LoggedFrame]
    next: int = Field(description="Pass as ?since= to get what comes after.")
    first_id: int = Field(description="Oldest id still kept (the log is bounded).")
    truncated: bool = Field(description="Events after `since` were already dropped from the log.")


def dumps(frame: Any) -> str:
    """One frame as JSON text (NaN and infinities as null)."""
    return pydantic_core.to_json(frame, inf_nan_mode="null").decode()


# ---------------------------------------------------------------------------- client frames


class _Command(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    type: Literal["command"]
    id: CommandId = Field(None, description="Echoed in the ack or error frame.")
    token: str | None = Field(
        None,
        max_length=512,
        description=(
            "The steering token, when one is configured and the connection did not present it "
            "at connect; never echoed."
        ),
    )


class SetPathCommand(_Command):
    name: Literal["set_path"]
    args: PathRequest


class SetModeCommand(_Command):
    name: Literal["set_mode"]
    args: ModeRequest


class SetGyroDriftCommand(_Command):
    name: Literal["set_gyro_drift"]
    args: GyroDriftRequest


class ClearGyroDriftCommand(_Command):
    name: Literal["clear_gyro_drift"]
    args: NoArgs = Field(default_factory=NoArgs)


class PauseCommand(_Command):
    name: Literal["pause"]
    args: NoArgs = Field(default_factory=NoArgs)


class ResumeCommand(_Command):
    name: Literal["resume"]
    args: NoArgs = Field(default_factory=NoArgs)


class StepCommand(_Command):
    name: Literal["step"]
    args: StepRequest = Field(default_factory=StepRequest)


class ResetCommand(_Command):
    name: Literal["reset"]
    args: ResetRequest = Field(default_factory=ResetRequest)


class SetSpeedCommand(_Command):
    name: Literal["set_speed"]
    args: SpeedRequest


class LoadScenarioCommand(_Command):
    name: Literal["load_scenario"]
    args: ScenarioRequest = Field(default_factory=ScenarioRequest)


class SetCompareCommand(_Command):
    name: Literal["set_compare"]
    args: ModeRequest


class ClearCompareCommand(_Command):
    name: Literal["clear_compare"]
    args: NoArgs = Field(default_factory=NoArgs)


CommandFrame = Annotated[
    SetPathCommand
    | SetModeCommand
    | SetGyroDriftCommand
    | ClearGyroDriftCommand
    | PauseCommand
    | ResumeCommand
    | StepCommand
    | ResetCommand
    | SetSpeedCommand
    | LoadScenarioCommand
    | SetCompareCommand
    | ClearCompareCommand,
    Field(discriminator="name"),
]

ServerFrame = Annotated[
    HelloFrame | TelemetryFrame | NailFrame | EventFrame | AckFrame | ErrorFrame,
    Field(discriminator="type"),
]

server_frame_adapter: TypeAdapter[Any] = TypeAdapter(ServerFrame)
command_frame_adapter: TypeAdapter[Any] = TypeAdapter(CommandFrame)


def ws_json_schema() -> dict[str, Any]:
    """The JSON Schema (2020-12) of every WebSocket message, both ways, with its version."""
    # What the service sends is described as it is sent (with computed fields such as a
    # drift's `active`); what it takes, as it is read.
    server = server_frame_adapter.json_schema(mode="serialization")
    client = command_frame_adapter.json_schema()
    defs: dict[str, Any] = {**server.pop("$defs", {}), **client.pop("$defs", {})}
    defs["ServerMessage"] = {"description": "A frame the service sends.", **server}
    defs["ClientMessage"] = {"description": "A command a client sends.", **client}
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "$id": f"urn:agv-twin:ws:v{WS_SCHEMA_VERSION}",
        "title": "agv-twin WebSocket messages (/ws/telemetry)",
        "version": WS_SCHEMA_VERSION,
        "oneOf": [{"$ref": "#/$defs/ServerMessage"}, {"$ref": "#/$defs/ClientMessage"}],
        "$defs": defs,
    }


class ViewsInfo(Response):
    """Where the views of the twin are served."""

    viser_url: str | None = Field(
        description="Address of the viser 3-D scene as the service binds it; null when off."
    )


class ViewCursorRequest(Request):
    """Show a recording in the 3-D scene at an instant of its timeline (the dashboard sends it
    while it plays or seeks one)."""

    recording: str = Field(
        pattern=r"^[0-9A-Za-z][0-9A-Za-z_-]{0,63}$", description="The recording's id."
    )
    t_s: float = Field(
        ge=0.0, le=1e9, description="The instant, s on the recording's timeline (time_s)."
    )


class ViewCursor(Response):
    """What the 3-D scene shows of a recording (``GET``/``PUT /api/views/cursor``)."""

    recording: str
    t_s: float = Field(description="The instant asked for, s on the recording's timeline.")
    start_t_s: float = Field(description="The recording's first instant, s.")
    end_t_s: float = Field(description="Its last instant, s.")
    shown_t_s: float | None = Field(
        description="The instant of the main twin's recorded frame the scene shows (the last at "
        "or before t_s); null while the recording is being read."
    )
    shown_true_xy: XY | None = Field(
        description="The true position of the vehicle the scene shows then, m."
    )


class ScenarioValue(Response):
    """A fitted configuration field and its value in the running configuration."""

    name: str = Field(description="The field, dotted (gyro.turn_on_bias_sigma_dps).")
    value: float | int | bool | str | None = Field(description="Its value in the run.")
    sigma: float | None = Field(
        None, description="The fit's 1σ uncertainty of it, when the fit gave one."
    )


class ScenarioView(Response):
    """Which scenario the run uses, with the values of the fitted fields (the dashboard's
    scenario box)."""

    scenario: ScenarioInfo
    fitted: list[ScenarioValue] = Field(
        description="The fit's parameters and their values in the running configuration "
        "(empty without a fit)."
    )


# -------------------------------------------------------------------------------- recordings

RecordingState = Literal["recording", "finished", "dropped", "incomplete"]


class RecordingInfo(Response):
    """One recording (an MCAP file) and where it stands."""

    id: str
    state: RecordingState = Field(
        description="'dropped': deleted to keep within the quota; 'incomplete': left without "
        "its summary by a service that died."
    )
    file: str = Field(description="The file's name in the recordings directory.")
    size_bytes: int
    messages: int = Field(description="MCAP messages written.")
    dropped_messages: int = Field(description="Frames not recorded because the writer lagged.")
    start_t_s: float | None = Field(description="Start on the recording's timeline, s.")
    end_t_s: float | None = Field(description="End on the recording's timeline, s.")
    start_wall_time: float | None = Field(description="Unix time at the start.")
    end_wall_time: float | None = Field(description="Unix time at the end.")
    reason: str | None = Field(
        description="Why it ended: 'stopped', 'shutdown', 'quota', or 'error: …'."
    )


class RecordingsList(Response):
    recordings: list[RecordingInfo] = Field(description="Oldest first.")
    quota_bytes: int
    used_bytes: int


class RecordedFrame(Response):
    """A JSON frame of a recording, on the recording's timeline."""

    time_s: float = Field(description="Its log time, s on the recording's timeline.")
    topic: str
    frame: dict[str, Any] = Field(description="The frame as the WebSocket sent it.")


class RecordedFramesPage(Response):
    frames: list[RecordedFrame]
    from_s: float
    to_s: float | None
    next_from_s: float | None = Field(description="Pass as from_s for the rest (if truncated).")
    next_skip: int = Field(description="Pass as skip with next_from_s.")
    truncated: bool
