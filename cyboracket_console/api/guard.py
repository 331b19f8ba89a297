"""The API's door: an ASGI middleware that judges every request before routing and before its body is read.

In order: a trusted Host (DNS rebinding), no cross-site request on a route that changes anything
(Origin / Sec-Fetch-Site), the token where one is configured, a JSON content type (or the token
header) on control routes, then the body cap on Content-Length and on the streamed body. A refused
request costs a few hundred bytes of headers, never a buffered body, so a flood of large requests
cannot delay an E-STOP queued beside it.
"""
from __future__ import annotations

import json
import logging
from typing import Any

from cyboracket_console.api.config import ApiConfig
from cyboracket_console.api.origins import TOKEN_HEADER, cross_site_reason, host_trusted, presented_token, token_ok

log = logging.getLogger(__name__)

SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})
# Open to anyone who can reach the server, token or not: liveness, the dashboard shell and the API
# schema (the published code, no run data). Everything else needs the token where one is configured.
OPEN_PATHS = frozenset({"/api/health", "/", "/dashboard", "/docs", "/docs/oauth2-redirect", "/redoc", "/openapi.json"})
OPEN_PREFIXES = ("/static/",)
# A stop is never refused for a missing header (a terminal's `curl -X POST .../api/estop` in a hurry):
# these routes skip the content-type rule, though not the origin and token rules.
STOP_PATHS = frozenset({"/api/estop", "/api/stop"})
JSON_TYPES = ("application/json",)


def _headers(scope: dict[str, Any]) -> dict[str, str]:
    """Lower-case header names -> latin-1 values (the last one of a repeated header)."""
    return {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope.get("headers", ())}


def is_open_path(path: str) -> bool:
    return path in OPEN_PATHS or path.startswith(OPEN_PREFIXES)


class RequestGuard:
    """ASGI middleware applying the rules above with `config` (ApiConfig)."""

    def __init__(self, app: Any, config: ApiConfig) -> None:
        self.app, self.config = app, config
        self.refused: dict[int, int] = {}  # status -> count, for tests and the log

    async def __call__(self, scope: dict[str, Any], receive: Any, send: Any) -> None:
        kind = scope["type"]
        if kind not in ("http", "websocket"):
            await self.app(scope, receive, send)
            return
        problem = self._judge(scope, _headers(scope))
        if problem is not None:
            status, detail = problem
            self.refused[status] = self.refused.get(status, 0) + 1
            log.info("refused %s %s: %d %s", scope.get("method", "WS"), scope.get("path"), status, detail)
            await self._refuse(kind, send, status, detail)
            return
        if kind == "websocket":
            await self.app(scope, receive, send)
            return
        body = await self._read_capped(receive)
        if body is None:
            self.refused[413] = self.refused.get(413, 0) + 1
            await self._refuse(kind, send, 413, f"request body larger than {self.config.max_body_bytes} bytes")
            return
        await self.app(scope, _replay(body, receive), send)

    def _judge(self, scope: dict[str, Any], headers: dict[str, str]) -> tuple[int, str] | None:
        """(status, reason) of a refusal, or None to let the request through to its body and route."""
        c = self.config
        path = scope.get("path", "")
        method = scope.get("method", "GET").upper() if scope["type"] == "http" else "WEBSOCKET"
        if not host_trusted(headers.get("host"), c.host, c.trusted_hosts):
            return 400, "untrusted Host header (this server answers to its loopback names only)"
        changes_state = method not in SAFE_METHODS  # every WebSocket too: the telemetry stream is read by pages
        if changes_state:
            reason = cross_site_reason(headers, scope.get("scheme", "http"), c.allowed_origins)
            if reason is not None:
                return 403, f"cross-site request refused: {reason}"
        token = presented_token(headers, scope.get("query_string", b"").decode("latin-1"))
        if not is_open_path(path) and not token_ok(c.token, token):
            return 401, (f"this API needs the token: send 'Authorization: Bearer <token>' or '{TOKEN_HEADER}'"
                         + (" (or ?token= on the WebSocket)" if scope["type"] == "websocket" else ""))  # fmt: skip
        if scope["type"] == "http" and changes_state and path not in STOP_PATHS:
            content_type = headers.get("content-type", "").split(";")[0].strip().lower()
            if content_type not in JSON_TYPES and TOKEN_HEADER.lower() not in headers and "authorization" not in headers:
                return 415, (f"control requests need 'Content-Type: application/json' (or the {TOKEN_HEADER} header): "
                             "a page of another site cannot send either without the browser asking this server first")  # fmt: skip
        if scope["type"] == "http":
            length = headers.get("content-length")
            if length is not None:
                if not length.strip().isdigit():
                    return 400, "malformed Content-Length"
                if int(length) > c.max_body_bytes:
                    return 413, f"request body of {int(length)} bytes is larger than {c.max_body_bytes} bytes"
        return None

    async def _read_capped(self, receive: Any) -> bytes | None:
        """The whole body, or None as soon as it grows past the cap (chunked uploads have no Content-Length)."""
        chunks, total = [], 0
        while True:
            message = await receive()
            if message["type"] != "http.request":
                return b"".join(chunks)  # client went away: the route sees an empty body and the disconnect
            chunk = message.get("body", b"")
            total += len(chunk)
            if total > self.config.max_body_bytes:
                return None
            chunks.append(chunk)
            if not message.get("more_body", False):
                return b"".join(chunks)

    @staticmethod
    async def _refuse(kind: str, send: Any, status: int, detail: str) -> None:
        if kind == "websocket":
            # Before accept, a close becomes an HTTP 403 for the client (uvicorn); the reason is logged above.
            await send({"type": "websocket.close", "code": 1008, "reason": detail[:120]})
            return
        payload = json.dumps({"detail": detail}).encode()
        headers = [(b"content-type", b"application/json"), (b"content-length", str(len(payload)).encode()),
                   (b"connection", b"close")]  # fmt: skip
        if status == 401:
            headers.append((b"www-authenticate", b"Bearer"))
        await send({"type": "http.response.start", "status": status, "headers": headers})
        await send({"type": "http.response.body", "body": payload})


def _replay(body: bytes, receive: Any) -> Any:
    """An ASGI receive that yields the already-read body once, then the client's own messages (disconnect)."""
    sent = False

    async def replay() -> dict[str, Any]:
        nonlocal sent
        if not sent:
            sent = True
            return {"type": "http.request", "body": body, "more_body": False}
        return await receive()

    return replay
