"""``GET /api/views``: where the views of the twin are served (the dashboard embeds the scene)."""

from fastapi import APIRouter

from server.deps import RuntimeDep
from server.schemas import ViewsInfo

router = APIRouter(prefix="/api", tags=["views"])


@router.get("/views", response_model=ViewsInfo)
async def get_views(runtime: RuntimeDep) -> ViewsInfo:
    scene = runtime.scene
    return ViewsInfo(viser_url=scene.url if scene is not None else None)
