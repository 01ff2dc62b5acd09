"""Worker processes that Ctrl-C ends at once: the machinery ``jam_env``'s ``ProcessExecutor``
(``paper/analysis/executors.py``) and ``agents.study`` share, in a module light enough for both.

The parent handles Ctrl-C; its workers ignore SIGINT (``worker_init``, their initializer), so a Ctrl-C
sent to the whole process group (what a terminal does) or to the parent alone ends the same way: the
parent terminates the workers (``end_pool``) and re-raises.  Starting and ending workers is never cut in
two by a ``KeyboardInterrupt`` (``sigint_deferred``; ``sigint_held`` for workers started by ``spawn``).
"""

from __future__ import annotations

import contextlib
import signal
import sys
import threading
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor


@contextlib.contextmanager
def sigint_deferred() -> Iterator[None]:
    """Hold a Ctrl-C back until the block is done, then deliver it to the handler that was there.

    Forking workers, submitting to them and ending them must not be cut in two by a
    ``KeyboardInterrupt`` (a worker forked but not yet recorded would outlive the parent); a
    worker forked meanwhile inherits the holding handler until its initializer ignores SIGINT.
    Only the main thread has signal handlers: elsewhere this does nothing.
    """
    old = signal.getsignal(signal.SIGINT)
    if threading.current_thread() is not threading.main_thread() or old is None:
        yield
        return
    caught: list[int] = []
    signal.signal(signal.SIGINT, lambda signum, frame: caught.append(signum))  # runs a pending Ctrl-C first
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)
        if caught:
            signal.raise_signal(signal.SIGINT)


def worker_init() -> None:
    """A local worker ignores SIGINT: the parent handles Ctrl-C and terminates its workers."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def end_pool(pool: ProcessPoolExecutor) -> None:
    """End ``pool`` now: cancel the tasks not started and terminate the workers running the others.

    The pool's manager thread sees the workers die and reaps them itself; joining a worker
    here at the same time can lose that race (the thread's ``waitpid`` takes the exit status,
    and this one returns before the thread has recorded it), which left the worker listed as
    a live child.  So the manager thread is joined first, then the workers.
    """
    with sigint_deferred():
        processes = list((getattr(pool, "_processes", None) or {}).values())  # shutdown() forgets them
        manager = getattr(pool, "_executor_manager_thread", None)
        for proc in processes:
            proc.terminate()
        pool.shutdown(wait=False, cancel_futures=True)
        if manager is not None:
            manager.join(timeout=5.0)
        for proc in processes:
            proc.join(timeout=5.0)


@contextlib.contextmanager
def sigint_held() -> Iterator[None]:
    """``sigint_deferred``, with SIGINT blocked in this thread too: for starting workers by ``spawn``.

    A spawned worker is a fresh interpreter, which installs Python's ``KeyboardInterrupt`` handler at
    start-up: a Ctrl-C to the process group during its imports (seconds with torch), before its
    initializer ignores SIGINT, printed a traceback in the worker.  A blocked signal stays blocked
    across ``exec``, so a worker started inside this block never receives SIGINT; a Ctrl-C to this
    process meanwhile is pending, and lands after the block.  Where the mask cannot be set (no
    ``pthread_sigmask``, not the main thread) this is ``sigint_deferred``.

    multiprocessing's resource tracker is started first: the first pool (its queues' semaphores) starts it,
    and its start blocks SIGINT and then *unblocks* it in this thread, which let the workers started
    after it receive SIGINT again.
    """
    with sigint_deferred():
        block = hasattr(signal, "pthread_sigmask") and threading.current_thread() is threading.main_thread()
        if block and sys.platform != "win32":
            from multiprocessing import resource_tracker

            resource_tracker.ensure_running()
        old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT}) if block else None
        try:
            yield
        finally:
            if block:  # a pending SIGINT is delivered now, to the holding handler
                signal.pthread_sigmask(signal.SIG_SETMASK, old)
