"""Fig. 2a-c: the sawtooth's ramps are straight, with slope ``(1/v) dF/dt = K`` (``fig2abc_sawtooth.png``)."""

from __future__ import annotations

import math

import numpy as np

from ..analysis.observables import Estimate, mean_estimate
from ..experiment import Figure, claim, paper_params


class Sawtooth(Figure):
    """Fig. 2a-c: the sawtooth's ramps are straight, with slope ``(1/v) dF/dt = K``."""

    name = "2abc"
    png = "fig2abc_sawtooth.png"
    claims = (
        claim("sawtooth_ramp_r2", "2a-c", "ramp linearity r^2 (worst scene)", paper=1.0, tol=0.01, kind="min"),
        claim("loading_slope_over_K", "text", "(1/v) dF/dt / K on the ramps", paper=1.0, tol=0.05, kind="abs"),
    )
    scenes = {"2a": {"d": 2}, "2b": {}, "2c": {"H": 500}}
    labels = {"2a": "(a) d=2, H=1000", "2b": "(b) d=1, H=1000", "2c": "(c) d=1, H=500"}
    slope_K = (5.0, 10.0)

    def tasks(self, budget):
        traces = [self.task(("trace", scene), "trace", params=paper_params(**kw), seed=1, length=2.0)
                  for scene, kw in self.scenes.items()]
        return traces + [self.task(("slope", K), "trace", params=paper_params(K=K), seed=2, length=2.0)
                         for K in self.slope_K]

    def analyse(self, found):
        traces = {scene: found.runs[(self.name, "trace", scene)][0] for scene in self.scenes}
        r2 = [float(np.mean(r["ramp_r2"])) if r["ramp_r2"].size else math.nan for r in traces.values()]
        slopes = [traces["2b"]["ramp_slopes"]]
        slopes += [found.runs[(self.name, "slope", K)][0]["ramp_slopes"] for K in self.slope_K]
        names = tuple(self.scenes)
        found.entries["sawtooth_ramp_r2"] = Estimate(
            float(np.nanmin(r2)), 0.0, len(r2),
            {"per_scene": dict(zip(names, r2)), "worst_scene": names[int(np.nanargmin(r2))]}).as_dict()
        found.entries["loading_slope_over_K"] = mean_estimate(
            np.concatenate(slopes), K_values=[1.0, *self.slope_K], note="ramp regression, d=1, H=1000").as_dict()
        found.data[self.name] = traces

    def plot(self, found, plt):
        fig, axes = plt.subplots(3, 1, figsize=(6, 7))
        for ax, (scene, r) in zip(axes, found.data[self.name].items()):
            ax.plot(r["t"], r["force"], lw=0.8)
            ax.set_title(self.labels[scene], fontsize=9)
            ax.set_ylabel("F(t)")
        axes[-1].set_xlabel("t (steps)")
        return fig
