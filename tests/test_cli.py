"""The argparse CLI: help, the demo subcommand, clear errors, the registry."""

import json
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
            run(["demo", "--H", "0"])
        assert capsys.readouterr().err.startswith(f"usage: {prog} demo ")


@pytest.mark.parametrize("name", ["reproduce", "demo"])
def test_subcommand_help(name, capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main([name, "--help"])
    assert exc.value.code == 0
    assert "--out" in capsys.readouterr().out


@pytest.mark.parametrize("argv, message", [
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


def test_demo_writes_into_runs_demo_by_default(tmp_path, monkeypatch, capsys):
    """Like ``reproduce`` (``runs/reproduce``), ``demo`` needs no ``--out``: ``runs/demo`` of the working directory."""
    monkeypatch.chdir(tmp_path)
    assert cli.main(["demo", "--H", "50", "--steps", "20000"]) == 0
    assert (tmp_path / "runs" / "demo" / "sawtooth.png").is_file()
    assert "figure: runs/demo/sawtooth.png" in capsys.readouterr().out


def _fake_reproduction(monkeypatch, passes, known=()):
    """``reproduce`` replaced by a finished run whose claims pass or fail as ``passes`` says (those in ``known``
    are known disagreements)."""
    from jam_env.paper import reproduce as rp
    from jam_env.paper.analysis import executors

    claims = [{"key": f"c{i}", "figure": "2a", "what": f"claim {i}", "paper": 1.0, "ours": 1.0, "stderr": 0.1,
               "p": None, "n": 3, "tol": 0.1, "kind": "abs", "pass": ok, "known": "docs" if i in known else None}
              for i, ok in enumerate(passes)]
    monkeypatch.setattr(rp, "reproduce", lambda out, **kwargs: {"claims": claims})
    monkeypatch.setattr(rp, "print_report", lambda doc: print(rp.format_table(doc["claims"])))
    monkeypatch.setattr(executors, "make_executor", lambda *args, **kwargs: executors.SerialExecutor(False))


@pytest.mark.parametrize("passes, code", [((True, True), 0), ((True, False), 3)])
def test_reproduce_exit_code_says_whether_every_claim_passed(passes, code, tmp_path, monkeypatch, capsys):
    pytest.importorskip("scipy")
    _fake_reproduction(monkeypatch, passes)
    assert cli.main(["reproduce", "--out", str(tmp_path / "out")]) == code
    err = capsys.readouterr().err
    assert ("1 claim(s) failed: claim 1 (exit 3)" in err) == (code != 0), err


@pytest.mark.parametrize("strict, code", [(False, 0), (True, 3)])
def test_a_known_disagreement_is_reported_and_fails_only_under_strict(strict, code, tmp_path, monkeypatch, capsys):
    pytest.importorskip("scipy")
    _fake_reproduction(monkeypatch, (True, False), known=(1,))
    assert cli.main(["reproduce", "--out", str(tmp_path / "out")] + (["--strict"] if strict else [])) == code
    captured = capsys.readouterr()
    assert "| FAIL (known: docs) |" in captured.out
    assert ("1 known disagreement(s), reported as FAIL: claim 1 (docs)" in captured.err) == (not strict)
    assert ("1 claim(s) failed: claim 1 (exit 3)" in captured.err) == strict


def test_reproduce_table_starts_on_its_own_line_in_a_shared_log(tmp_path):
    """stdout and stderr into one log: the progress bars' carriage-return line ends before the claim table,
    and the exit code is 0 exactly when every claim of results.json passed."""
    pytest.importorskip("scipy")
    out = tmp_path / "out"
    run = subprocess.run([sys.executable, "-m", "jam_env", "reproduce", "--quick", "--no-figures", "--out", str(out)],
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, timeout=600)
    header = "| claim | fig. | paper | ours ± s.e. | n | tolerance | result |"
    assert header in run.stdout.splitlines(), run.stdout[-3000:]
    claims = json.loads((out / "results.json").read_text())["claims"]
    assert run.returncode == (0 if all(c["pass"] or c["known"] for c in claims) else 3), run.stdout[-3000:]
    for row in claims:  # a likelihood ratio's row shows its p-value, not a standard error
        assert (row["kind"] == "negative") == (row["stderr"] is None), row
    r_rows = [line for line in run.stdout.splitlines() if line.startswith("| soft grains: R")]
    assert len(r_rows) == 2 and all(" ± " not in row.split("|")[4] and "p = " in row for row in r_rows), r_rows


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
