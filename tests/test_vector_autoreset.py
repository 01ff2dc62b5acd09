"""The native vector env's autoreset modes against Gymnasium's ``SyncVectorEnv``, and TorchRL."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode, SyncVectorEnv
from scenes import SHORT

import jam_env
from jam_env import InvalidArgumentError, JamDragEnv, JamDragVectorEnv
from jam_env.engine.observation import obs_dim
from jam_env.task.common import INFO_KEYS, RESET_INFO_KEYS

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


@pytest.mark.parametrize("mode", list(AutoresetMode))
@pytest.mark.parametrize("keys", [["reward_work", "substeps", "force"], []])
def test_info_keys_select_the_same_infos_in_the_native_and_the_sync_vector_env(mode, keys):
    native, sync = make_pair(mode, info_keys=keys)
    obs_n, info_n = native.reset(seed=4)
    obs_s, info_s = sync.reset(seed=4)
    assert_infos_equal(info_n, info_s)
    assert set(info_n) == {k for key in keys for k in (key, f"_{key}")}  # every selected key, at every call
    for t in range(2 * MAX_STEPS + 1):
        actions = np.full(native.action_space.shape, (-1.0, 0.3, 1.0)[t % 3])
        out_n, out_s = native.step(actions), sync.step(actions)
        assert_step_equal(out_n, out_s)
        assert {key for key in out_n[4] if not key.startswith("_") and not key.startswith("final_")} == set(keys)
        if "final_info" in out_n[4]:
            assert set(out_n[4]["final_info"]) == {k for key in keys for k in (key, f"_{key}")}
        if mode == AutoresetMode.DISABLED and (out_n[2] | out_n[3]).any():
            done = out_n[2] | out_n[3]
            assert_infos_equal(native.reset(options={"reset_mask": done.copy()})[1],
                               sync.reset(options={"reset_mask": done.copy()})[1])
    restored = JamDragVectorEnv.from_state(native.get_state())
    assert restored.info_keys == native.info_keys == tuple(k for k in INFO_KEYS if k in keys)
    single = gym.make("JamDrag-v0", info_keys=keys, **SHORT).unwrapped
    single.reset(seed=0)
    assert JamDragEnv.from_state(single.get_state()).info_keys == single.info_keys


def test_info_keys_are_checked():
    for bad, message in ((["force", "nope"], "unknown keys \\['nope'\\]"), ("force", "a list of info keys"),
                         (["force", "force"], "repeats a key")):
        with pytest.raises(InvalidArgumentError, match=message):
            JamDragVectorEnv(1, info_keys=bad, **SHORT)
        with pytest.raises(InvalidArgumentError, match=message):
            JamDragEnv(info_keys=bad, **SHORT)
    with pytest.raises(InvalidArgumentError, match="info_keys"):
        from jam_env.task.sb3 import JamDragSB3VecEnv

        JamDragSB3VecEnv(1, info_keys=[], **SHORT)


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


@pytest.mark.parametrize("mode", [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP])
def test_infos_are_flat_in_the_single_env_and_every_vector_env(mode):
    """One layout: the single env's info holds plain numbers under ``INFO_KEYS``; the native, sync and
    async vector envs hold one array per key (and its mask), with no nested dict but ``final_info``."""
    kwargs = {**SHORT, "max_episode_steps": 2}
    env = gym.make("JamDrag-v0", **kwargs)
    _, info = env.reset(seed=3)
    assert sorted(info) == sorted(RESET_INFO_KEYS)
    _, _, _, _, info = env.step(env.action_space.sample())
    assert list(info) == list(INFO_KEYS)
    assert {"medium_k0", "medium_k_t", "cylinder_position", "cylinder_displacement", "reward_work"} <= set(info)
    assert all(type(v) in (int, float) for v in info.values()), {k: type(v) for k, v in info.items()}
    assert jam_env.reward_terms(info) == {t: info[f"reward_{t}"] for t in jam_env.REWARD_TERMS}
    envs = {"native": gym.make_vec("JamDrag-v0", num_envs=2, autoreset_mode=mode, **kwargs)}
    for vm in ("sync", "async"):
        envs[vm] = gym.make_vec("JamDrag-v0", num_envs=2, vectorization_mode=vm,
                                vector_kwargs={"autoreset_mode": mode}, **kwargs)
    steps = {}
    try:
        for name, venv in envs.items():
            venv.reset(seed=5)
            steps[name] = [venv.step(np.full((2, 1), a)) for a in (-1.0, 0.5, 0.0)]
    finally:
        for venv in envs.values():
            venv.close()
    for name, trace in steps.items():
        for step in trace:
            infos = step[4]
            for key, value in infos.items():
                if key in ("final_info", "final_obs", "_final_info", "_final_obs"):
                    continue
                assert isinstance(value, np.ndarray) and value.shape == (2,) and value.dtype.kind in "biuf", \
                    (name, key, value)
            if "final_info" in infos:
                assert mode == AutoresetMode.SAME_STEP
                assert all(isinstance(v, np.ndarray) and v.dtype.kind in "biuf" for v in infos["final_info"].values())
        for native, other in zip(steps["native"], trace):
            assert_step_equal(native, other)


TORCHRL_MODES = [AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP, AutoresetMode.DISABLED]


@pytest.mark.parametrize("mode", TORCHRL_MODES, ids=[m.value for m in TORCHRL_MODES])
def test_torchrl_wraps_sync_async_and_native_vector_envs_alike(mode):
    """``GymWrapper`` over Gymnasium's sync and async vector envs and over the native one, in each autoreset
    mode TorchRL accepts: ``check_env_specs`` passes, and the same seeded random rollout gives the same
    tensors, every flat info key included (TorchRL reads infos itself only with same-step autoreset)."""
    pytest.importorskip("torchrl")
    import torch
    from torchrl.envs import GymWrapper
    from torchrl.envs.utils import check_env_specs

    kwargs = {**SHORT, "max_episode_steps": 3}
    made = {"native": lambda: gym.make_vec("jam_env:JamDrag-v0", num_envs=2, autoreset_mode=mode, **kwargs)}
    for vm in ("sync", "async"):
        made[vm] = lambda vm=vm: gym.make_vec("jam_env:JamDrag-v0", num_envs=2, vectorization_mode=vm,
                                              vector_kwargs={"autoreset_mode": mode}, **kwargs)
    rollouts = {}
    for name, make in made.items():
        venv = make()
        try:
            env = GymWrapper(venv)
        except RuntimeError as err:
            venv.close()
            assert mode == AutoresetMode.NEXT_STEP, err
            pytest.skip(f"TorchRL refuses {mode}: {err}")
        try:
            if mode == AutoresetMode.DISABLED:
                env.auto_register_info_dict()
            check_env_specs(env)
            env.set_seed(7)
            torch.manual_seed(7)
            rollouts[name] = env.rollout(8, break_when_any_done=False)
        finally:
            env.close()
    for name, rollout in rollouts.items():
        assert rollout.batch_size == (2, 8)
        assert set(INFO_KEYS) <= set(rollout["next"].keys()), (name, sorted(rollout["next"].keys()))
        assert rollout["next", "truncated"].any()
        assert (rollout["next", "medium_k0"] != rollout["next", "medium_k0"][:, :1]).any()  # new episode, new medium
        assert (rollout == rollouts["native"]).all(), name


def test_torchrl_gym_env_with_num_envs_passes_check_env_specs():
    pytest.importorskip("torchrl")
    from torchrl.envs import GymEnv
    from torchrl.envs.utils import check_env_specs

    env = GymEnv("jam_env:JamDrag-v0", num_envs=2, max_episode_steps=3, **SHORT)  # TorchRL's AsyncVectorEnv
    try:
        check_env_specs(env)
        rollout = env.rollout(7, break_when_any_done=False)
    finally:
        env.close()
    assert rollout.batch_size == (2, 7)
    assert set(INFO_KEYS) <= set(rollout["next"].keys())
    assert rollout["next", "truncated"].sum() == 2 * 2  # at steps 3 and 6 in both sub-envs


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
