"""The `cyboracket` entry point: every subcommand registers and renders its help."""
import pytest

from cyboracket_console.cli import COMMAND_MODULES, build_parser, main


def test_top_level_help_lists_every_subcommand(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    for name in COMMAND_MODULES:
        assert name.replace("_", "-") in out


@pytest.mark.parametrize("name", [m.replace("_", "-") for m in COMMAND_MODULES])
def test_each_subcommand_help_renders(name, capsys):
    with pytest.raises(SystemExit) as exc:
        build_parser().parse_args([name, "--help"])
    assert exc.value.code == 0
    assert "usage: cyboracket " + name in capsys.readouterr().out


def test_version_prints_the_package_version(capsys):
    from importlib.metadata import version

    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"cyboracket {version('cyboracket-console')}"


def test_eval_help_names_out_and_the_rendered_perception(capsys):
    with pytest.raises(SystemExit):
        main(["eval", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "--out DIR" in text and "trials.jsonl" in text
    assert "rendered:" in text and "detector" in text


@pytest.mark.parametrize("name", ["detect", "train-detector"])
def test_detect_and_train_detector_have_descriptions_with_defaults(name, capsys):
    with pytest.raises(SystemExit):
        build_parser().parse_args([name, "--help"])
    out = capsys.readouterr().out
    description = out.split("\n\n")[1]
    assert len(description.split()) > 30  # a description, not the one-line help
    assert "(default:" in out
