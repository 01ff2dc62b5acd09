"""The Makefile's install recipe, read with ``make -n`` (nothing runs): where the PyTorch step installs from."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def install_commands(*variables: str) -> list[str]:
    """The commands ``make`` would run to install .venv from scratch, with ``variables`` set."""
    if not shutil.which("make"):
        pytest.skip("needs make")
    run = subprocess.run(["make", "-n", "-B", ".venv/.installed", *variables], cwd=ROOT, capture_output=True,
                         text=True, timeout=60)
    assert run.returncode == 0, run.stderr
    return run.stdout.splitlines()


def torch_step(lines: list[str]) -> str:
    (line,) = [line for line in lines if "pip install" in line and "torch==" in line]
    return line


def test_torch_comes_from_pips_configured_index_by_default():
    assert "--index-url" not in torch_step(install_commands())


def test_torch_index_url_points_the_torch_step_alone_at_another_index():
    """``make run TORCH_INDEX_URL=...`` (PyTorch's CPU wheel index, for a machine without a GPU): the torch step
    installs from it; every other step keeps pip's configured index."""
    lines = install_commands("TORCH_INDEX_URL=the-cpu-index")
    assert torch_step(lines).split()[-2:] == ["--index-url", "the-cpu-index"]
    assert [line for line in lines if "--index-url" in line] == [torch_step(lines)]
    assert any("from the-cpu-index" in line for line in lines if line.startswith("echo"))
