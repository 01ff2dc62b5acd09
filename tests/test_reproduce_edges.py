"""``python -m jam_env reproduce`` at its edges: Ctrl-C, outputs that cannot be written, atomic files.

Ctrl-C is sent as a terminal sends it (SIGINT to the whole process group) and to the parent alone,
while the simulations run: the command exits 130 with one line and no traceback, about a second
later; its worker processes are gone when it exits, and it leaves no output directory it made (one
the user had stays).  The executors' part of that (workers ignore SIGINT; an interrupted ``map``
terminates the tasks that are running instead of waiting for them) is tested on its own too.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from interrupt import interrupt_session, running

from jam_env._files import write_atomic
from jam_env.paper.reproduce import _made_dirs_removed_on_failure

ROOT = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.usefixtures("warm_kernel_cache")  # the children compile nothing
ENV = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep)}
# A job started in the background of a non-interactive shell inherits SIGINT as ignored, and Python
# then installs no KeyboardInterrupt handler: restore it, as a terminal would have it.
RESTORE_SIGINT = "import signal; signal.signal(signal.SIGINT, signal.default_int_handler)\n"
COMMAND = RESTORE_SIGINT + ("import runpy, sys; sys.argv = ['jam_env', 'reproduce', *sys.argv[1:]]; "
                            "runpy.run_module('jam_env', run_name='__main__')")
#: Seconds from the signal to the exit.  Measured 0.4-1.3 s on two cores at load averages 6-11, most of
#: it the interpreter's own teardown ("interrupted" is printed within 0.1 s); before, 1.7-20 s.
CTRL_C_LATENCY = 3.0


def _interrupt(argv: list[str], target: str, ready: bytes, after: float) -> tuple[int, float, str, set[int]]:
    """``interrupt_session`` of ``python -c COMMAND argv``."""
    return interrupt_session([sys.executable, "-c", COMMAND, *argv], target, ready, after, env=ENV)


def _messages(stderr: str) -> list[str]:
    """The lines of ``stderr`` that are not progress bars."""
    return [line.strip() for line in stderr.splitlines()
            if line.strip() and not line.lstrip().startswith(("simulations", "power-law fits"))]


@pytest.mark.parametrize(("target", "existing"), [("group", False), ("parent", True)],
                         ids=["group-new-out", "parent-existing-out"])
def test_ctrl_c_during_reproduce_exits_130_at_once_and_leaves_no_empty_out(target, existing, tmp_path):
    out = tmp_path / "out"
    if existing:
        out.mkdir()
    # Half a second into the simulations: the longest tasks (soft grains, seconds each) have just started.
    code, latency, stderr, children = _interrupt(["--quick", "--workers", "2", "--out", str(out)], target,
                                                 b"simulations (quick)", 0.5)
    print(f"SIGINT to the {target}: exit {code} after {latency:.2f} s")
    assert code == 130, stderr[-3000:]
    assert "Traceback" not in stderr and _messages(stderr) == ["interrupted"], stderr[-3000:]
    assert latency < CTRL_C_LATENCY
    if Path("/proc/self/task").exists():
        assert len(children) >= 2  # the two workers, running when the signal came ...
    assert not [pid for pid in children if running(pid)]  # ... and ended with the parent
    if existing:
        assert out.is_dir() and not any(out.iterdir())  # the user's directory stays, empty
    else:
        assert not out.exists()


_EXECUTOR_SCRIPT = RESTORE_SIGINT + textwrap.dedent("""
    import multiprocessing, os, sys, time
    from jam_env.paper.analysis.executors import ProcessExecutor
    print("ready", file=sys.stderr, flush=True)
    t0 = time.monotonic()
    try:
        ProcessExecutor(2, progress=False).map(time.sleep, [60.0, 0.0])  # one worker sleeps, the other idles
    except KeyboardInterrupt:
        print(f"{time.monotonic() - t0:.3f} {len(multiprocessing.active_children())}", flush=True)
        sys.exit(3)
""")


@pytest.mark.parametrize("target", ["group", "parent"])
def test_interrupted_process_map_ends_running_tasks_and_workers_print_nothing(target, tmp_path):
    """The workers ignore SIGINT (an idle one would print a traceback); the parent terminates them."""
    script = tmp_path / "interrupt_map.py"
    script.write_text(_EXECUTOR_SCRIPT)
    proc = subprocess.Popen([sys.executable, str(script)], cwd=ROOT, env=ENV, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        assert proc.stderr.readline().strip() == "ready"
        time.sleep(1.0)  # imports done, tasks running
        (os.killpg if target == "group" else os.kill)(proc.pid, signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
    assert proc.returncode == 3, stderr
    elapsed, left = stdout.split()
    assert float(elapsed) < 10.0 and int(left) == 0  # 60 s tasks cut short; no worker left
    assert stderr == ""


def test_ended_pool_leaves_no_child_listed_and_no_manager_thread():
    """Ending a pool reaps its workers in this process's bookkeeping too.

    The pool's manager thread reaps the terminated workers as well; a join racing it used to
    return before the exit status was recorded, so ``active_children()`` still listed a reaped
    worker (in 2-7 of 20 rounds) and the thread outlived the interrupted ``map``.
    """
    import multiprocessing

    from jam_env.paper.analysis.executors import ProcessExecutor, _end

    for _ in range(10):
        pool = ProcessExecutor(2, progress=False)._new_pool()
        running = pool.submit(time.sleep, 60.0)
        pool.submit(time.sleep, 0.0).result(timeout=30)
        manager = pool._executor_manager_thread
        _end(pool)
        assert not manager.is_alive()
        assert multiprocessing.active_children() == []
        assert running.done()


_DASK_SCRIPT = RESTORE_SIGINT + textwrap.dedent("""
    import os, signal, sys, threading, time
    from jam_env.paper.analysis.executors import DaskExecutor

    def spin(seconds):  # holds the GIL, as a compiled simulation does, so a worker cannot stop early
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            pass

    if __name__ == "__main__":
        ex = DaskExecutor(workers=2, progress=False)
        pids = list(ex.client.run(os.getpid).values())
        threading.Timer(1.0, os.kill, (os.getpid(), signal.SIGINT)).start()
        try:
            ex.map(spin, [60.0, 60.0])
        except KeyboardInterrupt:
            t0 = time.monotonic()
            ex.close()
            time.sleep(0.2)
            alive = [p for p in pids if os.path.exists(f"/proc/{p}")
                     and open(f"/proc/{p}/stat").read().rsplit(")", 1)[1].split()[0] != "Z"]
            print(f"{time.monotonic() - t0 - 0.2:.3f} {len(alive)}", flush=True)
            sys.exit(3)
""")


def test_interrupted_dask_map_closes_its_local_cluster_at_once(tmp_path):
    pytest.importorskip("distributed")
    script = tmp_path / "interrupt_dask.py"
    script.write_text(_DASK_SCRIPT)
    run = subprocess.run([sys.executable, str(script)], cwd=ROOT, env=ENV, capture_output=True, text=True,
                         timeout=180, start_new_session=True)
    assert run.returncode == 3, run.stderr[-3000:]
    seconds, alive = run.stdout.split()
    print(f"Dask close after Ctrl-C: {float(seconds):.2f} s")
    # The nannies' own close waits 4 s for a busy worker before killing it; ours gives it 0.24 s.
    assert float(seconds) < 2.5 and alive == "0"
    assert "Traceback" not in run.stderr and "killing" not in run.stderr, run.stderr[-3000:]


def _unwritable_dir_path(tmp_path: Path) -> Path:
    """A directory that cannot be made: in /proc for root (who may write anywhere else), else in a
    read-only directory."""
    if os.name == "posix" and os.geteuid() == 0:
        if not Path("/proc/self").is_dir():
            pytest.skip("no directory is unwritable for root here")
        return Path("/proc") / f"jam-env-test-{os.getpid()}"
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o555)
    return locked / "out"


@pytest.mark.parametrize("case", ["unwritable parent", "results.json is a directory", "a figure is a directory"])
def test_an_output_that_cannot_be_written_fails_at_once_with_one_line(case, tmp_path):
    if case == "unwritable parent":
        out, blocked = _unwritable_dir_path(tmp_path), None
    else:
        out = tmp_path / "out"
        blocked = out / ("results.json" if case.startswith("results") else "fig3a_avalanche_sizes.png")
        blocked.mkdir(parents=True)
    t0 = time.monotonic()
    run = subprocess.run([sys.executable, "-c", COMMAND, "--quick", "--out", str(out)], cwd=ROOT, env=ENV,
                         capture_output=True, text=True, timeout=120)
    elapsed = time.monotonic() - t0
    assert run.returncode in (1, 2), run.stderr[-3000:]  # 2: argparse's own check of the parent
    assert "Traceback" not in run.stderr and "simulations" not in run.stderr, run.stderr[-3000:]  # no work started
    errors = [line for line in run.stderr.splitlines() if "error" in line.lower()]
    assert len(errors) == 1 and str(blocked or out.parent) in errors[0], run.stderr
    assert elapsed < 30.0  # start-up only
    if blocked is None:
        assert not out.exists()
    else:
        assert sorted(p.name for p in out.iterdir()) == [blocked.name] and not any(blocked.iterdir())


def test_write_atomic_replaces_whole_files_and_leaves_the_old_one_when_cut_short(tmp_path, monkeypatch):
    path = tmp_path / "results.json"
    path.write_text("old")
    write_atomic(path, b"new")
    assert path.read_bytes() == b"new"

    def interrupted(fd):
        raise KeyboardInterrupt

    monkeypatch.setattr(os, "fsync", interrupted)  # cut short after the data went to the temporary file
    with pytest.raises(KeyboardInterrupt):
        write_atomic(path, b"x" * 1_000_000)
    assert path.read_bytes() == b"new" and [p.name for p in tmp_path.iterdir()] == ["results.json"]


def test_a_failed_run_removes_only_the_empty_directories_it_made(tmp_path):
    out = tmp_path / "a" / "b"
    with pytest.raises(KeyboardInterrupt), _made_dirs_removed_on_failure(out):
        out.mkdir(parents=True)
        raise KeyboardInterrupt
    assert not any(tmp_path.iterdir())
    kept = tmp_path / "kept"
    kept.mkdir()
    with pytest.raises(OSError), _made_dirs_removed_on_failure(kept / "new"):
        (kept / "new").mkdir()
        raise OSError("disk full")
    assert kept.is_dir() and not any(kept.iterdir())  # the user's directory stays
    with pytest.raises(KeyboardInterrupt), _made_dirs_removed_on_failure(tmp_path / "c"):
        (tmp_path / "c").mkdir()
        (tmp_path / "c" / "fig.png").write_bytes(b"png")
        raise KeyboardInterrupt
    assert (tmp_path / "c" / "fig.png").read_bytes() == b"png"  # a run that wrote something keeps it
    with _made_dirs_removed_on_failure(tmp_path / "d"):
        (tmp_path / "d").mkdir()
    assert (tmp_path / "d").is_dir()  # success keeps even an empty one
