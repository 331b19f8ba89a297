"""The 3D console's door: Host, Origin and token checks on Viser's WebSocket handshake.

Viser has no hook for this. Its server is one `websockets.asyncio.server.serve(...)` call made
while `viser.ViserServer(...)` is being built (the constructor waits until it serves), and that
call already takes `process_request` / `process_response` hooks, which viser uses to serve its
web client. `guarded_viser_server` builds the server with that one function wrapped so that our
check runs first in `process_request` and viser's own hook after it. The wrap lives only for the
construction, under a lock, and it must engage: if a viser version opens its server some other
way, the console refuses to start rather than serve unguarded (ConsoleSecurityError).

A reverse proxy in front would not do: viser would still listen on a loopback port of its own,
which any page in the operator's browser can reach with a WebSocket.

Rules (the same as the API's, cyboracket_console.api.origins):
- Host: a loopback-bound console answers its loopback names only (DNS rebinding).
- WebSocket: an `Origin` other than the console's own is refused (403).
- Token (when one is configured; always off loopback): the WebSocket needs it, as ?token=, a
  Bearer header, or the HttpOnly SameSite=Strict cookie that the console sets on the page opened
  with ?token= (viser's client drops the page's query from its WebSocket URL). Without it the
  handshake is refused (401), so no GUI state, and no dashboard link, reaches that client.
"""
from __future__ import annotations

import inspect
import logging
import threading
from dataclasses import dataclass
from typing import Any
from urllib.parse import quote, urlsplit

from cyboracket_console.api.config import is_loopback
from cyboracket_console.api.origins import (
    TOKEN_COOKIE, cross_site_reason, host_trusted, presented_token, token_ok,
)  # fmt: skip

log = logging.getLogger(__name__)
_PATCH_LOCK = threading.Lock()


class ConsoleSecurityError(RuntimeError):
    """The handshake guard could not be installed on this viser version: the console does not start."""


@dataclass(frozen=True, kw_only=True)
class HandshakeRules:
    """Who may open the console.

    bind_host: the address viser binds (loopback: only loopback Host names are answered)
    token: shared secret required on the WebSocket; None only on loopback (then Origin alone guards)
    trusted_hosts / allowed_origins: extra Host names / browser origins, as in ApiConfig
    """

    bind_host: str
    token: str | None = None
    trusted_hosts: tuple[str, ...] = ()
    allowed_origins: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if not is_loopback(self.bind_host) and not self.token:
            raise ValueError(f"a 3D console bound to {self.bind_host} (not loopback) needs a token")


def _lower(headers: Any) -> dict[str, str]:
    return {k.lower(): v for k, v in headers.raw_items()}


def judge_handshake(rules: HandshakeRules, path: str, headers: dict[str, str]) -> tuple[int, str] | None:
    """(HTTP status, reason) refusing a request to the console, or None. headers: lower-case names."""
    if not host_trusted(headers.get("host"), rules.bind_host, rules.trusted_hosts):
        return 400, "untrusted Host header"
    if headers.get("upgrade", "").lower() != "websocket":
        return None  # viser's web client files: public code, no state
    reason = cross_site_reason(headers, "http", rules.allowed_origins)
    if reason is not None:
        return 403, f"cross-site WebSocket refused: {reason}"
    query = urlsplit(path).query
    if not token_ok(rules.token, presented_token(headers, query, cookie=True)):
        return 401, "this console needs the token: open it with ?token=<token>"
    return None


def _guarded_hooks(rules: HandshakeRules, inner_request: Any, inner_response: Any, stats: dict[str, int]):
    async def process_request(connection: Any, request: Any) -> Any:
        verdict = judge_handshake(rules, request.path, _lower(request.headers))
        if verdict is not None:
            status, reason = verdict
            stats[str(status)] = stats.get(str(status), 0) + 1
            log.info("3D console refused %s: %d %s", request.path[:80], status, reason)
            return connection.respond(status, reason + "\n")
        if inner_request is None:
            return None
        response = inner_request(connection, request)
        return await response if inspect.isawaitable(response) else response

    async def process_response(connection: Any, request: Any, response: Any) -> Any:
        if inner_response is not None:
            replaced = inner_response(connection, request, response)
            replaced = await replaced if inspect.isawaitable(replaced) else replaced
            response = replaced if replaced is not None else response
        headers = _lower(request.headers)
        if rules.token and response.status_code == 200 and headers.get("upgrade", "").lower() != "websocket":
            token = presented_token({}, urlsplit(request.path).query)
            if token_ok(rules.token, token):  # the page opened with ?token=: its WebSocket will carry the cookie
                value = quote(rules.token, safe="")  # a token from $CYBORACKET_TOKEN may hold ';' or spaces
                response.headers["Set-Cookie"] = f"{TOKEN_COOKIE}={value}; HttpOnly; SameSite=Strict; Path=/"
        return response

    return process_request, process_response


def guarded_viser_server(rules: HandshakeRules, **viser_kwargs: Any) -> Any:
    """`viser.ViserServer(**viser_kwargs)` whose handshake applies `rules`; `.cyboracket_refused` counts refusals."""
    import viser
    import websockets.asyncio.server as ws_server

    original = ws_server.serve
    stats: dict[str, int] = {}
    engaged: list[bool] = []

    def serve(handler: Any, *args: Any, process_request: Any = None, process_response: Any = None, **kwargs: Any) -> Any:
        request_hook, response_hook = _guarded_hooks(rules, process_request, process_response, stats)
        engaged.append(True)
        return original(handler, *args, process_request=request_hook, process_response=response_hook, **kwargs)

    with _PATCH_LOCK:
        ws_server.serve = serve
        try:
            server = viser.ViserServer(**viser_kwargs)
        finally:
            ws_server.serve = original
    if not engaged:
        server.stop()
        raise ConsoleSecurityError(
            f"viser {viser.__version__} did not open its server through websockets.asyncio.server.serve while "
            "being built, so the Origin/token check could not be installed; refusing to serve the 3D console "
            "unguarded (pin viser to the version in pyproject.toml)"
        )
    server.cyboracket_refused = stats
    return server
