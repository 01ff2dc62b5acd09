"""Robustness, fourth pass (issue 30, items 1-3): an interrupted step cannot corrupt the physics, saved states
cannot contradict themselves, and every state and pickle the envs make loads again."""

from __future__ import annotations

import numpy as np
import pytest
from scenes import SHORT

import jam_env
from jam_env.engine import batch, decision, simulator
from jam_env.task.env import JamDragEnv
from jam_env.task.vector import JamDragVectorEnv

#: ``JamDrag-v0`` (virtual anchor, hidden medium) on the short scene, with no workspace so that no episode ends.
HIDDEN = {**jam_env.TASK_IDS["JamDrag-v0"], **SHORT, "workspace": None}


# ------------------------------------------------------- item 1: an interrupted step
def holder_gap(info, e=None) -> float:
    """``cylinder_position - stop_position - F/K``: constant over an episode (the holder's spring is the only link
    between the stop and the cylinder), whatever the decisions."""
    pick = (lambda key: info.get(key, 0.0)) if e is None else (lambda key: info[key][e] if key in info else 0.0)
    return pick("cylinder_position") - pick("stop_position") - pick("force") / pick("K")  # home: both at 0


@pytest.fixture
def interrupting(monkeypatch):
    """A work budget of a few resets per kernel call (every decision is split into many calls) and a switch that
    raises ``KeyboardInterrupt`` right after the next kernel call, as Ctrl-C landing between two calls does."""
    kernel = batch.batch_step_serial
    armed = []

    def call(*args):
        kernel(*args)
        if armed:
            armed.clear()
            raise KeyboardInterrupt

    monkeypatch.setattr(simulator, "WORK_PER_CALL", 20.0)
    monkeypatch.setattr(batch, "batch_step_serial", call)
    return armed


@pytest.mark.parametrize("vector", [False, True])
def test_an_interrupted_step_is_never_continued_with_broken_physics(vector, interrupting):
    """Issue 30, item 1: after a step cut short between two kernel calls the env either refuses to step until
    ``reset()`` or keeps the holder's invariant; before, it stepped on and the invariant was off by a sawtooth."""
    if vector:
        env = JamDragVectorEnv(2, parallel=False, **HIDDEN)
        actions = [np.full((2, 1), a) for a in (1.0, -1.0, 0.5, 1.0, -0.5, 0.0)]
    else:
        env = JamDragEnv(**HIDDEN)
        actions = [np.array([a]) for a in (1.0, -1.0, 0.5, 1.0, -0.5, 0.0)]
    envs = [0, 1] if vector else [None]

    def reset():
        _, info = env.reset(seed=3, options={"medium": {"k0": 10.0}})
        return [holder_gap(info, e) for e in envs]

    home = reset()
    env.step(actions[0])
    interrupting.append(True)
    with pytest.raises(KeyboardInterrupt):
        env.step(actions[1])
    assert np.any(env.unwrapped._batch.stages != decision.STAGE_DONE)  # a decision was cut short
    refused = 0
    for a in actions[2:]:
        try:
            _, _, _, _, info = env.step(a)
        except RuntimeError as err:
            assert "call reset() first" in str(err) and "interrupted" in str(err)
            refused += 1
            home = reset()
            continue
        for i, e in enumerate(envs):
            assert holder_gap(info, e) == pytest.approx(home[i], abs=1e-8)
    assert refused == 1  # the first step after the interrupt, then never again


def test_an_env_whose_step_was_interrupted_saves_and_loads_and_must_be_reset(interrupting):
    env = JamDragVectorEnv(2, parallel=False, **HIDDEN)
    env.reset(seed=0)
    interrupting.append(True)
    with pytest.raises(KeyboardInterrupt):
        env.step(np.ones((2, 1)))
    for other in round_trips(env):
        with pytest.raises(RuntimeError, match="interrupted"):
            other.step(np.ones((2, 1)))
        other.reset(seed=0)
        other.step(np.ones((2, 1)))


def test_a_partial_reset_needs_episodes_to_keep(interrupting):
    """A ``reset_mask`` that leaves sub-environments out is refused where they have no episode to go on with:
    before the first reset (their state could not be saved, and a step divided by ``K = 0``) and after an
    interrupted step (their decisions half run)."""
    env = JamDragVectorEnv(2, parallel=False, **HIDDEN)
    partial = {"reset_mask": np.array([True, False])}
    with pytest.raises(jam_env.InvalidArgumentError, match=r"options\['reset_mask'\] must select every"):
        env.reset(seed=0, options=partial)
    env.reset(seed=0)
    env.reset(options=partial)  # with episodes to keep: fine
    interrupting.append(True)
    with pytest.raises(KeyboardInterrupt):
        env.step(np.ones((2, 1)))
    with pytest.raises(jam_env.InvalidArgumentError, match=r"options\['reset_mask'\] must select every"):
        env.reset(options=partial)
    env.reset(seed=1)
    JamDragVectorEnv.from_state(env.get_state()).step(np.ones((2, 1)))


def test_a_refused_action_leaves_the_env_stepping():
    env = JamDragEnv(**SHORT)
    env.reset(seed=0)
    with pytest.raises(jam_env.InvalidArgumentError):
        env.step(np.array([np.nan]))
    env.step(np.zeros(1))


# ----------------------------------------------- item 3: every state the envs make loads
#: A prior that excludes the scene's own ``k0 = 1``.
STIFF_PRIOR = {**SHORT, "medium_prior": {"k0": (2.0, 10.0)}}


def round_trips(env) -> list:
    """``env`` through ``pickle``, ``copy.deepcopy`` and ``from_state(get_state())`` (each must load)."""
    import copy
    import pickle

    base = env.unwrapped
    return [pickle.loads(pickle.dumps(env)), copy.deepcopy(env), type(base).from_state(base.get_state())]


@pytest.mark.parametrize("make", [
    lambda: JamDragEnv(**STIFF_PRIOR),
    lambda: JamDragVectorEnv(2, **STIFF_PRIOR),
    lambda: __import__("gymnasium").make("JamDrag-v0", **STIFF_PRIOR),
], ids=["single", "vector", "gym.make"])
def test_a_prior_that_excludes_the_scene_saves_and_loads_before_and_after_reset(make):
    """Issue 30, item 3: before the first reset the env held the scene's ``k0 = 1``, outside the prior, and no
    copy of it loaded (``medium k0=1.0 lies outside the medium prior``)."""
    env = make()
    copies = round_trips(env)
    obs, _ = env.reset(seed=4)
    for other in copies:
        assert np.array_equal(other.reset(seed=4)[0], obs)
    round_trips(env)
    medium = env.unwrapped._batch.medium_values
    assert np.all((medium >= 2.0) & (medium <= 10.0))


def test_an_empty_medium_option_draws_the_medium():
    """``reset(options={"medium": {}})`` fixes no field: the medium is drawn from the prior, as without the option
    (it fixed the scene's ``k0 = 1``, or refused it where the prior excludes it)."""
    for kwargs in (HIDDEN, STIFF_PRIOR):
        drawn, empty = JamDragEnv(**kwargs), JamDragEnv(**kwargs)
        obs, info = drawn.reset(seed=5)
        obs_empty, info_empty = empty.reset(seed=5, options={"medium": {}})
        assert info_empty["medium_k0"] == info["medium_k0"] != 1.0
        assert np.array_equal(obs_empty, obs)
        venv = JamDragVectorEnv(2, **kwargs)
        venv.reset(seed=5, options={"medium": {}})
        assert venv._batch.medium_values[0, 0] == info["medium_k0"]


def test_a_time_limit_lowered_mid_episode_saves_and_loads():
    """``max_episode_steps`` may be lowered between steps (documented): an episode then runs longer than the
    limit, and its state was refused (``state['elapsed'] must lie in [0, 3]``) while the live env stepped on."""
    import pickle

    env = JamDragVectorEnv(2, max_episode_steps=20, **SHORT)
    env.reset(seed=0)
    for _ in range(5):
        env.step(np.zeros((2, 1)))
    env.max_episode_steps = 3
    restored = [pickle.loads(pickle.dumps(env)), JamDragVectorEnv.from_state(env.get_state())]
    env.set_state(env.get_state())
    for other in (env, *restored):
        assert other.max_episode_steps == 3 and list(other._elapsed) == [5, 5]
    results = [other.step(np.ones((2, 1))) for other in (env, *restored)]
    for result in results:
        assert list(result[3]) == [True, True]  # truncated
        assert all(np.array_equal(a, b) for a, b in zip(result[:4], results[0][:4]))


def test_the_sb3_adapter_pickles_after_its_time_limit_is_lowered():
    """Issue 30, item 3: ``set_attr("max_episode_steps", 5)`` after 10 steps; ``pickle.dumps`` succeeded and
    ``pickle.loads`` failed."""
    import pickle

    pytest.importorskip("stable_baselines3")
    from jam_env.task.sb3 import JamDragSB3VecEnv

    venv = JamDragSB3VecEnv(2, max_episode_steps=50, seed=0, **SHORT)
    venv.reset()
    for _ in range(10):
        venv.step(np.zeros((2, 1)))
    venv.set_attr("max_episode_steps", 5)
    restored = pickle.loads(pickle.dumps(venv))
    obs, rewards, dones, _ = venv.step(np.zeros((2, 1)))
    obs2, rewards2, dones2, _ = restored.step(np.zeros((2, 1)))
    assert list(dones) == list(dones2) == [True, True]
    assert np.array_equal(obs, obs2) and np.array_equal(rewards, rewards2)


# ----------------------------------------------- item 2: the checks refuse no genuine state
@pytest.mark.parametrize("kwargs", [
    {**jam_env.TASK_IDS["JamDrag-v0"], "history_length": 4, "params": {"H": 30}},  # noise, prior, workspace ends
    {**jam_env.TASK_IDS["JamDragFreeStop-v0"], "history_length": 4, "params": {"H": 30}},
    dict(control="both", params={"d": 2, "H": 30}, history_length=4),
    dict(control="velocity", params={"H": 30}, history_length=3),
    dict(params={"g0": 0.7, "g1": 0.7, "H": 30}, history_length=3),  # heap queue, every avalanche spans
    dict(terminate_on_spanning=True, params={"H": 20}, burn_in=0.0),
    dict(K_range=(1e-3, 1e3), v_range=(0.01, 50.0), control="both", params={"H": 20}, history_length=2,
         stop_stroke=None),
    dict(params={"H": 20, "exact": False}, history_length=2),
])
def test_every_state_a_decision_reaches_passes_the_consistency_checks(kwargs):
    """The observation, history, statistics, terms, reward and end of every state reached by random decisions
    (extreme stiffnesses, spanning avalanches, terminations, sensor noise, both loading laws) load again."""
    rng = np.random.default_rng(0)
    env = JamDragEnv(**kwargs)
    for episode in range(2):
        env.reset(seed=episode)
        JamDragEnv.from_state(env.get_state())
        for _ in range(30):
            action = rng.choice([-1.0, 1.0, rng.uniform(-1.0, 1.0)], size=env.action_space.shape)
            terminated = env.step(action)[2]
            JamDragEnv.from_state(env.get_state())
            if terminated:
                break
    venv = JamDragVectorEnv(3, max_episode_steps=10, **kwargs)
    venv.reset(seed=1)
    for _ in range(20):
        venv.step(rng.uniform(-1.0, 1.0, venv.action_space.shape))
        JamDragVectorEnv.from_state(venv.get_state())
