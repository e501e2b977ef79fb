"""``GET /api/state`` (the latest telemetry frame of a twin) and ``GET /api/metrics``."""

from typing import Annotated

from fastapi import APIRouter, Query, Response

from server.deps import RuntimeDep
from server.errors import ErrorBody
from server.schemas import MetricsReport, TelemetryFrame

router = APIRouter(prefix="/api", tags=["state"])


@router.get(
    "/state",
    response_class=Response,
    responses={
        200: {"model": TelemetryFrame, "content": {"application/json": {}}},
        404: {"model": ErrorBody, "description": "No such twin runs."},
    },
)
async def get_state(
    runtime: RuntimeDep,
    twin: Annotated[
        str,
        Query(max_length=64, description="Which twin: 'main' (the default) or 'compare'."),
    ] = "main",
) -> Response:
    """The latest snapshot of a twin, as the last telemetry frame sent (the same schema)."""
    # The frame is already serialised for the WebSocket clients: send those bytes as they are.
    return Response(content=runtime.loop.latest_json(twin), media_type="application/json")


@router.get("/metrics", response_model=MetricsReport)
async def get_metrics(runtime: RuntimeDep) -> MetricsReport:
    """The running figures of each twin (mean |x| and |y| deviation, heading RMS error,
    laps), and with a compare twin the live reduction per axis beside the paper's."""
    return runtime.loop.metrics_report()
