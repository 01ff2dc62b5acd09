"""Sending Ctrl-C to a fresh process in the middle of a long call: the helper the interrupt tests share."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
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
