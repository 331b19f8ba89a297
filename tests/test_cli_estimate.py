"""`cyboracket estimate`: replay, bad-line handling, output schema."""
import json
import math

import numpy as np
import pytest

from cyboracket_console.cli import main
from pipeline.estimation.dynamics import BallModel, propagate


def write_track(path, n=40, extra_lines=(), x0=(12.0, 0.2, 1.3, -15.0, -0.1, 2.0)):
    """A drag-and-bounce trajectory sampled at 100 Hz; extra lines (str or bytes) go in at line 21."""
    model = BallModel()
    x = np.array(x0, dtype=float)
    lines = []
    for k in range(n):
        lines.append(json.dumps({"t": k * 0.01, "p": x[:3].tolist()}).encode())
        x, _, _ = propagate(x, 0.01, model, with_jacobian=False)
    lines[20:20] = [l if isinstance(l, bytes) else l.encode() for l in extra_lines]
    path.write_bytes(b"\n".join(lines) + b"\n")
    return x


def _reject_constant(token):
    raise AssertionError(f"invalid JSON token {token} in the output")


def read_records(path):
    """Strict JSON: NaN / Infinity tokens (which json.dumps writes by default) fail the test."""
    return [json.loads(l, parse_constant=_reject_constant) for l in path.read_text().splitlines()]


def test_estimate_replays_measurements(tmp_path):
    src, out = tmp_path / "m.jsonl", tmp_path / "o.jsonl"
    x_after_last = write_track(src)
    assert main(["estimate", "--input", str(src), "--output", str(out), "--hit-height", "1.0"]) == 0
    records = read_records(out)
    assert len(records) == 40
    last = records[-1]
    assert last["accepted"] and len(last["p"]) == 3 and len(last["P_pos"]) == 3
    # Drag slows the ball from 15 m/s; the filter must follow (truth is one 10 ms step later).
    assert last["v"][0] == pytest.approx(x_after_last[3], abs=0.3)
    assert last["v"][0] > -14.0
    assert all(set(c) == {"t", "p", "v", "after_bounce"} for c in last["crossings"])
    assert last["crossings"] and abs(last["crossings"][0]["p"][2] - 1.0) < 1e-9
    assert last["landing"] is not None


DEEP = "[" * 30000 + "]" * 30000  # under the line-length cap, beyond Python's recursion limit

BAD_LINES = [
    ("{not json", "malformed JSON"),
    ('{"t": 0.195, "p": [1, "x", 2]}', "'p' must be"),
    ('{"t": NaN, "p": [1, 2, 3]}', "finite"),
    ('{"t": 0.0, "p": [1, 2, 3]}', "backwards"),
    ('{"t": 0.195, "p": [1' + "0" * 400 + ", 2, 3]}", "'p' must be 3 finite numbers"),  # int beyond float range
    ('{"t": 1' + "0" * 400 + ', "p": [1, 2, 3]}', "'t' must be a finite number"),
    (DEEP, "nested too deeply"),
    (b'{"t": 0.195, "p": [1, 2, 3]}\xff\xfe', "not valid UTF-8"),
    ('{"t": 0.195, "p": [1e308, 2, 3]}', "beyond 1000 m"),
    ('{"t": 0.195, "p": [1, 2, 3], "R": [[1, 0, 0], [0, -1, 0], [0, 0, 1]]}', "positive definite"),
    ("[" * 70000, "longer than"),
]


@pytest.mark.parametrize("bad, message", BAD_LINES, ids=[m for _, m in BAD_LINES])
def test_bad_lines_fail_with_the_line_number(tmp_path, capsys, bad, message):
    src, out = tmp_path / "m.jsonl", tmp_path / "o.jsonl"
    write_track(src, extra_lines=[bad])
    assert main(["estimate", "--input", str(src), "--output", str(out)]) == 1
    err = capsys.readouterr().err
    assert "line 21" in err and message in err and "Traceback" not in err
    assert len(err) < 400  # the message quotes a short prefix of the line, not the line
    assert len(read_records(out)) == 20  # the lines before it, as valid JSON


def test_skip_bad_counts_on_stderr_and_keeps_the_rest(tmp_path, capsys):
    src, out = tmp_path / "m.jsonl", tmp_path / "o.jsonl"
    write_track(src, extra_lines=["{oops", '{"t": 0.5, "p": [1, 2]}'])
    assert main(["estimate", "--input", str(src), "--output", str(out), "--skip-bad"]) == 0
    assert len(out.read_text().splitlines()) == 40
    assert "skipped 2 bad line(s)" in capsys.readouterr().err


def test_skip_bad_skips_every_kind_of_bad_line(tmp_path, capsys):
    src, out = tmp_path / "m.jsonl", tmp_path / "o.jsonl"
    write_track(src, extra_lines=[bad for bad, _ in BAD_LINES])
    assert main(["estimate", "--input", str(src), "--output", str(out), "--skip-bad"]) == 0
    records = read_records(out)
    assert len(records) == 40
    assert f"skipped {len(BAD_LINES)} bad line(s)" in capsys.readouterr().err
    assert records[-1]["accepted"] and all(math.isfinite(c) for c in records[-1]["p"])


def test_a_diverging_estimate_is_an_error_not_nan_output(tmp_path, capsys):
    # Two measurements 1e-300 s apart: the finite-difference velocity overflows to inf.
    src, out = tmp_path / "m.jsonl", tmp_path / "o.jsonl"
    src.write_text('{"t": 0, "p": [1, 2, 3]}\n{"t": 1e-300, "p": [900, 2, 3]}\n')
    assert main(["estimate", "--input", str(src), "--output", str(out)]) == 1
    assert "line 2" in capsys.readouterr().err
    assert len(read_records(out)) == 1


def test_a_diverged_track_is_dropped_with_skip_bad(tmp_path, capsys):
    # The diverging pair first, then a good track: it must be estimated as if the pair had not been.
    src, out = tmp_path / "m.jsonl", tmp_path / "o.jsonl"
    x_after_last = write_track(src)
    good = [json.loads(l) for l in src.read_text().splitlines()]
    lines = ['{"t": 0, "p": [1, 2, 3]}', '{"t": 1e-300, "p": [900, 2, 3]}']
    lines += [json.dumps({"t": 1.0 + m["t"], "p": m["p"]}) for m in good]
    src.write_text("\n".join(lines) + "\n")
    assert main(["estimate", "--input", str(src), "--output", str(out), "--skip-bad"]) == 0
    assert "skipped 1 bad line(s)" in capsys.readouterr().err
    records = read_records(out)  # strict JSON throughout
    assert len(records) == 41
    assert records[-1]["accepted"] and records[-1]["v"][0] == pytest.approx(x_after_last[3], abs=0.3)


def test_missing_output_folder_is_a_clear_error(tmp_path, capsys):
    src = tmp_path / "m.jsonl"
    write_track(src)
    assert main(["estimate", "--input", str(src), "--output", str(tmp_path / "no" / "o.jsonl")]) == 2
    err = capsys.readouterr().err
    assert "cannot write" in err and "Traceback" not in err


@pytest.mark.parametrize("option, value", [("--k1", "nan"), ("--k2", "inf"), ("--restitution", "nan"), ("--hit-height=-inf", None), ("--horizon", "nan")])
def test_non_finite_parameters_are_refused(tmp_path, capsys, option, value):
    src = tmp_path / "m.jsonl"
    write_track(src)
    with pytest.raises(SystemExit) as exc:
        main(["estimate", "--input", str(src), option] + ([value] if value else []))
    assert exc.value.code == 2
    assert "finite" in capsys.readouterr().err


def test_invalid_parameter_is_a_clear_error(tmp_path, capsys):
    src = tmp_path / "m.jsonl"
    write_track(src)
    assert main(["estimate", "--input", str(src), "--restitution", "1.5"]) == 2
    assert "restitution" in capsys.readouterr().err
    assert main(["estimate", "--input", str(src), "--horizon", "1e9"]) == 2  # 1e11 rollout samples
    assert "--horizon" in capsys.readouterr().err


def test_crossings_of_the_post_bounce_arc_are_after_the_bounce(tmp_path):
    """Once the track has bounced, every remaining crossing lies on a post-bounce arc (as the runtime says)."""
    src, out = tmp_path / "m.jsonl", tmp_path / "o.jsonl"
    x0 = (12.0, 0.2, 1.3, -12.0, -0.1, 1.0)
    write_track(src, n=100, x0=x0)
    # Truth: the ground contact of this ball, from the same sampling.
    x, t_bounce = np.array(x0), None
    for k in range(100):
        x, _, bounced = propagate(x, 0.01, BallModel(), with_jacobian=False)
        if bounced and t_bounce is None:
            t_bounce = (k + 1) * 0.01
    assert t_bounce is not None and 0.5 < t_bounce < 0.7
    assert main(["estimate", "--input", str(src), "--output", str(out), "--hit-height", "0.5"]) == 0
    after = [r for r in read_records(out) if r["t"] > t_bounce + 0.03]
    assert after and all(r["accepted"] for r in after)
    with_crossings = [r for r in after if r["crossings"]]
    assert len(with_crossings) >= 10  # the post-bounce arc rises to 0.7 m: the 0.5 m plane is crossed
    for r in with_crossings:
        assert all(c["after_bounce"] for c in r["crossings"]), r
        assert all(c["t"] > t_bounce for c in r["crossings"])


def write_reference_track(path, x0, court=(0.75, 0.6), duration_s=1.2, until=None):
    """Measurements (exact positions at ~90 Hz) of the independent reference ball (spin, court)."""
    from tests.spin_reference import spin_trajectory

    ts, xs = spin_trajectory(np.array(x0, dtype=float), duration_s, court=court, h=5e-4)
    stride = 22  # 11 ms
    keep = [k for k in range(0, len(ts), stride) if until is None or ts[k] <= until]
    path.write_text("".join(json.dumps({"t": float(ts[k]), "p": xs[k, :3].tolist()}) + "\n" for k in keep))
    return ts, xs


def test_estimate_reports_the_spin_of_a_topspin_track_and_none_with_no_spin(tmp_path):
    from tests.spin_reference import topspin

    v0 = np.array([-17.0, 0.3, 2.5])
    src = tmp_path / "m.jsonl"
    write_reference_track(src, np.r_[20.0, -0.3, 1.0, v0, topspin(v0, 40.0)], until=0.5)  # before the bounce
    out = tmp_path / "o.jsonl"
    assert main(["estimate", "--input", str(src), "--output", str(out)]) == 0
    last = read_records(out)[-1]
    assert last["spin_probability"] > 0.99
    assert last["spin"][1] < 0  # topspin of a ball flying -x: w_y < 0 (its lift points down)
    assert 20.0 < last["spin_rev_s"] < 80.0  # 40 rev/s launched; the spin along the flight is not seen
    out_plain = tmp_path / "plain.jsonl"
    assert main(["estimate", "--input", str(src), "--output", str(out_plain), "--no-spin"]) == 0
    plain = read_records(out_plain)[-1]
    assert plain["spin"] == [0.0, 0.0, 0.0] and plain["spin_probability"] == 0.0 and plain["spin_rev_s"] == 0.0


def test_bounce_friction_given_predicts_the_frictionless_court(tmp_path):
    """The paper's frictionless bounce given as --bounce-friction 0: the post-bounce contact is predicted."""
    x0 = (16.0, 0.0, 1.2, -15.0, 0.0, 0.5)
    src = tmp_path / "m.jsonl"
    ts, xs = write_reference_track(src, np.r_[x0, 0.0, 0.0, 0.0], court=(0.75, 0.0), until=0.4)
    b = int(np.argmax(np.r_[False, (xs[1:, 5] > 0) & (xs[:-1, 5] < 0)]))
    assert ts[b] > 0.5  # every measurement is before the bounce
    k = next(k for k in range(b, len(ts)) if xs[k, 2] >= 0.6)
    truth = xs[k, :3]
    errors = {}
    for name, extra in (("given", ["--bounce-friction", "0", "--court-known"]), ("default", [])):
        out = tmp_path / f"{name}.jsonl"
        assert main(["estimate", "--input", str(src), "--output", str(out), "--hit-height", "0.6", *extra]) == 0
        rising = [c for c in read_records(out)[-1]["crossings"] if c["after_bounce"] and c["v"][2] > 0]
        errors[name] = float(np.linalg.norm(np.array(rising[0]["p"]) - truth))
    assert errors["given"] < 0.05, errors
    assert errors["default"] > 0.2, errors  # the default court (mu 0.6) slows the ball at the bounce


@pytest.mark.parametrize("option, value", [("--bounce-friction", "-0.1"), ("--grip-ratio", "1.5")])
def test_invalid_bounce_parameters_are_refused(tmp_path, capsys, option, value):
    src = tmp_path / "m.jsonl"
    write_track(src)
    assert main(["estimate", "--input", str(src), option, value]) == 2
    assert option.lstrip("-").replace("-", "_") in capsys.readouterr().err
