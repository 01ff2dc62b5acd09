"""The install text of docs/usage.md, as written: from a clone, and the wheel built there (what it contains,
and that it runs with the core dependencies alone); RL-Zoo from that wheel.

These build the wheel and install into fresh virtual environments from the
package index, so they need the network and 1-3 minutes each; they run with
``make check-dist`` (CI does), and are skipped otherwise.  The commands come
from docs/usage.md's blocks marked ``<!-- check-dist: NAME -->``.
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


def check_dist_block(name: str) -> list[list[str]]:
    """The commands of docs/usage.md's bash block marked ``<!-- check-dist: name -->``, split as a shell
    splits them, comments dropped."""
    text = (ROOT / "docs" / "usage.md").read_text()
    (block,) = re.findall(rf"<!-- check-dist: {name} -->\n```bash\n(.*?)```", text, re.S)
    return [words for words in (shlex.split(line, comments=True) for line in block.splitlines()) if words]


def install_block() -> tuple[list[str], list[str], list[str], list[str]]:
    """docs/usage.md's install: from the clone, with an extra, the wheel's build and its install."""
    from_clone, with_extra, build, install = check_dist_block("install")
    return from_clone, with_extra, build, install


def pip(python: str | Path, words: list[str]) -> list[str]:
    """A documented ``pip ...`` command, run by ``python -m pip`` quietly."""
    assert words[0] == "pip", words
    return [str(python), "-m", "pip", words[1], "--quiet", "--disable-pip-version-check", *words[2:]]


def copy_of_the_clone(dest: Path) -> Path:
    """The checkout's files as a fresh clone has them (no venv, no build output, no caches)."""
    shutil.copytree(ROOT, dest, ignore=shutil.ignore_patterns(
        ".git", ".venv", "runs", "build", "dist", "*.egg-info", "__pycache__", ".pytest_cache", ".ruff_cache"))
    return dest


@pytest.fixture(scope="session")
def wheel(tmp_path_factory) -> Path:
    """Build the wheel as docs/usage.md says, in a copy of the checkout (nothing is written into the checkout),
    once for all the test processes of a run: under pytest-xdist the workers share the first one's build."""
    from filelock import FileLock  # the dev extra

    shared = tmp_path_factory.getbasetemp()
    if os.environ.get("PYTEST_XDIST_WORKER"):
        shared = shared.parent  # the run's directory, above each worker's own
    tmp = shared / "jam-env-wheel"
    _, _, build, install = install_block()
    (pattern,) = [word for word in install[2:] if word.endswith(".whl")]
    with FileLock(str(tmp) + ".lock"):
        src = tmp / "src"
        built = sorted(src.glob(pattern))
        if built:
            return built[0]
        shutil.rmtree(src, ignore_errors=True)
        copy_of_the_clone(src)
        subprocess.run(pip(sys.executable, build), check=True, timeout=300, cwd=src)
        (path,) = src.glob(pattern)
        return path


def wheel_install(wheel: Path, words: list[str]) -> list[str]:
    """A documented install line with the wheel's glob replaced by the wheel built here."""
    return [str(wheel) if word.endswith(".whl") else word for word in words]


def clean_env(tmp: Path) -> dict[str, str]:
    """The environment of a process in a fresh venv: nothing of this checkout's or this shell's set-up."""
    env = {k: v for k, v in os.environ.items() if not k.startswith(("PYTHON", "NUMBA_", "JAM_ENV_"))}
    env["JAM_ENV_CACHE_DIR"] = str(tmp / "kernel-cache")
    return env


def new_venv(tmp: Path) -> Path:
    """A new, empty venv under ``tmp``; returns its python."""
    venv = tmp / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, timeout=300)
    return venv / "bin" / "python"


def smoke(python: Path, tmp: Path) -> dict:
    """The plain env user's script, run from a neutral directory; returns what it reports."""
    work = tmp / "work"
    work.mkdir(exist_ok=True)
    script = SMOKE.replace("OPTIONAL_NAMES", repr(OPTIONAL))
    run = subprocess.run([str(python), "-c", script], capture_output=True, text=True, timeout=600, cwd=work,
                         env=clean_env(tmp))
    assert run.returncode == 0, run.stderr
    return json.loads(run.stdout.splitlines()[-1])


def fresh_venv(tmp: Path, wheel: Path, *pip_args: str) -> tuple[Path, dict]:
    """A new venv with the wheel and its core dependencies only, installed by docs/usage.md's line; returns
    its python and the smoke result."""
    python = new_venv(tmp)
    *_, install = install_block()
    subprocess.run([*pip(python, wheel_install(wheel, install)), *pip_args], check=True, timeout=600)
    return python, smoke(python, tmp)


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
def test_install_from_a_clone_runs_the_env(tmp_path):
    """docs/usage.md's first two lines in a copy of the clone: ``pip install .`` brings the env and the core
    dependencies alone; ``pip install '.[paper]'`` adds what its extra names."""
    from_clone, with_extra, _, _ = install_block()
    clone = copy_of_the_clone(tmp_path / "clone")
    python = new_venv(tmp_path)
    subprocess.run(pip(python, from_clone), check=True, timeout=600, cwd=clone)
    out = smoke(python, tmp_path)
    assert "site-packages" in out["file"] and not any(out["importable"].values()), out
    assert out["extra_message"] is not None
    subprocess.run(pip(python, with_extra), check=True, timeout=900, cwd=clone)
    out = smoke(python, tmp_path)
    assert out["extra_message"] is None, out["extra_message"]  # jam_env.paper.reproduce imports
    assert {name for name, found in out["importable"].items() if found} == {"scipy", "matplotlib", "powerlaw",
                                                                            "tqdm"}, out["importable"]


def test_the_install_text_is_what_check_dist_runs():
    """The docs' install lines are the commands these tests run: from the clone, with an extra, the wheel."""
    from_clone, with_extra, build, install = install_block()
    assert from_clone == ["pip", "install", "."]
    assert with_extra[:2] == ["pip", "install"] and with_extra[2].startswith(".[")
    assert build[:2] == ["pip", "wheel"] and "--no-deps" in build and build[-1] == "."
    assert install[:2] == ["pip", "install"] and [w for w in install[2:] if w.endswith(".whl")]
    (out,) = [build[i + 1] for i, word in enumerate(build) if word == "--wheel-dir"]
    assert all(word.startswith(f"{out}/jam_env-") for word in install[2:] if word.endswith(".whl"))


@needs_dist
def test_core_install_runs_the_env(wheel, tmp_path):
    """The wheel alone (docs/usage.md's last install line): gym.make, reset, step, make_vec work; nothing
    optional came along."""
    python, out = fresh_venv(tmp_path, wheel)
    assert "site-packages" in out["file"]
    assert not any(out["importable"].values()), out["importable"]
    assert out["render_modes"] == ["rgb_array", "ansi"]  # and check_env passed in both
    assert out["extra_message"].startswith(
        "jam_env.paper.reproduce needs the 'paper' extra: pip install '.[paper]' in a clone of jam_env")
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
    bounds = dict(d.replace(" ", "").split(",")[0].split(">=") for d in deps)  # a ceiling may follow (numba)
    pins = dict(line.split("==") for line in CONSTRAINTS_MIN.read_text().split("\n")
                if line and not line.startswith("#"))
    assert set(bounds) == CORE
    for name, bound in bounds.items():
        assert pins[name].startswith(bound) and pins[name].removeprefix(bound) in ("", ".0"), (name, pins[name])


def test_the_rl_zoo_command_of_the_docs_is_what_check_dist_runs():
    install, train, enjoy = check_dist_block("rl-zoo")
    *_, wheel_line = install_block()
    assert install[:3] == wheel_line[:3] and set(install[3:]) == {"rl_zoo3", "requests"}  # enjoy imports requests
    assert train[:3] == ["python", "-m", "rl_zoo3.train"] and "jam_env.hyperparams.ppo" in train
    assert enjoy[:3] == ["python", "-m", "rl_zoo3.enjoy"] and "--no-render" in enjoy


@needs_dist
def test_rl_zoo_trains_from_the_wheel_with_the_packaged_hyperparameters(wheel, tmp_path):
    """docs/usage.md's three lines in a fresh venv (the wheel built here, RL-Zoo at the tested release), for
    4096 steps: RL-Zoo trains with exactly the ``ppo.yml`` block that the package installs, and its ``enjoy``
    plays the trained agent."""
    yaml = pytest.importorskip("yaml")
    install, train, enjoy = check_dist_block("rl-zoo")
    python = new_venv(tmp_path)
    subprocess.run(pip(python, ["pip", "install", TORCH]), check=True, timeout=1200)
    pinned = [RL_ZOO if word == "rl_zoo3" else word for word in wheel_install(wheel, install)]
    subprocess.run(pip(python, pinned), check=True, timeout=1200)
    work = tmp_path / "work"
    work.mkdir()
    command = [str(python) if word == "python" else word for word in train]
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
    command = [str(python) if word == "python" else word for word in enjoy]
    run = subprocess.run([*command, "-n", "200", "--num-threads", "1"], capture_output=True, text=True,
                         timeout=1200, cwd=work, env=clean_env(tmp_path))
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    assert "Loading " in run.stdout and "JamDrag-v0" in run.stdout, run.stdout[-3000:]
