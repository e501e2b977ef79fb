"""The interpreter around the service's large builds: garbage collection and thread switching.

The builds of a command (reading a nail map, checking a configuration, building twins) run in
worker threads, but the interpreter runs one thread at a time, and two things of the worker's
held the event loop's thread (and so every stream) while a 10 000-nail map was built:

- Collections. A collection stops every thread for as long as it traverses the objects of the
  generations it collects. CPython collects the youngest generation every 700 net allocations,
  the middle one every 10 of those, and the oldest (everything) every 10 of the middle ones
  once the objects promoted since the last full collection exceed a quarter of the long-lived
  ones. A twin on a map of 10 000 nails holds some 40 000 objects: its build set off one to
  three full collections, each traversing the twin being built, the one it replaces, the
  request and the service's own objects, 30-40 ms each on a 2-core machine.
- Switching. A thread that wants the interpreter waits until the one holding it lets go, which
  a busy thread does every switch interval (``sys.getswitchinterval()``, 5 ms). The event loop's
  thread lets go at every wait for its sockets and every system call, and so waited up to 5 ms
  each time it woke while a build ran: a frame's tick, publication and scene update, made of
  several such wake-ups, came late and the stream skipped frames.

:func:`build_hold` is held while a build runs: no automatic collection, and a switch interval
of :data:`BUILD_SWITCH_INTERVAL_S`, so that the event loop's thread gets the interpreter back
within a millisecond. Nested and concurrent builds share one hold; both are put back as they
were when the last ends. Nothing is lost: what the builds left is collected by the automatic
collections once the hold ends, as it would have been, later. Collections the code asks for
(``gc.collect()``) run as ever.

:func:`freeze_long_lived` moves what exists once the service has started (the imports, the
compiled kernels, the app and its routes, the scene) out of the collector's generations for
good, so that no collection traverses it again.
"""

import asyncio
import functools
import gc
import sys
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Final, ParamSpec, TypeVar

P = ParamSpec("P")
T = TypeVar("T")

#: The switch interval while a build runs, s.
BUILD_SWITCH_INTERVAL_S: Final = 0.001

_lock = threading.Lock()
_holds = 0
#: What the first hold found: automatic collection on, and the switch interval.
_was_collecting = False
_switch_interval_s = 0.005


@contextmanager
def build_hold() -> Iterator[None]:
    """No automatic collection (unless it was off) and a short switch interval while the block
    runs, in any thread."""
    global _holds, _was_collecting, _switch_interval_s
    with _lock:
        if _holds == 0:
            _was_collecting = gc.isenabled()
            _switch_interval_s = sys.getswitchinterval()
            gc.disable()
            sys.setswitchinterval(min(_switch_interval_s, BUILD_SWITCH_INTERVAL_S))
        _holds += 1
    try:
        yield
    finally:
        with _lock:
            _holds -= 1
            if _holds == 0:
                sys.setswitchinterval(_switch_interval_s)
                if _was_collecting:
                    gc.enable()


def held(func: Callable[P, T]) -> Callable[P, T]:
    """``func`` run inside :func:`build_hold`."""

    @functools.wraps(func)
    def run(*args: P.args, **kwargs: P.kwargs) -> T:
        with build_hold():
            return func(*args, **kwargs)

    return run


async def build_in_thread(func: Callable[P, T], *args: P.args, **kwargs: P.kwargs) -> T:
    """``func`` run in a worker thread (``asyncio.to_thread``) inside :func:`build_hold`: how a
    command's build is done."""
    return await asyncio.to_thread(held(func), *args, **kwargs)


def freeze_long_lived() -> None:
    """Collect what is garbage now, then keep everything left out of later collections."""
    gc.collect()
    gc.freeze()
