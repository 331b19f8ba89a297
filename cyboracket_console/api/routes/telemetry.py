"""WebSocket /api/telemetry: pushes a compact snapshot frame at the configured rate (new snapshots only)."""
from __future__ import annotations

import asyncio
import json
import logging

from fastapi import APIRouter, WebSocket, WebSocketDisconnect, status

from cyboracket_console.api.security import websocket_token_ok
from cyboracket_console.api.serialize import snapshot_to_telemetry

log = logging.getLogger(__name__)
router = APIRouter(prefix="/api", tags=["telemetry"])


@router.websocket("/telemetry")
async def telemetry(websocket: WebSocket) -> None:
    if not websocket_token_ok(websocket):
        await websocket.close(code=status.WS_1008_POLICY_VIOLATION, reason="token required")
        return
    await websocket.accept()
    app = websocket.app
    period = 1.0 / app.state.config.telemetry_hz
    last_seq = None
    app.state.telemetry_clients += 1
    try:
        while True:
            snap = app.state.runtime.snapshot()
            if snap.seq != last_seq:
                await websocket.send_text(json.dumps(snapshot_to_telemetry(snap), separators=(",", ":")))
                last_seq = snap.seq
            await asyncio.sleep(period)
    except WebSocketDisconnect:
        log.debug("telemetry client disconnected")
    except (RuntimeError, OSError) as exc:  # send on a socket the client already closed
        log.debug("telemetry client gone: %r", exc)
    finally:
        app.state.telemetry_clients -= 1
