"""Immutable records built often: frozen, slotted dataclasses whose ``__init__`` sets each slot
through its descriptor.

A frozen dataclass's own ``__init__`` sets every field with ``object.__setattr__``, which looks
the field up on the class each time; the twin builds several such records per step (a bar
reading, a snapshot and its parts), where that costs more than the arithmetic they carry.
:func:`slot_init` gives the class an ``__init__`` with the same signature (the same fields, in
order, with the same defaults) that calls each slot's descriptor directly. The record is the
same in every other way: frozen (assignment raises), compared, hashed, printed and pickled as
the dataclass makes it.
"""

import dataclasses
from typing import Any, TypeVar

_Record = TypeVar("_Record", bound=type)


def slot_init(cls: _Record) -> _Record:
    """``cls`` (a ``dataclass(frozen=True, slots=True)`` whose fields are all set by
    ``__init__``, without default factories or ``__post_init__``) with a slot-setting
    ``__init__``."""
    params = getattr(cls, "__dataclass_params__", None)
    if params is None or not params.frozen or "__slots__" not in cls.__dict__:
        raise TypeError(f"{cls.__name__} is not a frozen, slotted dataclass")
    if hasattr(cls, "__post_init__"):
        raise TypeError(f"{cls.__name__} has a __post_init__")
    namespace: dict[str, Any] = {}
    positional: list[str] = []
    keyword: list[str] = []
    body: list[str] = []
    for field in dataclasses.fields(cls):
        name = field.name
        if not field.init or field.default_factory is not dataclasses.MISSING:
            raise TypeError(f"{cls.__name__}.{name} is not a plain field")
        parameter = name
        if field.default is not dataclasses.MISSING:
            namespace[f"_default_{name}"] = field.default
            parameter = f"{name}=_default_{name}"
        (keyword if field.kw_only else positional).append(parameter)
        namespace[f"_set_{name}"] = cls.__dict__[name].__set__
        body.append(f"    _set_{name}(self, {name})")
    signature = ", ".join(["self", *positional, *(["*", *keyword] if keyword else [])])
    source = f"def __init__({signature}) -> None:\n" + "\n".join(body or ["    pass"]) + "\n"
    exec(source, namespace)
    init = namespace["__init__"]
    init.__qualname__ = f"{cls.__qualname__}.__init__"
    init.__module__ = cls.__module__
    dataclass_init = cls.__dict__["__init__"]
    init.__doc__ = dataclass_init.__doc__
    init.__annotations__ = dict(dataclass_init.__annotations__)
    setattr(cls, "__init__", init)  # noqa: B010 (mypy refuses an assignment to __init__)
    return cls
