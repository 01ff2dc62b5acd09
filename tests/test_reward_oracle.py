"""Every ``info["reward_<term>"]`` entry recomputed from a ``Simulator`` run of the same decision.

At the start of each decision the env's engine row becomes a ``Simulator`` (same seed key, same
springs); the decision is replayed with the ``K``, ``v`` and sub-step count the env reports, with
the force after every step and every avalanche recorded, and the terms are rebuilt from that
trace alone (no kernel helper of the env is called).
"""

from __future__ import annotations

import numpy as np
import pytest
from replay import engine_seed, replay_decision, simulator_at

import jam_env
from jam_env.task import REWARD_TERMS
from jam_env.task.env import JamDragEnv


def expected_terms(config, sim, K, v, n_sub):
    """The reward terms of ``n_sub`` sub-steps at ``(K, v)`` from ``sim``'s force trace and avalanches."""
    p = config.params
    T = config.decision_time
    F_scale = config.force_unit
    F0 = p.f0 * p.d * p.H * (p.H + 1) / 2
    v_ref = p.v if p.v > 0 else 1.0
    r = replay_decision(sim, K, v, T / n_sub, n_sub)
    unit = v_ref * T
    return {
        "force": -(r["forces"].mean() - F0) / F_scale,
        "slip": -np.sum((p.K * r["slips"] / F_scale) ** 2),
        "size": -np.sum((r["sizes"] / p.n_springs) ** 2),
        "progress": r["advance"] / unit if config.progress == "relative" else v / v_ref,
        "work": -(r["work"] - F0 * r["advance"]) / (F_scale * unit),
    }


@pytest.mark.slow
@pytest.mark.parametrize("kwargs", [
    {},
    {"control": "both", "progress": "medium", "stop_stroke": None},
    {"control": "velocity", "params": {"exact": False}},
])
def test_reward_terms_match_a_simulator_replay(kwargs):
    env = JamDragEnv(**kwargs)
    reset_seed = 11
    env.reset(seed=reset_seed)
    seed = engine_seed(reset_seed)
    actions = np.random.default_rng(3).uniform(-1, 1, size=(12, env.config.action_dim)).astype(np.float32)
    checked = set()
    for a in actions:
        sim = simulator_at(env, seed)
        _, reward, _, _, info = env.step(a)
        want = expected_terms(env.config, sim, info["K"], info["v"], info["substeps"])
        assert list(want) == list(REWARD_TERMS), "every declared term needs its independent recomputation here"
        got = jam_env.reward_terms(info)
        assert list(got) == list(REWARD_TERMS) == [key[len("reward_"):] for key in info if key.startswith("reward_")]
        for name in REWARD_TERMS:
            assert got[name] == pytest.approx(want[name], rel=1e-8, abs=1e-9), name
            if want[name] != 0.0:
                checked.add(name)
        assert sim.force == pytest.approx(info["force"], rel=1e-12)
        weights = dict(zip(REWARD_TERMS, env.config.reward_weights))
        assert reward == pytest.approx(sum(weights[k] * want[k] for k in REWARD_TERMS), rel=1e-8, abs=1e-8)
    assert checked == set(REWARD_TERMS) or kwargs  # the default task exercises every term
