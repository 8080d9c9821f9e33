"""Running a function over many items on worker processes, robust to dying workers.

Benchmark trials, dataset scenes and GPD training jobs are independent items; a
:class:`Backend` maps a function over them and yields the results as they finish (in
any order: callers that need an order sort by the item's index). The local backend
runs in-process for one worker, else on a pool of spawned processes (a GL context must
never be forked). A worker that dies (killed, out of memory, a crash in native code)
breaks its pool: the unfinished items run once more in a new pool, and a second death
is one :class:`~redsim.errors.RedsimError`, never a hang; the results already yielded
are kept by the caller.

:class:`RayBackend` runs the same items as Ray tasks, one CPU each, on a running
cluster (``address``) or on a Ray instance started on this machine. Every worker
renders headless (``MUJOCO_GL=egl`` unless set) and imports redsim as this process
does; a task whose worker died is retried once by Ray. Results come back as they
finish, as with the local pool, so records are appended in finishing order and the
summary sorts them. ``make_backend("local"|"ray", workers, address)`` picks one.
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


BACKENDS = ("local", "ray")
RAY_INSTALL = 'pip install "redsim[ray]"'


class RayBackend(Backend):
    """Items as Ray tasks (one CPU each) on a cluster or a local Ray instance.

    Args:
      address: a running cluster (``ray://host:10001``, ``auto``, ...); None starts a
        local instance with ``workers`` CPUs (or joins the one this process started).
      workers: CPUs of a local instance; on a cluster, how many tasks run at once at
        most (None: as many as the cluster gives).
      env_vars: extra environment of every worker (``MUJOCO_GL=egl`` is set unless given).
    """

    def __init__(
        self,
        address: str | None = None,
        workers: int | None = None,
        env_vars: dict[str, str] | None = None,
    ) -> None:
        try:
            import ray
        except ImportError:
            raise RedsimError(f"the ray backend needs Ray: {RAY_INSTALL}") from None
        if workers is not None and workers < 1:
            raise InvalidValueError(f"workers must be >= 1, got {workers}")
        import os

        self._ray = ray
        self.address = address
        self.workers = workers
        self.env_vars = {"MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"), **(env_vars or {})}
        for key in ("REDSIM_CACHE", "REDSIM_ASSETS", "REDSIM_TASKS", "REDSIM_DATA"):
            if key in os.environ and key not in self.env_vars:
                self.env_vars[key] = os.environ[key]

    def _init(self) -> None:
        ray = self._ray
        if ray.is_initialized():
            return
        kwargs: dict[str, Any] = {
            "runtime_env": {"env_vars": self.env_vars},
            "log_to_driver": False,
            "include_dashboard": False,
        }
        if self.address is None:
            kwargs["num_cpus"] = self.workers or 1
        try:
            ray.init(address=self.address, **kwargs)
        except Exception as exc:  # ConnectionError, ValueError, ...
            raise RedsimError(
                f"cannot start or join Ray (address {self.address!r}): {type(exc).__name__}: {exc}"
            ) from exc

    def map(self, fn: Callable[[Any], Any], items: Sequence[Any]) -> Iterator[Any]:
        if not items:
            return
        self._init()
        ray = self._ray
        task = ray.remote(num_cpus=1, max_retries=1)(fn)
        limit = self.workers or len(items)
        todo = list(items)
        pending: list[Any] = []
        while todo or pending:
            while todo and len(pending) < limit:
                pending.append(task.remote(todo.pop(0)))
            ready, pending = ray.wait(pending, num_returns=1)
            try:
                yield ray.get(ready[0])
            except ray.exceptions.RayError as exc:
                raise RedsimError(
                    f"a Ray task failed twice ({type(exc).__name__}): {str(exc).splitlines()[0]}; "
                    "the finished items are kept"
                ) from None


def make_backend(name: str, workers: int = 1, address: str | None = None) -> Backend:
    """The ``local`` process pool (default) or the ``ray`` backend by name."""
    if name == "local":
        if address is not None:
            raise InvalidValueError("--address is for the ray backend")
        return LocalBackend(workers)
    if name == "ray":
        return RayBackend(address, workers)
    from redsim.errors import UnknownNameError

    raise UnknownNameError("backend", name, BACKENDS)
