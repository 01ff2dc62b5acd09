"""The compiled-kernel cache: it cannot go stale, lives outside the package, and never breaks the import.

Each test runs fresh interpreters on a copy of the package, so the numba cache is
really written and read back.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import stat
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest

from jam_env import _cache, cli

ROOT = Path(__file__).resolve().parents[1]

#: Runs one cached kernel that inlines the counter RNG from another module (fast.py -> rng.py).
PROBE = """
import json, warnings
warnings.simplefilter("always")
with warnings.catch_warnings(record=True) as caught:  # at import and while the kernel compiles or loads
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


def probe_env(tree: Path, env: dict[str, str]) -> dict[str, str]:
    clean = {k: v for k, v in os.environ.items()
             if not k.startswith(("NUMBA_", "JAM_ENV_", "XDG_")) and k not in ("PYTHONPATH", "HOME", "TMPDIR")}
    return {**clean, "PYTHONPATH": str(tree), **env}


def probe_run(tree: Path, env: dict[str, str], user: list[str] | None = None, **kwargs) -> tuple[dict, str]:
    """The probe's JSON and its stderr."""
    run = subprocess.run([*(user or []), sys.executable, "-c", PROBE], capture_output=True, text=True,
                         timeout=300, cwd=tree, env=probe_env(tree, env), **kwargs)
    assert run.returncode == 0, run.stderr
    return json.loads(run.stdout.splitlines()[-1]), run.stderr


def probe(tree: Path, env: dict[str, str], user: list[str] | None = None) -> dict:
    return probe_run(tree, env, user)[0]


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
    """The command prefix that runs a probe as user 65534, or a skip where that cannot work."""
    if not hasattr(os, "geteuid") or os.geteuid() != 0 or not shutil.which("setpriv"):
        pytest.skip("needs root and setpriv to run a probe as an unprivileged user")
    user = ["setpriv", "--reuid=65534", "--regid=65534", "--clear-groups"]
    # The interpreter may start for that user while its packages stay unreadable (a checkout or venv under
    # a private directory, e.g. one made by mktemp -d): then the probe could not import numpy at all.
    check = subprocess.run([*user, sys.executable, "-c", "import numpy, numba, gymnasium"], capture_output=True,
                           text=True, cwd="/", env={"PATH": os.environ.get("PATH", "")})
    if check.returncode:
        import numpy

        closed = closed_directory(Path(numpy.__file__))
        cause = (f"{closed} is not searchable by other users (mode {closed.stat().st_mode & 0o777:o}, e.g. a "
                 f"directory made by mktemp -d); 'chmod o+rx {closed}' lets these tests run" if closed else
                 f"its import failed: {' '.join(check.stderr.strip().splitlines()[-1:])}")
        pytest.skip(f"the unprivileged user 65534 cannot import this interpreter's packages: {cause}")
    return user


def closed_directory(path: Path) -> Path | None:
    """The outermost directory above ``path`` that other users cannot enter (no ``o+x``), or None."""
    for parent in reversed(path.resolve().parents):
        if not parent.stat().st_mode & stat.S_IXOTH:
            return parent
    return None


def test_the_skip_reason_names_the_directory_that_blocks_the_unprivileged_user(tmp_path):
    """Where the probes as user 65534 skip (a checkout or venv under a private directory), the reason
    names the directory and how to open it, not only the import error the probe met."""
    private = tmp_path / "private"
    (private / "venv" / "lib").mkdir(parents=True)
    target = private / "venv" / "lib" / "numpy.py"
    target.write_text("")
    os.chmod(tmp_path, 0o755)
    os.chmod(private, 0o700)
    above = next((p for p in reversed(tmp_path.resolve().parents) if not p.stat().st_mode & stat.S_IXOTH), None)
    assert closed_directory(target) == (above or private)
    os.chmod(private, 0o755)
    assert closed_directory(target) == above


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


def test_import_with_numbas_jit_disabled_is_refused_by_name():
    """numba's pure-Python mode cannot run the kernels: the import says so instead of failing inside them."""
    env = {**os.environ, "NUMBA_DISABLE_JIT": "1"}
    done = subprocess.run([sys.executable, "-c", "import jam_env"], cwd=ROOT, env=env, capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 1
    last = done.stderr.strip().splitlines()[-1]
    assert last.startswith("ImportError: jam_env needs numba's compiler") and "NUMBA_DISABLE_JIT" in last, done.stderr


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


# ------------------------------------------------------------------ first use, damage, cut writes
NOTICE = "jam_env: compiling numba kernels"


def notices(stderr: str) -> int:
    return sum(line.startswith(NOTICE) for line in stderr.splitlines())


def test_first_compile_notice_with_an_empty_cache_only(tmp_path):
    """One line on stderr when a kernel compiles (what, how long, where); nothing when the cache is warm."""
    env = {"JAM_ENV_CACHE_DIR": str(tmp_path / "cache"), "HOME": str(tmp_path)}
    cold, err = probe_run(ROOT, env)
    assert cold["cache_hits"] == 0 and notices(err) == 1, err
    line = next(x for x in err.splitlines() if x.startswith(NOTICE))
    assert str(tmp_path / "cache") in line and " s" in line and "cache --warm" in line
    warm, err = probe_run(ROOT, env)
    assert warm["cache_hits"] > 0 and warm["theta"] == cold["theta"]
    assert notices(err) == 0 and not err.strip(), err


@pytest.fixture(scope="module")
def filled(tmp_path_factory):
    """A copy of the package and a cache the probe filled: ``(tree, cache, first result)``."""
    base = tmp_path_factory.mktemp("filled")
    tree = copy_package(base / "tree")
    cache = base / "cache"
    first = probe(tree, {"JAM_ENV_CACHE_DIR": str(cache), "HOME": str(base)})
    assert first["theta"] == first["twin"] and _cache.cache_files(cache)
    return tree, cache, first


def _damage(cache: Path, kind: str) -> int:
    """Damage every index (``nbi``) or data file (``nbc``) of ``cache`` as ``kind`` says; returns how many."""
    suffix = "." + kind.split("-")[1]
    files = [p for p in _cache.cache_files(cache) if p.suffix == suffix]
    rng = np.random.default_rng(7)
    for path in files:
        if kind.startswith("truncated"):
            os.truncate(path, 10)
        elif kind.startswith("random"):
            path.write_bytes(rng.bytes(path.stat().st_size))
        else:
            path.unlink()
    return len(files)


@pytest.mark.parametrize("kind", ["truncated-nbc", "random-nbc", "truncated-nbi", "random-nbi", "missing-nbi"])
def test_damaged_cache_is_discarded_and_recompiled_bit_for_bit(filled, tmp_path, kind):
    """Each way of damage: the next process recompiles (one warning; none for a mere missing index) and
    computes the same bits; the process after it loads the new entries again."""
    tree, pristine, first = filled
    cache = tmp_path / "cache"
    shutil.copytree(pristine, cache)
    assert _damage(cache, kind) > 0
    env = {"JAM_ENV_CACHE_DIR": str(cache), "HOME": str(tmp_path)}
    out, err = probe_run(tree, env)
    assert out["theta"] == first["theta"] and out["cache_hits"] == 0, err
    assert len(out["warnings"]) == (0 if kind == "missing-nbi" else 1), out["warnings"]
    if kind != "missing-nbi":
        assert "discarded a damaged" in out["warnings"][0] and "Error" in out["warnings"][0]
    assert notices(err) == 1 and "Traceback" not in err
    again = probe(tree, env)
    assert again["theta"] == first["theta"] and again["cache_hits"] > 0 and not again["warnings"]


#: The probe calling a second kernel of ``fast.py`` too, so that the cache holds two kernels' data files.
TWO_KERNELS = PROBE.replace(
    "    fast.fast_init(springs, medium[0])\n",
    "    fast.fast_init(springs, medium[0])\n"
    "    exact = fast.fast_force_exact(theta, np.arange(1, n + 1), 0.75, 1.0, 0.5)\n",
).replace('"theta": theta.tolist(),', '"theta": theta.tolist(), "exact": exact,')


def test_a_data_file_of_another_kernel_is_discarded_and_recompiled(tmp_path):
    """Two kernels' ``.nbc`` files swapped (each index then names the other kernel's code): numba linked
    whatever the file held, and every later process failed at the kernel's first call.  Each entry is
    checked against its kernel: the next process discards them with one warning and computes the right
    bits; the process after it loads the new entries."""
    env = {"JAM_ENV_CACHE_DIR": str(tmp_path / "cache"), "HOME": str(tmp_path)}
    run = subprocess.run([sys.executable, "-c", TWO_KERNELS], capture_output=True, text=True, timeout=300,
                         cwd=ROOT, env=probe_env(ROOT, env))
    assert run.returncode == 0, run.stderr
    first = json.loads(run.stdout.splitlines()[-1])
    data = {name: [p for p in _cache.cache_files(tmp_path / "cache") if p.suffix == ".nbc" and f".{name}-" in p.name]
            for name in ("fast_init", "fast_force_exact")}
    assert all(len(files) == 1 for files in data.values()), data
    (a,), (b,) = data.values()
    a_bytes, b_bytes = a.read_bytes(), b.read_bytes()
    a.write_bytes(b_bytes)
    b.write_bytes(a_bytes)
    run = subprocess.run([sys.executable, "-c", TWO_KERNELS], capture_output=True, text=True, timeout=300,
                         cwd=ROOT, env=probe_env(ROOT, env))
    assert run.returncode == 0 and "Traceback" not in run.stderr, run.stderr
    out = json.loads(run.stdout.splitlines()[-1])
    assert (out["theta"], out["exact"]) == (first["theta"], first["exact"]) and out["cache_hits"] == 0
    assert len(out["warnings"]) == 1 and "discarded a damaged" in out["warnings"][0], out["warnings"]
    assert "ForeignEntry" in out["warnings"][0] and "not jam_env.engine.fast." in out["warnings"][0]
    run = subprocess.run([sys.executable, "-c", TWO_KERNELS], capture_output=True, text=True, timeout=300,
                         cwd=ROOT, env=probe_env(ROOT, env))
    again = json.loads(run.stdout.splitlines()[-1])
    assert (again["theta"], again["exact"]) == (first["theta"], first["exact"])
    assert again["cache_hits"] > 0 and not again["warnings"]


#: Put before the probe: the process ends (``os._exit``, as if killed) when numba is about to move its first
#: data file into place, after it wrote the entry's index.
KILLED_BEFORE_DATA = """
import os
_replace = os.replace
def _killed(src, dst, *args, **kwargs):
    if str(dst).endswith(".nbc"):
        os._exit(9)
    return _replace(src, dst, *args, **kwargs)
os.replace = _killed
"""


def _full_disk_at(nbytes: int):
    """A file-size limit: writes past ``nbytes`` fail with EFBIG, as on a full disk (Python ignores SIGXFSZ)."""
    def limit():
        import resource

        resource.setrlimit(resource.RLIMIT_FSIZE, (nbytes, nbytes))
    return limit


@pytest.mark.skipif(sys.platform != "linux", reason="RLIMIT_FSIZE as on Linux")
@pytest.mark.parametrize("how", ["killed", "disk-full"])
def test_a_cache_write_cut_short_poisons_nothing(filled, tmp_path, how):
    """A cache write cut short after the entry's small index: ``killed`` (the process ends before its data file
    is in place) or ``disk-full`` (a file-size limit makes the data write fail; the process goes on).  The
    sources were edited since the cache was filled, so an index written just before the cut would point at
    the old sources' data file of the same name: the next process must compute the edited sources' bits,
    and cache them."""
    first = filled[2]
    tree = copy_package(tmp_path / "tree")
    cache = tmp_path / "cache"
    env = {"JAM_ENV_CACHE_DIR": str(cache), "HOME": str(tmp_path), "PYTHONDONTWRITEBYTECODE": "1"}
    probe(tree, env)  # fills the cache for these sources
    rng = tree / "jam_env" / "engine" / "rng.py"
    rng.write_text(rng.read_text().replace("MIX1_INT = 0xBF58476D1CE4E5B9", "MIX1_INT = 0xBF58476D1CE4E5BB"))
    if how == "killed":
        cut = subprocess.run([sys.executable, "-c", KILLED_BEFORE_DATA + PROBE], capture_output=True, text=True,
                             timeout=300, cwd=tree, env=probe_env(tree, env))
        assert cut.returncode == 9 and not cut.stdout, cut.stderr[-2000:]
        files = _cache.cache_files(cache)
        assert any(p.suffix == ".nbi" for p in files)  # written before the cut
        assert any(".nbc.tmp." in p.name for p in files)  # the data file that never reached its place
    else:
        cut = subprocess.run([sys.executable, "-c", PROBE], capture_output=True, text=True, timeout=300, cwd=tree,
                             env=probe_env(tree, env), preexec_fn=_full_disk_at(8192))
        assert cut.returncode == 0, cut.stderr[-2000:]
        out = json.loads(cut.stdout.splitlines()[-1])
        assert out["theta"] == out["twin"] != first["twin"]
        assert len(out["warnings"]) == 1 and "could not save" in out["warnings"][0], out["warnings"]
    after, err = probe_run(tree, env)
    assert after["theta"] == after["twin"] != first["twin"], "a kernel of the old sources ran"
    assert not after["warnings"] and after["cache_hits"] == 0, err
    last = probe(tree, env)
    assert last["theta"] == after["theta"] and last["cache_hits"] > 0
    assert _cache.clear(cache) > 0 and not [p for p in cache.rglob("*") if p.is_file()]  # leftovers too


@pytest.mark.parametrize("blocked", ["a-file", "not-writable"])
def test_unwritable_source_subdirectory_falls_back_with_one_warning(tmp_path, blocked):
    """The cache root can be written but one source directory's sub-directory cannot: the import works,
    those kernels compile uncached (one warning), the others are still cached."""
    user = _unprivileged() if blocked == "not-writable" else None
    base = Path(tempfile.mkdtemp(prefix="jam-env-sub-")) if user else tmp_path
    try:
        base.chmod(0o755)
        tree = copy_package(base / "tree")
        cache = base / "cache"
        env = {"JAM_ENV_CACHE_DIR": str(cache), "HOME": str(base)}
        if user:
            cache.mkdir()
            os.chown(cache, 65534, 65534)
        probe(tree, env, user)
        engine = list(cache.glob("*/engine_*"))  # the probe's kernels live in jam_env/engine
        assert len(engine) == 1, engine
        sub = engine[0]
        shutil.rmtree(sub)
        if blocked == "a-file":
            sub.write_text("not a directory")
        else:
            sub.mkdir(mode=0o755)  # owned by root: the probe's user cannot write there
        out, err = probe_run(tree, env, user)
        assert out["theta"] == out["twin"] and out["cache_hits"] == 0
        assert len(out["warnings"]) == 1 and str(sub) in out["warnings"][0], out["warnings"]
        assert "PermissionError" not in err and "Traceback" not in err
        assert probe(tree, env, user)["cache_hits"] == 0  # still uncached, and still one warning only
    finally:
        if user:
            shutil.rmtree(base, ignore_errors=True)


def test_two_concurrent_cold_compiles_into_one_cache_agree(tmp_path):
    tree = copy_package(tmp_path / "tree")
    env = {"JAM_ENV_CACHE_DIR": str(tmp_path / "cache"), "HOME": str(tmp_path)}
    procs = [subprocess.Popen([sys.executable, "-c", PROBE], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True, cwd=tree, env=probe_env(tree, env)) for _ in range(2)]
    outs = []
    for proc in procs:
        stdout, stderr = proc.communicate(timeout=300)
        assert proc.returncode == 0, stderr
        outs.append(json.loads(stdout.splitlines()[-1]))
    assert outs[0]["theta"] == outs[1]["theta"] == outs[0]["twin"]
    assert not outs[0]["warnings"] and not outs[1]["warnings"]
    third = probe(tree, env)
    assert third["theta"] == outs[0]["theta"] and third["cache_hits"] > 0 and not third["warnings"]


LATER_KERNEL = """
import sys, warnings
warnings.filterwarnings("error", message="jam_env")  # any cache warning fails the run
import jam_env
from jam_env.engine import fast
print(PROBE_DONE, flush=True)
sys.stdin.readline()            # the test clears the cache here
run = jam_env.simulate(jam_env.DragParams.paper(H=20), 2000)
print(repr(float(run.force.sum())), sum(fast.fast_run.stats.cache_misses.values()))
"""


def test_cache_cleared_under_a_running_process(tmp_path):
    """Clearing the cache while a process runs: its next compiles save into the re-made directory."""
    tree = copy_package(tmp_path / "tree")
    cache = tmp_path / "cache"
    env = probe_env(tree, {"JAM_ENV_CACHE_DIR": str(cache), "HOME": str(tmp_path)})
    probe(tree, {"JAM_ENV_CACHE_DIR": str(cache), "HOME": str(tmp_path)})
    code = LATER_KERNEL.replace("PROBE_DONE", "'ready'")
    proc = subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, cwd=tree, env=env)
    try:
        assert proc.stdout.readline().strip() == "ready"
        assert _cache.clear(cache) > 0 and not _cache.cache_files(cache)
        stdout, stderr = proc.communicate("go\n", timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, stderr
    force, misses = stdout.split()
    assert int(misses) == 1 and _cache.cache_files(cache)
    again = subprocess.run([sys.executable, "-c", code], input="go\n", capture_output=True, text=True,
                           cwd=tree, env=env, timeout=300)
    assert again.returncode == 0, again.stderr
    assert again.stdout.split()[1:] == [force, "0"]  # loaded from the re-made cache, same bits


WARM_CHECK = """
import numpy as np, gymnasium as gym, jam_env
from jam_env import _cache
env = gym.make("JamDrag-v0"); env.reset(seed=0); env.step(np.zeros(env.action_space.shape, np.float32))
for parallel in (False, True):
    venv = gym.make_vec("JamDrag-v0", num_envs=4, parallel=parallel); venv.reset(seed=0)
    venv.step(np.zeros(venv.action_space.shape, np.float32)); venv.step(np.zeros(venv.action_space.shape))
jam_env.simulate(jam_env.DragParams.paper(H=30), 1000)
sim = jam_env.Simulator(jam_env.DragParams.paper(H=30), engine="reference"); sim.advance(500); sim.force_exact()
print("COMPILED", _cache._compiled_count())
"""


@pytest.mark.slow
def test_cache_warm_leaves_nothing_to_compile(tmp_path):
    """``cache --warm`` (once per version), then a fresh process on every public path compiles nothing."""
    env = probe_env(ROOT, {"JAM_ENV_CACHE_DIR": str(tmp_path / "cache"), "HOME": str(tmp_path)})
    warm = subprocess.run([sys.executable, "-m", "jam_env", "cache", "--warm"], capture_output=True, text=True,
                          cwd=ROOT, env=env, timeout=600)
    assert warm.returncode == 0, warm.stderr
    assert notices(warm.stderr) == 1
    compiled, loaded = map(int, re.search(r"warm: (\d+) kernels compiled, (\d+) loaded from the cache",
                                          warm.stdout).groups())
    assert compiled > 0 and loaded == 0, warm.stdout  # an empty cache: nothing was loaded from it
    assert "could not save" not in warm.stderr and "Cannot cache" not in warm.stderr, warm.stderr  # all cacheable
    again = subprocess.run([sys.executable, "-m", "jam_env", "cache", "--warm"], capture_output=True, text=True,
                           cwd=ROOT, env=env, timeout=600)
    assert re.search(r"warm: 0 kernels compiled, [1-9]\d* loaded from the cache", again.stdout), again.stdout
    run = subprocess.run([sys.executable, "-c", WARM_CHECK], capture_output=True, text=True, cwd=ROOT, env=env,
                         timeout=300)
    assert run.returncode == 0, run.stderr
    assert "COMPILED 0" in run.stdout and notices(run.stderr) == 0, run.stderr
