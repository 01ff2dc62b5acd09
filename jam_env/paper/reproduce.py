"""Reproduce Kahng et al. (2001), Figs. 2a-e and 3a-b, and check every claim in docs/model.md.

``python -m jam_env reproduce [--out DIR] [--quick] [--workers N]`` runs the
simulations in parallel (``jam_env.paper.analysis.executors``), fits them
(``jam_env.paper.analysis``), saves one PNG per figure, writes ``DIR/results.json``
and prints one row per claim: the paper's value, ours with its standard
error, the tolerance and pass/fail.

Run lengths are given in units of the eq.-4 period ``T4 = (k_t+K)(g1-g0)/(k0 K v)``
(``DragParams.period_estimate``); the measured sawtooth period is about
``0.39 T4``, so one ``T4`` holds about 2.6 cycles.  The initial state (all
springs relaxed, fresh thresholds) is the state right after a system-spanning
avalanche, so the stiff-grain runs are stationary from the first step.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .._extras import require
from ..engine import DragParams, Simulator

try:
    from .analysis import executors as ex
    from .analysis.observables import (
        Estimate,
        loglog_slope,
        mean_estimate,
        nucleation_depth_histogram,
        ramp_fits,
    )
    from .analysis.powerlaw_fit import (
        exponential_xmin,
        fit_power_law,
        likelihood_ratio_profile,
        log_binned_pdf,
        sizes_from_histogram,
    )
    from .analysis.spectrum import peak_frequency, power_spectrum, tail_exponent
except ImportError:
    require("paper", "jam_env.paper.reproduce")  # names the extra if one of its modules is missing
    raise

#: Fig. 3a parameter sets: the paper's base scene and one change at a time.
FIG3A_SETS: dict[str, dict[str, float]] = {
    "d=1,H=1000,K=1,k0=1": {},
    "d=2": {"d": 2},
    "H=2000": {"H": 2000},
    "K=10": {"K": 10.0},
    "k0=10": {"k0": 10.0},
}


@dataclasses.dataclass(frozen=True)
class Budget:
    """Sample sizes of one reproduction (``FULL`` or ``QUICK``)."""

    name: str
    seeds: int  #: independent realisations per parameter set
    sweep_H: tuple[int, ...]  #: depths of Fig. 2d and the Fig. 2e inset
    sweep_length: float  #: run length per (d, K, H, seed), in T4
    psd_length: float  #: run length per PSD realisation, in T4
    fig3a_length: float  #: run length per Fig. 3a realisation, in T4
    soft_steps: int  #: steps per soft-grain (Fig. 3b) realisation
    dt_values: tuple[float, ...]  #: v*dt values of the load-step study of tau


FULL = Budget("full", seeds=4, sweep_H=(125, 250, 500, 1000, 2000), sweep_length=20.0,
              psd_length=40.0, fig3a_length=100.0, soft_steps=50_000_000,
              dt_values=(0.1, 1.0, 10.0, 100.0, 1000.0))
QUICK = Budget("quick", seeds=2, sweep_H=(125, 250, 500, 1000), sweep_length=6.0,
               psd_length=12.0, fig3a_length=12.0, soft_steps=20_000_000,
               dt_values=(1.0, 100.0))

#: The claims of docs/model.md, "What the paper reports": paper value and tolerance.
#: ``kind``: "abs" passes if |ours - paper| <= tol; "min" if ours >= paper - tol;
#: "negative" if R < 0 and p < tol; "above" if (ours - paper)/stderr >= tol.
CLAIMS: list[dict[str, Any]] = [
    {"key": "sawtooth_ramp_r2", "figure": "2a-c", "what": "ramp linearity r^2 (worst scene)",
     "paper": 1.0, "tol": 0.01, "kind": "min"},
    {"key": "loading_slope_over_K", "figure": "text", "what": "(1/v) dF/dt / K on the ramps",
     "paper": 1.0, "tol": 0.05, "kind": "abs"},
    {"key": "mean_force_slope", "figure": "2d", "what": "slope of log(F/d) vs log H",
     "paper": 2.0, "tol": 0.03, "kind": "abs"},
    {"key": "period_slope", "figure": "2e inset", "what": "slope of log(TK/d) vs log H",
     "paper": 1.98, "tol": 0.03, "kind": "abs"},
    {"key": "psd_tail_exponent", "figure": "2e", "what": "PSD tail exponent",
     "paper": -2.0, "tol": 0.15, "kind": "abs"},
    {"key": "psd_peak_times_period", "figure": "2e", "what": "largest PSD peak x T",
     "paper": 1.0, "tol": 0.05, "kind": "abs"},
    *({"key": f"tau[{name}]", "figure": "3a", "what": f"tau, {name}", "paper": 2.4, "tol": 0.1,
       "kind": "abs"} for name in FIG3A_SETS),
    {"key": "critical_nucleation_depth_histogram", "figure": "3a inset",
     "what": "mean depth (j-1/2)/H of critical nucleation", "paper": 0.5, "tol": 3.0, "kind": "above"},
    {"key": "soft_loglik_ratio_powerlaw_vs_exponential", "figure": "3b",
     "what": "soft grains: R (PL vs exp), KS xmin", "paper": "R<0", "tol": 0.01, "kind": "negative"},
    {"key": "soft_loglik_ratio_exponential_tail", "figure": "3b",
     "what": "soft grains: R, exponential's KS xmin", "paper": "R<0", "tol": 0.01, "kind": "negative"},
]


# --------------------------------------------------------------------- tasks
def _sim(task: dict[str, Any]) -> tuple[DragParams, Simulator]:
    params = DragParams(**task["params"])
    return params, Simulator(params, seed=int(task["seed"]))


def _task_trace(task: dict[str, Any]) -> dict[str, Any]:
    """Fig. 2a-c and the loading slope: F(t) every step over a few cycles."""
    p, sim = _sim(task)
    n = int(task["length"] * p.period_estimate() / p.dt)
    r = sim.advance(n, force_every=1)
    t = r.force_steps.astype(float)
    drops = r.avalanches["step"][r.avalanches["size"] == p.n_springs].astype(float)
    ramps = ramp_fits(t, r.force, drops)
    keep = max(1, n // 3000)
    return {"t": t[::keep], "force": r.force[::keep], "ramp_slopes": ramps[:, 0] / (p.v * p.dt * p.K),
            "ramp_r2": ramps[:, 1], "drops": drops}


def _task_cycles(task: dict[str, Any]) -> dict[str, Any]:
    """A stationary run: mean force, cycle lengths, avalanche sizes, nucleation depths."""
    p, sim = _sim(task)
    n = int(task["length"] * p.period_estimate() / p.dt) if "length" in task else int(task["steps"])
    r = sim.advance(n, force_every=0, record_avalanches=True)
    a = r.avalanches
    span = a["size"] == p.n_springs
    intervals = np.diff(a["step"][span]).astype(float)
    return {"force_mean": r.stats["force_sum"] / r.stats["steps"], "steps": n,
            "intervals": intervals, "size_hist": np.bincount(a["size"][~span]),
            "depths": a["depth"][span], "n_spanning": int(np.count_nonzero(span))}


def _task_psd(task: dict[str, Any]) -> dict[str, Any]:
    """Fig. 2e: Welch spectrum of F sampled every ``force_every`` steps."""
    p, sim = _sim(task)
    n = int(task["length"] * p.period_estimate() / p.dt)
    fe = int(task["force_every"])
    r = sim.advance(n, force_every=fe)
    spans = r.avalanches["step"][r.avalanches["size"] == p.n_springs]
    T = float(np.mean(np.diff(spans))) * p.dt
    nper = 1 << int(math.ceil(math.log2(16 * T / (fe * p.dt))))
    freq, psd = power_spectrum(r.force, fe * p.dt, nperseg=nper)
    nyquist = 0.5 / (fe * p.dt)
    tail = tail_exponent(freq, psd, 20.0 / T, 0.2 * nyquist)
    peak = peak_frequency(freq, psd, fmin=0.2 / T)
    return {"freq": freq, "psd": psd, "T": T, "tail": tail.value, "peak_times_T": peak * T,
            "resolution_times_T": float(freq[1] - freq[0]) * T, "fit_range": [20.0 / T, 0.2 * nyquist]}


def _task_soft_trace(task: dict[str, Any]) -> dict[str, Any]:
    p, sim = _sim(task)
    r = sim.advance(int(task["steps"]), force_every=int(task["force_every"]), record_avalanches=False)
    return {"t": r.force_steps.astype(float) * p.dt, "force": r.force}


def _task_fit(task: dict[str, Any]) -> dict[str, Any]:
    sizes = sizes_from_histogram(task["hist"])
    out = fit_power_law(sizes, xmin=task.get("xmin")).as_dict() if task.get("ks", True) else {}
    if task.get("profile"):
        out["profile"] = likelihood_ratio_profile(sizes, task["profile"])
    if task.get("exp_xmin"):
        best = exponential_xmin(sizes, task["exp_xmin"])
        at = fit_power_law(sizes, xmin=best["xmin"])
        out["exp_tail"] = {**best, "R": at.R, "p": at.p, "n_tail": at.n_tail, "tau": at.tau}
    if task.get("pdf"):
        x, y = log_binned_pdf(sizes)
        out["pdf_s"], out["pdf_p"] = x.tolist(), y.tolist()
    return out


_TASKS = {"trace": _task_trace, "cycles": _task_cycles, "psd": _task_psd,
          "soft_trace": _task_soft_trace, "fit": _task_fit}


def run_task(task: dict[str, Any]) -> dict[str, Any]:
    """Run one task dict (picklable; what every executor maps over)."""
    return _TASKS[task["kind"]](task)


def _params(**kw: Any) -> dict[str, Any]:
    return DragParams.paper(**kw).as_dict()


def _merge_hist(hists: Sequence[np.ndarray]) -> np.ndarray:
    size = max(h.size for h in hists)
    total = np.zeros(size, dtype=np.int64)
    for h in hists:
        total[: h.size] += h
    return total


# --------------------------------------------------------------- figures
@dataclasses.dataclass
class Findings:
    """What the figures have found so far, in the order ``FIGURES`` analyse them.

    ``runs[tag]`` holds the simulation results of the tasks with that tag, ``fits[key]`` the
    power-law fits; each figure adds its ``results.json`` entries to ``entries`` and the data
    behind its plot to ``data[figure.name]``.
    """

    budget: Budget
    runs: dict[tuple, list[dict[str, Any]]]
    fits: dict[tuple, dict[str, Any]] = dataclasses.field(default_factory=dict)
    entries: dict[str, Any] = dataclasses.field(default_factory=dict)
    data: dict[str, Any] = dataclasses.field(default_factory=dict)


class Figure:
    """One figure of the paper: its simulation tasks, its fits, its analysis and its plot.

    Task tags and fit keys start with the figure's ``name``; the figures run in the order of
    ``FIGURES`` and a later one may read what an earlier one found.
    """

    name = ""

    def tasks(self, budget: Budget) -> list[dict[str, Any]]:
        """Simulation tasks (``run_task`` dicts with a ``tag``)."""
        return []

    def fit_tasks(self, found: Findings) -> list[tuple[tuple, dict[str, Any]]]:
        """``(key, fit task)`` pairs to run once every simulation is done."""
        return []

    def analyse(self, found: Findings) -> None:
        """Add this figure's ``results.json`` entries and plot data to ``found``."""

    def plot(self, found: Findings, plt: Any) -> list[tuple[Any, str]]:
        """Matplotlib figures and their file names."""
        return []


def _task(figure: Figure, key: tuple, kind: str, **fields: Any) -> dict[str, Any]:
    return {"kind": kind, "tag": (figure.name, *key), **fields}


class Sawtooth(Figure):
    """Fig. 2a-c: the sawtooth's ramps are straight, with slope ``(1/v) dF/dt = K``."""

    name = "2abc"
    scenes = {"2a": {"d": 2}, "2b": {}, "2c": {"H": 500}}
    labels = {"2a": "(a) d=2, H=1000", "2b": "(b) d=1, H=1000", "2c": "(c) d=1, H=500"}
    slope_K = (5.0, 10.0)

    def tasks(self, budget):
        traces = [_task(self, ("trace", scene), "trace", params=_params(**kw), seed=1, length=2.0)
                  for scene, kw in self.scenes.items()]
        return traces + [_task(self, ("slope", K), "trace", params=_params(K=K), seed=2, length=2.0)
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
        return [(fig, "fig2abc_sawtooth.png")]


class MeanForce(Figure):
    """Fig. 2d and the Fig. 2e inset: ``F/d ~ H^2`` and ``TK/d ~ H^2`` over a (d, K, H) sweep."""

    name = "2d"
    d_values = (1, 5)
    K_values = (1.0, 5.0)

    def tasks(self, budget):
        return [_task(self, (d, K, H), "cycles", seed=100 + seed, params=_params(d=d, K=K, H=H),
                      length=budget.sweep_length)
                for d in self.d_values for K in self.K_values for H in budget.sweep_H
                for seed in range(budget.seeds)]

    def analyse(self, found):
        budget = found.budget
        rows = []
        for d in self.d_values:
            for K in self.K_values:
                for H in budget.sweep_H:
                    runs = found.runs[(self.name, d, K, H)]
                    fbar = mean_estimate([r["force_mean"] for r in runs])
                    per = mean_estimate([np.mean(r["intervals"]) for r in runs if r["intervals"].size])
                    n_cycles = int(sum(r["intervals"].size for r in runs))
                    t4 = DragParams.paper(d=d, K=K, H=H).period_estimate()
                    rows.append({"d": d, "K": K, "H": H, "F_over_d": fbar.value / d, "F_err": fbar.stderr / d,
                                 "TK_over_d": per.value * K / d, "T_err": per.stderr * K / d,
                                 "T_over_T4": per.value / t4, "n_runs": len(runs), "n_cycles": n_cycles})
        found.data[self.name] = rows
        k1 = [r for r in rows if r["K"] == 1.0]
        fs = loglog_slope([r["H"] for r in k1], [r["F_over_d"] for r in k1], [r["F_err"] for r in k1])
        fs_d = {f"d={d}": loglog_slope(*zip(*[(r["H"], r["F_over_d"], r["F_err"]) for r in k1
                                              if r["d"] == d])).value
                for d in self.d_values}
        found.entries["mean_force_slope"] = {**fs.as_dict(), "n": sum(r["n_runs"] for r in k1), "n_points": fs.n,
                                             "per_d": fs_d, "H": list(budget.sweep_H), "K": 1.0}
        ps = loglog_slope([r["H"] for r in rows], [r["TK_over_d"] for r in rows], [r["T_err"] for r in rows])
        found.entries["period_slope"] = {**ps.as_dict(), "n": sum(r["n_runs"] for r in rows), "n_points": ps.n,
                                         "n_cycles": sum(r["n_cycles"] for r in rows), "H": list(budget.sweep_H),
                                         "collapsed_over": "K=1,5; d=1,5"}
        found.entries["period_over_eq4"] = mean_estimate([r["T_over_T4"] for r in rows]).as_dict()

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
        return [(fig, "fig2d_mean_force.png")]


def _inset(ax: Any, bounds: list[float], title: str) -> Any:
    """An inset of ``ax`` with small type."""
    ins = ax.inset_axes(bounds)
    ins.set_title(title, fontsize=7)
    ins.tick_params(labelsize=6)
    return ins


def depth_span(rows: list[dict[str, Any]]) -> np.ndarray:
    """The smallest and largest depth ``H`` of the sweep (where the fitted lines are drawn)."""
    return np.array([min(r["H"] for r in rows), max(r["H"] for r in rows)], dtype=float)


class PowerSpectrum(Figure):
    """Fig. 2e: the force's power spectrum falls as ``f^-2`` and peaks at ``1/T``; inset from Fig. 2d."""

    name = "2e"

    def tasks(self, budget):
        return [_task(self, (), "psd", params=_params(), seed=200 + seed, length=budget.psd_length,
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
        import matplotlib.ticker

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
        ps = found.entries["period_slope"]
        ins = _inset(ax, [0.6, 0.6, 0.37, 0.35], f"TK/d vs H, slope {ps['value']:.3f}")
        rows = found.data[MeanForce.name]
        for (d, K), m in zip(((1, 1.0), (1, 5.0), (5, 1.0), (5, 5.0)), "os^v"):
            sel = [x for x in rows if x["d"] == d and x["K"] == K]
            ins.loglog([x["H"] for x in sel], [x["TK_over_d"] for x in sel], m, mfc="none", ms=3)
        hh = depth_span(rows)
        ins.loglog(hh, np.exp(ps["intercept"]) * hh ** ps["value"], "k:", lw=0.8)
        ins.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
        return [(fig, "fig2e_power_spectrum.png")]


class AvalancheSizes(Figure):
    """Fig. 3a: ``P(s) ~ s^-tau`` with ``tau = 2.4`` for each parameter set; inset: where
    the system-spanning avalanches nucleate."""

    name = "3a"

    def tasks(self, budget):
        return [_task(self, (set_name,), "cycles", params=_params(**kw), seed=300 + seed,
                      length=budget.fig3a_length)
                for set_name, kw in FIG3A_SETS.items() for seed in range(budget.seeds)]

    def fit_tasks(self, found):
        return [((self.name, set_name),
                 {"kind": "fit", "hist": _merge_hist([r["size_hist"] for r in found.runs[(self.name, set_name)]]),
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
        ins = _inset(ax, [0.62, 0.62, 0.35, 0.33], "critical nucleation depth j")
        h = data["depth_hist"]
        edges = np.asarray(h["edges"])
        ins.bar(0.5 * (edges[:-1] + edges[1:]), h["counts"], width=np.diff(edges), color="gray")
        return [(fig, "fig3a_avalanche_sizes.png")]


class SoftGrains(Figure):
    """Fig. 3b: soft grains (``k0 = 1e-6``) give exponentially distributed avalanche sizes."""

    name = "3b"

    def tasks(self, budget):
        runs = [_task(self, ("cycles",), "cycles", params=_params(k0=1e-6), seed=500 + seed,
                      steps=budget.soft_steps) for seed in range(budget.seeds)]
        return runs + [_task(self, ("trace",), "soft_trace", params=_params(k0=1e-6), seed=1, steps=2_000_000,
                             force_every=1000)]

    def fit_tasks(self, found):
        hist = _merge_hist([r["size_hist"] for r in found.runs[(self.name, "cycles")]])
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
        _inset(ax, [0.5, 0.55, 0.47, 0.4], "F(t)").plot(tr["t"], tr["force"], lw=0.5)
        return [(fig, "fig3b_soft_grains.png")]


class LoadStep(Figure):
    """Not in the paper: ``tau`` of the Fig. 3a base set against the loading per step ``v*dt``."""

    name = "load_step"

    def tasks(self, budget):
        return [_task(self, (vdt,), "cycles", params=_params(dt=vdt), seed=400 + seed, length=budget.fig3a_length)
                for vdt in self._own(budget) for seed in range(budget.seeds)]

    @staticmethod
    def _own(budget: Budget) -> list[float]:
        return [vdt for vdt in budget.dt_values if vdt != 1.0]  # the base Fig. 3a set is the v*dt = 1 point

    def fit_tasks(self, found):
        return [((self.name, vdt), {"kind": "fit", "hist": _merge_hist([r["size_hist"]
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
        return [(fig, "tau_vs_load_step.png")]


#: The figures of a reproduction, in the order they are analysed and saved.
FIGURES: tuple[Figure, ...] = (Sawtooth(), MeanForce(), PowerSpectrum(), AvalancheSizes(), SoftGrains(),
                               LoadStep())


# --------------------------------------------------------------- experiment
def _cost(task: dict[str, Any]) -> float:
    """Rough springs-reset count of a simulation task, to start long tasks first."""
    if "steps" in task:
        return task["steps"] * 1e-5
    p = DragParams(**task["params"])
    return p.n_springs * task.get("length", 1.0) * (3.0 if task["kind"] == "psd" else 1.0)


def build_tasks(budget: Budget) -> list[dict[str, Any]]:
    """All simulation tasks of one reproduction, longest first (``tag`` says which figure each is for)."""
    return sorted((t for figure in FIGURES for t in figure.tasks(budget)), key=_cost, reverse=True)


def _claim_row(claim: dict[str, Any], entry: dict[str, Any], quick: bool) -> dict[str, Any]:
    """Pass/fail of one claim.

    In quick mode ``abs``/``min`` tolerances widen by 2 standard errors of the
    quick estimate and likelihood-ratio tests use p < 0.05 instead of 0.01.
    """
    value, err = entry.get("value", math.nan), entry.get("stderr", math.nan)
    tol = claim["tol"]
    kind = claim["kind"]
    if quick and kind in ("abs", "min") and math.isfinite(err):
        tol = tol + 2.0 * err
    if quick and kind == "negative":  # ~10x fewer soft-grain avalanches: test at the 5% level
        tol = max(tol, 0.05)
    if kind == "abs":
        ok = abs(value - claim["paper"]) <= tol
    elif kind == "min":
        ok = value >= claim["paper"] - tol
    elif kind == "above":
        ok = (value - claim["paper"]) / err >= tol if err > 0 else False
    else:  # "negative": a likelihood ratio that must favour the exponential
        ok = value < 0 and entry.get("p", 1.0) < tol
    return {"key": claim["key"], "figure": claim["figure"], "what": claim["what"],
            "paper": claim["paper"], "ours": value, "stderr": err, "n": entry.get("n"),
            "tol": tol, "kind": kind, "pass": bool(ok)}


def analyse(budget: Budget, tasks: list[dict[str, Any]], results: list[dict[str, Any]],
            executor: ex.Executor) -> Findings:
    """Turn task results into ``results.json`` entries (``.entries``) and the data behind the figures.

    The power-law fits of every figure run together on ``executor``, largest sample first.
    """
    found = Findings(budget, {})
    for t, r in zip(tasks, results):
        found.runs.setdefault(tuple(t["tag"]), []).append(r)
    fits = [pair for figure in FIGURES for pair in figure.fit_tasks(found)]
    fits.sort(key=lambda pair: -int(pair[1]["hist"].sum()))
    done = executor.map(run_task, [task for _, task in fits], desc="power-law fits")
    found.fits = {key: r for (key, _), r in zip(fits, done)}
    for figure in FIGURES:
        figure.analyse(found)
    return found


def save_figures(found: Findings, outdir: Path) -> list[Path]:
    """One PNG per figure of the paper, in its axes (Agg backend)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    for figure in FIGURES:
        for fig, name in figure.plot(found, plt):
            path = outdir / name
            fig.tight_layout()
            fig.savefig(path, dpi=110)
            plt.close(fig)
            paths.append(path)
    return paths


# ------------------------------------------------------------------- report
def _fmt(x: Any, digits: int = 3) -> str:
    if isinstance(x, str):
        return x
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    return f"{x:.{digits}f}" if abs(x) < 1e4 else f"{x:.3g}"


def format_table(rows: list[dict[str, Any]]) -> str:
    """The claims table as Markdown."""
    lines = ["| claim | fig. | paper | ours ± s.e. | n | tolerance | result |",
             "| --- | --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        ours = f"{_fmt(r['ours'])} ± {_fmt(r['stderr'])}"
        kind = r["kind"]
        if kind == "abs":
            tol = f"± {_fmt(r['tol'])}"
        elif kind == "min":
            tol = f">= {_fmt(r['paper'] - r['tol'])}"
        elif kind == "above":
            tol = f"> paper + {r['tol']:g} s.e."
        else:
            tol = f"R < 0, p < {r['tol']:g}"
        lines.append(f"| {r['what']} | {r['figure']} | {_fmt(r['paper'])} | {ours} | {r['n']} | {tol} | "
                     f"{'pass' if r['pass'] else 'FAIL'} |")
    return "\n".join(lines)


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, (np.floating, float)):
        return float(x) if math.isfinite(x) else None
    if isinstance(x, (np.integer,)):
        return int(x)
    return x


def reproduce(outdir: str | os.PathLike = "runs/reproduce", quick: bool = False,
              executor: ex.Executor | None = None, workers: int | None = None,
              progress: bool = True, figures: bool = True) -> dict[str, Any]:
    """Run every experiment, write ``results.json`` (and PNGs), return the results dict."""
    budget = QUICK if quick else FULL
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    executor = executor or ex.ProcessExecutor(workers, progress=progress)
    t0 = time.perf_counter()
    tasks = build_tasks(budget)
    results = executor.map(run_task, tasks, desc=f"simulations ({budget.name})")
    t_sim = time.perf_counter() - t0
    found = analyse(budget, tasks, results, executor)
    entries = found.entries
    rows = [_claim_row(c, entries[c["key"]], quick) for c in CLAIMS if c["key"] in entries]
    paths = save_figures(found, outdir) if figures else []
    elapsed = time.perf_counter() - t0
    doc = {"mode": budget.name, "budget": dataclasses.asdict(budget), "claims": rows,
           "elapsed_seconds": elapsed, "simulation_seconds": t_sim,
           "figures": [p.name for p in paths], **entries}
    with open(outdir / "results.json", "w") as fh:
        json.dump(_jsonable(doc), fh, indent=1)
    return doc


def print_report(doc: dict[str, Any], file=sys.stdout) -> None:
    """The claims table plus the informational rows, for the terminal."""
    print(format_table(doc["claims"]), file=file)
    r = doc["period_over_eq4"]
    print(f"\nmeasured period / eq. 4 estimate: {r['value']:.4f} ± {r['stderr']:.4f} (n={r['n']})", file=file)
    print("tau vs loading per step (d=1, H=1000):", file=file)
    for vdt, e in doc["tau_vs_load_step"].items():
        print(f"  v*dt={vdt:>6}  dU/span={e['dU_over_span']:.1e}  tau={e['value']:.3f} ± {e['stderr']:.3f}"
              f"  xmin={e['xmin']}", file=file)
    prof = doc["soft_loglik_ratio_powerlaw_vs_exponential"]["profile"]
    print("soft grains, R (power law vs exponential) by xmin: "
          + ", ".join(f"{p['xmin']}: {p['R']:+.1f}" for p in prof), file=file)
    n_pass = sum(r["pass"] for r in doc["claims"])
    print(f"\n{n_pass}/{len(doc['claims'])} claims pass; {doc['mode']} run took {doc['elapsed_seconds']:.1f} s",
          file=file)
