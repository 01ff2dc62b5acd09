"""Fig. 2e: the force's power spectrum falls as ``f^-2`` and peaks at ``1/T`` (``fig2e_power_spectrum.png``,
with the period inset of ``fig2e_inset_period``)."""

from __future__ import annotations

import numpy as np

from ..analysis.observables import mean_estimate
from ..experiment import Figure, claim, paper_params
from .fig2e_inset_period import Period


class PowerSpectrum(Figure):
    """Fig. 2e: the force's power spectrum falls as ``f^-2`` and peaks at ``1/T``; inset from Fig. 2d's sweep."""

    name = "2e"
    png = "fig2e_power_spectrum.png"
    claims = (
        claim("psd_tail_exponent", "2e", "PSD tail exponent", paper=-2.0, tol=0.15, kind="abs"),
        claim("psd_peak_times_period", "2e", "largest PSD peak x T", paper=1.0, tol=0.05, kind="abs"),
    )

    def tasks(self, budget):
        return [self.task((), "psd", params=paper_params(), seed=200 + seed, length=budget.psd_length,
                          force_every=10) for seed in range(budget.seeds)]

    def analyse(self, found):
        runs = found.runs[(self.name,)]
        found.data[self.name] = runs
        first = runs[0]
        found.entries["psd_tail_exponent"] = mean_estimate(
            [r["tail"] for r in runs],
            fit_range_times_T=[first["fit_range"][0] * first["T"], first["fit_range"][1] * first["T"]]).as_dict()
        found.entries["psd_peak_times_period"] = mean_estimate(
            [r["peak_times_T"] for r in runs], bin_width_times_T=first["resolution_times_T"]).as_dict()

    def plot(self, found, plt):
        runs = found.data[self.name]
        fig, ax = plt.subplots(figsize=(5, 4))
        r = runs[0]
        psd_mean = np.mean([x["psd"] for x in runs], axis=0)
        ax.loglog(r["freq"], psd_mean, lw=0.6)
        lo, hi = r["fit_range"]
        mid = np.sqrt(lo * hi)
        ref = np.interp(mid, r["freq"], psd_mean)
        ax.loglog([lo, hi], [ref * (lo / mid) ** -2, ref * (hi / mid) ** -2], "k--", lw=0.8, label=r"$f^{-2}$")
        ax.axvline(1.0 / r["T"], color="r", lw=0.6, ls=":", label="1/T")
        ax.set(xlabel="f (1/step)", ylabel="PS", title="Fig. 2e (d=1, H=1000)")
        ax.legend(loc="lower left")
        Period.draw_inset(ax, found)
        return fig
