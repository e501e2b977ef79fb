"""``GET /healthz``: liveness, the loop's state, its ticks and its lag behind the wall clock, and
the main twin's guide line (``ok`` says the service runs, not that the vehicle is on its path)."""

from fastapi import APIRouter, Response

from server.deps import RuntimeDep
from server.schemas import Health, StreamHealth
from server.version import VERSION

router = APIRouter(tags=["health"])


@router.get("/healthz", response_model=Health, responses={503: {"model": Health}})
async def healthz(runtime: RuntimeDep, response: Response) -> Health:
    """200 while the loop runs (also in the fault state, which ``status`` reports); 503 if the
    loop itself has stopped. A lost line does not change ``status``: ``navigation`` shows it."""
    loop = runtime.loop.health()
    stats = runtime.hub.stats()
    if loop.state == "stopped":
        status = "down"
        response.status_code = 503
    else:
        status = "fault" if loop.state == "fault" else "ok"
    return Health(
        status=status,
        version=VERSION,
        loop=loop,
        stream=StreamHealth(
            clients=stats.clients,
            published=stats.published,
            sent=stats.sent,
            dropped=stats.dropped,
            stalled=stats.stalled,
            stream_rate_hz=runtime.settings.stream_rate_hz,
        ),
        navigation=runtime.loop.navigation_health(),
    )
