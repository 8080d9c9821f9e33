"""Running a function over many items on local worker processes, robust to dying workers.

Benchmark trials, dataset scenes and GPD training jobs are independent items; a
:class:`Backend` maps a function over them and yields the results as they finish (in
any order: callers that need an order sort by the item's index). The local backend
runs in-process for one worker, else on a pool of spawned processes (a GL context must
never be forked). A worker that dies (killed, out of memory, a crash in native code)
breaks its pool: the unfinished items run once more in a new pool, and a second death
is one :class:`~redsim.errors.RedsimError`, never a hang; the results already yielded
are kept by the caller.
"""

from __future__ import annotations

import abc
import concurrent.futures as cf
import multiprocessing
import warnings
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures.process import BrokenProcessPool
from typing import Any

from redsim.errors import InvalidValueError, RedsimError


class Backend(abc.ABC):
    """Runs a function over items, yielding results as they finish (any order)."""

    @abc.abstractmethod
    def map(self, fn: Callable[[Any], Any], items: Sequence[Any]) -> Iterator[Any]: ...


class LocalBackend(Backend):
    """In-process (workers = 1) or a local pool of spawned processes."""

    def __init__(self, workers: int = 1) -> None:
        if workers < 1:
            raise InvalidValueError(f"workers must be >= 1, got {workers}")
        self.workers = workers

    def map(self, fn: Callable[[Any], Any], items: Sequence[Any]) -> Iterator[Any]:
        if self.workers == 1 or len(items) <= 1:
            for item in items:
                yield fn(item)
            return
        todo = list(items)
        for attempt in range(2):  # a pool whose worker died is replaced once
            done: set[int] = set()
            try:
                yield from self._pool_map(fn, todo, done)
                return
            except BrokenProcessPool:
                lost = [item for k, item in enumerate(todo) if k not in done]
                if attempt == 1:
                    raise RedsimError(
                        f"a worker process died twice (killed, out of memory or crashed); "
                        f"{len(lost)} item(s) did not finish, the finished ones are kept"
                    ) from None
                warnings.warn(
                    f"a worker process died; {len(lost)} unfinished item(s) run again in a new pool",
                    RuntimeWarning,
                    stacklevel=2,
                )
                todo = lost

    def _pool_map(
        self, fn: Callable[[Any], Any], items: list[Any], done: set[int]
    ) -> Iterator[Any]:
        ctx = multiprocessing.get_context("spawn")  # GL contexts must not be forked
        # No max_tasks_per_child: on CPython 3.11 a pool whose workers retire that way
        # never starts their replacements and hangs (tests/test_benchmark.py).
        with cf.ProcessPoolExecutor(
            max_workers=min(self.workers, len(items)), mp_context=ctx
        ) as pool:
            futures = {pool.submit(fn, item): k for k, item in enumerate(items)}
            for fut in cf.as_completed(futures):
                result = fut.result()  # BrokenProcessPool when a worker died
                done.add(futures[fut])
                yield result
