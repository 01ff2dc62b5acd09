"""The argparse CLI: help, the demo subcommand, clear errors, the registry."""

import subprocess
import sys

import pytest

from jam_env import cli


def test_help_lists_subcommands(capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(["--help"])
    assert exc.value.code == 0
    text = capsys.readouterr().out
    assert "reproduce" in text and "demo" in text


def test_each_entry_point_names_itself(capsys):
    for run, prog in ((cli.main, "python -m jam_env"), (cli.script_main, "jam-env")):
        with pytest.raises(SystemExit):
            run(["demo", "--help"])
        assert capsys.readouterr().out.startswith(f"usage: {prog} demo ")
        with pytest.raises(SystemExit):
            run(["demo"])
        assert capsys.readouterr().err.startswith(f"usage: {prog} demo ")


@pytest.mark.parametrize("name", ["reproduce", "demo"])
def test_subcommand_help(name, capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main([name, "--help"])
    assert exc.value.code == 0
    assert "--out" in capsys.readouterr().out


@pytest.mark.parametrize("argv, message", [
    (["demo"], "--out"),
    (["demo", "--out", "x", "--H", "0"], "positive integer"),
    (["reproduce", "--workers", "-2"], "positive integer"),
    (["reproduce", "--executor", "mpi"], "invalid choice"),
    (["nonsense"], "invalid choice"),
    ([], "required"),
])
def test_bad_arguments_give_clear_errors(argv, message, capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(argv)
    assert exc.value.code == 2
    assert message in capsys.readouterr().err


def test_demo_writes_summary_and_figure(tmp_path, capsys):
    assert cli.main(["demo", "--out", str(tmp_path), "--H", "200", "--seed", "3"]) == 0
    text = capsys.readouterr().out
    assert "mean force" in text and "period" in text and "avalanches" in text
    png = tmp_path / "sawtooth.png"
    assert png.read_bytes()[:4] == b"\x89PNG"


def test_output_directories_are_created_with_their_parents(tmp_path):
    """A fresh clone has no ``runs/``: ``--out runs/x`` (or deeper) is created, never refused for a missing parent."""
    out = tmp_path / "runs" / "demo" / "deeper"
    assert cli.main(["demo", "--out", str(out), "--H", "50", "--steps", "20000"]) == 0
    assert (out / "sawtooth.png").is_file()


def test_module_entry_point(tmp_path):
    run = subprocess.run([sys.executable, "-m", "jam_env", "demo", "--out", str(tmp_path), "--H", "50",
                          "--steps", "20000"], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    assert (tmp_path / "sawtooth.png").exists()


def test_registry_rejects_duplicates_and_extends():
    with pytest.raises(ValueError, match="twice"):
        cli.subcommand("demo", help="again")(lambda parser: (lambda args: 0))
    try:
        cli.subcommand("hello-test", help="say hi")(lambda parser: (lambda args: 7))
        assert cli.main(["hello-test"]) == 7
    finally:
        cli.SUBCOMMANDS.pop("hello-test", None)
