"""Stress suite for the drag-model physics: long runs, extreme parameters, degenerate cases.

Three areas, each a list of checks that either pass or are reported as failures:

* **Long runs.** Many sawtooth cycles (a cycle ends with a system-spanning
  avalanche, ``s == N``) of a small scene (d=1, H=100) and of the paper's
  d=1, H=1000 scene, advanced in chunks.  At every chunk end (a checkpoint) the
  incrementally kept force must equal ``force_exact()`` to 1e-9 relative, every
  spring must be below its failure compression, the saved state must load
  again, and the avalanche records must be sane.  The period and the mean force are compared across deciles of the
  run with a one-way ANOVA on batch means (stationary: p >= 1e-3).
* **Extremes.** A grid over orders of magnitude in K, k0, H, d, v*dt and
  g1 - g0 (one factor at a time around d=1, H=100, plus corners).  Each cell
  runs under a time budget, in pieces of growing size, and must finish with
  finite values, the invariants, the loading slope, and bounded work: at most
  ``--event-ns`` nanoseconds per (avalanche + reset) plus a fixed overhead per
  call, which is O(N) per step where every step is a spanning avalanche.  Each
  cell also says whether the RL task (``TaskConfig`` with the default task
  settings) accepts its scene, or why it refuses it up front (the sub-step cap
  or the cost per decision).  A few cells at the float limits must be refused
  by ``DragParams`` (a derived scale out of range) and are listed with the error.
* **Degenerate cases.** ``g1 == g0``, ``v = 0``, ``H = 1``, ``d = 1``,
  ``g0 < f0`` and control changes of many orders of magnitude between
  decisions, each against its documented behaviour.
* **Env limits.** The envs' long calls (a reset with a long burn-in, a reset of
  thousands of sub-environments, a vector step and a single decision whose
  decisions are at the cost bound) must return to Python at least every
  ``--longest-call`` seconds, so that Ctrl-C lands: each compiled call is timed.
  Settings whose estimated cost is absurd (a burn-in of 1e6 windows of 1000 springs, ``H = 1e7``,
  ``num_envs = 2**20``, ...) must be refused up front, with the setting and the
  estimate named.

The report is printed and written as Markdown (``--out``).  ``--quick`` runs a
reduced version in well under a minute; the normal test suite runs it
(``tests/test_stress_subset.py``).

    python benchmarks/stress.py [--quick] [--out docs/stress_report.md] [--seed 0]
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import platform
import re
import sys
import time
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numba
import numpy as np
from scipy import stats as sps
from tqdm import tqdm

from jam_env import DragParams, InvalidArgumentError, Simulator
from jam_env.engine import batch as engine_batch
from jam_env.task import TaskConfig
from jam_env.task.config import MAX_RESETS_PER_DECISION
from jam_env.task.env import JamDragEnv
from jam_env.task.vector import JamDragVectorEnv

DRIFT_TOL = 1e-9  #: largest allowed |F - F_exact| / |F_exact|
SLOPE_RTOL = 1e-9  #: loading slope, relative (plus a rounding allowance, see check_loading_slope)
STATIONARY_P = 1e-3  #: smallest acceptable ANOVA p-value across deciles
EPS = np.finfo(np.float64).eps
MAX_TOTAL_STEPS = 2**61  #: steps an extreme cell may cover at most (step counts are int64)

BASE = dict(d=1, H=100, f0=0.5, g0=0.5, g1=0.7, K=1.0, k0=1.0, v=1.0, dt=1.0, exact=True)


# ----------------------------------------------------------------- invariants
class Checker:
    """Accumulates invariant checks on one simulator: failures, worst drift, counts."""

    def __init__(self, sim: Simulator, roundtrip: bool = True) -> None:
        self.sim = sim
        self.roundtrip = roundtrip
        self.failures: list[str] = []
        self.worst_drift = 0.0
        self.non_finite = 0
        self.checkpoints = 0
        self.last_step = 0  # step of the last avalanche record seen
        self.n_avalanches = 0

    def fail(self, message: str) -> None:
        if len(self.failures) < 20:
            self.failures.append(message)

    def records(self, out) -> None:
        """1 <= s <= N, slip >= 0 and finite, 1 <= depth <= H, steps strictly increasing."""
        av = out.avalanches
        if av.size == 0:
            return
        n_springs, H = self.sim.params.n_springs, self.sim.params.H
        self.n_avalanches += av.size
        if av["size"].min() < 1 or av["size"].max() > n_springs:
            self.fail(f"avalanche size outside [1, N={n_springs}]")
        finite = np.isfinite(av["slip"]) & np.isfinite(av["force_drop"])
        if not finite.all():
            self.non_finite += int((~finite).sum())
            self.fail("non-finite slip or force drop")
        if np.any(av["slip"] < 0):
            self.fail("negative slip")
        if av["depth"].min() < 1 or av["depth"].max() > H:
            self.fail("depth of the first failure outside [1, H]")
        steps = av["step"]
        if steps[0] <= self.last_step or np.any(np.diff(steps) <= 0):
            self.fail("avalanche steps not strictly increasing")
        if steps[-1] > self.sim.step_count:
            self.fail("avalanche recorded after the current step")
        self.last_step = int(steps[-1])

    def checkpoint(self, out=None) -> float:
        """Force drift, finiteness and the below-threshold invariant at the current state."""
        sim = self.sim
        self.checkpoints += 1
        if out is not None:
            self.records(out)
            values = [v for v in out.stats.values() if v != -math.inf]
            if not (np.all(np.isfinite(values)) and np.all(np.isfinite(out.force))):
                self.non_finite += 1
                self.fail("non-finite force sample or statistic")
        force, exact = sim.force, sim.force_exact()
        if not (math.isfinite(force) and math.isfinite(exact)):
            self.non_finite += 1
            self.fail(f"non-finite force at step {sim.step_count}")
            return math.inf
        drift = abs(force - exact) / abs(exact) if exact != 0 else abs(force)
        self.worst_drift = max(self.worst_drift, drift)
        if not drift <= DRIFT_TOL:
            self.fail(f"force drift {drift:.3g} > {DRIFT_TOL:g} at step {sim.step_count}")
        x, theta = sim.compression(), sim.failure_compression()
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(theta))):
            self.non_finite += 1
            self.fail("non-finite compression")
        elif not np.all(x < theta):
            self.fail(f"a spring at or above its failure compression at step {sim.step_count}")
        if self.roundtrip:  # the saved state of a healthy run must load (and is validated on load)
            try:
                clone = Simulator.from_state(sim.get_state())
                if clone.force != force or clone.step_count != sim.step_count:
                    self.fail("restored state differs")
            except ValueError as err:
                self.fail(f"saved state rejected at step {sim.step_count}: {err}")
        return drift


def check_loading_slope(sim: Simulator, checker: Checker, max_window: int) -> dict[str, Any]:
    """Measure (1/v) dF/dt over a quiet window (no avalanche) and compare with theory.

    Windows of 1, 4, 16, ... steps are tried in turn (each from the current
    state, up to three times per length) up to ``max_window``; the longest
    quiet one is used.  The allowed
    error is ``SLOPE_RTOL`` plus the rounding of the two force readings.
    """
    p = sim.params
    expected = p.loading_slope(sim.K)
    best = None
    n = 1
    while n <= max_window:
        for _ in range(3):  # up to three tries per window length
            before = sim.force
            out = sim.advance(n, force_every=0)
            checker.records(out)
            if out.avalanches.size == 0:
                best = (n, before, sim.force)
                break
        n *= 4
    if sim.v == 0:
        moved = best is not None and best[2] == best[1]
        return {"slope": "v=0: F constant" if moved else "v=0: F changed!", "ok": moved}
    if best is None:
        return {"slope": "n/a (no quiet window)", "ok": True}
    n, before, after = best
    measured = (after - before) / (n * sim.v * sim.dt)
    allowance = SLOPE_RTOL * expected + 8 * EPS * (abs(before) + abs(after)) / (n * sim.v * sim.dt)
    ok = abs(measured - expected) <= allowance
    if not ok:
        checker.fail(f"loading slope {measured!r} != {expected!r} over {n} quiet steps")
    return {"slope": f"{abs(measured / expected - 1):.1e} (<= {allowance / expected:.0e})", "ok": ok}


# ------------------------------------------------------------------ long runs
@dataclasses.dataclass
class LongRunResult:
    label: str
    params: DragParams
    target_cycles: int
    batches: int
    cycles: int
    steps: int
    seconds: float
    checkpoints: int
    worst_drift: float
    non_finite: int
    failures: list[str]
    period_mean: float
    period_deciles: list[float]
    period_p: float
    force_mean: float
    force_deciles: list[float]
    force_p: float

    @property
    def stationary(self) -> bool:
        return self.period_p >= STATIONARY_P and self.force_p >= STATIONARY_P

    @property
    def ok(self) -> bool:
        return not self.failures and self.non_finite == 0 and self.stationary


def decile_anova(batches: np.ndarray) -> tuple[list[float], float]:
    """Decile means and the one-way ANOVA p-value of a (10, B) array of batch means."""
    groups = [row[np.isfinite(row)] for row in batches]
    means = [float(g.mean()) for g in groups]
    if min(len(g) for g in groups) < 2 or np.ptp(np.concatenate(groups)) == 0:
        return means, 1.0  # too few batches to test, or a perfectly constant signal
    return means, float(sps.f_oneway(*groups).pvalue)


def long_run(label: str, params: DragParams, cycles: int, seed: int, batches: int = 20,
             warmup_cycles: int = 20, progress: bool = True) -> LongRunResult:
    """Run about ``cycles`` sawtooth cycles after a warm-up, in 10 deciles of ``batches`` chunks.

    A cycle is the interval between consecutive spanning avalanches (s == N).
    Chunk lengths come from the period measured in the warm-up (plus 2%), so
    the run covers at least ``cycles`` cycles unless the period drifts up.
    """
    sim = Simulator(params, seed=seed)
    checker = Checker(sim)
    n_springs = params.n_springs
    # Warm-up: leave the transient from the relaxed start; measure the period.
    spanning_steps: list[np.ndarray] = []
    while sum(map(len, spanning_steps)) < warmup_cycles + 1:
        out = sim.advance(int(math.ceil(params.period_estimate())), force_every=0)
        checker.checkpoint(out)
        spanning_steps.append(out.avalanches["step"][out.avalanches["size"] == n_springs])
    warm = np.concatenate(spanning_steps)
    period0 = float(np.diff(warm).mean())
    chunk = int(math.ceil(1.02 * cycles * period0 / (10 * batches)))
    last_spanning = int(warm[-1])
    # Sit just after a spanning avalanche so that decile 0 starts a cycle.
    spans: list[int] = []
    force_batches = np.full((10, batches), np.nan)
    period_batches = np.full((10, batches), np.nan)
    start = time.perf_counter()
    steps0 = sim.step_count
    bar = tqdm(total=10 * batches, desc=f"long run {label}", disable=not progress, leave=False)
    for decile in range(10):
        for b in range(batches):
            out = sim.advance(chunk, force_every=0)
            checker.checkpoint(out)
            av = out.avalanches
            s = av["step"][av["size"] == n_springs]
            force_batches[decile, b] = out.stats["force_sum"] / out.stats["steps"]
            if s.size:
                periods = np.diff(np.concatenate(([last_spanning], s)))
                period_batches[decile, b] = periods.mean()
                spans.extend(periods.tolist())
                last_spanning = int(s[-1])
            bar.update()
    bar.close()
    seconds = time.perf_counter() - start
    period_means, period_p = decile_anova(period_batches)
    force_means, force_p = decile_anova(force_batches)
    result = LongRunResult(
        label=label, params=params, target_cycles=cycles, batches=batches, cycles=len(spans),
        steps=sim.step_count - steps0, seconds=seconds, checkpoints=checker.checkpoints,
        worst_drift=checker.worst_drift, non_finite=checker.non_finite, failures=checker.failures,
        period_mean=float(np.mean(spans)), period_deciles=period_means, period_p=period_p,
        force_mean=float(np.nanmean(force_batches)), force_deciles=force_means, force_p=force_p)
    if result.cycles < cycles:
        result.failures.append(f"only {result.cycles} cycles of the {cycles} asked for")
    return result


# ------------------------------------------------------------------- extremes
@dataclasses.dataclass
class CellResult:
    label: str
    params: DragParams
    steps: int
    cycles: float  # steps / cycle_steps(params)
    avalanches: int
    resets: int
    spanning: int
    seconds: float
    calls: int
    worst_drift: float
    non_finite: int
    slope: str
    failures: list[str]
    env: str = ""  #: whether the RL task (default task settings on this scene) accepts it, and why not

    @property
    def ok(self) -> bool:
        return not self.failures and self.non_finite == 0

    @property
    def ns_per_step(self) -> float:
        return 1e9 * self.seconds / max(self.steps, 1)

    @property
    def ns_per_spring_step(self) -> float:
        return self.ns_per_step / self.params.n_springs


@dataclasses.dataclass
class RefusedCell:
    """A cell whose parameters ``DragParams`` refuses at construction (a derived scale out of range)."""

    label: str
    overrides: dict[str, Any]
    reason: str


#: Cells at the float limits that must be refused with a ValueError (each hung, overflowed or
#: silently stopped loading before the derived scales were checked).
REFUSED_CELLS: list[tuple[str, dict[str, Any]]] = [
    ("H=10 k0=1e-297 g1=1e12 (width inf: hung)", {"H": 10, "k0": 1e-297, "g1": 1e12}),
    ("f0=g0=0 g1=1e-300 (width 1e-300)", {"f0": 0.0, "g0": 0.0, "g1": 1e-300}),
    ("K=1e-300 (slip per step 1e303)", {"K": 1e-300}),
    ("dt=5e-324 (dU underflows to 0)", {"dt": 5e-324}),
    ("k0=1e15 g1-f0=1e-290 (bucket scale inf)", {"k0": 1e15, "f0": 0.0, "g0": 0.0, "g1": 1e-290}),
]


def env_verdict(overrides: dict[str, Any]) -> str:
    """``accepted`` if ``TaskConfig`` takes this scene with the default task settings, else a short reason."""
    try:
        TaskConfig.from_kwargs(params=dict(BASE, **overrides))
    except ValueError as err:
        text = str(err)
        needs = re.search(r"needs ([0-9.e+]+) sub-steps", text)
        resets = re.search(r"estimated to reset ([0-9.e+]+) springs", text)
        if needs:
            return f"refused: needs {needs.group(1)} sub-steps > max_substeps=1e9"
        if resets:
            return f"refused: ~{resets.group(1)} resets per decision > {MAX_RESETS_PER_DECISION:.0e}"
        return "refused: " + text.split(";")[0][:80]
    return "accepted"


def extreme_cells(quick: bool) -> list[tuple[str, dict[str, Any]]]:
    """(label, overrides of BASE) for every cell of the grid."""
    cells: list[tuple[str, dict[str, Any]]] = [("base d=1 H=100", {})]
    mags = [1e-9, 1e-6, 1e-3, 1e3, 1e6, 1e9] if not quick else [1e-9, 1e9]
    cells += [(f"K={m:g}", {"K": m}) for m in mags]
    cells += [(f"k0={m:g}", {"k0": m}) for m in mags]
    cells += [(f"K={a:g} k0={b:g}", {"K": a, "k0": b}) for a in (1e-9, 1e9) for b in (1e-9, 1e9)]
    for H in ([1, 10, 1000, 10**4, 10**5] if not quick else [1, 10**4]):
        cells.append((f"H={H}", {"H": H}))
    for d in ([10, 100] if not quick else [100]):
        cells.append((f"d={d}", {"d": d}))
    cells.append(("d=100 H=1000", {"d": 100, "H": 1000}))
    vdts = [1e-9, 1e-6, 1e-3, 1e2, 1e4, 1e6, 1e9] if not quick else [1e-9, 1e4, 1e9]
    cells += [(f"v*dt={m:g}", {"v": m}) for m in vdts]
    cells += [("dt=1e-9", {"dt": 1e-9}), ("dt=1e9", {"dt": 1e9}), ("v=1e9 dt=1e-9", {"v": 1e9, "dt": 1e-9})]
    spans = [1e-12, 1e-9, 1e-6, 1e-3, 1.0, 10.0] if not quick else [1e-12, 10.0]
    cells += [(f"g1-g0={s:g}", {"g1": 0.5 + s}) for s in spans]
    cells += [
        ("g0>f0 g1-g0=1e-12", {"g0": 0.6, "g1": 0.6 + 1e-12}),
        ("f0=g0=0", {"f0": 0.0, "g0": 0.0, "g1": 1.0}),
        ("eq.3 K=1e-9", {"K": 1e-9, "exact": False}),
        ("eq.3 K=1e9 (K>>k_t)", {"K": 1e9, "exact": False}),
        ("H=1e5 v*dt=1e9 (all fail)", {"H": 10**5, "v": 1e9}),
        ("H=1e5 v*dt=1e-9", {"H": 10**5, "v": 1e-9}),
        ("H=1e5 K=1e9 k0=1e-9", {"H": 10**5, "K": 1e9, "k0": 1e-9}),
        ("H=1e5 g1-g0=1e-12", {"H": 10**5, "g1": 0.5 + 1e-12}),
        ("H=1 K=1e-9 k0=1e9 v*dt=1e-9", {"H": 1, "K": 1e-9, "k0": 1e9, "v": 1e-9}),
        ("d=100 H=1000 v*dt=1e9 (all fail)", {"d": 100, "H": 1000, "v": 1e9}),
        ("d=100 H=1000 g1-g0=10 K=1e-9", {"d": 100, "H": 1000, "g1": 10.5, "K": 1e-9}),
    ]
    if quick:
        keep = {"H=1e5 v*dt=1e9 (all fail)", "H=1e5 v*dt=1e-9", "f0=g0=0", "eq.3 K=1e9 (K>>k_t)",
                "g0>f0 g1-g0=1e-12", "H=1 K=1e-9 k0=1e9 v*dt=1e-9"}
        cells = [c for c in cells if "H=1e5" not in c[0] and "d=100 H=1000" not in c[0] or c[0] in keep]
    return cells


def cycle_steps(params: DragParams) -> float:
    """Steps to load a relaxed spring through the largest failure compression, (g1-f0)/k0 / dU.

    An upper estimate of the sawtooth period in steps (eq. 4 counts only the
    span g1 - g0 and is in units of time, not steps); ``inf`` when v = 0.
    """
    dU = params.compression_per_step()
    return math.inf if dU == 0 else (params.theta_low + params.theta_span) / dU


def run_cell(label: str, params: DragParams, seed: int, budget: float, target_cycles: float,
             event_ns: float, call_overhead: float, check_work: bool = True) -> CellResult:
    """Run one extreme cell: pieces of growing size until the cycle target or the time budget."""
    sim = Simulator(params, seed=seed)
    checker = Checker(sim)
    period = cycle_steps(params)
    target = target_cycles * period if math.isfinite(period) else 1e6
    target = int(min(max(target, 1000.0), MAX_TOTAL_STEPS))
    piece, calls = 1, 0
    n_av = n_res = n_span = 0
    seconds = 0.0
    while sim.step_count < target and seconds < budget:
        piece = min(piece, target - sim.step_count)
        t0 = time.perf_counter()
        out = sim.advance(piece, force_every=0)
        dt = time.perf_counter() - t0
        seconds += dt
        calls += 1
        checker.checkpoint(out)
        n_av += int(out.stats["avalanches"])
        n_res += int(out.stats["resets"])
        n_span += int(out.stats["spanning"])
        # Grow geometrically, but predict the cost of the next piece from this one.
        rate = dt / piece
        room = (budget - seconds) / rate if rate > 0 else math.inf
        piece = int(max(1, min(4 * piece, room, MAX_TOTAL_STEPS)))
    allowed = call_overhead * calls + event_ns * 1e-9 * (n_av + n_res)
    if check_work and seconds > allowed:
        checker.fail(f"work per step not bounded: {seconds:.3g} s > {allowed:.3g} s allowed "
                     f"for {n_av} avalanches and {n_res} resets")
    steps = sim.step_count
    slope = check_loading_slope(sim, checker, max_window=int(max(1, min(4**12, period / 4))))
    checker.checkpoint()
    return CellResult(
        label=label, params=params, steps=steps, cycles=steps / period if period else math.inf,
        avalanches=n_av, resets=n_res, spanning=n_span, seconds=seconds, calls=calls,
        worst_drift=checker.worst_drift, non_finite=checker.non_finite, slope=slope["slope"],
        failures=checker.failures)


# ----------------------------------------------------------- degenerate cases
@dataclasses.dataclass
class CaseResult:
    name: str
    behaviour: str
    observed: str
    failures: list[str]

    @property
    def ok(self) -> bool:
        return not self.failures


def _first_crossing(theta: float, dU: float) -> int:
    """Smallest m >= 1 with m*dU >= theta in float64 (how the engine counts loading steps)."""
    m = max(1, math.ceil(theta / dU))
    while m * dU < theta:
        m += 1
    while m > 1 and (m - 1) * dU >= theta:
        m -= 1
    return m


def case_equal_thresholds(seed: int) -> CaseResult:
    """g1 == g0 > f0: every spring fails at theta_low, always together."""
    p = DragParams(**dict(BASE, g0=0.6, g1=0.6))
    sim = Simulator(p, seed=seed)
    checker = Checker(sim)
    period = _first_crossing(p.theta_low, p.compression_per_step())
    out = sim.advance(50 * period)
    checker.checkpoint(out)
    av = out.avalanches
    if av.size != 50 or np.any(av["size"] != p.n_springs):
        checker.fail(f"expected 50 spanning avalanches, got sizes {np.unique(av['size'])[:5]}")
    elif np.any(av["step"] != period * np.arange(1, 51)):
        checker.fail("spanning avalanches not exactly periodic")
    if sim.force != p.ambient_force:
        checker.fail("force not back at the ambient force after a whole number of cycles")
    return CaseResult("g1 == g0 > f0", "deterministic thresholds: every avalanche spans the system, "
                      "period = smallest m with m*dU >= (g0-f0)/k0",
                      f"{av.size} spanning avalanches, period {period} steps", checker.failures)


def case_v_zero(seed: int) -> CaseResult:
    """v = 0: no loading; nothing fails, F is constant, steps still count."""
    p = DragParams(**BASE)
    sim = Simulator(p, seed=seed)
    sim.advance(3000)  # a loaded, non-trivial state
    checker = Checker(sim)
    before = (sim.force, sim.compression().copy())
    out = sim.advance(10**15, v=0.0, force_every=10**13)
    checker.checkpoint(out)
    if out.avalanches.size or np.any(out.force != before[0]) or sim.force != before[0]:
        checker.fail("something changed with v = 0")
    if not np.array_equal(sim.compression(), before[1]):
        checker.fail("compressions changed with v = 0")
    if sim.step_count != 3000 + 10**15:
        checker.fail("step count wrong")
    return CaseResult("v = 0", "nothing loads and nothing fails; F stays constant; steps still count",
                      f"10^15 steps, {out.avalanches.size} avalanches, F constant", checker.failures)


def case_single_spring(seed: int) -> CaseResult:
    """H = 1, d = 1: one spring; every failure spans the system and returns F to f0."""
    p = DragParams(**dict(BASE, H=1, K=0.01))
    sim = Simulator(p, seed=seed)
    checker = Checker(sim)
    dU = p.compression_per_step()
    last_force = sim.force
    n_av = 0
    for _ in range(2000):
        x = float(sim.compression()[0, 0])
        out = sim.advance(1)
        checker.records(out)
        if out.avalanches.size:
            n_av += 1
            a = out.avalanches[0]
            slip = p.k0 * (x + dU) / p.K  # D = released/K with no unreset spring left
            if a["size"] != 1 or sim.force != p.f0 or abs(a["slip"] - slip) > 1e-12 * slip:
                checker.fail(f"single-spring avalanche wrong: {a}, F={sim.force}")
        elif abs(sim.force - last_force - p.k0 * dU) > 1e-12 * sim.force:
            checker.fail("single spring did not load by k0*dU")
        last_force = sim.force
    checker.checkpoint()
    return CaseResult("H = 1, d = 1", "one spring: every failure is spanning (s = 1 = N), F returns to f0, "
                      "slip D = k0*x/K", f"{n_av} avalanches in 2000 steps", checker.failures)


def case_width_one(seed: int) -> CaseResult:
    """d = 1 against d = 3: the engine treats columns independently only through U."""
    failures = []
    for d in (1, 3):
        p = DragParams(**dict(BASE, d=d, H=40))
        sim = Simulator(p, seed=seed)
        checker = Checker(sim)
        for _ in range(20):
            checker.checkpoint(sim.advance(500))
        if sim.compression().shape != (40, d):
            checker.fail(f"compression shape {sim.compression().shape} for d={d}")
        if checker.n_avalanches == 0:
            checker.fail("no avalanche")
        failures += [f"d={d}: {f}" for f in checker.failures]
    return CaseResult("d = 1", "a single column: arrays have shape (H, 1); same invariants as d > 1",
                      "d=1 and d=3, 10^4 steps each", failures)


def case_g0_below_f0(seed: int) -> CaseResult:
    failures = []
    try:
        DragParams(**dict(BASE, g0=0.4))
        failures.append("g0 < f0 was accepted")
    except ValueError as err:
        if "g0" not in str(err):
            failures.append(f"error does not name g0: {err}")
        message = str(err)
    return CaseResult("g0 < f0", "rejected with ValueError naming g0",
                      message if not failures else "-", failures)


def case_control_jumps(seed: int, decisions: int) -> CaseResult:
    """K and v change by up to 18 orders of magnitude between consecutive decisions.

    A change applies from the next step and keeps the current force; the first
    quiet step afterwards loads at the new slope.
    """
    p = DragParams(**dict(BASE, H=200))
    sim = Simulator(p, seed=seed)
    checker = Checker(sim)
    rng = np.random.default_rng(seed)
    Ks = [1e-9, 1e-3, 1.0, 1e3, 1e9]
    vs = [0.0, 1e-9, 1e-3, 1.0, 1e3, 1e9]
    for _ in range(decisions):
        K, v = float(rng.choice(Ks)), float(rng.choice(vs))
        n = int(rng.integers(1, 400))
        before = sim.force
        sim.set_controls(K=K, v=v)
        if sim.force != before:
            checker.fail("setting controls changed the force")
        first = sim.advance(1)
        checker.records(first)
        if first.avalanches.size == 0:
            rise = sim.force - before
            expected = p.loading_slope(K) * v * p.dt
            if abs(rise - expected) > SLOPE_RTOL * expected + 8 * EPS * abs(sim.force):
                checker.fail(f"first step after the change rose by {rise!r}, not {expected!r}")
        checker.checkpoint(sim.advance(n - 1))
    return CaseResult("K, v jumps", "a change applies from the next step, keeps F; next quiet step loads "
                      "at the new slope", f"{decisions} decisions, K in [1e-9, 1e9], v in {{0}} u "
                      f"[1e-9, 1e9]; worst drift {checker.worst_drift:.1e}", checker.failures)


def degenerate_cases(seed: int, quick: bool) -> list[CaseResult]:
    return [case_equal_thresholds(seed), case_v_zero(seed), case_single_spring(seed),
            case_width_one(seed), case_g0_below_f0(seed),
            case_control_jumps(seed, 300 if quick else 3000)]


# ----------------------------------------------------------------- env limits
@dataclasses.dataclass
class LongCallResult:
    label: str
    setting: str
    estimate: float  #: estimated work of the call, in spring resets of a scene that fits in the caches
    calls: int  #: compiled calls it was split into
    seconds: float  #: the whole call
    longest: float  #: the longest compiled call: how long Ctrl-C may wait
    failures: list[str]

    @property
    def ok(self) -> bool:
        return not self.failures


@dataclasses.dataclass
class RefusedSetting:
    label: str
    reason: str  #: the error's message, or "**accepted**"
    seconds: float  #: how long the refusal took


def long_calls(quick: bool) -> list[tuple[str, str, Callable[[], Any], Callable[[Any], Any], Callable[[Any], float]]]:
    """``(label, setting, build, call, estimate)`` of every long call: ``build()`` makes the env (not timed),
    ``call(env)`` is the long call, ``estimate(env)`` its estimated work."""
    burn = 2e4 if quick else 2e5  # windows: 1.6e7 and 1.6e8 resets' worth
    n_reset = 256 if quick else 4096
    step_time = 2e4 if quick else 1e5  # time units per decision of the vector step
    one_time = 2e5 if quick else 1e6
    holder = dict(history_length=1, start_action=-1.0, stop_stroke=None)  # K = 1 to fill, then K = 100
    return [
        ("reset with a long burn-in", f"JamDragEnv(burn_in={burn:g})", lambda: JamDragEnv(burn_in=burn),
         lambda env: env.reset(seed=0), lambda env: env.config.reset_work),
        ("vector reset", f"JamDragVectorEnv({n_reset}, burn_in=120)",
         lambda: JamDragVectorEnv(n_reset, parallel=False, burn_in=120.0), lambda env: env.reset(seed=0),
         lambda env: env.num_envs * env.config.reset_work),
        ("vector step", f"JamDragVectorEnv(24, decision_time={step_time:g}) at K = 100",
         lambda: _reset(JamDragVectorEnv(24, parallel=False, decision_time=step_time, **holder)),
         lambda env: env.step(np.ones((24, 1))), lambda env: env.num_envs * env.config.step_work),
        ("single decision", f"JamDragEnv(decision_time={one_time:g}) at K = 100",
         lambda: _reset(JamDragEnv(decision_time=one_time, **holder)), lambda env: env.step(np.ones(1)),
         lambda env: env.config.step_work),
    ]


def _reset(env):
    env.reset(seed=0)
    return env


def run_long_call(label: str, setting: str, build, call, estimate, longest_bound: float,
                  check_time: bool = True) -> LongCallResult:
    """Time ``call(build())`` and every compiled call within it (the serial batch kernel, which the split
    calls run)."""
    env = build()
    times: list[float] = []
    kernel = engine_batch.batch_step_serial

    def timed(*args):
        start = time.perf_counter()
        kernel(*args)
        times.append(time.perf_counter() - start)

    engine_batch.batch_step_serial = timed
    try:
        if isinstance(env, JamDragVectorEnv):
            env._kernel = timed  # chosen at construction
        start = time.perf_counter()
        call(env)
        seconds = time.perf_counter() - start
    finally:
        engine_batch.batch_step_serial = kernel
    failures = []
    if len(times) < 2:
        failures.append(f"not split: {len(times)} compiled call(s)")
    longest = max(times, default=seconds)
    if check_time and longest > longest_bound:
        failures.append(f"a compiled call took {longest:.2f} s > {longest_bound:g} s")
    return LongCallResult(label, setting, float(estimate(env)), len(times), seconds, longest, failures)


#: Settings whose estimated cost is absurd, each refused up front with the setting and the estimate named
#: (each was accepted and ran for minutes, or never returned, in one compiled call).
ABSURD_SETTINGS: list[tuple[str, Callable[[], Any], str]] = [
    ("burn_in=1e6 in H=1000 (JamDragStroke-v0)", lambda: gym.make("JamDragStroke-v0", burn_in=1e6,
                                                                   params={"H": 1000}), "burn_in"),
    ("params H=1e7 (JamDragStroke-v0; not done after 116 s before)",
     lambda: gym.make("JamDragStroke-v0", params={"H": 10**7}), "d*H=10000000"),
    ("num_envs=2^20 (JamDrag-v0; construction not done after 105 s before)",
     lambda: gym.make_vec("JamDrag-v0", num_envs=1 << 20), "num_envs=1048576"),
    ("decision_time=1.5e6 (JamDragStroke-v0: ~6 s per decision)",
     lambda: gym.make("JamDragStroke-v0", decision_time=1.5e6), "decision_time"),
    ("20 sub-environments of 4 s decisions (a step of 80 s)",
     lambda: JamDragVectorEnv(20, decision_time=1e6, history_length=1, start_action=-1.0, stop_stroke=None),
     "num_envs=20"),
]


def refuse_absurd_settings() -> list[RefusedSetting]:
    out = []
    for label, build, name in ABSURD_SETTINGS:
        start = time.perf_counter()
        try:
            build()
            reason = "**accepted (expected an InvalidArgumentError)**"
        except InvalidArgumentError as err:
            reason = str(err) if name in str(err) else f"**does not name {name}**: {err}"
        out.append(RefusedSetting(label, reason, time.perf_counter() - start))
    return out


# --------------------------------------------------------------------- report
@dataclasses.dataclass
class Report:
    quick: bool
    seed: int
    long_runs: list[LongRunResult]
    cells: list[CellResult]
    refused: list[RefusedCell]
    cases: list[CaseResult]
    long_calls: list[LongCallResult]
    absurd: list[RefusedSetting]
    seconds: float
    event_ns: float
    call_overhead: float
    longest_call: float

    @property
    def failures(self) -> list[str]:
        out = []
        for r in self.long_runs:
            out += [f"long run {r.label}: {f}" for f in r.failures]
            if not r.stationary:
                out.append(f"long run {r.label}: not stationary (p = {r.period_p:.2g}, {r.force_p:.2g})")
        out += [f"cell {c.label}: {f}" for c in self.cells for f in c.failures]
        out += [f"cell {c.label}: not refused" for c in self.refused if c.reason.startswith("**accepted")]
        out += [f"case {c.name}: {f}" for c in self.cases for f in c.failures]
        out += [f"long call {c.label}: {f}" for c in self.long_calls for f in c.failures]
        out += [f"setting {c.label}: {c.reason}" for c in self.absurd if c.reason.startswith("**")]
        return out

    @property
    def non_finite(self) -> int:
        return sum(r.non_finite for r in self.long_runs) + sum(c.non_finite for c in self.cells)

    @property
    def worst_drift(self) -> float:
        return max([r.worst_drift for r in self.long_runs] + [c.worst_drift for c in self.cells])

    def markdown(self) -> str:
        lines = ["# Stress report", ""]
        mode = "quick (`--quick`)" if self.quick else "full"
        lines += [f"Mode: {mode}; seed {self.seed}; generated by `python benchmarks/stress.py"
                  f"{' --quick' if self.quick else ''}`.",
                  f"Machine: {os.cpu_count()} cores, Python {platform.python_version()}, "
                  f"numpy {np.__version__}, numba {numba.__version__}. Total time {self.seconds:.0f} s.",
                  "", "## Headline", ""]
        cell_times = [c.seconds for c in self.cells]
        lines += [
            f"- Failures: **{len(self.failures)}**; non-finite values: **{self.non_finite}**.",
            f"- Worst force drift |F - F_exact|/|F_exact| over all checkpoints: **{self.worst_drift:.2e}** "
            f"(limit {DRIFT_TOL:g}).",
            "- Long runs stationary (ANOVA over deciles, p >= 1e-3): "
            + ", ".join(f"{r.label}: period p = {r.period_p:.2f}, mean force p = {r.force_p:.2f}"
                        for r in self.long_runs) + ".",
            f"- Extreme cells: {len(self.cells)} run, each timed; {sum(c.ok for c in self.cells)} passed; "
            f"time per cell {min(cell_times):.3f}-{max(cell_times):.2f} s, total {sum(cell_times):.1f} s. "
            f"The RL task (default task settings on the cell's scene) accepts "
            f"{sum(c.env == 'accepted' for c in self.cells)} of them and refuses the rest up front with the "
            f"reason. {len(self.refused)} further cells at the float limits are refused by `DragParams` "
            f"({sum(not c.reason.startswith('**') for c in self.refused)} with a ValueError).",
            f"- Degenerate cases: {sum(c.ok for c in self.cases)}/{len(self.cases)} behave as documented.",
            f"- Env limits: {sum(c.ok for c in self.long_calls)}/{len(self.long_calls)} long calls return to Python "
            f"within {self.longest_call:g} s (longest compiled call {max(c.longest for c in self.long_calls):.2f} "
            f"s); {sum(not c.reason.startswith('**') for c in self.absurd)}/{len(self.absurd)} absurd settings "
            f"refused up front.",
            ""]
        if self.failures:
            lines += ["### Failures", ""] + [f"- {f}" for f in self.failures] + [""]
        lines += ["## Long runs", "",
                  "A cycle ends with a system-spanning avalanche (s = N). Each run is 10 deciles x "
                  f"{self.long_runs[0].batches} chunks after a 20-cycle warm-up; every chunk end is a "
                  "checkpoint (force drift, every spring below threshold, saved state reloads, records). "
                  "Stationarity: "
                  "one-way ANOVA of the chunk means across deciles.", "",
                  "| scene | cycles | steps | time (s) | checkpoints | worst drift | mean period "
                  "| period p | mean F | F p | max decile dev. period / F |",
                  "|---|---|---|---|---|---|---|---|---|---|---|"]
        for r in self.long_runs:
            dev_T = max(abs(np.array(r.period_deciles) / r.period_mean - 1))
            dev_F = max(abs(np.array(r.force_deciles) / r.force_mean - 1))
            lines.append(f"| {r.label} | {r.cycles:,} | {r.steps:.3e} | {r.seconds:.1f} | {r.checkpoints} "
                         f"| {r.worst_drift:.1e} | {r.period_mean:.2f} | {r.period_p:.2f} | "
                         f"{r.force_mean:.2f} | {r.force_p:.2f} | {dev_T:.2%} / {dev_F:.3%} |")
        lines += ["", "Decile means (period in steps / mean force):", ""]
        for r in self.long_runs:
            lines.append(f"- {r.label}: " + ", ".join(
                f"{t:.2f}/{f:.1f}" for t, f in zip(r.period_deciles, r.force_deciles)))
        lines += ["", "## Extremes", "",
                  "One factor at a time around d=1, H=100, f0=g0=0.5, g1=0.7, K=k0=v=dt=1 (eqs. 1-2), "
                  "plus corners. A cycle here is (g1-f0)/k0 / dU steps, the time to load a relaxed "
                  "spring to the top threshold. Each cell runs pieces of growing size until it covers "
                  "20 cycles (capped at 2^61 steps) or its time budget, with the invariants checked "
                  "after every piece and the loading slope measured over a quiet window at the end. "
                  "'slope err' is |measured/theory - 1| (allowed: 1e-9 plus the rounding of the two "
                  f"force readings). Bounded work: time <= {self.call_overhead * 1e3:g} ms x calls + "
                  f"{self.event_ns:g} ns x (avalanches + resets); ns/(step*N) is the cost per step "
                  "and spring, O(1) where every step is a spanning avalanche.", "",
                  "The 'RL task' column says whether `TaskConfig` accepts the cell's scene with the default "
                  "task settings (`decision_time=2`, `K_range=(1, 100)`, `max_compression_per_step = "
                  "(g1-g0)/k0/4000`, at most 1e9 sub-steps and an estimated 1e8 spring resets per "
                  "decision), and if not, why.", "",
                  "| cell | N | dU/span | steps | cycles | avalanches | resets | spanning | time (s) "
                  "| ns/step | ns/(step*N) | worst drift | slope err | ok | RL task |",
                  "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for c in self.cells:
            p = c.params
            ratio = p.compression_per_step() / p.theta_span if p.theta_span else math.inf
            lines.append(f"| {c.label} | {p.n_springs} | {ratio:.1e} | {c.steps:.2e} | {c.cycles:.3g} "
                         f"| {c.avalanches:,} | {c.resets:,} | {c.spanning:,} | {c.seconds:.3f} "
                         f"| {c.ns_per_step:.3g} | {c.ns_per_spring_step:.3g} | {c.worst_drift:.1e} "
                         f"| {c.slope} | {'yes' if c.ok else '**no**'} | {c.env} |")
        lines += ["", "### Refused at construction", "",
                  "Parameter sets at the float limits whose derived scales would overflow or underflow "
                  "(each hung, gave non-finite values or silently stopped loading before these checks). "
                  "`DragParams` refuses them with a ValueError naming the parameters and the range:", "",
                  "| cell | error |", "|---|---|"]
        for c in self.refused:
            lines.append(f"| {c.label} | {c.reason} |")
        lines += ["", "## Degenerate cases", "", "| case | documented behaviour | observed | ok |",
                  "|---|---|---|---|"]
        for c in self.cases:
            lines.append(f"| {c.name} | {c.behaviour} | {c.observed} | {'yes' if c.ok else '**no**'} |")
        lines += ["", "## Env limits", "",
                  "Long calls of the envs are split into compiled calls of about 1e7 resets' worth "
                  "(`DragBatch.run`; bit-identical to one call), so that Ctrl-C lands between two of them. Each "
                  "compiled call is timed; the longest is how long an interrupt may wait (it must be under "
                  f"{self.longest_call:g} s). Estimated work in spring resets of a scene that fits in the caches.",
                  "", "| call | setting | estimated work | compiled calls | whole call (s) | longest call (s) | ok |",
                  "|---|---|---|---|---|---|---|"]
        for c in self.long_calls:
            lines.append(f"| {c.label} | `{c.setting}` | {c.estimate:.3g} | {c.calls} | {c.seconds:.2f} "
                         f"| {c.longest:.3f} | {'yes' if c.ok else '**no**'} |")
        lines += ["", "Settings whose estimated cost is absurd are refused up front, with an `InvalidArgumentError` "
                  "naming the setting and the estimate:", "", "| setting | refused in (s) | error |", "|---|---|---|"]
        for c in self.absurd:
            lines.append(f"| {c.label} | {c.seconds:.3f} | {c.reason} |")
        lines += ["", "## Notes on float64 resolution", "",
                  "- All stress runs use the fast engine, which works in displacement units. The reference "
                  "engine (the paper transcription, in force units) cannot resolve a threshold span "
                  "g1 - g0 below about eps*g1 (fresh thresholds round onto f0*j) nor a load increment "
                  "k0*j*dU below about eps*f; there it stalls or puts a spring at its threshold right "
                  "after its reset. The property tests restrict it to spans >= 1e-9*g1.",
                  "- When a quiet stretch of m steps is longer than 2^53 (e.g. H = 1, K = 1e-9, k0 = 1e9, "
                  "v*dt = 1e-9: about 10^17 steps between failures), U = U_anchor + m*dU cannot tell "
                  "every step apart, so the step of the next failure is resolved to about m*2^-53 steps "
                  "(a few tens); the force stays exact to 1e-9.",
                  "- The loading slope is measured from two force readings; its allowed error includes "
                  "their rounding, which dominates when the rise over the window is tiny next to F.",
                  ""]
        return "\n".join(lines)


def run(quick: bool = False, seed: int = 0, progress: bool = True, budget: float | None = None,
        event_ns: float = 2000.0, call_overhead: float = 0.002, check_work: bool = True,
        longest_call: float = 2.0, log: Callable[[str], None] = print) -> Report:
    """Run the whole suite; ``check_work=False`` skips the timing-based checks (bounded work, the longest
    compiled call of an env's long call)."""
    start = time.perf_counter()
    Simulator(DragParams(**BASE), seed=seed).advance(10)  # compile the kernels first
    scenes = [("d=1 H=100", DragParams(**dict(BASE, H=100)), 2 * 10**4 if quick else 10**6),
              ("d=1 H=1000 (paper)", DragParams(**dict(BASE, H=1000)), 2 * 10**3 if quick else 10**5)]
    long_runs = []
    for label, params, cycles in scenes:
        long_runs.append(long_run(label, params, cycles, seed, batches=20 if quick else 50,
                                  progress=progress))
        r = long_runs[-1]
        log(f"long run {label}: {r.cycles} cycles, {r.seconds:.1f} s, worst drift {r.worst_drift:.2e}, "
            f"stationary p = {r.period_p:.2f}/{r.force_p:.2f}, failures {len(r.failures)}")
    budget = budget if budget is not None else (0.15 if quick else 2.0)
    cells = []
    specs = extreme_cells(quick)
    refused = []
    for label, overrides in tqdm(specs, desc="extreme cells", disable=not progress, leave=False):
        cells.append(run_cell(label, DragParams(**dict(BASE, **overrides)), seed, budget,
                              target_cycles=20, event_ns=event_ns, call_overhead=call_overhead,
                              check_work=check_work))
        cells[-1].env = env_verdict(overrides)
    for label, overrides in REFUSED_CELLS:
        try:
            DragParams(**dict(BASE, **overrides))
            refused.append(RefusedCell(label, overrides, "**accepted (expected a ValueError)**"))
        except ValueError as err:
            refused.append(RefusedCell(label, overrides, str(err)))
    log(f"extremes: {len(cells)} cells, {sum(c.ok for c in cells)} ok, "
        f"{sum(c.seconds for c in cells):.1f} s")
    cases = degenerate_cases(seed, quick)
    log(f"degenerate cases: {sum(c.ok for c in cases)}/{len(cases)} ok")
    calls = [run_long_call(*spec, longest_call, check_work) for spec in long_calls(quick)]
    absurd = refuse_absurd_settings()
    log(f"env limits: {sum(c.ok for c in calls)}/{len(calls)} long calls ok (longest compiled call "
        f"{max(c.longest for c in calls):.2f} s), {sum(not c.reason.startswith('**') for c in absurd)}/"
        f"{len(absurd)} absurd settings refused")
    return Report(quick=quick, seed=seed, long_runs=long_runs, cells=cells, refused=refused, cases=cases,
                  long_calls=calls, absurd=absurd, seconds=time.perf_counter() - start, event_ns=event_ns,
                  call_overhead=call_overhead, longest_call=longest_call)


def main(argv: Iterable[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="reduced suite (the one the tests run)")
    parser.add_argument("--out", type=Path, default=None,
                        help="write the Markdown report here (default: docs/stress_report.md for a "
                             "full run, nothing for --quick)")
    parser.add_argument("--seed", type=int, default=0, help="seed of every simulator (default 0)")
    parser.add_argument("--budget", type=float, default=None,
                        help="seconds per extreme cell (default 2, or 0.15 with --quick)")
    parser.add_argument("--event-ns", type=float, default=2000.0,
                        help="bounded-work limit: ns per avalanche + reset (default 2000)")
    parser.add_argument("--longest-call", type=float, default=2.0,
                        help="limit on the longest compiled call of an env's long call, seconds (default 2)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")
    args = parser.parse_args(list(argv) if argv is not None else None)
    report = run(quick=args.quick, seed=args.seed, progress=not args.no_progress, budget=args.budget,
                 event_ns=args.event_ns, longest_call=args.longest_call)
    text = report.markdown()
    print(text)
    out = args.out if args.out is not None else (None if args.quick else Path("docs/stress_report.md"))
    if out is not None:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(text)
        print(f"report written to {out}", file=sys.stderr)
    return 1 if report.failures or report.non_finite else 0


if __name__ == "__main__":
    sys.exit(main())
