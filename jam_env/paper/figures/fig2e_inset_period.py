"""Fig. 2e inset: ``TK/d ~ H^2``, one curve for K = 1, 5 and d = 1, 5.

No simulations of its own: the cycle lengths come from the Fig. 2d sweep (``fig2d_mean_force``),
and the inset is drawn into ``fig2e_power_spectrum.png``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ...engine import DragParams
from ..analysis.observables import loglog_slope, mean_estimate
from ..experiment import Figure, Findings, claim, depth_span, inset
from .fig2d_mean_force import MeanForce


class Period(Figure):
    """Fig. 2e inset: the sawtooth period collapses as ``TK/d ~ H^2``; also its ratio to eq. 4."""

    name = "2e_inset"
    claims = (
        claim("period_slope", "2e inset", "slope of log(TK/d) vs log H", paper=1.98, tol=0.03, kind="abs"),
    )

    def analyse(self, found):
        rows = []
        for d, K, H, runs in MeanForce.sweep(found):
            per = mean_estimate([np.mean(r["intervals"]) for r in runs if r["intervals"].size])
            n_cycles = int(sum(r["intervals"].size for r in runs))
            t4 = DragParams.paper(d=d, K=K, H=H).period_estimate()
            rows.append({"d": d, "K": K, "H": H, "TK_over_d": per.value * K / d, "T_err": per.stderr * K / d,
                         "T_over_T4": per.value / t4, "n_runs": len(runs), "n_cycles": n_cycles})
        found.data[self.name] = rows
        ps = loglog_slope([r["H"] for r in rows], [r["TK_over_d"] for r in rows], [r["T_err"] for r in rows])
        found.entries["period_slope"] = {**ps.as_dict(), "n": sum(r["n_runs"] for r in rows), "n_points": ps.n,
                                         "n_cycles": sum(r["n_cycles"] for r in rows),
                                         "H": list(found.budget.sweep_H), "collapsed_over": "K=1,5; d=1,5"}
        found.entries["period_over_eq4"] = mean_estimate([r["T_over_T4"] for r in rows]).as_dict()

    @classmethod
    def draw_inset(cls, ax: Any, found: Findings) -> None:
        """The inset, into the axes ``ax`` of Fig. 2e."""
        import matplotlib.ticker

        ps = found.entries["period_slope"]
        ins = inset(ax, [0.6, 0.6, 0.37, 0.35], f"TK/d vs H, slope {ps['value']:.3f}")
        rows = found.data[cls.name]
        for (d, K), m in zip(((1, 1.0), (1, 5.0), (5, 1.0), (5, 5.0)), "os^v"):
            sel = [x for x in rows if x["d"] == d and x["K"] == K]
            ins.loglog([x["H"] for x in sel], [x["TK_over_d"] for x in sel], m, mfc="none", ms=3)
        hh = depth_span(rows)
        ins.loglog(hh, np.exp(ps["intercept"]) * hh ** ps["value"], "k:", lw=0.8)
        ins.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
