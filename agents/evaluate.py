"""Evaluate a trained PPO model against the baselines on held-out seeds.

Controllers: the PPO model (deterministic actions), the best constant setting and
the tuned threshold rule (both found on training seeds, see ``agents.baselines``),
and a uniform random policy.  Every controller plays the same held-out episodes
(seeds ``EVAL_SEED + i``, never used for training or tuning).

Reported per controller: mean episode return with a 95% t confidence interval,
progress (medium advance per episode), the largest slip, the mean excess force
``(F - F0)/F_scale`` (time average), the same force averaged over distance
(drag work per unit advance), and the count of avalanches of size
``s >= N/10`` (the env's ``large`` count) and ``s = N`` (system-spanning).

    python -m agents.evaluate --model runs/ppo_stiffness --json eval.json
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats as sps

import jam_env

from .baselines import (
    EVAL_SEED,
    TRAIN_SEED,
    ConstantController,
    Controller,
    RandomController,
    ThresholdController,
    controller_from_dict,
    parse_env_overrides,
    run_episodes,
    sweep_constant,
    task_config,
    tune_threshold_rule,
)


class PPOController(Controller):
    """A saved PPO model (``DIR/model.zip``) with its observation normaliser (``DIR/vecnormalize.pkl``)."""

    name = "PPO"

    def __init__(self, model_dir: str | Path, deterministic: bool = True) -> None:
        import pickle

        import torch
        from stable_baselines3 import PPO

        torch.set_num_threads(1)
        model_dir = Path(model_dir)
        self.model = PPO.load(model_dir / "model.zip", device="cpu")
        self.normaliser = None
        norm = model_dir / "vecnormalize.pkl"
        if norm.exists():
            with open(norm, "rb") as fh:
                self.normaliser = pickle.load(fh)
            self.normaliser.training = False
        self.deterministic = deterministic

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        if self.normaliser is not None:
            obs = self.normaliser.normalize_obs(obs)
        actions, _ = self.model.predict(obs, deterministic=self.deterministic)
        return np.asarray(actions, dtype=np.float64)


def mean_ci(x: np.ndarray, level: float = 0.95) -> tuple[float, float, float]:
    """Mean and the Student-t confidence interval of the mean."""
    x = np.asarray(x, dtype=np.float64)
    m = float(x.mean())
    if len(x) < 2:
        return m, m, m
    half = float(sps.t.ppf(0.5 + level / 2, len(x) - 1) * x.std(ddof=1) / np.sqrt(len(x)))
    return m, m - half, m + half


def summarise(stats) -> dict[str, Any]:
    m, lo, hi = mean_ci(stats.returns)
    return {"return_mean": m, "return_ci95": [lo, hi], "return_std": float(stats.returns.std(ddof=1)),
            "progress_mean": float(stats.progress.mean()), "slip_max": float(stats.slip_max.max()),
            "slip_max_mean": float(stats.slip_max.mean()), "mean_force": float(stats.mean_force.mean()),
            "force_per_distance": float(np.nanmean(stats.force_per_distance)),
            "spanning_mean": float(stats.spanning.mean()), "large_mean": float(stats.large.mean()),
            "terms_mean": {k: float(v.mean()) for k, v in stats.terms.items()},
            "episodes": len(stats.returns)}


def evaluate(*, model_dir: str | Path | None, control: str, env_kwargs: dict[str, Any] | None = None,
             n_episodes: int = 32, seed: int = EVAL_SEED, baselines: dict[str, Any] | None = None,
             tune_episodes: int = 8, num_envs: int = 16, verbose: bool = True) -> dict[str, Any]:
    """Evaluate every controller on the same held-out seeds; returns numbers and force traces."""
    kwargs = {**(env_kwargs or {}), "control": control}
    dim = task_config(kwargs).action_dim
    if baselines is None:
        if verbose:
            print(f"[{control}] sweeping constants and tuning the threshold rule on training seeds", flush=True)
        baselines = {"constant": sweep_constant(n_episodes=tune_episodes, seed=TRAIN_SEED, **kwargs),
                     "rule": tune_threshold_rule(n_episodes=tune_episodes, seed=TRAIN_SEED, **kwargs)}
    const = controller_from_dict(baselines["constant"])
    rule = controller_from_dict(baselines["rule"])
    assert isinstance(const, ConstantController) and isinstance(rule, ThresholdController)
    controllers: dict[str, Controller] = {}
    if model_dir is not None:
        controllers["PPO"] = PPOController(model_dir)
    controllers["best constant"] = const
    controllers["threshold rule"] = rule
    controllers["random"] = RandomController(dim)
    results: dict[str, Any] = {"control": control, "env_kwargs": kwargs, "seed": seed, "episodes": n_episodes,
                               "baselines": baselines, "controllers": {}, "traces": {}}
    for name, ctrl in controllers.items():
        st = run_episodes(ctrl, n_episodes=n_episodes, seed=seed, num_envs=num_envs, **kwargs)
        results["controllers"][name] = {**summarise(st),
                                        **({"setting": ctrl.describe()} if name != "PPO" else {})}
        results["traces"][name] = {"force": st.force_trace.tolist(), "K": st.K_trace.tolist(),
                                   "v": st.v_trace.tolist()}
        if verbose:
            r = results["controllers"][name]
            print(f"[{control}] {name:15s} return {r['return_mean']:8.2f} "
                  f"[{r['return_ci95'][0]:.2f}, {r['return_ci95'][1]:.2f}]", flush=True)
    return results


def markdown_table(results: dict[str, Any]) -> str:
    lines = [f"control = `{results['control']}`, {results['episodes']} held-out episodes "
             f"(seeds {results['seed']}...)", "",
             "| controller | return (95% CI) | progress | largest slip | mean excess force | force per distance |"
             " avalanches s >= N/10 | spanning (s = N) | setting |",
             "|---|---|---|---|---|---|---|---|---|"]
    for name, r in results["controllers"].items():
        setting = r.get("setting", {})
        if "threshold" in setting:
            desc = f"a={setting['high']} if F>{setting['threshold']:g} else {setting['low']}"
        elif "action" in setting:
            desc = f"a={setting['action']}"
        else:
            desc = ""
        lines.append(f"| {name} | {r['return_mean']:.1f} [{r['return_ci95'][0]:.1f}, {r['return_ci95'][1]:.1f}] | "
                     f"{r['progress_mean']:.0f} | {r['slip_max']:.3g} | {r['mean_force']:.3f} | "
                     f"{r['force_per_distance']:.3f} | "
                     f"{r['large_mean']:.1f} | {r['spanning_mean']:.1f} | {desc} |")
    return "\n".join(lines) + "\n"


def plot_traces(results: dict[str, Any], path: str | Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    control = results["control"]
    key = "v" if control == "velocity" else "K"
    fig, axes = plt.subplots(2, 1, figsize=(8, 5), sharex=True, gridspec_kw={"height_ratios": [2, 1]})
    for name, tr in results["traces"].items():
        if name == "random":
            continue
        axes[0].plot(tr["force"], lw=1, label=name)
        axes[1].plot(tr[key], lw=1, label=name)
    axes[0].set_ylabel("normalised force")
    axes[0].set_title(f"JamDrag-v0, control={control}: one held-out episode (seed {results['seed']})")
    axes[0].legend(loc="upper right", fontsize=8)
    axes[1].set_ylabel(key)
    if key == "K":
        axes[1].set_yscale("log")
    axes[1].set_xlabel("decision")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m agents.evaluate", description=__doc__.split("\n\n")[0])
    parser.add_argument("--model", default=None, help="training output DIR (model.zip, vecnormalize.pkl)")
    parser.add_argument("--control", default=None, choices=jam_env.CONTROLS,
                        help="default: the model's training control, else stiffness")
    parser.add_argument("--episodes", type=int, default=32, help="held-out episodes per controller")
    parser.add_argument("--seed", type=int, default=EVAL_SEED, help="first held-out seed")
    parser.add_argument("--baselines", default=None, help="JSON from `agents.baselines --json` (else tuned here)")
    parser.add_argument("--tune-episodes", type=int, default=8, help="training-seed episodes per baseline candidate")
    parser.add_argument("--env-kwarg", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--json", default=None, help="write the numbers here")
    parser.add_argument("--md", default=None, help="write the Markdown table here")
    parser.add_argument("--png", default=None, help="write the force-trace figure here")
    args = parser.parse_args(argv)
    env_kwargs = parse_env_overrides(args.env_kwarg)
    control = args.control
    if args.model is not None:
        info = Path(args.model) / "training.json"
        if info.exists():
            cfg = json.loads(info.read_text())["config"]["env_kwargs"]
            control = control or cfg.get("control")
            env_kwargs = {**{k: v for k, v in cfg.items() if k != "control"}, **env_kwargs}
    control = control or "stiffness"
    baselines = json.loads(Path(args.baselines).read_text()) if args.baselines else None
    results = evaluate(model_dir=args.model, control=control, env_kwargs=env_kwargs, n_episodes=args.episodes,
                       seed=args.seed, baselines=baselines, tune_episodes=args.tune_episodes)
    table = markdown_table(results)
    print(table)
    if args.md:
        Path(args.md).write_text(table)
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2))
    if args.png:
        plot_traces(results, args.png)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
