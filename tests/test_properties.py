"""Property-based tests of the physics (hypothesis).

* The two engines agree step for step on random small scenes, seeds and
  random sequences of control changes.
* The invariants hold on random action sequences, including boundary and
  extreme values of K, k0, v, dt, H, d and the threshold span:
  F == force_exact() to 1e-9 relative; 0 <= compression < failure compression
  for every spring after every call; 1 <= s <= N, slip >= 0 and finite,
  steps strictly increasing; statistics consistent with the records; a
  control change keeps F and the next quiet step loads at the new slope
  ``k_t*K/(k_t+K)`` (eqs. 1-2) or ``K`` (eq. 3).
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from jam_env import ENGINES, DragParams, Simulator

EPS = float(np.finfo(np.float64).eps)
DRIFT_RTOL = 1e-9
SETTINGS = settings(deadline=None, max_examples=40, suppress_health_check=[HealthCheck.too_slow])


def log_uniform(lo: float, hi: float, *boundary: float):
    """Log-uniform floats in [lo, hi], with ``boundary`` values drawn often."""
    body = st.floats(math.log10(lo), math.log10(hi)).map(lambda e: float(10.0**e))
    return st.sampled_from(boundary) | body if boundary else body


def theta_max(p: DragParams) -> float:
    return p.theta_low + p.theta_span


def velocity_for(p: DragParams, K: float, load: float, dt: float = 1.0) -> float:
    """The v that gives a compression per step of ``load`` times the largest failure compression."""
    return load * theta_max(p) / p.compression_per_step(K=K, v=1.0, dt=dt)


# ------------------------------------------------------------ engine agreement
@st.composite
def agreement_scene(draw) -> tuple[DragParams, float]:
    """A small scene in the regime where both engines resolve every step in float64."""
    f0 = draw(st.sampled_from([0.0, 0.5]) | st.floats(0.0, 2.0))
    g0 = f0 + draw(st.sampled_from([0.0]) | st.floats(0.0, 1.0))
    g1 = g0 + draw(st.floats(1e-3, 2.0))
    params = DragParams(d=draw(st.integers(1, 3)), H=draw(st.integers(1, 40)), f0=f0, g0=g0, g1=g1,
                        K=draw(log_uniform(1e-2, 1e2, 1.0)), k0=draw(log_uniform(1e-2, 1e2, 1.0)),
                        exact=draw(st.booleans()))
    load = draw(log_uniform(1e-3, 3.0))  # dU as a fraction of the largest failure compression
    return params.replace(v=velocity_for(params, params.K, load)), load


def assert_runs_agree(ref, fast, params: DragParams) -> None:
    a, b = ref.avalanches, fast.avalanches
    assert a.size == b.size
    for field in ("step", "size", "depth"):
        np.testing.assert_array_equal(a[field], b[field], err_msg=field)
    np.testing.assert_allclose(b["slip"], a["slip"], rtol=1e-9, atol=0)
    scale = params.g1 * params.depth_sum  # force of every spring at the top threshold
    np.testing.assert_allclose(fast.force, ref.force, rtol=1e-9, atol=1e-12 * scale)
    assert fast.stats["spanning"] == ref.stats["spanning"]
    assert fast.stats["resets"] == ref.stats["resets"]


@SETTINGS
@given(scene=agreement_scene(), seed=st.integers(0, 2**64 - 1))
def test_engines_agree_on_random_small_scenes(scene, seed):
    params, load = scene
    n_steps = int(min(4000, 12 / load + 20))
    ref = Simulator(params, seed=seed, engine="reference").advance(n_steps)
    fast = Simulator(params, seed=seed, engine="fast").advance(n_steps)
    assert_runs_agree(ref, fast, params)


decision = st.tuples(st.integers(0, 400), log_uniform(1e-2, 1e2, 1.0),
                     st.sampled_from([0.0]) | log_uniform(1e-3, 2.0))


@SETTINGS
@given(scene=agreement_scene(), seed=st.integers(0, 2**64 - 1),
       decisions=st.lists(decision, min_size=1, max_size=8))
def test_engines_agree_on_random_action_sequences(scene, seed, decisions):
    params, _ = scene
    ref = Simulator(params, seed=seed, engine="reference")
    fast = Simulator(params, seed=seed, engine="fast")
    for n, K, load in decisions:
        v = velocity_for(params, K, load)
        assert_runs_agree(ref.advance(n, K=K, v=v), fast.advance(n, K=K, v=v), params)
        assert ref.step_count == fast.step_count
        assert math.isclose(ref.force, fast.force, rel_tol=1e-9, abs_tol=1e-12 * params.g1 * params.depth_sum)


@settings(deadline=None, max_examples=25)
@given(f0=st.floats(0.0, 2.0), gap=log_uniform(1e-6, 1.0), K=log_uniform(1e-3, 1e3, 1.0),
       k0=log_uniform(1e-3, 1e3, 1.0), load=log_uniform(1e-4, 0.5), H=st.integers(1, 50),
       d=st.integers(1, 3), seed=st.integers(0, 2**64 - 1))
def test_equal_thresholds_give_exactly_periodic_spanning_avalanches(f0, gap, K, k0, load, H, d, seed):
    """g1 == g0 > f0: every spring fails at the same compression (g0-f0)/k0, so every avalanche
    spans the system and the period is the smallest m with m*dU >= (g0-f0)/k0."""
    base = DragParams(d=d, H=H, f0=f0, g0=f0 + gap, g1=f0 + gap, K=K, k0=k0)
    params = base.replace(v=velocity_for(base, K, load))
    dU, theta = params.compression_per_step(), params.theta_low
    assume(dU > 0 and theta > 0)
    period = max(1, math.ceil(theta / dU))
    while period * dU < theta:
        period += 1
    while period > 1 and (period - 1) * dU >= theta:
        period -= 1
    out = Simulator(params, seed=seed).advance(20 * period)
    av = out.avalanches
    assert np.all(av["size"] == params.n_springs)
    np.testing.assert_array_equal(av["step"], period * np.arange(1, 21))


# ------------------------------------------------ invariants, extreme actions
@st.composite
def extreme_scene(draw) -> DragParams:
    f0 = draw(st.sampled_from([0.0, 0.5, 1e3]) | st.floats(0.0, 10.0))
    gap = draw(st.sampled_from([0.0]) | log_uniform(1e-12, 10.0, 1e-12, 10.0))
    span = draw(log_uniform(1e-12, 10.0, 1e-12, 0.2, 10.0))
    span = 0.0 if gap > 0 and draw(st.booleans()) and draw(st.booleans()) else span  # g1 == g0
    return DragParams(d=draw(st.integers(1, 3)), H=draw(st.sampled_from([1, 2, 200]) | st.integers(1, 200)),
                      f0=f0, g0=f0 + gap, g1=f0 + gap + span,
                      K=draw(log_uniform(1e-9, 1e9, 1e-9, 1e9, 1e15)),
                      k0=draw(log_uniform(1e-9, 1e9, 1e-9, 1e9, 1e15)), exact=draw(st.booleans()))


action = st.tuples(
    st.integers(0, 300) | st.just("long"),  # steps; "long": ~20 cycles, or 2**40 steps if nothing loads
    log_uniform(1e-9, 1e9, 1e-9, 1e9, 1e15),  # K
    st.sampled_from([0.0, 1e-9, 1e9, 1e15]) | log_uniform(1e-9, 1e9),  # v
    log_uniform(1e-9, 1e9, 1e-9, 1.0, 1e9, 1e15),  # dt
)


class InvariantChecker:
    def __init__(self, sim: Simulator) -> None:
        self.sim = sim
        self.last_step = 0

    def after(self, out, start_step: int) -> None:
        sim, p = self.sim, self.sim.params
        av = out.avalanches
        assert sim.step_count == start_step + out.n_steps
        values = [v for v in out.stats.values() if v != -math.inf]
        assert np.all(np.isfinite(values)) and np.all(np.isfinite(out.force))
        if av.size:
            assert av["size"].min() >= 1 and av["size"].max() <= p.n_springs
            assert np.all(np.isfinite(av["slip"])) and np.all(av["slip"] >= 0)
            assert np.all(np.isfinite(av["force_drop"]))
            assert av["depth"].min() >= 1 and av["depth"].max() <= p.H
            assert av["step"][0] > max(self.last_step, start_step) and np.all(np.diff(av["step"]) > 0)
            assert av["step"][-1] <= sim.step_count
            self.last_step = int(av["step"][-1])
        assert out.stats["avalanches"] == av.size
        assert out.stats["resets"] == av["size"].sum()
        assert out.stats["spanning"] == np.count_nonzero(av["size"] == p.n_springs)
        force, exact = sim.force, sim.force_exact()
        assert math.isfinite(force) and math.isfinite(exact)
        assert abs(force - exact) <= DRIFT_RTOL * abs(exact), (force, exact)
        x, theta = sim.compression(), sim.failure_compression()
        assert np.all(np.isfinite(x)) and np.all(np.isfinite(theta))
        assert np.all(x >= 0) and np.all(x < theta)


def steps_for(sim: Simulator, n) -> int:
    if n != "long":
        return n
    dU = sim.compression_per_step
    if dU == 0:
        return 2**40
    return int(min(2**40, 20 * theta_max(sim.params) / dU + 1))


@settings(deadline=None, max_examples=60, suppress_health_check=[HealthCheck.too_slow])
@given(params=extreme_scene(), seed=st.integers(0, 2**64 - 1), engine=st.sampled_from(ENGINES),
       actions=st.lists(action, min_size=1, max_size=10))
def test_invariants_hold_on_random_action_sequences(params, seed, engine, actions):
    if engine == "reference":
        # The paper transcription works in force units: a threshold span below ~eps*g1 rounds
        # fresh thresholds onto f0*j (a spring at its threshold right after its reset).  The fast
        # engine works in displacement units and has no such limit.
        assume(params.g1 - params.g0 >= 1e-9 * params.g1)
    sim = Simulator(params, seed=seed, engine=engine)
    # Rounding of F: the fast engine keeps it as anchor + m*rise; the reference sums N springs.
    force_ulps = 8 + (params.n_springs if engine == "reference" else 0)
    if engine == "reference":  # O(N) per step: keep its runs short
        actions = [(min(steps_for(sim, n), 300) if n == "long" else n, K, v, dt) for n, K, v, dt in actions]
    check = InvariantChecker(sim)
    for n, K, v, dt in actions:
        before = sim.force
        sim.set_controls(K=K, v=v, dt=dt)
        assert sim.force == before  # a change applies from the next step and keeps F
        n = steps_for(sim, n)
        if n == 0:
            continue
        start = sim.step_count
        first = sim.advance(1, force_every=1)
        check.after(first, start)
        if first.avalanches.size == 0:  # a quiet step: F rises at the new slope
            rise, expected = sim.force - before, params.loading_slope(K) * v * dt
            assert abs(rise - expected) <= 1e-9 * expected + force_ulps * EPS * abs(sim.force), (rise, expected)
        start = sim.step_count
        check.after(sim.advance(n - 1, force_every=0), start)
