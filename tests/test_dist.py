"""The built wheel: what it contains, and that it runs with the core dependencies alone.

These build the wheel and install it into fresh virtual environments from the
package index, so they need the network and 1-3 minutes each; they run with
``make check-dist`` (CI does), and are skipped otherwise.
"""

from __future__ import annotations

import email
import json
import os
import re
import shlex
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CONSTRAINTS_MIN = ROOT / "tests" / "constraints-min.txt"
CORE = {"numpy", "numba", "gymnasium"}
OPTIONAL = ("scipy", "matplotlib", "powerlaw", "tqdm", "torch", "stable_baselines3", "yaml", "agents")

#: RL-Zoo, at the release the docs' command was tested with; torch's CPU build goes in first, so that
#: RL-Zoo's dependencies pull no CUDA build.
RL_ZOO, TORCH = "rl_zoo3==2.9.2", "torch==2.13.0"

needs_dist = pytest.mark.skipif(not os.environ.get("JAM_ENV_DIST_TESTS"),
                                reason="builds the wheel into fresh venvs (network, 1-3 min): make check-dist")

#: What a plain env user does, in the fresh venv (run from a neutral directory, not the checkout).
SMOKE = """
import importlib.util, json, sys
import gymnasium as gym
import numba, numpy as np
import jam_env

env = gym.make("JamDrag-v0")
obs, info = env.reset(seed=0)
assert env.observation_space.contains(obs)
for _ in range(3):
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
envs = gym.make_vec("JamDrag-v0", num_envs=3)
obs, info = envs.reset(seed=0)
obs, reward, terminated, truncated, info = envs.step(envs.action_space.sample())
assert obs.shape[0] == 3 and reward.shape == (3,)
sync = gym.make_vec("JamDrag-v0", num_envs=2, vectorization_mode="sync",
                    wrappers=[gym.wrappers.RecordEpisodeStatistics])
sync.reset(seed=0)
sync.step(sync.action_space.sample())
# Gymnasium's standard checker, warnings as errors: it makes the env in every advertised render mode.
import warnings
from gymnasium.utils.env_checker import check_env
with warnings.catch_warnings():
    warnings.simplefilter("error")
    check_env(gym.make("JamDrag-v0").unwrapped)
try:
    import jam_env.paper.reproduce
    extra_message = None
except ImportError as err:
    extra_message = str(err)
print(json.dumps({
    "versions": {"numpy": np.__version__, "numba": numba.__version__, "gymnasium": gym.__version__},
    "jam_env": jam_env.__version__, "file": jam_env.__file__,
    "importable": {name: importlib.util.find_spec(name) is not None for name in OPTIONAL_NAMES},
    "extra_message": extra_message, "render_modes": jam_env.JamDragEnv.metadata["render_modes"],
}))
"""


@pytest.fixture(scope="session")
def wheel(tmp_path_factory) -> Path:
    """Build the wheel from a copy of the checkout (nothing is written into the checkout), once for all
    the test processes of a run: under pytest-xdist the workers share the first one's build."""
    from filelock import FileLock  # the dev extra

    shared = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):
        shared = shared.parent  # the run's directory, above each worker's own
    tmp = shared / "jam-env-wheel"
    with FileLock(str(tmp) + ".lock"):
        built = sorted((tmp / "dist").glob("jam_env-*.whl"))
        if built:
            return built[0]
        src = tmp / "src"
        shutil.copytree(ROOT, src, ignore=shutil.ignore_patterns(
            ".git", ".venv", "runs", "build", "dist", "*.egg-info", "__pycache__", ".pytest_cache", ".ruff_cache"))
        out = tmp / "dist"
        subprocess.run([sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", "--wheel-dir", str(out),
                        str(src)], check=True, timeout=300)
        (path,) = out.glob("jam_env-*.whl")
        return path


def clean_env(tmp: Path) -> dict[str, str]:
    """The environment of a process in a fresh venv: nothing of this checkout's or this shell's set-up."""
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "NUMBA_", "JAM_ENV_"))}
    env["JAM_ENV_CACHE_DIR"] = str(tmp / "kernel-cache")
    return env


def fresh_venv(tmp: Path, wheel: Path, *pip_args: str) -> tuple[Path, dict]:
    """A new venv with the wheel and its core dependencies only; returns its python and the smoke result."""
    venv = tmp / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, timeout=300)
    python = venv / "bin" / "python"
    subprocess.run([str(python), "-m", "pip", "install", "--quiet", "--disable-pip-version-check", str(wheel),
                    *pip_args], check=True, timeout=600)
    work = tmp / "work"
    work.mkdir()
    env = clean_env(tmp)
    script = SMOKE.replace("OPTIONAL_NAMES", repr(OPTIONAL))
    run = subprocess.run([str(python), "-c", script], capture_output=True, text=True, timeout=600, cwd=work, env=env)
    assert run.returncode == 0, run.stderr
    return python, json.loads(run.stdout.splitlines()[-1])


@needs_dist
def test_wheel_has_only_the_jam_env_package(wheel):
    names = zipfile.ZipFile(wheel).namelist()
    top = {name.split("/")[0] for name in names}
    dist_info = next(t for t in top if t.endswith(".dist-info"))
    assert top == {"jam_env", dist_info}, top
    assert "jam_env/engine/fast.py" in names and "jam_env/_cache.py" in names
    assert {f"jam_env/hyperparams/{algo}.{ext}" for algo in ("ppo", "a2c", "sac", "td3", "tqc")
            for ext in ("yml", "py")} <= set(names)
    assert not [n for n in names if n.endswith((".nbi", ".nbc", ".pyc"))]
    meta = email.message_from_bytes(zipfile.ZipFile(wheel).read(f"{dist_info}/METADATA"))
    requires = meta.get_all("Requires-Dist")
    core = {r.split(">")[0].split("=")[0].split("<")[0].strip() for r in requires if "extra ==" not in r}
    assert core == CORE, requires
    assert {"paper", "render", "train"} <= set(meta.get_all("Provides-Extra"))
    assert any(r.startswith("gymnasium>=1.1") for r in requires)


@needs_dist
def test_core_install_runs_the_env(wheel, tmp_path):
    """``pip install jam_env`` alone: gym.make, reset, step, make_vec work; nothing optional came along."""
    python, out = fresh_venv(tmp_path, wheel)
    assert "site-packages" in out["file"]
    assert not any(out["importable"].values()), out["importable"]
    assert out["render_modes"] == ["rgb_array", "ansi"]  # and check_env passed in both
    assert out["extra_message"].startswith(
        "jam_env.paper.reproduce needs the 'paper' extra: pip install 'jam_env[paper]'")
    assert list((tmp_path / "kernel-cache").rglob("*.nbi"))
    script = python.with_name("jam-env")  # the installed command names itself, not `python -m jam_env`
    env = clean_env(tmp_path)
    run = subprocess.run([str(script), "--help"], capture_output=True, text=True, timeout=120, cwd=tmp_path, env=env)
    assert run.returncode == 0 and run.stdout.startswith("usage: jam-env "), run.stdout + run.stderr
    run = subprocess.run([str(script), "demo", "--out", str(tmp_path / "demo")], capture_output=True, text=True,
                         timeout=120, cwd=tmp_path, env=env)
    assert run.returncode == 1 and "error: jam-env demo needs the 'paper' extra" in run.stderr, run.stderr
    run = subprocess.run([str(python), "-m", "jam_env", "--help"], capture_output=True, text=True, timeout=120,
                         cwd=tmp_path, env=env)
    assert run.returncode == 0 and run.stdout.startswith("usage: python -m jam_env "), run.stdout + run.stderr
    site = Path(out["file"]).parents[1]
    subprocess.run([str(python), "-m", "pip", "uninstall", "--quiet", "-y", "jam_env"], check=True, timeout=120)
    assert not list(site.glob("jam_env*")), "pip uninstall left files behind"


@needs_dist
def test_declared_minimum_versions_work_together(wheel, tmp_path):
    """The lower bounds of pyproject.toml, pinned by tests/constraints-min.txt, install and run."""
    pins = dict(line.split("==") for line in CONSTRAINTS_MIN.read_text().split("\n")
                if line and not line.startswith("#"))
    assert set(pins) == CORE
    _, out = fresh_venv(tmp_path, wheel, "--constraint", str(CONSTRAINTS_MIN))
    assert out["versions"] == pins
    assert not any(out["importable"].values()), out["importable"]


def test_constraints_match_declared_lower_bounds():
    """tests/constraints-min.txt pins exactly the ``>=`` bounds that pyproject.toml declares."""
    try:
        import tomllib
    except ModuleNotFoundError:  # Python 3.10
        pytest.skip("needs tomllib")
    deps = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    bounds = dict(d.replace(" ", "").split(">=") for d in deps)
    pins = dict(line.split("==") for line in CONSTRAINTS_MIN.read_text().split("\n")
                if line and not line.startswith("#"))
    assert set(bounds) == CORE
    for name, bound in bounds.items():
        assert pins[name].startswith(bound) and pins[name].removeprefix(bound) in ("", ".0"), (name, pins[name])


def check_dist_block() -> list[str]:
    """The lines of docs/usage.md's bash block marked ``<!-- check-dist -->`` (RL-Zoo from a wheel)."""
    text = (ROOT / "docs" / "usage.md").read_text()
    (block,) = re.findall(r"<!-- check-dist -->\n```bash\n(.*?)```", text, re.S)
    return [line for line in block.splitlines() if line.strip()]


def test_the_rl_zoo_command_of_the_docs_is_what_check_dist_runs():
    install, train = check_dist_block()
    assert shlex.split(install) == ["pip", "install", "jam_env", "rl_zoo3"]
    assert shlex.split(train)[:3] == ["python", "-m", "rl_zoo3.train"] and "jam_env.hyperparams.ppo" in train


@needs_dist
def test_rl_zoo_trains_from_the_wheel_with_the_packaged_hyperparameters(wheel, tmp_path):
    """docs/usage.md's two lines in a fresh venv (the wheel for ``jam_env``), for 4096 steps: RL-Zoo trains
    with exactly the ``ppo.yml`` block that the package installs."""
    yaml = pytest.importorskip("yaml")
    install, train = check_dist_block()
    venv = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, timeout=300)
    python = venv / "bin" / "python"
    pip = [str(python), "-m", "pip", "install", "--quiet", "--disable-pip-version-check"]
    subprocess.run([*pip, TORCH], check=True, timeout=1200)
    packages = {"jam_env": str(wheel), "rl_zoo3": RL_ZOO}
    subprocess.run([*pip, *(packages[name] for name in shlex.split(install)[2:])], check=True, timeout=1200)
    work = tmp_path / "work"
    work.mkdir()
    command = [str(python) if word == "python" else word for word in shlex.split(train)]
    run = subprocess.run([*command, "-n", "4096", "--seed", "0", "--num-threads", "1", "--log-folder", "logs"],
                         capture_output=True, text=True, timeout=1200, cwd=work, env=clean_env(tmp_path))
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    assert "Loading hyperparameters from: jam_env.hyperparams.ppo" in run.stdout
    assert re.findall(r"total_timesteps\s*\|\s*(\d+)", run.stdout)[-1] == "4096", run.stdout[-3000:]
    saved = work / "logs" / "ppo" / "JamDrag-v0_1"
    assert (saved / "JamDrag-v0.zip").is_file() and (saved / "JamDrag-v0" / "vecnormalize.pkl").is_file()
    used = yaml.unsafe_load((saved / "JamDrag-v0" / "config.yml").read_text())  # RL-Zoo's own record
    packaged = yaml.safe_load((ROOT / "jam_env" / "hyperparams" / "ppo.yml").read_text())["JamDrag-v0"]
    assert dict(used) == packaged
