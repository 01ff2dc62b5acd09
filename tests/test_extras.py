"""The environment needs only the core dependencies; features that need an extra say which.

A fresh interpreter blocks the optional modules (as if they were not installed)
and uses everything a plain env user would.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

OPTIONAL = ("scipy", "matplotlib", "powerlaw", "tqdm", "torch", "stable_baselines3", "yaml", "pandas", "pygame")

SCRIPT = """
import sys
for name in {optional!r}:
    sys.modules[name] = None  # import raises ImportError, find_spec returns None

import gymnasium as gym
import numpy as np
import jam_env

env = gym.make("JamDrag-v0", render_mode="rgb_array")
obs, info = env.reset(seed=0)
obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
assert env.render().shape[-1] == 3
envs = gym.make_vec("JamDrag-v0", num_envs=2)
envs.reset(seed=0)
envs.step(envs.action_space.sample())
sync = gym.make_vec("JamDrag-v0", num_envs=2, vectorization_mode="sync",
                    wrappers=[gym.wrappers.RecordEpisodeStatistics])
sync.reset(seed=0)
sync.step(sync.action_space.sample())
run = jam_env.simulate(jam_env.DragParams(d=1, H=20), 2000, seed=1)
jam_env.Simulator(jam_env.DragParams(d=1, H=20), seed=1).advance(100, K=1.0, v=1.0)

def message(fn):
    try:
        fn()
    except (ImportError, gym.error.DependencyNotInstalled) as err:
        return str(err)
    raise AssertionError(f"{{fn}} did not fail")

import importlib
print("reproduce:", message(lambda: importlib.import_module("jam_env.paper.reproduce")))
print("analysis:", message(lambda: importlib.import_module("jam_env.paper.analysis")))
print("sb3:", message(lambda: importlib.import_module("jam_env.task.sb3")))
print("human:", message(lambda: jam_env.JamDragEnv(render_mode="human")))
# Only the modes this install serves are advertised, so Gymnasium's standard checker passes
# (it makes the env in every advertised mode); warnings are errors here.
import warnings
from gymnasium.utils.env_checker import check_env
assert jam_env.JamDragEnv.metadata["render_modes"] == ["rgb_array", "ansi"]
with warnings.catch_warnings():
    warnings.simplefilter("error")
    for task in jam_env.TASK_IDS:
        check_env(gym.make(task).unwrapped)
# gym.make falls back to Gymnasium's HumanRendering over rgb_array for a mode the env does not list.
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    human = gym.make("JamDrag-v0", render_mode="human")
assert type(human).__name__ == "HumanRendering" and human.unwrapped.render_mode == "rgb_array"
assert any("HumanRendering" in str(w.message) for w in caught)
print("human via gym.make:", message(lambda: human.reset(seed=0)))  # that wrapper's window needs pygame
print("checked: check_env")
for name in {optional!r}:
    assert sys.modules[name] is None, name
print("OK")
"""


def test_env_runs_with_optional_dependencies_blocked():
    run = subprocess.run([sys.executable, "-c", SCRIPT.format(optional=OPTIONAL)], capture_output=True, text=True,
                         timeout=600, cwd=ROOT)
    assert run.returncode == 0, run.stderr
    lines = dict(line.split(": ", 1) for line in run.stdout.splitlines() if ": " in line)
    assert run.stdout.rstrip().endswith("OK")
    assert lines["reproduce"].startswith(
        "jam_env.paper.reproduce needs the 'paper' extra: pip install '.[paper]' in a clone of jam_env")
    assert "jam_env.paper.analysis needs the 'paper' extra" in lines["analysis"]
    assert "jam_env.task.sb3 needs the 'train' extra: pip install '.[train]' in a clone of jam_env" in lines["sb3"]
    assert ("render_mode='human' needs the 'render' extra: pip install '.[render]' in a clone of jam_env"
            in lines["human"])
    assert lines["checked"] == "check_env"
    assert "pygame is not installed" in lines["human via gym.make"]


def test_check_env_passes_in_every_advertised_render_mode():
    """With matplotlib installed, ``human`` is advertised too, and the checker makes the env in it."""
    pytest.importorskip("matplotlib")
    import warnings

    import gymnasium as gym
    from gymnasium.utils.env_checker import check_env

    import jam_env

    assert jam_env.JamDragEnv.metadata["render_modes"] == ["human", "rgb_array", "ansi"]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(gym.make("JamDrag-v0").unwrapped)


def test_cli_names_the_missing_extra(tmp_path):
    script = ("import sys\nsys.modules['matplotlib'] = sys.modules['scipy'] = None\n"
              "from jam_env.cli import main\nsys.exit(main(sys.argv[1:]))")
    for argv in (["demo", "--out", str(tmp_path)], ["reproduce", "--quick", "--out", str(tmp_path)]):
        run = subprocess.run([sys.executable, "-c", script, *argv], capture_output=True, text=True, timeout=120,
                             cwd=ROOT)
        assert run.returncode == 1, run.stderr
        hint = "pip install '.[paper]' in a clone of jam_env"
        assert f"error: python -m jam_env {argv[0]} needs the 'paper' extra: {hint}" in run.stderr
        assert "Traceback" not in run.stderr
