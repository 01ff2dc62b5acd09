"""Fixtures shared by the test modules."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def warm_kernel_cache() -> None:
    """Every kernel compiled into the cache before a test that times Ctrl-C in a child process or reads
    every line it prints: with a cold cache the child would spend the signal's second compiling, and
    print the first-compile notice.  ``cache --warm`` in a child process (this one starts no thread
    pool it would then fork); a few seconds once per source change, a load when warm."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    run = subprocess.run([sys.executable, "-m", "jam_env", "cache", "--warm"], cwd=ROOT, env=env,
                         capture_output=True, text=True, timeout=600)
    assert run.returncode == 0, run.stderr
