"""``PUT /api/scenario``: restart the run with a scenario (configuration, seed, nail map)."""

from fastapi import APIRouter

from server.deps import RuntimeDep
from server.routes.common import COMMAND_ERRORS
from server.schemas import ScenarioRequest, SimStatus

router = APIRouter(prefix="/api", tags=["scenario"])


@router.put("/scenario", response_model=SimStatus, responses=COMMAND_ERRORS)
async def put_scenario(body: ScenarioRequest, runtime: RuntimeDep) -> SimStatus:
    """Load a scenario, as a scenario file holds it (configuration fields merged into the
    defaults, ``seed``, ``nail_map_csv`` as CSV text), and restart the run with it."""
    status: SimStatus = await runtime.command("load_scenario", body)
    return status
