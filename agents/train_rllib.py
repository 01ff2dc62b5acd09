"""Train RLlib's PPO on ``JamDrag-v0`` with env runners in Ray worker processes, save a checkpoint,
load its policy back, and compare the sampling throughput with stable-baselines3's in the same run.

The env is given to RLlib as ``"jam_env:JamDrag-v0"``: every env runner's ``gym.make_vec`` imports
``jam_env`` (which registers the task) by itself, so workers need no set-up step, only ``jam_env``
installed.  ``--address HOST:PORT`` runs on an existing cluster, else a local Ray is started on
loopback with ``--env-runners + 1`` CPUs.

Throughput, in env steps per second: *sampling* is what the trained policy's rollouts deliver
(RLlib: all env runners sampling ``--batch`` steps in parallel after training, timed around the
call; SB3: its ``collect_rollouts`` phases after the first, timed by a callback), both including
the policy's forward passes; *training* is env steps per wall second of whole iterations
(sampling plus updates), leaving out RLlib's first iteration (start-up of the env runners).
SB3 runs PPO in this process with ``agents/hyperparams/ppo.yml`` for the same number of env
steps (at least three rollouts).

    python -m agents.train_rllib --out runs/rllib --iterations 5
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .cli import check_out_dir, check_positive, check_seed, tool_main, write_json_atomic

ENV = "jam_env:JamDrag-v0"
MODULE_PATH = ("learner_group", "learner", "rl_module", "default_policy")


def build_config(env_runners: int, envs_per_runner: int, batch: int, minibatch: int, epochs: int, seed: int):
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig

    return (PPOConfig()
            .environment(ENV)
            .env_runners(num_env_runners=env_runners, num_envs_per_env_runner=envs_per_runner,
                         num_cpus_per_env_runner=1)
            .learners(num_learners=0)
            .training(train_batch_size_per_learner=batch, minibatch_size=minibatch, num_epochs=epochs, gamma=0.98,
                      lambda_=0.95, lr=3e-4)
            .rl_module(model_config=DefaultModelConfig(fcnet_hiddens=[64, 64]))
            .debugging(seed=seed, log_level="ERROR"))


def _get(d: dict[str, Any], *keys: str, default: Any = None) -> Any:
    for k in keys:
        if not isinstance(d, dict) or k not in d:
            return default
        d = d[k]
    return d


def train_rllib(*, out: str | Path, iterations: int = 3, env_runners: int = 2, envs_per_runner: int = 4,
                batch: int = 4000, minibatch: int = 500, epochs: int = 5, seed: int = 0,
                address: str | None = None, log=print) -> dict[str, Any]:
    """Train, checkpoint to ``out/checkpoint``, and return per-iteration throughput and returns."""
    from jam_env._ray import connect, import_ray

    ray = import_ray()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    own = connect(address, num_cpus=env_runners + 1)
    try:
        algo = build_config(env_runners, envs_per_runner, batch, minibatch, epochs, seed).build_algo()
        iters = []
        for i in range(iterations):
            t0 = time.perf_counter()
            result = algo.train()
            wall = time.perf_counter() - t0
            steps = int(_get(result, "env_runners", "num_env_steps_sampled", default=0))
            ret = _get(result, "env_runners", "episode_return_mean")
            iters.append({"iteration": i + 1, "env_steps": steps, "wall_seconds": wall,
                          "episode_return_mean": None if ret is None or not np.isfinite(ret) else float(ret)})
            log(f"RLlib iteration {i + 1}: {steps} env steps in {wall:.1f} s, "
                f"episode return {iters[-1]['episode_return_mean']}")
        ckpt = Path(algo.save_to_path(str((out / "checkpoint").resolve())))
        per_runner = -(-batch // env_runners)
        t0 = time.perf_counter()
        counts = algo.env_runner_group.foreach_env_runner(
            lambda runner: sum(len(e) for e in runner.sample(num_timesteps=per_runner)), local_env_runner=False)
        sampling = {"env_steps": int(sum(counts)), "seconds": time.perf_counter() - t0}
        algo.stop()
    finally:
        if own:
            ray.shutdown()
    # Steady state: the first iteration also builds and compiles on every env runner.
    steady = iters[1:] or iters
    steps = sum(it["env_steps"] for it in steady)
    summary = {"env": ENV, "iterations": iters, "checkpoint": str(ckpt), "env_runners": env_runners,
               "envs_per_runner": envs_per_runner, "train_batch": batch,
               "sampling": sampling,
               "sampling_steps_per_second": sampling["env_steps"] / max(sampling["seconds"], 1e-9),
               "training_steps_per_second": steps / max(sum(it["wall_seconds"] for it in steady), 1e-9),
               "total_env_steps": sum(it["env_steps"] for it in iters)}
    return summary


def load_policy(checkpoint: str | Path):
    """The trained RLModule from an RLlib algorithm checkpoint."""
    from ray.rllib.core.rl_module.rl_module import RLModule

    return RLModule.from_checkpoint(str(Path(checkpoint).joinpath(*MODULE_PATH)))


def greedy_return(checkpoint: str | Path, steps: int = 200, seed: int = 0) -> float:
    """Return of ``steps`` decisions of one ``JamDrag-v0`` episode under the checkpoint's mean action."""
    import gymnasium as gym
    import torch

    module = load_policy(checkpoint)
    env = gym.make(ENV)
    obs, _ = env.reset(seed=seed)
    total = 0.0
    for _ in range(steps):
        with torch.no_grad():
            out = module.forward_inference({"obs": torch.as_tensor(obs, dtype=torch.float32)[None]})
        mean = out["action_dist_inputs"][0, : env.action_space.shape[0]].numpy()
        obs, reward, terminated, truncated, _ = env.step(np.clip(mean, -1.0, 1.0))
        total += float(reward)
        if terminated or truncated:
            break
    env.close()
    return total


def sb3_throughput(env_steps: int, seed: int = 0) -> dict[str, float]:
    """SB3 PPO (``ppo.yml``) for ``env_steps`` in this process: sampling and training env steps/s."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback

    from .envs import make_vec_env
    from .zoo import load_hyperparams

    torch.set_num_threads(1)
    hp = load_hyperparams("ppo", "JamDrag-v0")
    n_envs = int(hp.pop("n_envs", 16))
    for key in ("n_timesteps", "env_kwargs"):
        hp.pop(key, None)
    normalize, policy = hp.pop("normalize", None), hp.pop("policy", "MlpPolicy")
    venv, _ = make_vec_env(n_envs, seed, {"control": "stiffness", "parallel": False}, normalize, hp["gamma"])
    model = PPO(policy, venv, seed=seed, device="cpu", **hp)
    env_steps = max(env_steps, 3 * n_envs * model.n_steps)  # at least two timed rollouts
    rollout = {"seconds": 0.0, "start": 0.0, "steps": 0, "n": 0}

    class Timer(BaseCallback):
        def _on_rollout_start(self) -> None:
            rollout["start"], rollout["n0"] = time.perf_counter(), self.num_timesteps

        def _on_rollout_end(self) -> None:
            rollout["n"] += 1
            if rollout["n"] > 1:  # as for RLlib, leave out the first (warm-up) rollout
                rollout["seconds"] += time.perf_counter() - rollout["start"]
                rollout["steps"] += self.num_timesteps - rollout["n0"]

        def _on_step(self) -> bool:
            return True

    t0 = time.perf_counter()
    model.learn(env_steps, callback=Timer())
    wall = time.perf_counter() - t0
    venv.close()
    return {"env_steps": int(model.num_timesteps), "n_envs": n_envs, "wall_seconds": wall,
            "sampling_steps_per_second": rollout["steps"] / max(rollout["seconds"], 1e-9),
            "training_steps_per_second": model.num_timesteps / max(wall, 1e-9)}


@tool_main("python -m agents.train_rllib")
def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m agents.train_rllib", description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="runs/rllib", help="output directory (checkpoint/, rllib.json)")
    parser.add_argument("--iterations", type=int, default=5, help="RLlib training iterations")
    parser.add_argument("--env-runners", type=int, default=2, help="env runner worker processes (1 CPU each)")
    parser.add_argument("--envs-per-runner", type=int, default=4)
    parser.add_argument("--batch", type=int, default=4000, help="env steps per iteration")
    parser.add_argument("--minibatch", type=int, default=500)
    parser.add_argument("--epochs", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--address", default=None, metavar="HOST:PORT", help="run on this Ray cluster")
    parser.add_argument("--no-sb3", action="store_true", help="skip the SB3 throughput comparison")
    args = parser.parse_args(argv)
    check_positive(parser, args, ("iterations", "env_runners", "envs_per_runner", "batch", "minibatch", "epochs"))
    check_seed(parser, args)
    if args.minibatch > args.batch:
        parser.error(f"--minibatch {args.minibatch} is larger than --batch {args.batch}")
    out = check_out_dir(parser, args.out)
    log = lambda m: print(m, file=sys.stderr, flush=True)  # noqa: E731
    # Errors found on the way (Ray, the extras) are one line: tool_main.
    if args.address is not None:
        from jam_env._ray import probe

        probe(args.address)
    doc = train_rllib(out=out, iterations=args.iterations, env_runners=args.env_runners,
                      envs_per_runner=args.envs_per_runner, batch=args.batch, minibatch=args.minibatch,
                      epochs=args.epochs, seed=args.seed, address=args.address, log=log)
    doc["greedy_return_200"] = greedy_return(doc["checkpoint"])
    print(f"checkpoint: {doc['checkpoint']} (loads back; 200 greedy decisions return {doc['greedy_return_200']:.1f})")
    if not args.no_sb3:
        sb3 = sb3_throughput(doc["total_env_steps"], args.seed)
        doc["sb3"] = sb3
        doc["ratio_sampling"] = doc["sampling_steps_per_second"] / sb3["sampling_steps_per_second"]
        doc["ratio_training"] = doc["training_steps_per_second"] / sb3["training_steps_per_second"]
        print(f"sampling env steps/s: RLlib {doc['sampling_steps_per_second']:.0f} ({args.env_runners} env runners x "
              f"{args.envs_per_runner} envs) vs SB3 {sb3['sampling_steps_per_second']:.0f} (1 process, "
              f"{sb3['n_envs']} envs): ratio {doc['ratio_sampling']:.2f}")
        print(f"training env steps/s: RLlib {doc['training_steps_per_second']:.0f} vs SB3 "
              f"{sb3['training_steps_per_second']:.0f}: ratio {doc['ratio_training']:.2f}")
    write_json_atomic(out / "rllib.json", doc, indent=2)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
