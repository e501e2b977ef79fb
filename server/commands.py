"""The commands the loop carries out, and how a request becomes one.

REST and WebSocket share everything here: the same names, the same request models and the same
second stage, which hands what passed the request model to the twin's own validation
(:class:`twin.PathConfig`, :class:`twin.NailMapConfig`, :class:`twin.GyroDrift`) and maps its
refusals onto the request's field names. A command that comes out of :func:`parse` is valid;
the loop may still refuse it for the state it is in (a step while running).
"""

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

from pydantic import BaseModel, ValidationError

from server.errors import ApiError, FieldError, from_pydantic
from server.schemas import (
    GyroDriftRequest,
    ModeRequest,
    NoArgs,
    PathRequest,
    ResetRequest,
    ScenarioRequest,
    SpeedRequest,
    StepRequest,
)
from twin import (
    ConfigFileError,
    GyroDrift,
    NailMapConfig,
    PathConfig,
    TwinConfig,
    scenario_from_tree,
)


@dataclass(frozen=True, slots=True)
class SetPath:
    path: PathConfig
    #: Fields of NailMapConfig to take over the base configuration's (already validated).
    nails: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True, slots=True)
class SetMode:
    preset: Literal["improved", "conventional"] | None
    switches: Mapping[str, bool]


@dataclass(frozen=True, slots=True)
class SetGyroDrift:
    drift: GyroDrift


@dataclass(frozen=True, slots=True)
class ClearGyroDrift:
    pass


@dataclass(frozen=True, slots=True)
class Pause:
    pass


@dataclass(frozen=True, slots=True)
class Resume:
    pass


@dataclass(frozen=True, slots=True)
class Step:
    steps: int


@dataclass(frozen=True, slots=True)
class Reset:
    seed: int | None


@dataclass(frozen=True, slots=True)
class SetSpeed:
    speed: float


@dataclass(frozen=True, slots=True)
class LoadScenario:
    config: TwinConfig
    seed: int | None


@dataclass(frozen=True, slots=True)
class SetCompare:
    """Add (or replace) the compare twin, in the mode these name."""

    preset: Literal["improved", "conventional"] | None
    switches: Mapping[str, bool]


@dataclass(frozen=True, slots=True)
class ClearCompare:
    pass


Command = (
    SetPath
    | SetMode
    | SetGyroDrift
    | ClearGyroDrift
    | Pause
    | Resume
    | Step
    | Reset
    | SetSpeed
    | LoadScenario
    | SetCompare
    | ClearCompare
)


def build_scenario(request: ScenarioRequest) -> LoadScenario:
    """A scenario document (the shape of a scenario file, CSV inline) as a command."""
    try:
        scenario = scenario_from_tree(request.model_dump(), source="", csv_inline=True)
    except ConfigFileError as exc:
        errors = []
        for line in str(exc).splitlines():
            where, _, reason = line.removeprefix(": ").partition(": ")
            errors.append(FieldError(field=where, reason=reason or where, type="invalid"))
        raise invalid(errors) from None
    return LoadScenario(config=scenario.config, seed=scenario.seed)


def invalid(errors: list[FieldError]) -> ApiError:
    return ApiError(422, errors=errors)


def build_path(request: PathRequest) -> SetPath:
    """A path command, after the twin's own checks of the path and of the nails."""
    if request.preset is None and request.waypoints is None:
        raise invalid(
            [FieldError(field="preset", reason="give a preset or waypoints", type="missing")]
        )
    values: dict[str, Any] = {"preset": request.preset, "closed": request.closed}
    if request.waypoints is not None:
        values["waypoints"] = tuple(tuple(p) for p in request.waypoints)
    try:
        path = PathConfig(**values)
    except ValidationError as exc:
        # Model-level refusals (closed with two points, preset and waypoints together) concern
        # the waypoints when there are some, the preset otherwise.
        where = "waypoints" if request.waypoints is not None else "preset"
        raise invalid(from_pydantic(exc.errors(), default_field=where)) from None
    if request.nails is not None and (
        request.nail_spacing_m is not None or request.nail_first_at_m is not None
    ):
        raise invalid(
            [
                FieldError(
                    field="nails",
                    reason="give an explicit nail list or a spacing, not both",
                    type="value_error",
                )
            ]
        )
    nails: dict[str, Any] = {}
    if request.nails is not None:
        nails["nails"] = [{"x_m": x, "y_m": y} for x, y in request.nails]
    if request.nail_spacing_m is not None:
        nails["spacing_m"] = request.nail_spacing_m
    if request.nail_first_at_m is not None:
        nails["first_at_m"] = request.nail_first_at_m
    try:
        checked = NailMapConfig(**nails)
    except ValidationError as exc:
        raise invalid(
            [_nail_field(e) for e in from_pydantic(exc.errors(), default_field="nails")]
        ) from None
    return SetPath(path=path, nails={name: getattr(checked, name) for name in nails})


#: The request's names for the fields of NailMapConfig and NailSpec.
_NAIL_FIELDS = {"spacing_m": "nail_spacing_m", "first_at_m": "nail_first_at_m"}
_NAIL_AXES = {"x_m": "0", "y_m": "1"}


def _nail_field(error: FieldError) -> FieldError:
    """A NailMapConfig error named as the request names it (``nails.3.0``, not ``x_m``)."""
    parts = error.field.split(".")
    parts[0] = _NAIL_FIELDS.get(parts[0], parts[0])
    parts = [_NAIL_AXES.get(p, p) for p in parts]
    error.field = ".".join(parts)
    return error


def build_mode(request: ModeRequest) -> SetMode:
    switches = {
        name: value
        for name in ("heading_filter", "fuzzy_pid", "nail_correction")
        if (value := getattr(request, name)) is not None
    }
    if request.mode is None and not switches:
        raise invalid(
            [
                FieldError(
                    field="mode",
                    reason="give a mode ('improved' or 'conventional') or at least one switch",
                    type="missing",
                )
            ]
        )
    return SetMode(preset=request.mode, switches=switches)


def build_compare(request: ModeRequest) -> SetCompare:
    mode = build_mode(request)
    return SetCompare(preset=mode.preset, switches=mode.switches)


def build_drift(request: GyroDriftRequest) -> SetGyroDrift:
    try:
        drift = GyroDrift(bias_dps=request.bias_dps, ramp_dps_per_s=request.ramp_dps_per_s)
    except ValidationError as exc:
        raise invalid(from_pydantic(exc.errors())) from None
    return SetGyroDrift(drift=drift)


@dataclass(frozen=True, slots=True)
class CommandSpec:
    """A command's name, its arguments' model, and how valid arguments become the command."""

    name: str
    request: type[BaseModel]
    build: Callable[[Any], Command]
    rest: str


COMMANDS: dict[str, CommandSpec] = {
    spec.name: spec
    for spec in (
        CommandSpec("set_path", PathRequest, build_path, "PUT /api/path"),
        CommandSpec("set_mode", ModeRequest, build_mode, "PUT /api/mode"),
        CommandSpec("set_gyro_drift", GyroDriftRequest, build_drift, "PUT /api/faults/gyro-drift"),
        CommandSpec(
            "clear_gyro_drift", NoArgs, lambda _: ClearGyroDrift(), "DELETE /api/faults/gyro-drift"
        ),
        CommandSpec("pause", NoArgs, lambda _: Pause(), "POST /api/sim/pause"),
        CommandSpec("resume", NoArgs, lambda _: Resume(), "POST /api/sim/resume"),
        CommandSpec("step", StepRequest, lambda r: Step(steps=r.steps), "POST /api/sim/step"),
        CommandSpec("reset", ResetRequest, lambda r: Reset(seed=r.seed), "POST /api/sim/reset"),
        CommandSpec(
            "set_speed", SpeedRequest, lambda r: SetSpeed(speed=r.speed), "PUT /api/sim/speed"
        ),
        CommandSpec("load_scenario", ScenarioRequest, build_scenario, "PUT /api/scenario"),
        CommandSpec("set_compare", ModeRequest, build_compare, "PUT /api/compare"),
        CommandSpec("clear_compare", NoArgs, lambda _: ClearCompare(), "DELETE /api/compare"),
    )
}


def parse(name: str, args: Any, prefix: str = "args") -> Command:
    """The command ``name`` with arguments ``args`` (a JSON object), or an ApiError (4xx)."""
    spec = COMMANDS.get(name)
    if spec is None:
        known = ", ".join(COMMANDS)
        raise ApiError(
            422,
            errors=[
                FieldError(
                    field="name", reason=f"unknown command {name!r}; known: {known}", type="enum"
                )
            ],
        )
    if args is None:
        args = {}
    try:
        request = spec.request.model_validate(args)
    except ValidationError as exc:
        raise invalid(from_pydantic(exc.errors(), prefix=prefix, drop=())) from None
    try:
        return spec.build(request)
    except ApiError as exc:
        for error in exc.errors:
            error.field = f"{prefix}.{error.field}" if error.field else prefix
        raise ApiError(exc.status, errors=exc.errors) from None
