"""HTTP API: control routes submit the right commands, params validate against the registry, token rules hold."""
from __future__ import annotations

import json
import logging
import math
import re
import time

import pytest
from fastapi.testclient import TestClient

from cyboracket_console.api import ApiConfig, create_app
from cyboracket_console.api.config import is_loopback, resolve_token
from cyboracket_console.api.schemas import LAUNCH_PRESETS
from cyboracket_console.api.security import TokenBucket
from cyboracket_console.params import DEFAULT_REGISTRY, PARAM_SET_FORMAT
from cyboracket_console.runtime import commands as cmd


# What a same-origin client sends: a loopback Host (the guard refuses other names, against DNS
# rebinding) and a JSON content type on body-less control posts (a cross-site form cannot send one).
LOOPBACK_BASE = "http://127.0.0.1:8000"
JSON_HEADERS = {"Content-Type": "application/json"}


@pytest.fixture
def client(runtime, tmp_path):
    app = create_app(runtime, ApiConfig(sessions_dir=tmp_path, launch_rate_per_s=0.5, launch_burst=3))
    with TestClient(app, base_url=LOOPBACK_BASE, headers=JSON_HEADERS) as c:
        yield c


def test_loopback_detection():
    assert is_loopback("127.0.0.1") and is_loopback("localhost") and is_loopback("::1") and is_loopback("127.5.0.1")
    assert not is_loopback("0.0.0.0") and not is_loopback("::") and not is_loopback("192.168.1.20")


def test_token_resolution(monkeypatch):
    monkeypatch.delenv("CYBORACKET_TOKEN", raising=False)
    assert resolve_token("127.0.0.1") is None
    generated = resolve_token("0.0.0.0")
    assert generated and len(generated) >= 20 and generated != resolve_token("0.0.0.0")
    monkeypatch.setenv("CYBORACKET_TOKEN", "from-env")
    assert resolve_token("0.0.0.0") == "from-env"
    with pytest.raises(ValueError, match="needs a token"):
        ApiConfig(host="0.0.0.0", token=None)


def test_control_routes_submit_commands(client, runtime):
    assert client.post("/api/start").status_code == 200
    assert client.post("/api/pause").status_code == 200
    assert client.post("/api/resume").status_code == 200
    assert client.post("/api/stop", json={"reason": "test"}).status_code == 200
    assert client.post("/api/time_mode", json={"realtime": False}).status_code == 200
    kinds = [type(c) for c in runtime.submitted]
    assert kinds == [cmd.Start, cmd.Pause, cmd.Resume, cmd.Stop, cmd.SetTimeMode]
    assert runtime.submitted[3].reason == "test" and runtime.submitted[4].realtime is False


def test_estop_always_accepted_even_after_launch_limit(client, runtime):
    for _ in range(3):
        assert client.post("/api/launch", json={"preset": "easy"}).status_code == 200
    assert client.post("/api/launch", json={"preset": "easy"}).status_code == 429
    for _ in range(5):
        assert client.post("/api/estop").status_code == 200
    assert sum(isinstance(c, cmd.EStop) for c in runtime.submitted) == 5


def test_launch_validation(client, runtime):
    ok = client.post("/api/launch", json={"speed_mps": 15, "elevation_deg": 6, "azimuth_deg": 180,
                                          "origin_world": [20.0, 0.5, 1.0]})  # fmt: skip
    assert ok.status_code == 200
    launch = runtime.submitted[-1]
    assert isinstance(launch, cmd.Launch) and launch.speed_mps == 15 and launch.origin_world == (20.0, 0.5, 1.0)
    bad = [
        {"speed_mps": -3},
        {"speed_mps": 80},
        {"preset": "lunar"},
        {"preset": "easy", "count": 0},
        {"p_world": [20, 0, 1]},  # velocity missing
        {"p_world": [20, 0, 1], "v_world": [-90, 0, 0]},  # too fast
        {"p_world": [200, 0, 1], "v_world": [-10, 0, 0]},  # off the court
        {},
        {"preset": "easy", "colour": "yellow"},  # unknown field
    ]
    n_before = len(runtime.submitted)
    for body in bad:
        r = client.post("/api/launch", json=body)
        assert r.status_code == 422, (body, r.text)
    assert len(runtime.submitted) == n_before


def test_launch_presets_match_ball_machine():
    from sim.ball_machine import PRESETS

    assert set(LAUNCH_PRESETS) == set(PRESETS)


def test_params_get_lists_registry(client):
    body = client.get("/api/params").json()
    names = {s["name"] for s in body["specs"]}
    assert names == set(DEFAULT_REGISTRY.names)
    assert body["values"]["hit_height"] == pytest.approx(DEFAULT_REGISTRY.spec("hit_height").default)


def test_params_put_validates_and_applies(client, runtime):
    r = client.put("/api/params", json={"values": {"hit_height": 1.1}})
    assert r.status_code == 200 and r.json()["detail"]["values"] == {"hit_height": 1.1}
    assert isinstance(runtime.submitted[-1], cmd.SetParams)
    # a saved set in the registry's format is accepted as is
    r = client.put("/api/params", json={"format": PARAM_SET_FORMAT, "values": {"restitution": 0.8}})
    assert r.status_code == 200


@pytest.mark.parametrize(
    "values, fragment",
    [
        ({"hit_height": 9.0}, "outside"),
        ({"no_such_param": 1.0}, "unknown parameter"),
        ({"tracker_extrapolation_frames": 2.5}, "whole number"),
        ({"hit_height": "high"}, "valid number"),
    ],
)
def test_params_put_rejects_bad_values(client, runtime, values, fragment):
    n_before = len(runtime.submitted)
    r = client.put("/api/params", json={"values": values})
    assert r.status_code == 422
    assert fragment in r.text
    assert len(runtime.submitted) == n_before


def test_params_put_rejects_non_finite(client):
    # Python's JSON encoder writes NaN/Infinity tokens; the API must refuse them rather than pass them on.
    for bad in (math.nan, math.inf):
        r = client.put("/api/params", content=json.dumps({"values": {"hit_height": bad}}),
                       headers={"Content-Type": "application/json"})  # fmt: skip
        assert r.status_code == 422, r.text
    assert client.put("/api/params", json={"values": {}}).status_code == 422
    assert client.put("/api/params", json={"format": "other/9", "values": {"hit_height": 1.0}}).status_code == 422


def test_state_reports_estimate_and_plan(client, runtime):
    import time

    client.post("/api/launch", json={"p_world": [18.0, 0.0, 1.0], "v_world": [-14.0, 0.0, 2.0]})
    deadline = time.time() + 5.0
    state = client.get("/api/state").json()
    while (state["ball"] is None or state["plan"] is None) and time.time() < deadline:
        time.sleep(0.05)
        state = client.get("/api/state").json()
    assert state["ball"] is not None and state["plan"] is not None
    p = state["ball"]["p_world"]
    assert len(p) == 3 and all(isinstance(c, float) for c in p)
    assert state["plan"]["valid"] is True
    assert state["swing"]["phase"] in {"READY", "APPROACH", "COCK", "CONTACT", "FOLLOW_THROUGH", "RECOVER", "STOPPED"}
    assert state["prediction"]["hit_height_m"] == pytest.approx(runtime.params["hit_height"])
    assert set(state["stats"]) >= {"trials", "hits", "returns", "misses", "hit_rate"}


def test_health_and_metrics(client):
    h = client.get("/api/health").json()
    assert h["status"] == "ok" and h["auth_required"] is False
    m = client.get("/api/metrics").json()
    assert m["targets_hz"]["control"] == 100.0


def test_sessions_list_and_download(client, tmp_path):
    (tmp_path / "session_a.mcap").write_bytes(b"\x89MCAP0\r\n" + b"x" * 100)
    (tmp_path / "notes.txt").write_text("not a session")
    listed = client.get("/api/sessions").json()
    assert [s["name"] for s in listed] == ["session_a.mcap"] and listed[0]["size_bytes"] == 108
    r = client.get("/api/sessions/session_a.mcap")
    assert r.status_code == 200 and r.content.startswith(b"\x89MCAP")
    assert client.get("/api/sessions/missing.mcap").status_code == 404
    assert client.get("/api/sessions/notes.txt").status_code == 422
    assert client.get("/api/sessions/..%2Fsecret.mcap").status_code in (404, 422)


def test_openapi_and_dashboard(client):
    spec = client.get("/openapi.json").json()
    assert {"/api/start", "/api/estop", "/api/params", "/api/launch", "/api/state"} <= set(spec["paths"])
    page = client.get("/")
    assert page.status_code == 200 and "telemetry" in page.text and "http://127.0.0.1:8080" in page.text
    assert client.get("/static/dashboard.js").status_code == 200
    # no CDN: every script and stylesheet is served locally
    assert "http://cdn" not in page.text and "https://" not in page.text


def test_telemetry_websocket_pushes_frames(client, runtime):
    with client.websocket_connect("ws://127.0.0.1:8000/api/telemetry") as ws:
        frames = [ws.receive_json() for _ in range(3)]
    seqs = [f["seq"] for f in frames]
    assert seqs == sorted(seqs) and len(set(seqs)) == 3
    assert {"t", "state", "phase", "d2", "lat_med", "rates", "stats"} <= set(frames[0])
    # The dashboard's gate line is the chi-square quantile at the live gate confidence (3 dof).
    from scipy.stats import chi2

    conf = runtime.params["gate_confidence"]
    assert frames[0]["gate_d2"] == pytest.approx(chi2.ppf(conf, 3), abs=1e-3)


def test_token_required_when_not_loopback(runtime, tmp_path):
    app = create_app(runtime, ApiConfig(host="0.0.0.0", token="s3cret", sessions_dir=tmp_path))
    with TestClient(app) as c:
        for method, path, body in [("post", "/api/start", None), ("post", "/api/estop", None),
                                   ("put", "/api/params", {"values": {"hit_height": 1.0}}),
                                   ("post", "/api/launch", {"preset": "easy"}), ("get", "/api/sessions", None)]:  # fmt: skip
            kwargs = {} if body is None else {"json": body}
            r = c.request(method.upper(), path, **kwargs)
            assert r.status_code == 401, path
            bad = c.request(method.upper(), path, headers={"Authorization": "Bearer wrong"}, **kwargs)
            assert bad.status_code == 401, path
        n = len(runtime.submitted)
        assert c.post("/api/estop", headers={"Authorization": "Bearer s3cret"}).status_code == 200
        assert c.post("/api/start", headers={"X-CyboRacket-Token": "s3cret"}).status_code == 200
        assert len(runtime.submitted) == n + 2
        # read-only views stay open; the WebSocket needs the token
        assert c.get("/api/health").json()["auth_required"] is True
        from starlette.websockets import WebSocketDisconnect

        with pytest.raises(WebSocketDisconnect):
            with c.websocket_connect("/api/telemetry") as ws:
                ws.receive_json()
        with c.websocket_connect("/api/telemetry?token=s3cret") as ws:
            assert "seq" in ws.receive_json()


def test_token_bucket_refills_at_rate():
    now = [0.0]
    bucket = TokenBucket(rate_per_s=2.0, burst=2, clock=lambda: now[0])
    assert bucket.try_take()[0] and bucket.try_take()[0]
    allowed, retry = bucket.try_take()
    assert not allowed and retry == pytest.approx(0.5)
    now[0] = 0.5
    assert bucket.try_take()[0] and not bucket.try_take()[0]


def test_backend_switch_route(client, runtime):
    ok = client.post("/api/backend", json={"kind": "g1", "sonic_host": "192.168.123.164", "planner_port": 5556})
    assert ok.status_code == 200, ok.text
    sent = runtime.submitted[-1]
    assert isinstance(sent, cmd.SwitchBackend) and sent.kind == "g1" and sent.sonic_host == "192.168.123.164"
    n = len(runtime.submitted)
    for bad in ({"kind": "ros"}, {"kind": "g1", "planner_port": 70000}, {"kind": "g1", "sonic_host": "a b"},
                {"kind": "g1", "extra": 1}):
        r = client.post("/api/backend", json=bad)
        assert r.status_code == 422, (bad, r.text)
    assert len(runtime.submitted) == n  # nothing queued for a refused request


def test_3d_console_stays_on_loopback_unless_exposed():
    from cyboracket_console.commands.console import console_bind_host

    assert console_bind_host("127.0.0.1", False) == "127.0.0.1"
    assert console_bind_host("0.0.0.0", False) == "127.0.0.1"  # no login on viser: not on the network
    assert console_bind_host("192.168.1.20", False) == "127.0.0.1"
    assert console_bind_host("0.0.0.0", True) == "0.0.0.0"


def _audit_lines(caplog):
    return [r.getMessage() for r in caplog.records if r.name == "cyboracket.audit" and r.levelno == logging.INFO]


def test_operator_actions_are_audited_with_client_and_time(client, caplog):
    caplog.set_level(logging.INFO, logger="cyboracket.audit")
    client.post("/api/start")
    client.post("/api/pause")
    client.post("/api/resume")
    client.post("/api/launch", json={"preset": "easy"})
    client.put("/api/params", json={"values": {"gate_confidence": 0.99}})
    client.post("/api/stop", json={"reason": "done"})
    client.post("/api/estop", json={"reason": "hand in the way"})
    client.post("/api/estop/clear")
    client.post("/api/backend", json={"kind": "sim"})
    lines = _audit_lines(caplog)
    actions = [line.split("action=")[1].split()[0] for line in lines]
    assert actions == ["start", "pause", "resume", "launch", "set_params", "stop", "estop", "clear_estop", "backend"]
    for line in lines:  # who (TestClient's peer is "testclient") and when (an ISO UTC time)
        assert "client=testclient" in line
        assert re.match(r"^\d{4}-\d\d-\d\dT\d\d:\d\d:\d\dZ ", line)
    assert "gate_confidence" in lines[4] and "hand in the way" in lines[6]


def test_refused_operator_actions_are_audited_with_the_reason(client, caplog):
    caplog.set_level(logging.INFO, logger="cyboracket.audit")
    assert client.put("/api/params", json={"values": {"no_such_param": 1.0}}).status_code == 422
    lines = _audit_lines(caplog)
    assert len(lines) == 1 and "action=set_params" in lines[0] and "outcome=refused" in lines[0]


def test_console_makes_the_audit_logger_visible_at_the_cli_default_level():
    """The CLI configures the root logger at WARNING; the console's audit lines still reach its handler."""
    import io

    from cyboracket_console.commands.console import show_audit_log

    root, audit_logger = logging.getLogger(), logging.getLogger("cyboracket.audit")
    old_root, old_audit = root.level, audit_logger.level
    stream = io.StringIO()
    handler = logging.StreamHandler(stream)
    root.addHandler(handler)
    try:
        root.setLevel(logging.WARNING)
        audit_logger.setLevel(logging.NOTSET)
        logging.getLogger("cyboracket.audit").info("before")
        show_audit_log()
        logging.getLogger("cyboracket.audit").info("after")
    finally:
        root.removeHandler(handler)
        root.setLevel(old_root)
        audit_logger.setLevel(old_audit)
    assert stream.getvalue().splitlines() == ["after"]


def test_state_plan_is_always_an_object_with_the_same_keys(client, runtime):
    """Before any planning cycle the plan is an invalid plan with a reason, never null; a live plan has the same keys."""
    before = client.get("/api/state").json()
    for key in ("plan", "fallback_plan"):
        assert isinstance(before[key], dict) and before[key]["valid"] is False and before[key]["reasons"]
    client.post("/api/start")
    client.post("/api/launch", json={"preset": "easy"})
    for _ in range(200):
        live = client.get("/api/state").json()
        if live["plan"]["valid"]:
            break
        time.sleep(0.02)
    assert live["plan"]["valid"] is True and live["plan"]["t_hit_s"] is not None
    assert set(live["plan"]) == set(before["plan"]) == set(before["fallback_plan"])


@pytest.mark.parametrize("halt", ["/api/stop", "/api/estop"])
def test_launch_while_stopped_is_refused_with_the_reason(client, runtime, halt):
    assert client.post("/api/start").status_code == 200
    assert client.post(halt).status_code == 200
    for _ in range(100):  # the runtime applies the stop on its next tick
        if client.get("/api/state").json()["state"] in ("stopped", "estopped"):
            break
        time.sleep(0.01)
    n_before = len(runtime.submitted)
    r = client.post("/api/launch", json={"preset": "easy"})
    assert r.status_code == 409 and "Start" in r.json()["detail"]
    assert len(runtime.submitted) == n_before  # nothing queued behind the operator's back
