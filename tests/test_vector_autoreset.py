"""The native vector env's autoreset modes against Gymnasium's ``SyncVectorEnv``, and TorchRL."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode, SyncVectorEnv
from scenes import SHORT

import jam_env
from jam_env import JamDragVectorEnv
from jam_env.engine.observation import obs_dim

N_ENVS = 3
MAX_STEPS = 4


def assert_infos_equal(native: dict, sync: dict) -> None:
    """The native vector env's infos are ``SyncVectorEnv``'s key for key: both are flat (no nested dict)."""
    assert not [k for k, v in sync.items() if isinstance(v, dict) and k != "final_info"], sorted(sync)
    for key, expected in sync.items():
        assert key in native, key
        got = native[key]
        if key == "final_obs":
            assert got.dtype == object and got.shape == expected.shape
            for g, x in zip(got, expected):
                assert (g is None) == (x is None)
                if x is not None:
                    np.testing.assert_array_equal(g, x)
                    assert g.dtype == x.dtype
        elif key == "final_info":
            assert_infos_equal(got, expected)
        else:
            np.testing.assert_array_equal(got, expected, err_msg=key)
            assert got.dtype == expected.dtype, key
    for key, got in native.items():  # keys no sub-environment reports are fully masked out
        if key not in sync and not key.startswith("_"):
            assert key not in ("final_obs", "final_info")
            assert not native[f"_{key}"].any(), key
            assert not np.any(got), key


def assert_step_equal(a, b) -> None:
    for x, y in zip(a[:4], b[:4]):
        np.testing.assert_array_equal(x, y)
        assert x.dtype == y.dtype and x.shape == y.shape
    assert_infos_equal(a[4], b[4])


def make_pair(mode, **kwargs):
    """The native vector env and a ``SyncVectorEnv`` of the default task (each sub-env draws its medium)."""
    kwargs = {**SHORT, **kwargs}
    native = JamDragVectorEnv(N_ENVS, max_episode_steps=MAX_STEPS, autoreset_mode=mode,
                              **{**jam_env.TASK_IDS["JamDrag-v0"], **kwargs})
    sync = SyncVectorEnv([lambda: gym.make("JamDrag-v0", max_episode_steps=MAX_STEPS, **kwargs)] * N_ENVS,
                         autoreset_mode=mode)
    return native, sync


@pytest.mark.parametrize("mode", list(AutoresetMode))
@pytest.mark.parametrize("terminate", [False, True])
def test_modes_match_sync_vector_env_bitwise(mode, terminate):
    native, sync = make_pair(mode, terminate_on_spanning=terminate)
    assert native.autoreset_mode == mode == native.metadata["autoreset_mode"]
    obs_n, info_n = native.reset(seed=11)
    obs_s, info_s = sync.reset(seed=11)
    np.testing.assert_array_equal(obs_n, obs_s)
    assert_infos_equal(info_n, info_s)
    rng = np.random.default_rng(0)
    ends = 0
    for t in range(3 * MAX_STEPS + 2):
        actions = rng.uniform(-1, 1, size=native.action_space.shape).astype(np.float32)
        out_n, out_s = native.step(actions), sync.step(actions)
        assert_step_equal(out_n, out_s)
        done = out_n[2] | out_n[3]
        ends += int(done.sum())
        if mode == AutoresetMode.DISABLED and done.any():
            obs_n, info_n = native.reset(options={"reset_mask": done.copy()})
            obs_s, info_s = sync.reset(options={"reset_mask": done.copy()})
            np.testing.assert_array_equal(obs_n, obs_s)
            assert_infos_equal(info_n, info_s)
        if t == 5:  # a partial reset mid-episode, with a seed for the reset sub-environment only
            mask = np.array([False, True, False])
            obs_n, info_n = native.reset(seed=[None, 99, None], options={"reset_mask": mask})
            obs_s, info_s = sync.reset(seed=[None, 99, None], options={"reset_mask": mask.copy()})
            np.testing.assert_array_equal(obs_n, obs_s)
            assert_infos_equal(info_n, info_s)
    assert ends >= N_ENVS * 2  # several episode ends (truncations, and terminations if enabled)


def test_disabled_mode_refuses_to_step_a_finished_sub_environment():
    venv = JamDragVectorEnv(2, max_episode_steps=1, autoreset_mode="Disabled", **SHORT)
    venv.reset(seed=0)
    assert venv.step(np.zeros((2, 1)))[3].all()
    with pytest.raises(RuntimeError, match="reset_mask"):
        venv.step(np.zeros((2, 1)))
    venv.reset(options={"reset_mask": np.array([True, True])})
    venv.step(np.zeros((2, 1)))


def test_autoreset_mode_argument_and_make_vec():
    assert JamDragVectorEnv.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    assert JamDragVectorEnv(1, **SHORT).autoreset_mode == AutoresetMode.NEXT_STEP
    for value in ("SameStep", AutoresetMode.SAME_STEP):
        venv = gym.make_vec("JamDrag-v0", num_envs=2, autoreset_mode=value, **SHORT)
        assert venv.unwrapped.autoreset_mode == AutoresetMode.SAME_STEP == venv.metadata["autoreset_mode"]
    assert JamDragVectorEnv.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP  # the class is untouched
    sync = gym.make_vec("JamDrag-v0", num_envs=2, vectorization_mode="sync",
                        vector_kwargs={"autoreset_mode": AutoresetMode.SAME_STEP}, **SHORT)
    assert sync.autoreset_mode == AutoresetMode.SAME_STEP
    with pytest.raises(ValueError, match="autoreset_mode must be"):
        JamDragVectorEnv(1, autoreset_mode="sometimes", **SHORT)
    with pytest.raises(TypeError, match="autoreset_mode must be"):
        JamDragVectorEnv(1, autoreset_mode=2, **SHORT)
    venv = JamDragVectorEnv(2, max_episode_steps=3, autoreset_mode="SameStep", **SHORT)
    venv.reset(seed=1)
    restored = JamDragVectorEnv.from_state(venv.get_state())
    assert restored.autoreset_mode == AutoresetMode.SAME_STEP
    for _ in range(4):
        assert_step_equal(venv.step(np.zeros((2, 1))), restored.step(np.zeros((2, 1))))


def test_torchrl_gym_env_and_vector_env_pass_check_env_specs():
    pytest.importorskip("torchrl")
    from torchrl.envs import GymEnv, GymWrapper
    from torchrl.envs.utils import check_env_specs

    env = GymEnv("JamDrag-v0", **SHORT)  # passes frameskip and relies on the TypeError
    check_env_specs(env)
    assert env.rollout(5)["next", "observation"].shape == (5, obs_dim(SHORT["history_length"]))
    for mode in ("SameStep", "Disabled"):
        wrapped = GymWrapper(JamDragVectorEnv(2, max_episode_steps=3, autoreset_mode=mode, **SHORT))
        check_env_specs(wrapped)
        rollout = wrapped.rollout(8, break_when_any_done=False)
        assert rollout["next", "done"].any()
