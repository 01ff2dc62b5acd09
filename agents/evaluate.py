"""Evaluate a trained PPO model against the baselines and the oracle on held-out seeds.

Controllers: the PPO model (deterministic actions), the best constant setting and
the tuned threshold rule (both found on training seeds, see ``agents.baselines``),
a uniform random policy, and the receding-horizon planner that sees the simulator
(``agents.oracle``).  Every controller plays the same held-out episodes (seeds
``EVAL_SEED + i``, never used for training or tuning).

Reported per controller (mean over episodes with a 95% t interval where it matters):
the return; the medium's advance relative to the cylinder (loading plus slips);
the excess drag work per unit of that advance, ``integral (F-F0) dx / (F_scale x)``;
spanning (``s = N``) and large (``s >= N/10``) avalanches per 1000 cells of relative
advance; the mean slip of a spanning avalanche; the stop's total travel; and the
time-averaged excess force.  PPO's share of the oracle's gain over the best constant
is reported with a bootstrap interval.

    python -m agents.evaluate --model runs/main/ppo_stiffness --json eval.json --png traces.png
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

import jam_env

from .aggregate import gain_share, mean_ci
from .baselines import (
    EVAL_SEED,
    TRAIN_SEED,
    Controller,
    EpisodeStats,
    RandomController,
    controller_from_dict,
    parse_env_overrides,
    run_episodes,
    sweep_constant,
    task_config,
    tune_threshold_rule,
)
from .oracle import PlannerController


class ModelError(ValueError):
    """A saved model directory that cannot be used (missing, corrupt, or for another task)."""


class PPOController(Controller):
    """A saved PPO model (``DIR/model.zip``) with its observation normaliser (``DIR/vecnormalize.pkl``).

    ``ModelError`` if a file is missing or unreadable, or if the model's spaces do not
    fit the task of ``env_kwargs`` (when given).
    """

    name = "PPO"

    def __init__(self, model_dir: str | Path, deterministic: bool = True,
                 env_kwargs: dict[str, Any] | None = None) -> None:
        import pickle

        import torch
        from stable_baselines3 import PPO

        torch.set_num_threads(1)
        model_dir = Path(model_dir)
        model_file = model_dir / "model.zip"
        if not model_file.is_file():
            raise ModelError(f"no trained model at {model_file} (train one with python -m agents.train_ppo)")
        try:
            self.model = PPO.load(model_file, device="cpu")
        except Exception as err:  # zip, pickle and torch errors alike
            raise ModelError(f"{model_file} is not a readable PPO model: {type(err).__name__}: {err}") from None
        self.normaliser = None
        norm = model_dir / "vecnormalize.pkl"
        if norm.exists():
            try:
                with open(norm, "rb") as fh:
                    self.normaliser = pickle.load(fh)
                self.normaliser.training = False
                _ = self.normaliser.obs_rms.mean
            except Exception as err:
                raise ModelError(f"{norm} is not a readable observation normaliser: "
                                 f"{type(err).__name__}: {err}") from None
        if env_kwargs is not None:
            config = task_config(env_kwargs)
            want_act, want_obs = (config.action_dim,), (config.obs_dim,)
            got_act, got_obs = self.model.action_space.shape, self.model.observation_space.shape
            if got_act != want_act or got_obs != want_obs:
                raise ModelError(f"{model_file} was trained for actions {got_act} and observations {got_obs}; "
                                 f"control={config.control!r} needs {want_act} and {want_obs}")
        self.deterministic = deterministic

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        if self.normaliser is not None:
            obs = self.normaliser.normalize_obs(obs)
        actions, _ = self.model.predict(obs, deterministic=self.deterministic)
        return np.asarray(actions, dtype=np.float64)


#: Per-controller summaries: metric name in ``EpisodeStats`` -> key in the results.
SUMMARY_METRICS = ("returns", "relative_advance", "medium_advance", "work_per_distance", "spanning_per_distance",
                   "large_per_distance", "slip_per_spanning", "stop_travel", "mean_force", "slip_max")


def _finite_or_none(x: float) -> float | None:
    """JSON has no NaN: undefined values (e.g. the slip per spanning avalanche without one) become None."""
    return float(x) if np.isfinite(x) else None


def summarise(stats: EpisodeStats) -> dict[str, Any]:
    """Mean, 95% t interval and per-episode values of every metric, and the summed reward terms."""
    out: dict[str, Any] = {"episodes": int(len(stats.returns))}
    for name in SUMMARY_METRICS:
        values = np.asarray(getattr(stats, name), dtype=np.float64)
        m, lo, hi = mean_ci(values)
        out[name] = {"mean": _finite_or_none(m), "ci95": [_finite_or_none(lo), _finite_or_none(hi)],
                     "values": [_finite_or_none(x) for x in values.tolist()]}
    out["terms_mean"] = {k: float(v.mean()) for k, v in stats.terms.items()}
    return out


def evaluate(*, model_dir: str | Path | None, control: str, env_kwargs: dict[str, Any] | None = None,
             n_episodes: int = 32, seed: int = EVAL_SEED, baselines: dict[str, Any] | None = None,
             tune_episodes: int = 8, num_envs: int = 16, oracle: dict[str, Any] | None = None,
             verbose: bool = True) -> dict[str, Any]:
    """Evaluate every controller on the same held-out seeds; returns numbers and traces.

    ``oracle`` holds the planner's keyword arguments (``agents.oracle.PlannerController``);
    ``{}`` uses its defaults and ``None`` leaves it out.
    """
    kwargs = {**(env_kwargs or {}), "control": control}
    dim = task_config(kwargs).action_dim
    ppo = PPOController(model_dir, env_kwargs=kwargs) if model_dir is not None else None  # checked before any work
    planner = PlannerController(kwargs, **oracle) if oracle is not None else None
    if baselines is None:
        if verbose:
            print(f"[{control}] sweeping constants and tuning the threshold rule on training seeds", flush=True)
        baselines = {"constant": sweep_constant(n_episodes=tune_episodes, seed=TRAIN_SEED, **kwargs),
                     "rule": tune_threshold_rule(n_episodes=tune_episodes, seed=TRAIN_SEED, **kwargs)}
    const = controller_from_dict(baselines["constant"])
    rule = controller_from_dict(baselines["rule"])
    controllers: dict[str, Controller] = {}
    if ppo is not None:
        controllers["PPO"] = ppo
    controllers["best constant"] = const
    controllers["threshold rule"] = rule
    controllers["random"] = RandomController(dim)
    if planner is not None:
        controllers["oracle"] = planner
    results: dict[str, Any] = {"control": control, "env_kwargs": kwargs, "seed": seed, "episodes": n_episodes,
                               "baselines": baselines, "controllers": {}, "traces": {}, "seconds": {}}
    for name, ctrl in controllers.items():
        t0 = time.perf_counter()
        st = run_episodes(ctrl, n_episodes=n_episodes, seed=seed, num_envs=num_envs, **kwargs)
        results["controllers"][name] = {**summarise(st), "setting": ctrl.describe()}
        results["seconds"][name] = time.perf_counter() - t0
        results["traces"][name] = {k: v.tolist() for k, v in st.traces.items()}
        if verbose:
            r = results["controllers"][name]["returns"]
            print(f"[{control}] {name:15s} return {r['mean']:8.2f} [{r['ci95'][0]:.2f}, {r['ci95'][1]:.2f}] "
                  f"({time.perf_counter() - t0:.0f} s)", flush=True)
    c = results["controllers"]
    if "PPO" in c and "oracle" in c:
        share = gain_share(c["PPO"]["returns"]["values"], c["best constant"]["returns"]["values"],
                           c["oracle"]["returns"]["values"])
        results["ppo_share_of_oracle_gain"] = {"point": _finite_or_none(share[0]),
                                               "ci95": [_finite_or_none(share[1]), _finite_or_none(share[2])]}
    return results


def _setting(r: dict[str, Any]) -> str:
    setting = r.get("setting", {})
    if "threshold" in setting:
        return f"a={setting['high']} if F>{setting['threshold']:g} else {setting['low']}"
    if "action" in setting:
        return f"a={setting['action']}"
    if "horizon" in setting:
        return f"horizon {setting['horizon']}, {setting['n_candidates']} sequences"
    return ""


def _fmt(metric: dict[str, Any], spec: str, ci: bool = False) -> str:
    m = metric["mean"]
    if m is None:
        return "-"
    if ci:
        return f"{m:{spec}} [{metric['ci95'][0]:{spec}}, {metric['ci95'][1]:{spec}}]"
    return f"{m:{spec}}"


def share_text(share: dict[str, Any]) -> str:
    """``point [low, high]``, with ``-`` for undefined bounds."""
    lo, hi = (f"{x:.2f}" if x is not None else "-" for x in share["ci95"])
    return f"{share['point']:.2f} [{lo}, {hi}]"


def markdown_table(results: dict[str, Any]) -> str:
    """The results of one control mode as a Markdown table (and PPO's share of the oracle's gain)."""
    first, last = results["seed"], results["seed"] + results["episodes"] - 1
    seeds = f"seed {first}" if first == last else f"seeds {first} to {last}"
    lines = [f"Control `{results['control']}`: {results['episodes']} held-out episodes ({seeds}) per controller. "
             f"\"Per km\" is per 1000 cells of relative advance.", "",
             "| controller | return (95% CI) | relative advance | work per distance (95% CI) | spanning per km |"
             " slip per spanning | large per km | stop travel | time-avg force | setting |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for name, r in results["controllers"].items():
        lines.append(f"| {name} | {_fmt(r['returns'], '.1f', True)} | {_fmt(r['relative_advance'], '.0f')} | "
                     f"{_fmt(r['work_per_distance'], '.4f', True)} | {_fmt(r['spanning_per_distance'], '.1f')} | "
                     f"{_fmt(r['slip_per_spanning'], '.2f')} | {_fmt(r['large_per_distance'], '.1f')} | "
                     f"{_fmt(r['stop_travel'], '.0f')} | {_fmt(r['mean_force'], '.3f')} | {_setting(r)} |")
    share = results.get("ppo_share_of_oracle_gain")
    if share is not None and share["point"] is None:
        lines += ["", "PPO's share of the oracle's gain over the best constant is undefined: the oracle does not "
                      "beat the best constant."]
    elif share is not None:
        lines += ["", f"PPO's share of the oracle's gain over the best constant is {share_text(share)} "
                      f"(bootstrap 95% interval)."]
    return "\n".join(lines) + "\n"


def plot_traces(results: dict[str, Any], path: str | Path, *, window: int = 200) -> None:
    """One panel per controller: the normalised force over the first ``window`` decisions of one
    held-out episode, with spanning avalanches marked, and the control setting underneath.

    All force panels share one y-range and all setting panels another (the task's whole ``K`` or ``v``
    range; ``K`` on a log scale with ticks at 1, 2, 5, 10, ...), so the controllers can be compared at a
    glance; the legend sits above the panels, where it covers no trace.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D
    from matplotlib.ticker import FixedLocator, FuncFormatter, NullFormatter

    control = results["control"]
    key = "v" if control == "velocity" else "K"
    config = task_config(results["env_kwargs"])
    low, high = config.v_range if key == "v" else config.K_range
    names = [n for n in results["traces"] if n != "random"]
    fig, axes = plt.subplots(2 * len(names), 1, figsize=(10, 2.6 * len(names) + 0.6), sharex=True,
                             gridspec_kw={"height_ratios": [2, 1] * len(names)})
    force_axes, setting_axes = axes[0::2], axes[1::2]
    for ax in force_axes[1:]:
        ax.sharey(force_axes[0])
    for ax in setting_axes[1:]:
        ax.sharey(setting_axes[0])
    for i, name in enumerate(names):
        tr = {k: np.asarray(v)[:window] for k, v in results["traces"][name].items()}
        x = np.arange(1, tr["force"].size + 1)
        ax_f, ax_c = force_axes[i], setting_axes[i]
        ax_f.plot(x, tr["force"], lw=1.2, color="C0")
        span = np.flatnonzero(tr["spanning"] > 0)
        ax_f.plot(x[span], tr["force"][span], "v", color="C3", ms=5)
        ax_f.set_ylabel("(F-F0)/F_scale")
        ax_f.set_title(f"{name}", loc="left", fontsize=11)
        ax_c.step(x, tr[key], where="post", lw=1.2, color="C2")
        ax_c.set_ylabel(key)
    if key == "K":
        setting_axes[0].set_yscale("log")
        setting_axes[0].set_ylim(low / 1.25, high * 1.25)
        # Labelled decades (1, 10, 100 for the default range), and 1-2-5 steps when the range spans
        # less than two decades: fixed ticks, as matplotlib's LogLocator labels nothing on a panel this short.
        steps = (1.0,) if high / low >= 100 else (1.0, 2.0, 5.0)
        ticks = [m * 10.0**e for e in range(int(np.floor(np.log10(low))), int(np.ceil(np.log10(high))) + 1)
                 for m in steps if low <= m * 10.0**e <= high]
        setting_axes[0].yaxis.set_major_locator(FixedLocator(ticks))
        setting_axes[0].yaxis.set_major_formatter(FuncFormatter(lambda y, _: f"{y:g}"))
        setting_axes[0].yaxis.set_minor_formatter(NullFormatter())
    else:
        pad = 0.1 * (high - low)  # a setting at either end of the range stays clear of the frame
        setting_axes[0].set_ylim(low - pad, high + pad)
    axes[-1].set_xlabel("decision (2 time units each)")
    handles = [Line2D([], [], color="C0", lw=1.2, label="force"),
               Line2D([], [], color="C3", marker="v", ls="", ms=5, label="spanning avalanche"),
               Line2D([], [], color="C2", lw=1.2, label=f"{key} setting")]
    fig.suptitle(f"control={control}: first {window} decisions of held-out episode seed {results['seed']}",
                 fontsize=12)
    fig.legend(handles=handles, loc="upper right", ncol=3, fontsize=8, frameon=False,
               bbox_to_anchor=(0.99, 0.985 - 0.25 / fig.get_figheight()))
    fig.tight_layout(rect=(0, 0, 1, 1 - 0.45 / fig.get_figheight()))
    fig.savefig(path, dpi=110)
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
    parser.add_argument("--oracle-horizon", type=int, default=2, help="planner horizon in decisions (0: no oracle)")
    parser.add_argument("--oracle-levels", type=int, default=3, help="planner action levels per axis")
    parser.add_argument("--env-kwarg", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--json", default=None, help="write the numbers here")
    parser.add_argument("--md", default=None, help="write the Markdown table here")
    parser.add_argument("--png", default=None, help="write the force-trace figure here")
    args = parser.parse_args(argv)
    if args.episodes < 1:
        parser.error(f"--episodes must be at least 1; got {args.episodes}")
    if args.tune_episodes < 1:
        parser.error(f"--tune-episodes must be at least 1; got {args.tune_episodes}")
    if args.oracle_horizon < 0 or not 1 <= args.oracle_levels <= 64:
        parser.error("--oracle-horizon must be >= 0 and --oracle-levels in [1, 64]")
    for flag in ("json", "md", "png"):
        target = getattr(args, flag)
        if target is not None and (Path(target).is_dir() or not Path(target).resolve().parent.is_dir()):
            parser.error(f"--{flag} {target!r}: must be a file path in an existing directory")
    env_kwargs = parse_env_overrides(args.env_kwarg)
    control = args.control
    if args.model is not None:
        info = Path(args.model) / "training.json"
        if info.exists():
            try:
                cfg = json.loads(info.read_text())["config"]["env_kwargs"]
            except (ValueError, KeyError, TypeError) as err:
                parser.error(f"{info} is not a training record: {err}")
            control = control or cfg.get("control")
            env_kwargs = {**{k: v for k, v in cfg.items() if k != "control"}, **env_kwargs}
    control = control or "stiffness"
    baselines = None
    if args.baselines:
        try:
            baselines = json.loads(Path(args.baselines).read_text())
            controller_from_dict(baselines["constant"]), controller_from_dict(baselines["rule"])
        except (OSError, ValueError, KeyError, TypeError) as err:
            parser.error(f"--baselines {args.baselines!r} is not a baselines file: {err}")
    oracle = None
    if args.oracle_horizon > 0:
        oracle = {"horizon": args.oracle_horizon, "levels": np.linspace(-1, 1, args.oracle_levels).tolist()}
    try:
        results = evaluate(model_dir=args.model, control=control, env_kwargs=env_kwargs, n_episodes=args.episodes,
                           seed=args.seed, baselines=baselines, tune_episodes=args.tune_episodes, oracle=oracle)
    except ValueError as err:  # ModelError, bad env keyword arguments, bad planner settings
        print(f"python -m agents.evaluate: error: {err}", file=sys.stderr)
        return 2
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
