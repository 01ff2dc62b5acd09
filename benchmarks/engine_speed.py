"""Engine speed: fast event-driven engine vs the numba reference transcription.

Runs the paper's d=1, H=1000 scene for a number of sawtooth cycles with each
engine (same seed, so both do identical physics), after a warm-up call that
compiles the kernels, and prints simulated steps per second, their ratio and
nanoseconds per spring reset.  Each figure is the best of ``--repeats`` runs,
for both engines alike, since these machines are noisy.

    python benchmarks/engine_speed.py [--cycles 100] [--reference-cycles 5] [--repeats 3]
"""

from __future__ import annotations

import argparse
import time

from jam_env import DragParams, Simulator


def timed_run(params, engine, n_steps, force_every, record, repeats, layers=None):
    """Best of ``repeats`` timings of the same run (same seed, so the same physics each time)."""
    best = float("inf")
    for _ in range(repeats):
        sim = Simulator(params, seed=1, engine=engine, layers=layers)
        sim.advance(10, force_every=force_every, record_avalanches=record)  # compile / warm caches
        start = time.perf_counter()
        out = sim.advance(n_steps, force_every=force_every, record_avalanches=record)
        best = min(best, time.perf_counter() - start)
    return best, out


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--H", type=int, default=1000, help="depth of the paper scene (default 1000)")
    parser.add_argument("--cycles", type=int, default=100, help="sawtooth cycles for the fast engine")
    parser.add_argument("--reference-cycles", type=int, default=5,
                        help="cycles for the reference engine (it costs O(N) per step)")
    parser.add_argument("--repeats", type=int, default=3, help="timings per measurement; the best is kept")
    parser.add_argument("--layers", type=int, default=63, choices=range(0, 64), metavar="0..63",
                        help="also time the fast engine on a layered bed of this many layers after the scene's "
                             "own, k0 alternating 4 and 0.25 (the stiffest and the softest), spread evenly over "
                             "the run so that it crosses all of them (0: not timed; default 63, the most)")
    args = parser.parse_args(argv)

    params = DragParams.paper(H=args.H)
    # Measure the period once, so that both engines run whole cycles.
    probe = Simulator(params, seed=1).advance(int(5 * params.period_estimate()), force_every=0)
    period = probe.n_steps / max(probe.stats["spanning"], 1)
    rows = []
    for engine, cycles in (("reference", args.reference_cycles), ("fast", args.cycles)):
        n_steps = int(cycles * period)
        for label, force_every, record in (("records + force every step", 1, True),
                                          ("nothing recorded", 0, False)):
            if engine == "reference" and not record:
                continue
            seconds, out = timed_run(params, engine, n_steps, force_every, record, args.repeats)
            rows.append((engine, label, n_steps, seconds, out.stats["resets"], out.stats["spanning"]))
    if args.layers:  # the run's relative advance is about v*dt per step: one layer per 1/(layers+1) of it
        n_steps = int(args.cycles * period)
        layers = [((i + 1) * n_steps * params.v * params.dt / (args.layers + 1), 4.0 if i % 2 == 0 else 0.25)
                  for i in range(args.layers)]
        seconds, out = timed_run(params, "fast", n_steps, 0, False, args.repeats, layers)
        layered = ("fast", f"layered, {args.layers} layers", n_steps, seconds, out.stats["resets"],
                   out.stats["spanning"])
    print(f"paper scene d=1 H={args.H}, measured period {period:.0f} steps")
    print(f"{'engine':<10} {'recording':<28} {'steps':>12} {'seconds':>9} {'steps/s':>12} "
          f"{'ns/reset':>9} {'cycles':>7}")
    for engine, label, n_steps, seconds, resets, spanning in rows:
        print(f"{engine:<10} {label:<28} {n_steps:>12d} {seconds:>9.3f} {n_steps / seconds:>12.3e} "
              f"{1e9 * seconds / max(resets, 1):>9.1f} {spanning:>7.0f}")
    ref_rate = rows[0][2] / rows[0][3]
    for _engine, label, n_steps, seconds, *_ in rows[1:]:
        print(f"speed-up of fast ({label}) over reference: {n_steps / seconds / ref_rate:,.0f}x")
    if args.layers:
        engine, label, n_steps, seconds, resets, spanning = layered
        print(f"{engine:<10} {label:<28} {n_steps:>12d} {seconds:>9.3f} {n_steps / seconds:>12.3e} "
              f"{1e9 * seconds / max(resets, 1):>9.1f} {spanning:>7.0f}")
        uniform = rows[-1]
        print(f"cost per reset of the layered bed over the uniform one (nothing recorded): "
              f"{(seconds / max(resets, 1)) / (uniform[3] / max(uniform[4], 1)):.2f}x")


if __name__ == "__main__":
    main()
