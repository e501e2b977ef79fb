"""The app factory: ``create_app(settings)`` builds one service around one loop.

The lifespan owns the long-lived objects (the loop and its twins, the hub, the event log) and
keeps them on ``app.state.runtime``: nothing lives at module level, so a process (a test) may
build as many apps as it likes. Errors of every kind get the one shape of
:mod:`server.errors`.
"""

import asyncio
import logging
import re
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from typing import Any

from fastapi import Depends, FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.middleware.cors import CORSMiddleware
from fastapi.responses import JSONResponse
from fastapi.staticfiles import StaticFiles
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.routing import Match, Mount
from starlette.types import Scope

from server.auth import document_security, require_token
from server.commands import file_scenario_info
from server.deps import Runtime
from server.errors import ApiError, ErrorBody, FieldError, from_pydantic, summarize
from server.events import EventLog
from server.hub import Hub
from server.limits import BodySizeLimitMiddleware, WriteRateLimitMiddleware
from server.loop import SimLoop, TwinFactory
from server.monitoring import install_metrics
from server.origin import OriginMiddleware, OriginPolicy
from server.recording import RecordingManager
from server.routes import ROUTERS, ws
from server.scene_bridge import SceneBridge
from server.settings import ServerSettings, check_exposure, load_scenario_for
from server.version import VERSION
from twin import TwinConfig

log = logging.getLogger(__name__)

DESCRIPTION = """\
The digital twin of an AGV with an improved inertial navigation system, run in real time.

Watch it on the WebSocket `/ws/telemetry` (schema: `GET /api/schema/ws`), steer it here.
Every refusal is a 4xx whose body names the field and the reason; a refused request changes
nothing.
"""


def _error_response(status: int, body: ErrorBody) -> JSONResponse:
    return JSONResponse(status_code=status, content=body.model_dump())


def install_error_handlers(app: FastAPI) -> None:
    @app.exception_handler(ApiError)
    async def api_error(_request: Request, exc: ApiError) -> JSONResponse:
        response = _error_response(exc.status, exc.body())
        if exc.status == 401:
            response.headers["WWW-Authenticate"] = 'Bearer realm="agv-twin"'
        return response

    @app.exception_handler(RequestValidationError)
    async def validation_error(_request: Request, exc: RequestValidationError) -> JSONResponse:
        errors = from_pydantic(exc.errors(), default_field="body")
        for error in errors:
            if error.field == "body" and error.type == "model_attributes_type":
                error.reason = "the body must be a JSON object (Content-Type: application/json)"
        return _error_response(422, ErrorBody(detail=summarize(errors), errors=errors))

    @app.exception_handler(StarletteHTTPException)
    async def http_error(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        detail = str(exc.detail)
        if exc.status_code == 400 and detail == BODY_PARSE_ERROR:
            # FastAPI's answer to a JSON body that is not UTF-8: the same refusal as any other
            # body that is not JSON.
            reason = "the body is not valid JSON (not UTF-8 text)"
            error = FieldError(field="body", reason=reason, type="json_invalid")
            return _error_response(422, ErrorBody(detail=f"body: {reason}", errors=[error]))
        error = FieldError(field="", reason=detail, type=f"http_{exc.status_code}")
        response = _error_response(exc.status_code, ErrorBody(detail=detail, errors=[error]))
        if exc.headers:
            response.headers.update(exc.headers)
        if exc.status_code == 405:
            # Starlette names only the first route that has this path; there is one per method.
            response.headers["Allow"] = ", ".join(allowed_methods(request))
        return response


#: FastAPI's detail when it cannot decode a request body.
BODY_PARSE_ERROR = "There was an error parsing the body"


def allowed_methods(request: Request) -> list[str]:
    """Every method the OpenAPI document lists for the request's path (HEAD with GET)."""
    path = request.scope.get("path", "")
    methods: set[str] = set()
    for template, operations in request.app.openapi().get("paths", {}).items():
        pattern = re.sub(r"\\\{[^/]+?\\\}", "[^/]+", re.escape(template))
        if re.fullmatch(pattern, path):
            methods |= {m.upper() for m in operations}
    if "GET" in methods:
        methods.add("HEAD")
    return sorted(methods)


#: Every route answers a refused input with the service's error body (FastAPI would document
#: its own validation-error shape for routes without an explicit 422).
VALIDATION_ERRORS: dict[int | str, dict[str, Any]] = {
    422: {"model": ErrorBody, "description": "Invalid input: the field and the reason."}
}

#: Paths the dashboard mount never takes: a wrong method on an API route must get the route's
#: 405 (with its own Allow header), an unknown API path the service's JSON 404.
_API_PREFIXES = ("/api/", "/ws/", "/healthz", "/metrics", "/openapi.json", "/docs", "/redoc")


class DashboardMount(Mount):
    """The static dashboard at ``/``, for the paths no API route owns."""

    def matches(self, scope: Scope) -> tuple[Match, Scope]:
        path = scope.get("path", "")
        if path == "/api" or path.startswith(_API_PREFIXES):
            return Match.NONE, {}
        return super().matches(scope)


def create_app(
    settings: ServerSettings | None = None,
    *,
    twin_config: TwinConfig | None = None,
    twin_factory: TwinFactory | None = None,
) -> FastAPI:
    """The service. ``twin_config`` overrides the settings' configuration file;
    ``twin_factory`` builds the twins (tests use it to plant a failing one).

    Raises :class:`server.settings.InsecureBindError` for a non-loopback host without a token.
    """
    settings = settings or ServerSettings()
    check_exposure(settings)
    # Read the configuration now, so that a bad file stops the start-up with its reason.
    config, seed = load_scenario_for(settings)
    scenario = file_scenario_info(settings)
    if twin_config is not None:
        config = twin_config
    settings = settings.model_copy(update={"seed": seed})

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        hub = Hub(settings.client_telemetry_slots, settings.client_event_slots)
        events = EventLog(settings.event_log_size)
        loop = SimLoop(settings, config, hub, events, twin_factory=twin_factory, scenario=scenario)
        recordings = RecordingManager(settings, loop)
        loop.add_tap(recordings.on_frame)
        await loop.start()
        await recordings.open()
        scene = SceneBridge(settings, loop, recordings) if settings.scene else None
        if scene is not None:
            try:
                scene.start()
            except OSError:
                await loop.stop()
                raise
        app.state.runtime = Runtime(
            settings=settings, loop=loop, hub=hub, events=events, scene=scene, recordings=recordings
        )
        try:
            yield
        finally:
            hub.close_all()
            await recordings.close()  # a valid file, with its summary, before the loop stops
            await loop.stop()
            if scene is not None:
                # viser's stop joins its thread; keep the event loop free meanwhile.
                await asyncio.to_thread(scene.stop)

    app = FastAPI(
        title="agv-twin",
        version=VERSION,
        description=DESCRIPTION,
        lifespan=lifespan,
    )
    # Read by server.auth on every request; the settings object itself is not on app.state.
    app.state.token = settings.token_value
    app.add_middleware(BodySizeLimitMiddleware, max_bytes=settings.max_body_bytes)
    # Before the body is read: a throttled write costs the service next to nothing.
    app.add_middleware(
        WriteRateLimitMiddleware,
        rate_hz=settings.rest_write_rate_hz,
        burst=settings.rest_write_burst,
    )
    if settings.cors_origins:
        app.add_middleware(
            CORSMiddleware,
            allow_origins=list(settings.cors_origins),
            allow_methods=["GET", "PUT", "POST", "DELETE"],
            allow_headers=["Authorization", "Content-Type"],
        )
    # Outermost: a foreign page or host is refused before anything else reads the request.
    app.add_middleware(
        OriginMiddleware,
        policy=OriginPolicy(
            allowed_hosts=settings.allowed_hosts,
            allowed_origins=settings.cors_origins,
            scene_port=settings.viser_port if settings.scene else None,
        ),
    )
    install_error_handlers(app)
    if settings.metrics_served:
        install_metrics(app)
    for router in ROUTERS:
        # The WebSocket checks its token itself (at connect or per command).
        guard = [] if router is ws.router else [Depends(require_token)]
        app.include_router(router, dependencies=guard, responses=VALIDATION_ERRORS)
    if settings.token is not None:
        document_security(app)
    # Mounted last: the dashboard only gets what no route took.
    if (settings.static_dir / "index.html").is_file():
        app.router.routes.append(
            DashboardMount(
                "/", app=StaticFiles(directory=settings.static_dir, html=True), name="static"
            )
        )
    return app
