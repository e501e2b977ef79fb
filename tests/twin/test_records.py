"""Records with a slot-setting ``__init__`` behave as the frozen dataclasses they are."""

import dataclasses
import inspect
import pickle
from dataclasses import dataclass, field

import pytest

from twin.records import slot_init


@dataclass(frozen=True, slots=True)
class _Plain:
    x: float
    label: str = "none"
    weight: float = field(default=1.0, kw_only=True)


@slot_init
@dataclass(frozen=True, slots=True)
class _Fast:
    x: float
    label: str = "none"
    weight: float = field(default=1.0, kw_only=True)


def test_the_signature_and_the_fields_are_the_dataclass_s() -> None:
    assert str(inspect.signature(_Fast)) == str(inspect.signature(_Plain))
    assert [f.name for f in dataclasses.fields(_Fast)] == ["x", "label", "weight"]
    record = _Fast(2.0, weight=3.0)
    assert (record.x, record.label, record.weight) == (2.0, "none", 3.0)
    assert repr(record) == "_Fast(x=2.0, label='none', weight=3.0)"
    with pytest.raises(TypeError):
        _Fast()  # type: ignore[call-arg]
    with pytest.raises(TypeError):
        _Fast(1.0, "a", 2.0)  # type: ignore[misc]


def test_the_record_stays_frozen_comparable_and_picklable() -> None:
    record = _Fast(1.5, "a")
    with pytest.raises(dataclasses.FrozenInstanceError):
        record.x = 2.0  # type: ignore[misc]
    assert record == _Fast(1.5, "a") and hash(record) == hash(_Fast(1.5, "a"))
    assert pickle.loads(pickle.dumps(record)) == record
    assert dataclasses.replace(record, label="b") == _Fast(1.5, "b")
    assert not hasattr(record, "__dict__")


def test_only_frozen_slotted_plain_dataclasses_are_taken() -> None:
    @dataclass(frozen=True)
    class NoSlots:
        x: float

    @dataclass(slots=True)
    class NotFrozen:
        x: float

    @dataclass(frozen=True, slots=True)
    class Factory:
        x: list[float] = field(default_factory=list)

    for cls in (NoSlots, NotFrozen, Factory):
        with pytest.raises(TypeError):
            slot_init(cls)
