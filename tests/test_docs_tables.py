"""Every Markdown table of the README, the changelog and docs/ renders: each row has the header's cells.

GitHub's tables split a row at every pipe that is not escaped (``\\|``), inside code spans too, so a
pipe in a code span splits its cell, and a delimiter row with another count than the header's is not
a table at all.  The parser here follows those rules; fenced code blocks are skipped.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = sorted([ROOT / "README.md", *(ROOT / "docs").glob("*.md"), *ROOT.glob("CHANGELOG.md")])
DELIMITER_CELL = re.compile(r"^\s*:?-+:?\s*$")
FENCE = re.compile(r"^\s*(```|~~~)")


def cells(row: str) -> list[str]:
    """The cells of one table row: split at unescaped pipes, without the row's leading and trailing pipe."""
    text = row.strip()
    parts = re.split(r"(?<!\\)\|", text)
    if text.startswith("|"):
        parts = parts[1:]
    if text.endswith("|") and not text.endswith("\\|"):
        parts = parts[:-1]
    return parts


def unbalanced_code_span(cell: str) -> bool:
    """Whether a backtick run in ``cell`` has no closing run of the same length (a code span cut by a pipe)."""
    runs = re.findall(r"(?<!\\)`+", cell)
    open_run = None
    for run in runs:
        if open_run is None:
            open_run = run
        elif run == open_run:
            open_run = None
    return open_run is not None


def tables(path: Path) -> list[tuple[int, list[str]]]:
    """(line number of the header, the table's lines) for every table outside fenced code."""
    lines = path.read_text().splitlines()
    found, fenced, i = [], False, 0
    while i < len(lines):
        line = lines[i]
        if FENCE.match(line):
            fenced = not fenced
        elif (not fenced and line.strip().startswith("|") and i + 1 < len(lines)
              and lines[i + 1].strip().startswith("|")
              and all(DELIMITER_CELL.match(c) for c in cells(lines[i + 1]))):
            end = i + 2
            while end < len(lines) and lines[end].strip().startswith("|"):
                end += 1
            found.append((i + 1, lines[i:end]))
            i = end
            continue
        i += 1
    return found


def test_the_parser_sees_what_github_sees():
    assert cells("| a | `x|y` | c |") == [" a ", " `x", "y` ", " c "]
    assert cells(r"| a | `x\|y` | c |") == [" a ", r" `x\|y` ", " c "]
    assert unbalanced_code_span(" `x") and not unbalanced_code_span(" `x` and ``y`z`` ")
    assert len(tables(ROOT / "README.md")) >= 5


@pytest.mark.parametrize("path", DOCS, ids=[str(p.relative_to(ROOT)) for p in DOCS])
def test_every_row_has_the_headers_cell_count(path):
    problems = []
    for start, rows in tables(path):
        width = len(cells(rows[0]))
        for offset, row in enumerate(rows):
            found = cells(row)
            if len(found) != width:
                problems.append(f"line {start + offset}: {len(found)} cells, the header has {width}")
            problems += [f"line {start + offset}: a code span cut by a pipe in cell {j + 1}: {cell.strip()!r}"
                         for j, cell in enumerate(found) if unbalanced_code_span(cell)]
    assert not problems, f"{path.name}:\n" + "\n".join(problems)
