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
    python -m agents.main --smoke          # every part of the job on a budget of seconds (CI)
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
from .evaluate import EVAL_SEED, evaluate, markdown_table, plot_traces
from .train_ppo import train

#: Default PPO budget per control mode: both modes converge well before it (stiffness by about
#: 50k steps, velocity by about 150k), and 5 seeds at this budget match 5 at 400k (docs/agents.md,
#: "Training budget").  The whole job takes about 2 minutes on an idle 2-core machine.
DEFAULT_TIMESTEPS = 200_000

#: The budget of each step of the job; ``--smoke`` swaps in the second: one PPO rollout and update per
#: mode, one tuning episode per candidate, two held-out episodes, a one-decision oracle.  It runs every
#: part of the job (training, tuning, evaluation, figures, results) in well under a minute: a check of
#: the code path, e.g. in CI, whose numbers mean nothing.
BUDGETS = {"timesteps": (DEFAULT_TIMESTEPS, 2048), "episodes": (32, 2), "tune_episodes": (8, 1),
           "oracle_horizon": (2, 1)}


def _compare(a: dict, b: dict) -> str:
    """How two means compare, judged by their 95% intervals."""
    if a["ci95"][0] > b["ci95"][1]:
        return "higher than"
    if a["ci95"][1] < b["ci95"][0]:
        return "lower than"
    return "not distinguishable from"


def _intervals(a: dict, b: dict) -> str:
    separate = a["ci95"][0] > b["ci95"][1] or a["ci95"][1] < b["ci95"][0]
    return "the 95% intervals do not overlap" if separate else "the 95% intervals overlap"


def verdict(results: dict) -> list[str]:
    """One sentence per learner and baseline on the return and the drag work (95% CIs over episodes).

    PPO's share of the oracle's gain is stated under the table (``markdown_table``), not repeated here.
    """
    c = results["controllers"]
    lines = []
    for learner in ("PPO", "oracle"):
        if learner not in c:
            continue
        for name in ("best constant", "threshold rule"):
            a, b = c[learner], c[name]
            ra, rb = a["returns"], b["returns"]
            wa, wb = a["work_per_distance"], b["work_per_distance"]
            subject = "PPO's" if learner == "PPO" else f"The {learner}'s"
            lines.append(f"{subject} return, {ra['mean']:.1f}, is {_compare(ra, rb)} the {name}'s, "
                         f"{rb['mean']:.1f} ({_intervals(ra, rb)}); its drag work per distance, "
                         f"{wa['mean']:.4f}, is {_compare(wa, wb)} the {name}'s, {wb['mean']:.4f} "
                         f"({_intervals(wa, wb)}).")
    return lines


def check_main_args(parser: argparse.ArgumentParser, args: argparse.Namespace) -> dict:
    """The task's env keyword arguments; ``parser.error`` (exit 2, one line) for bad input, before any work."""
    for name, (full, smoke) in BUDGETS.items():
        if getattr(args, name) is None:
            setattr(args, name, smoke if args.smoke else full)
    check_positive(parser, args, ("timesteps", "episodes", "tune_episodes"))
    if args.oracle_horizon < 0:
        parser.error(f"--oracle-horizon must be >= 0; got {args.oracle_horizon}")
    check_out_dir(parser, args.out)
    return task_env_kwargs(parser, args.task, args.env_kwarg, args.control)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m agents.main", description=__doc__.split("\n\n")[0])
    budget = {name: f"default {full}, with --smoke {smoke}" for name, (full, smoke) in BUDGETS.items()}
    parser.add_argument("--out", default="runs/main", help="output directory, created with its parents if missing")
    parser.add_argument("--smoke", action="store_true",
                        help="a budget of seconds for every part of the job (CI); the numbers mean nothing")
    parser.add_argument("--timesteps", type=int, help=f"PPO steps per control mode ({budget['timesteps']})")
    parser.add_argument("--control", nargs="+", default=["stiffness"], choices=jam_env.CONTROLS)
    parser.add_argument("--seed", type=int, default=0, help="PPO training seed")
    parser.add_argument("--episodes", type=int,
                        help=f"held-out evaluation episodes per controller ({budget['episodes']})")
    parser.add_argument("--tune-episodes", type=int,
                        help=f"training-seed episodes per baseline candidate ({budget['tune_episodes']})")
    parser.add_argument("--oracle-horizon", type=int,
                        help=f"planner horizon in decisions, 0: no oracle ({budget['oracle_horizon']})")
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
              "eval_seed": EVAL_SEED, "smoke": args.smoke, "modes": {}}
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
        table = (f"## Control: {control}\n\n" + markdown_table(results) + "\n"
                 + "\n".join(f"- {v}" for v in results["verdict"]) + "\n")
        tables.append(table)
        print(table, flush=True)
    report["wall_seconds"] = time.perf_counter() - t0
    (out / "results.json").write_text(json.dumps(report, indent=2))
    title = f"# The main job on {args.task}: PPO ({args.timesteps} steps per mode) against the baselines\n\n"
    if args.smoke:
        title += ("A smoke run (`--smoke`): every part of the job on a budget of seconds. Its numbers mean "
                  "nothing.\n\n")
    (out / "results.md").write_text(title + "\n".join(tables))
    print("\n".join(tables))
    print(f"total {report['wall_seconds'] / 60:.1f} min; results in {out}/results.md, results.json, "
          f"forces_*.png, ppo_*/learning_curve.png")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
