"""The reward's scale is bounded where the settings are checked (``config.reward_term_bounds``): a setting
whose reward could leave float32, the SB3 adapter's reward type, is refused by name, and every term a
decision reports stays within its bound."""

from __future__ import annotations

import numpy as np
import pytest

import jam_env
from jam_env import InvalidArgumentError, JamDragEnv, TaskConfig
from jam_env.task.config import MAX_REWARD, reward_bound, reward_term_bounds

#: Extreme but individually accepted settings: a stiff scene holder, a soft holder range, a heavy slip weight.
EXTREME = dict(params={"K": 1e15}, K_range=(1.0, 1e4), workspace=None)


def test_a_reward_that_float32_cannot_hold_is_refused_naming_the_weight():
    with pytest.raises(InvalidArgumentError, match=r"reward_weights: one decision's reward may reach .* more than "
                                                   r"1e\+35 .*reward_weights\['slip'\] = 1000000000000\.0"):
        JamDragEnv(**EXTREME, reward_weights={"slip": 1e12})
    with pytest.raises(InvalidArgumentError, match=r"reward_weights\['progress'\]"):
        TaskConfig.from_kwargs(control="velocity", v_range=(0.1, 10.0), params={"v": 1e-30}, progress="medium",
                               reward_weights={"progress": 1e12})


@pytest.mark.parametrize("task_id", sorted(jam_env.TASK_IDS))
def test_the_registered_tasks_are_far_inside_the_bound(task_id):
    assert reward_bound(TaskConfig.from_kwargs(**jam_env.TASK_IDS[task_id])) < 1e-20 * MAX_REWARD


@pytest.mark.parametrize("kwargs", [
    dict(EXTREME, reward_weights={"slip": 1.0, "size": 1.0}),
    dict(jam_env.TASK_IDS["JamDrag-v0"], reward_weights={"force": 1.0, "size": 1.0}),
    dict(control="both", K_range=(0.5, 50.0), v_range=(0.5, 3.0), decision_time=20.0, params={"H": 40},
         reward_weights={"force": 1.0, "size": 1.0}, stop_stroke=None),
    dict(params={"H": 40, "exact": False, "K": 30.0}, K_range=(1.0, 1e3), progress="medium", stop_stroke=None),
])
def test_every_term_of_a_decision_stays_within_its_bound(kwargs):
    """Random actions, including the extremes of the range, in settings that slip hard: each term's magnitude
    is at most its bound (which is what makes the weighted bound a bound of the reward)."""
    env = JamDragEnv(**kwargs, history_length=4)
    bounds = reward_term_bounds(env.config)
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    largest = dict.fromkeys(bounds, 0.0)
    for i in range(200):
        shape = env.action_space.shape
        action = rng.choice([-1.0, 1.0], shape) if i % 3 else rng.uniform(-1.0, 1.0, shape)
        _, reward, terminated, truncated, info = env.step(action.astype(np.float32))
        assert abs(reward) <= reward_bound(env.config)
        for name in bounds:
            largest[name] = max(largest[name], abs(info[f"reward_{name}"]))
        if terminated or truncated:
            env.reset()
    assert all(largest[name] <= bounds[name] for name in bounds), (largest, bounds)
    assert largest["slip"] > 0.0  # the settings do slip: the bound was put to the test
