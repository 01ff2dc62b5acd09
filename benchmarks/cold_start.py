"""Time to first use: fresh processes with an empty kernel cache, after ``cache --warm``, and warm.

Each case runs in a new Python process whose ``JAM_ENV_CACHE_DIR`` is a fresh
temporary directory (cold: every kernel the case needs is compiled), one that
``python -m jam_env cache --warm`` filled (after warm: it should compile nothing;
the table counts the kernels it compiled), or one that an identical earlier
process filled (warm: kernels are loaded from the cache).  ``--busy`` runs
everything beside a bounded busy process (one core kept spinning).
Cases (times exclude the interpreter's own start-up, include ``import jam_env``):

* ``import``: ``import jam_env``;
* ``make``: ``gym.make("JamDrag-v0")`` + ``reset`` + first ``step``;
* ``make_vec``: ``gym.make_vec("JamDrag-v0", num_envs=256)`` + ``reset`` + first ``step``
  (the default ``parallel="auto"`` starts on the serial kernel);
* ``make_vec+trial``: the same and 30 more steps, so that the default's first
  kernel trial has run (and compiled) the parallel kernel too;
* ``simulate``: ``jam_env.simulate(jam_env.DragParams.paper(), 10**5)``.

    python benchmarks/cold_start.py [--repeats 1] [--cases make make_vec ...] [--busy]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _busy import busy_process  # noqa: E402

CASES = {
    "import": "",
    "make": ("env = gym.make(TASK); env.reset(seed=0); "
             "env.step(np.zeros(env.action_space.shape, np.float32))"),
    "make_vec": ("env = gym.make_vec(TASK, num_envs=256); env.reset(seed=0); "
                 "env.step(np.zeros(env.action_space.shape, np.float32))"),
    "make_vec+trial": ("env = gym.make_vec(TASK, num_envs=256); env.reset(seed=0)\n"
                       "for _ in range(31): env.step(np.zeros(env.action_space.shape, np.float32))"),
    "simulate": "jam_env.simulate(jam_env.DragParams.paper(), 10**5)",
}

CHILD = """
import time
w0, c0 = time.perf_counter(), time.process_time()
import gymnasium as gym
import numpy as np
import jam_env
w1, c1 = time.perf_counter(), time.process_time()
{body}
w2, c2 = time.perf_counter(), time.process_time()
import json
from jam_env import _cache
print("RESULT " + json.dumps({{"import": w1 - w0, "total": w2 - w0, "cpu": c2 - c0,
                              "compiled": _cache._compiled_count()}}))
"""


def run_case(case: str, cache_dir: str, task: str = "JamDrag-v0") -> dict[str, float]:
    env = {**os.environ, "JAM_ENV_CACHE_DIR": cache_dir}
    body = CASES[case].replace("TASK", repr(task))
    out = subprocess.run([sys.executable, "-c", CHILD.format(body=body)], env=env, capture_output=True,
                         text=True, check=True)
    line = [s for s in out.stdout.splitlines() if s.startswith("RESULT ")][-1]
    return json.loads(line[len("RESULT "):])


def warm_cache(cache_dir: str) -> float:
    """``python -m jam_env cache --warm`` into ``cache_dir``; returns its wall seconds."""
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "jam_env", "cache", "--warm"], capture_output=True, text=True, check=True,
                   env={**os.environ, "JAM_ENV_CACHE_DIR": cache_dir})
    return time.perf_counter() - t0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=1, help="fresh processes per case and cache state")
    parser.add_argument("--cases", nargs="+", default=list(CASES), choices=list(CASES))
    parser.add_argument("--busy", action="store_true", help="beside a bounded busy process (one core spinning)")
    parser.add_argument("--task", default="JamDrag-v0",
                        help="registered task of the make and make_vec cases (JamDragStroke-v0: the previous default)")
    args = parser.parse_args(argv)
    one, five, _ = os.getloadavg()
    print(f"load average before: {one:.2f} (1 min), {five:.2f} (5 min); {os.cpu_count()} cores"
          f"{'; beside one busy process' if args.busy else ''}\n")
    with tempfile.TemporaryDirectory() as tmp, (busy_process(3600) if args.busy else contextlib.nullcontext()):
        warmed = [os.path.join(tmp, f"warmed-{r}") for r in range(args.repeats)]
        seconds = [warm_cache(path) for path in warmed]
        print(f"`cache --warm` into an empty cache: {statistics.median(seconds):.1f} s (median of "
              f"{args.repeats})\n")
        print("| case | cold: wall s | cold: CPU s | after `cache --warm`: wall s | compiled | warm: wall s "
              "| warm: CPU s |")
        print("|---|---:|---:|---:|---:|---:|---:|")
        for case in args.cases:
            cold, after, warm = [], [], []
            for r in range(args.repeats):
                cache = os.path.join(tmp, f"{case}-{r}")
                cold.append(run_case(case, cache, args.task))  # empty cache: compiles
                warm.append(run_case(case, cache, args.task))  # the same process again: loads
                after.append(run_case(case, warmed[r], args.task))  # compiles only what cache --warm missed
            med = {name: {k: statistics.median(x[k] for x in runs) for k in ("total", "cpu", "compiled")}
                   for name, runs in (("cold", cold), ("after", after), ("warm", warm))}
            print(f"| {case} | {med['cold']['total']:.2f} | {med['cold']['cpu']:.2f} | {med['after']['total']:.2f} "
                  f"| {max(x['compiled'] for x in after)} | {med['warm']['total']:.2f} | {med['warm']['cpu']:.2f} |",
                  flush=True)
    one, five, _ = os.getloadavg()
    print(f"\nload average after: {one:.2f} (1 min), {five:.2f} (5 min)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
