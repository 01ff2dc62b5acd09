"""Ray: a real local cluster on loopback, the benchmark grid on it and in-process, a killed worker, the
reproduce sweep with ``--executor ray``, and bad input.

One head (``ray start --head --node-ip-address 127.0.0.1``, 2 CPUs, no dashboard, free ports) serves the
whole module and is stopped at the end by ending its process group.  Grids are tiny (one PPO rollout,
one held-out episode): they check the machinery, not the learning.

Every Ray process of this module (the head, the drivers, the in-process ``ray.init`` of the local grid)
runs in a sandbox made by :func:`ray_sandbox`: its own ``HOME`` and Ray temp dir, and token
authentication (on by default since Ray 2.61) with a token the sandbox makes.  Nothing depends on,
or is written to, the user's ``~/.ray`` (where a bare ``ray.init()`` would create ``auth_token``) or
``/tmp/ray``.  A cluster that does not start fails the tests that need it.
"""

from __future__ import annotations

import json
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

ray = pytest.importorskip("ray")

from agents.benchmark import BenchmarkDirError, check_out_dir, load_finished, write_json_atomic  # noqa: E402
from agents.zoo import ALGOS, HYPERPARAMS_DIR, HyperparamError, load_hyperparams  # noqa: E402

pytestmark = pytest.mark.xdist_group("ray")

ROOT = Path(__file__).resolve().parents[1]
#: The grids play the fixed scene: they check the machinery, and the hidden-medium task's baselines
#: (a table of constants over its media) would cost more than the rest of the grid.
TASK = "JamDragStroke-v0"
TINY = ["--tasks", TASK, "--eval-episodes", "1", "--tune-episodes", "1", "--oracle-horizon", "1",
        "--timesteps", "1024"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _free_ports(n: int) -> list[int]:
    """``n`` distinct ports free on 127.0.0.1 (all held open while choosing, so none repeats)."""
    socks = [socket.socket() for _ in range(n)]
    try:
        for s in socks:
            s.bind(("127.0.0.1", 0))
        return [s.getsockname()[1] for s in socks]
    finally:
        for s in socks:
            s.close()


#: Token variables the sandbox replaces: a user's own token or mode must not reach the test cluster.
AUTH_VARS = ("RAY_AUTH_MODE", "RAY_AUTH_TOKEN", "RAY_AUTH_TOKEN_PATH", "RAY_ADDRESS")


@pytest.fixture(scope="module", autouse=True)
def ray_sandbox():
    """``HOME``, Ray temp dir and auth token of this module's Ray processes, in this process's environment.

    Ray 2.61 turns token authentication on by default; ``ray start`` then refuses to run without a token,
    and a bare ``ray.init()`` writes one into ``~/.ray/auth_token``.  Here the sandbox writes its own
    token (as ``ray get-auth-token --generate`` would) under its own ``HOME`` and points every process at
    it; the in-process and subprocess drivers inherit the environment.  Removed afterwards, environment
    restored.
    """
    base = Path(tempfile.mkdtemp(prefix="rayt"))  # short: Ray's socket paths live under it
    home = base / "home"
    token = home / ".ray" / "auth_token"
    token.parent.mkdir(parents=True)
    token.write_text(secrets.token_hex(32))
    token.chmod(0o600)
    (base / "tmp").mkdir()
    saved = {k: os.environ.get(k) for k in ("HOME", "RAY_TMPDIR", *AUTH_VARS)}
    for key in AUTH_VARS:
        os.environ.pop(key, None)
    os.environ.update(HOME=str(home), RAY_TMPDIR=str(base / "tmp"), RAY_AUTH_MODE="token",
                      RAY_AUTH_TOKEN_PATH=str(token))
    try:
        yield base
    finally:
        for key, value in saved.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value
        shutil.rmtree(base, ignore_errors=True)


def _env() -> dict[str, str]:
    """This checkout first on the path of every process (the drivers and the cluster's workers), in the sandbox."""
    assert os.environ.get("RAY_AUTH_TOKEN_PATH"), "outside the Ray sandbox"
    return {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]).rstrip(":"),
            "RAY_USAGE_STATS_ENABLED": "0"}


def _ray_cli() -> str:
    exe = Path(sys.executable).with_name("ray")
    return str(exe) if exe.exists() else "ray"


@pytest.fixture(scope="module")
def cluster(ray_sandbox):
    """A head node on 127.0.0.1 with 2 CPUs; yields its ``HOST:PORT``; its processes are ended afterwards.

    Its fixed ports (GCS, Ray client server, dashboard agent) are free ones of this moment, so another
    Ray on the machine does not get in the way; the others Ray picks itself.  If it does not come up,
    the tests that use it fail (with the end of its log), they are not skipped.
    """
    port, client_port, agent_port = _free_ports(3)
    temp = tempfile.mkdtemp(prefix="head", dir=ray_sandbox)
    cmd = [_ray_cli(), "start", "--head", "--node-ip-address", "127.0.0.1", "--port", str(port), "--num-cpus", "2",
           "--include-dashboard", "false", "--disable-usage-stats", "--temp-dir", temp,
           "--ray-client-server-port", str(client_port), "--dashboard-agent-listen-port", str(agent_port),
           "--block"]
    log = open(Path(temp) / "ray-start.log", "w")
    proc = subprocess.Popen(cmd, env=_env(), stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    address = f"127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 60
        while True:
            try:
                with socket.create_connection(("127.0.0.1", port), timeout=1):
                    break
            except OSError:
                if proc.poll() is not None or time.monotonic() > deadline:
                    text = (Path(temp) / "ray-start.log").read_text()[-2000:]
                    pytest.fail("ray start failed: " + text, pytrace=False)
                time.sleep(0.5)
        yield address
    finally:
        # `ray stop --force` would end every Ray of this machine; end only this head's process group.
        for sig in (signal.SIGTERM, signal.SIGKILL):
            try:
                os.killpg(proc.pid, sig)
            except ProcessLookupError:
                break
            try:
                proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                continue
            time.sleep(1)
        log.close()
        shutil.rmtree(temp, ignore_errors=True)


def _bench(*args: str, timeout: float = 240) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "agents.benchmark", *args], cwd=ROOT, env=_env(),
                          capture_output=True, text=True, timeout=timeout)


def _results(out: Path) -> dict[str, float]:
    return {str(p.relative_to(out)): p.stat().st_mtime_ns for p in sorted(out.glob("runs/*/*/*/result.json"))}


def _attempts(out: Path) -> dict[str, int]:
    return {str(p.parent.relative_to(out)): len(p.read_text().splitlines())
            for p in sorted(out.glob("runs/*/*/*/attempts.jsonl"))}


def _check_doc(out: Path, algos: list[str], seeds: int) -> dict:
    doc = json.loads((out / "benchmark.json").read_text())
    rows = doc["table"][TASK]
    for algo in algos:
        row = rows[algo.upper()]
        assert row["runs"] == seeds and not row["failed"], row
        assert row["iqm"]["low"] <= row["iqm"]["point"] <= row["iqm"]["high"]
        assert row["steps_per_second"] > 0 and row["train_seconds"] > 0
    for name in ("best constant", "threshold rule", "random", "oracle"):
        assert "iqm" in rows[name] and "mean" in rows[name]
    md = (out / "benchmark.md").read_text()
    assert "| PPO |" in md and "| oracle |" in md
    for png in ("performance_profile.png", "learning_curves.png"):
        assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    return doc


# ----------------------------------------------------------------- the cluster
def test_benchmark_grid_on_cluster(cluster, tmp_path):
    out = tmp_path / "bench"
    run = _bench("--out", str(out), "--address", cluster, "--algos", "ppo,a2c", "--seeds", "2", *TINY)
    assert run.returncode == 0, run.stderr[-3000:]
    _check_doc(out, ["ppo", "a2c"], 2)
    assert set(_attempts(out).values()) == {1}


def test_killed_worker_and_failed_run_then_restart_repeats_nothing(cluster, tmp_path):
    """SIGKILL one worker mid-grid (Ray retries that run) while another cell fails (listed with its
    error); a restart with good hyperparameters runs only the failed cell."""
    bad = tmp_path / "hp"
    bad.mkdir()
    (bad / "ppo.yml").write_text((HYPERPARAMS_DIR / "ppo.yml").read_text())
    (bad / "a2c.yml").write_text((HYPERPARAMS_DIR / "a2c.yml").read_text().replace("'MlpPolicy'", "'CnnPolicy'"))
    out = tmp_path / "bench"
    args = ["--out", str(out), "--address", cluster, "--algos", "ppo,a2c", "--seeds", "2", *TINY[:-1], "8192"]
    proc = subprocess.Popen([sys.executable, "-m", "agents.benchmark", *args, "--hyperparams-dir", str(bad)],
                            cwd=ROOT, env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        victim = None
        deadline = time.monotonic() + 120
        while victim is None and time.monotonic() < deadline and proc.poll() is None:
            for marker in out.glob(f"runs/ppo/{TASK}/seed*/attempts.jsonl"):
                lines = marker.read_text().splitlines()
                if lines and not (marker.parent / "result.json").exists():
                    victim = marker.parent, json.loads(lines[-1])["pid"]
                    break
            time.sleep(0.05)
        assert victim is not None, "no run was seen in progress"
        os.kill(victim[1], signal.SIGKILL)  # a Ray worker of this test's cluster, by its id
        stdout, stderr = proc.communicate(timeout=240)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 1, stderr[-3000:]  # a failed run makes the exit status 1
    doc = json.loads((out / "benchmark.json").read_text())
    assert {(f["algo"], f["seed"]) for f in doc["failed"]} == {("a2c", 0), ("a2c", 1)}
    assert all("CnnPolicy" in f["error"] or "image" in f["error"].lower() for f in doc["failed"])
    assert "| A2C | 0 |" in (out / "benchmark.md").read_text()
    assert (out / f"runs/a2c/{TASK}/seed0/error.json").is_file()
    killed = str(victim[0].relative_to(out))
    attempts = {k: n for k, n in _attempts(out).items() if "/ppo/" in k}
    assert attempts[killed] == 2, attempts  # retried once after the kill
    assert all(n == 1 for k, n in attempts.items() if k != killed) and len(attempts) == 2, attempts
    before = _results(out)
    assert len(before) == 2
    run = _bench(*args)
    assert run.returncode == 0, run.stderr[-3000:]
    assert "2/4 runs and 1/1 baseline sets already finished; submitting 2" in run.stderr
    after = _results(out)
    assert {k: after[k] for k in before} == before and len(after) == 4
    assert {k: n for k, n in _attempts(out).items() if "/ppo/" in k} == attempts
    assert not (out / f"runs/a2c/{TASK}/seed0/error.json").exists()
    _check_doc(out, ["ppo", "a2c"], 2)


def test_reproduce_with_ray_executor_equals_serial(cluster, tmp_path):
    from jam_env.paper.analysis.executors import SerialExecutor
    from jam_env.paper.reproduce import reproduce

    ray_out, serial_out = tmp_path / "ray", tmp_path / "serial"
    run = subprocess.run([sys.executable, "-m", "jam_env", "reproduce", "--quick", "--no-figures", "--executor", "ray",
                          "--address", cluster, "--out", str(ray_out)], cwd=ROOT, env=_env(), capture_output=True,
                         text=True, timeout=240)
    assert run.returncode in (0, 3), run.stderr[-3000:]  # 3: the run finished and a claim failed (not a known one)
    claims = json.loads((ray_out / "results.json").read_text())["claims"]
    assert run.returncode == (0 if all(c["pass"] or c["known"] for c in claims) else 3), run.stderr[-3000:]
    reproduce(serial_out, quick=True, executor=SerialExecutor(progress=False), figures=False)
    docs = [json.loads((d / "results.json").read_text()) for d in (ray_out, serial_out)]
    for doc in docs:
        del doc["elapsed_seconds"], doc["simulation_seconds"]
    assert docs[0] == docs[1]


# ------------------------------------------------------------ in-process Ray
def test_local_ray_grid(tmp_path):
    """The same grid on the script's own local Ray (no --address)."""
    out = tmp_path / "bench"
    run = _bench("--out", str(out), "--num-cpus", "2", "--algos", "ppo,a2c", "--seeds", "2", *TINY)
    assert run.returncode == 0, run.stderr[-3000:]
    _check_doc(out, ["ppo", "a2c"], 2)


# ------------------------------------------------------------------ bad input
def test_unreachable_address_fails_within_seconds(tmp_path):
    closed = _free_port()
    t0 = time.monotonic()
    run = _bench("--out", str(tmp_path / "a"), "--address", f"127.0.0.1:{closed}", timeout=60)
    assert run.returncode == 2 and f"no Ray cluster answers at 127.0.0.1:{closed}" in run.stderr
    with socket.socket() as silent:  # accepts TCP, speaks no gRPC
        silent.bind(("127.0.0.1", 0))
        silent.listen(8)
        run = _bench("--out", str(tmp_path / "b"), "--address", f"127.0.0.1:{silent.getsockname()[1]}", timeout=60)
    assert run.returncode == 2 and "does not answer as a Ray cluster" in run.stderr
    assert time.monotonic() - t0 < 45
    run = _bench("--out", str(tmp_path / "c"), "--address", "nowhere")
    assert run.returncode == 2 and "is not HOST:PORT" in run.stderr


@pytest.mark.parametrize(("args", "message"), [
    (["--algos", "ppo,dqn"], "unknown algorithm dqn"),
    (["--tasks", "CartPole-v1"], "unknown task CartPole-v1"),
    (["--timesteps", "0"], "the budget must be at least 1 step"),
    (["--timesteps", "sac=0", "--algos", "sac"], "the budget must be at least 1 step"),
    (["--timesteps", "td3=10", "--algos", "sac"], "'td3' is not one of --algos"),
    (["--seeds", "0"], "--seeds must be at least 1"),
])
def test_bad_arguments_are_named(tmp_path, args, message):
    run = _bench("--out", str(tmp_path / "o"), *args, timeout=60)
    assert run.returncode == 2 and message in run.stderr, run.stderr[-2000:]
    assert not (tmp_path / "o").exists()


def test_every_shipped_hyperparameter_file_validates():
    import jam_env

    for algo in ("ppo", "a2c", "sac", "td3", "tqc"):
        for task in jam_env.TASK_IDS:
            hp = load_hyperparams(algo, task)
            assert hp["n_timesteps"] >= 1 and hp["policy"] == "MlpPolicy"
    assert set(ALGOS) >= {"ppo", "a2c", "sac", "td3"}


@pytest.mark.parametrize(("line", "message"), [
    ("  learning_rat: 0.001", "env id 'JamDrag-v0': unknown key 'learning_rat' for SAC"),
    ("  batch_size: 'large'", "env id 'JamDrag-v0': key 'batch_size' must be int; got str 'large'"),
    ("  gamma: true", "key 'gamma' must be int or float; got bool True"),
    ("  n_envs: 0", "key 'n_envs' must be at least 1"),
    ("  env_kwargs: {decision_tme: 2}", "key 'env_kwargs'"),
])
def test_bad_hyperparameters_name_file_env_id_and_key(tmp_path, line, message):
    text = (HYPERPARAMS_DIR / "sac.yml").read_text().replace("  env_kwargs: {}\n", "  env_kwargs: {}\n" + line + "\n"
                                                              if "env_kwargs" not in line else line + "\n")
    (tmp_path / "sac.yml").write_text(text)
    with pytest.raises(HyperparamError) as err:
        load_hyperparams("sac", "JamDrag-v0", tmp_path)
    assert str(tmp_path / "sac.yml") in str(err.value) and message in str(err.value)


def test_corrupt_or_foreign_results_are_refused(tmp_path):
    settings = {"kind": "jam_env benchmark", "eval_episodes": 1}
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("mine")
    with pytest.raises(BenchmarkDirError, match="not a benchmark directory"):
        check_out_dir(foreign, settings)
    (foreign / "settings.json").write_text("{broken")
    with pytest.raises(BenchmarkDirError, match="not readable JSON"):
        check_out_dir(foreign, settings)
    good = tmp_path / "good"
    check_out_dir(good, settings)
    with pytest.raises(BenchmarkDirError, match="eval_episodes differ"):
        check_out_dir(good, {**settings, "eval_episodes": 2})
    result = good / "result.json"
    result.write_text('{"config": {"seed": 0')
    with pytest.raises(BenchmarkDirError, match="is corrupt"):
        load_finished(result, {"seed": 0})
    write_json_atomic(result, {"config": {"seed": 0, "timesteps": 5}})
    with pytest.raises(BenchmarkDirError, match="timesteps differ"):
        load_finished(result, {"seed": 0, "timesteps": 6})
    assert load_finished(result, {"seed": 0, "timesteps": 5})["config"]["timesteps"] == 5
    assert (foreign / "notes.txt").read_text() == "mine"


# ---------------------------------------------------------------------- RLlib
def test_rllib_trains_on_the_cluster_and_its_checkpoint_loads(cluster, tmp_path):
    out = tmp_path / "rllib"
    run = subprocess.run([sys.executable, "-m", "agents.train_rllib", "--out", str(out), "--address", cluster,
                          "--iterations", "2", "--env-runners", "2", "--envs-per-runner", "1", "--batch", "400",
                          "--minibatch", "200", "--epochs", "1"], cwd=ROOT, env=_env(), capture_output=True,
                         text=True, timeout=240)
    assert run.returncode == 0, run.stderr[-3000:]
    doc = json.loads((out / "rllib.json").read_text())
    # A warm-up iteration, then the two timed ones, each followed by a sampling round of one batch.
    assert [it["env_steps"] for it in doc["iterations"]] == [400, 400, 400]
    assert doc["sampling"]["env_steps"] >= 2 * 400 and doc["sampling_steps_per_second"] > 0
    assert doc["ratio_sampling"] > 0 and doc["ratio_training"] > 0 and "ratio" in run.stdout
    # The default set-up steps the native vector env: one compiled call per batch of envs.
    assert doc["vectorize"] == "vector_entry_point" and doc["env_classes"] == ["JamDragVectorEnv"] * 2
    assert [s["setup"] for s in doc["setups"]] == ["vector_entry_point"]
    assert "(JamDragVectorEnv) | 2 env runners x 1 |" in run.stdout
    from agents.train_rllib import greedy_return, load_policy

    module = load_policy(doc["checkpoint"])
    assert sum(p.numel() for p in module.parameters()) > 0
    assert greedy_return(doc["checkpoint"], steps=5) == pytest.approx(doc["greedy_return_200"], abs=1e9)


def test_rllib_env_runner_steps_the_native_vector_env_in_one_call_per_batch(monkeypatch):
    """``gym_env_vectorize_mode="vector_entry_point"``: RLlib's env runner holds a ``JamDragVectorEnv`` and
    steps all of its envs with one call (no single env is stepped), with the set-up's env options."""
    from ray.rllib.env.single_agent_env_runner import SingleAgentEnvRunner

    from agents.train_rllib import build_config
    from jam_env import JamDragEnv, JamDragVectorEnv

    runner = SingleAgentEnvRunner(config=build_config(0, 4, 64, 32, 1, 0, "vector_entry_point"))
    venv = runner.env.unwrapped
    assert type(venv) is JamDragVectorEnv and venv.num_envs == 4
    assert venv.info_keys == ("force", "mean_force") and venv.parallel is False and venv.max_episode_steps == 1000
    calls = {"vector": 0, "single": 0}
    vector_step = venv.step

    def counted(actions):
        calls["vector"] += 1
        return vector_step(actions)

    def single_step(self, action):
        calls["single"] += 1
        raise AssertionError("a single env was stepped")

    monkeypatch.setattr(venv, "step", counted)
    monkeypatch.setattr(JamDragEnv, "step", single_step)
    episodes = runner.sample(num_timesteps=40)
    finished = sum(episode.is_done for episode in episodes)
    assert sum(len(episode) for episode in episodes) >= 40
    assert 10 <= calls["vector"] <= 10 + finished and calls["single"] == 0  # a finished env resets in a step
    runner.stop()
    sync = SingleAgentEnvRunner(config=build_config(0, 2, 64, 32, 1, 0, "sync"))
    assert [type(env.unwrapped).__name__ for env in sync.env.unwrapped.envs] == ["JamDragEnv"] * 2
    assert sync.env.unwrapped.envs[0].unwrapped.info_keys == ("force", "mean_force")
    sync.stop()
