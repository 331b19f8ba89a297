"""`cyboracket estimate`: replay, bad-line handling, output schema."""
import json

import numpy as np
import pytest

from cyboracket_console.cli import main
from pipeline.estimation.dynamics import BallModel, propagate


def write_track(path, n=40, extra_lines=()):
    model = BallModel()
    x = np.array([12.0, 0.2, 1.3, -15.0, -0.1, 2.0])
    lines = []
    for k in range(n):
        lines.append(json.dumps({"t": k * 0.01, "p": x[:3].tolist()}))
        x, _, _ = propagate(x, 0.01, model, with_jacobian=False)
    lines[20:20] = list(extra_lines)
    path.write_text("\n".join(lines) + "\n")
    return x


def test_estimate_replays_measurements(tmp_path):
    src, out = tmp_path / "m.jsonl", tmp_path / "o.jsonl"
    x_after_last = write_track(src)
    assert main(["estimate", "--input", str(src), "--output", str(out), "--hit-height", "1.0"]) == 0
    records = [json.loads(l) for l in out.read_text().splitlines()]
    assert len(records) == 40
    last = records[-1]
    assert last["accepted"] and len(last["p"]) == 3 and len(last["P_pos"]) == 3
    # Drag slows the ball from 15 m/s; the filter must follow (truth is one 10 ms step later).
    assert last["v"][0] == pytest.approx(x_after_last[3], abs=0.3)
    assert last["v"][0] > -14.0
    assert all(set(c) == {"t", "p", "v", "after_bounce"} for c in last["crossings"])
    assert last["crossings"] and abs(last["crossings"][0]["p"][2] - 1.0) < 1e-9
    assert last["landing"] is not None


@pytest.mark.parametrize(
    "bad, message",
    [("{not json", "malformed JSON"), ('{"t": 0.195, "p": [1, "x", 2]}', "'p' must be"), ('{"t": NaN, "p": [1, 2, 3]}', "finite"), ('{"t": 0.0, "p": [1, 2, 3]}', "backwards")],
)
def test_bad_lines_fail_with_the_line_number(tmp_path, capsys, bad, message):
    src = tmp_path / "m.jsonl"
    write_track(src, extra_lines=[bad])
    assert main(["estimate", "--input", str(src), "--output", str(tmp_path / "o.jsonl")]) == 1
    err = capsys.readouterr().err
    assert "line 21" in err and message in err


def test_skip_bad_counts_on_stderr_and_keeps_the_rest(tmp_path, capsys):
    src, out = tmp_path / "m.jsonl", tmp_path / "o.jsonl"
    write_track(src, extra_lines=["{oops", '{"t": 0.5, "p": [1, 2]}'])
    assert main(["estimate", "--input", str(src), "--output", str(out), "--skip-bad"]) == 0
    assert len(out.read_text().splitlines()) == 40
    assert "skipped 2 bad line(s)" in capsys.readouterr().err


def test_invalid_parameter_is_a_clear_error(tmp_path, capsys):
    src = tmp_path / "m.jsonl"
    write_track(src)
    assert main(["estimate", "--input", str(src), "--restitution", "1.5"]) == 2
    assert "restitution" in capsys.readouterr().err
