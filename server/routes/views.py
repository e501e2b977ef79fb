"""``/api/views``: where the views of the twin are served (the dashboard embeds the scene), the
view cursor that makes the 3-D scene replay a recording, and the scenario box's figures.

``PUT /api/views/cursor {"recording": id, "t_s": t}`` makes the viser scene show a recording
at ``t`` (s on its timeline, as ``/api/recordings/{id}/frames`` stamps it) instead of the live
twin; ``DELETE /api/views/cursor`` shows the live twin again. The scene shows the live twin
once more by itself when the recording is deleted. Both are writes: they pass the same Origin,
Host, content-type, token and rate checks as every other write.
"""

from typing import Any

from fastapi import APIRouter

from server.deps import RuntimeDep
from server.errors import ApiError, ErrorBody
from server.routes.common import COMMAND_ERRORS
from server.scene_bridge import SceneBridge
from server.schemas import (
    ScenarioValue,
    ScenarioView,
    ViewCursor,
    ViewCursorRequest,
    ViewsInfo,
)

router = APIRouter(prefix="/api", tags=["views"])

NOT_FOUND: dict[int | str, dict[str, Any]] = {
    404: {"model": ErrorBody, "description": "No such recording."}
}


@router.get("/views", response_model=ViewsInfo)
async def get_views(runtime: RuntimeDep) -> ViewsInfo:
    scene = runtime.scene
    return ViewsInfo(viser_url=scene.url if scene is not None else None)


def _scene(runtime: Any) -> SceneBridge:
    scene: SceneBridge | None = runtime.scene
    if scene is None:
        # A state of the service, not a failure: it was started with --no-scene.
        raise ApiError(409, "this service runs without its 3-D scene (--no-scene)")
    return scene


@router.get("/views/cursor", response_model=ViewCursor | None)
async def get_view_cursor(runtime: RuntimeDep) -> ViewCursor | None:
    """The recording and instant the 3-D scene replays, or null while it shows the live twin."""
    scene = runtime.scene
    return scene.cursor_info() if scene is not None else None


@router.put("/views/cursor", response_model=ViewCursor, responses={**COMMAND_ERRORS, **NOT_FOUND})
async def put_view_cursor(body: ViewCursorRequest, runtime: RuntimeDep) -> ViewCursor:
    """Show a finished recording in the 3-D scene at ``t_s`` (its vehicles, its trails up to
    then, its line state, and a "replay" label). The first cursor on a recording reads it in a
    worker thread (``shown_t_s`` is null until then); later ones are drawn at once. 404 for an
    unknown recording, 409 for one still being written (or a service without its scene), 422
    for an instant outside it."""
    return await _scene(runtime).set_cursor(body.recording, body.t_s)


@router.delete("/views/cursor", response_model=None, responses=COMMAND_ERRORS)
async def delete_view_cursor(runtime: RuntimeDep) -> None:
    """Show the live twin in the 3-D scene again (nothing to do when it does, or when the
    service runs without its scene)."""
    if runtime.scene is not None:
        runtime.scene.clear_cursor()


def _value_at(config: Any, dotted: str) -> Any:
    node = config
    for part in dotted.split("."):
        node = getattr(node, part, None)
        if node is None:
            return None
    return node if isinstance(node, int | float | bool | str) else None


@router.get("/views/scenario", response_model=ScenarioView)
async def get_scenario_view(runtime: RuntimeDep) -> ScenarioView:
    """Which scenario the run uses (as ``GET /api/sim`` says) and, for a calibrated one, the
    values its fitted fields have in the running configuration."""
    loop = runtime.loop
    scenario = loop.scenario
    fit = scenario.fit
    fitted = (
        [
            ScenarioValue(name=name, value=_value_at(loop.config, name), sigma=fit.sigma.get(name))
            for name in fit.parameters
        ]
        if fit is not None
        else []
    )
    return ScenarioView(scenario=scenario, fitted=fitted)
