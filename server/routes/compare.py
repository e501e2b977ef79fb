"""``/api/compare``: the same-seed A/B, a second twin in another mode beside the main one."""

from fastapi import APIRouter

from server.deps import RuntimeDep
from server.routes.common import COMMAND_ERRORS
from server.schemas import CompareInfo, ModeRequest, NoArgs

router = APIRouter(prefix="/api", tags=["compare"])


@router.get("/compare", response_model=CompareInfo | None)
async def get_compare(runtime: RuntimeDep) -> CompareInfo | None:
    """The compare twin, or null when none runs."""
    return runtime.loop.compare_info()


@router.put("/compare", response_model=CompareInfo, responses=COMMAND_ERRORS)
async def put_compare(body: ModeRequest, runtime: RuntimeDep) -> CompareInfo:
    """Add a compare twin in this mode (switches over the named mode, or over main's) on the
    same seed, path, nails and faults, stepped in lockstep with main. Mid-run it is advanced to
    main's step first (409 past ``compare_max_catch_up_s``). Replaces a compare twin running."""
    info: CompareInfo = await runtime.command("set_compare", body)
    return info


@router.delete("/compare", response_model=None, responses=COMMAND_ERRORS)
async def delete_compare(runtime: RuntimeDep) -> None:
    """Remove the compare twin (nothing to do when none runs)."""
    await runtime.command("clear_compare", NoArgs())
