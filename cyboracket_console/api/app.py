"""The FastAPI app factory: `create_app(runtime, config)` wires the routers, the dashboard and the security rules."""
from __future__ import annotations

import json
import logging
import os
from pathlib import Path
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import HTMLResponse, JSONResponse, RedirectResponse
from fastapi.staticfiles import StaticFiles

from cyboracket_console.api.config import ApiConfig, is_loopback
from cyboracket_console.api.guard import RequestGuard
from cyboracket_console.api.routes import control, params, sessions, state, telemetry
from cyboracket_console.api.schemas import UNPROCESSABLE
from cyboracket_console.api.security import TokenBucket
from cyboracket_console.api.serialize import to_jsonable

log = logging.getLogger(__name__)
INPUT_QUOTE_CHARS = 64  # a validation error quotes at most this much of the offending input


def quote_input(value: Any) -> Any:
    """The input a validation error names, as is when short, else a prefix of its JSON text."""
    value = to_jsonable(value)
    try:
        text = json.dumps(value, allow_nan=False)
    except (TypeError, ValueError):
        text = repr(value)
    if len(text) <= INPUT_QUOTE_CHARS:
        return value
    return f"{text[:INPUT_QUOTE_CHARS]}... ({len(text)} chars)"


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
        # The default handler echoes the whole input (NaN fails to encode; 64 KiB in would be 64 KiB out):
        # quote a short prefix, and at most a few errors.
        errors = [{"loc": [str(p)[:INPUT_QUOTE_CHARS] for p in e.get("loc", ())], "msg": str(e.get("msg", ""))[:200],
                   "type": e.get("type", ""), "input": quote_input(e.get("input"))} for e in exc.errors()[:10]]  # fmt: skip
        message = "; ".join(f"{'.'.join(str(p) for p in e['loc'][1:]) or 'body'}: {e['msg']}" for e in errors)
        return JSONResponse(status_code=UNPROCESSABLE, content={"detail": errors, "message": message})

    for module in (control, params, state, sessions, telemetry):
        app.include_router(module.router)
    # Outermost: judges Host, origin, token and size before routing and before the body is read.
    app.add_middleware(RequestGuard, config=config)
    if not is_loopback(config.host):
        log.warning("API bound to %s (not loopback): every control route and the telemetry WebSocket require the token",
                    config.host)  # fmt: skip

    static = web_dir()
    app.mount("/static", StaticFiles(directory=static), name="static")
    # The console link is shown to anyone who can open the dashboard: never with a token in it.
    console_url = config.console_url.split("?")[0].split("#")[0]
    page = (static / "index.html").read_text()

    @app.get("/", include_in_schema=False)
    def root(request: Request) -> RedirectResponse:
        query = request.url.query  # keep ?token= for the dashboard's WebSocket
        return RedirectResponse("/dashboard" + (f"?{query}" if query else ""))

    @app.get("/dashboard", response_class=HTMLResponse, include_in_schema=False)
    def dashboard() -> HTMLResponse:
        return HTMLResponse(page.replace("{{CONSOLE_URL}}", console_url))

    return app
