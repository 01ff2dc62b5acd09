"""The tuned hyperparameters, installed with the package: ``<algo>.yml`` in the rl-baselines3-zoo layout.

Each file maps env ids to one block of hyperparameters (native YAML values: mappings for
``policy_kwargs``, ``normalize`` and ``env_kwargs``); a registered task without its own block uses
``JamDrag-v0``'s.  RL-Zoo reads them through the modules next to this one, one per algorithm
(``jam_env.hyperparams.ppo`` and so on), each holding the ``hyperparams`` dict that RL-Zoo's
``--conf-file`` takes from a Python module, with a block for every registered task::

    python -m rl_zoo3.train --algo ppo --env JamDrag-v0 --gym-packages jam_env \\
        --conf-file jam_env.hyperparams.ppo

The checks of every key and value are the agents' loader (``agents/zoo.py`` in the repository).
Reading the files needs pyyaml (the ``train`` extra; RL-Zoo brings it too).
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

#: The folder of the ``<algo>.yml`` files.
HYPERPARAMS_DIR = Path(__file__).resolve().parent
#: The algorithms with a file here (``tqc`` is sb3-contrib's).
ALGOS = ("ppo", "a2c", "sac", "td3", "tqc")
#: The env id whose block a task without its own block uses.
DEFAULT_ENV_ID = "JamDrag-v0"


def path(algo: str) -> Path:
    """The file of ``algo``; ``ValueError`` for an algorithm without one."""
    if algo not in ALGOS:
        raise ValueError(f"no hyperparameters for {algo!r}; there are files for {', '.join(ALGOS)}")
    return HYPERPARAMS_DIR / f"{algo}.yml"


def zoo_hyperparams(algo: str) -> dict[str, dict[str, Any]]:
    """``algo``'s file as RL-Zoo takes it: ``{env id: block}`` with a block for every registered task."""
    from .._extras import require

    require("train", "jam_env.hyperparams", ("yaml",))
    import yaml

    from .. import TASK_IDS

    data = yaml.safe_load(path(algo).read_text())
    if not isinstance(data, dict) or not isinstance(data.get(DEFAULT_ENV_ID), dict):
        raise ValueError(f"{path(algo)}: expected a mapping of env ids to hyperparameters with {DEFAULT_ENV_ID!r}")
    # Fresh copies (YAML aliases share one mapping, and RL-Zoo edits the block it trains with).
    return {env_id: copy.deepcopy(data.get(env_id, data[DEFAULT_ENV_ID])) for env_id in {**data, **TASK_IDS}}
