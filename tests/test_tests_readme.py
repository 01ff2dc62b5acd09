"""tests/README.md lists every test file, once, and no file that is not there."""

from __future__ import annotations

import re
from pathlib import Path

HERE = Path(__file__).parent


def test_every_test_file_is_listed_in_tests_readme():
    listed = re.findall(r"`(test_\w+\.py)`", (HERE / "README.md").read_text())
    present = sorted(p.name for p in HERE.glob("test_*.py"))
    assert sorted(set(listed)) == present, (sorted(set(present) - set(listed)), sorted(set(listed) - set(present)))
    assert len(listed) == len(set(listed)), "a file is listed twice"
