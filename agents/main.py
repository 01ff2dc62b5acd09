"""The main job: train PPO for each control mode, tune the baselines, evaluate, and report.

For every ``--control`` (default: stiffness and velocity) it trains PPO with the
default budget, sweeps the constant settings and tunes the threshold rule on
training seeds, evaluates all controllers on held-out seeds, prints the
Markdown table and writes into ``--out``:

* ``results.md`` and ``results.json`` (all numbers, including the baselines' settings);
* ``forces_<control>.png``: one panel per controller, the force over the first 200 decisions of a
  held-out episode with the spanning avalanches marked and the control setting underneath;
* ``ppo_<control>/``: the model, normaliser, checkpoints and ``learning_curve.png``.

    python -m agents.main --out runs/main
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import jam_env

from .baselines import TRAIN_SEED, sweep_constant, tune_threshold_rule
from .cli import check_out_dir, check_positive, task_env_kwargs
from .evaluate import EVAL_SEED, evaluate, markdown_table, plot_traces, share_text
from .train_ppo import train

#: Default PPO budget per control mode: both modes converge well before it (stiffness by about
#: 50k steps, velocity by about 150k), and 5 seeds at this budget match 5 at 400k (docs/agents.md,
#: "Training budget").  The whole job takes about 2 minutes on an idle 2-core machine.
DEFAULT_TIMESTEPS = 200_000


def _compare(a: dict, b: dict) -> str:
    if a["ci95"][0] > b["ci95"][1]:
        return "above"
    if a["ci95"][1] < b["ci95"][0]:
        return "below"
    return "overlapping with"


def verdict(results: dict) -> list[str]:
    """Plain statements on PPO and the oracle against the baselines (95% CIs over episodes)."""
    c = results["controllers"]
    lines = []
    for learner in ("PPO", "oracle"):
        if learner not in c:
            continue
        for name in ("best constant", "threshold rule"):
            a, b = c[learner], c[name]
            lines.append(f"{learner} return {_compare(a['returns'], b['returns'])} the {name}'s "
                         f"({a['returns']['mean']:.1f} vs {b['returns']['mean']:.1f}); drag work per distance "
                         f"{a['work_per_distance']['mean']:.4f} vs {b['work_per_distance']['mean']:.4f} "
                         f"({_compare(a['work_per_distance'], b['work_per_distance'])})")
    share = results.get("ppo_share_of_oracle_gain")
    if share is not None and share["point"] is not None:
        lines.append(f"PPO's share of the oracle's gain over the best constant: {share_text(share)}")
    return lines


def check_main_args(parser: argparse.ArgumentParser, args: argparse.Namespace) -> dict:
    """The task's env keyword arguments; ``parser.error`` (exit 2, one line) for bad input, before any work."""
    check_positive(parser, args, ("timesteps", "episodes", "tune_episodes"))
    if args.oracle_horizon < 0:
        parser.error(f"--oracle-horizon must be >= 0; got {args.oracle_horizon}")
    check_out_dir(parser, args.out)
    return task_env_kwargs(parser, args.task, args.env_kwarg, args.control)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m agents.main", description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="runs/main", help="output directory")
    parser.add_argument("--timesteps", type=int, default=DEFAULT_TIMESTEPS, help="PPO steps per control mode")
    parser.add_argument("--control", nargs="+", default=["stiffness"], choices=jam_env.CONTROLS)
    parser.add_argument("--seed", type=int, default=0, help="PPO training seed")
    parser.add_argument("--episodes", type=int, default=32, help="held-out evaluation episodes per controller")
    parser.add_argument("--tune-episodes", type=int, default=8, help="training-seed episodes per baseline candidate")
    parser.add_argument("--oracle-horizon", type=int, default=2, help="planner horizon in decisions (0: no oracle)")
    parser.add_argument("--task", default="JamDrag-v0", help=f"registered task id, one of {sorted(jam_env.TASK_IDS)}")
    parser.add_argument("--env-kwarg", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--resume", action="store_true", help="resume interrupted trainings from their checkpoints")
    parser.add_argument("--no-progress", action="store_true")
    args = parser.parse_args(argv)
    env_kwargs = check_main_args(parser, args)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    report = {"command": " ".join(["python -m agents.main", *(sys.argv[1:] if argv is None else argv)]),
              "task": args.task, "env_kwargs": env_kwargs, "timesteps": args.timesteps, "seed": args.seed,
              "eval_seed": EVAL_SEED, "modes": {}}
    tables = []
    for control in args.control:
        kwargs = {**env_kwargs, "control": control}
        print(f"== control={control}: training PPO for {args.timesteps} steps", flush=True)
        t_train = time.perf_counter()
        training = train(out=out / f"ppo_{control}", timesteps=args.timesteps, seed=args.seed, control=control,
                         env_kwargs=env_kwargs, resume=args.resume, progress=not args.no_progress)
        if training["interrupted"]:
            print("interrupted; rerun with --resume")
            return 130
        t_train = time.perf_counter() - t_train
        print(f"== control={control}: tuning baselines on training seeds", flush=True)
        t_eval = time.perf_counter()
        baselines = {"constant": sweep_constant(n_episodes=args.tune_episodes, seed=TRAIN_SEED, **kwargs),
                     "rule": tune_threshold_rule(n_episodes=args.tune_episodes, seed=TRAIN_SEED, **kwargs)}
        print(f"== control={control}: evaluating on {args.episodes} held-out episodes", flush=True)
        oracle = {"horizon": args.oracle_horizon} if args.oracle_horizon > 0 else None
        results = evaluate(model_dir=out / f"ppo_{control}", control=control, env_kwargs=env_kwargs,
                           n_episodes=args.episodes, baselines=baselines, oracle=oracle)
        plot_traces(results, out / f"forces_{control}.png")
        results["verdict"] = verdict(results)
        results["training"] = training
        # Beside evaluate()'s per-controller times, not instead of them.
        results["seconds"].update(train=t_train, baselines_and_eval=time.perf_counter() - t_eval)
        report["modes"][control] = results
        table = markdown_table(results) + "\n" + "\n".join(f"- {v}" for v in results["verdict"]) + "\n"
        tables.append(table)
        print(table, flush=True)
    report["wall_seconds"] = time.perf_counter() - t0
    (out / "results.json").write_text(json.dumps(report, indent=2))
    (out / "results.md").write_text("\n".join(tables))
    print("\n".join(tables))
    print(f"total {report['wall_seconds'] / 60:.1f} min; results in {out}/results.md, results.json, "
          f"forces_*.png, ppo_*/learning_curve.png")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
