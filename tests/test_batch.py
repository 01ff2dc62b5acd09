"""``jam_env/engine``: the packed rows, the decision plan, the control mapping and the holder."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import jam_env  # noqa: F401  (registers the environments)
from jam_env.engine import decision, fast, rows
from jam_env.engine.batch import DragBatch
from jam_env.engine.medium import medium_record
from jam_env.engine.simulator import Simulator
from jam_env.task import TaskConfig


@pytest.mark.parametrize("params", [None, {"g0": 0.7, "g1": 0.7}])  # bucket queue, heap queue
def test_row_layouts_are_contiguous_and_size_the_batch_rows(params):
    config = TaskConfig.from_kwargs(params=params)
    n = config.params.n_springs
    med = medium_record(config.params)[0]
    f_row, i_row = rows.row_layouts(med)
    assert f_row.fstate == 0 and i_row.istate == 0
    assert f_row.R - f_row.fstate == fast.FSTATE_LEN and i_row.rcount - i_row.istate == fast.ISTATE_LEN
    assert list(f_row) == sorted(f_row) and list(i_row) == sorted(i_row)
    b = DragBatch(config, 2)
    assert (b.fbuf.shape, b.ibuf.shape) == ((2, f_row.end), (2, i_row.end))
    assert (b.float_layout, b.int_layout) == (f_row, i_row)
    heap = i_row.queue - i_row.heap_index
    assert heap == f_row.end - f_row.heap_keys == (0 if med["buckets"] else n)


def test_engine_state_views_hold_what_a_simulator_would():
    """After a reset, the row parts are a valid fast-engine state (``validate_fast_state`` passes)."""
    env = gym.make("JamDragStroke-v0").unwrapped
    env.reset(seed=5)
    b = env._batch
    parts = b.engine_state(0)
    p = b.config.params
    assert {name: part.shape for name, part in parts.items()} == {
        "fstate": (fast.FSTATE_LEN,), "R": (p.n_springs,), "theta": (p.n_springs,), "P": (p.n_springs,),
        "istate": (fast.ISTATE_LEN,), "rcount": (p.n_springs,)}
    assert np.shares_memory(parts["R"], b.fbuf) and np.shares_memory(parts["rcount"], b.ibuf)
    np.testing.assert_array_equal(b.compression(0).ravel(),
                                  fast.state_compression(parts["fstate"], parts["istate"]) - parts["R"])
    np.testing.assert_array_equal(b.failure_compression(0).ravel(), parts["theta"])
    assert b.force(0) == fast.state_force(parts["fstate"], parts["istate"], p.k_t)


@pytest.mark.parametrize("exact", [True, False])
def test_plan_decision_keeps_the_step_bound_and_uses_the_loading_formula(exact):
    config = TaskConfig.from_kwargs(params={"exact": exact})
    task = config.task_record()[0]
    p = config.params
    med = medium_record(p)[0]
    max_du = config.max_compression_for(p)
    for K, v in ((1.0, 0.5), (30.0, 1.0), (100.0, 2.0)):
        n, dU = decision.plan_decision(task, med, max_du, K, v)
        assert dU <= max_du
        assert n == max(1, math.ceil(Simulator(p.replace(K=K, v=v, dt=config.decision_time))
                                     .compression_per_step / max_du))
        assert dU == p.compression_per_step(K, v, config.decision_time / n)


def test_controls_from_action_maps_the_ends_of_the_ranges():
    config = TaskConfig.from_kwargs(control="both", K_range=(2.0, 50.0), v_range=(0.5, 1.5))
    task = config.task_record()[0]
    assert decision.controls_from_action(task, -1.0, -1.0) == pytest.approx((2.0, 0.5))
    assert decision.controls_from_action(task, 1.0, 1.0) == pytest.approx((50.0, 1.5))
    assert decision.controls_from_action(task, 0.0, 0.0) == pytest.approx((10.0, math.sqrt(0.5 * 1.5)))  # log scales
    assert decision.controls_from_action(task, 7.0, -7.0) == pytest.approx((50.0, 0.5))  # clipped
    for control in ("stiffness", "velocity"):
        task = TaskConfig.from_kwargs(control=control).task_record()[0]
        K, v = decision.controls_from_action(task, 1.0, -1.0)
        p = TaskConfig.from_kwargs().params
        assert (K == p.K) == (control == "velocity") and (v == p.v) == (control == "stiffness")


def test_limit_stop_travel_keeps_the_stop_in_its_stroke():
    task = TaskConfig.from_kwargs(stop_stroke=10.0).task_record()[0]
    force = 1000.0
    K, moved, position = decision.limit_stop_travel(task, 1.0, 100.0, 0.0, force)  # softening moves the stop back
    assert abs(moved) == pytest.approx(10.0) and K > 1.0 and position == -10.0
    K, moved, position = decision.limit_stop_travel(task, 90.0, 100.0, 0.0, force)  # a small change passes as asked
    assert K == 90.0 and moved == pytest.approx(force * (1 / 100.0 - 1 / 90.0)) and position == moved


def test_the_stop_never_passes_its_stroke_by_rounding():
    """K driven to the ends of its range for thousands of decisions: the stop's position stays within the
    stroke exactly (it reached 50.000000000000036 before the move was trimmed)."""
    for H in (100, 1000):
        env = jam_env.JamDragEnv(params={"H": H}, stop_stroke=50.0)
        env.reset(seed=0)
        worst = 0.0
        for i in range(3000 if H == 100 else 600):
            _, _, _, _, info = env.step(np.array([1.0 if i % 2 else -1.0], dtype=np.float32))
            worst = max(worst, abs(info["stop_position"]))
        assert worst <= 50.0
        assert worst > 49.0  # the stroke was used to its end


@pytest.mark.parametrize(("params", "stroke"), [({"d": 2, "H": 60}, 30.0), ({"H": 250}, 7.5)])
def test_the_stop_never_passes_its_stroke_by_rounding_in_the_vector_env(params, stroke):
    """The same in the native vector env, with other widths, depths and strokes, K driven to the ends of its
    range by every sub-environment (each with its own thresholds and stop)."""
    venv = jam_env.JamDragVectorEnv(4, params=params, stop_stroke=stroke, history_length=2, parallel=False)
    venv.reset(seed=3)
    worst = np.zeros(4)
    for i in range(1500):
        _, _, _, _, infos = venv.step(np.full((4, 1), 1.0 if i % 2 else -1.0))
        worst = np.maximum(worst, np.abs(infos["stop_position"]))
    assert np.all(worst <= stroke), worst
    assert np.all(worst > 0.98 * stroke)  # every stop used its stroke to the end


def test_the_out_record_is_a_plain_float_table():
    b = DragBatch(TaskConfig.from_kwargs(), 3)
    assert b.out_rows().shape == (3, decision.OUT_LEN) and np.shares_memory(b.out_rows(), b.out)
    assert decision.OUT_LEN == len(decision.OUT_FIELDS) + len(b.out[0]["stats"])


SHARED_COMPILE = """
import gymnasium as gym, numpy as np, jam_env
from jam_env.engine import decision, fast
jam_env.Simulator(jam_env.DragParams.paper(), 0).advance(100)
env = gym.make("JamDragStroke-v0"); env.reset(seed=0); env.step(np.zeros(1, np.float32))
venv = gym.make_vec("JamDragStroke-v0", num_envs=3, parallel=False); venv.reset(seed=0)
venv.step(np.zeros((3, 1), np.float32))
print(len(fast.fast_run.signatures), len(decision.batch_step_serial.signatures), len(decision.end_decision.signatures))
"""


def test_the_simulator_the_env_and_the_vector_env_share_one_compiled_engine(tmp_path):
    """One signature each: the env hands the engine its statistics as a plain array, as the
    ``Simulator`` does, and the single env runs the serial batch kernel.  A fresh process with an
    empty kernel cache, so that everything is compiled there (a callee loaded inside its caller's
    cached code is not listed) and nothing else this session compiled is counted."""
    import os
    import subprocess
    import sys

    env = {**os.environ, "JAM_ENV_CACHE_DIR": str(tmp_path)}
    out = subprocess.run([sys.executable, "-c", SHARED_COMPILE], capture_output=True, text=True, timeout=600,
                         env=env)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["1", "1", "1"], out.stdout


def test_the_single_env_kernel_call_survives_copies_and_pickles():
    """The single env's compiled call is bound to its batch's arrays: a copy or an unpickled env makes its
    own, and steps exactly as the original does, without touching it."""
    import copy
    import pickle

    env = gym.make("JamDragStroke-v0").unwrapped
    env.reset(seed=4)
    env.step(np.array([0.3], np.float32))
    twins = [copy.deepcopy(env), pickle.loads(pickle.dumps(env))]
    before = env._batch.fbuf.copy()
    for twin in twins:
        assert twin._batch._single_call is None or twin._batch._single_call[1][0] is twin._batch.fbuf
    results = [[t.step(np.array([a], np.float32))[:2] for a in (-1.0, 0.5, 1.0)] for t in twins]
    np.testing.assert_array_equal(env._batch.fbuf, before)  # the original was not stepped by its twins
    mine = [env.step(np.array([a], np.float32))[:2] for a in (-1.0, 0.5, 1.0)]
    for got in results:
        for (obs, reward), (obs0, reward0) in zip(got, mine):
            np.testing.assert_array_equal(obs, obs0)
            assert reward == reward0


@pytest.mark.parametrize("task", ["JamDragStroke-v0", "JamDrag-v0"])
def test_the_observation_kept_step_by_step_is_the_one_rebuilt_from_the_history(task):
    """Each decision appends to the history and shifts the observation in place, every channel in one
    pass (``observation.push_history``); the result must be the history clipped to the observation space's
    bounds plus the latest features, recomputed here with numpy, bit for bit, including the clipped entries
    (sensor noise takes the force below 0) and across resets."""
    from jam_env.engine import observation

    venv = gym.make_vec(task, num_envs=3, sensor_noise=0.2, max_episode_steps=25, parallel=False)
    venv.reset(seed=2)
    b = venv.unwrapped._batch
    config = venv.unwrapped.config
    low, high = (np.array(x) for x in observation.feature_bounds(config.history_length, config.max_normalised_force))
    n_hist = observation.N_CHANNELS * config.history_length
    rng = np.random.default_rng(0)
    clipped = 0
    for _ in range(60):
        venv.step(rng.uniform(-1, 1, venv.action_space.shape).astype(np.float32))
        for e in range(3):
            history = np.clip(b.hist[e].ravel(), low[:n_hist], high[:n_hist])
            latest = [observation.bounded_feature.py_func(b.out[e][position], np.inf if bound is None else bound)
                      for position, bound in (("stop_position", config.stop_stroke),
                                              ("cylinder_position", config.workspace))]
            np.testing.assert_array_equal(b.obs[e], np.concatenate([history, latest]).astype(np.float32))
            clipped += int(np.count_nonzero(b.hist[e][0] < 0))
    assert clipped > 0  # the clip was exercised


@pytest.mark.parametrize("task", ["JamDragStroke-v0", "JamDrag-v0"])
def test_each_history_channel_gets_its_own_feature_of_the_decision(task):
    """The newest entry of every history channel is that channel's feature of the last decision,
    recomputed from the decision's outputs by name (a noise-free sensor), and the older entries moved
    up by one: a channel given another's value, or a shift across channels, fails here."""
    from jam_env.engine import observation

    venv = gym.make_vec(task, num_envs=2, sensor_noise=0.0, max_episode_steps=25, parallel=False)
    venv.reset(seed=4)
    b, config = venv.unwrapped._batch, venv.unwrapped.config
    rng = np.random.default_rng(1)
    shifted = 0
    for _ in range(30):
        before, resetting = b.hist.copy(), venv.unwrapped._autoreset.copy()
        venv.step(rng.uniform(-1, 1, venv.action_space.shape).astype(np.float32))
        for e in range(2):
            o = b.out[e]
            feature = {
                "force": observation.normalised_force.py_func(o["force"], config.force_offset, config.force_unit),
                "mean_force": observation.normalised_force.py_func(o["mean_force"], config.force_offset,
                                                                   config.force_unit),
                "K": observation.log_feature.py_func(o["K"], *config.K_range),
                "v": observation.log_feature.py_func(o["v"], *config.v_range),
            }
            for c, channel in enumerate(observation.HISTORY_CHANNELS):
                assert b.hist[e, c, -1] == feature[channel.name], channel.name
            if not resetting[e]:
                np.testing.assert_array_equal(b.hist[e, :, :-1], before[e, :, 1:])
                shifted += 1
    assert shifted > 30 and set(feature) == {c.name for c in observation.HISTORY_CHANNELS}
