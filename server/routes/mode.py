"""``GET /api/mode`` and ``PUT /api/mode``."""

from fastapi import APIRouter

from server.deps import RuntimeDep
from server.routes.common import COMMAND_ERRORS
from server.schemas import ModeInfo, ModeRequest

router = APIRouter(prefix="/api", tags=["mode"])


@router.get("/mode", response_model=ModeInfo)
async def get_mode(runtime: RuntimeDep) -> ModeInfo:
    """Which improvements are on."""
    return runtime.loop.mode_info()


@router.put("/mode", response_model=ModeInfo, responses=COMMAND_ERRORS)
async def put_mode(body: ModeRequest, runtime: RuntimeDep) -> ModeInfo:
    """Switch mode while running: by name, and/or per improvement (the switches apply over the
    named mode, or over the current one)."""
    info: ModeInfo = await runtime.command("set_mode", body)
    return info
