"""Not in the paper: ``tau`` of the Fig. 3a base set against the loading per step ``v*dt``
(``tau_vs_load_step.png``; docs/model.md, "Finite loading steps")."""

from __future__ import annotations

from ...engine import DragParams
from ..experiment import Budget, Figure, merge_hist, paper_params
from .fig3a_avalanche_sizes import FIG3A_SETS, AvalancheSizes


class LoadStep(Figure):
    """Not in the paper: ``tau`` of the Fig. 3a base set against the loading per step ``v*dt``."""

    name = "load_step"
    png = "tau_vs_load_step.png"

    def tasks(self, budget):
        return [self.task((vdt,), "cycles", params=paper_params(dt=vdt), seed=400 + seed,
                          length=budget.fig3a_length)
                for vdt in self._own(budget) for seed in range(budget.seeds)]

    @staticmethod
    def _own(budget: Budget) -> list[float]:
        return [vdt for vdt in budget.dt_values if vdt != 1.0]  # the base Fig. 3a set is the v*dt = 1 point

    def fit_tasks(self, found):
        return [((self.name, vdt), {"kind": "fit", "hist": merge_hist([r["size_hist"]
                                                                       for r in found.runs[(self.name, vdt)]])})
                for vdt in self._own(found.budget)]

    def analyse(self, found):
        base = found.fits[(AvalancheSizes.name, next(iter(FIG3A_SETS)))]
        tau_dt = {}
        for vdt in found.budget.dt_values:
            f = base if vdt == 1.0 else found.fits[(self.name, vdt)]
            p = DragParams.paper(dt=vdt)
            tau_dt[f"{vdt:g}"] = {"value": f["tau"], "stderr": f["stderr"], "n": f["n_tail"], "xmin": f["xmin"],
                                  "dU_over_span": p.compression_per_step() / p.theta_span}
        found.entries["tau_vs_load_step"] = tau_dt

    def plot(self, found, plt):
        td = found.entries["tau_vs_load_step"]
        fig, ax = plt.subplots(figsize=(5, 3.5))
        x = [v["dU_over_span"] for v in td.values()]
        ax.errorbar(x, [v["value"] for v in td.values()], [v["stderr"] for v in td.values()], fmt="o-")
        for y, lab in ((2.5, "5/2"), (3.0, "3")):
            ax.axhline(y, color="gray", lw=0.6, ls=":")
            ax.text(x[0], y + 0.01, lab, fontsize=7)
        ax.set(xscale="log", xlabel="loading per step dU / threshold span", ylabel="tau (KS xmin)",
               title="Avalanche exponent vs load step (d=1, H=1000)")
        return fig
