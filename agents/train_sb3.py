"""Train any stable-baselines3 algorithm on a registered JamDrag task, and evaluate it on held-out seeds.

Hyperparameters come from ``agents/hyperparams/<algo>.yml`` (rl-baselines3-zoo layout: one
block per env id; a task without its own block uses the ``JamDrag-v0`` block) and are
validated before any work: an unknown key or a value of the wrong type raises
``HyperparamError`` naming the file, the env id and the key.

PPO is trained by ``agents.train_ppo.train`` (its ``ppo.yml``); A2C, SAC and TD3 by
``train_sb3`` here, on the same native vector env through the SB3 adapter, with the
same ``VecNormalize`` handling.  Both write ``model.zip`` (and ``vecnormalize.pkl``).
"""

from __future__ import annotations

import inspect
import json
import time
from pathlib import Path
from typing import Any

import numpy as np
import yaml

import jam_env

from .baselines import EVAL_SEED, Controller, run_episodes

HYPERPARAMS_DIR = Path(__file__).with_name("hyperparams")
DEFAULT_ENV_ID = "JamDrag-v0"
CONTROL = "stiffness"
#: Algorithm name -> (module, class).  ``tqc`` needs sb3-contrib.
ALGOS = {"ppo": ("stable_baselines3", "PPO"), "a2c": ("stable_baselines3", "A2C"),
         "sac": ("stable_baselines3", "SAC"), "td3": ("stable_baselines3", "TD3"),
         "tqc": ("sb3_contrib", "TQC")}
OFF_POLICY = ("sac", "td3", "tqc")
#: Keys of the zoo layout that are not constructor arguments, with the types they accept.
ZOO_KEYS: dict[str, tuple[type, ...]] = {
    "n_envs": (int,), "n_timesteps": (int, float), "policy": (str,), "normalize": (bool, dict),
    "env_kwargs": (dict,), "policy_kwargs": (dict,), "noise_type": (str,), "noise_std": (int, float),
}
#: Constructor arguments whose default does not tell their type.
EXTRA_TYPES: dict[str, tuple[type, ...]] = {
    "train_freq": (int, list, tuple), "ent_coef": (int, float, str), "target_entropy": (int, float, str),
    "learning_rate": (int, float), "clip_range": (int, float), "clip_range_vf": (int, float, type(None)),
    "target_kl": (int, float, type(None)), "top_quantiles_to_drop_per_net": (int,),
}
#: Constructor arguments the trainer sets itself.
RESERVED = ("self", "env", "policy", "seed", "device", "verbose", "tensorboard_log", "_init_setup_model",
            "action_noise", "replay_buffer_class", "rollout_buffer_class")


class HyperparamError(ValueError):
    """A hyperparameter file that cannot be used: unknown key, wrong type, missing env id."""


def algo_class(algo: str):
    if algo not in ALGOS:
        raise ValueError(f"unknown algorithm {algo!r}; choose from {', '.join(ALGOS)}")
    module, name = ALGOS[algo]
    try:
        mod = __import__(module, fromlist=[name])
    except ImportError as err:
        raise ImportError(f"algorithm {algo!r} needs {module}: pip install 'jam_env[ray]'") from err
    return getattr(mod, name)


def _allowed(algo: str) -> dict[str, tuple[type, ...]]:
    """Key -> accepted types for ``algo``: the zoo keys plus the class's constructor arguments."""
    allowed = dict(ZOO_KEYS)
    for name, param in inspect.signature(algo_class(algo).__init__).parameters.items():
        if name in RESERVED or param.kind in (param.VAR_KEYWORD, param.VAR_POSITIONAL):
            continue
        if name in EXTRA_TYPES:
            allowed[name] = EXTRA_TYPES[name]
        elif isinstance(param.default, bool):
            allowed[name] = (bool,)
        elif isinstance(param.default, float):
            allowed[name] = (int, float)
        elif isinstance(param.default, int):
            allowed[name] = (int,)
        elif isinstance(param.default, str):
            allowed[name] = (str,)
        else:  # None or a callable default: any YAML value (the constructor checks it)
            allowed[name] = (object,)
    if algo not in OFF_POLICY:
        allowed.pop("noise_type"), allowed.pop("noise_std")
    return allowed


def hyperparams_path(algo: str, directory: str | Path = HYPERPARAMS_DIR) -> Path:
    return Path(directory) / f"{algo}.yml"


def load_hyperparams(algo: str, env_id: str, directory: str | Path = HYPERPARAMS_DIR) -> dict[str, Any]:
    """The validated block of ``env_id`` (or of ``JamDrag-v0``) in ``<directory>/<algo>.yml``.

    Values are native YAML, as in ``ppo.yml``: mappings for ``policy_kwargs``, ``env_kwargs`` and
    ``normalize`` (or ``true``/``false``, meaning both ``norm_obs`` and ``norm_reward``)."""
    path = hyperparams_path(algo, directory)
    allowed = _allowed(algo)
    try:
        data = yaml.safe_load(path.read_text())
    except OSError as err:
        raise HyperparamError(f"{path}: cannot read the hyperparameters of {algo!r}: {err}") from None
    except yaml.YAMLError as err:
        raise HyperparamError(f"{path}: not valid YAML: {err}") from None
    if not isinstance(data, dict):
        raise HyperparamError(f"{path}: expected a mapping of env ids to hyperparameters")
    key = env_id if env_id in data else DEFAULT_ENV_ID
    if key not in data:
        raise HyperparamError(f"{path}: no entry for {env_id!r} (nor {DEFAULT_ENV_ID!r})")
    block = data[key]
    if not isinstance(block, dict):
        raise HyperparamError(f"{path}: env id {key!r}: expected a mapping of hyperparameters")
    hp: dict[str, Any] = {}
    for name, value in block.items():
        if name not in allowed:
            raise HyperparamError(f"{path}: env id {key!r}: unknown key {name!r} for {algo.upper()}")
        types = allowed[name]
        bad_bool = isinstance(value, bool) and bool not in types and object not in types
        if bad_bool or not isinstance(value, types):
            want = " or ".join(t.__name__ for t in types)
            raise HyperparamError(f"{path}: env id {key!r}: key {name!r} must be {want}; "
                                  f"got {type(value).__name__} {value!r}")
        hp[name] = value
    if isinstance(hp.get("normalize"), bool):
        hp["normalize"] = {"norm_obs": True, "norm_reward": True} if hp["normalize"] else None
    for name in ("n_envs", "n_timesteps"):
        if name in hp and not hp[name] >= 1:
            raise HyperparamError(f"{path}: env id {key!r}: key {name!r} must be at least 1; got {hp[name]!r}")
    if "env_kwargs" in hp:
        from .baselines import task_config

        try:
            task_config({**jam_env.TASK_IDS.get(env_id, {}), **hp["env_kwargs"]})
        except (TypeError, ValueError) as err:
            raise HyperparamError(f"{path}: env id {key!r}: key 'env_kwargs': {err}") from None
    return hp


def task_kwargs(task: str, hp: dict[str, Any] | None = None, extra: dict[str, Any] | None = None) -> dict[str, Any]:
    """The env keyword arguments of a registered task id, with the hyperparameters' and ``extra`` on top."""
    if task not in jam_env.TASK_IDS:
        raise ValueError(f"unknown task {task!r}; choose from {', '.join(jam_env.TASK_IDS)}")
    return {**jam_env.TASK_IDS[task], **((hp or {}).get("env_kwargs") or {}), **(extra or {}), "control": CONTROL}


def _curve_callback(curve: list[list[float]]):
    from stable_baselines3.common.callbacks import BaseCallback

    class Curve(BaseCallback):
        def _on_step(self) -> bool:
            for info in self.locals.get("infos", []):
                ep = info.get("episode")
                if ep is not None:
                    curve.append([int(self.num_timesteps), float(ep["r"])])
            return True

    return Curve()


def train_sb3(algo: str, *, task: str, out: str | Path, timesteps: int, seed: int,
              hyperparams_dir: str | Path = HYPERPARAMS_DIR, env_kwargs: dict[str, Any] | None = None,
              ) -> dict[str, Any]:
    """Train ``algo`` on ``task`` for ``timesteps`` env steps into ``out``; returns the summary and curve."""
    import torch

    torch.set_num_threads(1)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    hp = load_hyperparams(algo, task, hyperparams_dir)
    kwargs = task_kwargs(task, hp, env_kwargs)
    if algo == "ppo":
        from .train_ppo import train

        kwargs.pop("control")
        t0 = time.perf_counter()
        extra = {}
        if Path(hyperparams_dir).resolve() != HYPERPARAMS_DIR.resolve():
            extra["hyperparams"] = hyperparams_path("ppo", hyperparams_dir)
        summary = train(out=out, timesteps=timesteps, seed=seed, control=CONTROL, env_kwargs=kwargs, resume=False,
                        progress=False, **extra)
        wall = time.perf_counter() - t0
        curve = []
        state = out / "checkpoint" / "state.json"
        if state.is_file():  # train_ppo keeps its learning curve in the checkpoint state
            curve = json.loads(state.read_text()).get("curve", [])
        return {"num_timesteps": int(summary["num_timesteps"]), "wall_seconds": wall,
                "steps_per_second": summary["num_timesteps"] / max(wall, 1e-9), "curve": curve}
    from stable_baselines3.common.noise import NormalActionNoise

    from .train_ppo import make_vec_env, quiet_logger

    cls = algo_class(algo)
    n_envs = int(hp.pop("n_envs", 4))
    hp.pop("n_timesteps", None)
    hp.pop("env_kwargs", None)
    normalize = hp.pop("normalize", None)
    if isinstance(normalize, bool):
        normalize = {"norm_obs": True, "norm_reward": True} if normalize else None
    policy = hp.pop("policy", "MlpPolicy")
    noise_type, noise_std = hp.pop("noise_type", None), float(hp.pop("noise_std", 0.1))
    if isinstance(hp.get("train_freq"), list):
        hp["train_freq"] = tuple(hp["train_freq"])
    venv, _ = make_vec_env(n_envs, seed, kwargs, normalize, float(hp.get("gamma", 0.99)))
    if noise_type is not None:
        if noise_type != "normal":
            raise HyperparamError(f"{hyperparams_path(algo, hyperparams_dir)}: env id {task!r}: key 'noise_type' "
                                  f"must be 'normal'; got {noise_type!r}")
        dim = venv.action_space.shape[0]
        hp["action_noise"] = NormalActionNoise(np.zeros(dim), noise_std * np.ones(dim))
    model = cls(policy, venv, seed=seed, device="cpu", verbose=0, **hp)
    quiet_logger(model)
    curve: list[list[float]] = []
    t0 = time.perf_counter()
    model.learn(int(timesteps), callback=_curve_callback(curve))
    wall = time.perf_counter() - t0
    model.save(out / "model.zip")
    if hasattr(venv, "obs_rms"):
        venv.save(str(out / "vecnormalize.pkl"))
    venv.close()
    return {"num_timesteps": int(model.num_timesteps), "wall_seconds": wall,
            "steps_per_second": model.num_timesteps / max(wall, 1e-9), "curve": curve}


class SB3Controller(Controller):
    """A saved SB3 model of any algorithm (``DIR/model.zip``, ``DIR/vecnormalize.pkl``), deterministic actions."""

    def __init__(self, algo: str, model_dir: str | Path) -> None:
        import pickle

        model_dir = Path(model_dir)
        self.name = algo.upper()
        self.model = algo_class(algo).load(model_dir / "model.zip", device="cpu")
        self.normaliser = None
        norm = model_dir / "vecnormalize.pkl"
        if norm.exists():
            with open(norm, "rb") as fh:
                self.normaliser = pickle.load(fh)
            self.normaliser.training = False

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        if self.normaliser is not None:
            obs = self.normaliser.normalize_obs(obs)
        actions, _ = self.model.predict(obs, deterministic=True)
        return np.asarray(actions, dtype=np.float64)


def evaluate_model(algo: str, model_dir: str | Path, task: str, n_episodes: int, seed: int = EVAL_SEED,
                   env_kwargs: dict[str, Any] | None = None) -> np.ndarray:
    """Held-out episode returns of a saved model on ``task`` (episodes ``seed + i``)."""
    kwargs = task_kwargs(task, None, env_kwargs)
    stats = run_episodes(SB3Controller(algo, model_dir), n_episodes=n_episodes, seed=seed,
                         num_envs=min(16, n_episodes), **kwargs)
    return np.asarray(stats.returns, dtype=np.float64)
