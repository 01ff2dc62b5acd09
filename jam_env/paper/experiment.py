"""What every figure of the reproduction is built from: run budgets, simulation tasks, ``Figure``.

A figure (one module each in ``jam_env.paper.figures``) lists its simulation tasks for a
``Budget``, the power-law fits it needs once they are done, turns the results into
``results.json`` entries and draws its PNG.  Tasks are small picklable dicts run by
``run_task``, a top-level function, so any executor (``jam_env.paper.analysis.executors``)
can map it.

Run lengths are given in units of the eq.-4 period ``T4 = (k_t+K)(g1-g0)/(k0 K v)``
(``DragParams.period_estimate``); the measured sawtooth period is about
``0.39 T4``, so one ``T4`` holds about 2.6 cycles.  The initial state (all
springs relaxed, fresh thresholds) is the state right after a system-spanning
avalanche, so the stiff-grain runs are stationary from the first step.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from .._extras import needs_extra
from ..engine import DragParams, Simulator

with needs_extra("paper", "jam_env.paper.experiment"):
    from .analysis import powerlaw_fit
    from .analysis.observables import ramp_fits
    from .analysis.spectrum import peak_frequency, power_spectrum, tail_exponent


def claim(key: str, figure: str, what: str, paper: float | str, tol: float, kind: str,
          known: str | None = None) -> dict[str, Any]:
    """One row of a figure's ``claims``: the result ``key``, the paper's figure, what it is, the paper's
    value, the tolerance and how they compare (``Figure`` says what ``kind`` means).  ``known`` names where
    the docs explain a disagreement the row is known to show: it is still reported as a failure, but it does
    not make ``reproduce`` exit 3 unless ``--strict``."""
    return {"key": key, "figure": figure, "what": what, "paper": paper, "tol": tol, "kind": kind, "known": known}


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
    sizes = powerlaw_fit.sizes_from_histogram(task["hist"])
    out = powerlaw_fit.fit_power_law(sizes, xmin=task.get("xmin")).as_dict() if task.get("ks", True) else {}
    if task.get("profile"):
        out["profile"] = powerlaw_fit.likelihood_ratio_profile(sizes, task["profile"])
    if task.get("exp_xmin"):
        best = powerlaw_fit.exponential_xmin(sizes, task["exp_xmin"])
        at = powerlaw_fit.fit_power_law(sizes, xmin=best["xmin"])
        out["exp_tail"] = {**best, "R": at.R, "p": at.p, "n_tail": at.n_tail, "tau": at.tau}
    if task.get("pdf"):
        x, y = powerlaw_fit.log_binned_pdf(sizes)
        out["pdf_s"], out["pdf_p"] = x.tolist(), y.tolist()
    return out


_TASKS = {"trace": _task_trace, "cycles": _task_cycles, "psd": _task_psd,
          "soft_trace": _task_soft_trace, "fit": _task_fit}


def run_task(task: dict[str, Any]) -> dict[str, Any]:
    """Run one task dict (picklable; what every executor maps over)."""
    return _TASKS[task["kind"]](task)


def paper_params(**kw: Any) -> dict[str, Any]:
    """The paper's parameters with ``kw`` changed, as a task's ``params`` dict."""
    return DragParams.paper(**kw).as_dict()


def merge_hist(hists: Sequence[np.ndarray]) -> np.ndarray:
    """The sum of avalanche-size histograms of different lengths."""
    size = max(h.size for h in hists)
    total = np.zeros(size, dtype=np.int64)
    for h in hists:
        total[: h.size] += h
    return total


# ------------------------------------------------------------------- figures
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
    """One figure of the paper: its claims, its simulation tasks, its fits, its analysis and its plot.

    Task tags and fit keys start with the figure's ``name``; the figures run in the order of
    ``FIGURES`` and a later one may read what an earlier one found.  ``claims`` are the rows of
    docs/model.md's "What the paper reports" this figure checks: paper value and tolerance, each
    graded against the ``results.json`` entry of its ``key``.  ``kind``: "abs" passes if
    ``|ours - paper| <= tol``; "min" if ``ours >= paper - tol``; "negative" if ``R < 0`` and
    ``p < tol``; "above" if ``(ours - paper)/stderr >= tol``.
    """

    name = ""
    png = ""  #: the file name of its plot ("" for a figure drawn into another one's)
    claims: tuple[dict[str, Any], ...] = ()

    def tasks(self, budget: Budget) -> list[dict[str, Any]]:
        """Simulation tasks (``run_task`` dicts with a ``tag``)."""
        return []

    def fit_tasks(self, found: Findings) -> list[tuple[tuple, dict[str, Any]]]:
        """``(key, fit task)`` pairs to run once every simulation is done."""
        return []

    def analyse(self, found: Findings) -> None:
        """Add this figure's ``results.json`` entries and plot data to ``found``."""

    def plot(self, found: Findings, plt: Any) -> Any:
        """The matplotlib figure saved as ``png``."""
        raise NotImplementedError

    def task(self, key: tuple, kind: str, **fields: Any) -> dict[str, Any]:
        """A ``run_task`` dict of ``kind`` tagged ``(self.name, *key)``."""
        return {"kind": kind, "tag": (self.name, *key), **fields}


# ------------------------------------------------------------- plot helpers
def inset(ax: Any, bounds: list[float], title: str) -> Any:
    """An inset of ``ax`` with small type."""
    ins = ax.inset_axes(bounds)
    ins.set_title(title, fontsize=7)
    ins.tick_params(labelsize=6)
    return ins


def depth_span(rows: list[dict[str, Any]]) -> np.ndarray:
    """The smallest and largest depth ``H`` of the sweep (where the fitted lines are drawn)."""
    return np.array([min(r["H"] for r in rows), max(r["H"] for r in rows)], dtype=float)
