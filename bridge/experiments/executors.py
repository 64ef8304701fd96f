"""Where the runs of a sweep or a tuning execute: this machine's cores or a Dask cluster.

Both executors have one interface (:class:`Executor`): ``submit(fn, arg)`` returns a handle,
``next_done()`` blocks until some submitted task has finished and returns its handle with the
result or the exception, and ``map(fn, args)`` is an ordered, blocking map (the map-like callable
that ``scipy.optimize.differential_evolution(workers=...)`` accepts).

The task functions themselves (:func:`bridge.experiments.sweep.execute_run`) start one fresh
Python process per simulation (libsumo runs one simulation per process), so the local executor
only needs threads to wait on those processes, and a Dask worker runs exactly the same function
unchanged.
"""

from __future__ import annotations

import concurrent.futures as cf
import os
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterable
from typing import Any

from swarmcity.errors import ConfigError

__all__ = ["DaskExecutor", "Executor", "LocalExecutor", "make_executor"]


class Executor(ABC):
    """Runs picklable ``fn(arg)`` tasks somewhere; results come back as they finish."""

    #: How many tasks run at once (for messages and DE's population split).
    workers: int = 1

    @abstractmethod
    def submit(self, fn: Callable[[Any], Any], arg: Any) -> Any:
        """Start ``fn(arg)``; return an opaque handle."""

    @abstractmethod
    def next_done(self) -> tuple[Any, Any, BaseException | None]:
        """Block until a submitted task finishes: (handle, result, exception or None)."""

    @abstractmethod
    def pending(self) -> int:
        """Number of submitted tasks not yet returned by :meth:`next_done`."""

    def map(self, fn: Callable[[Any], Any], args: Iterable[Any]) -> list[Any]:
        """``[fn(a) for a in args]`` in parallel, in order; the first exception is raised."""
        handles = [self.submit(fn, a) for a in args]
        index = {id(h): i for i, h in enumerate(handles)}
        out: list[Any] = [None] * len(handles)
        error: BaseException | None = None
        for _ in handles:
            h, res, exc = self.next_done()
            if exc is not None and error is None:
                error = exc
            out[index[id(h)]] = res
        if error is not None:
            raise error
        return out

    def __call__(self, fn: Callable[[Any], Any], args: Iterable[Any]) -> list[Any]:
        """Map-like call (``differential_evolution(workers=executor)``)."""
        return self.map(fn, args)

    def close(self) -> None:  # noqa: B027 - optional hook
        """Release the workers."""

    def __enter__(self) -> Executor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class LocalExecutor(Executor):
    """This machine: ``workers`` tasks at once (threads that each wait on one run process)."""

    def __init__(self, workers: int | None = None) -> None:
        n = workers if workers is not None else (os.cpu_count() or 1)
        if n < 1:
            raise ConfigError("--workers", "workers", f"expected at least 1, got {n}")
        self.workers = n
        self._pool = cf.ThreadPoolExecutor(max_workers=n, thread_name_prefix="swarmcity-run")
        self._futures: set[cf.Future[Any]] = set()

    def submit(self, fn: Callable[[Any], Any], arg: Any) -> cf.Future[Any]:
        fut = self._pool.submit(fn, arg)
        self._futures.add(fut)
        return fut

    def next_done(self) -> tuple[Any, Any, BaseException | None]:
        if not self._futures:
            raise RuntimeError("no task pending")
        done, _ = cf.wait(self._futures, return_when=cf.FIRST_COMPLETED)
        fut = next(iter(done))
        self._futures.discard(fut)
        exc = fut.exception()
        return fut, (None if exc is not None else fut.result()), exc

    def pending(self) -> int:
        return len(self._futures)

    def close(self) -> None:
        for f in self._futures:
            f.cancel()
        self._pool.shutdown(wait=True, cancel_futures=True)


class DaskExecutor(Executor):
    """An existing Dask distributed cluster, reached through its scheduler address."""

    def __init__(self, address: str) -> None:
        try:
            from distributed import Client, as_completed
        except ImportError:  # pragma: no cover - depends on the install
            raise ConfigError(
                "--scheduler",
                "scheduler",
                "needs Dask distributed: pip install 'swarmcity[sweep]' (dask[distributed])",
            ) from None
        try:
            self._client = Client(address, timeout="20s")
        except OSError as exc:
            raise ConfigError(
                "--scheduler", "scheduler", f"cannot reach the Dask scheduler {address}: {exc}"
            ) from None
        threads = self._client.nthreads()
        self.workers = max(1, sum(threads.values()))
        self._ac = as_completed([], with_results=False)
        self._n = 0

    def submit(self, fn: Callable[[Any], Any], arg: Any) -> Any:
        fut = self._client.submit(fn, arg, pure=False)
        self._ac.add(fut)
        self._n += 1
        return fut

    def next_done(self) -> tuple[Any, Any, BaseException | None]:
        if self._n == 0:
            raise RuntimeError("no task pending")
        fut = next(self._ac)
        self._n -= 1
        if fut.status == "error":
            exc = fut.exception()
            return fut, None, exc if isinstance(exc, BaseException) else RuntimeError(str(exc))
        if fut.status == "cancelled":
            return fut, None, RuntimeError("task cancelled by the Dask cluster")
        return fut, fut.result(), None

    def pending(self) -> int:
        return self._n

    def close(self) -> None:
        self._client.close()


def make_executor(workers: int | None = None, scheduler: str | None = None) -> Executor:
    """The Dask executor when a scheduler address is given, else the local one."""
    if scheduler:
        return DaskExecutor(scheduler)
    return LocalExecutor(workers)
