"""Token check for control routes and the telemetry WebSocket, and the launch rate limiter."""
from __future__ import annotations

import threading
import time
from typing import Annotated
from urllib.parse import urlencode

from fastapi import Depends, HTTPException, Request, WebSocket, status

from cyboracket_console.api.origins import TOKEN_HEADER, token_ok
from cyboracket_console.api.origins import presented_token as _presented

__all__ = ["TOKEN_HEADER", "Authorized", "TokenBucket", "require_token", "token_ok", "websocket_token_ok"]


def _presented_token(headers, query_params) -> str | None:
    lowered = {k.lower(): v for k, v in headers.items()}
    return _presented(lowered, urlencode({"token": query_params["token"]}) if "token" in query_params else "")


def require_token(request: Request) -> None:
    """Dependency of every control route: 401 without the right token when one is configured.

    The request guard (api/guard.py) already refused such a request before its body was read; this
    stays as a second lock on the routes that change something.
    """
    expected = request.app.state.config.token
    if not token_ok(expected, _presented_token(request.headers, request.query_params)):
        raise HTTPException(
            status_code=status.HTTP_401_UNAUTHORIZED,
            detail=f"this API is not bound to loopback: send 'Authorization: Bearer <token>' or '{TOKEN_HEADER}'",
            headers={"WWW-Authenticate": "Bearer"},
        )


def websocket_token_ok(websocket: WebSocket) -> bool:
    return token_ok(websocket.app.state.config.token, _presented_token(websocket.headers, websocket.query_params))


Authorized = Annotated[None, Depends(require_token)]


class TokenBucket:
    """Thread-safe token bucket: `rate_per_s` refills per second, at most `burst` stored."""

    def __init__(self, rate_per_s: float, burst: int, clock=time.monotonic) -> None:
        self.rate_per_s, self.burst, self._clock = rate_per_s, burst, clock
        self._tokens = float(burst)
        self._t = clock()
        self._lock = threading.Lock()

    def try_take(self) -> tuple[bool, float]:
        """(allowed, seconds until the next token when refused)."""
        with self._lock:
            now = self._clock()
            self._tokens = min(self.burst, self._tokens + (now - self._t) * self.rate_per_s)
            self._t = now
            if self._tokens >= 1.0:
                self._tokens -= 1.0
                return True, 0.0
            return False, (1.0 - self._tokens) / self.rate_per_s
