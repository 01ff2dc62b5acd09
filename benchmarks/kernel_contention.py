"""Why a parallel step collapses beside a busy process: per-step latency of the batch kernels.

For each threading layer and setting given (each in a fresh process, since
numba picks its layer once), times single calls of the serial and the parallel
batch kernel on 256 sub-envs (neutral action), as the machine is and beside a
busy process (one core spinning, ends by itself), and prints the median and
90th percentile of the step latency and the process CPU time per step (CPU
above wall means threads spinning while they wait).

    python benchmarks/kernel_contention.py [--layers omp workqueue] [--chunksize 0 8] [--steps 300]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

from _busy import busy_process, load

CHILD = r"""
import json, os, sys, time
import numpy as np
import numba
import jam_env
from jam_env.engine import batch
n, steps, chunk = int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3])
out = {}
for name, parallel in (("serial", False), ("parallel", True)):
    venv = jam_env.JamDragVectorEnv(n, max_episode_steps=None, parallel=parallel)
    venv.reset(seed=0)
    a = np.zeros((n, venv.config.action_dim), np.float32)
    if parallel and chunk:
        numba.set_parallel_chunksize(chunk)
    for _ in range(20):
        venv.step(a)
    wall = []
    c0, w0 = time.process_time(), time.perf_counter()
    for _ in range(steps):
        t = time.perf_counter()
        venv.step(a)
        wall.append(time.perf_counter() - t)
    c1, w1 = time.process_time(), time.perf_counter()
    wall.sort()
    out[name] = {"median_ms": 1e3 * wall[len(wall) // 2], "p90_ms": 1e3 * wall[int(0.9 * len(wall))],
                 "cpu_per_wall": (c1 - c0) / (w1 - w0), "env_steps_per_s": n * steps / (w1 - w0)}
out["layer"] = numba.threading_layer()
print("RESULT " + json.dumps(out))
"""


def run(layer: str, chunk: int, n: int, steps: int, extra_env: dict[str, str]) -> dict:
    env = {**os.environ, "NUMBA_THREADING_LAYER": layer, **extra_env}
    res = subprocess.run([sys.executable, "-c", CHILD, str(n), str(steps), str(chunk)], env=env, capture_output=True,
                         text=True, check=True)
    return json.loads([s for s in res.stdout.splitlines() if s.startswith("RESULT ")][-1][7:])


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--layers", nargs="+", default=["omp", "workqueue"])
    parser.add_argument("--chunksize", type=int, nargs="+", default=[0], help="0: numba's static split")
    parser.add_argument("--omp-passive", action="store_true", help="also omp with OMP_WAIT_POLICY=passive")
    parser.add_argument("--num-envs", type=int, default=256)
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--busy-seconds", type=float, default=300.0)
    args = parser.parse_args(argv)
    configs = [(layer, chunk, {}) for layer in args.layers for chunk in args.chunksize]
    if args.omp_passive:
        configs.append(("omp", 0, {"OMP_WAIT_POLICY": "passive"}))
    print(f"before: {load()}\n")
    print("| machine | layer | chunksize | kernel | median ms/step | p90 ms/step | CPU / wall | env steps/s |")
    print("|---|---|---:|---|---:|---:|---:|---:|")

    def table(label):
        for layer, chunk, extra in configs:
            r = run(layer, chunk, args.num_envs, args.steps, extra)
            name = r["layer"] + (" (" + ", ".join(f"{k}={v}" for k, v in extra.items()) + ")" if extra else "")
            for kernel in ("serial", "parallel"):
                k = r[kernel]
                print(f"| {label} | {name} | {chunk or 'static'} | {kernel} | {k['median_ms']:.3f} | "
                      f"{k['p90_ms']:.3f} | {k['cpu_per_wall']:.2f} | {k['env_steps_per_s']:.3g} |", flush=True)

    table("as it is")
    with busy_process(args.busy_seconds) as spinning:
        table("one busy process")
        if not spinning():
            print("WARNING: the busy process ended early")
    print(f"\nafter: {load()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
