"""Runs on a Dask cluster: a running one (``--scheduler ADDRESS``) or one started on this machine.

Dask's own ``concurrent.futures`` executor (:meth:`distributed.Client.get_executor`) stands in
for the process pool, so :class:`experiments.runner.Runner` submits, collects and cancels runs
the same way on either. Without an address a :class:`distributed.LocalCluster` is started: one
worker process per job, one thread each (a run is single-threaded Python; more threads per
process would only contend for the GIL), no dashboard; the workers start with SIGINT ignored,
so that Ctrl-C stops the sweep here (the finished runs kept, the cluster closed) rather than
killing each worker with a traceback.

A run's arguments and result travel by pickle, which carries float64 arrays and numbers bit
for bit, so where a run is computed cannot change its result. What can is the code the workers
run: before the first run of a function the workers' digest of the code its results depend on
(:func:`experiments.store.code_digest`) is compared with this machine's, and a cluster running
other code is refused; every run checks it again on the worker that takes it, so that a worker
joining later is held to the same code.

A remote scheduler is asked to pass the results on (``direct_to_workers=False``), so only its
address has to be reachable; how long to wait for it is Dask's own setting
(``DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT``, 30 s by default), and a scheduler without
workers is given :data:`WORKERS_TIMEOUT_S` for one to join.

``distributed`` comes with the ``experiments`` extra; it is imported only when a cluster is asked
for, as it takes a while to import and the process pool does without it.
"""

import logging
import os
import signal
import socket
import threading
from collections.abc import Callable, Iterator
from concurrent.futures import Executor, Future
from contextlib import contextmanager
from typing import Any, TypeVar

from experiments.store import code_digest, result_modules

#: How long a scheduler may be without workers before the command gives up, s.
WORKERS_TIMEOUT_S = 120.0

R = TypeVar("R")


class ClusterError(RuntimeError):
    """The cluster cannot be reached, or cannot run the runs; the message says why."""


def run_checked(expected: str, modules: tuple[str, ...], fn: Callable[..., R], *args: Any) -> R:
    """``fn(*args)`` on a worker, unless the worker's code of ``modules`` is not ``expected``."""
    found = code_digest(modules)
    if found != expected:
        raise ClusterError(
            f"the Dask worker on {socket.gethostname()} (pid {os.getpid()}) runs other code of "
            f"{', '.join(modules)} than the command: rebuild or reinstall the workers"
        )
    return fn(*args)


def require_distributed() -> None:
    """Import ``distributed`` (``ModuleNotFoundError`` naming it when it is not installed)."""
    import distributed  # noqa: F401


@contextmanager
def _sigint_ignored() -> Iterator[None]:
    """SIGINT ignored while the local workers start, so that they inherit its being ignored.

    Ctrl-C reaches every process of the terminal's process group: the workers would die with a
    traceback each instead of leaving this process to stop the sweep and close the cluster.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


class DaskCluster:
    """A client of a Dask cluster (started here when no ``scheduler`` address is given)."""

    def __init__(self, jobs: int, scheduler: str | None) -> None:
        import distributed

        self.scheduler = scheduler
        self._cluster: Any = None
        self._checked: set[tuple[str, ...]] = set()
        self.client: Any = None
        self.executor: Executor | None = None
        try:
            if scheduler is None:
                with _sigint_ignored():
                    self._cluster = distributed.LocalCluster(
                        n_workers=jobs,
                        threads_per_worker=1,
                        processes=True,
                        host="127.0.0.1",
                        dashboard_address=None,
                        silence_logs=logging.ERROR,
                    )
                self.client = distributed.Client(self._cluster)
            else:
                # Results come back through the scheduler: the workers' own addresses (inside
                # a container network, say) need not be reachable from here.
                self.client = distributed.Client(scheduler, direct_to_workers=False)
        except (OSError, TimeoutError) as error:
            self.close()
            where = f"the Dask scheduler at {scheduler}" if scheduler else "a local Dask cluster"
            raise ClusterError(f"cannot reach {where}: {error}") from error
        except RuntimeError as error:  # what distributed raises when a worker does not start
            self.close()
            cause = error.__cause__ or error
            raise ClusterError(f"cannot start a local Dask cluster: {cause}") from error
        self.executor = self.client.get_executor(pure=False)

    def _wait_for_a_worker(self) -> None:
        """A scheduler started a moment ago may not have its workers yet: wait for one."""
        try:
            self.client.wait_for_workers(1, timeout=WORKERS_TIMEOUT_S)
        except (TimeoutError, OSError) as error:
            raise ClusterError(
                f"no Dask worker joined the scheduler at {self.scheduler} within "
                f"{WORKERS_TIMEOUT_S:g} s"
            ) from error

    def check_code(self, modules: tuple[str, ...]) -> None:
        """Refuse a cluster whose workers run other code for ``modules`` than this machine.

        This asks the workers there are now, so that a wrong cluster is refused before a run is
        sent; a worker that joins later is checked by every run it is given (:func:`run_checked`).
        """
        if modules in self._checked:
            return
        if self.scheduler is not None:
            self._wait_for_a_worker()
        here = code_digest(modules)
        try:
            theirs: dict[str, str] = self.client.run(code_digest, modules)
        except Exception as error:  # whatever a worker raised, it cannot run the runs
            raise ClusterError(
                f"the Dask workers cannot run the experiments ({type(error).__name__}: {error}); "
                "they need this package installed (the agv-twin image)"
            ) from error
        other = sorted(worker for worker, digest in theirs.items() if digest != here)
        if other:
            raise ClusterError(
                f"{len(other)} of {len(theirs)} Dask workers run other code of "
                f"{', '.join(modules)} than this machine ({', '.join(other[:3])}); results would "
                "not be this version's: rebuild or reinstall the workers"
            )
        self._checked.add(modules)

    def submit(self, fn: Callable[..., R], *args: Any) -> Future[R]:
        """Send the run ``fn(*args)`` to the cluster, to be run by a worker with this code."""
        if self.executor is None:
            raise ClusterError("the Dask client is closed")
        modules = result_modules(fn)
        self.check_code(modules)
        future: Future[R] = self.executor.submit(
            run_checked, code_digest(modules), modules, fn, *args
        )
        return future

    def close(self) -> None:
        if self.executor is not None:
            self.executor.shutdown(wait=False)  # cancels what has not run
            self.executor = None
        if self.client is not None:
            self.client.close()
            self.client = None
        if self._cluster is not None:
            self._cluster.close()
            self._cluster = None
