"""Command line: ``python -m jam_env <subcommand> ...`` (also installed as ``jam-env``).

Subcommands live in a registry.  To add one, write a function that adds its
arguments to a parser and a function that runs it, and register them::

    @subcommand("mything", help="one line for --help")
    def _mything_args(parser):
        parser.add_argument("--n", type=int, default=1)
        return _mything_run          # called with the parsed args; returns an exit code
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

from ._extras import MissingExtraError, require
from ._files import output_dir_problem

Runner = Callable[[argparse.Namespace], int]
#: name -> (one-line help, function that configures the parser and returns the runner)
SUBCOMMANDS: dict[str, tuple[str, Callable[[argparse.ArgumentParser], Runner]]] = {}


def subcommand(name: str, help: str) -> Callable:
    """Register ``configure(parser) -> runner`` as subcommand ``name``."""
    def wrap(configure: Callable[[argparse.ArgumentParser], Runner]):
        if name in SUBCOMMANDS:
            raise ValueError(f"subcommand {name!r} is registered twice")
        SUBCOMMANDS[name] = (help, configure)
        return configure
    return wrap


def positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {value}")
    return value


def output_dir(text: str) -> Path:
    """An output directory: created with its missing parents when the command runs; never a file."""
    if not text.strip():
        raise argparse.ArgumentTypeError("expected a directory path, got an empty string")
    path = Path(text)
    problem = output_dir_problem(path)
    if problem:
        raise argparse.ArgumentTypeError(problem)
    return path


def worker_count(text: str) -> int:
    """A number of worker processes in ``[1, os.cpu_count()]``."""
    cores = os.cpu_count() or 1
    value = positive_int(text)
    if value > cores:
        raise argparse.ArgumentTypeError(f"expected at most {cores} (the number of cores), got {value}")
    return value


#: ``demo`` refuses runs estimated to reset more springs than this (about 10 s).
DEMO_MAX_WORK = 2e8


# ------------------------------------------------------------------ reproduce
@subcommand("reproduce", help="reproduce the paper's Figs. 2-3 and check every claim")
def _reproduce_args(parser: argparse.ArgumentParser) -> Runner:
    parser.description = ("Run the experiments behind Figs. 2a-e and 3a-b of Kahng et al. (2001), save one "
                          "PNG per figure and DIR/results.json, and print the claims table. Exits 0 when every "
                          "claim passes or every failure is a known disagreement the docs explain, 3 when another "
                          "fails (with --strict: when any fails), 1 on an error.")
    parser.add_argument("--out", type=output_dir, default=Path("runs/reproduce"), metavar="DIR",
                        help="output directory, created with its parents if missing (default: %(default)s)")
    parser.add_argument("--quick", action="store_true", help="small samples (for tests, < 20 s)")
    parser.add_argument("--strict", action="store_true",
                        help="exit 3 on a known disagreement too (a FAIL row marked 'known' in the table)")
    parser.add_argument("--workers", type=worker_count, default=None, metavar="N",
                        help="worker processes, 1 to the number of cores (default: all cores)")
    parser.add_argument("--executor", choices=("process", "serial", "dask", "ray"), default="process",
                        help="where sweeps run (default: %(default)s; dask and ray need their extras)")
    parser.add_argument("--scheduler", "--address", dest="scheduler", default=None, metavar="ADDRESS",
                        help="Dask scheduler or Ray cluster (HOST:PORT) address (with --executor dask or ray; "
                             "default: a local cluster)")
    parser.add_argument("--no-figures", action="store_true", help="skip the PNGs")
    return _reproduce_run


#: ``reproduce``'s exit code when the run finished but a claim of the table failed (the table says which);
#: distinct from an error (1, or 2 for a bad argument) and from Ctrl-C (130).
CLAIM_FAILED = 3


def _reproduce_run(args: argparse.Namespace) -> int:
    """Every failure is one ``error:`` line (exit 1 or 2); Ctrl-C exits 130 with one line; a finished run
    exits 0 when every claim passes and :data:`CLAIM_FAILED` (3) when one fails."""
    require("paper", f"{args._prog} reproduce")
    try:
        from .paper.analysis.executors import make_executor
        from .paper.reproduce import RESULTS, OutputError, check_outputs, print_report, reproduce

        if args.scheduler and args.executor not in ("dask", "ray"):
            raise SystemExit("error: --scheduler/--address needs --executor dask or ray")
        try:
            check_outputs(args.out, figures=not args.no_figures)
        except OutputError as err:
            raise SystemExit(f"error: --out {args.out}: {err}") from None
        try:
            executor = make_executor(args.executor, workers=args.workers, address=args.scheduler)
        except (ImportError, ValueError, OSError) as err:
            raise SystemExit(f"error: --executor {args.executor}: {_one_line(err)}") from None
        try:
            doc = reproduce(args.out, quick=args.quick, executor=executor, figures=not args.no_figures)
        except Exception as err:
            raise SystemExit(f"error: reproduce: {type(err).__name__}: {_one_line(err)}") from None
        finally:
            close = getattr(executor, "close", None)
            if close:
                close()
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    # The progress bars rewrite one line of stderr with carriage returns and leave it without a newline;
    # end it, so that the table starts on a line of its own where stdout and stderr share a log.
    if not sys.stderr.isatty():
        print(file=sys.stderr, flush=True)
    print_report(doc)
    print(f"results: {args.out / RESULTS}")
    failed = [row for row in doc["claims"] if not row["pass"]]
    counted = [row["what"] for row in failed if args.strict or not row.get("known")]
    known = [f"{row['what']} ({row['known']})" for row in failed if not args.strict and row.get("known")]
    if known:
        print(f"{len(known)} known disagreement(s), reported as FAIL: {'; '.join(known)}", file=sys.stderr)
    if counted:
        print(f"{len(counted)} claim(s) failed: {'; '.join(counted)} (exit {CLAIM_FAILED})", file=sys.stderr)
        return CLAIM_FAILED
    return 0


def _one_line(err: BaseException) -> str:
    """The last non-empty line of an error's message (where a remote traceback ends)."""
    lines = [line.strip() for line in str(err).splitlines() if line.strip()]
    return lines[-1] if lines else type(err).__name__


# ----------------------------------------------------------------------- demo
@subcommand("demo", help="a short paper-scene run: summary and DIR/sawtooth.png")
def _demo_args(parser: argparse.ArgumentParser) -> Runner:
    parser.description = ("Simulate the paper's scene (f0=g0=0.5, g1=0.7, K=k0=v=dt=1, d=1), print the mean "
                          "force, the sawtooth period and avalanche counts, and save DIR/sawtooth.png.")
    parser.add_argument("--out", type=output_dir, default=Path("runs/demo"), metavar="DIR",
                        help="output directory, created with its parents if missing (default: %(default)s)")
    parser.add_argument("--H", type=positive_int, default=1000, help="depth in cells (default: %(default)s)")
    parser.add_argument("--d", type=positive_int, default=1, help="width in cells (default: %(default)s)")
    parser.add_argument("--steps", type=positive_int, default=None,
                        help="steps to simulate (default: about 8 sawtooth cycles)")
    parser.add_argument("--seed", type=int, default=0, help="random seed (default: %(default)s)")
    return _demo_run


def _demo_run(args: argparse.Namespace) -> int:
    require("paper", f"{args._prog} demo")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from .engine import DragParams, Simulator
    from .engine.simulator import work_per_step
    from .paper.analysis.observables import mean_estimate, spanning_steps

    try:  # every input is checked before the run starts
        params = DragParams.paper(H=args.H, d=args.d)
        steps = args.steps or int(3 * params.period_estimate())
        work = steps * work_per_step(params, params.compression_per_step())
        if work > DEMO_MAX_WORK:
            raise ValueError(f"--steps {steps} with --H {args.H} --d {args.d} is estimated at {work:.3g} spring "
                             f"resets, more than the demo's {DEMO_MAX_WORK:.0e}; use fewer steps or springs")
        every = max(1, steps // 20000)
        sim = Simulator(params, seed=args.seed)
        args.out.mkdir(parents=True, exist_ok=True)
        run = sim.advance(steps, force_every=every)
    except (ValueError, OSError) as err:
        raise SystemExit(f"error: {err}") from None
    drops = spanning_steps(run.avalanches, params.n_springs)
    period = mean_estimate(np.diff(drops))
    st = run.stats
    print(f"scene: d={params.d}, H={params.H}, {steps} steps (dt={params.dt:g}), seed {args.seed}")
    print(f"mean force F = {st['force_sum'] / st['steps']:.6g}  (ambient {params.ambient_force:.6g}, "
          f"max {st['force_max']:.6g})")
    if period.n:
        print(f"sawtooth period T = {period.value:.6g} ± {period.stderr:.2g} steps over {period.n} cycles "
              f"(eq. 4 estimate {params.period_estimate():.6g})")
    else:
        print("sawtooth period: fewer than two system-spanning avalanches; run more --steps")
    print(f"avalanches: {int(st['avalanches'])} ({int(st['spanning'])} system-spanning), "
          f"{int(st['resets'])} spring resets, largest non-spanning size "
          f"{int(run.avalanches['size'][run.avalanches['size'] < params.n_springs].max(initial=0))}")
    fig, ax = plt.subplots(figsize=(7, 3))
    ax.plot(run.force_steps * params.dt, run.force, lw=0.7)
    ax.set(xlabel="t", ylabel="F(t)", title=f"Drag force, d={params.d}, H={params.H} (cf. Fig. 2b)")
    fig.tight_layout()
    path = args.out / "sawtooth.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    print(f"figure: {path}")
    return 0


# ---------------------------------------------------------------------- cache
@subcommand("cache", help="where the compiled kernels are cached; --warm compiles them, --clear deletes them")
def _cache_args(parser: argparse.ArgumentParser) -> Runner:
    parser.description = ("Show where numba keeps jam_env's compiled kernels (keyed by the package version and a "
                          "hash of its sources, so they never go stale) and how much space they take; --warm "
                          "compiles every kernel ahead (for images and CI: later processes then start without "
                          "compiling); --clear deletes them, e.g. before 'pip uninstall jam_env'.")
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--warm", action="store_true",
                       help="compile every kernel of gym.make, make_vec, Simulator, simulate now (13-14 s into an "
                            "empty cache on an idle 2-core machine, longer on a busy one)")
    group.add_argument("--clear", action="store_true", help="delete the cached kernels of every version")
    return _cache_run


def _cache_run(args: argparse.Namespace) -> int:
    import time

    from . import _cache

    print(f"this process: {_cache.CACHE_DIR or 'no cache (no writable directory)'}")
    if args.warm:
        if _cache.CACHE_DIR is None:
            raise SystemExit("error: no writable directory for the kernel cache; set JAM_ENV_CACHE_DIR")
        t0 = time.perf_counter()
        loaded = _loaded_count()
        compiled = _cache.warm()
        loaded = _loaded_count() - loaded
        print(f"warm: {compiled} kernels compiled, {loaded} loaded from the cache, in "
              f"{time.perf_counter() - t0:.1f} s")
    for root in _cache.roots():
        files = _cache.cache_files(root)
        if args.clear:
            print(f"{root}: deleted {_cache.clear(root)} files")
        elif root == _cache.default_root() or files:
            size = sum(p.stat().st_size for p in files)
            print(f"{root}: {len(files)} files, {size / 1e6:.1f} MB")
    return 0


def _loaded_count() -> int:
    """Kernels of this package loaded from the cache (cache hits) so far in this process."""
    from numba.core.registry import CPUDispatcher

    dispatchers = {id(value): value for name, module in list(sys.modules.items())
                   if module is not None and (name == "jam_env" or name.startswith("jam_env."))
                   for value in vars(module).values() if isinstance(value, CPUDispatcher)}
    return sum(sum(d.stats.cache_hits.values()) for d in dispatchers.values())


# ----------------------------------------------------------------------- main
#: How each entry point is invoked (the program name in usage lines and messages).
MODULE_PROG, SCRIPT_PROG = "python -m jam_env", "jam-env"


def build_parser(prog: str = MODULE_PROG) -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog=prog, description="JamDrag: the Kahng et al. (2001) granular drag model.")
    parser.set_defaults(_prog=prog)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name, (help_text, configure) in SUBCOMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        p.set_defaults(_run=configure(p))
    return parser


def main(argv: Sequence[str] | None = None, prog: str = MODULE_PROG) -> int:
    """``python -m jam_env``; ``prog`` names the program in usage lines and messages."""
    args = build_parser(prog).parse_args(argv)
    try:
        return int(args._run(args) or 0)
    except MissingExtraError as err:
        raise SystemExit(f"error: {err}") from None


def script_main(argv: Sequence[str] | None = None) -> int:
    """The installed ``jam-env`` command."""
    return main(argv, prog=SCRIPT_PROG)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
