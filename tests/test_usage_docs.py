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
BLOCK = re.compile(r"(?:<!-- (test|untested: [^>]*) -->\n)?```(\w+)\n(.*?)```", re.S)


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
    """The shipped RL-Zoo YAML parses and its hyperparameters are valid for SB3's PPO on JamDrag-v0."""
    pytest.importorskip("stable_baselines3")
    run = run_python("""
import yaml
import torch
from stable_baselines3 import PPO
from jam_env.task.sb3 import JamDragSB3VecEnv

torch.set_num_threads(1)
hp = yaml.safe_load(open("agents/hyperparams/ppo.yml"))["JamDrag-v0"]
# What RL-Zoo accepts: normalize a bool or a "dict(...)" string, policy_kwargs a mapping or such a string.
assert isinstance(hp["normalize"], (bool, str))
for key in ("n_envs", "n_timesteps", "normalize", "env_kwargs"):
    hp.pop(key)
if isinstance(hp["policy_kwargs"], str):
    hp["policy_kwargs"] = eval(hp["policy_kwargs"])
PPO(env=JamDragSB3VecEnv(2, seed=0), device="cpu", **hp)
""")
    assert run.returncode == 0, run.stderr
