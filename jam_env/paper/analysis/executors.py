"""Pluggable executors for sweeps over parameter sets and realisations.

An executor maps a picklable top-level function over a list of tasks and
returns the results in task order, showing progress with tqdm.  Three come
with the project:

* ``SerialExecutor`` - in this process (debugging, notebooks);
* ``ProcessExecutor`` - local worker processes (the default);
* ``DaskExecutor`` - any Dask cluster (``pip install '.[dask]'`` in a clone):
  pass a ``distributed.Client`` or a scheduler address, e.g. of a cluster
  started by dask-jobqueue, dask-kubernetes or ``dask scheduler``;
* ``RayExecutor`` - a Ray cluster (``pip install '.[ray]'`` in a clone): a local
  instance on loopback, or an existing cluster's ``HOST:PORT``.

Anything with ``map(fn, tasks, desc=...) -> list`` can be passed instead.
Each worker process compiles (or loads from the numba disk cache) the
simulation kernels once, a fraction of a second to a few seconds.

Ctrl-C is the caller's: a ``map`` interrupted by ``KeyboardInterrupt`` (or failing
with any error) cancels what has not run and ends the tasks that are running, at
once, before it re-raises.  Local worker processes ignore SIGINT, so a Ctrl-C sent
to the whole process group (what a terminal does) or to the parent alone ends the
same way: the parent terminates them (``jam_env._workers``, which ``agents.study``
uses for its trainings too).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import multiprocessing
import os
import sys
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any, Protocol

from tqdm.auto import tqdm

from ..._extras import install_hint
from ..._workers import end_pool as _end
from ..._workers import sigint_deferred as _sigint_deferred
from ..._workers import worker_init as _worker_init


class Executor(Protocol):
    def map(self, fn: Callable[[Any], Any], tasks: Sequence[Any], desc: str = "") -> list[Any]: ...


def _progress(total: int, desc: str, show: bool):
    return tqdm(total=total, desc=desc, disable=not show, leave=False, file=sys.stderr)


class SerialExecutor:
    """Run tasks one after the other in this process."""

    def __init__(self, progress: bool = True) -> None:
        self.progress = progress

    def map(self, fn, tasks, desc=""):
        out = []
        with _progress(len(tasks), desc, self.progress) as bar:
            for task in tasks:
                out.append(fn(task))
                bar.update()
        return out


class ProcessExecutor:
    """Run tasks in ``workers`` local processes (default: all cores).

    Uses the ``fork`` start method where available, so workers inherit the
    already-imported package.  The pool is created per ``map`` call, or kept
    open inside a ``with`` block.  Workers ignore SIGINT; an interrupted or
    failed ``map`` terminates them (a kept pool too) before it re-raises.
    """

    def __init__(self, workers: int | None = None, progress: bool = True) -> None:
        workers = (os.cpu_count() or 1) if workers is None else workers
        if not isinstance(workers, int) or workers < 1:
            raise ValueError(f"workers must be a positive integer; got {workers!r}")
        self.workers = workers
        self.progress = progress
        self._pool: ProcessPoolExecutor | None = None

    def _new_pool(self) -> ProcessPoolExecutor:
        methods = multiprocessing.get_all_start_methods()
        ctx = multiprocessing.get_context("fork" if "fork" in methods else None)
        return ProcessPoolExecutor(max_workers=self.workers, mp_context=ctx, initializer=_worker_init)

    def __enter__(self) -> ProcessExecutor:
        self._pool = self._new_pool()
        return self

    def __exit__(self, *exc: Any) -> None:
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None

    def map(self, fn, tasks, desc=""):
        if self.workers == 1 or len(tasks) <= 1:
            return SerialExecutor(self.progress).map(fn, tasks, desc)
        kept, pool = self._pool is not None, None
        try:
            with _sigint_deferred():  # the first submit forks the workers; a Ctrl-C lands after the block
                pool = self._pool or self._new_pool()
                futures = {pool.submit(fn, task): k for k, task in enumerate(tasks)}
            out: list[Any] = [None] * len(tasks)
            with _progress(len(tasks), desc, self.progress) as bar:
                for fut in as_completed(futures):
                    out[futures[fut]] = fut.result()
                    bar.update()
            if not kept:
                pool.shutdown()
        except BaseException:
            if pool is not None:
                _end(pool)
            self._pool = None
            raise
        return out


class DaskExecutor:
    """Run tasks on a Dask cluster through ``distributed``.

    Args:
        client: a ``distributed.Client``, or a scheduler address string; ``None``
            starts a ``LocalCluster`` with ``workers`` single-threaded worker processes.

    An interrupted or failed ``map`` cancels its tasks (a task already running on a worker
    runs to its end); after a ``KeyboardInterrupt``, ``close`` gives the workers of a local
    cluster this executor started a quarter of a second before their nannies kill them,
    instead of the seconds a task inside a compiled call would hold up each one.
    """

    def __init__(self, client: Any = None, workers: int | None = None, progress: bool = True) -> None:
        try:
            import distributed
        except ImportError as err:  # pragma: no cover - depends on the optional extra
            raise ImportError(f"the Dask executor needs the optional extra: {install_hint('dask')}") from err
        self._own = None
        if client is None:
            # Its workers' and scheduler's own logs below CRITICAL stay quiet: a task's error reaches the
            # caller through its future, and an interrupted map's close would otherwise print the
            # cancelled tasks' warnings and, racing the scheduler's exit, a heartbeat traceback.
            self._own = distributed.LocalCluster(n_workers=workers or os.cpu_count() or 1,
                                                 threads_per_worker=1, dashboard_address=None,
                                                 silence_logs=logging.CRITICAL)
            client = distributed.Client(self._own)
        elif isinstance(client, str):
            client = distributed.Client(client)
        self.client = client
        self.progress = progress
        self._interrupted = False

    def map(self, fn, tasks, desc=""):
        import distributed

        futures = self.client.map(fn, list(tasks), pure=False)
        index = {f.key: k for k, f in enumerate(futures)}
        out: list[Any] = [None] * len(tasks)
        try:
            with _progress(len(tasks), desc, self.progress) as bar:
                for fut in distributed.as_completed(futures):
                    out[index[fut.key]] = fut.result()
                    bar.update()
        except BaseException as err:
            self._interrupted = isinstance(err, KeyboardInterrupt)
            with _sigint_deferred(), contextlib.suppress(Exception):
                self.client.cancel(futures, force=True)
            raise
        return out

    def close(self) -> None:
        """Close the client and any local cluster this executor started."""
        if self._own is not None:
            if self._interrupted:  # the nannies' "still alive, killing" warnings are expected here
                nannies = list(self._own.workers.values())
                quiet = logging.getLogger("distributed.nanny")
                level = quiet.level
                quiet.setLevel(logging.ERROR)
                try:
                    self._own.sync(lambda: asyncio.gather(*(n.close(timeout=0.3) for n in nannies)))
                finally:
                    quiet.setLevel(level)
            self.client.close()
            self._own.close()
            self._own = None

    def __enter__(self) -> DaskExecutor:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


class RayExecutor:
    """Run tasks as Ray tasks (one CPU each), on a local instance or an existing cluster.

    Args:
        address: the cluster's GCS ``HOST:PORT`` (probed first: an unreachable address
            raises ``ConnectionError`` within seconds); ``None`` starts a local instance
            with ``workers`` CPUs on loopback.  An already connected Ray is used as it is.
        max_retries: resubmissions of a task whose worker died.

    Results come back in task order and are the values the serial executor computes:
    each task is the same pure function call, only its place changes.
    """

    def __init__(self, address: str | None = None, workers: int | None = None, progress: bool = True,
                 max_retries: int = 3) -> None:
        from ..._ray import connect

        self._own = connect(address, num_cpus=workers)
        self.progress = progress
        self.max_retries = max_retries

    def map(self, fn, tasks, desc=""):
        import ray

        remote = ray.remote(num_cpus=1, max_retries=self.max_retries)(fn)
        refs = [remote.remote(task) for task in tasks]
        index = {ref: k for k, ref in enumerate(refs)}
        out: list[Any] = [None] * len(tasks)
        pending = list(refs)
        try:
            with _progress(len(tasks), desc, self.progress) as bar:
                while pending:
                    done, pending = ray.wait(pending, num_returns=1)
                    for ref in done:
                        out[index[ref]] = ray.get(ref)
                        bar.update()
        except BaseException:
            for ref in pending:
                ray.cancel(ref, force=True)
            raise
        return out

    def close(self) -> None:
        """Disconnect from Ray if this executor connected (and stop the local instance it started)."""
        if self._own:
            import ray

            ray.shutdown()
            self._own = False

    def __enter__(self) -> RayExecutor:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


EXECUTORS = ("process", "serial", "dask", "ray")


def make_executor(kind: str = "process", workers: int | None = None, address: str | None = None,
                  progress: bool = True) -> Executor:
    """An executor by name: ``process`` (default), ``serial``, ``dask`` or ``ray`` (``address`` optional)."""
    if kind == "process":
        return ProcessExecutor(workers, progress)
    if kind == "serial":
        return SerialExecutor(progress)
    if kind == "dask":
        return DaskExecutor(address, workers, progress)
    if kind == "ray":
        return RayExecutor(address, workers, progress)
    raise ValueError(f"executor must be one of {EXECUTORS}; got {kind!r}")
