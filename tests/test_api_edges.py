"""Edges of the public API: error types, arguments checked before anything changes, saved states."""

from __future__ import annotations

import copy

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.wrappers import TimeLimit
from scenes import SHORT

import jam_env
from jam_env import InvalidArgumentError, JamDragEnv, JamDragVectorEnv, TaskConfig
from jam_env.engine.observation import obs_dim


def time_limit(env) -> TimeLimit:
    while not isinstance(env, TimeLimit):
        env = env.env
    return env


# --------------------------------------------------------------- error types
@pytest.mark.parametrize("build", [
    lambda: JamDragEnv(frameskip=4, **SHORT),
    lambda: gym.make("JamDrag-v0", frameskip=4, **SHORT),
    lambda: JamDragVectorEnv(2, frameskip=4, **SHORT),
    lambda: gym.make_vec("JamDrag-v0", num_envs=2, frameskip=4, **SHORT),
    lambda: TaskConfig.from_kwargs(frameskip=4),
])
def test_unknown_keyword_is_both_type_error_and_value_error(build):
    with pytest.raises(InvalidArgumentError, match="unexpected keyword argument 'frameskip'") as err:
        build()
    assert isinstance(err.value, TypeError) and isinstance(err.value, ValueError)
    assert jam_env.InvalidArgumentError is InvalidArgumentError and "InvalidArgumentError" in jam_env.__all__


def test_bad_vector_reset_changes_nothing():
    venv, twin = JamDragVectorEnv(3, **SHORT), JamDragVectorEnv(3, **SHORT)
    venv.reset(seed=0)
    twin.reset(seed=0)
    bad_calls = [dict(seed=[7, -5, 3]), dict(seed=1.5), dict(seed="1"), dict(seed=True), dict(seed=[1, True, 2]),
                 dict(seed=[1, 2]), dict(options="x"), dict(options={"colour": 1}),
                 dict(seed=[7, 8, 9], options={"reset_mask": np.array(["a", "", "b"])}),
                 dict(seed=4, options={"reset_mask": [True, False, True]}),
                 dict(options={"reset_mask": np.ones(2, dtype=bool)})]
    for kwargs in bad_calls:
        with pytest.raises(ValueError):
            venv.reset(**kwargs)
    np.testing.assert_array_equal(venv.reset()[0], twin.reset()[0])
    np.testing.assert_array_equal(venv.reset(seed=np.array([4, 5, 6]))[0], twin.reset(seed=[4, 5, 6])[0])
    np.testing.assert_array_equal(venv.step(np.zeros((3, 1)))[0], twin.step(np.zeros((3, 1)))[0])


@pytest.mark.parametrize(("kwargs", "fragment"), [
    (dict(seed=[7, -5, 3]), r"seed\[1\] must be None or a non-negative int; got -5"),
    (dict(seed=1.5), "seed must be None, a non-negative int or a list of 3 seeds; got 1.5 of type float"),
    (dict(seed="1"), "seed must be .*; got '1' of type str"),
    (dict(seed=True), "seed must be .*; got True"),
    (dict(options="x"), "options must be None or a dict; got 'x'"),
    (dict(options={"colour": 1, "reset_mask": None}), r"options has unknown keys \['colour'\]"),
    (dict(options={"reset_mask": np.array(["a", "b", "c"])}), r"options\['reset_mask'\] must be a numpy bool"),
])
def test_vector_reset_errors_name_the_argument(kwargs, fragment):
    with pytest.raises(ValueError, match=fragment):
        JamDragVectorEnv(3, **SHORT).reset(**kwargs)


@pytest.mark.parametrize(("kwargs", "fragment"), [
    (dict(seed=True), "seed must be None or a non-negative int; got True"),
    (dict(seed=-1), "seed must be None or a non-negative int; got -1"),
    (dict(seed=2.0), "seed must be None or a non-negative int; got 2.0"),
    (dict(options="x"), "options must be None or a dict"),
    (dict(options={"reset_mask": np.ones(1, dtype=bool)}), r"options has unknown keys \['reset_mask'\]"),
])
def test_env_reset_errors_name_the_argument(kwargs, fragment):
    env = gym.make("JamDrag-v0", **SHORT)
    with pytest.raises(ValueError, match=fragment):
        env.reset(**kwargs)
    env.reset(seed=np.int64(3), options={})  # numpy integers and empty options are fine


def test_scene_of_the_wrong_type_names_scene():
    with pytest.raises(ValueError, match="scene must be one of"):
        JamDragEnv(scene=["default"])


def test_longdouble_and_integer_actions_are_cast_to_float64():
    results = []
    for dtype in (np.float64, np.longdouble, np.float16, np.int64):
        env = JamDragEnv(**SHORT)
        env.reset(seed=2)
        results.append(env.step(np.array([0], dtype=dtype))[:2])
    for obs, reward in results[1:]:
        np.testing.assert_array_equal(obs, results[0][0])
        assert reward == results[0][1]
    venv = JamDragVectorEnv(2, **SHORT)
    venv.reset(seed=2)
    venv.step(np.zeros((2, 1), dtype=np.longdouble))


def test_action_layouts_give_one_trajectory_and_one_compiled_kernel():
    """Read-only, strided and float32 action arrays step like a plain float64 array, and none
    makes numba compile another kernel (it specialises on layout and on read-only arrays)."""
    from jam_env.engine import batch

    def run(make_actions):
        venv = JamDragVectorEnv(4, parallel=False, **SHORT)
        venv.reset(seed=5)
        rows = []
        for t in range(6):
            base = np.array([[-1.0], [-0.5], [0.5], [1.0]]) * (-1) ** t  # exact in float32 too
            obs, reward, *_ = venv.step(make_actions(base))
            rows.append((obs, reward))
        return rows

    def read_only(base):
        a = base.copy()
        a.flags.writeable = False
        return a

    plain = run(lambda base: base)
    compiled = len(batch.batch_step_serial.signatures)
    variants = {"read-only": read_only,
                "strided": lambda base: np.repeat(base, 2, axis=1)[:, ::2],
                "broadcast": lambda base: np.broadcast_to(base, (4, 1)),
                "float32": lambda base: base.astype(np.float32)}
    for name, make in variants.items():
        got = run(make)
        for (obs, reward), (obs0, reward0) in zip(got, plain):
            np.testing.assert_array_equal(obs, obs0, err_msg=name)
            np.testing.assert_array_equal(reward, reward0, err_msg=name)
    assert len(batch.batch_step_serial.signatures) == compiled, batch.batch_step_serial.signatures


def test_only_unambiguous_action_shapes_are_reshaped():
    env = JamDragEnv(**SHORT)
    env.reset(seed=0)
    env.step(0.5)  # a scalar for shape (1,)
    venv = JamDragVectorEnv(3, control="both", **SHORT)
    venv.reset(seed=0)
    for bad in (np.zeros((2, 3)), np.zeros(6), np.zeros((6, 1))):
        with pytest.raises(ValueError, match="shape"):
            venv.step(bad)
    single = JamDragVectorEnv(3, **SHORT)
    single.reset(seed=0)
    single.step(np.zeros(3))  # a 1-d array of n actions for shape (n, 1)
    with pytest.raises(ValueError, match="shape"):
        single.step(np.zeros((1, 3)))


def test_reset_and_step_infos_hold_python_floats():
    env = JamDragEnv(**SHORT)
    _, info = env.reset(seed=0)
    assert all(type(info[key]) is float for key in ("force", "K", "v"))
    _, _, _, _, step = env.step(np.zeros(1))
    assert all(type(step[key]) is type(info[key]) for key in info)


# --------------------------------------------------------------- saved states
def test_corrupt_generator_state_is_a_value_error():
    env = JamDragEnv(**SHORT)
    env.reset(seed=0)
    state = env.get_state()
    state["np_random"]["state"]["state"] = 2**200  # OverflowError inside numpy
    with pytest.raises(ValueError, match=r"state\['np_random'\]"):
        JamDragEnv.from_state(state)


@pytest.mark.parametrize(("corrupt", "fragment"), [
    (lambda s: s["batch"]["arrays"]["hist"].__setitem__((0, 2), np.nan), r"\['hist'\] must be finite"),
    (lambda s: s["batch"]["arrays"]["obs"].__setitem__((0, 0), np.inf), r"\['obs'\] must be finite"),
    (lambda s: s["batch"]["arrays"]["out"]["force"].__setitem__(0, np.nan), r"\['out'\], sub-environment 0: force "
                                                                                  r"must be finite"),
    (lambda s: s["batch"]["arrays"]["out"]["K"].__setitem__(0, -5.0), r"sub-environment 0: K must lie in \[1, 100\]"),
    (lambda s: s["batch"]["arrays"]["out"]["K"].__setitem__(0, np.inf), r"sub-environment 0: K must be finite"),
    (lambda s: s["batch"]["arrays"]["out"]["stop_position"].__setitem__(0, 1e6), r"stop_position must lie within"),
    (lambda s: s["batch"]["arrays"]["out"]["stats"].__setitem__((0, 2), np.nan), r"the statistics \['slip_sum'\]"),
    (lambda s: s["batch"]["arrays"]["medium_values"].__setitem__((0, 0), 2.0), r"medium_values'\], sub-environment 0: "
                                                                               r"medium k0=2.0 lies outside"),
    (lambda s: s["batch"]["arrays"]["ibuf"].__setitem__((0, 0), np.iinfo(np.int64).max), "step counters"),
    (lambda s: s["batch"]["arrays"]["ibuf"].__setitem__((0, 2), np.iinfo(np.int64).max), "step counters"),
])
def test_corrupt_env_arrays_are_refused(corrupt, fragment):
    env = JamDragEnv(**SHORT)
    env.reset(seed=0)
    env.step(np.zeros(1))
    state = env.get_state()
    corrupt(state)
    with pytest.raises(ValueError, match=fragment):
        JamDragEnv.from_state(state)


@pytest.mark.parametrize("elapsed", [-1, np.iinfo(np.int64).max])  # not 6 > 5: a limit lowered mid-episode
def test_vector_elapsed_counter_is_checked(elapsed):
    venv = JamDragVectorEnv(2, max_episode_steps=5, **SHORT)
    venv.reset(seed=0)
    state = venv.get_state()
    state["elapsed"][1] = elapsed
    with pytest.raises(ValueError, match=r"state\['elapsed'\]"):
        JamDragVectorEnv.from_state(state)
    state = JamDragVectorEnv(2, **SHORT).get_state()  # no time limit: still bounded
    state["elapsed"][0] = np.iinfo(np.int64).max
    with pytest.raises(ValueError, match=r"state\['elapsed'\]"):
        JamDragVectorEnv.from_state(state)


def test_set_state_refuses_another_configuration_and_from_state_takes_it():
    env = gym.make("JamDrag-v0", **SHORT)
    env.reset(seed=0)
    other = JamDragEnv(control="both", history_length=4, params={"H": 40})
    other.reset(seed=1)
    before = env.unwrapped.get_state()
    for state in (other.get_state(), JamDragEnv(render_mode="ansi", **SHORT).get_state()):
        with pytest.raises(ValueError, match="from_state"):
            env.unwrapped.set_state(state)
    after = env.unwrapped.get_state()
    np.testing.assert_array_equal(after["batch"]["arrays"]["fbuf"], before["batch"]["arrays"]["fbuf"])
    assert env.observation_space.shape == (obs_dim(SHORT["history_length"]),) and env.action_space.shape == (1,)
    rebuilt = JamDragEnv.from_state(other.get_state())
    assert rebuilt.action_space.shape == (2,) and rebuilt.config == other.config


def test_get_state_omits_only_the_time_limit_counter():
    """A restored ``gym.make`` env continues bit for bit once the TimeLimit counter is copied too."""
    source = gym.make("JamDrag-v0", max_episode_steps=10, **SHORT)
    source.reset(seed=3)
    for _ in range(6):
        source.step(np.array([0.3]))
    target = gym.make("JamDrag-v0", max_episode_steps=10, **SHORT)
    target.reset(seed=99)
    target.unwrapped.set_state(copy.deepcopy(source.unwrapped.get_state()))
    assert time_limit(target)._elapsed_steps == 0  # not carried: the wrapper is outside the env
    time_limit(target)._elapsed_steps = time_limit(source)._elapsed_steps
    for t in range(8):
        a, b = source.step(np.array([-0.2])), target.step(np.array([-0.2]))
        np.testing.assert_array_equal(a[0], b[0])
        assert a[1:] == b[1:]
        if a[3]:
            assert t == 3  # truncated at step 10 in both
            a, b = source.reset(), target.reset()
            np.testing.assert_array_equal(a[0], b[0])
            assert a[1] == b[1]
