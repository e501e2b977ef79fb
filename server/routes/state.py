"""``GET /api/state`` (the latest telemetry frame) and ``GET /api/metrics``."""

from fastapi import APIRouter, Response

from server.deps import RuntimeDep
from server.schemas import MetricsInfo, TelemetryFrame

router = APIRouter(prefix="/api", tags=["state"])


@router.get(
    "/state",
    response_class=Response,
    responses={200: {"model": TelemetryFrame, "content": {"application/json": {}}}},
)
async def get_state(runtime: RuntimeDep) -> Response:
    """The latest snapshot, as the last telemetry frame sent (the same schema)."""
    # The frame is already serialised for the WebSocket clients: send those bytes as they are.
    return Response(content=runtime.loop.latest_json(), media_type="application/json")


@router.get("/metrics", response_model=MetricsInfo)
async def get_metrics(runtime: RuntimeDep) -> MetricsInfo:
    """The running figures of the run: mean |x| and |y| deviation, heading RMS error, laps."""
    return runtime.loop.metrics_info()
