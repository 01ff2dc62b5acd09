"""The vector env's kernel choice (``parallel=True/False/"auto"``) and the import footprint of ``jam_env``."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from scenes import SHORT

import jam_env
from jam_env.engine import batch
from jam_env.task.kernel_choice import AdaptiveKernel, check_parallel


def trace(venv, steps=40, seed=3):
    """Observations, rewards, flags and infos of ``steps`` random steps (autoresets included)."""
    rng = np.random.default_rng(11)
    obs, _ = venv.reset(seed=seed)
    out = [obs.astype(np.float64)]
    for _ in range(steps):
        a = rng.uniform(-1, 1, venv.action_space.shape).astype(np.float32)
        obs, rewards, terminated, truncated, infos = venv.step(a)
        out += [obs, rewards[:, None], terminated[:, None], truncated[:, None], infos["force"][:, None],
                infos["mean_force"][:, None]]
    return np.concatenate(out, axis=1)


@pytest.mark.parametrize("value", [True, False, "auto"])
def test_parallel_values_are_accepted_and_kept_in_the_state(value):
    venv = jam_env.JamDragVectorEnv(20, max_episode_steps=5, parallel=value, **SHORT)
    assert venv.parallel == value
    venv.reset(seed=0)
    assert venv.get_state()["parallel"] == value
    assert jam_env.JamDragVectorEnv.from_state(venv.get_state()).parallel == value


@pytest.mark.parametrize("bad", ["yes", "Auto", 1, 0, None, 2.0, np.bool_(True)])
def test_bad_parallel_values_are_refused_naming_the_argument(bad):
    with pytest.raises(ValueError, match="parallel"):
        jam_env.JamDragVectorEnv(4, parallel=bad, **SHORT)
    with pytest.raises(ValueError, match="parallel"):
        check_parallel(bad)


def test_default_is_auto_and_small_batches_run_serial():
    venv = gym.make_vec("JamDrag-v0", num_envs=2, **SHORT)
    assert venv.unwrapped.parallel == "auto"
    assert venv.unwrapped._kernel is batch.batch_step_serial  # below MIN_PARALLEL_ENVS


@pytest.mark.parametrize("autoreset_mode", ["NextStep", "SameStep"])
def test_switching_kernels_every_call_gives_the_serial_trajectory_bit_for_bit(autoreset_mode):
    kwargs = dict(max_episode_steps=7, autoreset_mode=autoreset_mode, **SHORT)
    serial = trace(jam_env.JamDragVectorEnv(20, parallel=False, **kwargs))
    parallel = trace(jam_env.JamDragVectorEnv(20, parallel=True, **kwargs))
    auto_env = jam_env.JamDragVectorEnv(20, parallel="auto", **kwargs)
    calls = []

    def spy(kernel, name):
        def run(*args):
            calls.append(name)
            kernel(*args)
        return run

    # Always in a trial: the two kernels alternate on every timed call.
    auto_env._kernel = AdaptiveKernel(spy(batch.batch_step_serial, "serial"), spy(batch.batch_step, "parallel"),
                                      min_interval=0.0, max_interval=0.0, budget=float("inf"))
    auto = trace(auto_env)
    assert {"serial", "parallel"} <= set(calls)
    assert sum(a != b for a, b in zip(calls, calls[1:])) > 10  # it did switch, many times
    np.testing.assert_array_equal(auto, serial)
    np.testing.assert_array_equal(parallel, serial)


class FakeClock:
    """A clock that each kernel call advances by its kernel's current cost."""

    def __init__(self):
        self.now = 0.0

    def __call__(self):
        return self.now


def fake_kernels(clock, cost):
    def make(name):
        def run():
            clock.now += cost[name]
        return run
    return make("serial"), make("parallel")


def test_adaptive_kernel_keeps_the_faster_kernel_and_follows_a_change_of_load():
    clock = FakeClock()
    cost = {"serial": 1e-3, "parallel": 0.5e-3}  # idle machine: parallel faster
    serial, parallel = fake_kernels(clock, cost)
    k = AdaptiveKernel(serial, parallel, clock=clock, min_interval=0.1, max_interval=1.0)
    assert not k.parallel  # serial until measured
    for _ in range(50):
        k()
    assert k.parallel and k.history[0][0]
    cost["parallel"] = 10e-3  # another process takes a core: parallel steps wait for it
    for _ in range(3000):
        k()
        if not k.parallel:
            break
    assert not k.parallel
    # The checks cost a bounded share: run serial for a while and count the parallel calls' time.
    start, spent = clock.now, 0.0
    while clock.now - start < 60.0:
        before = clock.now
        k()
        if clock.now - before > 5e-3:
            spent += clock.now - before
    assert spent < 0.05 * (clock.now - start)
    cost["parallel"] = 0.5e-3  # the other process ends
    for _ in range(100_000):
        k()
        if k.parallel:
            break
    assert k.parallel


def test_adaptive_kernel_times_only_comparable_calls():
    clock = FakeClock()
    cost = {"serial": 1e-3, "parallel": 0.5e-3}
    serial, parallel = fake_kernels(clock, cost)
    k = AdaptiveKernel(serial, parallel, clock=clock)
    for _ in range(20):
        k(comparable=False)
    assert not k.history and not k.parallel


def test_import_does_not_load_heavy_or_optional_modules():
    code = ("import sys, json, jam_env; "
            "print(json.dumps(sorted(m for m in sys.modules if m.split('.')[0] in "
            "('torch', 'stable_baselines3', 'matplotlib', 'pandas', 'ray', 'dask', 'powerlaw') "
            "or m in ('jam_env.task.vector', 'jam_env.task.sb3', 'jam_env.task.render', 'jam_env.paper.analysis', "
            "'jam_env.paper.reproduce', 'jam_env.cli'))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert json.loads(out.stdout.strip().splitlines()[-1]) == []


def test_lazy_attributes_still_work():
    assert jam_env.JamDragVectorEnv.__name__ == "JamDragVectorEnv"
    assert "JamDragVectorEnv" in dir(jam_env)
    with pytest.raises(AttributeError):
        jam_env.no_such_name  # noqa: B018


FORK_SCRIPT = r"""
import os, pickle, sys, warnings
import numpy as np
import jam_env
from jam_env.task import kernel_choice

kw = dict(history_length=8, params={"H": 40})
threaded = jam_env.JamDragVectorEnv(20, parallel=True, **kw)
auto = jam_env.JamDragVectorEnv(20, parallel="auto", **kw)
for venv in (threaded, auto):
    venv.reset(seed=1)
    for _ in range(40):  # starts the thread pool (and the auto kernel's first trial)
        venv.step(np.zeros((20, 1)))
print("layer", "omp" if kernel_choice.omp_pool_started() else "other", flush=True)
actions = np.random.default_rng(0).uniform(-1, 1, (30, 20, 1))
read, write = os.pipe()
pid = os.fork()
if pid == 0:  # the child continues both envs (threads here would terminate it under omp)
    os.close(read)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        rows = [np.concatenate([venv.step(a)[0] for venv in (threaded, auto)]) for a in actions]
        fresh = jam_env.JamDragVectorEnv(20, **kw)
    warned = any(issubclass(w.category, RuntimeWarning) and "forked" in str(w.message) for w in caught)
    with os.fdopen(write, "wb") as pipe:
        pipe.write(pickle.dumps(np.stack(rows)))
    serial = fresh._kernel is jam_env.engine.batch.batch_step_serial
    print("child", "warned" if warned else "silent", "fresh-serial" if serial else "fresh-other",
          kernel_choice.threads_allowed(), flush=True)
    os._exit(0)
os.close(write)
with os.fdopen(read, "rb") as pipe:
    child_rows = pickle.loads(pipe.read())
_, status = os.waitpid(pid, 0)
rows = [np.concatenate([venv.step(a)[0] for venv in (threaded, auto)]) for a in actions]
print("status", status, "same", bool(np.array_equal(np.stack(rows), child_rows)), flush=True)
"""


@pytest.mark.skipif(not hasattr(os, "fork"), reason="needs os.fork")
def test_a_child_forked_after_the_thread_pool_started_runs_serial_and_survives():
    """GNU OpenMP cannot start a parallel region in a forked child of a process whose pool runs:
    numba then terminates the child.  The env's kernels fall back to the serial one there (a
    warning for ``parallel=True``), with the same trajectory as the parent's."""
    out = subprocess.run([sys.executable, "-c", FORK_SCRIPT], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    lines = dict(line.split(" ", 1) for line in out.stdout.splitlines())
    assert lines["status"] == "0 same True", out.stdout + out.stderr
    if lines["layer"] == "omp":
        assert lines["child"] == "warned fresh-serial False", out.stdout
    else:  # other layers are fork-safe: nothing to fall back from
        assert lines["child"] == "silent fresh-other True", out.stdout
