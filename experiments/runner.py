"""Running many independent runs: in this process, over a process pool or on a Dask cluster.

Each run is a pure function of its arguments (a configuration and a seed), so where it runs
cannot change its result: results are returned in the order the runs were listed, whatever
order the workers finish in, and the same seeds give the same numbers on any ``--jobs`` and
either executor (``processes``: a :class:`~concurrent.futures.ProcessPoolExecutor` on this
machine; ``dask``: :mod:`experiments.cluster`, Dask's ``concurrent.futures`` executor).

Results are kept for the whole command, keyed by the function and its arguments, so ``all``
does not drive again a run that two experiments share (the improved and conventional laps of
Table 3 are also the ablation's first and last rows and the sweep's default points).

With a :class:`~experiments.store.RunStore` every run is written to disk the moment it is
back, so an interrupted command loses only the runs in flight; with ``resume`` the runs found
there are read instead of computed (:attr:`Runner.reused`, against :attr:`Runner.computed`).
"""

import ctypes
import multiprocessing
import os
import signal
import sys
from collections.abc import Callable, Hashable, Sequence
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from types import TracebackType
from typing import TYPE_CHECKING, Any, Self, TypeVar

import tqdm

from experiments.store import MISSING, RunKey, RunStore

if TYPE_CHECKING:
    from experiments.cluster import DaskCluster

R = TypeVar("R")

EXECUTORS = ("processes", "dask")

# tqdm's monitor is a thread; a process that forks workers should not have threads running.
tqdm.tqdm.monitor_interval = 0


#: Linux's prctl option that sends the calling process a signal when its parent dies.
_PR_SET_PDEATHSIG = 1


def _exit_with_parent(parent: int) -> None:
    """Initialiser of a pool worker: be killed when the command is (SIGKILL leaves no orphans).

    A forked worker shares the pipes of its siblings, so it would not see the parent go and
    would wait for work for ever. Linux only; elsewhere the worker is left as it was.
    """
    if not sys.platform.startswith("linux"):
        return
    try:
        # The interpreter's own symbols include the C library's prctl.
        ctypes.CDLL(None).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)
    except (OSError, AttributeError):
        return
    if os.getppid() != parent:  # the parent died before the request was made
        os._exit(1)


def default_jobs() -> int:
    """All the cores this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not on every platform
        return max(1, os.cpu_count() or 1)


class Runner:
    """Runs lists of calls and caches their results.

    ``executor="processes"``: ``jobs`` processes (1: in this process). ``executor="dask"``: on
    the Dask scheduler at ``scheduler``, or on a local cluster of ``jobs`` worker processes.
    """

    def __init__(
        self,
        jobs: int,
        progress: bool = True,
        *,
        executor: str = "processes",
        scheduler: str | None = None,
        store: RunStore | None = None,
        resume: bool = False,
    ) -> None:
        if jobs < 1:
            raise ValueError("jobs must be at least 1")
        if executor not in EXECUTORS:
            raise ValueError(f"executor is one of {', '.join(EXECUTORS)}, not {executor!r}")
        if scheduler is not None and executor != "dask":
            raise ValueError("a scheduler address goes with the dask executor")
        if resume and store is None:
            raise ValueError("resuming needs a run store")
        self.jobs = jobs
        self.progress = progress
        self.executor = executor
        self.scheduler = scheduler
        self.store = store
        self.resume = resume
        #: Runs computed by this runner, and runs read from the store instead.
        self.computed = 0
        self.reused = 0
        self._pool: ProcessPoolExecutor | None = None
        self._cluster: DaskCluster | None = None
        self._cache: dict[Hashable, Any] = {}

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def close(self) -> None:
        if self._cluster is not None:
            self._cluster.close()
            self._cluster = None
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def _submit(self, fn: Callable[..., R], args: tuple[Hashable, ...]) -> Future[R]:
        """Start ``fn(*args)`` on the executor (started on first use)."""
        if self.executor == "dask":
            if self._cluster is None:
                from experiments.cluster import DaskCluster

                self._cluster = DaskCluster(self.jobs, self.scheduler)
            return self._cluster.submit(fn, *args)
        if self._pool is None:
            # fork starts a worker in milliseconds with the twin already imported; elsewhere the
            # platform's default (spawn) re-imports it once per worker.
            methods = multiprocessing.get_all_start_methods()
            context = multiprocessing.get_context("fork" if "fork" in methods else None)
            self._pool = ProcessPoolExecutor(
                max_workers=self.jobs,
                mp_context=context,
                initializer=_exit_with_parent,
                initargs=(os.getpid(),),
            )
        return self._pool.submit(fn, *args)

    def _in_process(self, todo: int) -> bool:
        """Whether to compute here rather than start or use workers."""
        return self.executor == "processes" and (self.jobs == 1 or todo <= 1)

    def map(
        self, fn: Callable[..., R], calls: Sequence[tuple[Hashable, ...]], desc: str
    ) -> list[R]:
        """``[fn(*args) for args in calls]``, computed by the pool; in the order of ``calls``."""
        keys: list[Hashable] = [(fn.__module__, fn.__qualname__, args) for args in calls]
        todo: dict[Hashable, tuple[Hashable, ...]] = {}
        for key, args in zip(keys, calls, strict=True):
            if key not in self._cache and key not in todo:
                todo[key] = args
        stored: dict[Hashable, RunKey] = {}
        if self.store is not None:
            stored = {key: self.store.key(fn, args) for key, args in todo.items()}
        if self.resume and self.store is not None:
            for key in list(todo):
                result = self.store.load(stored[key])
                if result is not MISSING:
                    self._cache[key] = result
                    self.reused += 1
                    del todo[key]
        bar = tqdm.tqdm(
            total=len(calls),
            initial=len(calls) - len(todo),
            desc=desc,
            unit="run",
            file=sys.stderr,
            disable=not self.progress,
            dynamic_ncols=True,
        )

        def finished(key: Hashable, result: R) -> None:
            self._cache[key] = result
            if self.store is not None:
                self.store.save(stored[key], result)
            self.computed += 1
            bar.update()

        try:
            if not todo:
                pass
            elif self._in_process(len(todo)):
                for key, args in todo.items():
                    finished(key, fn(*args))
            else:
                futures: dict[Future[R], Hashable] = {
                    self._submit(fn, args): key for key, args in todo.items()
                }
                try:
                    for future in as_completed(futures):
                        finished(futures.pop(future), future.result())
                except BaseException:
                    for future in futures:
                        future.cancel()
                    raise
        finally:
            bar.close()
        return [self._cache[key] for key in keys]
