"""Which batch kernel the vector env runs: ``parallel=True``, ``False`` or ``"auto"`` (the default).

The parallel kernel forks and joins numba's thread pool at every step; its join
waits for the slowest thread.  When another process keeps a core busy, one of
the threads waits for a scheduler time slice (milliseconds) at nearly every
step, so a 256-env step that takes ~0.1 ms idle takes several ms (measured in
``benchmarks/env_speed.py --contention``).  No chunking fixes that: every
thread must reach the join.  So ``"auto"`` measures instead of guessing:
:class:`AdaptiveKernel` times both kernels on comparable calls, runs the faster
one and re-checks now and then (the load of a machine changes), spending a
bounded share of the time on the checks.  Both kernels compute every
sub-environment with the same code, so the results are bit-identical whichever
runs when.

Fork safety: numba's ``omp`` layer (GNU OpenMP) terminates a process forked from
one whose thread pool has started as soon as the child starts a parallel region
(``multiprocessing``'s ``fork`` start method, ``os.fork``).  Both kernels here
therefore run the serial kernel in such a child (``parallel=True`` with a one-time
warning): the results are the same, only the threads are given up.
"""

from __future__ import annotations

import os
import sys
import time
import warnings
from collections import deque
from collections.abc import Callable
from typing import Any

from ..errors import InvalidArgumentError

#: Below this many sub-environments ``"auto"`` always runs the serial kernel: a parallel step's fork
#: and join (~10 µs) then costs about as much as the work it spreads (~1 µs per env).
MIN_PARALLEL_ENVS = 16


_forked_from_omp = False  # set in a child forked after the omp thread pool started


def omp_pool_started() -> bool:
    """Whether numba's thread pool has started in this process on the ``omp`` threading layer."""
    layer_module = sys.modules.get("numba.np.ufunc.parallel")
    if layer_module is None or not getattr(layer_module, "_is_initialized", False):
        return False
    try:
        return layer_module.threading_layer() == "omp"
    except ValueError:  # not initialised after all
        return False


def _after_fork_in_child() -> None:
    global _forked_from_omp
    if omp_pool_started():
        _forked_from_omp = True


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_after_fork_in_child)


def threads_allowed() -> bool:
    """False in a process forked from one whose ``omp`` thread pool had started: a parallel
    region would make numba terminate this process."""
    return not _forked_from_omp


def check_parallel(parallel: Any) -> bool | str:
    """``parallel`` as ``True``, ``False`` or ``"auto"``; ``InvalidArgumentError`` naming it otherwise."""
    if isinstance(parallel, bool):
        return parallel
    if isinstance(parallel, str) and parallel == "auto":
        return "auto"
    raise InvalidArgumentError(f"parallel must be True, False or 'auto'; got {parallel!r}")


def usable_threads() -> int:
    """numba's thread count, capped by the cores this process may run on."""
    try:
        cores = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # not Linux
        cores = os.cpu_count() or 1
    import numba

    return max(1, min(cores, numba.get_num_threads()))


class ThreadedKernel:
    """``parallel=True``: always ``parallel``, except where :func:`threads_allowed` is False; there
    ``serial`` (same results) after a warning."""

    def __init__(self, serial: Callable, parallel: Callable) -> None:
        self.serial = serial
        self.parallel = parallel
        self._warned = False

    def __call__(self, *args: Any) -> None:
        if _forked_from_omp:
            if not self._warned:
                warnings.warn("parallel=True: this process was forked after numba's OpenMP thread pool "
                              "started, where a parallel region would terminate it; running the serial "
                              "kernel (same results). Start workers with the 'spawn' or 'forkserver' "
                              "method to keep the threads.", RuntimeWarning, stacklevel=4)
                self._warned = True
            self.serial(*args)
            return
        self.parallel(*args)


class AdaptiveKernel:
    """Runs ``serial`` or ``parallel`` (same signature, same results), whichever is measured faster.

    Only calls flagged ``comparable`` are timed (the vector env flags steps with no
    sub-environment resetting: a reset costs many steps' work).  The first call of
    each kernel is not timed (it may compile, or start the thread pool).  The serial
    kernel runs until the first trial has measured both.

    A *trial* runs each kernel ``trial_calls`` times, alternating, and keeps the one
    with the smaller mean time (what throughput depends on: a parallel step's rare
    long waits count in full); the parallel kernel must win by ``margin``.  After a
    trial, the next one starts when the chosen kernel has run for ``interval``
    seconds (doubling while the choice holds, up to ``max_interval``), or earlier
    when the chosen kernel's recent mean has grown past the other's last mean (the
    load changed), but never before ``1/budget`` times what the last trial lost has
    passed, so trials cost at most about ``budget`` of the run time.
    """

    def __init__(self, serial: Callable, parallel: Callable, *, trial_calls: int = 5,
                 margin: float = 0.9, min_interval: float = 1.0, max_interval: float = 16.0,
                 budget: float = 0.01, window: int = 32, clock: Callable[[], float] = time.perf_counter) -> None:
        self.kernels = {False: serial, True: parallel}
        self.trial_calls = trial_calls
        self.margin = margin
        self.min_interval = min_interval
        self.max_interval = max_interval
        self.budget = budget
        self.window = window
        self.clock = clock
        # Serial until measured otherwise: the first steps (and resets) then need only the serial
        # kernel, and the parallel one is compiled at the first trial call that runs it.
        self.choice = False
        self.interval = min_interval
        self._warm = {False: False, True: False}
        self._samples: dict[bool, list[float]] = {False: [], True: []}
        self._recent: deque[float] = deque()  # the chosen kernel's latest timings, outside trials
        self._recent_sum = 0.0
        self._other_mean = float("inf")  # the other kernel's mean in the last trial
        self._trial = True  # the first comparable calls are a trial
        self._next_trial = 0.0  # by the schedule
        self._earliest = 0.0  # by the budget
        #: Decisions so far: ``(parallel chosen, mean serial s, mean parallel s)`` per trial.
        self.history: list[tuple[bool, float, float]] = []

    def __call__(self, *args: Any, comparable: bool = True) -> None:
        if _forked_from_omp:  # threads would terminate this process: serial from now on
            self.choice = False
            self.kernels[False](*args)
            return
        if not comparable:
            self._run(self.choice, args)
            return
        if not self._trial:  # the common call, kept short: both kernels ran (warm) in the last trial
            clock = self.clock
            start = clock()
            self.kernels[self.choice](*args)
            now = clock()
            recent = self._recent
            recent.append(now - start)
            total = self._recent_sum + now - start
            if len(recent) > self.window:
                total -= recent.popleft()
            self._recent_sum = total
            if now >= self._earliest and (now >= self._next_trial or (
                    len(recent) >= self.window // 2 and total > self._other_mean * len(recent))):
                self._trial = True
            return
        # Alternate, starting with the kernel with fewer samples (ties: the current choice).
        n_par, n_ser = len(self._samples[True]), len(self._samples[False])
        which = self.choice if n_par == n_ser else n_par < n_ser
        elapsed = self._run(which, args)
        if elapsed is not None:
            self._samples[which].append(elapsed)
        if min(len(self._samples[True]), len(self._samples[False])) >= self.trial_calls:
            self._decide()

    def _run(self, which: bool, args: tuple) -> float | None:
        """Run one kernel; its wall time, or None for a kernel's first (untimed) call."""
        kernel = self.kernels[which]
        if not self._warm[which]:
            kernel(*args)  # may compile or start threads: never timed
            self._warm[which] = True
            return None
        start = self.clock()
        kernel(*args)
        return self.clock() - start

    def _decide(self) -> None:
        par = sum(self._samples[True]) / len(self._samples[True])
        ser = sum(self._samples[False]) / len(self._samples[False])
        new = par < self.margin * ser
        chosen, other = (par, ser) if new else (ser, par)
        lost = len(self._samples[not new]) * max(0.0, other - chosen)
        if new == self.choice and self.history:
            self.interval = min(self.max_interval, 2 * self.interval)
        else:
            self.interval = self.min_interval
        self.choice = new
        self._other_mean = other
        self.history.append((new, ser, par))
        self._samples = {False: [], True: []}
        self._recent.clear()
        self._recent_sum = 0.0
        self._trial = False
        now = self.clock()
        self._next_trial = now + self.interval
        self._earliest = now + lost / self.budget

    @property
    def parallel(self) -> bool:
        """Whether the parallel kernel is the current choice."""
        return self.choice
