"""Profile PPO training: share of wall time spent inside the environment, and training steps per second.

Target: the environment takes at most 10% of PPO's training wall time.  The env
time is measured around the SB3 adapter's ``reset``/``step_wait`` (everything the
native vector env does); the rest is the policy's forward passes, rollout
buffer, and the gradient updates.

    python benchmarks/ppo_profile.py --timesteps 20480 --control stiffness velocity
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from agents.train_ppo import train  # noqa: E402

TARGET_SHARE = 0.10


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--timesteps", type=int, default=20_480)
    parser.add_argument("--control", nargs="+", default=["stiffness", "velocity"])
    parser.add_argument("--threads", type=int, default=1, help="torch threads")
    args = parser.parse_args()
    rows = []
    for control in args.control:
        with tempfile.TemporaryDirectory() as tmp:
            # A short warm-up run compiles the kernels, so that JIT time is not charged to the env.
            train(out=Path(tmp) / "warm", timesteps=1, control=control, progress=False,
                  torch_threads=args.threads)
            r = train(out=Path(tmp) / "run", timesteps=args.timesteps, control=control, progress=True,
                      torch_threads=args.threads, checkpoint_every=10**12)
        rows.append((control, r))
    print(f"\n{'control':10s} {'steps':>8s} {'wall s':>8s} {'env s':>8s} {'env share':>10s} {'steps/s':>9s}")
    ok = True
    for control, r in rows:
        share = r["env_share"]
        ok &= share <= TARGET_SHARE
        print(f"{control:10s} {r['num_timesteps']:8d} {r['wall_seconds']:8.1f} {r['env_seconds']:8.1f} "
              f"{100 * share:9.1f}% {r['steps_per_second']:9.0f}")
    print(f"target: env share <= {100 * TARGET_SHARE:.0f}%: {'met' if ok else 'NOT met'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
