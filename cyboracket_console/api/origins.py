"""Which requests come from us: trusted Host names, same-origin checks and the token, shared by the API and the 3D console.

A browser attaches `Origin` to every cross-origin request and to every WebSocket handshake, and
`Sec-Fetch-Site` (modern browsers) to every request; a page cannot forge either. Non-browser
clients (curl, scripts, the tests) send neither, so they pass the origin rules and meet only the
token. The Host check stops DNS rebinding: a page at http://evil.example whose name re-resolves
to 127.0.0.1 reaches a loopback server with `Host: evil.example`, which is refused.
"""
from __future__ import annotations

import secrets
from collections.abc import Iterable, Mapping
from http.cookies import CookieError, SimpleCookie
from urllib.parse import parse_qs, unquote, urlsplit

from cyboracket_console.api.config import is_loopback

TOKEN_HEADER = "X-CyboRacket-Token"
TOKEN_COOKIE = "cyboracket_token"  # set by the 3D console for the page opened with ?token= (its WebSocket URL has no query)
LOOPBACK_NAMES = ("localhost", "127.0.0.1", "::1")
_DEFAULT_PORTS = {"http": 80, "https": 443, "ws": 80, "wss": 443}
SAME_ORIGIN_FETCH_SITES = ("same-origin", "none")  # "none": typed in the address bar or a bookmark


def split_host(host_header: str) -> tuple[str, int | None] | None:
    """("name", port or None) of a Host header value ("[::1]:8000" -> ("::1", 8000)); None when malformed."""
    try:
        parts = urlsplit(f"//{host_header.strip()}")
        name, port = parts.hostname, parts.port
    except ValueError:
        return None
    if not name:
        return None
    return name.lower(), port


def host_trusted(host_header: str | None, bind_host: str, extra_hosts: Iterable[str] = ()) -> bool:
    """True when a server bound to `bind_host` should answer a request naming `host_header`.

    Bound to loopback, only loopback names (and `extra_hosts`) are trusted: that is what stops DNS
    rebinding. Bound elsewhere every name passes (the token guards that server instead).
    """
    if not is_loopback(bind_host):
        return True
    if not host_header:
        return False
    split = split_host(host_header)
    if split is None:
        return False
    name = split[0]
    return name in LOOPBACK_NAMES or is_loopback(name) or name in {h.lower() for h in extra_hosts}


def _origin_key(scheme: str, name: str, port: int | None) -> tuple[str, str, int | None]:
    scheme = {"ws": "http", "wss": "https"}.get(scheme, scheme)
    return scheme, name, port if port is not None else _DEFAULT_PORTS.get(scheme)


def same_origin(origin: str, host_header: str | None, scheme: str, extra_origins: Iterable[str] = ()) -> bool:
    """True when `origin` (an Origin header value) names this server (scheme, Host) or one of `extra_origins`."""
    try:
        parts = urlsplit(origin.strip())
        key = _origin_key(parts.scheme.lower(), (parts.hostname or "").lower(), parts.port)
    except ValueError:
        return False
    if not parts.scheme or not parts.hostname:
        return False  # "null" (sandboxed frame, file://) and junk
    for extra in extra_origins:
        try:
            e = urlsplit(extra.strip())
            if key == _origin_key(e.scheme.lower(), (e.hostname or "").lower(), e.port):
                return True
        except ValueError:
            continue
    split = split_host(host_header or "")
    return split is not None and key == _origin_key(scheme, split[0], split[1])


def cross_site_reason(headers: Mapping[str, str], scheme: str, extra_origins: Iterable[str] = ()) -> str | None:
    """Why a request looks sent by a page of another site (None when it does not).

    headers: lower-case names; scheme: "http"/"https" (or "ws"/"wss") of the request as received.
    """
    origin = headers.get("origin")
    if origin is not None:  # an Origin we allow settles it (an extra origin is "same-site" or "cross-site")
        if same_origin(origin, headers.get("host"), scheme, extra_origins):
            return None
        return f"Origin {origin[:80]!r} is not this server"
    fetch_site = headers.get("sec-fetch-site")
    if fetch_site is not None and fetch_site.lower() not in SAME_ORIGIN_FETCH_SITES:
        return f"the browser marks this request Sec-Fetch-Site: {fetch_site[:20]!r}"
    return None


def presented_token(headers: Mapping[str, str], query_string: str = "", *, cookie: bool = False) -> str | None:
    """The token a request carries: Authorization: Bearer, X-CyboRacket-Token, ?token=, or (cookie=True) the console cookie."""
    auth = headers.get("authorization", "")
    if auth.lower().startswith("bearer "):
        return auth[7:].strip()
    if headers.get(TOKEN_HEADER.lower()):
        return headers[TOKEN_HEADER.lower()]
    if query_string:
        values = parse_qs(query_string, max_num_fields=20).get("token")
        if values:
            return values[0]
    if cookie and headers.get("cookie"):
        jar = SimpleCookie()
        try:
            jar.load(headers["cookie"])
        except CookieError:
            return None
        if TOKEN_COOKIE in jar:
            return unquote(jar[TOKEN_COOKIE].value)
    return None


def token_ok(expected: str | None, presented: str | None) -> bool:
    """Constant-time comparison; every request passes when no token is configured (loopback)."""
    if expected is None:
        return True
    return presented is not None and secrets.compare_digest(presented.encode(), expected.encode())
