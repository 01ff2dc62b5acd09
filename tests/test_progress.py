"""Progress of the agents' long phases: lines while a phase runs, plain lines for PPO outside a terminal."""

from __future__ import annotations

import io
import threading

from agents.progress import PlainBar, Progress, duration, training_bar


def test_a_phase_prints_its_progress_while_it_runs_and_nothing_after():
    lines: list[str] = []
    got_two = threading.Event()

    def log(line):
        lines.append(line)
        if len(lines) >= 2:
            got_two.set()

    with Progress("constant table", total=200, every=0.01, log=log) as bar:
        bar.update(50)
        assert got_two.wait(30), "no progress line while the phase ran"
    count = len(lines)
    assert all(line == "   constant table: 25% (0 s)" for line in lines), lines
    got_two.clear()
    assert not got_two.wait(0.05) and len(lines) == count  # the thread ended with the phase
    untimed: list[str] = []
    with Progress("probe rule", every=0.01, log=untimed.append):
        threading.Event().wait(0.1)
    assert untimed and untimed[0] == "   probe rule: 0 s so far"
    quiet: list[str] = []
    with Progress("oracle", total=10, every=0.01, enabled=False, log=quiet.append) as bar:
        bar.update(5)
        threading.Event().wait(0.05)
    assert quiet == [] and bar.done == 5


def test_ppo_progress_outside_a_terminal_is_plain_lines():
    """PPO's tqdm bar wrote only ``\\r`` updates: in a log, one line of 188,088 characters after minutes of
    nothing.  Outside a terminal it now prints a plain line every so often, and tqdm's bar stays in one."""
    now = [0.0]
    out = io.StringIO()
    bar = PlainBar(1000, 0, "PPO stiffness", every=20, stream=out, clock=lambda: now[0])
    for _ in range(9):
        now[0] += 7.0  # 7 s per update
        bar.update(16)
        bar.set_postfix(ret="480.2", refresh=False)
    bar.close()
    text = out.getvalue()
    assert "\r" not in text
    lines = text.splitlines()
    assert lines[0] == "PPO stiffness: 48 of 1,000 steps (5%), 21 s, 2 steps/s, ret=480.2"
    assert len(lines) == 4 and lines[-1].startswith("PPO stiffness: 144 of 1,000 steps (14%)")
    assert isinstance(training_bar(10, 0, "PPO", stream=io.StringIO()), PlainBar)

    class Terminal(io.StringIO):
        def isatty(self):
            return True

    terminal = training_bar(10, 0, "PPO", stream=Terminal())
    assert not isinstance(terminal, PlainBar) and hasattr(terminal, "set_postfix")
    terminal.close()
    assert duration(42.4) == "42 s" and duration(185) == "3 min 5 s"
