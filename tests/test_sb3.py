"""The SB3 adapter follows SB3's ``VecEnv`` contract: the same calls as a ``DummyVecEnv`` give the same results."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from scenes import SHORT
from stable_baselines3.common.vec_env import DummyVecEnv

import jam_env
from jam_env.task.sb3 import JamDragSB3VecEnv

N_ENVS = 3
MAX_STEPS = 5


def make_pair(**kwargs):
    kwargs = {**SHORT, **kwargs}
    dummy = DummyVecEnv([lambda: gym.make("JamDrag-v0", max_episode_steps=MAX_STEPS, **kwargs)] * N_ENVS)
    dummy.seed(0)
    adapter = JamDragSB3VecEnv(N_ENVS, max_episode_steps=MAX_STEPS, seed=0,
                               **{**jam_env.TASK_IDS["JamDrag-v0"], **kwargs})
    return adapter, dummy


def assert_same_step(adapter, dummy, actions):
    obs_a, rew_a, done_a, infos_a = adapter.step(actions)
    obs_d, rew_d, done_d, infos_d = dummy.step(actions)
    np.testing.assert_array_equal(obs_a, obs_d)
    np.testing.assert_array_equal(rew_a, rew_d)
    np.testing.assert_array_equal(done_a, done_d)
    for a, d in zip(infos_a, infos_d):
        for key, value in a.items():
            np.testing.assert_array_equal(value, d[key], err_msg=key)
        assert ("terminal_observation" in a) == ("terminal_observation" in d)
    assert adapter.reset_infos == dummy.reset_infos
    return done_a


def test_same_calls_as_dummy_vec_env_give_the_same_results():
    adapter, dummy = make_pair()
    np.testing.assert_array_equal(adapter.reset(), dummy.reset())
    assert adapter.reset_infos == dummy.reset_infos
    rng = np.random.default_rng(1)
    actions = lambda: rng.uniform(-1, 1, size=(N_ENVS, 1)).astype(np.float32)  # noqa: E731
    for _ in range(3):
        assert_same_step(adapter, dummy, actions())
    # env_method("reset") resets only the given sub-environments
    out_a, out_d = adapter.env_method("reset", indices=[1]), dummy.env_method("reset", indices=[1])
    assert len(out_a) == len(out_d) == 1
    np.testing.assert_array_equal(out_a[0][0], out_d[0][0])
    assert out_a[0][1] == out_d[0][1]
    out_a = adapter.env_method("reset", seed=5, indices=[0, 2])
    out_d = dummy.env_method("reset", seed=5, indices=[0, 2])
    for (obs_a, info_a), (obs_d, info_d) in zip(out_a, out_d, strict=True):
        np.testing.assert_array_equal(obs_a, obs_d)
        assert info_a == info_d
    ends = 0
    for _ in range(2 * MAX_STEPS):
        ends += int(assert_same_step(adapter, dummy, actions()).sum())
    assert ends >= N_ENVS
    # attributes per sub-environment
    assert adapter.get_attr("render_mode", [0, 1]) == dummy.get_attr("render_mode", [0, 1]) == [None, None]
    assert adapter.get_attr("force", 2) == dummy.get_attr("force", 2)
    assert adapter.get_attr("action_space", [0]) == dummy.get_attr("action_space", [0])
    assert ([r.bit_generator.state for r in adapter.get_attr("np_random", [0, 2])]
            == [r.bit_generator.state for r in dummy.get_attr("np_random", [0, 2])])
    for venv in (adapter, dummy):
        with pytest.raises(AttributeError):
            venv.get_attr("num_envs", [0, 1])
    np.testing.assert_array_equal(adapter.env_method("compression", indices=[1])[0],
                                  dummy.env_method("compression", indices=[1])[0])
    adapter.set_attr("np_random", np.random.default_rng(3), indices=[0])
    dummy.set_attr("np_random", np.random.default_rng(3), indices=[0])
    np.testing.assert_array_equal(adapter.env_method("reset", indices=0)[0][0],
                                  dummy.env_method("reset", indices=0)[0][0])
    for _ in range(3):
        assert_same_step(adapter, dummy, actions())
    assert adapter.env_is_wrapped(gym.Wrapper, indices=[0, 1]) == [False, False]


def test_env_method_calls_the_vector_env_once_and_shared_attributes_are_not_set_per_index():
    adapter = JamDragSB3VecEnv(N_ENVS, seed=0, **SHORT)
    adapter.reset()
    calls = []
    original = adapter.venv.reset
    adapter.venv.reset = lambda **kw: calls.append(kw) or original(**kw)
    before = adapter.venv._batch.obs.copy()
    adapter.env_method("reset", indices=[0, 2])
    assert len(calls) == 1
    np.testing.assert_array_equal(calls[0]["options"]["reset_mask"], [True, False, True])
    np.testing.assert_array_equal(adapter.venv._batch.obs[1], before[1])  # sub-env 1 untouched
    with pytest.raises(ValueError, match="shared by all sub-environments"):
        adapter.set_attr("max_episode_steps", 7, indices=[0])
    assert adapter.venv.max_episode_steps == jam_env.MAX_EPISODE_STEPS
    adapter.set_attr("max_episode_steps", 7)  # all sub-environments: fine
    assert adapter.venv.max_episode_steps == 7
    with pytest.raises(AttributeError, match="cannot be set"):
        adapter.set_attr("force", 1.0, indices=[0])
    with pytest.raises(AttributeError, match="not a per-sub-environment method"):
        adapter.env_method("step", np.zeros(1), indices=[0])
    with pytest.raises(TypeError, match="unexpected keyword"):
        adapter.env_method("reset", indices=[0], colour="red")


def test_wrong_action_shapes_are_refused():
    adapter = JamDragSB3VecEnv(3, seed=0, control="both", **SHORT)
    adapter.reset()
    with pytest.raises(ValueError, match="shape"):
        adapter.step(np.zeros((2, 3)))  # the size of 3 envs x 2 dims, but not its shape
    adapter.step(np.zeros((3, 2)))
    single = JamDragSB3VecEnv(3, seed=0, **SHORT)
    single.reset()
    single.step(np.zeros(3))  # a 1-d array for (n, 1) is unambiguous
    with pytest.raises(ValueError, match="shape"):
        single.step(np.zeros((1, 3)))


def test_set_attr_checks_values_as_the_constructor_and_refuses_fixed_settings():
    """``set_attr`` took ``max_episode_steps=-5`` (every step then ended an episode), ``autoreset_mode="bogus"``
    and ``num_envs=0`` silently; now a bad value is refused by name and a fixed setting cannot be set."""
    from jam_env import InvalidArgumentError

    adapter = JamDragSB3VecEnv(N_ENVS, max_episode_steps=MAX_STEPS, seed=0, **SHORT)
    adapter.reset()
    for value in (-5, 0, True, 2.5, "7", 1 << 63):
        with pytest.raises(InvalidArgumentError, match="max_episode_steps"):
            adapter.set_attr("max_episode_steps", value)
    assert adapter.venv.max_episode_steps == MAX_STEPS
    for name, value in (("autoreset_mode", "bogus"), ("autoreset_mode", "SameStep"), ("num_envs", 0),
                        ("num_envs", 5), ("parallel", "x"), ("render_mode", "rgb_array"), ("config", None),
                        ("colour", "red")):
        with pytest.raises(AttributeError, match=f"'{name}' of a JamDrag sub-environment cannot be set"):
            adapter.set_attr(name, value)
    assert (adapter.num_envs, adapter.venv.num_envs, adapter.venv.autoreset_mode.value) == (N_ENVS, N_ENVS,
                                                                                            "SameStep")
    with pytest.raises(InvalidArgumentError, match="np_random must be a numpy Generator"):
        adapter.set_attr("np_random", 3, indices=[1])
    adapter.set_attr("max_episode_steps", None)  # as the constructor: the registered limit
    assert adapter.venv.max_episode_steps == jam_env.MAX_EPISODE_STEPS
    # the native vector env checks its own settings the same way
    with pytest.raises(InvalidArgumentError, match="max_episode_steps"):
        adapter.venv.max_episode_steps = -5
    with pytest.raises(AttributeError):
        adapter.venv.num_envs = 0


def test_an_index_out_of_range_is_refused_by_name_and_changes_nothing():
    """``get_attr("render_mode", indices=[9])`` on 3 sub-environments gave ``[None]`` and ``env_method("reset",
    indices=[9])`` a raw IndexError; negative indices count from the end, as in ``DummyVecEnv``."""
    from jam_env import InvalidArgumentError

    adapter, dummy = make_pair()
    adapter.reset()
    dummy.reset()
    before = adapter.venv.get_state()
    calls = [lambda i: adapter.get_attr("render_mode", indices=i), lambda i: adapter.get_attr("force", indices=i),
             lambda i: adapter.env_method("reset", indices=i), lambda i: adapter.env_method("compression", indices=i),
             lambda i: adapter.set_attr("np_random", np.random.default_rng(0), indices=i),
             lambda i: adapter.env_is_wrapped(gym.Wrapper, indices=i)]
    for call in calls:
        for bad, fragment in (([9], "indices: 9 is out of range for 3"), (3, "indices: 3 is out of range"),
                              ([0, -4], "indices: -4 is out of range"), ([True], "indices must be ints"),
                              ([0.0], "indices must be ints"), (1.5, "indices must be None, an int or ints")):
            with pytest.raises(InvalidArgumentError, match=fragment):
                call(bad)
    after = adapter.venv.get_state()
    np.testing.assert_array_equal(after["batch"]["arrays"]["fbuf"], before["batch"]["arrays"]["fbuf"])
    assert after["np_random"] == before["np_random"]
    assert adapter.get_attr("force", indices=[-1]) == dummy.get_attr("force", indices=[-1])
    np.testing.assert_array_equal(adapter.env_method("compression", indices=-3)[0],
                                  adapter.env_method("compression", indices=np.int64(0))[0])


def test_the_default_adapter_is_jam_drag_v0_as_dummy_vec_env_of_gym_make_gives_it():
    """``JamDragSB3VecEnv(8, seed=0)`` built the class defaults (``JamDragStroke-v0``'s settings: ``K_range=(1,
    100)``, slip weight 25, a 50-cell stroke, no hidden medium) where its docstring promised the trajectories of
    ``DummyVecEnv`` of ``gym.make("JamDrag-v0")``; now it builds the registered id, keywords on top."""
    n = 8
    adapter = JamDragSB3VecEnv(n, seed=0)
    dummy = DummyVecEnv([lambda: gym.make("JamDrag-v0")] * n)
    dummy.seed(0)
    assert adapter.venv.config == dummy.envs[0].unwrapped.config
    assert adapter.venv.max_episode_steps == dummy.envs[0].spec.max_episode_steps
    np.testing.assert_array_equal(adapter.reset(), dummy.reset())
    assert adapter.reset_infos == dummy.reset_infos
    rng = np.random.default_rng(2)
    for _ in range(4):
        actions = rng.uniform(-1, 1, size=(n, 1)).astype(np.float32)
        obs_a, rew_a, _, _ = adapter.step(actions)
        obs_d, rew_d, _, _ = dummy.step(actions)
        np.testing.assert_array_equal(obs_a, obs_d)
        np.testing.assert_array_equal(rew_a, rew_d)


def test_env_id_and_keywords_on_top_build_the_task_gym_make_builds():
    adapter = JamDragSB3VecEnv(2, seed=0, env_id="JamDragStroke-v0", control="velocity", **SHORT)
    single = gym.make("JamDragStroke-v0", control="velocity", **SHORT)
    assert adapter.venv.config == single.unwrapped.config
    assert JamDragSB3VecEnv(2, env_id=None, **SHORT).venv.config == jam_env.JamDragEnv(**SHORT).config
    v0 = JamDragSB3VecEnv(2, reward_weights={"slip": 5.0}, **SHORT).venv.config  # replaces the registered dict
    assert v0 == gym.make("JamDrag-v0", reward_weights={"slip": 5.0}, **SHORT).unwrapped.config
    from gymnasium.error import NameNotFound

    from jam_env import InvalidArgumentError

    with pytest.raises(NameNotFound):
        JamDragSB3VecEnv(2, env_id="JamDarg-v0")
    for bad in ("CartPole-v1", 3):
        with pytest.raises(InvalidArgumentError, match="env_id must be None or"):
            JamDragSB3VecEnv(2, env_id=bad)


def test_reset_options_fix_the_medium_as_for_dummy_vec_env():
    """``set_options({"medium": ...})`` and ``env_method("reset", options={"medium": ...})`` were refused; now
    each sub-environment takes them as ``JamDragEnv.reset`` does, and gives ``DummyVecEnv``'s results."""
    from jam_env import InvalidArgumentError

    adapter, dummy = make_pair()
    for venv in (adapter, dummy):
        venv.set_options({"medium": {"k0": 2.0}})
    np.testing.assert_array_equal(adapter.reset(), dummy.reset())
    assert adapter.reset_infos == dummy.reset_infos
    assert [info["medium_k0"] for info in adapter.reset_infos] == [2.0] * N_ENVS
    for venv in (adapter, dummy):  # one medium per sub-environment; the middle one draws from the prior
        venv.set_options([{"medium": {"k0": 0.5}}, {}, {"medium": {"k0": 5.0}}])
    np.testing.assert_array_equal(adapter.reset(), dummy.reset())
    assert adapter.reset_infos == dummy.reset_infos
    assert adapter.reset_infos[0]["medium_k0"] == 0.5 and adapter.reset_infos[2]["medium_k0"] == 5.0
    out_a = adapter.env_method("reset", indices=[1], options={"medium": {"k0": 3.0}})
    out_d = dummy.env_method("reset", indices=[1], options={"medium": {"k0": 3.0}})
    np.testing.assert_array_equal(out_a[0][0], out_d[0][0])
    assert out_a[0][1] == out_d[0][1] and out_a[0][1]["medium_k0"] == 3.0
    rng = np.random.default_rng(4)
    for _ in range(2 * MAX_STEPS):  # autoresets draw from the prior again, as DummyVecEnv's do
        assert_same_step(adapter, dummy, rng.uniform(-1, 1, size=(N_ENVS, 1)).astype(np.float32))
    before = adapter.venv._batch.obs.copy()
    for bad, fragment in (({"medium": {"k0": 1e3}}, "k0"), ({"medium": {"k0": [1.0, 1.0, 1.0]}}, "real number"),
                          ({"colour": 1}, "unknown keys"), ({"reset_mask": np.ones(3, bool)}, "unknown keys")):
        adapter.set_options(bad)
        with pytest.raises(InvalidArgumentError, match=fragment):
            adapter.reset()
        with pytest.raises(InvalidArgumentError, match=fragment):
            adapter.env_method("reset", indices=[0], options=bad)
    np.testing.assert_array_equal(adapter.venv._batch.obs, before)  # refused before anything changed
