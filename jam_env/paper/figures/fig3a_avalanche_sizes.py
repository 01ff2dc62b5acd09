"""Fig. 3a: ``P(s) ~ s^-tau`` with ``tau = 2.4`` for each parameter set; inset: where the
system-spanning avalanches nucleate (``fig3a_avalanche_sizes.png``)."""

from __future__ import annotations

import numpy as np

from ...engine import DragParams
from ..analysis.observables import nucleation_depth_histogram
from ..experiment import Figure, claim, inset, merge_hist, paper_params

#: Fig. 3a parameter sets: the paper's base scene and one change at a time.
FIG3A_SETS: dict[str, dict[str, float]] = {
    "d=1,H=1000,K=1,k0=1": {},
    "d=2": {"d": 2},
    "H=2000": {"H": 2000},
    "K=10": {"K": 10.0},
    "k0=10": {"k0": 10.0},
}


class AvalancheSizes(Figure):
    """Fig. 3a: ``P(s) ~ s^-tau`` with ``tau = 2.4`` for each parameter set; inset: where
    the system-spanning avalanches nucleate."""

    name = "3a"
    png = "fig3a_avalanche_sizes.png"
    claims = (
        *(claim(f"tau[{name}]", "3a", f"tau, {name}", paper=2.4, tol=0.1, kind="abs") for name in FIG3A_SETS),
        claim("critical_nucleation_depth_histogram", "3a inset", "mean depth (j-1/2)/H of critical nucleation",
              paper=0.5, tol=3.0, kind="above"),
    )

    def tasks(self, budget):
        return [self.task((set_name,), "cycles", params=paper_params(**kw), seed=300 + seed,
                          length=budget.fig3a_length)
                for set_name, kw in FIG3A_SETS.items() for seed in range(budget.seeds)]

    def fit_tasks(self, found):
        return [((self.name, set_name),
                 {"kind": "fit", "hist": merge_hist([r["size_hist"] for r in found.runs[(self.name, set_name)]]),
                  "pdf": True, "profile": [1, 2, 3, 5, 8, 12, 20] if k == 0 else None})
                for k, set_name in enumerate(FIG3A_SETS)]

    def analyse(self, found):
        tau = {}
        for set_name in FIG3A_SETS:
            f = found.fits[(self.name, set_name)]
            runs = found.runs[(self.name, set_name)]
            tau[set_name] = {"value": f["tau"], "stderr": f["stderr"], "n": f["n_tail"], "n_avalanches": f["n"],
                             "xmin": f["xmin"], "ks_distance": f["ks_distance"], "R_vs_exponential": f["R"],
                             "p_vs_exponential": f["p"], "n_cycles": int(sum(r["n_spanning"] for r in runs))}
            found.entries[f"tau[{set_name}]"] = tau[set_name]
        found.entries["tau"] = tau
        base = next(iter(FIG3A_SETS))
        found.entries["tau_vs_xmin"] = found.fits[(self.name, base)]["profile"]
        depths = np.concatenate([r["depths"] for r in found.runs[(self.name, base)]])
        hist = nucleation_depth_histogram(depths, DragParams.paper().H, bin_width=25)
        found.entries["critical_nucleation_depth_histogram"] = {
            "value": hist["mean_normalised_depth"], "stderr": hist["stderr"], "n": hist["n"], **hist}
        found.data[self.name] = {"fits": {name: found.fits[(self.name, name)] for name in FIG3A_SETS},
                                 "depth_hist": hist}

    def plot(self, found, plt):
        data = found.data[self.name]
        fig, ax = plt.subplots(figsize=(5, 4))
        for set_name, f in data["fits"].items():
            ax.loglog(f["pdf_s"], f["pdf_p"], ".-", lw=0.5, ms=3, label=f"{set_name}: tau={f['tau']:.2f}")
        s = np.array([2.0, 200.0])
        ax.loglog(s, 0.5 * s**-2.4, "k--", lw=0.8, label=r"$s^{-2.4}$")
        ax.set(xlabel="s", ylabel="P(s)", title="Fig. 3a (critical avalanches excluded)")
        ax.legend(fontsize=6, loc="lower left")
        ins = inset(ax, [0.62, 0.62, 0.35, 0.33], "critical nucleation depth j")
        h = data["depth_hist"]
        edges = np.asarray(h["edges"])
        ins.bar(0.5 * (edges[:-1] + edges[1:]), h["counts"], width=np.diff(edges), color="gray")
        return fig
