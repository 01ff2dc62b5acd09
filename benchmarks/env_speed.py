"""Environment throughput, as ratios against baselines measured in the same run.

1. Single env: ``gym.make("JamDrag-v0")`` (default scene, all default wrappers)
   against ``gym.make("CartPole-v1")``, steps per second.
2. Vector env: the native ``JamDragVectorEnv`` with 256 sub-envs against
   ``SyncVectorEnv`` of 256 ``JamDragEnv``s, env steps per second.

Each is measured with the neutral action (a = 0, K = 10) and with uniformly
random actions (what exploration does; high K means many sawtooth cycles per
decision, so more physics per step).

    python benchmarks/env_speed.py [--steps 20000] [--num-envs 256]
"""

from __future__ import annotations

import argparse
import time

import gymnasium as gym
import numpy as np

import jam_env


def single_rate(env_id, n_steps, policy):
    env = gym.make(env_id)
    env.reset(seed=0)
    actions = policy(env, n_steps)
    start = time.perf_counter()
    for i in range(n_steps):
        _, _, terminated, truncated, _ = env.step(actions[i])
        if terminated or truncated:
            env.reset()
    return n_steps / (time.perf_counter() - start)


def vector_rate(venv, n_steps, policy):
    venv.reset(seed=0)
    actions = policy(venv, n_steps)
    start = time.perf_counter()
    for i in range(n_steps):
        venv.step(actions[i])
    return n_steps * venv.num_envs / (time.perf_counter() - start)


def neutral(env, n):
    space = env.action_space
    if isinstance(space, gym.spaces.Discrete):
        return [i % 2 for i in range(n)]
    return [np.zeros(space.shape, dtype=np.float32)] * n


def random_actions(env, n):
    env.action_space.seed(1)
    return [env.action_space.sample() for _ in range(n)]


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=20_000, help="single-env steps per measurement")
    parser.add_argument("--vector-steps", type=int, default=400, help="vector steps per measurement")
    parser.add_argument("--num-envs", type=int, default=256)
    args = parser.parse_args(argv)
    jam_env.JamDragVectorEnv(2).reset(seed=0)  # compile the kernels before timing
    single_rate("JamDrag-v0", 100, neutral)

    print(f"single env ({args.steps} steps), steps/s:")
    for name, policy in (("neutral action", neutral), ("random actions", random_actions)):
        cart = single_rate("CartPole-v1", args.steps, policy)
        jam = single_rate("JamDrag-v0", args.steps, policy)
        print(f"  {name:<15} JamDrag-v0 {jam:>10,.0f}   CartPole-v1 {cart:>10,.0f}   ratio {jam / cart:5.2f}")

    n = args.num_envs
    print(f"vector env, {n} sub-envs ({args.vector_steps} steps), env steps/s:")
    for name, policy in (("neutral action", neutral), ("random actions", random_actions)):
        native = vector_rate(jam_env.JamDragVectorEnv(n, max_episode_steps=jam_env.MAX_EPISODE_STEPS),
                             args.vector_steps, policy)
        sync_env = gym.vector.SyncVectorEnv([lambda: gym.make("JamDrag-v0") for _ in range(n)])
        sync = vector_rate(sync_env, max(args.vector_steps // 10, 10), policy)
        print(f"  {name:<15} native {native:>12,.0f}   SyncVectorEnv {sync:>10,.0f}   ratio {native / sync:6.1f}")


if __name__ == "__main__":
    main()
