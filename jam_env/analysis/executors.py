"""Pluggable executors for sweeps over parameter sets and realisations.

An executor maps a picklable top-level function over a list of tasks and
returns the results in task order, showing progress with tqdm.  Three come
with the project:

* ``SerialExecutor`` - in this process (debugging, notebooks);
* ``ProcessExecutor`` - local worker processes (the default);
* ``DaskExecutor`` - any Dask cluster (``pip install 'jam_env[dask]'``):
  pass a ``distributed.Client`` or a scheduler address, e.g. of a cluster
  started by dask-jobqueue, dask-kubernetes or ``dask scheduler``.

Anything with ``map(fn, tasks, desc=...) -> list`` can be passed instead.
Each worker process compiles (or loads from the numba disk cache) the
simulation kernels once, a fraction of a second to a few seconds.
"""

from __future__ import annotations

import multiprocessing
import os
import sys
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from typing import Any, Protocol

from tqdm.auto import tqdm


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
    open inside a ``with`` block.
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
        return ProcessPoolExecutor(max_workers=self.workers, mp_context=ctx)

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
        pool = self._pool or self._new_pool()
        try:
            futures = {pool.submit(fn, task): k for k, task in enumerate(tasks)}
            out: list[Any] = [None] * len(tasks)
            with _progress(len(tasks), desc, self.progress) as bar:
                for fut in as_completed(futures):
                    out[futures[fut]] = fut.result()
                    bar.update()
            return out
        finally:
            if self._pool is None:
                pool.shutdown()


class DaskExecutor:
    """Run tasks on a Dask cluster through ``distributed``.

    Args:
        client: a ``distributed.Client``, or a scheduler address string; ``None``
            starts a ``LocalCluster`` with ``workers`` single-threaded worker processes.
    """

    def __init__(self, client: Any = None, workers: int | None = None, progress: bool = True) -> None:
        try:
            import distributed
        except ImportError as err:  # pragma: no cover - depends on the optional extra
            raise ImportError("the Dask executor needs the optional extra: pip install 'jam_env[dask]'") from err
        self._own = None
        if client is None:
            self._own = distributed.LocalCluster(n_workers=workers or os.cpu_count() or 1,
                                                 threads_per_worker=1, dashboard_address=None)
            client = distributed.Client(self._own)
        elif isinstance(client, str):
            client = distributed.Client(client)
        self.client = client
        self.progress = progress

    def map(self, fn, tasks, desc=""):
        import distributed

        futures = self.client.map(fn, list(tasks), pure=False)
        index = {f.key: k for k, f in enumerate(futures)}
        out: list[Any] = [None] * len(tasks)
        with _progress(len(tasks), desc, self.progress) as bar:
            for fut in distributed.as_completed(futures):
                out[index[fut.key]] = fut.result()
                bar.update()
        return out

    def close(self) -> None:
        """Close the client and any local cluster this executor started."""
        if self._own is not None:
            self.client.close()
            self._own.close()
            self._own = None

    def __enter__(self) -> DaskExecutor:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


EXECUTORS = ("process", "serial", "dask")


def make_executor(kind: str = "process", workers: int | None = None, address: str | None = None,
                  progress: bool = True) -> Executor:
    """An executor by name: ``process`` (default), ``serial`` or ``dask`` (``address`` optional)."""
    if kind == "process":
        return ProcessExecutor(workers, progress)
    if kind == "serial":
        return SerialExecutor(progress)
    if kind == "dask":
        return DaskExecutor(address, workers, progress)
    raise ValueError(f"executor must be one of {EXECUTORS}; got {kind!r}")
