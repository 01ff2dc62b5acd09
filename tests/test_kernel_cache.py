"""The compiled-kernel cache: it cannot go stale, lives outside the package, and never breaks the import.

Each test runs fresh interpreters on a copy of the package, so the numba cache is
really written and read back.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

from jam_env import _cache, cli

ROOT = Path(__file__).resolve().parents[1]

#: Runs one cached kernel that inlines the counter RNG from another module (fast.py -> rng.py).
PROBE = """
import json, warnings
warnings.simplefilter("always")
with warnings.catch_warnings(record=True) as caught:
    import numpy as np
    import jam_env
    from jam_env.engine import fast
    from jam_env.engine.medium import medium_record
    from jam_env.engine.rng import counter_uniform_py, seed_key_py
n = 6
R, theta, P = np.zeros(n), np.zeros(n), np.zeros(n)
rcount, fstate, istate = np.zeros(n, np.int64), np.zeros(4), np.zeros(3, np.int64)
springs = fast.Springs(R, theta, P, rcount, fstate, istate, np.arange(1, n + 1), np.uint64(seed_key_py(7)))
# theta_low = 0 and theta_span = 1: the thresholds are the counter generator's uniforms themselves
medium = medium_record(jam_env.DragParams(d=1, H=n, f0=0.5, g0=0.5, g1=1.5, k0=1.0))
fast.fast_init(springs, medium[0])
print(json.dumps({
    "theta": theta.tolist(),
    "twin": [counter_uniform_py(7, i, 0) for i in range(n)],
    "cache_hits": sum(fast.fast_init.stats.cache_hits.values()),
    "cache_dir": str(getattr(jam_env, "_cache", None) and jam_env._cache.CACHE_DIR),
    "warnings": [str(w.message) for w in caught if w.category.__name__ == "CacheWarning"],
}))
"""


def copy_package(dest: Path) -> Path:
    shutil.copytree(ROOT / "jam_env", dest / "jam_env", ignore=shutil.ignore_patterns("__pycache__"))
    return dest


def probe(tree: Path, env: dict[str, str], user: list[str] | None = None) -> dict:
    clean = {k: v for k, v in os.environ.items()
             if not k.startswith(("NUMBA_", "JAM_ENV_", "XDG_")) and k not in ("PYTHONPATH", "HOME", "TMPDIR")}
    run = subprocess.run([*(user or []), sys.executable, "-c", PROBE], capture_output=True, text=True,
                         timeout=300, cwd=tree, env={**clean, "PYTHONPATH": str(tree), **env})
    assert run.returncode == 0, run.stderr
    return json.loads(run.stdout.splitlines()[-1])


def test_changed_helper_module_recompiles_kernels(tmp_path):
    """Editing only ``engine/rng.py`` must change what the (cached) ``fast.py`` kernels compute."""
    tree = copy_package(tmp_path / "tree")
    env = {"JAM_ENV_CACHE_DIR": str(tmp_path / "cache"), "HOME": str(tmp_path)}
    first = probe(tree, env)
    assert first["theta"] == first["twin"] and first["cache_hits"] == 0
    again = probe(tree, env)
    assert again["theta"] == first["theta"] and again["cache_hits"] > 0, "the cache is not used at all"

    rng = tree / "jam_env" / "engine" / "rng.py"
    text = rng.read_text()
    assert "MIX1_INT = 0xBF58476D1CE4E5B9" in text
    rng.write_text(text.replace("MIX1_INT = 0xBF58476D1CE4E5B9", "MIX1_INT = 0xBF58476D1CE4E5BB"))
    changed = probe(tree, env)
    assert changed["twin"] != first["twin"]
    assert changed["theta"] == changed["twin"], "stale kernel: fast.py's cache ignored the edit of rng.py"
    assert probe(tree, env)["cache_hits"] > 0  # the new kernels are cached in turn

    # Nothing is written inside the package (pip uninstall leaves nothing behind), all of it under the root.
    assert not [p for p in (tree / "jam_env").rglob("*") if p.suffix in (".nbi", ".nbc")]
    assert _cache.cache_files(tmp_path / "cache")


def test_other_packages_keep_numbas_own_caching(tmp_path):
    """The locator answers for jam_env's files only: a user's cached function is stored where numba puts it."""
    (tmp_path / "userlib.py").write_text("from numba import njit\n\n@njit(cache=True)\ndef twice(x):\n"
                                         "    return 2 * x\n")
    code = "import jam_env, userlib\nassert userlib.twice(21) == 42\n"
    env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_")}
    env.update(PYTHONPATH=f"{tmp_path}{os.pathsep}{ROOT}", JAM_ENV_CACHE_DIR=str(tmp_path / "jam-cache"))
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, cwd=tmp_path,
                         env=env)
    assert run.returncode == 0, run.stderr
    assert list((tmp_path / "__pycache__").glob("userlib.twice-*.nbi"))
    assert not list((tmp_path / "jam-cache").rglob("userlib*"))


def test_package_dir_is_the_imported_copy():
    """The locator answers for this copy's files only: its directory is the one imported."""
    assert _cache.PACKAGE_DIR == Path(cli.__file__).resolve().parent


def _unprivileged() -> list[str]:
    if not hasattr(os, "geteuid") or os.geteuid() != 0 or not shutil.which("setpriv"):
        pytest.skip("needs root and setpriv to run a probe as an unprivileged user")
    return ["setpriv", "--reuid=65534", "--regid=65534", "--clear-groups"]


@pytest.mark.parametrize("tmp_writable", [False, True], ids=["no-writable-dir", "temp-fallback"])
def test_import_without_writable_cache_location(tmp_writable):
    """Read-only install, non-root user, ``HOME`` not writable: the import works, with one warning.

    With a usable temp dir the kernels are cached there; without one they are compiled uncached.
    """
    user = _unprivileged()
    base = Path(tempfile.mkdtemp(prefix="jam-env-ro-"))
    try:
        base.chmod(0o755)  # readable by the probe's user, writable by root only
        tree = copy_package(base / "site")
        home = base / "home"
        home.mkdir()
        tmp = base / "tmp"
        tmp.mkdir()
        tmp.chmod(0o1777)
        if not tmp_writable:
            # Someone else holds the private temp directory's name: the last fallback is refused too.
            (tmp / "jam_env-cache-65534").mkdir(mode=0o755)
        if subprocess.run([*user, sys.executable, "-c", "pass"], capture_output=True).returncode:
            pytest.skip("the unprivileged user cannot run this interpreter")
        out = probe(tree, {"HOME": str(home), "TMPDIR": str(tmp)}, user)
        assert out["theta"] == out["twin"]
        assert len(out["warnings"]) == 1, out["warnings"]
        assert "JAM_ENV_CACHE_DIR" in out["warnings"][0]
        if tmp_writable:
            assert out["cache_dir"].startswith(str(tmp)) and "using" in out["warnings"][0]
            assert probe(tree, {"HOME": str(home), "TMPDIR": str(tmp)}, user)["cache_hits"] > 0
        else:
            assert out["cache_dir"] == "None" and "compiled again" in out["warnings"][0]
        assert not [p for p in tree.rglob("*") if p.suffix in (".nbi", ".nbc")]
    finally:
        shutil.rmtree(base, ignore_errors=True)


def test_cache_subcommand_shows_and_clears(tmp_path, monkeypatch, capsys):
    root = tmp_path / "cache"
    monkeypatch.setenv("JAM_ENV_CACHE_DIR", str(root))
    monkeypatch.setenv("TMPDIR", str(tmp_path / "nowhere"))
    monkeypatch.setattr(tempfile, "tempdir", None)
    src = root / "0.0.1" / "physics_0123"
    src.mkdir(parents=True)
    for name in ("fast.fast_init-50.py311.nbi", "fast.fast_init-50.py311.1.nbc"):
        (src / name).write_bytes(b"x" * 10)
    keep = root / "notes.txt"
    keep.write_text("not ours")
    assert cli.main(["cache"]) == 0
    assert f"{root}: 2 files" in capsys.readouterr().out
    assert cli.main(["cache", "--clear"]) == 0
    assert f"{root}: deleted 2 files" in capsys.readouterr().out
    assert not (root / "0.0.1").exists() and keep.exists()
