"""Work-precision benchmark: run time against error for every accuracy knob.

Usage: ``python benchmarks/work_precision.py [--out DIR] [--quick]``

Scene: the paper's, d=1, H=1000, f0=g0=0.5, g1=0.7, K=k0=v=1.  Observables:
the sawtooth period T (mean interval between system-spanning avalanches, in
time units), the mean drag force F (Fig. 2d) and the avalanche exponent tau
(``powerlaw``, KS xmin, Fig. 3a).  Each setting's relative error is measured
against a high-fidelity reference run (fast engine, exact loading, v*dt = 0.1,
many cycles) and reported with its sampling floor ``1.96*sqrt(s_k^2 + s_ref^2)``
(s = standard error, as in DiffEqDevTools' WorkPrecision diagrams): an error
below its floor is indistinguishable from zero at that sample size.

Knobs:

* ``v*dt`` - loading per step (fast engine, exact loading);
* ``eq. 3`` - ``DragParams(exact=False)``, the k_t >> K loading, same v*dt values;
* ``reference engine`` - the step-by-step paper transcription (same physics,
  same avalanche sequence for the same seed, O(N) per step);
* ``run length`` - cycles simulated at v*dt = 1 (the statistical knob);
* floating point - the engines keep float64 state only; there is no cheaper
  state to trade, so this knob has a single setting and no line.

Seconds are wall time of the simulations alone (fits excluded), summed over
the realisations of a setting, after a warm-up call that loads the compiled
kernels.  Writes ``DIR/work_precision.png`` and ``DIR/work_precision.md``.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from tqdm import tqdm  # noqa: E402

from jam_env import DragParams, Simulator  # noqa: E402
from jam_env.paper.analysis.powerlaw_fit import fit_power_law  # noqa: E402

CYCLE_T4 = 0.39  # measured period / eq. 4 estimate (docs/reproduce.md), used only to size runs


def measure(params: DragParams, engine: str, cycles: float, seeds: int, chunks: int = 8,
            xmin: int | None = None) -> dict:
    """Run ``seeds`` realisations of about ``cycles`` cycles each; observables with standard errors."""
    n_total = int(cycles * CYCLE_T4 * params.period_estimate() / params.dt)
    per_chunk = max(1, n_total // chunks)
    seconds, intervals, fbars, sizes = 0.0, [], [], []
    for seed in range(seeds):
        sim = Simulator(params, seed=1000 + seed, engine=engine)
        spans = []
        for _ in range(chunks):
            t0 = time.perf_counter()
            r = sim.advance(per_chunk, force_every=0)
            seconds += time.perf_counter() - t0
            fbars.append(r.stats["force_sum"] / r.stats["steps"])
            a = r.avalanches
            span = a["size"] == params.n_springs
            spans.append(a["step"][span])
            sizes.append(a["size"][~span])
        steps = np.concatenate(spans)
        intervals.append(np.diff(steps) * params.dt)
    iv = np.concatenate(intervals)
    fb = np.asarray(fbars)
    s = np.concatenate(sizes)
    fit = fit_power_law(s, xmin=xmin) if np.count_nonzero(s >= (xmin or 1)) > 50 else None
    return {"seconds": seconds,
            "T": (float(iv.mean()), float(iv.std(ddof=1) / math.sqrt(iv.size)), int(iv.size)),
            "F": (float(fb.mean()), float(fb.std(ddof=1) / math.sqrt(fb.size)), int(fb.size)),
            "tau": (fit.tau, fit.stderr, fit.n_tail) if fit else (math.nan, math.nan, 0),
            "xmin": fit.xmin if fit else None}


def rel_error(m: dict, ref: dict, key: str) -> tuple[float, float]:
    (v, s, _), (rv, rs, _) = m[key], ref[key]
    return abs(v - rv) / abs(rv), 1.96 * math.hypot(s, rs) / abs(rv)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, default=Path("runs/work_precision"), help="output directory")
    ap.add_argument("--quick", action="store_true", help="fewer cycles and settings (a smoke run)")
    args = ap.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    base = DragParams.paper()
    q = args.quick
    seeds = 2 if q else 4
    cyc = 10 if q else 60
    settings = [("reference run", base.replace(dt=0.1), "fast", 100 if q else 1000)]
    for vdt in ((1, 100, 3000) if q else (1, 10, 100, 300, 1000, 3000)):
        settings.append((f"v*dt={vdt:g}", base.replace(dt=float(vdt)), "fast", cyc))
    for vdt in ((1, 100) if q else (1, 10, 100, 1000)):
        settings.append((f"eq. 3, v*dt={vdt:g}", base.replace(dt=float(vdt), exact=False), "fast", cyc))
    for vdt in ((100,) if q else (10, 100, 1000)):
        settings.append((f"reference engine, v*dt={vdt:g}", base.replace(dt=float(vdt)), "reference",
                         4 if q else 12))
    for c in ((3, 30) if q else (3, 10, 30, 100, 300)):
        settings.append((f"run length {c} cycles", base, "fast", c))

    for engine in ("fast", "reference"):  # load the compiled kernels before timing
        Simulator(DragParams.paper(H=10), engine=engine).advance(100)
    results = {}
    xmin = None  # the reference run's KS xmin, then fixed, so that tau errors are not xmin jumps
    for label, p, engine, cycles in tqdm(settings, desc="work-precision", file=sys.stderr):
        results[label] = measure(p, engine, cycles, seeds, xmin=xmin)
        xmin = results[label]["xmin"] if xmin is None else xmin
    ref = results.pop("reference run")

    knobs = {"v*dt (fast, exact)": [k for k in results if k.startswith("v*dt")],
             "eq. 3 loading (exact=False)": [k for k in results if k.startswith("eq. 3")],
             "reference engine": [k for k in results if k.startswith("reference engine")],
             "run length (v*dt=1)": [k for k in results if k.startswith("run length")]}
    obs = (("T", "period T"), ("F", "mean force F"), ("tau", "exponent tau"))
    fig, axes = plt.subplots(1, 3, figsize=(13, 4.2))
    for ax, (key, name) in zip(axes, obs):
        for (knob, labels), color in zip(knobs.items(), ("C0", "C1", "C2", "C3")):
            err = [rel_error(results[k], ref, key) for k in labels]
            secs = [results[k]["seconds"] for k in labels]
            ax.loglog([max(e, 1e-7) for e, _ in err], secs, "o-", color=color, label=knob)
            ax.loglog([f for _, f in err], secs, "|", color=color, ms=12, alpha=0.6)
        ax.set(xlabel=f"relative error of {name}", ylabel="seconds", title=name)
    axes[0].legend(fontsize=7, title="| = sampling floor", title_fontsize=7)
    fig.suptitle("Work-precision, d=1, H=1000 (float64 only: the engines offer no cheaper state)")
    fig.tight_layout()
    fig.savefig(args.out / "work_precision.png", dpi=110)

    lines = [f"Reference: fast engine, exact loading, v*dt=0.1, {ref['T'][2]} cycles: "
             f"T = {ref['T'][0]:.1f} ± {ref['T'][1]:.1f}, F = {ref['F'][0]:.1f} ± {ref['F'][1]:.1f}, "
             f"tau = {ref['tau'][0]:.3f} ± {ref['tau'][1]:.3f} (KS xmin = {ref['xmin']}, then fixed for all). "
             "Errors are relative; the floor is 1.96·sqrt(s² + s_ref²)/|ref|. "
             "The state is float64 only (no cheaper precision exists to compare).", "",
             "| setting | dU/span | seconds | cycles | err T (floor) | err F (floor) | err tau (floor) |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for labels in knobs.values():
        for k in labels:
            m = results[k]
            p = [s for s in settings if s[0] == k][0][1]
            cells = []
            for key, _ in obs:
                e, f = rel_error(m, ref, key)
                cells.append(f"{e:.1e} ({f:.1e})" + (" *" if e > f else ""))
            lines.append(f"| {k} | {p.compression_per_step() / p.theta_span:.0e} | {m['seconds']:.3f} | "
                         f"{m['T'][2]} | " + " | ".join(cells) + " |")
    lines.append("")
    lines.append("`*`: error above its sampling floor (a real bias at this sample size).")
    table = "\n".join(lines)
    (args.out / "work_precision.md").write_text(table + "\n")
    print(table)
    print(f"\nfigure: {args.out / 'work_precision.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
