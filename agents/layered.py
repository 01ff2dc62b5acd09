"""Layered beds at the engine level: how the grains change over at a boundary (docs/model.md, "A layered bed").

``changeover`` holds a constant ``K`` while the cylinder crosses one boundary, from ``k0 = 1`` (the scene's
own) to ``k0_new``, and measures how far past the boundary (cells of relative advance) the collective
stiffness ``k_t`` has made half and 95% of its change.  A spring meets the new layer only when it
resets, so ``k_t`` lags behind the layer at the cylinder: that lag is what separates "the medium at the
cylinder" (``Simulator.medium_k0``) from "the medium the holder feels" (``Simulator.k_t``), and it is the
first thing a controller that tracks the medium has to live with.

``python -m agents.layered --out runs/layered`` writes ``changeover.md`` and ``changeover.json``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np

from jam_env import DragParams, Simulator

from .cli import tool_main

#: Where the boundary lies (cells of relative advance): past the start-up transient of the relaxed springs.
BOUNDARY = 50.0


@dataclass(frozen=True)
class Changeover:
    """One holder's crossing of one boundary, over seeds (cells of relative advance past the boundary)."""

    K: float
    k0_new: float
    half: float  #: mean advance until k_t made half its change
    most: float  #: mean advance until it made 95% of it
    half_spread: tuple[float, float]  #: smallest and largest over the seeds
    most_spread: tuple[float, float]
    seeds: int


def changeover(params: DragParams, K: float, k0_new: float, seeds: int, dt: float = 0.01,
               piece: int = 5, limit: float = 400.0) -> Changeover:
    """Cross one boundary from ``params.k0`` to ``k0_new`` at constant ``K`` (``v = params.v``, steps of ``dt``),
    looking at ``k_t`` every ``piece`` steps; ``limit``: the most cells past the boundary (``nan`` if not reached)."""
    old, new = params.k_t, k0_new * params.depth_sum
    half, most = [], []
    for seed in range(seeds):
        sim = Simulator(params, seed=seed, layers=[(BOUNDARY, k0_new)])
        x_half = x_most = float("nan")
        while sim.position < BOUNDARY + limit:
            sim.advance(piece, K=K, dt=dt, force_every=0, record_avalanches=False)
            done = (sim.k_t - old) / (new - old)
            if np.isnan(x_half) and done >= 0.5:
                x_half = sim.position - BOUNDARY
            if done >= 0.95:
                x_most = sim.position - BOUNDARY
                break
        half.append(x_half)
        most.append(x_most)
    return Changeover(K, k0_new, float(np.mean(half)), float(np.mean(most)), (min(half), max(half)),
                      (min(most), max(most)), seeds)


def changeover_table(rows: Sequence[Changeover], params: DragParams) -> str:
    """The Markdown table of ``rows``."""
    lines = [f"Scene d={params.d}, H={params.H} (k_t = {params.k_t:g} at k0 = {params.k0:g}); boundary at "
             f"{BOUNDARY:g} cells of relative advance; means over {rows[0].seeds} seeds, [smallest, largest].", "",
             "| K | K/k_t | k0 after | advance to half of the k_t change (cells) | to 95% (cells) |",
             "| --- | --- | --- | --- | --- |"]
    for r in rows:
        lines.append(f"| {r.K:g} | {r.K / params.k_t:.3g} | {r.k0_new:.3g} | {r.half:.3f} "
                     f"[{r.half_spread[0]:.3f}, {r.half_spread[1]:.3f}] | {r.most:.3f} "
                     f"[{r.most_spread[0]:.3f}, {r.most_spread[1]:.3f}] |")
    return "\n".join(lines) + "\n"


@tool_main("python -m agents.layered")
def main(argv: Sequence[str] | None = None) -> int:
    """``python -m agents.layered``: the change-over at a boundary, for several holders."""
    import argparse

    from .cli import check_out_dir, write_json_atomic, write_text_atomic

    parser = argparse.ArgumentParser(
        prog="python -m agents.layered",
        description="How far past a layer boundary the grains' collective stiffness k_t changes over, for constant "
                    "holders K (engine level; docs/model.md, 'A layered bed').")
    parser.add_argument("--out", default="runs/layered", help="output directory (default: %(default)s)")
    parser.add_argument("--H", type=int, default=100, help="depth of the scene (default: %(default)s, JamDrag-v0's)")
    parser.add_argument("--K", type=float, nargs="+", default=[100.0, 422.0, 2000.0, 10000.0],
                        help="holders (default: %(default)s: JamDrag-v0's softest, its best single constant, and "
                             "two stiff ones)")
    parser.add_argument("--k0-new", type=float, nargs="+", default=[3.0, 1 / 3],
                        help="k0 of the layer after the boundary (the scene's is 1; default: %(default)s)")
    parser.add_argument("--seeds", type=int, default=6, help="seeds per cell (default: %(default)s)")
    args = parser.parse_args(argv)
    if args.seeds < 1 or args.H < 1:
        parser.error("--seeds and --H must be at least 1")
    if not all(k > 0 for k in args.K + args.k0_new) or any(k == 1.0 for k in args.k0_new):
        parser.error("--K and --k0-new must be positive, and --k0-new other than the scene's 1")
    out = check_out_dir(parser, args.out)
    params = DragParams.paper(H=args.H)
    rows = []
    for K in args.K:
        for k0_new in args.k0_new:
            rows.append(changeover(params, K, k0_new, args.seeds))
            print(f"K={K:g}, k0 1 -> {k0_new:.3g}: half {rows[-1].half:.3f}, 95% {rows[-1].most:.3f} cells",
                  flush=True)
    text = changeover_table(rows, params)
    out.mkdir(parents=True, exist_ok=True)
    write_text_atomic(out / "changeover.md", text)
    write_json_atomic(out / "changeover.json", [asdict(r) for r in rows], indent=1)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
