"""``GET /api/schema/ws``: the versioned JSON Schema of the WebSocket messages."""

from functools import cache
from typing import Any

from fastapi import APIRouter

from server.schemas import ws_json_schema

router = APIRouter(prefix="/api/schema", tags=["schema"])


@cache
def _schema() -> dict[str, Any]:
    return ws_json_schema()


@router.get("/ws")
async def get_ws_schema() -> dict[str, Any]:
    """Every frame the service sends and every command it takes, with the schema version."""
    return _schema()
