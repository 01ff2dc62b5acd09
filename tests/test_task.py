"""``jam_env/task/config.py``: the config vector the kernels read and the derived task settings."""

from __future__ import annotations

import numpy as np
import pytest

from jam_env.engine import fast
from jam_env.engine.failure_queue import bucket_count, queue_parameters
from jam_env.engine.simulator import Simulator
from jam_env.task import CONTROLS, TaskConfig
from jam_env.task import config as task


def test_config_vector_slots_are_distinct_and_filled():
    slots = [value for name, value in vars(task).items() if name.startswith("C_")]
    assert sorted(slots) == list(range(task.CONFIG_LEN))
    cfg = TaskConfig.from_kwargs().config_vector()
    assert cfg.shape == (task.CONFIG_LEN,) and np.all(np.isfinite(cfg))


@pytest.mark.parametrize("control", CONTROLS)
def test_control_codes(control):
    cfg = TaskConfig.from_kwargs(control=control).config_vector()
    code = {"stiffness": task.CONTROL_STIFFNESS, "velocity": task.CONTROL_VELOCITY,
            "both": task.CONTROL_BOTH}[control]
    assert cfg[task.C_CONTROL] == code == CONTROLS.index(control)


@pytest.mark.parametrize("params", [None, {"g0": 0.7, "g1": 0.7}])
def test_the_queue_and_rebase_settings_are_the_engine_s(params):
    config = TaskConfig.from_kwargs(params=params)
    p = config.params
    cfg = config.config_vector()
    buckets, n_buckets, inv_w = queue_parameters(p.theta_low, p.theta_span, p.n_springs)
    assert (cfg[task.C_BUCKETS], cfg[task.C_N_BUCKETS], cfg[task.C_INV_W]) == (float(buckets), n_buckets, inv_w)
    assert n_buckets == (bucket_count(p.n_springs) if buckets else 0)
    engine = Simulator(p)._state
    assert (engine.buckets, engine.inv_w, engine.head.shape[0]) == (buckets, inv_w, n_buckets)
    assert cfg[task.C_REBASE_AT] == engine.rebase_at == fast.rebase_point(p.theta_low, p.theta_span)


def test_loading_per_decision_matches_the_engine():
    for exact in (True, False):
        config = TaskConfig.from_kwargs(params={"exact": exact})
        p = config.params
        assert task.loading_per_decision(config, 20.0, 1.5) == p.compression_per_step(20.0, 1.5,
                                                                                      config.decision_time)


def test_kwargs_round_trip_and_validation_messages():
    config = TaskConfig.from_kwargs(control="both", K_range=(2.0, 20.0), reward_weights={"work": 0.5})
    assert TaskConfig.from_kwargs(**config.to_kwargs()) == config
    with pytest.raises(ValueError, match=r"K_range must be a pair \(low, high\) of real numbers"):
        TaskConfig.from_kwargs(K_range=(1.0,))
    with pytest.raises(ValueError, match=r"K_range must satisfy low <= high"):
        TaskConfig.from_kwargs(K_range=(5.0, 1.0))
    with pytest.raises(ValueError, match=r"history_length must be an integer in \[1, 4096\]"):
        TaskConfig.from_kwargs(history_length=0)
    with pytest.raises(ValueError, match=r"decision_time must be a finite real number in \(0, 1e\+12\]"):
        TaskConfig.from_kwargs(decision_time=0.0)
