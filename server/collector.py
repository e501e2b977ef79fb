"""The cyclic garbage collector around the service's large builds.

A collection stops every thread of the process, the event loop's (and so every stream)
included, for as long as it traverses the objects of the generations it collects. CPython
collects the youngest generation every 700 net allocations, the middle one every 10 of those,
and the oldest (everything) every 10 of the middle ones once the objects promoted since the
last full collection exceed a quarter of the long-lived ones. Building a twin on a map of
10 000 nails allocates some 40 000 lasting objects beside the twin it replaces: that set off
one to three full collections in the middle of the build, each traversing both twins, the
request and the service's own objects, 30-90 ms on a 2-core machine (one to four frames at
50 Hz), on top of the build's own competition for the interpreter.

:func:`collections_held` holds automatic collections back while a build runs in a worker
thread (nested and concurrent builds share one hold: collections resume when the last ends).
Nothing is lost: what the build left is collected by the next automatic collections once the
hold ends, generation by generation, as it would have been, only later and in shorter pieces.
Collections the code asks for (``gc.collect()``) run as ever.

:func:`freeze_long_lived` moves what exists once the service has started (the imports, the
compiled kernels, the app and its routes, the scene) out of the collector's generations for
good, so that no collection traverses it again.
"""

import functools
import gc
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import ParamSpec, TypeVar

P = ParamSpec("P")
T = TypeVar("T")

_lock = threading.Lock()
_holds = 0
#: Whether automatic collection was on when the first hold began (it is put back as it was).
_was_enabled = False


@contextmanager
def collections_held() -> Iterator[None]:
    """No automatic collection while the block runs (in any thread), unless they were off."""
    global _holds, _was_enabled
    with _lock:
        if _holds == 0:
            _was_enabled = gc.isenabled()
            gc.disable()
        _holds += 1
    try:
        yield
    finally:
        with _lock:
            _holds -= 1
            if _holds == 0 and _was_enabled:
                gc.enable()


def held(func: Callable[P, T]) -> Callable[P, T]:
    """``func`` run inside :func:`collections_held` (for ``asyncio.to_thread``)."""

    @functools.wraps(func)
    def run(*args: P.args, **kwargs: P.kwargs) -> T:
        with collections_held():
            return func(*args, **kwargs)

    return run


def freeze_long_lived() -> None:
    """Collect what is garbage now, then keep everything left out of later collections."""
    gc.collect()
    gc.freeze()
