"""Robust at the edges: every accepted setting finishes finite in bounded time, the rest is refused.

* derived scales (threshold widths, bucket widths, force, slip and reward scales) that
  would overflow or underflow are refused at construction, naming the parameters;
* ``Simulator.advance`` returns to Python at bounded intervals, so Ctrl-C lands quickly
  and leaves a state that loads again;
* ``TaskConfig`` refuses settings that would break the sub-step guarantee
  (``dU <= max_compression_per_step``) or make one decision or reset too expensive;
* sizes that cannot fit in memory are refused before allocating;
* the command line refuses bad arguments with one line and a non-zero exit.
"""

from __future__ import annotations

import functools
import math
import os
import textwrap
import time
import tracemalloc
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from interrupt import interrupt

import jam_env
from jam_env import DragParams, InvalidArgumentError, Simulator
from jam_env.engine import decision
from jam_env.engine.medium import medium_record
from jam_env.engine.params import SCALE_RANGE
from jam_env.engine.simulator import work_per_step
from jam_env.task.config import (
    MAX_RESETS_PER_DECISION,
    MAX_RESETS_PER_RESET,
    TaskConfig,
    control_bounds,
    decision_resets,
)
from jam_env.task.env import JamDragEnv
from jam_env.task.vector import JamDragVectorEnv

ROOT = Path(__file__).resolve().parents[1]
#: Generous wall-clock bound per example (each is sized to take well under a second).
TIME_BOUND = 10.0


def log_uniform(low_exp: float = -300.0, high_exp: float = 300.0):
    """Positive floats log-uniform over 10**low_exp .. 10**high_exp, plus a few exact edge values."""
    exponent = st.one_of(st.floats(low_exp, high_exp), st.floats(-15.0, 15.0))  # wide, and the usual range
    return st.one_of(exponent.map(lambda e: 10.0 ** e), st.sampled_from([5e-324, 1e-308, 1.0, 1e12, 1e15]))


@functools.cache
def warm_up() -> None:
    """Compile (or load) the kernels once, outside the per-example time guards."""
    for engine in ("fast", "reference"):
        Simulator(DragParams(H=5), engine=engine).advance(100)
    env = JamDragEnv(control="both")
    env.reset(seed=0)
    env.step(np.zeros(2, dtype=np.float32))


def all_finite(values) -> bool:
    return all(math.isfinite(v) for v in values)


# ------------------------------------------------------------- item 1: hang
def test_the_hanging_parameter_set_is_refused_naming_the_parameters():
    with pytest.raises(ValueError, match=r"\(g1 - f0\)/k0 must lie in \[1e-100, 1e\+100\]; got inf from "
                                         r"g1=1000000000000.0, f0=0.5, k0=1e-297"):
        DragParams(H=10, k0=1e-297, g1=1e12)


@pytest.mark.parametrize(("overrides", "fragment"), [
    (dict(k0=1e-297, g1=1e12), "largest failure compression"),  # width overflows: the queue looped
    (dict(k0=1e15, f0=0.0, g0=0.0, g1=1e-290), "largest failure compression"),  # bucket scale overflows
    (dict(f0=0.0, g0=0.0, g1=1e-120, k0=1e-30), "force scale"),
    (dict(K=1e-300), "largest slip per step"),
    (dict(v=1e-300, K=1e-20), "compression per step"),
    (dict(dt=5e-324), "compression per step"),
])
def test_derived_scales_that_overflow_or_underflow_are_refused(overrides, fragment):
    with pytest.raises(ValueError, match=fragment) as err:
        DragParams(H=10, **overrides)
    assert "must lie in" in str(err.value) or "at least" in str(err.value)


def test_controls_that_break_a_derived_scale_are_refused_and_change_nothing():
    sim = Simulator(DragParams(H=10))
    with pytest.raises(ValueError, match="largest slip per step"):
        sim.set_controls(K=1e-300, v=5.0)
    with pytest.raises(ValueError, match="compression per step"):
        sim.advance(1, v=1e-300, K=1e-20)
    assert (sim.K, sim.v, sim.dt) == (1.0, 1.0, 1.0)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(d=st.integers(1, 4), H=st.integers(1, 40), f0=st.one_of(st.just(0.0), log_uniform()),
       gap0=st.one_of(st.just(0.0), log_uniform()), gap1=st.one_of(st.just(0.0), log_uniform()),
       K=log_uniform(), k0=log_uniform(), v=st.one_of(st.just(0.0), log_uniform()), dt=log_uniform(),
       exact=st.booleans(), engine=st.sampled_from(["fast", "reference"]),
       n_steps=st.integers(1, 2**62), seed=st.integers(0, 2**32))
def test_every_parameter_set_is_refused_or_runs_finite_in_bounded_time(d, H, f0, gap0, gap1, K, k0, v, dt,
                                                                       exact, engine, n_steps, seed):
    """DragParams fields up to the float limits: a ValueError at construction, or a bounded advance
    (work-limited run length) that finishes fast with finite forces, statistics and records."""
    try:
        params = DragParams(d=d, H=H, f0=f0, g0=f0 + gap0, g1=f0 + gap0 + gap1, K=K, k0=k0, v=v, dt=dt,
                            exact=exact)
    except ValueError:
        return
    assert SCALE_RANGE[0] <= params.theta_low + params.theta_span <= SCALE_RANGE[1]
    warm_up()
    sim = Simulator(params, seed=seed, engine=engine)
    # As many steps as a few compiled calls' worth of estimated work, however long that is.
    n_steps = int(min(n_steps, max(1.0, 3e5 / max(work_per_step(params, params.compression_per_step(), engine),
                                                  1e-300))))
    n_steps = min(n_steps, 2**62)
    start = time.perf_counter()
    out = sim.advance(n_steps, force_every=max(1, n_steps // 100))
    elapsed = time.perf_counter() - start
    assert elapsed < TIME_BOUND, (params, n_steps, elapsed)
    assert sim.step_count == n_steps
    assert all_finite(out.stats.values()) and np.all(np.isfinite(out.force))
    assert np.all(np.isfinite(out.avalanches["slip"])) and np.all(np.isfinite(out.avalanches["force_drop"]))
    assert math.isfinite(sim.force) and math.isfinite(sim.force_exact())
    assert np.all(np.isfinite(sim.compression()))
    Simulator.from_state(sim.get_state())  # the state it left is consistent


# --------------------------------------------------- item 1: interruptible
_INTERRUPT_SCRIPT = textwrap.dedent("""
    import pickle, sys
    from jam_env import DragParams, Simulator
    sim = Simulator(DragParams(H=1000, v=1e6), engine=sys.argv[1])  # every step resets all springs
    sim.advance(2)  # compile / load the kernels
    print("ready", flush=True)
    try:
        sim.advance(10**12, force_every=0, record_avalanches=False)  # hours in one compiled call before
    except KeyboardInterrupt:
        with open(sys.argv[2], "wb") as fh:
            pickle.dump(sim.get_state(), fh)
        print("interrupted", flush=True)
        sys.exit(3)
""")


@pytest.mark.parametrize("engine", ["fast", "reference"])
def test_sigint_during_a_long_advance_lands_fast_and_leaves_a_valid_state(engine, tmp_path):
    import pickle

    state_file = tmp_path / "state.pkl"
    code, latency, err = interrupt(_INTERRUPT_SCRIPT, engine, str(state_file))
    assert code == 3, err
    # A compiled call does ~1e7 resets' worth of work (well under a second on an idle machine);
    # before calls were bounded this one ran for hours.  Generous for a loaded machine.
    assert latency < 20.0
    with open(state_file, "rb") as fh:
        sim = Simulator.from_state(pickle.load(fh))
    assert sim.step_count > 2
    sim.advance(10)


_ENV_INTERRUPT_SCRIPT = textwrap.dedent("""
    import pickle, sys
    import numpy as np
    from jam_env.task.env import JamDragEnv
    # about the most expensive decision the task accepts at this scene: ~1e7 resets (< 1 s)
    env = JamDragEnv(decision_time=2e5, max_compression_per_step=1e-2)
    env.reset(seed=0)
    env.step(np.ones(1, dtype=np.float32))
    print("ready", flush=True)
    try:
        while True:
            env.step(np.ones(1, dtype=np.float32))
    except KeyboardInterrupt:
        with open(sys.argv[1], "wb") as fh:
            pickle.dump(env.get_state(), fh)
        sys.exit(3)
""")


def test_sigint_during_env_steps_lands_fast_and_leaves_a_valid_state(tmp_path):
    import pickle

    state_file = tmp_path / "env.pkl"
    code, latency, err = interrupt(_ENV_INTERRUPT_SCRIPT, str(state_file))
    assert code == 3, err
    assert latency < 20.0  # a decision is bounded up front (MAX_RESETS_PER_DECISION); generous under load
    with open(state_file, "rb") as fh:
        restored = JamDragEnv.from_state(pickle.load(fh))
    if not restored._has_reset:  # the signal landed inside a decision, cut short: the env is to be reset
        with pytest.raises(RuntimeError, match="interrupted"):
            restored.step(np.zeros(1, dtype=np.float32))
        restored.reset(seed=0)
    restored.step(np.zeros(1, dtype=np.float32))


# ---------------------------------- third pass, item 1: every long call lands
#: Each long call below (but the single decision, bounded at ~2 s idle by the cost check) took 15 s or
#: more idle, a minute under load, in one compiled call before resets, burn-ins and decisions were split
#: into calls of bounded work; ``setup`` runs before "ready" (kernels loaded), ``call`` is what the
#: signal interrupts, and the state the process saves on KeyboardInterrupt must load.
_LONG_CALLS = {
    # a reset's burn-in of 1e6 windows: 8e8 resets' worth for the 100 springs (91 s measured before)
    "reset with a long burn-in": ("env = JamDragEnv(burn_in=1e6)", "env.reset(seed=0)"),
    # a reset of 4096 sub-environments, each with a burn-in of 290 windows (9.5e8 altogether)
    "vector reset": ("env = JamDragVectorEnv(4096, parallel=False, burn_in=290.0)", "env.reset(seed=0)"),
    # construction of 131072 sub-environments (Python: their random streams; 3.6 s idle, where 65536 took
    # 1.7 s and could end before a signal sent 1 s after "ready" on a loaded machine)
    "vector construction": ("env = None", "env = JamDragVectorEnv(131072, parallel=False)"),
    # a step of 24 sub-environments whose decisions at K = 100 are each 3.9e7 resets' worth (9.3e8)
    "vector step": ("env = JamDragVectorEnv(24, parallel=False, decision_time=5e5, history_length=1, "
                    "start_action=-1.0, stop_stroke=None); env.reset(seed=0)", "env.step(np.ones((24, 1)))"),
    # one decision of 7.8e7 resets' worth (about 4 s estimated)
    "single decision": ("env = JamDragEnv(decision_time=1e6, history_length=1, start_action=-1.0, "
                        "stop_stroke=None); env.reset(seed=0)", "env.step(np.ones(1))"),
}
_LONG_CALL_SCRIPT = textwrap.dedent("""
    import pickle, sys
    import numpy as np
    from jam_env.task.env import JamDragEnv
    from jam_env.task.vector import JamDragVectorEnv
    warm = JamDragVectorEnv(2, parallel=False, history_length=1)  # load the batch kernels
    warm.reset(seed=0)
    warm.step(np.zeros((2, 1)))
    exec(sys.argv[1])
    print("ready", flush=True)
    try:
        exec(sys.argv[2])
    except KeyboardInterrupt:
        with open(sys.argv[3], "wb") as fh:
            pickle.dump(None if env is None else env.get_state(), fh)
        sys.exit(3)
""")
#: Seconds from SIGINT to the exit.  A split call returns to Python every ~1e7 resets' worth (0.2 s idle,
#: under a second loaded); generous for the shared machine, and below the 15 s of one unsplit call idle.
SIGINT_BOUND = 10.0


@pytest.mark.usefixtures("warm_kernel_cache")
@pytest.mark.parametrize("case", sorted(_LONG_CALLS))
def test_sigint_lands_within_every_long_call_and_leaves_a_state_that_loads(case, tmp_path):
    import pickle

    setup, call = _LONG_CALLS[case]
    state_file = tmp_path / "state.pkl"
    code, latency, err = interrupt(_LONG_CALL_SCRIPT, setup, call, str(state_file), delay=1.0,
                                   timeout=SIGINT_BOUND)
    print(f"{case}: SIGINT landed after {latency:.2f} s")
    assert code == 3 and latency < SIGINT_BOUND, (case, code, latency, err)
    with open(state_file, "rb") as fh:
        state = pickle.load(fh)
    if state is not None:
        env = (JamDragEnv if state["format"] == "jam_env.JamDragEnv" else JamDragVectorEnv).from_state(state)
        assert not env._has_reset  # an interrupted reset or step (half run) must be followed by a reset
        with pytest.raises(RuntimeError, match=r"interrupted .*call reset\(\) first"):
            env.step(env.action_space.sample())


def _episodes(make, n_resets: int = 2, n_steps: int = 40) -> list:
    """Everything an env returns over a few episodes of random actions, and its final saved arrays."""
    env = make()
    rng = np.random.default_rng(1)
    out = []
    for episode in range(n_resets):
        out.append(env.reset(seed=7 + episode))
        for _ in range(n_steps):
            out.append(env.step(rng.uniform(-1, 1, env.action_space.shape)))
    state = env.get_state()
    arrays = state["batch"]["arrays"]
    return out + [arrays[name] for name in sorted(arrays)]


def _flat(value) -> list:
    """``value`` as a flat list of numbers and strings (dicts by key), for an exact comparison."""
    if value is None:
        return [None]
    if isinstance(value, dict):
        return [x for key in sorted(value) for x in [key, *_flat(value[key])]]
    if isinstance(value, (tuple, list)):
        return [x for item in value for x in _flat(item)]
    array = np.asarray(value)
    if array.dtype == object:
        return [x for item in array.ravel() for x in _flat(item)]
    return [array.dtype.str, array.shape, array.tobytes()]


@pytest.mark.parametrize("kwargs", [
    jam_env.TASK_IDS["JamDrag-v0"],  # hidden medium, sensor noise, workspace: ends episodes
    dict(control="both", params={"d": 2, "H": 30}, history_length=4),
    dict(params={"g0": 0.7, "g1": 0.7, "H": 30}, history_length=3),  # heap queue, every avalanche spans
    dict(terminate_on_spanning=True, params={"H": 20}, burn_in=0.0),
])
@pytest.mark.parametrize("vector", [False, True])
def test_calls_split_by_the_work_budget_give_the_unsplit_results_bit_for_bit(kwargs, vector, monkeypatch):
    """A budget of a few resets per call splits every reset, burn-in and decision into many calls
    (tens per reset); observations, rewards, flags, infos and the saved arrays stay the same bits."""
    from jam_env.engine import batch, simulator

    if vector:
        def make():
            return JamDragVectorEnv(3, max_episode_steps=15, autoreset_mode="SameStep", parallel=False, **kwargs)
    else:
        def make():
            return JamDragEnv(**kwargs)
    whole = _episodes(make)
    continued = []
    kernel = batch.batch_step_serial

    def counting(*args):
        continued.append(bool(np.any(args[8] == decision.MODE_CONTINUE)))
        kernel(*args)

    monkeypatch.setattr(batch, "batch_step_serial", counting)
    monkeypatch.setattr(simulator, "WORK_PER_CALL", 20.0)
    split = _episodes(make)
    assert sum(continued) > 0  # resets (and decisions) were cut short and taken up again
    assert _flat(split) == _flat(whole)


def test_settings_whose_cost_is_absurd_are_refused_naming_the_setting_and_the_estimate():
    import gymnasium as gym

    cases = [
        (lambda: gym.make("JamDragStroke-v0", burn_in=1e6, params={"H": 1000}),
         ["reset()", "burn_in=1000000.0", "about 400 s"]),
        (lambda: gym.make("JamDragStroke-v0", params={"H": 10**7}), ["reset()", "425 ns each for d*H=10000000"]),
        (lambda: gym.make("JamDragStroke-v0", decision_time=1.5e6), ["a decision", "decision_time (got 1500000.0)"]),
        (lambda: gym.make_vec("JamDrag-v0", num_envs=1 << 20), ["num_envs=1048576", "reset()", "at most 102778"]),
        (lambda: JamDragVectorEnv(20, decision_time=1e6, history_length=1, start_action=-1.0, stop_stroke=None),
         ["num_envs=20", "a step of every sub-environment", "at most 12"]),
    ]
    for build, fragments in cases:
        start = time.perf_counter()
        with pytest.raises(InvalidArgumentError) as err:
            build()
        assert time.perf_counter() - start < 5.0  # refused up front, before any of the work
        for fragment in fragments:
            assert fragment in str(err.value), str(err.value)


def test_splitting_advance_into_calls_keeps_records_and_forces_exact(monkeypatch):
    """Many compiled calls per advance (a tiny work budget) give the same trajectory bit for bit."""
    import jam_env.engine.simulator as simulator

    params = DragParams(H=50)
    whole = Simulator(params, seed=4).advance(30000, force_every=7)
    monkeypatch.setattr(simulator, "WORK_PER_CALL", 50.0)
    split = Simulator(params, seed=4).advance(30000, force_every=7)
    np.testing.assert_array_equal(whole.force, split.force)
    np.testing.assert_array_equal(whole.avalanches, split.avalanches)
    for name, value in whole.stats.items():  # sums over quiet stretches associate differently
        assert split.stats[name] == pytest.approx(value, rel=1e-12), name


# ------------------------------------------- items 2 and 3: task settings
@pytest.mark.parametrize(("kwargs", "fragments"), [
    # the sub-step cap would bind: dU would exceed max_compression_per_step silently
    (dict(params=dict(g1=0.5 + 1e-12)), ["sub-steps", "max_substeps=1000000000", "max_compression_per_step"]),
    (dict(decision_time=1e8), ["sub-steps", "decision_time=100000000.0"]),
    (dict(control="velocity", v_range=(1.0, 1e9)), ["sub-steps", "v_max=1000000000.0"]),
    # affordable sub-steps, but far too many resets per decision
    (dict(decision_time=1e8, max_compression_per_step=1.0), ["estimated to reset", "decision_time"]),
    (dict(history_length=4096, decision_time=1e5),
     ["reset()", "history_length=4096"]),
    # derived scales that overflow (NaN / -inf rewards before)
    (dict(K_range=(1e-300, 1e12)), ["K_range[1]/K_range[0]"]),
    (dict(params=dict(f0=0.0, g0=0.0, g1=1e-300)), ["largest failure compression"]),
    (dict(params=dict(v=1e-280, K=1e-20), control="velocity", v_range=(0.5, 1.0)), ["compression per step"]),
    (dict(params=dict(v=1e-120), control="velocity"), ["progress term"]),
    (dict(K_range=(1e-80, 1e12), params=dict(K=1e12)), ["slip of a sub-step"]),
    (dict(max_compression_per_step=1e-250), ["burn-in"]),
])
def test_task_settings_that_cannot_be_honoured_are_refused(kwargs, fragments):
    with pytest.raises(ValueError) as err:
        TaskConfig.from_kwargs(**kwargs)
    for fragment in fragments:
        assert fragment in str(err.value), str(err.value)


def test_the_default_and_paper_settings_are_accepted():
    for scene in ("default", "paper_fig2a", "paper_fig2b", "paper_fig2c", "paper_fig3b_soft"):
        for control in ("stiffness", "velocity", "both"):
            TaskConfig.from_kwargs(scene=scene, control=control)


_CONTROL = st.sampled_from(["stiffness", "velocity", "both"])


def maybe(strategy):
    """``None`` (keep the default) or a value from ``strategy``."""
    return st.none() | strategy


_PARAMS = st.fixed_dictionaries({}, optional={
    "d": st.integers(1, 3), "H": st.integers(1, 30), "f0": st.just(0.0) | log_uniform(),
    "g0_gap": st.just(0.0) | log_uniform(), "g1_gap": log_uniform(), "K": log_uniform(), "k0": log_uniform(),
    "v": st.just(0.0) | log_uniform(), "exact": st.booleans()})


def scene_params(drawn: dict) -> dict:
    """DragParams overrides from drawn values; thresholds as gaps above f0 (default f0=0.5, gaps 0, 0.2)."""
    out = {k: v for k, v in drawn.items() if not k.endswith("_gap")}
    f0 = drawn.get("f0", 0.5)
    if "g0_gap" in drawn or "g1_gap" in drawn or "f0" in drawn:
        out["g0"] = f0 + drawn.get("g0_gap", 0.0)
        out["g1"] = out["g0"] + drawn.get("g1_gap", 0.2)
    out.setdefault("H", 20)
    return out


@settings(max_examples=50, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(params=_PARAMS, control=_CONTROL, decision_time=maybe(log_uniform()), K_lo=maybe(log_uniform()),
       K_hi=log_uniform(), v_lo=st.just(0.0) | log_uniform(), v_hi=maybe(log_uniform()),
       max_du=maybe(log_uniform()), burn_in=st.floats(0.0, 3.0),
       weights=st.fixed_dictionaries({"slip": st.floats(-1e12, 1e12), "progress": st.floats(-1e12, 1e12)}),
       history_length=st.integers(1, 3), actions=st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3),
       seed=st.integers(0, 2**31))
def test_every_task_setting_is_refused_or_steps_finite(params, control, decision_time, K_lo, K_hi, v_lo, v_hi,
                                                       max_du, burn_in, weights, history_length, actions, seed):
    """TaskConfig kwargs up to the float limits: a ValueError at construction, or decisions whose dU
    keeps the guarantee and a reset and a few steps with finite reward, observation and info."""
    kwargs = dict(params=scene_params(params), control=control, max_compression_per_step=max_du,
                  burn_in=burn_in, reward_weights=weights, history_length=history_length)
    if decision_time is not None:
        kwargs["decision_time"] = decision_time
    if K_lo is not None:
        kwargs["K_range"] = (min(K_lo, K_hi), max(K_lo, K_hi))
    if v_hi is not None:
        kwargs["v_range"] = (min(v_lo, v_hi), max(v_lo, v_hi))
    try:
        config = TaskConfig.from_kwargs(**kwargs)
    except ValueError:
        return
    task = config.task_record()[0]
    assert all(np.all(np.isfinite(task[name])) for name in task.dtype.names if name not in ("stop_stroke",
                                                                                             "workspace"))
    p = config.params
    med = medium_record(p)[0]
    max_du = config.max_compression_for(p)
    K_lo, K_hi, v_lo, v_hi = control_bounds(config)
    for K_a, v_a in ((K_lo, v_lo), (K_hi, v_hi), (K_lo, v_hi), (K_hi, v_lo)):  # the sub-step guarantee
        n, dU = decision.plan_decision(task, med, max_du, K_a, v_a)
        assert 1 <= n <= config.max_substeps
        assert dU <= max_du * (1 + 1e-12)
    assert decision_resets(config, p, K_hi, v_hi) <= MAX_RESETS_PER_DECISION
    if decision_resets(config, p, K_hi, v_hi) * (history_length + 3) > 1e6:
        return  # accepted, but too slow for this test's time guard (the cost bound is tested above)
    warm_up()
    env = JamDragEnv(**kwargs)
    start = time.perf_counter()
    obs, info = env.reset(seed=seed)
    assert np.all(np.isfinite(obs))
    for a in actions:
        obs, reward, terminated, truncated, info = env.step(np.full(config.action_dim, a, dtype=np.float32))
        assert np.all(np.isfinite(obs)) and math.isfinite(reward), (kwargs, obs, reward, info)
        assert all_finite(list(info.values())), info
    assert time.perf_counter() - start < TIME_BOUND
    assert MAX_RESETS_PER_RESET >= 1


# ------------------------------------------------------------ item 8: sizes
def test_a_batch_that_cannot_fit_is_refused_before_allocating():
    start = time.perf_counter()
    with pytest.raises(ValueError, match=r"num_envs=1000 .*H=1000000 .*needs [0-9.e+]+ bytes"):
        JamDragVectorEnv(1000, params={"H": 10**6})
    assert time.perf_counter() - start < 5.0


def _peak_bytes_refusing(load, state, match: str) -> int:
    """Peak Python allocation while ``load(state)`` raises the ``ValueError`` matching ``match``."""
    tracemalloc.start()
    try:
        with pytest.raises(ValueError, match=match):
            load(state)
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


def test_a_saved_batch_claiming_a_huge_num_envs_is_refused_before_allocating():
    env = JamDragVectorEnv(2, params={"H": 20})
    env.reset(seed=0)
    state = env.get_state()
    state["batch"]["num_envs"] = 10**9
    assert _peak_bytes_refusing(JamDragVectorEnv.from_state, state, r"num_envs=1000000000 .*bytes") < 50 * 2**20


@pytest.mark.parametrize("engine", ["fast", "reference"])
def test_a_saved_simulator_with_a_huge_scene_checks_shapes_before_allocating(engine):
    state = Simulator(DragParams(H=20), engine=engine).get_state()
    state["params"]["H"] = 5 * 10**7
    match = r"must have shape \(50000000,\) for d=1, H=50000000"
    assert _peak_bytes_refusing(Simulator.from_state, state, match) < 50 * 2**20


def test_force_samples_that_cannot_fit_are_refused_and_change_nothing():
    sim = Simulator(DragParams(H=10))
    with pytest.raises(ValueError, match=r"force samples .*force_every=1.*bytes"):
        sim.advance(10**15, K=2.0, force_every=1)
    assert (sim.K, sim.step_count) == (1.0, 0)


# --------------------------------------------------------------- item 9: CLI
@pytest.mark.parametrize(("argv", "fragment", "code"), [
    (["demo", "--out", "{file}"], "exists and is not a directory", 2),
    (["demo", "--out", "{file}/deeper"], "is not a directory", 2),
    (["reproduce", "--out", "{file}/deeper/still"], "is not a directory", 2),
    (["demo", "--out", "/proc/jam_env_test/deeper"], "is not writable", 2),
    (["demo", "--out", ""], "empty string", 2),
    (["reproduce", "--out", "{file}"], "exists and is not a directory", 2),
    (["reproduce", "--workers", str((os.cpu_count() or 1) + 10)], "the number of cores", 2),
    (["demo", "--out", "{tmp}/new", "--steps", "1000000000000"], "estimated at", 1),
    (["demo", "--out", "{tmp}/new", "--seed", "-1"], "seed must be", 1),
    (["demo", "--out", "{tmp}/new", "--H", "100000000"], "H must be", 1),
])
def test_cli_bad_arguments_give_one_line_and_write_nothing(argv, fragment, code, tmp_path, capsys):
    """In process: argparse errors exit 2 (usage plus one error line), checked inputs exit 1 with one
    ``error:`` line; no exception escapes and nothing is written."""
    from jam_env import cli

    existing = tmp_path / "a_file"
    existing.write_text("keep")
    argv = [a.format(file=existing, tmp=tmp_path) for a in argv]
    with pytest.raises(SystemExit) as exc:
        cli.main(argv)
    if code == 2:
        assert exc.value.code == 2
        message = capsys.readouterr().err
    else:  # SystemExit("error: ...") prints the line and exits 1
        assert isinstance(exc.value.code, str) and exc.value.code.startswith("error: ")
        message = exc.value.code
    assert fragment in message
    assert len([line for line in message.splitlines() if "error" in line.lower()]) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a_file"] and existing.read_text() == "keep"
