"""``/api/recordings``: MCAP recordings of what the service publishes (:mod:`server.recording`)."""

from typing import Annotated, Any

from fastapi import APIRouter, Path, Query
from fastapi.responses import FileResponse

from server.deps import RuntimeDep
from server.errors import ApiError, ErrorBody
from server.recording import ID_PATTERN, MAX_FRAMES, RecordingManager
from server.routes.common import COMMAND_ERRORS
from server.schemas import RecordedFramesPage, RecordingInfo, RecordingsList

router = APIRouter(prefix="/api/recordings", tags=["recordings"])

RecordingId = Annotated[str, Path(pattern=ID_PATTERN, description="The recording's id.")]

NOT_FOUND: dict[int | str, dict[str, Any]] = {
    404: {"model": ErrorBody, "description": "No such recording."}
}
BUSY: dict[int | str, dict[str, Any]] = {
    409: {"model": ErrorBody, "description": "The recording is still being written."}
}


def manager(runtime: RuntimeDep) -> RecordingManager:
    if runtime.recordings is None:
        raise ApiError(503, "recordings are not available")
    return runtime.recordings


@router.get("", response_model=RecordingsList)
async def list_recordings(runtime: RuntimeDep) -> RecordingsList:
    """Every recording, oldest first, with the quota and the disk they take."""
    return manager(runtime).list()


@router.post("", response_model=RecordingInfo, responses=COMMAND_ERRORS)
async def start_recording(runtime: RuntimeDep) -> RecordingInfo:
    """Start recording every twin's frames to an MCAP file (409 while one is being written)."""
    return await manager(runtime).start()


@router.post(
    "/{recording_id}/stop", response_model=RecordingInfo, responses={**COMMAND_ERRORS, **NOT_FOUND}
)
async def stop_recording(recording_id: RecordingId, runtime: RuntimeDep) -> RecordingInfo:
    """Close the recording (its summary and footer); a finished one is answered as it is."""
    return await manager(runtime).stop(recording_id)


@router.get(
    "/{recording_id}",
    response_class=FileResponse,
    responses={
        200: {"content": {"application/octet-stream": {}}, "description": "The MCAP file."},
        **NOT_FOUND,
        **BUSY,
    },
)
async def download_recording(recording_id: RecordingId, runtime: RuntimeDep) -> FileResponse:
    """The ``.mcap`` file, for Foxglove or Lichtblick."""
    path = manager(runtime).file(recording_id)
    return FileResponse(
        path, media_type="application/octet-stream", filename=f"{recording_id}.mcap"
    )


@router.delete("/{recording_id}", response_model=None, responses={**COMMAND_ERRORS, **NOT_FOUND})
async def delete_recording(recording_id: RecordingId, runtime: RuntimeDep) -> None:
    """Delete a recording's file (409 while it is being written)."""
    await manager(runtime).delete(recording_id)


@router.get(
    "/{recording_id}/frames", response_model=RecordedFramesPage, responses={**NOT_FOUND, **BUSY}
)
async def recording_frames(
    recording_id: RecordingId,
    runtime: RuntimeDep,
    from_s: Annotated[
        float, Query(ge=0.0, le=1e9, allow_inf_nan=False, description="Start, s (included).")
    ] = 0.0,
    to_s: Annotated[
        float | None,
        Query(ge=0.0, le=1e9, allow_inf_nan=False, description="End, s (excluded)."),
    ] = None,
    limit: Annotated[int, Query(ge=1, le=MAX_FRAMES, description="Frames at most.")] = 1000,
    twin: Annotated[str | None, Query(max_length=64, description="Only this twin's.")] = None,
    skip: Annotated[
        int,
        Query(ge=0, le=10_000_000, description="Frames stamped from_s to leave out (next_skip)."),
    ] = 0,
) -> RecordedFramesPage:
    """The recorded telemetry, nail and event frames in ``[from_s, to_s)`` of the recording's
    timeline, oldest first, one page of at most ``limit``; the next page is at
    ``from_s=next_from_s&skip=next_skip``."""
    return await manager(runtime).frames(recording_id, from_s, to_s, limit, twin, skip)
