"""``jam_env/engine/batch.py``: the packed rows, the decision plan and the control mapping."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import jam_env  # noqa: F401  (registers the environments)
from jam_env.engine import batch, fast
from jam_env.engine.simulator import Simulator
from jam_env.task import TaskConfig


@pytest.mark.parametrize("params", [None, {"g0": 0.7, "g1": 0.7}])  # bucket queue, heap queue
def test_row_layouts_are_contiguous_and_size_the_batch_rows(params):
    config = TaskConfig.from_kwargs(params=params)
    cfg = config.config_vector()
    n = config.params.n_springs
    f_row, i_row = batch.row_layouts(cfg, n)
    assert f_row.fstate == 0 and i_row.istate == 0
    assert f_row.R - f_row.fstate == fast.FSTATE_LEN and i_row.rcount - i_row.istate == fast.ISTATE_LEN
    assert list(f_row) == sorted(f_row) and list(i_row) == sorted(i_row)
    b = batch.DragBatch(config, 2)
    assert (b.fbuf.shape, b.ibuf.shape) == ((2, f_row.end), (2, i_row.end))
    assert (b.float_layout, b.int_layout) == (f_row, i_row)
    heap = i_row.queue - i_row.heap_index
    assert heap == f_row.end - f_row.heap_keys == (0 if cfg[batch.C_BUCKETS] else n)


def test_engine_state_views_hold_what_a_simulator_would():
    """After a reset, the row parts are a valid fast-engine state (``validate_fast_state`` passes)."""
    env = gym.make("JamDrag-v0").unwrapped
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
    cfg = config.config_vector()
    p = config.params
    for K, v in ((1.0, 0.5), (30.0, 1.0), (100.0, 2.0)):
        n, dU = batch.plan_decision(cfg, K, v)
        assert dU <= config.max_compression_per_step
        assert n == max(1, math.ceil(Simulator(p.replace(K=K, v=v, dt=config.decision_time))
                                     .compression_per_step / config.max_compression_per_step))
        assert dU == p.compression_per_step(K, v, config.decision_time / n)


def test_controls_from_action_maps_the_ends_of_the_ranges():
    config = TaskConfig.from_kwargs(control="both", K_range=(2.0, 50.0), v_range=(0.5, 1.5))
    cfg = config.config_vector()
    assert batch.controls_from_action(cfg, -1.0, -1.0) == pytest.approx((2.0, 0.5))
    assert batch.controls_from_action(cfg, 1.0, 1.0) == pytest.approx((50.0, 1.5))
    assert batch.controls_from_action(cfg, 0.0, 0.0) == pytest.approx((10.0, 1.0))
    assert batch.controls_from_action(cfg, 7.0, -7.0) == pytest.approx((50.0, 0.5))  # clipped
    for control in ("stiffness", "velocity"):
        cfg = TaskConfig.from_kwargs(control=control).config_vector()
        K, v = batch.controls_from_action(cfg, 1.0, -1.0)
        p = TaskConfig.from_kwargs().params
        assert (K == p.K) == (control == "velocity") and (v == p.v) == (control == "stiffness")


def test_limit_stop_travel_keeps_the_stop_in_its_stroke():
    cfg = TaskConfig.from_kwargs(stop_stroke=10.0).config_vector()
    force = 1000.0
    K, moved = batch.limit_stop_travel(cfg, 1.0, 100.0, 0.0, force)  # softening moves the stop back
    assert abs(moved) == pytest.approx(10.0) and K > 1.0
    K, moved = batch.limit_stop_travel(cfg, 90.0, 100.0, 0.0, force)  # a small change passes as asked
    assert K == 90.0 and moved == pytest.approx(force * (1 / 100.0 - 1 / 90.0))
