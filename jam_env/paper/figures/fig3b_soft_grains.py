"""Fig. 3b: soft grains (``k0 = 1e-6``) give exponentially distributed avalanche sizes
(``fig3b_soft_grains.png``, semi-log, with the ``F(t)`` inset)."""

from __future__ import annotations

from ..experiment import Figure, claim, inset, merge_hist, paper_params


class SoftGrains(Figure):
    """Fig. 3b: soft grains (``k0 = 1e-6``) give exponentially distributed avalanche sizes."""

    name = "3b"
    png = "fig3b_soft_grains.png"
    claims = (
        claim("soft_loglik_ratio_powerlaw_vs_exponential", "3b", "soft grains: R (PL vs exp), KS xmin",
              paper="R<0", tol=0.01, kind="negative", known="docs/reproduce.md, Fig. 3b"),
        claim("soft_loglik_ratio_exponential_tail", "3b", "soft grains: R, exponential's KS xmin",
              paper="R<0", tol=0.01, kind="negative"),
    )

    def tasks(self, budget):
        runs = [self.task(("cycles",), "cycles", params=paper_params(k0=1e-6), seed=500 + seed,
                          steps=budget.soft_steps) for seed in range(budget.seeds)]
        return runs + [self.task(("trace",), "soft_trace", params=paper_params(k0=1e-6), seed=1, steps=2_000_000,
                                 force_every=1000)]

    def fit_tasks(self, found):
        hist = merge_hist([r["size_hist"] for r in found.runs[(self.name, "cycles")]])
        # The sample is large: its three analyses run as separate tasks.
        return [((self.name, "ks"), {"kind": "fit", "hist": hist, "pdf": True}),
                ((self.name, "profile"), {"kind": "fit", "hist": hist, "ks": False,
                                          "profile": [1, 2, 3, 4, 5, 6, 8, 10, 12]}),
                ((self.name, "exp"), {"kind": "fit", "hist": hist, "ks": False, "exp_xmin": list(range(1, 21))})]

    def analyse(self, found):
        sf = {**found.fits[(self.name, "ks")], **found.fits[(self.name, "profile")],
              **found.fits[(self.name, "exp")]}
        runs = found.runs[(self.name, "cycles")]
        found.entries["soft_loglik_ratio_powerlaw_vs_exponential"] = {
            "value": sf["R"], "R": sf["R"], "p": sf["p"], "stderr": 1.0, "n": sf["n_tail"], "xmin": sf["xmin"],
            "n_avalanches": sf["n"], "tau_if_power_law": sf["tau"], "exp_rate": sf["exp_rate"],
            "n_spanning": int(sum(r["n_spanning"] for r in runs)), "profile": sf["profile"],
            "note": "R is normalised (unit variance under the null), so its standard error is 1"}
        et = sf["exp_tail"]
        found.entries["soft_loglik_ratio_exponential_tail"] = {
            "value": et["R"], "R": et["R"], "p": et["p"], "stderr": 1.0, "n": et["n_tail"], "xmin": et["xmin"],
            "exp_rate": et["exp_rate"], "ks_distance_exponential": et["ks_distance"],
            "note": "xmin chosen by the smallest KS distance of the exponential fit"}
        found.data[self.name] = {"fit": sf, "trace": found.runs[(self.name, "trace")][0]}

    def plot(self, found, plt):
        data = found.data[self.name]
        fig, ax = plt.subplots(figsize=(5, 4))
        sf = data["fit"]
        ax.semilogy(sf["pdf_s"], sf["pdf_p"], "o", mfc="none", ms=4)
        ax.set(xlabel="s", ylabel="P(s)", title=r"Fig. 3b ($k_0=10^{-6}$)")
        tr = data["trace"]
        inset(ax, [0.5, 0.55, 0.47, 0.4], "F(t)").plot(tr["t"], tr["force"], lw=0.5)
        return fig
