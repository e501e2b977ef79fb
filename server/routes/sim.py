"""Simulation control: ``/api/sim`` pause, resume, step, reset, speed."""

from fastapi import APIRouter

from server.deps import RuntimeDep
from server.routes.common import COMMAND_ERRORS
from server.schemas import NoArgs, ResetRequest, SimStatus, SpeedRequest, StepRequest

router = APIRouter(prefix="/api/sim", tags=["simulation"])


@router.get("", response_model=SimStatus)
async def get_sim(runtime: RuntimeDep) -> SimStatus:
    """Where the simulation stands."""
    return runtime.loop.status()


@router.post("/pause", response_model=SimStatus, responses=COMMAND_ERRORS)
async def pause(runtime: RuntimeDep) -> SimStatus:
    """Stop the simulated clock (telemetry keeps flowing, with ``state: "paused"``)."""
    status: SimStatus = await runtime.command("pause", NoArgs())
    return status


@router.post("/resume", response_model=SimStatus, responses=COMMAND_ERRORS)
async def resume(runtime: RuntimeDep) -> SimStatus:
    """Run on from where it was paused."""
    status: SimStatus = await runtime.command("resume", NoArgs())
    return status


@router.post("/step", response_model=SimStatus, responses=COMMAND_ERRORS)
async def step(runtime: RuntimeDep, body: StepRequest | None = None) -> SimStatus:
    """Advance a paused simulation by ``steps`` base steps (409 while running)."""
    status: SimStatus = await runtime.command("step", body or StepRequest())
    return status


@router.post("/reset", response_model=SimStatus, responses=COMMAND_ERRORS)
async def reset(runtime: RuntimeDep, body: ResetRequest | None = None) -> SimStatus:
    """Restart the run from the path's start, optionally with a new seed. Recovers from the
    fault state; injected faults clear; the mode and the pause stay."""
    status: SimStatus = await runtime.command("reset", body or ResetRequest())
    return status


@router.put("/speed", response_model=SimStatus, responses=COMMAND_ERRORS)
async def put_speed(body: SpeedRequest, runtime: RuntimeDep) -> SimStatus:
    """Set the speed factor (simulated seconds per wall second)."""
    status: SimStatus = await runtime.command("set_speed", body)
    return status
