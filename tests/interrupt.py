"""Sending Ctrl-C to a fresh process in the middle of a long call: the helper the interrupt tests share."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def interrupt(script: str, *args: str, delay: float = 0.5, timeout: float = 60.0) -> tuple[int | None, float, str]:
    """Run ``script`` in a fresh Python process, SIGINT it ``delay`` seconds after it prints "ready"
    (the long call starts right after), and wait at most ``timeout`` seconds for it to exit.

    Returns ``(exit code, seconds from the signal to the exit, stderr)``; a process still running
    after ``timeout`` is killed and reported with exit code None and latency ``inf``.
    """
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    # A job started in the background of a non-interactive shell inherits SIGINT as ignored, and
    # Python then installs no KeyboardInterrupt handler: restore it, as a terminal would have it.
    script = "import signal; signal.signal(signal.SIGINT, signal.default_int_handler)\n" + script
    proc = subprocess.Popen([sys.executable, "-c", script, *args], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    try:
        line = proc.stdout.readline().strip()
        if line != "ready":
            proc.kill()
            raise AssertionError(f"no 'ready' line (got {line!r}): {proc.communicate()[1]}")
        time.sleep(delay)  # well inside the long call
        sent = time.perf_counter()
        proc.send_signal(signal.SIGINT)
        try:
            code = proc.wait(timeout=timeout)
            latency = time.perf_counter() - sent
        except subprocess.TimeoutExpired:
            code, latency = None, float("inf")
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return code, latency, proc.stderr.read()


def children_of(pid: int) -> set[int]:
    """The child processes of ``pid`` (Linux; empty elsewhere)."""
    kids: set[int] = set()
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            kids |= {int(k) for k in (task / "children").read_text().split()}
        except OSError:
            pass
    return kids


def running(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def interrupt_session(command: list[str], target: str, ready: bytes, after: float, env: dict[str, str],
                      with_stdout: bool = False) -> tuple[int, float, str, set[int]]:
    """Run ``command`` in a new session and SIGINT it (``target``: "group", as a terminal sends Ctrl-C, or
    "parent") ``after`` seconds after ``ready`` appears on its stderr (``with_stdout``: its stdout and stderr,
    merged); returns (exit code, seconds from the signal to the exit, that output, the child processes it
    had)."""
    streams = (subprocess.PIPE, subprocess.STDOUT) if with_stdout else (subprocess.DEVNULL, subprocess.PIPE)
    proc = subprocess.Popen(command, cwd=ROOT, env=env, stdout=streams[0], stderr=streams[1], start_new_session=True)
    stream = proc.stdout if with_stdout else proc.stderr
    err = bytearray()
    reader = threading.Thread(target=lambda: [err.extend(b) for b in iter(lambda: os.read(stream.fileno(), 65536),
                                                                           b"")])
    reader.start()
    try:
        deadline = time.monotonic() + 120
        while ready not in err and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.01)
        assert ready in err, err.decode(errors="replace")[-3000:]
        time.sleep(after)
        children = children_of(proc.pid)
        sent = time.monotonic()
        if target == "group":
            os.killpg(proc.pid, signal.SIGINT)
        else:
            proc.send_signal(signal.SIGINT)
        code = proc.wait(timeout=60)
        latency = time.monotonic() - sent
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        reader.join(10)
        stream.close()
    return code, latency, err.decode(errors="replace"), children
