"""Builds run with automatic collections held back and a short switch interval, and both are
put back as they were once the last build ends; the service's builds run so."""

import asyncio
import gc
import sys
import threading
from collections.abc import Iterator

import pytest

from server.app import create_app
from server.collector import (
    BUILD_SWITCH_INTERVAL_S,
    build_hold,
    build_in_thread,
    freeze_long_lived,
    held,
)
from server.settings import ServerSettings
from tests.server.conftest import local_client
from twin import Twin, TwinConfig


@pytest.fixture(autouse=True)
def interpreter_as_found() -> Iterator[None]:
    collecting, interval = gc.isenabled(), sys.getswitchinterval()
    yield
    sys.setswitchinterval(interval)
    if collecting:
        gc.enable()
    else:
        gc.disable()


def test_a_hold_stops_collections_and_shortens_switching_until_it_ends() -> None:
    gc.enable()
    sys.setswitchinterval(0.005)
    with build_hold():
        assert not gc.isenabled()
        assert sys.getswitchinterval() == pytest.approx(BUILD_SWITCH_INTERVAL_S)
    assert gc.isenabled()
    assert sys.getswitchinterval() == pytest.approx(0.005)


def test_nested_and_concurrent_holds_end_with_the_last() -> None:
    gc.enable()
    inside = threading.Event()
    release = threading.Event()

    def other_build() -> None:
        with build_hold():
            inside.set()
            release.wait(10)

    worker = threading.Thread(target=other_build)
    with build_hold():
        worker.start()
        assert inside.wait(10)
        with build_hold():
            assert not gc.isenabled()
        assert not gc.isenabled()
    assert not gc.isenabled()  # the other thread's build still runs
    release.set()
    worker.join(10)
    assert gc.isenabled()


def test_collections_switched_off_before_stay_off_and_a_failing_build_ends_its_hold() -> None:
    gc.disable()
    sys.setswitchinterval(0.002)
    with pytest.raises(ValueError), build_hold():
        raise ValueError("the build failed")
    assert not gc.isenabled()
    assert sys.getswitchinterval() == pytest.approx(0.002)


def test_held_runs_the_function_inside_a_hold() -> None:
    gc.enable()

    def build(a: int, *, b: int) -> tuple[int, bool]:
        return a + b, gc.isenabled()

    assert held(build)(1, b=2) == (3, False)
    assert gc.isenabled()


def test_a_build_in_a_thread_runs_in_a_worker_inside_a_hold() -> None:
    gc.enable()

    def build(a: int, *, b: int) -> tuple[int, bool, bool]:
        return a + b, gc.isenabled(), threading.current_thread() is threading.main_thread()

    assert asyncio.run(build_in_thread(build, 1, b=2)) == (3, False, False)
    assert gc.isenabled()


def test_what_is_frozen_is_kept_out_of_collections() -> None:
    try:
        freeze_long_lived()
        assert gc.get_freeze_count() > 0
    finally:
        gc.unfreeze()


def test_the_service_builds_its_twins_inside_a_hold() -> None:
    seen: list[tuple[bool, float]] = []

    def factory(config: TwinConfig, seed: int) -> Twin:
        seen.append((gc.isenabled(), sys.getswitchinterval()))
        return Twin(config, seed=seed)

    gc.enable()
    sys.setswitchinterval(0.005)
    settings = ServerSettings(log_level="warning")
    with local_client(create_app(settings, twin_factory=factory)) as client:
        seen.clear()
        response = client.put("/api/path", json={"preset": "curve"})
        assert response.status_code == 200, response.text
        assert seen
        assert all(not collecting for collecting, _ in seen)
        assert all(interval == pytest.approx(BUILD_SWITCH_INTERVAL_S) for _, interval in seen)
        assert gc.isenabled()
        assert sys.getswitchinterval() == pytest.approx(0.005)
