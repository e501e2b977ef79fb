"""The run store and the runner around it: exact round trips, keys, atomic files, resuming.

Everything here runs in this process on cheap functions; the command-level tests (executors,
killed sweeps) are in test_sweeps.py.
"""

import dataclasses
import json
import math
import os
import struct
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from experiments import store as store_module
from experiments.drive import RunResult, Trace
from experiments.runner import Runner
from experiments.store import (
    MISSING,
    RunStore,
    StoreError,
    code_digest,
    decode,
    dumps,
    encode,
    write_atomically,
)
from twin import GyroDrift, TwinConfig


def _round_trip(value: Any) -> Any:
    return decode(json.loads(dumps(encode(value))))


def _bits(value: float) -> bytes:
    return struct.pack("<d", value)


def scaled(x: int, scale: float = 1.0) -> float:
    """A run for the runner's tests: cheap, pure, and counted by the list below."""
    CALLS.append(x)
    return x * scale


def configured(config: TwinConfig, seed: int) -> dict[str, float]:
    return {"seed": float(seed), "bias": config.gyro.drift.bias_dps}


CALLS: list[int] = []


def _trace(n: int) -> Trace:
    rng = np.random.default_rng(1)
    series = [rng.normal(size=n) for _ in range(12)]
    return Trace(
        *series,
        planned_xy_m=rng.normal(size=(4, 2)),
        closed=True,
        nails_xy_m=np.zeros((0, 2)),
        nail_reads_xy_m=rng.normal(size=(3, 2)),
    )


# --- exact encoding -------------------------------------------------------------------------------


def test_a_run_result_with_its_trace_comes_back_bit_for_bit() -> None:
    figures: dict[str, float | int | bool] = {
        "completed": True,
        "samples": 1113,
        "tiny": 5e-324,
        "third": 1.0 / 3.0,
        "negative_zero": -0.0,
        "big": 1.7976931348623157e308,
        "inf": math.inf,
        "nan": math.nan,
    }
    result = RunResult(seed=7, figures=figures, trace=_trace(50))
    back = _round_trip(result)
    assert type(back) is RunResult and back.seed == 7
    assert list(back.figures) == list(figures)  # the order, which the JSON output keeps
    for key, value in figures.items():
        got = back.figures[key]
        assert type(got) is type(value), key
        if isinstance(value, float) and not math.isnan(value):
            assert _bits(got) == _bits(value), key
    assert math.isnan(back.figures["nan"])
    assert back.trace is not None
    for field in dataclasses.fields(Trace):
        want, got = getattr(result.trace, field.name), getattr(back.trace, field.name)
        if isinstance(want, np.ndarray):
            assert got.dtype == want.dtype and got.shape == want.shape, field.name
            assert got.tobytes() == want.tobytes(), field.name
        else:
            assert got == want


@settings(max_examples=200, deadline=None)
@given(st.floats(allow_nan=False))
def test_every_float_comes_back_with_its_bits(value: float) -> None:
    assert _bits(_round_trip(value)) == _bits(value)
    array = _round_trip(np.array([value, -value], dtype=np.float64))
    assert array.tobytes() == np.array([value, -value], dtype=np.float64).tobytes()


values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False) | st.text(),
    lambda inner: (
        st.lists(inner, max_size=4)
        | st.tuples(inner, inner)
        | st.dictionaries(st.text(max_size=6), inner, max_size=4)
    ),
    max_leaves=20,
)


@settings(max_examples=200, deadline=None)
@given(values)
def test_nested_values_come_back_type_for_type(value: Any) -> None:
    back = _round_trip(value)
    assert back == value
    assert repr(back) == repr(value)  # tuples stay tuples, 1 stays 1 and 1.0 stays 1.0


def test_tags_and_odd_keys_are_not_confused_with_data() -> None:
    value = {"__tuple__": [1, 2], 3: "three", (1, 2): None}
    assert _round_trip(value) == value
    assert _round_trip(np.float32(0.1)) == np.float32(0.1)
    assert type(_round_trip(np.int64(3))) is np.int64
    assert _round_trip(np.arange(6, dtype=np.int32).reshape(2, 3)).dtype == np.int32


def test_what_cannot_come_back_exactly_is_refused() -> None:
    with pytest.raises(TypeError):
        encode(object())
    with pytest.raises(TypeError):
        encode(np.array([1 + 2j]))
    with pytest.raises(TypeError):
        encode({1, 2})
    # A file naming a class outside the package is not obeyed.
    with pytest.raises(ValueError, match="refusing"):
        decode({"__dataclass__": "subprocess:Popen", "fields": {"args": ["true"]}})


# --- keys -----------------------------------------------------------------------------------------


def test_a_run_is_keyed_by_its_configuration_and_named_by_its_scalars(tmp_path: Path) -> None:
    store = RunStore(tmp_path)
    base = TwinConfig()
    key = store.key(configured, (base, 3))
    assert key.name == "seed-3"
    assert store.key(configured, (TwinConfig(), 3)).directory == key.directory
    assert store.key(configured, (base, 4)).directory == key.directory
    changed = base.model_copy(
        update={"gyro": base.gyro.model_copy(update={"drift": GyroDrift(bias_dps=0.1)})}
    )
    assert store.key(configured, (changed, 3)).directory != key.directory
    # Defaults are part of the run: scaled(2) and scaled(2, 1.0) are one run, not scaled(2, 2.0).
    assert store.key(scaled, (2,)) == store.key(scaled, (2, 1.0))
    assert store.key(scaled, (2, 2.0)).name == "x-2_scale-2.0"
    assert key.identity["function"] == f"{__name__}.configured"
    assert key.identity["code"] == code_digest(("twin", __name__))


def test_another_version_or_other_code_is_another_directory(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    first = RunStore(tmp_path).key(configured, (TwinConfig(), 0))
    monkeypatch.setattr(store_module, "package_version", lambda: "9.9.9")
    assert RunStore(tmp_path).key(configured, (TwinConfig(), 0)).directory != first.directory
    monkeypatch.undo()
    monkeypatch.setattr(store_module, "code_digest", lambda modules: "other code")
    assert RunStore(tmp_path).key(configured, (TwinConfig(), 0)).directory != first.directory


def test_the_code_digest_follows_the_source(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    package = tmp_path / "digest_probe"
    package.mkdir()
    (package / "__init__.py").write_text("A = 1\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    before = code_digest.__wrapped__(("digest_probe",))
    (package / "__init__.py").write_text("A = 2\n")
    assert code_digest.__wrapped__(("digest_probe",)) != before


# --- files ----------------------------------------------------------------------------------------


def test_a_saved_run_is_loaded_and_a_misplaced_or_broken_one_is_not(tmp_path: Path) -> None:
    store = RunStore(tmp_path)
    key = store.key(configured, (TwinConfig(), 1))
    assert store.load(key) is MISSING
    store.save(key, {"seed": 1.0, "bias": 0.0})
    assert store.load(key) == {"seed": 1.0, "bias": 0.0}
    assert store.count() == 1
    folder = tmp_path / key.directory
    assert json.loads((folder / "config.json").read_text()) == key.identity
    assert not [f for f in folder.iterdir() if f.name.endswith(".tmp")]
    # A run file copied under another seed's name is not taken for that seed.
    other = store.key(configured, (TwinConfig(), 2))
    (folder / f"{other.name}.json").write_text((folder / f"{key.name}.json").read_text())
    assert store.load(other) is MISSING
    (folder / f"{key.name}.json").write_text('{"format": 1, "trunc')
    assert store.load(key) is MISSING
    # A directory whose configuration is not the key's is refused, not mixed in.
    (folder / f"{key.name}.json").write_text(dumps({"x": 1}))
    (folder / "config.json").write_text(json.dumps({"something": "else"}))
    with pytest.raises(StoreError, match="another configuration"):
        RunStore(tmp_path).load(key)


def test_an_interrupted_write_leaves_the_old_file(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    file = tmp_path / "run.json"
    write_atomically(file, "old\n")

    def fail(source: Any, target: Any) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(os, "replace", fail)
    with pytest.raises(KeyboardInterrupt):
        write_atomically(file, "new\n")
    assert file.read_text() == "old\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.json"]


# --- the runner with a store ----------------------------------------------------------------------


def test_resuming_reads_what_is_done_and_computes_the_rest(tmp_path: Path) -> None:
    calls = [(x,) for x in range(6)]
    CALLS.clear()
    with Runner(1, progress=False, store=RunStore(tmp_path)) as runner:
        assert runner.map(scaled, calls[:4], "first") == [0.0, 1.0, 2.0, 3.0]
    assert (runner.computed, runner.reused) == (4, 0)
    CALLS.clear()
    with Runner(1, progress=False, store=RunStore(tmp_path), resume=True) as runner:
        assert runner.map(scaled, calls, "again") == [0.0, 1.0, 2.0, 3.0, 4.0, 5.0]
        assert runner.map(scaled, calls, "cached") == [0.0, 1.0, 2.0, 3.0, 4.0, 5.0]
    assert CALLS == [4, 5]
    assert (runner.computed, runner.reused) == (2, 4)
    # Without --resume everything is computed again (and written over).
    CALLS.clear()
    with Runner(1, progress=False, store=RunStore(tmp_path)) as runner:
        runner.map(scaled, calls, "fresh")
    assert runner.reused == 0
    assert CALLS == [0, 1, 2, 3, 4, 5]


def test_runner_options_that_do_not_go_together() -> None:
    with pytest.raises(ValueError):
        Runner(1, executor="threads")
    with pytest.raises(ValueError):
        Runner(1, scheduler="tcp://127.0.0.1:8786")
    with pytest.raises(ValueError):
        Runner(1, resume=True)
