"""``agents.media``'s identify-once rule: the medium read from the reset observation alone, one ``K`` held.

The rise of the force between decisions at the start holder ``K`` is at most ``K*v*T*k_t/(k_t + K)``: without sensor
noise ``reset_features`` must read that ratio; the rule's choice must be the argmax of the expected table
return under its posterior, recomputed here by brute force; and it must hold that ``K`` all episode.
"""

from __future__ import annotations

import numpy as np

import jam_env
from agents.baselines import run_episodes
from agents.media import ConstantTable, IdentifyController, fit_identifier, reset_features
from jam_env.task.config import start_controls

#: The default task's scene and holder, no sensor noise, a short history.
QUIET = {**jam_env.TASK_IDS["JamDrag-v0"], "sensor_noise": 0.0, "parallel": False}


def test_the_reset_features_read_the_loading_ratio():
    """Small avalanches during a rise only lower it: each estimate of ``r`` lies below ``k_t/(k_t + K)``, within
    a fifth of it, and grows with the medium's stiffness (means over seeds, no sensor noise)."""
    env = jam_env.JamDragVectorEnv(8, **QUIET)
    K, _ = start_controls(env.config)
    means = []
    for k0 in (0.1, 0.3, 1.0, 3.0):
        obs, info = env.reset(seed=list(range(8)), options={"medium": {"k0": np.full(8, k0)}})
        k_t = info["medium_k_t"][0]
        ratio = 1.0 - np.exp(reset_features(obs, QUIET))
        assert np.all(ratio <= k_t / (k_t + K) + 1e-9)
        assert np.all(ratio >= 0.8 * k_t / (k_t + K))
        means.append(ratio.mean(axis=0))
    assert np.all(np.diff(np.array(means), axis=0) > 0)


def _table() -> ConstantTable:
    """A made-up table whose best K grows with k_t, so the argmax is known."""
    k_t = [500.0, 5000.0, 50000.0]
    K = [100.0, 1000.0, 10000.0]
    returns = np.zeros((3, 3, 1))
    for m in range(3):
        for k in range(3):
            returns[m, k, 0] = 10.0 - abs(m - k)
    return ConstantTable(media=[0.1, 1.0, 10.0], k_t=k_t, K=K, returns=returns)


def test_the_choice_is_the_argmax_of_the_expected_return_under_the_posterior():
    table = _table()
    fit = fit_identifier(QUIET, n_resets=48, seed=10, num_envs=16)
    rule = IdentifyController(table, QUIET, fit, neighbours=5)
    env = jam_env.JamDragVectorEnv(6, **QUIET)
    obs, _ = env.reset(seed=500, options={"medium": {"k0": np.array([0.1, 0.15, 0.5, 1.0, 3.0, 9.0])}})
    samples = rule.posterior(obs)
    assert samples.shape == (6, 5)
    brute = []
    for row in samples:
        expected = [np.mean([np.interp(s, np.log(table.k_t), table.mean()[:, k]) for s in row]) for k in range(3)]
        brute.append(table.K[int(np.argmax(expected))])
    np.testing.assert_array_equal(rule.choose_K(obs), brute)
    # Without noise the soft media are read apart from the stiff ones: the softest gets the softest K.
    assert rule.choose_K(obs)[0] == 100.0 and rule.choose_K(obs)[-1] > 100.0


def test_the_rule_holds_its_first_choice_all_episode():
    table = _table()
    fit = fit_identifier(QUIET, n_resets=32, seed=10, num_envs=16)
    rule = IdentifyController(table, QUIET, fit)
    media = [0.1, 0.3, 3.0, 9.0]
    stats = run_episodes(rule, n_episodes=4, seed=77, media=media, num_envs=4, max_episode_steps=20, **QUIET)
    env = jam_env.JamDragVectorEnv(4, **QUIET)
    obs, _ = env.reset(seed=77, options={"medium": {"k0": np.array(media)}})
    chosen = rule.choose_K(obs)
    np.testing.assert_allclose(stats.settled_K, chosen, rtol=1e-9)  # the second half holds the first choice
    played = stats.early_K[:, :20]  # the first decisions (the episodes last 20)
    np.testing.assert_allclose(played, np.repeat(chosen[:, None], 20, axis=1), rtol=1e-9)
