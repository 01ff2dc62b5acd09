"""Fig. 2d: ``F/d ~ H^2`` over a (d, K, H) sweep (``fig2d_mean_force.png``).

The same sweep's cycle lengths give the Fig. 2e inset (``fig2e_inset_period``).
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np

from ..analysis.observables import loglog_slope, mean_estimate
from ..experiment import Figure, Findings, claim, depth_span, paper_params


class MeanForce(Figure):
    """Fig. 2d: ``F/d ~ H^2`` for d = 1 and 5 (the sweep also runs K = 5 for the period's collapse)."""

    name = "2d"
    png = "fig2d_mean_force.png"
    claims = (
        claim("mean_force_slope", "2d", "slope of log(F/d) vs log H", paper=2.0, tol=0.03, kind="abs"),
    )
    d_values = (1, 5)
    K_values = (1.0, 5.0)

    def tasks(self, budget):
        return [self.task((d, K, H), "cycles", seed=100 + seed, params=paper_params(d=d, K=K, H=H),
                          length=budget.sweep_length)
                for d in self.d_values for K in self.K_values for H in budget.sweep_H
                for seed in range(budget.seeds)]

    @classmethod
    def sweep(cls, found: Findings) -> Iterator[tuple[int, float, int, list[dict[str, Any]]]]:
        """``(d, K, H, runs)`` for every point of the sweep, in a fixed order."""
        for d in cls.d_values:
            for K in cls.K_values:
                for H in found.budget.sweep_H:
                    yield d, K, H, found.runs[(cls.name, d, K, H)]

    def analyse(self, found):
        rows = []
        for d, K, H, runs in self.sweep(found):
            fbar = mean_estimate([r["force_mean"] for r in runs])
            rows.append({"d": d, "K": K, "H": H, "F_over_d": fbar.value / d, "F_err": fbar.stderr / d,
                         "n_runs": len(runs)})
        found.data[self.name] = rows
        k1 = [r for r in rows if r["K"] == 1.0]
        fs = loglog_slope([r["H"] for r in k1], [r["F_over_d"] for r in k1], [r["F_err"] for r in k1])
        fs_d = {f"d={d}": loglog_slope(*zip(*[(r["H"], r["F_over_d"], r["F_err"]) for r in k1
                                              if r["d"] == d])).value
                for d in self.d_values}
        found.entries["mean_force_slope"] = {**fs.as_dict(), "n": sum(r["n_runs"] for r in k1), "n_points": fs.n,
                                             "per_d": fs_d, "H": list(found.budget.sweep_H), "K": 1.0}

    def plot(self, found, plt):
        rows = found.data[self.name]
        fig, ax = plt.subplots(figsize=(5, 4))
        for d, marker in zip(self.d_values, "os"):
            sel = [r for r in rows if r["d"] == d and r["K"] == 1.0]
            ax.errorbar([r["H"] for r in sel], [r["F_over_d"] for r in sel], [r["F_err"] for r in sel],
                        fmt=marker, mfc="none", label=f"d={d}")
        fs = found.entries["mean_force_slope"]
        hh = depth_span(rows)
        ax.plot(hh, np.exp(fs["intercept"]) * hh ** fs["value"], "k-", lw=0.8, label=f"slope {fs['value']:.3f}")
        ax.set(xscale="log", yscale="log", xlabel="H", ylabel=r"$\bar F/d$", title="Fig. 2d")
        ax.legend()
        return fig
