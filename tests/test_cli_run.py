"""`cyboracket run` (headless sim session) and `cyboracket replay` on its recording."""
import json

from cyboracket_console.cli import main


def test_run_one_launch_then_replay(tmp_path, capsys):
    path = tmp_path / "session.mcap"
    rc = main(["run", "--backend", "sim", "--launches", "1", "--preset", "easy", "--record", str(path),
               "--perception", "truth", "--param", "hit_height=0.95"])
    out = capsys.readouterr().out
    assert rc == 0
    assert "trials 1" in out and "outcome" in out
    # Progress per ball as it happens: the trial's line comes before the closing table.
    assert "ball 1/1: " in out and out.index("ball 1/1: ") < out.index("trials 1")
    assert main(["replay", str(path), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert len(summary["trials"]) == 1
    assert summary["channels"]["/sonic/planner"]["count"] > 100
    assert main(["replay", str(path), "--channel", "/trials"]) == 0
    assert "outcome" in capsys.readouterr().out


def test_run_help_describes_every_option():
    import argparse

    from cyboracket_console.cli import build_parser

    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    run_parser = sub.choices["run"]
    undocumented = [a.option_strings[0] for a in run_parser._actions if a.option_strings and not (a.help or "").strip()]
    assert undocumented == []
    for option in ("--backend", "--seed", "--perception", "--state-port", "--planner-port"):
        action = next(a for a in run_parser._actions if option in a.option_strings)
        assert "default" in action.help  # says what it is when not given


def test_run_rejects_a_bad_param(capsys):
    assert main(["run", "--launches", "1", "--param", "restitution=3"]) == 2
    assert "outside" in capsys.readouterr().out


def test_replay_missing_file(tmp_path, capsys):
    assert main(["replay", str(tmp_path / "none.mcap")]) == 1
