"""JamDrag-v0: API conformance, determinism, state, behaviour and bad input."""

from __future__ import annotations

import copy
import os
import pickle
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from scenes import SHORT, TASK_CONTROLS

import jam_env
from jam_env import JamDragEnv
from jam_env.engine.observation import obs_dim


def rollout(env, n, seed, actions_seed=0):
    rng = np.random.default_rng(actions_seed)
    obs, _ = env.reset(seed=seed)
    out = [obs]
    for _ in range(n):
        a = rng.uniform(-1, 1, size=env.action_space.shape).astype(np.float32)
        obs, r, term, trunc, info = env.step(a)
        out.append(np.concatenate([obs, [r, info["force"]]]))
    return np.concatenate(out)


@pytest.mark.parametrize(("task", "control"), TASK_CONTROLS)
@pytest.mark.parametrize("render_mode", [None, "rgb_array", "ansi", "human"])
def test_gymnasium_check_env_without_warnings(task, control, render_mode):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        env = gym.make(task, control=control, render_mode=render_mode, **SHORT)
        check_env(env.unwrapped, skip_render_check=False)
        env.reset(seed=1)
        env.step(env.action_space.sample())
        frame = env.render() if render_mode is not None else None
        if render_mode == "rgb_array":
            assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
        elif render_mode == "ansi":
            assert isinstance(frame, str) and "F=" in frame and "\n" not in frame
        env.close()


@pytest.mark.parametrize(("task", "control"), TASK_CONTROLS)
def test_sb3_check_env_without_warnings(task, control):
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sb3_check_env(gym.make(task, control=control, **SHORT).unwrapped, warn=True)


def test_no_render_work_without_render_mode():
    env = JamDragEnv(**SHORT)
    assert env._renderer is None
    env.reset(seed=0)
    env.step(env.action_space.sample())
    assert env._renderer is None


def test_same_seed_same_trajectory_and_different_seed_differs():
    a = rollout(gym.make("JamDrag-v0", **SHORT), 60, seed=4)
    b = rollout(gym.make("JamDrag-v0", **SHORT), 60, seed=4)
    c = rollout(gym.make("JamDrag-v0", **SHORT), 60, seed=5)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


@pytest.mark.parametrize(("task", "control"), TASK_CONTROLS)
def test_make_and_make_vec_1_are_equivalent(task, control):
    env = gym.make(task, control=control, max_episode_steps=25, **SHORT)
    venv = gym.make_vec(task, num_envs=1, control=control, max_episode_steps=25, **SHORT)
    assert isinstance(venv.unwrapped, jam_env.JamDragVectorEnv)
    rng = np.random.default_rng(3)
    obs, _ = env.reset(seed=9)
    vobs, _ = venv.reset(seed=9)
    np.testing.assert_array_equal(vobs[0], obs)
    done = False
    for _ in range(60):  # crosses the 25-step time limit twice: next-step autoreset
        a = rng.uniform(-1, 1, size=env.action_space.shape).astype(np.float32)
        vobs, vr, vterm, vtrunc, vinfo = venv.step(a[None, :])
        if done:
            obs, _ = env.reset()
            r = 0.0
            term = trunc = False
        else:
            obs, r, term, trunc, info = env.step(a)
        done = term or trunc
        np.testing.assert_array_equal(vobs[0], obs)
        assert vr[0] == r and vterm[0] == term and vtrunc[0] == trunc
    assert venv.unwrapped.metadata["autoreset_mode"] == gym.vector.AutoresetMode.NEXT_STEP


def test_vector_env_sub_envs_are_independent_and_seeded():
    venv = jam_env.JamDragVectorEnv(3, max_episode_steps=50, **SHORT)
    obs, _ = venv.reset(seed=100)
    single = JamDragEnv(**SHORT)
    for i in range(3):
        s_obs, _ = single.reset(seed=100 + i)
        np.testing.assert_array_equal(obs[i], s_obs)
    assert not np.array_equal(obs[0], obs[1])


@pytest.mark.parametrize("clone", ["pickle", "deepcopy"])
def test_env_cloned_mid_episode_continues_identically(clone):
    env = JamDragEnv(control="both", **SHORT)
    env.reset(seed=2)
    for _ in range(30):
        env.step(env.action_space.sample())
    twin = pickle.loads(pickle.dumps(env)) if clone == "pickle" else copy.deepcopy(env)
    rng = np.random.default_rng(0)
    for _ in range(40):
        a = rng.uniform(-1, 1, 2).astype(np.float32)
        o1, r1, *_ = env.step(a)
        o2, r2, *_ = twin.step(a)
        np.testing.assert_array_equal(o1, o2)
        assert r1 == r2
    vec = jam_env.JamDragVectorEnv(2, max_episode_steps=20, **SHORT)
    vec.reset(seed=1)
    vec.step(np.zeros((2, 1)))
    vtwin = pickle.loads(pickle.dumps(vec))
    for _ in range(30):
        a = rng.uniform(-1, 1, (2, 1))
        np.testing.assert_array_equal(vec.step(a)[0], vtwin.step(a)[0])


def test_subproc_vec_env_runs():
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    # "module:id" makes worker processes import jam_env (and so register the env) themselves.
    for cls in (DummyVecEnv, SubprocVecEnv):
        venv = make_vec_env("jam_env:JamDrag-v0", n_envs=4, seed=0, vec_env_cls=cls, env_kwargs=SHORT)
        obs = venv.reset()
        assert obs.shape == (4, obs_dim(SHORT["history_length"]))
        for _ in range(5):
            obs, rewards, dones, infos = venv.step(np.zeros((4, 1), dtype=np.float32))
        assert np.all(np.isfinite(rewards)) and len(infos) == 4
        venv.close()


def test_sb3_adapter_autoresets_like_sb3():
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    from jam_env.task.sb3 import JamDragSB3VecEnv

    venv = VecNormalize(VecMonitor(JamDragSB3VecEnv(3, max_episode_steps=5, seed=0, **SHORT)))
    obs = venv.reset()
    assert obs.shape == (3, obs_dim(SHORT["history_length"]))
    for _ in range(5):
        obs, rewards, dones, infos = venv.step(np.zeros((3, 1)))
    assert dones.all()
    for info in infos:
        assert info["TimeLimit.truncated"] and "terminal_observation" in info and "episode" in info


@pytest.mark.parametrize("control", ["stiffness", "velocity"])
def test_actions_take_effect_on_loading_slope(control):
    """Between avalanches, dF/dt = v*k_t*K/(k_t+K) for the commanded K and v (stop free to travel)."""
    env = JamDragEnv(control=control, decision_time=0.01, params={"H": 100}, stop_stroke=None)
    p = env.config.params
    env.reset(seed=0)
    for action in (-1.0, -0.3, 0.4, 1.0):
        slopes = []
        prev_force = env.force
        for _ in range(30):
            _, _, _, _, info = env.step(np.array([action], dtype=np.float32))
            if info["avalanche_avalanches"] == 0:
                slopes.append((info["force"] - prev_force) / 0.01)
            prev_force = info["force"]
        K, v = info["K"], info["v"]
        expected = v * p.k_t * K / (p.k_t + K)
        assert len(slopes) > 3
        np.testing.assert_allclose(slopes, expected, rtol=1e-6)
    assert info["K"] == pytest.approx(100.0 if control == "stiffness" else 1.0)
    assert info["v"] == pytest.approx(1.0 if control == "stiffness" else 2.0)


def test_resolved_loading_substeps():
    env = JamDragEnv(params={"H": 100})
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.array([1.0], dtype=np.float32))
    p = env.config.params
    du = info["K"] * info["v"] * env.config.decision_time / (p.k_t + info["K"]) / info["substeps"]
    assert du <= env.config.max_compression_for(p) * (1 + 1e-12)


def test_bad_actions_are_refused_and_env_stays_usable():
    env = JamDragEnv(**SHORT)
    with pytest.raises(RuntimeError, match="before reset"):
        env.step(np.zeros(1, dtype=np.float32))
    env.reset(seed=0)
    before = env.force
    for bad, fragment in ((np.array([np.nan]), "finite"), (np.array([np.inf]), "finite"),
                          (np.zeros(3), "shape"), (np.array(["a"]), "real-valued"),
                          (np.array([True]), "real-valued")):
        with pytest.raises(ValueError, match=fragment):
            env.step(bad)
    assert env.force == before
    obs, reward, *_ = env.step(np.array([5.0], dtype=np.float32))  # clipped to +1
    assert np.isfinite(reward) and env.observation_space.contains(obs)
    venv = jam_env.JamDragVectorEnv(2, **SHORT)
    venv.reset(seed=0)
    with pytest.raises(ValueError, match="actions must be finite"):
        venv.step(np.array([[0.0], [np.nan]]))
    with pytest.raises(ValueError, match="shape"):
        venv.step(np.zeros((3, 1)))
    assert np.all(np.isfinite(venv.step(np.zeros((2, 1)))[1]))


@pytest.mark.parametrize(
    ("kwargs", "fragment"),
    [({"control": "speed"}, "control must be one of"), ({"scene": "moon"}, "scene must be one of"),
     ({"decision_time": 0}, "decision_time must be"), ({"history_length": 0}, "history_length must be"),
     ({"K_range": (0, 10)}, "K_range\\[0\\] must be"), ({"K_range": (10, 1)}, "K_range must satisfy"),
     ({"v_range": (-1, 1)}, "v_range\\[0\\] must be"), ({"reward_weights": {"fun": 1}}, "unknown terms"),
     ({"reward_weights": {"slip": float("nan")}}, "reward_weights\\['slip'\\] must be"),
     ({"params": {"H": 0}}, "H must be"), ({"params": {"depth": 3}}, "unknown DragParams"),
     ({"render_mode": "gif"}, "render_mode must be"), ({"colour": "red"}, "unexpected keyword")])
def test_bad_kwargs(kwargs, fragment):
    with pytest.raises(ValueError, match=fragment):
        JamDragEnv(**kwargs)


def test_terminate_on_spanning_option():
    env = JamDragEnv(terminate_on_spanning=True, params={"H": 40})
    env.reset(seed=0)
    for _ in range(400):
        _, _, terminated, truncated, info = env.step(np.array([1.0], dtype=np.float32))
        assert not truncated
        if terminated:
            assert info["avalanche_spanning"] >= 1
            break
    assert terminated
    env = JamDragEnv(params={"H": 40})
    env.reset(seed=0)
    assert not any(env.step(np.array([1.0], dtype=np.float32))[2] for _ in range(100))


@pytest.mark.parametrize("num_envs", [1, 4, 5, 70])  # fewer envs than threads; one env per share; shares of 1 and 2
def test_vector_env_serial_and_parallel_kernels_agree(num_envs):
    rng = np.random.default_rng(5)
    actions = rng.uniform(-1, 1, (30, num_envs, 1))
    runs = []
    for parallel in (True, False):
        venv = jam_env.JamDragVectorEnv(num_envs, max_episode_steps=12, parallel=parallel, **SHORT)
        obs, _ = venv.reset(seed=3)
        trace = [obs]
        for a in actions:
            obs, rewards, *_ = venv.step(a)
            trace.extend([obs, rewards[:, None]])
        runs.append(np.concatenate(trace, axis=1))
    np.testing.assert_array_equal(runs[0], runs[1])


def test_env_saved_state_roundtrip_and_corrupt_states_are_refused():
    env = JamDragEnv(control="both", **SHORT)
    env.reset(seed=8)
    for _ in range(20):
        env.step(env.action_space.sample())
    good = env.get_state()
    assert good["format"] == "jam_env.JamDragEnv" and isinstance(good["version"], int)
    twin = JamDragEnv.from_state(copy.deepcopy(good))
    a = np.array([0.3, -0.2], dtype=np.float32)
    np.testing.assert_array_equal(twin.step(a)[0], env.step(a)[0])

    n = env.config.params.n_springs
    cases = {
        "version": lambda st: st.update(version=st["version"] + 1),
        "failure position moved": lambda st: st["batch"]["arrays"]["fbuf"][0].__setitem__(4 + 2 * n + 3, 1e6),
        "wrong seed key": lambda st: st["batch"]["arrays"]["keys"].__setitem__(0, np.uint64(12345)),
        "array shape": lambda st: st["batch"]["arrays"].__setitem__("obs", np.zeros((1, 3), np.float32)),
        "task config": lambda st: st["batch"]["config"].update(history_length=0),
        "random stream": lambda st: st.update(np_random={"bit_generator": "nonsense"}),
    }
    before = env.get_state()
    for name, corrupt in cases.items():
        bad = copy.deepcopy(good)
        corrupt(bad)
        with pytest.raises(ValueError):
            env.set_state(bad)
        now = env.get_state()  # a refused state leaves the env untouched
        np.testing.assert_array_equal(now["batch"]["arrays"]["fbuf"], before["batch"]["arrays"]["fbuf"], err_msg=name)
    obs, reward, *_ = env.step(a)
    assert env.observation_space.contains(obs) and np.isfinite(reward)


def test_vector_env_saved_state_names_the_corrupt_sub_environment():
    venv = jam_env.JamDragVectorEnv(3, max_episode_steps=10, **SHORT)
    venv.reset(seed=1)
    venv.step(np.zeros((3, 1)))
    state = venv.get_state()
    twin = jam_env.JamDragVectorEnv.from_state(copy.deepcopy(state))
    actions = np.random.default_rng(2).uniform(-1, 1, (15, 3, 1))
    for a in actions:  # crosses the time limit: autoreset and random streams survive the round trip
        np.testing.assert_array_equal(twin.step(a)[0], venv.step(a)[0])
    n = venv.config.params.n_springs
    state["batch"]["arrays"]["fbuf"][1, 4 + 2 * n] = -5.0  # P of a spring below U
    with pytest.raises(ValueError, match="sub-environment 1"):
        jam_env.JamDragVectorEnv.from_state(state)


def test_env_trajectories_are_identical_across_fresh_processes():
    import hashlib
    import subprocess
    import sys

    script = (
        "import hashlib, numpy as np, gymnasium as gym, jam_env\n"
        "env = gym.make('JamDrag-v0', control='both', history_length=8, params={'H': 40})\n"
        "venv = jam_env.JamDragVectorEnv(3, max_episode_steps=20, history_length=8, params={'H': 40})\n"
        "h = hashlib.sha256(env.reset(seed=11)[0].tobytes() + venv.reset(seed=11)[0].tobytes())\n"
        "rng = np.random.default_rng(0)\n"
        "for _ in range(50):\n"
        "    o, r, *_ = env.step(rng.uniform(-1, 1, 2).astype(np.float32))\n"
        "    vo, vr, *_ = venv.step(rng.uniform(-1, 1, (3, 1)))\n"
        "    h.update(o.tobytes() + np.float64(r).tobytes() + vo.tobytes() + vr.tobytes())\n"
        "print(h.hexdigest())\n")
    digests = set()
    for hash_seed in ("1", "2"):
        out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True,
                             env={**os.environ, "PYTHONHASHSEED": hash_seed})
        digests.add(out.stdout.strip())
    assert len(digests) == 1 and len(next(iter(digests))) == 64
    local = hashlib.sha256()  # and the same digest in this process
    env = gym.make("JamDrag-v0", control="both", history_length=8, params={"H": 40})
    venv = jam_env.JamDragVectorEnv(3, max_episode_steps=20, history_length=8, params={"H": 40})
    local.update(env.reset(seed=11)[0].tobytes() + venv.reset(seed=11)[0].tobytes())
    rng = np.random.default_rng(0)
    for _ in range(50):
        o, r, *_ = env.step(rng.uniform(-1, 1, 2).astype(np.float32))
        vo, vr, *_ = venv.step(rng.uniform(-1, 1, (3, 1)))
        local.update(o.tobytes() + np.float64(r).tobytes() + vo.tobytes() + vr.tobytes())
    assert local.hexdigest() in digests
