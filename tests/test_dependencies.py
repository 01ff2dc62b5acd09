"""The declared dependency ranges: numba's ceiling is the minor after the newest numba tested.

jam_env's kernel cache and compile options reach into numba internals (``jam_env/_cache.py``,
``jam_env/engine/jit.py``), so ``pyproject.toml`` caps numba.  The development install resolves to the newest
numba the cap admits; this test checks that it is the newest minor below the cap, so that the cap is never
above what the suite ran on (``make check-dist`` installs the newest admitted version in a fresh venv too).
"""

from __future__ import annotations

import re
from importlib.metadata import version
from pathlib import Path

PYPROJECT = Path(__file__).resolve().parents[1] / "pyproject.toml"


def _numba_range() -> tuple[tuple[int, int], tuple[int, int]]:
    spec = re.search(r'"numba>=([0-9.]+),<([0-9.]+)"', PYPROJECT.read_text())
    assert spec, "pyproject.toml must declare numba as >=LOW,<CEILING"
    low, high = (tuple(int(x) for x in part.split(".")[:2]) for part in spec.groups())
    return low, high


def test_numba_is_capped_at_the_minor_after_the_one_tested():
    low, ceiling = _numba_range()
    tested = tuple(int(x) for x in version("numba").split(".")[:2])
    assert low <= tested < ceiling
    assert ceiling == (tested[0], tested[1] + 1), (
        f"numba {version('numba')} is tested but the cap is <{ceiling[0]}.{ceiling[1]}: set the cap to the minor "
        "after the newest numba the suite ran on")
