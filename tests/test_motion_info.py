"""What a decision moves (relative advance, drag work, the stop) against an independent recomputation.

Each decision of the env is replayed on a ``Simulator`` started from the env's own
engine state, with the decision's ``K``, ``v`` and sub-step count; the relative
advance and the work are then recomputed from the simulator's force trace and
avalanche records, and the stop's motion from the forces and stiffnesses alone.
"""

from __future__ import annotations

import numpy as np
import pytest
from replay import engine_seed, replay_decision, simulator_at

import jam_env
from jam_env import JamDragEnv
from jam_env.engine.observation import feature_slices


@pytest.mark.parametrize("kwargs", [{}, {"stop_stroke": None}, {"control": "both", "stop_stroke": 5.0},
                                    {"control": "velocity"}])
def test_motion_info_matches_an_independent_recomputation(kwargs):
    env = JamDragEnv(params={"H": 30}, history_length=4, **kwargs)
    env.reset(seed=11)
    seed_int = engine_seed(11)
    actions = np.random.default_rng(5).uniform(-1, 1, size=(120, env.action_space.shape[0]))
    K_prev, position, spanning = env._batch.out[0]["K"], 0.0, 0
    for a in actions:
        sim = simulator_at(env, seed_int)
        force_before = sim.force
        _, _, _, _, info = env.step(a.astype(np.float32))
        K, v, n = info["K"], info["v"], info["substeps"]
        replayed = replay_decision(sim, K, v, env.config.decision_time / n, n)
        rel = replayed["advance"]
        assert info["relative_advance"] == pytest.approx(rel, rel=1e-9, abs=1e-12)
        assert info["work"] == pytest.approx(replayed["work"], rel=1e-9)
        assert sim.force == pytest.approx(info["force"], rel=1e-12)
        move = force_before * (1.0 / K_prev - 1.0 / K)
        assert info["stop_displacement"] == pytest.approx(move, rel=1e-9, abs=1e-9)
        position += move
        assert info["stop_position"] == pytest.approx(position, rel=1e-9, abs=1e-9)
        if env.config.stop_stroke is not None:
            assert abs(info["stop_position"]) <= env.config.stop_stroke * (1 + 1e-12)
        K_prev = K
        spanning += info["avalanche_spanning"]
    assert spanning > 0  # the episode saw system-spanning avalanches


def test_relative_advance_is_the_medium_advance_less_the_stop_and_extension_changes():
    """``X - x_c`` with ``x_c = x_s + F/K``: summed over decisions, the relative advance equals
    the medium's advance minus the stop's displacement minus the change of the extension F/K."""
    env = JamDragEnv(params={"H": 30}, history_length=4, stop_stroke=None)
    env.reset(seed=3)
    F0, K0 = env.force, env._batch.out[0]["K"]
    rel = medium = stop = 0.0
    rng = np.random.default_rng(0)
    for _ in range(300):
        _, _, _, _, info = env.step(rng.uniform(-1, 1, size=1).astype(np.float32))
        rel += info["relative_advance"]
        medium += info["v"] * env.config.decision_time
        stop += info["stop_displacement"]
    extension_change = info["force"] / info["K"] - F0 / K0
    assert rel == pytest.approx(medium - stop - extension_change, rel=1e-9)


def test_the_stroke_holds_the_stop_and_clips_K():
    env = JamDragEnv(stop_stroke=10.0)
    env.reset(seed=0)
    seen = []
    for i in range(200):
        _, _, _, _, info = env.step(np.array([1.0 if (i // 10) % 2 else -1.0], dtype=np.float32))
        assert abs(info["stop_position"]) <= 10.0 * (1 + 1e-12)
        seen.append(info["K"])
    assert 1.0 < min(seen) and max(seen) < 100.0  # the full range would move the stop by thousands of cells
    free = JamDragEnv(stop_stroke=None)
    free.reset(seed=0)
    _, _, _, _, info = free.step(np.array([1.0], dtype=np.float32))
    assert info["K"] == pytest.approx(100.0)
    assert abs(info["stop_position"]) > 100.0
    # A zero stroke leaves the stiffness where the reset put it.
    fixed = JamDragEnv(stop_stroke=0.0)
    fixed.reset(seed=0)
    for a in (-1.0, 1.0):
        _, _, _, _, info = fixed.step(np.array([a], dtype=np.float32))
        assert info["K"] == pytest.approx(10.0) and info["stop_position"] == 0.0


def test_observation_shows_the_stop_on_its_stroke_scale():
    env = JamDragEnv(stop_stroke=20.0)
    obs, _ = env.reset(seed=1)
    stop = feature_slices(env.config.history_length)["stop"]
    assert obs.shape == (env.config.obs_dim,) and obs[stop] == 0.0
    for _ in range(30):
        obs, _, _, _, info = env.step(np.array([-1.0], dtype=np.float32))
        assert obs[stop] == pytest.approx(np.clip(info["stop_position"] / 20.0, -1, 1), abs=1e-6)


def test_free_stop_task_id_keeps_the_first_semantics():
    import gymnasium as gym

    env = gym.make("JamDragFreeStop-v0")
    c = env.unwrapped.config
    assert c.stop_stroke is None and c.progress == "medium"
    weights = dict(zip(jam_env.REWARD_TERMS, c.reward_weights))
    assert weights["force"] == 1.0 and weights["work"] == 0.0
    _, info = env.reset(seed=0)
    _, _, _, _, info = env.step(np.array([0.5], dtype=np.float32))
    assert info["reward_progress"] == pytest.approx(info["v"] / 1.0)


@pytest.mark.parametrize("bad", [{"stop_stroke": -1.0}, {"stop_stroke": float("nan")}, {"stop_stroke": "x"},
                                 {"progress": "elsewhere"}, {"progress": 1}])
def test_bad_task_settings_name_the_parameter(bad):
    name = next(iter(bad))
    with pytest.raises(ValueError, match=name):
        JamDragEnv(**bad)
