"""The console's doors: cross-site requests, DNS rebinding, the token, body limits, file modes (issue 13, items 2, 3, 5).

What a browser can do decides the rules: a page of another site can send "simple" requests
(GET, or POST with text/plain, form or no content type, no custom headers) and open WebSockets,
always with its own `Origin`; anything else needs a CORS preflight that this API never grants.
"""
from __future__ import annotations

import http.client
import json
import os
import shutil
import socket
import stat
import subprocess
import time

import pytest
from fastapi.testclient import TestClient

from cyboracket_console.api import ApiConfig, create_app
from cyboracket_console.api.server import ApiServer
from cyboracket_console.runtime import commands as cmd
from tests.console_stack import free_port
from tests.fakes_runtime import FakeRuntime

LOOPBACK = "http://127.0.0.1:8000"
BODYLESS_CONTROL_ROUTES = ("/api/start", "/api/stop", "/api/pause", "/api/resume", "/api/estop", "/api/estop/clear",
                           "/api/params/reset")  # fmt: skip


@pytest.fixture
def client(runtime, tmp_path):
    with TestClient(create_app(runtime, ApiConfig(sessions_dir=tmp_path)), base_url=LOOPBACK) as c:
        yield c


@pytest.fixture
def served(runtime, tmp_path):
    """A real uvicorn server: (port, config factory) -- for raw sockets and the websockets client."""
    servers = []

    def serve(**config_kwargs):
        port = free_port()
        config = ApiConfig(port=port, sessions_dir=tmp_path, **config_kwargs)
        servers.append(ApiServer(create_app(runtime, config), config.host, port).start())
        return port

    yield serve
    for s in servers:
        s.stop()


# ---------------------------------------------------------------- item 2: cross-site requests on loopback
@pytest.mark.parametrize("path", BODYLESS_CONTROL_ROUTES)
def test_cross_site_simple_post_is_refused_on_every_control_route(client, runtime, path):
    n = len(runtime.submitted)
    # what <form method=post enctype=text/plain> or fetch(..., {mode: "no-cors"}) from evil.example sends
    r = client.post(path, content=b"x", headers={"Content-Type": "text/plain", "Origin": "http://evil.example",
                                                 "Sec-Fetch-Site": "cross-site"})  # fmt: skip
    assert r.status_code == 403, r.text
    # a browser that sends Sec-Fetch-Site but (say, an old one) no Origin
    r = client.post(path, headers={"Sec-Fetch-Site": "cross-site"})
    assert r.status_code == 403
    # Origin "null" (sandboxed iframe, file://) is no origin of ours either
    assert client.post(path, json={}, headers={"Origin": "null"}).status_code == 403
    assert len(runtime.submitted) == n  # nothing reached the runtime


def test_control_routes_need_json_or_the_token_header(client, runtime):
    n = len(runtime.submitted)
    for content_type in ("text/plain", "application/x-www-form-urlencoded", "multipart/form-data; boundary=x"):
        r = client.post("/api/start", content=b"", headers={"Content-Type": content_type})
        assert r.status_code == 415 and "application/json" in r.json()["detail"]
    assert client.post("/api/start").status_code == 415  # no content type at all
    assert len(runtime.submitted) == n
    # same-origin callers: the dashboard (JSON, its own Origin), a script (JSON), curl with the token header
    assert client.post("/api/start", json={}, headers={"Origin": LOOPBACK, "Sec-Fetch-Site": "same-origin"}).status_code == 200
    assert client.post("/api/pause", headers={"Content-Type": "application/json; charset=utf-8"}).status_code == 200
    assert client.post("/api/resume", headers={"X-CyboRacket-Token": "any"}).status_code == 200
    assert [type(c) for c in runtime.submitted[n:]] == [cmd.Start, cmd.Pause, cmd.Resume]
    # A stop from a terminal is never refused for its content type: `curl -X POST .../api/estop` sends
    # none and no Origin (a stop only makes things safer); a foreign Origin is still refused above.
    assert client.post("/api/estop").status_code == 200
    assert client.post("/api/stop", content=b"", headers={"Content-Type": "text/plain"}).status_code == 200
    assert [type(c) for c in runtime.submitted[-2:]] == [cmd.EStop, cmd.Stop]


def test_dns_rebinding_host_is_refused(runtime, tmp_path):
    # evil.example re-resolved to 127.0.0.1: same origin for the browser, but the Host header names the attacker
    app = create_app(runtime, ApiConfig(sessions_dir=tmp_path))
    with TestClient(app, base_url="http://evil.example:8000") as c:
        assert c.get("/api/state").status_code == 400
        assert c.get("/api/params").status_code == 400
        r = c.post("/api/start", json={}, headers={"Origin": "http://evil.example:8000"})
        assert r.status_code == 400 and "Host" in r.json()["detail"]
    assert not any(isinstance(x, cmd.Start) for x in runtime.submitted)
    for base in ("http://localhost:8000", "http://[::1]:8000", "http://127.0.0.1:9"):
        with TestClient(app, base_url=base) as c:
            assert c.get("/api/health").status_code == 200, base
    extra = create_app(runtime, ApiConfig(sessions_dir=tmp_path, trusted_hosts=("robot-pc.local",)))
    with TestClient(extra, base_url="http://robot-pc.local:8000") as c:
        assert c.get("/api/health").status_code == 200


def test_telemetry_websocket_refuses_a_foreign_origin(served):
    from websockets.exceptions import InvalidStatus
    from websockets.sync.client import connect

    port = served()
    url = f"ws://127.0.0.1:{port}/api/telemetry"
    with pytest.raises(InvalidStatus) as err:
        with connect(url, origin="http://evil.example", open_timeout=5) as ws:
            ws.recv(timeout=5)
    assert err.value.response.status_code == 403
    with connect(url, origin=f"http://127.0.0.1:{port}", open_timeout=5) as ws:  # the dashboard itself
        assert "seq" in json.loads(ws.recv(timeout=30))  # the first frame imports the EKF (slow on a busy machine)
    with connect(url, open_timeout=5) as ws:  # a script: no Origin
        assert "seq" in json.loads(ws.recv(timeout=30))  # the first frame imports the EKF (slow on a busy machine)


@pytest.mark.skipif(shutil.which("curl") is None, reason="needs curl")
def test_cross_site_post_replayed_with_curl_against_the_real_server(served, runtime):
    # the request a hostile page's <form enctype="text/plain" action="http://127.0.0.1:8000/api/start"> makes
    port = served()
    n = len(runtime.submitted)

    def curl(*args: str) -> int:
        out = subprocess.run(["curl", "-s", "-o", "/dev/null", "-w", "%{http_code}", "--max-time", "10", *args],
                             capture_output=True, text=True, timeout=30, check=False)  # fmt: skip
        return int(out.stdout or 0)

    url = f"http://127.0.0.1:{port}"
    assert curl("-X", "POST", "-H", "Content-Type: text/plain", "-H", "Origin: http://evil.example",
                "--data", "x", f"{url}/api/start") == 403  # fmt: skip
    assert curl("-X", "POST", "-H", "Content-Type: text/plain", "--data", "x", f"{url}/api/estop/clear") == 415
    assert curl("-X", "POST", "-H", "Host: evil.example", "-H", "Content-Type: application/json",
                f"{url}/api/start") == 400  # fmt: skip
    assert len(runtime.submitted) == n
    assert curl("-X", "POST", f"{url}/api/estop") == 200  # the operator's terminal stop
    assert curl("-X", "POST", "-H", "Content-Type: application/json", f"{url}/api/estop/clear") == 200
    assert [type(c) for c in runtime.submitted[n:]] == [cmd.EStop, cmd.ClearEStop]


# ---------------------------------------------------------------- off loopback: what needs the token
def test_off_loopback_run_data_needs_the_token_and_the_shell_stays_open(runtime, tmp_path):
    app = create_app(runtime, ApiConfig(host="0.0.0.0", token="s3cret", sessions_dir=tmp_path))
    with TestClient(app, base_url="http://192.168.1.20:8000") as c:
        for path in ("/api/state", "/api/params", "/api/metrics", "/api/sessions"):
            assert c.get(path).status_code == 401, path
            assert c.get(path, headers={"Authorization": "Bearer s3cret"}).status_code == 200, path
        for path in ("/api/health", "/dashboard", "/static/dashboard.js", "/docs", "/openapi.json"):
            assert c.get(path).status_code == 200, path
        # a foreign page that somehow holds the token is still refused: the token is no licence to cross sites
        r = c.post("/api/start", headers={"Authorization": "Bearer s3cret", "Origin": "http://evil.example"})
        assert r.status_code == 403


# ---------------------------------------------------------------- item 3: body size and ordering
def _raw_request(port: int, head: str, body: bytes = b"", timeout_s: float = 5.0) -> tuple[int, bytes]:
    """Send a request head (and maybe part of a body) on a raw socket; (status, reply body) of the answer."""
    with socket.create_connection(("127.0.0.1", port), timeout=timeout_s) as s:
        s.sendall(head.encode() + body)
        reply = b""
        while b"\r\n\r\n" not in reply:
            chunk = s.recv(65536)
            if not chunk:
                break
            reply += chunk
        header, _, rest = reply.partition(b"\r\n\r\n")
        status = int(header.split(b" ")[1])
        length = next((int(line.split(b":")[1]) for line in header.split(b"\r\n") if line.lower().startswith(b"content-length")), 0)
        while len(rest) < length:
            chunk = s.recv(65536)
            if not chunk:
                break
            rest += chunk
    return status, rest


def test_token_is_checked_before_the_body_is_read(served):
    port = served(host="127.0.0.1", token="s3cret")
    # 400 MB announced, not one byte sent: the refusal must come from the headers alone (no wait for the body)
    head = (f"PUT /api/params HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nContent-Type: application/json\r\n"
            "Content-Length: 400000000\r\n\r\n")  # fmt: skip
    status, _ = _raw_request(port, head, timeout_s=5.0)
    assert status == 401


def test_body_cap_on_content_length_and_on_a_streamed_body(served, runtime):
    port = served()
    n = len(runtime.submitted)
    head = (f"PUT /api/params HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nContent-Type: application/json\r\n"
            f"Content-Length: {64 * 1024 + 1}\r\n\r\n")  # fmt: skip
    status, body = _raw_request(port, head)  # refused on the announced length, body never sent
    assert status == 413 and b"65536" in body
    # chunked: no Content-Length, the cap is counted on the stream (70 KiB of a valid JSON document)
    payload = json.dumps({"values": {"hit_height": 1.0}}).encode() + b" " * (70 * 1024)
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=10)
    conn.putrequest("PUT", "/api/params")
    conn.putheader("Content-Type", "application/json")
    conn.putheader("Transfer-Encoding", "chunked")
    conn.endheaders()
    try:
        for i in range(0, len(payload), 8192):
            part = payload[i:i + 8192]
            conn.send(f"{len(part):x}\r\n".encode() + part + b"\r\n")
        conn.send(b"0\r\n\r\n")
    except (BrokenPipeError, ConnectionResetError):
        pass  # the server may answer and close before the whole stream is sent
    assert conn.getresponse().status == 413
    conn.close()
    assert len(runtime.submitted) == n
    # the same document under the cap goes through
    small = json.dumps({"values": {"hit_height": 1.0}}).encode() + b" " * (60 * 1024)
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=10)
    conn.request("PUT", "/api/params", body=small, headers={"Content-Type": "application/json"})
    assert conn.getresponse().status == 200
    conn.close()
    assert isinstance(runtime.submitted[-1], cmd.SetParams)


def test_validation_errors_quote_a_short_prefix_only(client):
    long = "9" * 50_000
    for body in ({"values": {"hit_height": long}}, {"values": {"hit_height": 1.0}, "junk": long},
                 {"preset": long}):  # fmt: skip
        path = "/api/launch" if "preset" in body else "/api/params"
        r = client.request("POST" if "preset" in body else "PUT", path, json=body)
        assert r.status_code == 422, r.text[:200]
        assert len(r.content) < 3000, len(r.content)
    r = client.put("/api/params", json={"values": {"x" * 50_000: 1.0}})  # a long unknown name
    assert r.status_code == 422 and len(r.content) < 3000


# ---------------------------------------------------------------- item 5: smaller holes in the API
def test_params_put_accepts_json_numbers_only(client, runtime):
    n = len(runtime.submitted)
    # true and "1.2" would both become in-range floats under lax conversion
    for value in (True, "1.0", "1.2", "nan", None, [1.0], {"v": 1.0}):
        r = client.put("/api/params", json={"values": {"hit_height": value}})
        assert r.status_code == 422, (value, r.text)
    assert len(runtime.submitted) == n
    assert client.put("/api/params", json={"values": {"hit_height": 1}}).status_code == 200  # an integer is a number


@pytest.mark.parametrize("values", [
    {"hue_min": 300.0, "hue_max": 10.0},  # both given, inverted: the colour mask would be empty
    {"hue_min": 120.0},  # above the live hue_max (110 deg)
    {"hue_max": 30.0},  # below the live hue_min (40 deg)
    {"hue_min": 80.0, "hue_max": 80.0},  # an empty band
    {"reaction_window_min": 0.9, "reaction_window_max": 0.5},
])  # fmt: skip
def test_every_range_pair_is_refused_inverted(client, runtime, values):
    n = len(runtime.submitted)
    r = client.put("/api/params", json={"values": values})
    assert r.status_code == 422, r.text
    assert "below" in r.json()["detail"]
    assert len(runtime.submitted) == n
    assert client.put("/api/params", json={"values": {"hue_min": 30.0, "hue_max": 120.0}}).status_code == 200


def test_dangling_symlink_in_sessions_is_skipped_and_404_names_no_path(client, tmp_path):
    (tmp_path / "good.mcap").write_bytes(b"\x89MCAP0\r\n")
    os.symlink(tmp_path / "gone.mcap", tmp_path / "dangling.mcap")
    outside = tmp_path.parent / f"{tmp_path.name}_outside.mcap"
    outside.write_bytes(b"secret")
    os.symlink(outside, tmp_path / "escape.mcap")
    r = client.get("/api/sessions")
    assert r.status_code == 200 and [s["name"] for s in r.json()] == ["good.mcap"]
    for name in ("dangling.mcap", "escape.mcap", "missing.mcap"):
        r = client.get(f"/api/sessions/{name}")
        assert r.status_code == 404
        assert str(tmp_path) not in r.text and "/" not in r.json()["detail"]


def test_recordings_and_parameter_files_are_owner_only(tmp_path):
    from cyboracket_console.params import DEFAULT_REGISTRY
    from cyboracket_console.runtime.recording import SessionRecorder
    from pipeline.config import PipelineConfig

    old = os.umask(0)  # the loosest umask: the files' own mode must do it
    try:
        rec = SessionRecorder(tmp_path / "s.mcap")
        rec.close()
        DEFAULT_REGISTRY.save(PipelineConfig(), tmp_path / "set.json")
        existing = tmp_path / "again.json"
        existing.write_text("{}")
        os.chmod(existing, 0o666)
        DEFAULT_REGISTRY.save(PipelineConfig(), existing)  # overwriting a world-readable file fixes its mode
    finally:
        os.umask(old)
    for path in (tmp_path / "s.mcap", tmp_path / "set.json", existing):
        mode = stat.S_IMODE(path.stat().st_mode)
        assert mode & 0o077 == 0, f"{path.name}: {oct(mode)}"
    assert DEFAULT_REGISTRY.load(existing) == PipelineConfig()


# ---------------------------------------------------------------- item 2: the 3D console's WebSocket
@pytest.fixture
def viser_console(tmp_path):
    """A ConsoleApp on a free loopback port over the fake runtime; call with a ConsoleConfig's keywords."""
    from cyboracket_console.viser_app.app import ConsoleApp, ConsoleConfig

    apps, runtimes = [], []

    def make(**kwargs):
        rt = FakeRuntime(rate_hz=30.0, backend="sim")
        runtimes.append(rt)
        app = ConsoleApp(rt, ConsoleConfig(port=free_port(), params_dir=tmp_path / "p", sessions_dir=tmp_path / "s",
                                           **kwargs))  # fmt: skip
        apps.append(app)
        return app

    yield make
    for app in apps:
        app.stop()
    for rt in runtimes:
        rt.close()


def _viser_connect(url: str, **kwargs):
    import viser
    from websockets.sync.client import connect

    return connect(url, subprotocols=[f"viser-v{viser.__version__}"], open_timeout=5, max_size=None, **kwargs)


def _viser_status(url: str, **kwargs) -> int | str:
    """The handshake's HTTP status when refused, "open" when the console accepted the client."""
    from websockets.exceptions import InvalidStatus

    try:
        with _viser_connect(url, **kwargs) as ws:
            ws.recv(timeout=5)
            return "open"
    except InvalidStatus as exc:
        return exc.response.status_code


def _received_text(ws, seconds: float) -> bytes:
    """The msgpack of everything the console sends a client within `seconds` (searched as bytes).

    viser's wire frame: [8 B msgpack size][8 B compressed size][zstd(msgpack)][raw binary buffers].
    """
    import zstandard

    data, deadline = b"", time.monotonic() + seconds
    while time.monotonic() < deadline:
        try:
            frame = ws.recv(timeout=max(0.05, deadline - time.monotonic()))
        except TimeoutError:
            break
        size, csize = int.from_bytes(frame[:8], "little"), int.from_bytes(frame[8:16], "little")
        data += zstandard.ZstdDecompressor().decompress(frame[16:16 + csize], max_output_size=size)
    return data


def test_console_websocket_refuses_a_foreign_origin(viser_console):
    app = viser_console()
    port = app.server.get_port()
    url = f"ws://127.0.0.1:{port}"
    assert _viser_status(url, origin="http://evil.example") == 403
    assert _viser_status(url, origin=f"http://localhost:{port + 1}") == 403  # another local site (other port)
    assert _viser_status(url, origin=f"http://127.0.0.1:{port}") == "open"  # viser's own page
    assert _viser_status(url) == "open"  # a script without Origin (the load test)
    assert _viser_status(url, additional_headers={"Host": "evil.example"}) == 400  # DNS rebinding
    assert app.server.cyboracket_refused == {"403": 2, "400": 1}


def test_console_with_a_token_refuses_clients_without_it_and_only_they_miss_the_link(viser_console):
    import urllib.request

    token = "s3cret-token-value"
    app = viser_console(token=token, dashboard_url=f"http://127.0.0.1:8000/dashboard?token={token}")
    port = app.server.get_port()
    base = f"ws://127.0.0.1:{port}"
    assert app.url == f"http://127.0.0.1:{port}/?token={token}"
    assert _viser_status(base) == 401
    assert _viser_status(f"{base}/?token=wrong") == 401
    assert _viser_status(base, additional_headers={"Cookie": "cyboracket_token=wrong"}) == 401
    # the browser path: the page opened with ?token= sets the cookie that viser's WebSocket then carries
    with urllib.request.urlopen(app.url, timeout=5) as r:
        cookie = r.headers["Set-Cookie"]
    assert cookie.startswith(f"cyboracket_token={token};") and "HttpOnly" in cookie and "SameSite=Strict" in cookie
    with urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=5) as r:
        assert r.headers["Set-Cookie"] is None  # no token presented, none handed out
    with _viser_connect(base, additional_headers={"Cookie": cookie.split(";")[0]}) as ws:
        assert f"?token={token}".encode() in _received_text(ws, 2.0)  # the GUI, dashboard link included


def test_console_token_cookie_survives_any_token_characters(viser_console):
    import urllib.parse
    import urllib.request

    token = "a b;c=d,e"  # $CYBORACKET_TOKEN may be anything
    app = viser_console(token=token)
    port = app.server.get_port()
    with urllib.request.urlopen(f"http://127.0.0.1:{port}/?token={urllib.parse.quote(token)}", timeout=5) as r:
        cookie = r.headers["Set-Cookie"].split(";")[0]
    assert _viser_status(f"ws://127.0.0.1:{port}", additional_headers={"Cookie": cookie}) == "open"
    assert _viser_status(f"ws://127.0.0.1:{port}", additional_headers={"Cookie": "cyboracket_token=a b"}) == 401


def test_console_without_its_own_token_never_shows_one(viser_console):
    # the API is off loopback with a token, the console on loopback without: its clients presented nothing
    app = viser_console(dashboard_url="http://192.168.1.20:8000/dashboard?token=s3cret")
    with _viser_connect(f"ws://127.0.0.1:{app.server.get_port()}") as ws:
        data = _received_text(ws, 2.0)
    assert b"/dashboard" in data and b"s3cret" not in data


def test_console_off_loopback_needs_a_token():
    from cyboracket_console.viser_app.app import ConsoleConfig

    with pytest.raises(ValueError, match="needs a token"):
        ConsoleConfig(host="0.0.0.0")
