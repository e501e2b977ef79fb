"""How the service runs: ports, rates, seed and the twin's configuration file.

Every setting comes from the environment (prefix ``AGV_TWIN_``, e.g. ``AGV_TWIN_API_PORT=9000``)
or from the flags of ``agv-twin serve``, which win over the environment. The twin's own
parameters are not settings: they live in a :class:`twin.TwinConfig`, loaded from
``config_file`` (JSON or YAML) when one is given.
"""

import ipaddress
import json
import os
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import Field, SecretStr, field_validator, model_validator
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict

from twin import TwinConfig, load_scenario

#: Slowest and fastest speed factors the loop accepts (simulated seconds per wall second).
MIN_SPEED = 0.1
MAX_SPEED = 50.0

#: The repository's dashboard folder; it is served at ``/`` once it holds an ``index.html``.
DEFAULT_STATIC_DIR = Path(__file__).resolve().parent.parent / "static"


class ServerSettings(BaseSettings):
    """The service's settings, with the defaults a user gets."""

    model_config = SettingsConfigDict(env_prefix="AGV_TWIN_", extra="ignore", frozen=True)

    host: str = Field("127.0.0.1", description="Interface to listen on (loopback by default).")
    api_port: int = Field(
        8000, ge=0, le=65535, description="Port of the REST API, WebSocket and dashboard."
    )
    viser_port: int = Field(
        8080,
        ge=0,
        le=65535,
        description="Port of the viser 3-D scene (its own server; 0 takes a free port).",
    )
    scene: bool = Field(True, description="Serve the viser 3-D scene beside the API.")
    tick_rate_hz: float = Field(
        100.0, gt=0.0, le=1000.0, description="Wall-clock ticks of the loop per second."
    )
    stream_rate_hz: float = Field(
        50.0, gt=0.0, le=1000.0, description="Telemetry frames per second on the WebSocket."
    )
    viser_rate_hz: float = Field(
        30.0, gt=0.0, le=240.0, description="Scene updates per second of the viser view."
    )
    seed: int | None = Field(
        None,
        ge=0,
        le=2**63 - 1,
        description="Seed of the first run; the scenario file's, or 0, when not given.",
    )
    config_file: Path | None = Field(
        None,
        description=(
            "A scenario file (JSON or YAML: configuration overrides, seed, nail-map CSV; see "
            "twin.scenario); the twin's defaults without one."
        ),
    )
    speed: float = Field(
        1.0, ge=MIN_SPEED, le=MAX_SPEED, description="Initial speed factor (sim s per wall s)."
    )
    start_paused: bool = Field(False, description="Start with the simulation paused.")
    tick_budget: float = Field(
        0.75,
        gt=0.0,
        le=0.95,
        description=(
            "Share of a tick the twin may use to catch up with the wall clock; the rest is kept "
            "for the sockets, so a slow machine loses simulated time rather than responsiveness."
        ),
    )
    slice_s: float = Field(
        0.002,
        gt=0.0,
        le=0.05,
        description="Longest stretch the twin runs without handing control back to the sockets.",
    )
    max_lag_s: float = Field(
        0.5,
        gt=0.0,
        le=60.0,
        description=(
            "Largest backlog, in wall seconds, the simulated clock may fall behind before the "
            "rest is given up (reported as slipped time)."
        ),
    )
    socket_send_buffer_bytes: int = Field(
        65_536,
        ge=0,
        le=16 * 1_048_576,
        description=(
            "Kernel send buffer of each connection (0: the system's autotuning, up to megabytes). "
            "A small one makes a client that stops reading back up at once, so its stale "
            "frames are dropped in the service instead of queueing for seconds in the kernel."
        ),
    )
    max_body_bytes: int = Field(
        1_048_576, ge=1024, le=64 * 1_048_576, description="Largest HTTP request body."
    )
    ws_max_message_bytes: int = Field(
        65_536, ge=1024, le=16 * 1_048_576, description="Largest WebSocket command frame."
    )
    client_telemetry_slots: int = Field(
        2,
        ge=1,
        le=1000,
        description="Telemetry frames queued per client; older ones are dropped as stale.",
    )
    client_event_slots: int = Field(
        256,
        ge=1,
        le=100_000,
        description="Nail, event, ack and error frames queued per client before the oldest drop.",
    )
    event_log_size: int = Field(
        10_000, ge=10, le=1_000_000, description="Events kept for GET /api/events."
    )
    command_timeout_s: float = Field(
        10.0, gt=0.0, le=600.0, description="How long a request waits for the loop to answer."
    )
    log_level: Literal["critical", "error", "warning", "info", "debug"] = Field(
        "info", description="Log level of the service and uvicorn."
    )
    static_dir: Path = Field(
        DEFAULT_STATIC_DIR, description="Dashboard folder served at / when it has an index.html."
    )

    token: SecretStr | None = Field(
        None,
        min_length=8,
        max_length=512,
        description=(
            "Steering token: when set, every REST call that changes something and every "
            "WebSocket command must carry it (Authorization: Bearer …); reading stays open. "
            "Required to listen on anything but loopback. Never logged."
        ),
    )
    cors_origins: Annotated[tuple[str, ...], NoDecode] = Field(
        (),
        description=(
            "Browser origins allowed to call the API across origins (comma-separated, or a "
            "JSON list); none by default."
        ),
    )
    allowed_hosts: Annotated[tuple[str, ...], NoDecode] = Field(
        (),
        description=(
            "Host names the service answers to besides IP addresses and localhost "
            "(comma-separated, or a JSON list), e.g. the machine's name on a network; "
            "requests for other names are refused (a guard against DNS rebinding)."
        ),
    )
    ws_command_rate_hz: float = Field(
        20.0, gt=0.0, le=10_000.0, description="Sustained WebSocket commands per second per client."
    )
    ws_command_burst: int = Field(
        40, ge=1, le=100_000, description="WebSocket commands a client may send in one burst."
    )
    ws_flood_strikes: int = Field(
        200,
        ge=1,
        le=1_000_000,
        description=(
            "Throttled WebSocket frames ('429 slow down'), counted until the client slows down "
            "enough for its bucket to fill again, after which it is disconnected (close 1008)."
        ),
    )
    metrics: bool | None = Field(
        None,
        description=(
            "Serve Prometheus metrics at /metrics: on by default when listening on loopback "
            "only, off beyond it unless set to true."
        ),
    )
    max_header_bytes: int = Field(
        16_384,
        ge=1024,
        le=1_048_576,
        description=(
            "Largest request head (request line and all headers, cookies included); a larger "
            "one is refused with 400 as it arrives, before it is parsed."
        ),
    )
    header_timeout_s: float = Field(
        10.0,
        gt=0.0,
        le=300.0,
        description=(
            "Longest a client may take to send a request's head, from its first byte (or the "
            "connection); a slower one is disconnected (a guard against slow-header clients)."
        ),
    )
    keep_alive_timeout_s: int = Field(
        5, ge=1, le=300, description="Longest an idle keep-alive connection is kept, seconds."
    )
    max_connections: int = Field(
        256,
        ge=8,
        le=100_000,
        description=(
            "Open connections (WebSockets included) and requests in progress at most; past it "
            "a request gets 503 and the connection is closed."
        ),
    )
    shutdown_timeout_s: float = Field(
        1.0,
        ge=0.0,
        le=60.0,
        description="Longest wait for open connections to finish when the service stops.",
    )

    compare_max_catch_up_s: float = Field(
        600.0,
        ge=0.0,
        le=86_400.0,
        description=(
            "Longest simulated time a compare twin added mid-run is advanced to join the main "
            "twin; past it, adding one is refused (409) until a reset."
        ),
    )
    recordings_dir: Path | None = Field(
        None,
        description=(
            "Directory of the MCAP recordings; by default agv-twin/recordings in the user's "
            "data directory ($XDG_DATA_HOME, or ~/.local/share)."
        ),
    )
    recordings_quota_bytes: int = Field(
        1 << 30,
        ge=1 << 20,
        le=1 << 50,
        description=(
            "Disk the recordings may take together; the oldest finished ones are deleted first."
        ),
    )

    @field_validator("cors_origins", "allowed_hosts", mode="before")
    @classmethod
    def _split_list(cls, value: Any) -> Any:
        if isinstance(value, str):
            text = value.strip()
            if text.startswith("["):
                return tuple(json.loads(text))
            return tuple(o.strip() for o in text.split(",") if o.strip())
        return value

    @property
    def token_value(self) -> str | None:
        """The token as text (None when steering is open)."""
        return self.token.get_secret_value() if self.token is not None else None

    @property
    def recordings_path(self) -> Path:
        """Where recordings are written: ``recordings_dir``, or the user's data directory's."""
        if self.recordings_dir is not None:
            return self.recordings_dir
        return user_data_dir() / "agv-twin" / "recordings"

    @property
    def metrics_served(self) -> bool:
        """Whether ``GET /metrics`` is served."""
        return self.metrics if self.metrics is not None else self.loopback

    @property
    def loopback(self) -> bool:
        """Whether the service listens on loopback only."""
        return is_loopback(self.host)

    @model_validator(mode="after")
    def _stream_within_ticks(self) -> "ServerSettings":
        if self.stream_rate_hz > self.tick_rate_hz:
            raise ValueError(
                f"stream_rate_hz ({self.stream_rate_hz:g}) cannot exceed tick_rate_hz "
                f"({self.tick_rate_hz:g}): frames are published on ticks"
            )
        return self


def user_data_dir() -> Path:
    """The user's data directory (XDG): ``$XDG_DATA_HOME``, or ``~/.local/share``."""
    xdg = os.environ.get("XDG_DATA_HOME", "").strip()
    return Path(xdg) if xdg and Path(xdg).is_absolute() else Path.home() / ".local" / "share"


def is_loopback(host: str) -> bool:
    """Whether ``host`` names a loopback interface only (``0.0.0.0``, ``::`` and names
    other than ``localhost`` do not)."""
    if host.strip().lower() in ("localhost", "localhost."):
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


class InsecureBindError(ValueError):
    """Listening beyond loopback with no token: anyone on the network could steer."""


def check_exposure(settings: ServerSettings) -> None:
    """Refuse to listen beyond loopback without a steering token."""
    if settings.token is None and not settings.loopback:
        raise InsecureBindError(
            f"refusing to listen on {settings.host!r} without a token: anyone who can reach "
            "that address could steer the twin. Set AGV_TWIN_TOKEN (at least 8 characters; "
            "clients then send 'Authorization: Bearer <token>') or listen on 127.0.0.1."
        )


def load_scenario_for(settings: ServerSettings) -> tuple[TwinConfig, int]:
    """The twin configuration and the first seed: the scenario file's (if any), with the
    settings' seed winning over the file's."""
    scenario = load_scenario(settings.config_file)
    seed = settings.seed if settings.seed is not None else scenario.seed
    return scenario.config, 0 if seed is None else seed
