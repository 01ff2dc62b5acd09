"""docs/usage.md: every Python block marked ``<!-- test -->`` runs as written, in a fresh interpreter.

Blocks for libraries the dev environment lacks are marked ``<!-- untested: ... -->``; for those,
the part jam_env provides is checked here directly.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "usage.md"
#: ``test``: run here; ``check-dist: name``: run by tests/test_dist.py in fresh venvs (the install from a
#: clone or the wheel, RL-Zoo from the wheel); ``untested: why``: needs a library that no test environment has.
BLOCK = re.compile(r"(?:<!-- (test|check-dist: [\w-]+|untested: [^>]*) -->\n)?```(\w+)\n(.*?)```", re.S)


def blocks() -> list[tuple[str | None, str, str]]:
    return [m.groups() for m in BLOCK.finditer(DOC.read_text())]


TESTED = [code for marker, lang, code in blocks() if marker == "test"]


def run_python(code: str, timeout: float = 300, env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=timeout, cwd=ROOT,
                          env=None if env is None else {**os.environ, **env})


def test_every_snippet_is_marked():
    found = blocks()
    assert len(TESTED) >= 5
    for marker, lang, code in found:
        assert marker is not None, f"unmarked {lang} block in docs/usage.md:\n{code}"


@pytest.mark.parametrize("code", TESTED, ids=[f"block{i}" for i in range(len(TESTED))])
def test_tested_snippet_runs(code, tmp_path):
    # The snippets use SB3 as a user would, whose learn() would leave a <tempdir>/SB3-<date-time> directory.
    run = run_python(code, env={"SB3_LOGDIR": str(tmp_path / "sb3")})
    assert run.returncode == 0, run.stderr


def test_module_qualified_id_registers_in_a_fresh_process():
    """What RLlib's env runners rely on: no ``import jam_env`` beforehand."""
    run = run_python("import sys, gymnasium as gym\n"
                     "env = gym.make('jam_env:JamDrag-v0'); env.reset(seed=0)\n"
                     "vec = gym.make_vec('jam_env:JamDrag-v0', num_envs=2); vec.reset(seed=0)\n"
                     "assert 'jam_env' in sys.modules\n")
    assert run.returncode == 0, run.stderr


def test_zoo_hyperparams_build_a_ppo_model():
    """The packaged RL-Zoo hyperparameters: a block for every task, and they build an SB3 PPO model."""
    pytest.importorskip("stable_baselines3")
    run = run_python("""
import torch
from stable_baselines3 import PPO
import jam_env
from jam_env.hyperparams import ppo
from jam_env.task.sb3 import JamDragSB3VecEnv

torch.set_num_threads(1)
assert set(jam_env.TASK_IDS) <= set(ppo.hyperparams)
hp = dict(ppo.hyperparams["JamDrag-v0"])
# What RL-Zoo accepts: normalize a bool or a "dict(...)" string, policy_kwargs a mapping or such a string.
assert isinstance(hp["normalize"], (bool, str, dict))
for key in ("n_envs", "n_timesteps", "normalize", "env_kwargs"):
    hp.pop(key)
if isinstance(hp["policy_kwargs"], str):
    hp["policy_kwargs"] = eval(hp["policy_kwargs"])
PPO(env=JamDragSB3VecEnv(2, seed=0, **jam_env.TASK_IDS["JamDrag-v0"]), device="cpu", **hp)
""")
    assert run.returncode == 0, run.stderr


def test_zoo_modules_hold_every_task_and_the_files_values():
    """``jam_env.hyperparams.<algo>.hyperparams`` is the file, with the ``JamDrag-v0`` block for tasks it lacks."""
    pytest.importorskip("yaml")
    import importlib

    import yaml

    import jam_env
    from jam_env import hyperparams

    for algo in hyperparams.ALGOS:
        data = yaml.safe_load(hyperparams.path(algo).read_text())
        zoo = importlib.import_module(f"jam_env.hyperparams.{algo}").hyperparams
        assert set(zoo) == set(data) | set(jam_env.TASK_IDS), algo
        for env_id, block in zoo.items():
            assert block == data.get(env_id, data["JamDrag-v0"]), (algo, env_id)
        assert zoo["JamDrag-v0"] is not zoo["JamDragStroke-v0"]  # RL-Zoo edits the block it uses
    with pytest.raises(ValueError, match="no hyperparameters for 'dqn'"):
        hyperparams.path("dqn")


def test_the_torchrl_block_runs_saved_as_a_script(tmp_path):
    """TorchRL's ``GymEnv(..., num_envs=2)`` starts worker processes that import the main script again
    (``spawn``): saved as a file and run, the block works only behind its ``__main__`` guard."""
    pytest.importorskip("torchrl")
    (code,) = [code for code in TESTED if "GymEnv(" in code]
    script = tmp_path / "torchrl_example.py"
    script.write_text(code)
    run = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=600, cwd=tmp_path)
    assert run.returncode == 0, run.stderr[-3000:]
