"""The agents' command-line tools: every output path checked before work starts, results written atomically,
every error one line with a non-zero exit, Ctrl-C one line and exit 130 (``agents/cli.py``)."""

from __future__ import annotations

import json
import os
import sys
import tempfile
import textwrap
import time
from pathlib import Path

import pytest
from interrupt import interrupt, interrupt_session, running

from agents import cli

pytest.importorskip("stable_baselines3")


@pytest.fixture
def unwritable(tmp_path):
    """Paths no process can write, not even root: under a regular file, and (on Linux) under /proc."""
    blocker = tmp_path / "a_file"
    blocker.write_text("keep")
    paths = [blocker / "out"]
    if Path("/proc/self").is_dir():
        paths.append(Path("/proc/jam_env_cannot_write_here"))
    return paths


def one_error_line(err: str) -> str:
    lines = [line for line in err.splitlines() if "error" in line.lower()]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


# ------------------------------------------------------------------ the machinery
def test_check_writable_dir_creates_nothing_and_names_what_cannot_be_written(tmp_path, unwritable, monkeypatch):
    nested = tmp_path / "new" / "deeper"
    assert cli.check_writable_dir(nested) == nested and cli.check_writable_dir(tmp_path) == tmp_path
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file"]  # the probes left nothing behind
    for path in unwritable:
        with pytest.raises(cli.ToolError, match=f"--out '{path}' cannot be written"):
            cli.check_writable_dir(path)
    with pytest.raises(cli.ToolError, match="is a directory, not a file"):
        cli.check_writable_file(tmp_path, "--json")

    def refused(*args, **kwargs):  # what a read-only mount or a directory without write permission says
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(tempfile, "mkstemp", refused)
    with pytest.raises(cli.ToolError, match=r"--json .*x.json' cannot be written: no file can be created in .*"
                                            r"\(Permission denied\)"):
        cli.check_writable_file(tmp_path / "x.json", "--json")


def test_atomic_path_leaves_the_old_file_or_the_new_one_never_half(tmp_path):
    target = tmp_path / "result.json"
    cli.write_json_atomic(target, {"a": 1})
    umask = os.umask(0)
    os.umask(umask)
    assert json.loads(target.read_text()) == {"a": 1} and target.stat().st_mode & 0o777 == 0o666 & ~umask
    with pytest.raises(KeyboardInterrupt):
        with cli.atomic_path(target) as tmp:
            assert tmp.parent == tmp_path and tmp.suffix == ".json"
            tmp.write_text('{"a": 2, "half')
            raise KeyboardInterrupt
    assert json.loads(target.read_text()) == {"a": 1}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["result.json"]  # no temporary file left


def test_reporting_turns_known_errors_and_ctrl_c_into_one_line_and_a_status(capsys):
    for raised, status, fragment in ((ValueError("bad\nvalue"), 2, "prog: error: bad value"),
                                     (PermissionError(13, "Permission denied", "/x"), 2, "Permission denied: '/x'"),
                                     (cli.ToolError("no"), 2, "prog: error: no"),
                                     (KeyboardInterrupt(), 130, "prog: interrupted")):
        with pytest.raises(SystemExit) as exc:
            with cli.reporting("prog"):
                raise raised
        assert exc.value.code == status
        err = capsys.readouterr().err
        assert fragment in err and len(err.splitlines()) == 1
    with pytest.raises(RuntimeError):  # a bug keeps its traceback
        with cli.reporting("prog"):
            raise RuntimeError("bug")


# ------------------------------------------------------------------ the tools
def _tool(name: str):
    import importlib

    return importlib.import_module(f"agents.{name}").main


@pytest.mark.parametrize(("tool", "argv"), [
    ("train_ppo", ["--seed", "-1"]), ("oracle", ["--seed", "-1"]), ("baselines", ["--seed", "-1"]),
    ("train_rllib", ["--seed", "-1"]), ("train_ppo", ["--seed", str(2**40)]),
    ("baselines", ["--episodes", "0"]), ("train_ppo", ["--env-kwarg", "burn_in=1e6"]),
    *((tool, ["--env-kwarg", "noequals"]) for tool in ("media", "study", "main", "evaluate", "oracle", "baselines",
                                                       "train_ppo")),
])
def test_bad_arguments_are_one_line_and_exit_2_before_any_work(tool, argv, tmp_path, capsys):
    """``--seed -1`` gave a ValueError traceback in train_ppo and the oracle; ``--env-kwarg burn_in=1e6``
    with ``--timesteps 10`` ran for minutes; ``--env-kwarg noequals`` exited 1 without the ``error:`` line."""
    out = tmp_path / "run"
    # An explicit --out for the tools that write one: the default (runs/...) may hold an earlier run's results.
    extra = ["--out", str(out)] if tool in ("train_ppo", "train_rllib", "main", "study", "media") else []
    with pytest.raises(SystemExit) as exc:
        _tool(tool)([*argv, *extra, *(["--timesteps", "10"] if tool == "train_ppo" else [])])
    assert exc.value.code == 2
    line = one_error_line(capsys.readouterr().err)
    assert argv[0] in line or "burn_in" in line
    assert not out.exists()


@pytest.mark.parametrize(("tool", "flag"), [("train_ppo", "--out"), ("train_rllib", "--out"),
                                            ("benchmark", "--out"), ("baselines", "--json")])
def test_an_unwritable_output_is_refused_before_any_work(tool, flag, unwritable, monkeypatch, capsys):
    """An unwritable ``--out`` gave a PermissionError traceback after the first checkpoint (17 s of training),
    ``--json`` after the whole sweep; now every output path is checked first."""
    import agents.baselines
    import agents.train_ppo

    def no_work(*args, **kwargs):
        raise AssertionError("work started before the output path was checked")

    monkeypatch.setattr(agents.train_ppo, "build_model", no_work)
    monkeypatch.setattr(agents.baselines, "sweep_constant", no_work)
    for path in unwritable:
        value = str(path / "sweep.json") if flag == "--json" else str(path)
        with pytest.raises(SystemExit) as exc:
            _tool(tool)([flag, value])
        assert exc.value.code == 2
        line = one_error_line(capsys.readouterr().err)
        assert str(path) in line and ("cannot be written" in line or "must be a directory" in line), line


def test_library_trainers_check_their_output_first(unwritable, monkeypatch):
    import agents.train_sb3
    from agents.train_ppo import train

    def no_work(*args, **kwargs):
        raise AssertionError("work started before the output path was checked")

    monkeypatch.setattr(agents.train_sb3, "load_hyperparams", no_work)
    monkeypatch.setattr(agents.train_ppo.Recipe, "load", no_work)
    for path in unwritable:
        with pytest.raises(cli.ToolError, match="cannot be written"):
            agents.train_sb3.train_sb3("a2c", task="JamDrag-v0", out=path, timesteps=10, seed=0)
        with pytest.raises(cli.ToolError, match="cannot be written"):
            train(out=path, timesteps=10)


def test_a_corrupt_checkpoint_is_one_line_not_a_traceback(tmp_path, capsys):
    out = tmp_path / "run"
    (out / "checkpoint").mkdir(parents=True)
    (out / "checkpoint" / "model.zip").write_bytes(b"not a zip")
    state = {"num_timesteps": 128, "curve": [], "wall_seconds": 1.0, "env_seconds": 0.5, "segments": 0,
             "config": {"env_kwargs": {"control": "stiffness"}}}
    (out / "checkpoint" / "state.json").write_text(json.dumps(state))
    with pytest.raises(SystemExit) as exc:
        _tool("train_ppo")(["--out", str(out), "--task", "JamDragStroke-v0", "--resume", "--timesteps", "256",
                            "--no-progress"])
    assert exc.value.code == 2
    assert "is not readable" in one_error_line(capsys.readouterr().err)
    assert (out / "checkpoint" / "model.zip").read_bytes() == b"not a zip"  # left for the user to look at


_TRAIN_SCRIPT = textwrap.dedent("""
    import sys
    import agents.train_ppo as t
    from jam_env.task.vector import JamDragVectorEnv
    where = sys.argv[1]
    if where == "set-up":  # Ctrl-C while the model is built, before learning starts
        def build_model(*args, **kwargs):
            import time
            print("ready", flush=True)
            time.sleep(60)
        t.build_model = build_model
    else:  # Ctrl-C in the first reset of learn(): 16 sub-environments' burn-ins, 9e8 resets' worth (16 s idle
        # in one call before)
        reset = JamDragVectorEnv.reset
        def announced(self, **kwargs):
            if self.config.burn_in > 1000:  # the training env's reset, not the kernel warm-up's
                print("ready", flush=True)
            return reset(self, **kwargs)
        JamDragVectorEnv.reset = announced
    sys.exit(t.main(["--out", sys.argv[2], "--timesteps", "64", "--no-progress", *sys.argv[3:]]))
""")


@pytest.mark.parametrize(("where", "extra"), [("set-up", []), ("first reset", ["--env-kwarg", "burn_in=70000"])])
def test_ctrl_c_exits_130_without_a_traceback(where, extra, tmp_path):
    """Ctrl-C during train_ppo's set-up gave a KeyboardInterrupt traceback."""
    code, latency, err = interrupt(_TRAIN_SCRIPT, where, str(tmp_path / "run"), *extra, delay=1.0, timeout=10.0)
    print(f"train_ppo, Ctrl-C in the {where}: exit {code} after {latency:.2f} s")
    assert code == 130 and "Traceback" not in err, (code, latency, err[-3000:])
    if where == "set-up":  # the one line of tool_main
        assert err.strip().endswith("python -m agents.train_ppo: interrupted"), err
    else:  # learn() was running: train() saved a checkpoint to go on from (--resume)
        assert (tmp_path / "run" / "checkpoint" / "model.zip").is_file()


@pytest.mark.parametrize(("tool", "argv", "fragments"), [
    ("media", ["--media", "100000000"], ["100000000 media x 17 K x 8 episodes needs an estimated", "GiB of physical"]),
    ("media", ["--episodes", "100000000000"], ["x 100000000000 episodes needs an estimated", "lower --media"]),
    ("media", ["--slip-weights", "nan", "-1", "inf"], ["--slip-weights must be finite and at least 0", "got nan"]),
    ("media", ["--slip-weights", "-1"], ["--slip-weights must be finite and at least 0", "got -1.0"]),
    ("media", ["--slip-weights", "1e13"], ["--slip-weights 1e+13: reward_weights['slip']"]),
    ("study", ["--tune-episodes", "99999999999"], ["99999999999 tuning", "needs an estimated", "physical memory"]),
    ("study", ["--episodes", "100000000000"], ["100000000000 held-out episodes", "needs an estimated"]),
    ("study", ["--timesteps", "99999999999999999999"], ["--timesteps must be in [1, 4611686018427387904]"]),
    ("study", ["--timesteps", str(10**15)], ["is estimated to take", "years, more than 365 days"]),
])
def test_budgets_that_cannot_be_met_and_nan_weights_are_refused_before_any_work(tool, argv, fragments, tmp_path,
                                                                                monkeypatch, capsys):
    """``agents.media --media 100000000`` and ``--episodes 100000000000``, ``agents.study --tune-episodes
    99999999999`` failed late (after training PPO) with a traceback, ``--timesteps 10**20`` was accepted and
    ``--slip-weights nan -1 inf`` wrote NaN into table.json: the memory and time are estimated first."""
    import agents.media
    import agents.study

    def no_work(*args, **kwargs):
        raise AssertionError("work started before the budget was checked")

    monkeypatch.setattr(agents.media, "constant_table", no_work)
    monkeypatch.setattr(agents.study, "study_control", no_work)
    out = tmp_path / "out"
    with pytest.raises(SystemExit) as exc:
        _tool(tool)([*argv, "--out", str(out)])
    assert exc.value.code == 2
    line = one_error_line(capsys.readouterr().err)
    assert all(f in line for f in fragments), line
    assert not out.exists()


def test_a_long_study_prints_its_estimate_before_it_starts(tmp_path, monkeypatch, capsys):
    import agents.study

    def stop(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(agents.study, "study_control", stop)
    with pytest.raises(SystemExit) as exc:
        _tool("study")(["--out", str(tmp_path / "study")])
    assert exc.value.code == 130
    assert "a study of 5 seeds x 1000000 steps, 4 tuning and 64 held-out episodes per control (stiffness) is " \
           "estimated to take about" in capsys.readouterr().out


@pytest.mark.parametrize("tool", ["media", "study"])
def test_a_jam_env_that_cannot_be_imported_is_one_line_even_for_help(tool):
    """``NUMBA_DISABLE_JIT=1 python -m agents.media --help`` printed the ImportError's traceback: the tool's
    module imports jam_env before its main (and its error handling) runs."""
    import subprocess

    env = {**os.environ, "NUMBA_DISABLE_JIT": "1"}
    run = subprocess.run([sys.executable, "-m", f"agents.{tool}", "--help"], capture_output=True, text=True,
                         cwd=ROOT, env=env, timeout=120)
    assert run.returncode == 2 and not run.stdout, run.stderr
    line = one_error_line(run.stderr)
    assert line.startswith(f"python -m agents.{tool}: error: ") and "NUMBA_DISABLE_JIT" in line


def test_the_module_entry_point_exits_with_the_status(tmp_path):
    import subprocess

    run = subprocess.run([sys.executable, "-m", "agents.oracle", "--seed", "-5"], capture_output=True, text=True,
                         cwd=Path(__file__).resolve().parents[1], timeout=120)
    assert run.returncode == 2 and "--seed must be in [0, 2147483647]; got -5" in one_error_line(run.stderr)


ROOT = Path(__file__).resolve().parents[1]
#: ``python -m agents.study`` as a terminal starts it (``interrupt.py``: SIGINT handled, not ignored); run by
#: ``runpy`` with ``alter_sys``, so that its spawned workers import it as their main module, as they do then.
STUDY = ("import signal; signal.signal(signal.SIGINT, signal.default_int_handler)\n"
         "import runpy, sys; sys.argv = ['agents.study', *sys.argv[1:]]; "
         "runpy.run_module('agents.study', run_name='__main__', alter_sys=True)")
#: Seconds from the signal to the exit.  Before: 7-10 s to the process group (the workers saved checkpoints),
#: up to the trainings' whole length to the parent alone (it waited for them); after, about a second idle.
STUDY_CTRL_C_LATENCY = 5.0


@pytest.mark.slow
@pytest.mark.usefixtures("warm_kernel_cache")
@pytest.mark.parametrize(("target", "after"), [("group", 1.0), ("parent", 6.0)],
                         ids=["group-workers-starting", "parent-workers-training"])
def test_ctrl_c_ends_a_study_at_once_and_it_can_be_resumed(target, after, tmp_path):
    """SIGINT while the study's workers start (importing torch) or train: the study exits 130 with one line
    and no traceback from any process, within seconds, its workers gone; the seeds are not recorded as
    trained, and the directory is taken up again by the same command."""
    import agents.study as study

    out = tmp_path / "study"
    argv = ["--out", str(out), "--task", "JamDragStroke-v0", "--seeds", "2", "--workers", "2", "--timesteps",
            "1000000", "--episodes", "2", "--tune-episodes", "1", "--oracle-horizon", "0",
            "--env-kwarg", "history_length=8", "--env-kwarg", 'params={"H": 40}']
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    code, latency, output, children = interrupt_session([sys.executable, "-c", STUDY, *argv], target,
                                                        b"seeds already trained; training 2", after, env,
                                                        with_stdout=True)
    print(f"agents.study, SIGINT to the {target} {after} s into training: exit {code} after {latency:.2f} s")
    assert code == 130, output[-3000:]
    assert "Traceback" not in output and "KeyboardInterrupt" not in output, output[-3000:]
    assert output.rstrip().endswith("python -m agents.study: interrupted"), output[-3000:]
    assert latency < STUDY_CTRL_C_LATENCY, output[-3000:]
    # The workers ended with the study; multiprocessing's resource tracker (a child of spawn) ends on its own
    # when it reads the study's end, a moment later.
    deadline = time.monotonic() + 10.0
    while [pid for pid in children if running(pid)] and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not [pid for pid in children if running(pid)]
    for seed in (0, 1):
        assert not study._finished(out / f"ppo_stiffness_seed{seed}", 1_000_000)
    settings = json.loads((out / "settings.json").read_text())
    study.check_study_dir(out, settings)  # the same settings resume this directory
