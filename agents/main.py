"""The main job: tune the baselines, train PPO, evaluate everything on held-out episodes, and report.

On the default task, ``JamDrag-v0``, every episode draws a hidden medium.  The job:

1. plays every constant ``K`` of a grid in 7 training media (training seeds): the constant table, whose
   best single constant is the best any holder that does not know the medium can do, and whose ``K*(k_t)``
   the clairvoyant constant holds (the bound of a constant holder); tunes the probe-then-commit rule
   and the threshold rule on training seeds;
2. trains PPO (one seed, ``ppo.yml``'s budget for the task);
3. evaluates PPO, the best constant, the clairvoyant constant, the probe rule, the threshold rule, a
   random policy and the planner on held-out episodes in 16 held-out media;
4. writes into ``--out``: ``results.md`` and ``results.json`` (every number, the baselines' settings),
   ``settled_K.png`` (the K each controller settles on against the medium's k_t, with K*(k_t)),
   ``first_decisions.png`` (does PPO probe?), ``constant_returns.png`` (the constant holders against
   K/k_t), ``forces_<control>.png`` (the force and K over the first decisions of one episode) and
   ``ppo_<control>/`` (model, normaliser, checkpoints, ``learning_curve.png``).

A fixed-scene task (``--task JamDragStroke-v0``) runs the same job with the grid-swept constant and the
planner as its baselines (no medium to identify); so do velocity and both controls on the default task (the
constant table is a table of ``K``).  Each control's results are written as it finishes.

    python -m agents.main --out runs/main
    python -m agents.main --smoke          # every part of the job on a budget of seconds (CI)
    python -m agents.main --smoke --control stiffness velocity both
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import jam_env

from .aggregate import stratified_mean_ci
from .cli import check_out_dir, check_positive, task_env_kwargs, tool_main, write_json_atomic, write_text_atomic
from .evaluate import EVAL_SEED, evaluate, has_prior, markdown_table, oracle_settings, plot_traces, tune_baselines
from .figures import plot_constant_returns, plot_first_decisions, plot_settled_K
from .media import ConstantTable
from .train_ppo import train
from .zoo import Recipe

#: The budget of each step of the job, ``None``: the task's own (PPO steps: ``ppo.yml``'s ``n_timesteps``;
#: the planner: ``oracle_settings``).  ``--smoke`` swaps in the second: one PPO rollout and update, one
#: tuning episode per candidate, two held-out episodes, a one-decision oracle.  It runs every part of the
#: job (tuning, training, evaluation, figures, results) in about a minute: a check of the code path, e.g.
#: in CI, whose numbers mean nothing.
BUDGETS = {"timesteps": (None, 4096), "episodes": (32, 2), "tune_episodes": (4, 1), "oracle_horizon": (None, 1)}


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
    """Whole sentences on the learners against the baselines, judged by the 95% intervals.

    The shares of the bound's gain are stated under the table (``markdown_table``), not repeated here.
    """
    c = results["controllers"]
    lines = []
    if "clairvoyant constant" in c:
        a, b = c["clairvoyant constant"]["returns"], c["best constant"]["returns"]
        gap = a["mean"] - b["mean"]
        lines.append(f"Knowing the medium is worth {gap:.1f} points ({100 * gap / abs(b['mean']):.1f}% of the best "
                     f"constant's return): the clairvoyant constant's return, {a['mean']:.1f}, is {_compare(a, b)} "
                     f"the best single constant's, {b['mean']:.1f} ({_intervals(a, b)}).")
    learners = [n for n in ("PPO", "identify-once rule", "probe-then-commit rule", "oracle") if n in c]
    for learner in learners:
        for name in ("best constant", "threshold rule"):
            ra, rb = c[learner]["returns"], c[name]["returns"]
            subject = "PPO's" if learner == "PPO" else f"The {learner}'s"
            n = len(ra["values"])
            if n != len(rb["values"]):  # the planner plays fewer episodes: compare on the same ones
                subject += f" (on its {n} episodes)"
                m, lo, hi = stratified_mean_ci(rb["values"][:n], results["strata"][:n])
                rb = {"mean": m, "ci95": [lo, hi]}
            line = f"{subject} return, {ra['mean']:.1f}, is {_compare(ra, rb)} the {name}'s, {rb['mean']:.1f} " \
                   f"({_intervals(ra, rb)})"
            if "clairvoyant constant" not in c:
                wa, wb = c[learner]["work_per_distance"], c[name]["work_per_distance"]
                line += (f"; its drag work per distance, {wa['mean']:.4f}, is {_compare(wa, wb)} the {name}'s, "
                         f"{wb['mean']:.4f} ({_intervals(wa, wb)})")
            lines.append(line + ".")
    return lines


def check_main_args(parser: argparse.ArgumentParser, args: argparse.Namespace) -> dict:
    """The task's env keyword arguments; ``parser.error`` (exit 2, one line) for bad input, before any work."""
    for name, (full, smoke) in BUDGETS.items():
        if getattr(args, name) is None:
            setattr(args, name, smoke if args.smoke else full)
    check_positive(parser, args, ("timesteps", "episodes", "tune_episodes"))
    if args.oracle_horizon is not None and args.oracle_horizon < 0:
        parser.error(f"--oracle-horizon must be >= 0; got {args.oracle_horizon}")
    check_out_dir(parser, args.out)
    return task_env_kwargs(parser, args.task, args.env_kwarg, args.control)


def write_results(out: Path, report: dict, tables: list[str], title: str, controls: Sequence[str]) -> None:
    """``results.json`` and ``results.md`` with every control finished so far, written (atomically) as each
    finishes, so that a control that fails or is interrupted later loses none of the others' results."""
    done = list(report["modes"])
    if len(done) < len(controls):
        title += (f"Finished {len(done)} of {len(controls)} controls ({', '.join(done)}); "
                  f"not (yet): {', '.join(c for c in controls if c not in done)}.\n\n")
    write_json_atomic(out / "results.json", report, indent=2)
    write_text_atomic(out / "results.md", title + "\n".join(tables))


@tool_main("python -m agents.main")
def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m agents.main", description=__doc__.split("\n\n")[0])
    budget = {name: f"default {'the task' + chr(39) + 's' if full is None else full}, with --smoke {smoke}"
              for name, (full, smoke) in BUDGETS.items()}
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
    timesteps = args.timesteps if args.timesteps is not None else Recipe.load(env_id=args.task).n_timesteps
    report = {"command": " ".join(["python -m agents.main", *(sys.argv[1:] if argv is None else argv)]),
              "task": args.task, "env_kwargs": env_kwargs, "timesteps": timesteps, "seed": args.seed,
              "eval_seed": EVAL_SEED, "smoke": args.smoke, "modes": {}}
    tables = []
    title = f"# The main job on {args.task}: PPO ({timesteps} steps) against the baselines\n\n"
    if args.smoke:
        title += ("A smoke run (`--smoke`): every part of the job on a budget of seconds. Its numbers mean "
                  "nothing.\n\n")
    for control in args.control:
        kwargs = {**env_kwargs, "control": control}
        print(f"== control={control}: tuning the baselines on training seeds", flush=True)
        t_tune = time.perf_counter()
        baselines = tune_baselines(kwargs, tune_episodes=args.tune_episodes, verbose=not args.no_progress)
        t_tune = time.perf_counter() - t_tune
        print(f"== control={control}: training PPO for {timesteps} steps", flush=True)
        t_train = time.perf_counter()
        training = train(out=out / f"ppo_{control}", timesteps=timesteps, seed=args.seed, task=args.task,
                         control=control, env_kwargs=env_kwargs, resume=args.resume, progress=not args.no_progress)
        if training["interrupted"]:
            print("interrupted; rerun with --resume")
            return 130
        t_train = time.perf_counter() - t_train
        print(f"== control={control}: evaluating on {args.episodes} held-out episodes", flush=True)
        t_eval = time.perf_counter()
        oracle, oracle_episodes = oracle_settings(kwargs, args.oracle_horizon, args.episodes)
        results = evaluate(model_dir=out / f"ppo_{control}", control=control, env_kwargs=env_kwargs,
                           n_episodes=args.episodes, baselines=baselines, oracle=oracle,
                           oracle_episodes=oracle_episodes, verbose=not args.no_progress)
        plot_traces(results, out / f"forces_{control}.png")
        if "table" in baselines:  # a medium prior under stiffness control (evaluate.uses_table)
            table = ConstantTable.from_dict(baselines["table"])
            plot_settled_K(results, table, out / "settled_K.png")
            plot_first_decisions(results, out / "first_decisions.png")
            plot_constant_returns(table, out / "constant_returns.png")
        results["verdict"] = verdict(results)
        results["training"] = training
        # Beside evaluate()'s per-controller times, not instead of them.
        results["seconds"].update(tune=t_tune, train=t_train, evaluate=time.perf_counter() - t_eval)
        report["modes"][control] = results
        table_md = (f"## Control: {control}\n\n" + markdown_table(results) + "\n"
                    + "\n".join(f"- {v}" for v in results["verdict"]) + "\n")
        tables.append(table_md)
        print(table_md, flush=True)
        report["wall_seconds"] = time.perf_counter() - t0
        write_results(out, report, tables, title, args.control)
    if len(tables) > 1:  # each was printed as its control finished; together again for a long run
        print("\n".join(tables))
    figures = ("settled_K.png, first_decisions.png, constant_returns.png, "
               if has_prior(env_kwargs) and "stiffness" in args.control else "")
    print(f"total {report['wall_seconds'] / 60:.1f} min; results in {out}/results.md, results.json, {figures}"
          f"forces_*.png, ppo_*/learning_curve.png")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
