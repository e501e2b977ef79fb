"""One APIRouter per concern; :data:`ROUTERS` is what the app factory includes."""

from fastapi import APIRouter

from server.routes import (
    compare,
    events,
    faults,
    health,
    mode,
    paths,
    recordings,
    scenario,
    schema,
    sim,
    state,
    views,
    ws,
)

ROUTERS: list[APIRouter] = [
    health.router,
    state.router,
    paths.router,
    mode.router,
    compare.router,
    faults.router,
    sim.router,
    scenario.router,
    events.router,
    recordings.router,
    schema.router,
    views.router,
    ws.router,
]
