"""Observables of the drag signal: estimates with errors, periods, slopes, depths.

Everything here works on plain numpy arrays (forces, steps, avalanche records),
so it can be reused from notebooks on any run.  Units: time in simulation steps
of ``dt`` (multiply by ``dt`` for physical time), forces in the paper's force
units, depths ``j`` in cells (1 = top, ``H`` = bottom).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from scipy import stats as sps


@dataclasses.dataclass(frozen=True)
class Estimate:
    """A measured number: ``value`` with standard error ``stderr`` from ``n`` samples.

    ``extra`` holds anything else worth keeping (fit details, per-sample values).
    """

    value: float
    stderr: float
    n: int
    extra: dict[str, Any] = dataclasses.field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        out = {"value": float(self.value), "stderr": float(self.stderr), "n": int(self.n)}
        out.update(self.extra)
        return out

    @property
    def ci95(self) -> float:
        """Half-width of the normal 95% interval, ``1.96*stderr``."""
        return 1.96 * self.stderr


def mean_estimate(values: Sequence[float] | np.ndarray, **extra: Any) -> Estimate:
    """Sample mean with its standard error ``s/sqrt(n)`` (``nan`` error for ``n < 2``)."""
    x = np.asarray(values, dtype=float)
    x = x[np.isfinite(x)]
    n = x.size
    if n == 0:
        return Estimate(math.nan, math.nan, 0, dict(extra))
    err = float(np.std(x, ddof=1) / math.sqrt(n)) if n > 1 else math.nan
    return Estimate(float(np.mean(x)), err, n, dict(extra))


def loglog_slope(x: Sequence[float], y: Sequence[float], y_stderr: Sequence[float] | None = None) -> Estimate:
    """Least-squares slope of ``log y`` against ``log x`` (Fig. 2d and the Fig. 2e inset).

    With ``y_stderr`` the fit is weighted by ``1/sigma_log`` (``sigma_log =
    y_stderr/y``) and the slope error is taken from the scatter about the line
    (covariance scaled by the reduced chi^2), so it is honest whether or not
    the quoted errors are.  ``n`` is the number of points.
    """
    lx = np.log(np.asarray(x, dtype=float))
    ly = np.log(np.asarray(y, dtype=float))
    if lx.size < 3:
        raise ValueError(f"a slope with an error needs at least 3 points; got {lx.size}")
    w = None
    if y_stderr is not None:
        sig = np.asarray(y_stderr, dtype=float) / np.asarray(y, dtype=float)
        if np.all(np.isfinite(sig)) and np.all(sig > 0):
            w = 1.0 / sig
    coef, cov = np.polyfit(lx, ly, 1, w=w, cov=True)
    return Estimate(float(coef[0]), float(math.sqrt(cov[0, 0])), int(lx.size),
                    {"intercept": float(coef[1])})


def spanning_steps(avalanches: np.ndarray, n_springs: int) -> np.ndarray:
    """Steps of the system-spanning (critical, ``s == N``) avalanches: the sawtooth drops."""
    return avalanches["step"][avalanches["size"] == n_springs]


def periods_from_events(event_steps: np.ndarray) -> np.ndarray:
    """Intervals between successive events (e.g. spanning avalanches), in steps."""
    steps = np.asarray(event_steps, dtype=float)
    return np.diff(steps) if steps.size > 1 else np.zeros(0)


def drop_times(force: np.ndarray, sample_interval: float = 1.0, fraction: float = 0.5) -> np.ndarray:
    """Times of the sawtooth's sudden drops in a sampled force signal.

    A drop is a decrease between consecutive samples larger than ``fraction``
    of the signal's peak-to-peak range.  Returns the time of the sample after
    each drop (units of ``sample_interval``).
    """
    f = np.asarray(force, dtype=float)
    if f.size < 2:
        return np.zeros(0)
    span = float(np.max(f) - np.min(f))
    if span == 0.0:
        return np.zeros(0)
    idx = np.flatnonzero(np.diff(f) < -fraction * span) + 1
    return idx * float(sample_interval)


def sawtooth_period(force: np.ndarray, sample_interval: float = 1.0, fraction: float = 0.5) -> Estimate:
    """Mean time between sudden drops of ``force`` (Fig. 2a-c), with its standard error."""
    return mean_estimate(periods_from_events(drop_times(force, sample_interval, fraction)))


def ramp_fits(times: np.ndarray, force: np.ndarray, drops: np.ndarray, trim: float = 0.05) -> np.ndarray:
    """Fit a line to ``force(times)`` on every complete ramp between successive drop times.

    ``trim`` drops that fraction of each ramp at both ends (the samples next to
    a drop).  Returns an array of shape ``(n_ramps, 2)``: slope (force per unit
    time) and the coefficient of determination ``r^2`` of each ramp.
    """
    t = np.asarray(times, dtype=float)
    f = np.asarray(force, dtype=float)
    out = []
    for a, b in zip(drops[:-1], drops[1:]):
        width = b - a
        sel = (t >= a + trim * width) & (t < b - trim * width)
        if np.count_nonzero(sel) < 3:
            continue
        fit = sps.linregress(t[sel], f[sel])
        out.append((fit.slope, fit.rvalue**2))
    return np.asarray(out, dtype=float).reshape(-1, 2)


def nucleation_depth_histogram(depths: np.ndarray, H: int, bin_width: int = 25) -> dict[str, Any]:
    """Where critical avalanches start (Fig. 3a inset): counts per ``bin_width`` depth cells.

    Also returns the mean normalised depth ``(j - 1/2)/H`` with its standard
    error (``0.5`` for nucleation uniform in depth), and the Kolmogorov-Smirnov
    test of the normalised depths against the uniform distribution.
    """
    j = np.asarray(depths, dtype=float)
    edges = np.arange(0, H + bin_width, bin_width, dtype=float) + 0.5
    edges[-1] = min(edges[-1], H + 0.5)
    counts, _ = np.histogram(j, bins=edges)
    u = (j - 0.5) / H
    est = mean_estimate(u)
    ks = sps.kstest(u, "uniform") if u.size else None
    return {"edges": edges.tolist(), "counts": counts.astype(int).tolist(),
            "mean_normalised_depth": est.value, "stderr": est.stderr, "n": est.n,
            "ks_uniform_statistic": float(ks.statistic) if ks else math.nan,
            "ks_uniform_p": float(ks.pvalue) if ks else math.nan}
