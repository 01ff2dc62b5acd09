"""Progress of the agents' long phases: a line at least every ``EVERY`` seconds, in a terminal and in a log.

* ``Progress(what, total)``: a phase of the main job (the constant table, the probe rule's tuning, one
  controller's held-out episodes, ...).  It counts units through ``update(n)``, the ``progress_bar`` hook of
  ``agents.baselines.run_episodes`` and ``agents.media.constant_table`` (one unit per sub-environment and
  decision, so ``total`` is episodes x decisions per episode, an upper bound when episodes end early), and a
  background thread prints ``   <what>: 42% (1 min 10 s)`` every ``every`` seconds until the phase ends; a
  phase without a hook (``total=None``) prints its elapsed time.  ``enabled=False`` prints nothing.
* ``training_bar(total, initial, desc)``: PPO's progress: tqdm's bar when stderr is a terminal, else
  ``PlainBar``, which prints a plain line (steps, share, rate, the postfix) every ``every`` seconds instead
  of rewriting one line with ``\\r`` (in a log that is a single line of every update).
"""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Callable
from typing import Any, TextIO

#: Seconds between progress lines (a log shows one at least every 30 s).
EVERY = 20.0


def duration(seconds: float) -> str:
    """``seconds`` as ``"42 s"`` or ``"3 min 5 s"``."""
    seconds = int(round(seconds))
    return f"{seconds} s" if seconds < 60 else f"{seconds // 60} min {seconds % 60} s"


class Progress:
    """A phase that prints its progress every ``every`` seconds from a background thread (a context manager).

    ``what`` says what the phase does; ``total`` the units it will count through ``update`` (None: none, the
    lines give the elapsed time).  ``log`` prints a line (default: ``print`` with flush).
    """

    def __init__(self, what: str, total: int | None = None, *, every: float = EVERY, enabled: bool = True,
                 log: Callable[[str], None] | None = None) -> None:
        self.what, self.total, self.every, self.enabled = what, total, float(every), enabled
        self.log = log or (lambda line: print(line, flush=True))
        self.done = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._start = time.perf_counter()

    def update(self, n: int = 1) -> None:
        self.done += int(n)

    def line(self) -> str:
        """The progress line as of now."""
        elapsed = duration(time.perf_counter() - self._start)
        if self.total:
            return f"   {self.what}: {min(self.done / self.total, 1.0):.0%} ({elapsed})"
        return f"   {self.what}: {elapsed} so far"

    def _run(self) -> None:
        while not self._stop.wait(self.every):
            self.log(self.line())

    def __enter__(self) -> Progress:
        self._start = time.perf_counter()
        if self.enabled:
            self._thread = threading.Thread(target=self._run, name="jam_env progress", daemon=True)
            self._thread.start()
        return self

    def __exit__(self, *exc: Any) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join()


class PlainBar:
    """tqdm's interface as far as ``agents.train_ppo`` uses it (``update``, ``set_postfix``, ``close``), printing a
    plain line every ``every`` seconds (and at the end) instead of rewriting a line with ``\\r``."""

    def __init__(self, total: int, initial: int = 0, desc: str = "", *, every: float = EVERY,
                 stream: TextIO | None = None, clock: Callable[[], float] = time.perf_counter) -> None:
        self.total, self.n, self.desc, self.every = int(total), int(initial), desc, float(every)
        self.stream, self.clock = stream, clock
        self.initial = self.n
        self.postfix = ""
        self._start = self._last = clock()
        self._closed = False

    def update(self, n: int = 1) -> None:
        self.n += int(n)
        if self.clock() - self._last >= self.every:
            self._print()

    def set_postfix(self, refresh: bool = True, **values: Any) -> None:
        self.postfix = ", ".join(f"{k}={v}" for k, v in values.items())

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._print()

    def _print(self) -> None:
        now = self.clock()
        self._last = now
        elapsed = now - self._start
        rate = (self.n - self.initial) / elapsed if elapsed > 0 else 0.0
        line = (f"{self.desc}: {self.n:,} of {self.total:,} steps ({self.n / max(self.total, 1):.0%}), "
                f"{duration(elapsed)}, {rate:,.0f} steps/s" + (f", {self.postfix}" if self.postfix else ""))
        print(line, file=self.stream or sys.stdout, flush=True)


def training_bar(total: int, initial: int, desc: str, *, stream: TextIO | None = None) -> Any:
    """tqdm's bar where ``stream`` (default stderr, where tqdm writes) is a terminal, ``PlainBar`` elsewhere."""
    stream = stream or sys.stderr
    isatty = getattr(stream, "isatty", None)
    if isatty is not None and isatty():
        from tqdm.auto import tqdm

        return tqdm(total=total, initial=initial, unit="step", desc=desc, dynamic_ncols=True, file=stream)
    return PlainBar(total, initial, desc)
