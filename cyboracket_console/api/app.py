"""The FastAPI app factory: `create_app(runtime, config)` wires the routers, the dashboard and the security rules."""
from __future__ import annotations

import logging
import os
from pathlib import Path
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from fastapi.responses import HTMLResponse, RedirectResponse
from fastapi.staticfiles import StaticFiles

from cyboracket_console.api.config import ApiConfig, is_loopback
from cyboracket_console.api.routes import control, params, sessions, state, telemetry
from cyboracket_console.api.schemas import UNPROCESSABLE
from cyboracket_console.api.security import TokenBucket
from cyboracket_console.api.serialize import to_jsonable

log = logging.getLogger(__name__)


def web_dir() -> Path:
    """Folder of the static dashboard: $CYBORACKET_WEB_DIR, else the repository's top-level web/."""
    override = os.environ.get("CYBORACKET_WEB_DIR")
    if override:
        return Path(override)
    return Path(__file__).resolve().parents[2] / "web"


def create_app(runtime: Any, config: ApiConfig | None = None, registry: Any | None = None) -> FastAPI:
    """The API over a runtime (anything with submit/snapshot/metrics).

    registry: the parameter registry (cyboracket_console.params.ParamRegistry); the default one when None.
    """
    config = config or ApiConfig()
    if registry is None:
        from cyboracket_console.params import DEFAULT_REGISTRY as registry
    app = FastAPI(
        title="CyboRacket Console API",
        version="0.1.0",
        description="Control, parameters, state, recorded sessions and live telemetry of the CyboRacket runtime. "
        "Every control route submits a command to the runtime's queue; nothing here touches pipeline state.",
    )
    app.state.runtime = runtime
    app.state.config = config
    app.state.registry = registry
    app.state.launch_limiter = TokenBucket(config.launch_rate_per_s, config.launch_burst)
    app.state.telemetry_clients = 0
    @app.exception_handler(RequestValidationError)
    async def _validation_error(request: Request, exc: RequestValidationError) -> JSONResponse:
        # The default handler echoes the input, which fails to encode when it holds NaN or inf.
        errors = [{"loc": list(e.get("loc", ())), "msg": e.get("msg", ""), "type": e.get("type", ""),
                   "input": to_jsonable(e.get("input"))} for e in exc.errors()]  # fmt: skip
        message = "; ".join(f"{'.'.join(str(p) for p in e['loc'][1:]) or 'body'}: {e['msg']}" for e in errors)
        return JSONResponse(status_code=UNPROCESSABLE, content={"detail": errors, "message": message})

    for module in (control, params, state, sessions, telemetry):
        app.include_router(module.router)
    if not is_loopback(config.host):
        log.warning("API bound to %s (not loopback): every control route and the telemetry WebSocket require the token",
                    config.host)  # fmt: skip

    static = web_dir()
    app.mount("/static", StaticFiles(directory=static), name="static")
    page = (static / "index.html").read_text()

    @app.get("/", include_in_schema=False)
    def root(request: Request) -> RedirectResponse:
        query = request.url.query  # keep ?token= for the dashboard's WebSocket
        return RedirectResponse("/dashboard" + (f"?{query}" if query else ""))

    @app.get("/dashboard", response_class=HTMLResponse, include_in_schema=False)
    def dashboard() -> HTMLResponse:
        return HTMLResponse(page.replace("{{CONSOLE_URL}}", config.console_url))

    return app
