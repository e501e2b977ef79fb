"""``GET /api/faults`` and the gyro-drift fault (``PUT``/``DELETE /api/faults/gyro-drift``)."""

from fastapi import APIRouter

from server.deps import RuntimeDep
from server.routes.common import COMMAND_ERRORS
from server.schemas import FaultsInfo, GyroDriftRequest, NoArgs

router = APIRouter(prefix="/api/faults", tags=["faults"])


@router.get("", response_model=FaultsInfo)
async def get_faults(runtime: RuntimeDep) -> FaultsInfo:
    """The faults injected now, and the kinds that can be."""
    return runtime.loop.faults_info()


@router.put("/gyro-drift", response_model=FaultsInfo, responses=COMMAND_ERRORS)
async def put_gyro_drift(body: GyroDriftRequest, runtime: RuntimeDep) -> FaultsInfo:
    """Inject a gyro drift from now on (replacing any earlier one)."""
    info: FaultsInfo = await runtime.command("set_gyro_drift", body)
    return info


@router.delete("/gyro-drift", response_model=FaultsInfo, responses=COMMAND_ERRORS)
async def delete_gyro_drift(runtime: RuntimeDep) -> FaultsInfo:
    """Clear the injected gyro drift."""
    info: FaultsInfo = await runtime.command("clear_gyro_drift", NoArgs())
    return info
