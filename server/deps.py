"""What the lifespan owns, and how handlers reach it (FastAPI dependencies)."""

from dataclasses import dataclass
from typing import Annotated, Any

from fastapi import Depends, Request
from pydantic import BaseModel

from server.collector import build_in_thread
from server.commands import COMMANDS
from server.events import EventLog
from server.hub import Hub
from server.loop import SimLoop
from server.recording import RecordingManager
from server.scene_bridge import SceneBridge
from server.settings import ServerSettings


@dataclass(frozen=True, slots=True)
class Runtime:
    """The long-lived objects of one app: settings, the loop, the hub, the event log, the
    viser scene (None when it is off) and the recordings."""

    settings: ServerSettings
    loop: SimLoop
    hub: Hub
    events: EventLog
    scene: SceneBridge | None = None
    recordings: RecordingManager | None = None

    async def command(self, name: str, request: BaseModel) -> Any:
        """Carry out the command ``name`` with an already validated request body."""
        # The build reads a scenario's nail map and checks a whole configuration (a pure
        # function of the request): for a large map, tens of milliseconds of Python kept off
        # the event loop's thread, which every stream shares.
        command = await build_in_thread(COMMANDS[name].build, request)
        return await self.loop.submit(command)


async def get_runtime(request: Request) -> Runtime:
    # Every handler and dependency is async on purpose: FastAPI would run a plain ``def`` in a
    # worker thread, and what the loop keeps must only be read from the event loop's thread.
    runtime: Runtime = request.app.state.runtime
    return runtime


RuntimeDep = Annotated[Runtime, Depends(get_runtime)]
