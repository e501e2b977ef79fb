"""The run store: every finished run kept on disk as it completes, so that a sweep can resume.

A run is a call ``fn(*args)`` whose result depends on nothing else (:func:`experiments.drive.drive`
on a configuration and a seed). The store keeps one JSON file per run::

    DIR/runs/<config-hash>/config.json            what the hash stands for
    DIR/runs/<config-hash>/seed-3_trace-false.json one run: its scalar arguments and its result

The key of a run, and what it is never mixed with:

- ``<config-hash>`` is the SHA-256 (first 20 hex digits) of the canonical JSON (sorted keys, no
  spaces) of the run's function, the package's version, a digest of the code the result depends
  on (the ``twin`` package and the function's own module) and every argument that is not a
  scalar (the configuration, as ``model_dump(mode="json")``). A changed configuration, version
  or model therefore lands in another directory and never meets the old results;
- the file's name spells the scalar arguments (seed, flags), bound to the function's parameter
  names with the defaults applied, so ``drive(c, 3)`` and ``drive(c, 3, False)`` are one run;
- each file repeats its function and arguments, and ``config.json`` its directory's, and both
  are checked on reading, so a file in the wrong place is recomputed rather than trusted.

Why one file per run and not an append-only JSONL log: a file is written to a temporary name,
flushed to disk (``fsync``) and renamed over its final name, and a rename is atomic, so a reader
sees a whole run or none, whoever is writing and however the writer died; nothing has to repair
a torn last line. Runs that carry traces (a few hundred kB of arrays) do not bloat a log that
every resume must parse; finding whether a run is done is a look-up of one name; two sweeps
writing into the same directory need no lock; and the results of an old configuration are a
directory to delete. A SIGKILL or Ctrl-C cannot lose a renamed file (the kernel holds it); the
file's ``fsync`` keeps a power cut from leaving a renamed but empty file, and a directory entry
lost to one costs only a recomputation. What a killed sweep loses is the runs in flight.

Exact round trip (:func:`encode`, :func:`decode`): results are dataclasses of floats, ints,
bools, strings, dicts and numpy arrays. JSON numbers are written by ``repr``, which is exact for
float64 (−0.0 included; NaN and ±∞ as Python's ``NaN``/``Infinity``); arrays keep their dtype and
shape; tuples, numpy scalars, dataclasses and dicts whose keys JSON cannot carry are tagged, so
what is read back is equal, type for type and bit for bit, to what was written.
"""

import dataclasses
import hashlib
import importlib
import inspect
import json
import os
import re
import secrets
from collections.abc import Callable, Hashable, Iterable, Sequence
from contextlib import suppress
from functools import cache
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

import numpy as np
import pydantic

__all__ = [
    "FORMAT",
    "MISSING",
    "RESULT_PACKAGES",
    "RunKey",
    "RunStore",
    "StoreError",
    "code_digest",
    "decode",
    "encode",
    "package_version",
]

#: The layout of the files; a store written in another layout is not read.
FORMAT = 1
#: The packages whose code a run's result depends on, besides the run function's own module.
RESULT_PACKAGES = ("twin",)
#: Dataclasses are rebuilt from a file only from these packages.
DECODABLE_PACKAGES = ("experiments", "twin")
#: numpy dtypes an array may have in a result (kinds: bool, signed, unsigned, float).
ARRAY_KINDS = "biuf"
#: Scalar argument values that may appear in a file's name as they are.
_NAME_SAFE = re.compile(r"[A-Za-z0-9.+-]{1,40}")
HASH_DIGITS = 20


class StoreError(RuntimeError):
    """A run store that cannot be used (a file of another layout, a directory of another key)."""


class _Missing:
    def __repr__(self) -> str:
        return "MISSING"


#: What :meth:`RunStore.load` returns for a run that is not (validly) in the store.
MISSING: Any = _Missing()


def package_version() -> str:
    """The installed version of agv-twin (``0.0.0`` for a source tree never installed)."""
    try:
        return version("agv-twin")
    except PackageNotFoundError:
        return "0.0.0"


def _module_files(name: str) -> list[tuple[str, Path]]:
    module = importlib.import_module(name)
    paths = getattr(module, "__path__", None)
    if paths is not None:
        files = []
        for folder in map(Path, paths):
            files += [(f"{name}/{p.relative_to(folder)}", p) for p in folder.rglob("*.py")]
        return sorted(files)
    file = getattr(module, "__file__", None)
    if file is None:
        raise StoreError(f"module {name} has no source file to fingerprint")
    return [(f"{name}.py", Path(file))]


@cache
def code_digest(modules: tuple[str, ...]) -> str:
    """SHA-256 of the source of ``modules`` (a package: every ``.py`` file under it)."""
    digest = hashlib.sha256()
    for name in sorted(set(modules)):
        for relative, file in _module_files(name):
            digest.update(relative.encode())
            digest.update(b"\0")
            digest.update(file.read_bytes())
            digest.update(b"\0")
    return digest.hexdigest()


def result_modules(fn: Callable[..., Any]) -> tuple[str, ...]:
    """The modules whose code the results of ``fn`` depend on."""
    return tuple(sorted({*RESULT_PACKAGES, fn.__module__}))


def function_name(fn: Callable[..., Any]) -> str:
    return f"{fn.__module__}.{fn.__qualname__}"


# --- exact encoding -------------------------------------------------------------------------------


def _plain_keys(value: dict[Any, Any]) -> bool:
    return all(isinstance(k, str) and not k.startswith("__") for k in value)


def encode(value: Any) -> Any:
    """``value`` as JSON-able data from which :func:`decode` rebuilds it exactly."""
    if value is None or isinstance(value, bool | int | str):
        return value
    if isinstance(value, float):
        return value
    if isinstance(value, np.ndarray):
        if value.dtype.kind not in ARRAY_KINDS:
            raise TypeError(f"cannot store an array of dtype {value.dtype}")
        return {
            "__ndarray__": {
                "dtype": value.dtype.str,
                "shape": list(value.shape),
                "data": value.ravel().tolist(),
            }
        }
    if isinstance(value, np.generic):
        if value.dtype.kind not in ARRAY_KINDS:
            raise TypeError(f"cannot store a numpy scalar of dtype {value.dtype}")
        return {"__numpy__": {"dtype": value.dtype.str, "value": value.item()}}
    if isinstance(value, tuple):
        return {"__tuple__": [encode(v) for v in value]}
    if isinstance(value, list):
        return [encode(v) for v in value]
    if isinstance(value, dict):
        if _plain_keys(value):
            return {k: encode(v) for k, v in value.items()}
        return {"__dict__": [[encode(k), encode(v)] for k, v in value.items()]}
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        cls = type(value)
        fields = dataclasses.fields(value)
        if any(not f.init for f in fields):
            raise TypeError(f"cannot store {cls.__qualname__}: a field is not an argument")
        return {
            "__dataclass__": f"{cls.__module__}:{cls.__qualname__}",
            "fields": {f.name: encode(getattr(value, f.name)) for f in fields},
        }
    raise TypeError(f"cannot store a value of type {type(value).__qualname__}")


def _dataclass_type(name: str) -> type:
    module_name, _, qualname = name.partition(":")
    if module_name.partition(".")[0] not in DECODABLE_PACKAGES:
        raise ValueError(f"refusing to rebuild {name}: not a result type of this package")
    target: Any = importlib.import_module(module_name)
    for part in qualname.split("."):
        target = getattr(target, part)
    if not (isinstance(target, type) and dataclasses.is_dataclass(target)):
        raise ValueError(f"{name} is not a dataclass")
    return target


def decode(data: Any) -> Any:
    """The value :func:`encode` was given."""
    if isinstance(data, list):
        return [decode(v) for v in data]
    if not isinstance(data, dict):
        return data
    if len(data) == 1:
        ((tag, inner),) = data.items()
        if tag == "__ndarray__":
            dtype = np.dtype(inner["dtype"])
            return np.asarray(inner["data"], dtype=dtype).reshape(inner["shape"])
        if tag == "__numpy__":
            return np.dtype(inner["dtype"]).type(inner["value"])
        if tag == "__tuple__":
            return tuple(decode(v) for v in inner)
        if tag == "__dict__":
            return {decode(k): decode(v) for k, v in inner}
    if set(data) == {"__dataclass__", "fields"}:
        cls = _dataclass_type(data["__dataclass__"])
        return cls(**{k: decode(v) for k, v in data["fields"].items()})
    return {k: decode(v) for k, v in data.items()}


def dumps(data: Any) -> str:
    """JSON text of encoded data (NaN and ±∞ as Python writes and reads them)."""
    return json.dumps(data, ensure_ascii=False, allow_nan=True, separators=(",", ":"))


# --- keys -----------------------------------------------------------------------------------------


def canonical(value: Any) -> Any:
    """An argument as plain JSON data, the same for equal arguments (for the key's hash)."""
    if value is None or isinstance(value, bool | int | str):
        return value
    if isinstance(value, float):
        # The hash must tell 1 from 1.0 and survive NaN: floats are spelt by repr.
        return {"float": repr(value)}
    if isinstance(value, pydantic.BaseModel):
        cls = type(value)
        return {
            "model": f"{cls.__module__}.{cls.__qualname__}",
            "fields": value.model_dump(mode="json"),
        }
    if isinstance(value, list | tuple):
        return [canonical(v) for v in value]
    if isinstance(value, dict) and all(isinstance(k, str) for k in value):
        return {"mapping": {k: canonical(v) for k, v in value.items()}}
    raise TypeError(f"a run's argument of type {type(value).__qualname__} has no canonical form")


def canonical_json(value: Any) -> str:
    return json.dumps(value, sort_keys=True, separators=(",", ":"), ensure_ascii=False)


def _is_scalar(value: Any) -> bool:
    return isinstance(value, bool | int | float | str)


def _name_part(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    text = repr(value) if isinstance(value, float) else str(value)
    if _NAME_SAFE.fullmatch(text):
        return text
    return "h" + hashlib.sha256(canonical_json(canonical(value)).encode()).hexdigest()[:12]


@dataclasses.dataclass(frozen=True)
class RunKey:
    """Where a run lives in the store, and what it is (to check a file against)."""

    directory: str
    name: str
    identity: dict[str, Any]
    arguments: dict[str, Any]

    @property
    def relative(self) -> str:
        return f"{self.directory}/{self.name}.json"


class RunStore:
    """The runs of one output directory: ``root`` is ``DIR/runs``."""

    def __init__(self, root: Path) -> None:
        self.root = root
        self._checked: set[str] = set()
        self._version = package_version()

    def key(self, fn: Callable[..., Any], args: Sequence[Hashable]) -> RunKey:
        """The key of the run ``fn(*args)``."""
        bound = inspect.signature(fn).bind(*args)
        bound.apply_defaults()
        scalars = {n: v for n, v in bound.arguments.items() if _is_scalar(v)}
        structured = {n: canonical(v) for n, v in bound.arguments.items() if not _is_scalar(v)}
        identity = {
            "format": FORMAT,
            "function": function_name(fn),
            "version": self._version,
            "code": code_digest(result_modules(fn)),
            "arguments": structured,
        }
        directory = hashlib.sha256(canonical_json(identity).encode()).hexdigest()[:HASH_DIGITS]
        name = "_".join(f"{n}-{_name_part(v)}" for n, v in scalars.items()) or "run"
        arguments = {n: canonical(v) for n, v in scalars.items()}
        return RunKey(directory, name, identity, arguments)

    def keys(self, fn: Callable[..., Any], calls: Iterable[Sequence[Hashable]]) -> list[RunKey]:
        return [self.key(fn, args) for args in calls]

    def _file(self, key: RunKey) -> Path:
        return self.root / key.directory / f"{key.name}.json"

    def _check_directory(self, key: RunKey) -> None:
        """Make sure ``key``'s directory holds ``key``'s identity (writing it if new)."""
        if key.directory in self._checked:
            return
        file = self.root / key.directory / "config.json"
        try:
            found = json.loads(file.read_text(encoding="utf-8"))
        except FileNotFoundError:
            write_atomically(file, json.dumps(key.identity, indent=1, ensure_ascii=False) + "\n")
        except (OSError, ValueError) as error:
            raise StoreError(f"{file}: not a run store's configuration: {error}") from error
        else:
            if found != key.identity:
                raise StoreError(
                    f"{file}: the directory holds runs of another configuration (a hash "
                    "collision or an edited file); move it away"
                )
        self._checked.add(key.directory)

    def load(self, key: RunKey) -> Any:
        """The stored result of the run, or :data:`MISSING`."""
        try:
            text = self._file(key).read_text(encoding="utf-8")
        except FileNotFoundError:
            return MISSING
        except OSError:
            return MISSING  # unreadable: computed again and written over
        self._check_directory(key)
        try:
            record = json.loads(text)
        except ValueError:
            return MISSING
        if not isinstance(record, dict) or record.get("format") != FORMAT:
            return MISSING
        if record.get("function") != key.identity["function"]:
            return MISSING
        if record.get("arguments") != key.arguments or "result" not in record:
            return MISSING
        try:
            return decode(record["result"])
        except (TypeError, ValueError, KeyError, AttributeError, ImportError):
            return MISSING

    def save(self, key: RunKey, result: Any) -> None:
        """Write the run's result (atomically: a whole file or none)."""
        self._check_directory(key)
        record = {
            "format": FORMAT,
            "function": key.identity["function"],
            "arguments": key.arguments,
            "result": encode(result),
        }
        write_atomically(self._file(key), dumps(record) + "\n")

    def count(self) -> int:
        """How many run files the store holds (every configuration)."""
        if not self.root.is_dir():
            return 0
        return sum(1 for f in self.root.glob("*/*.json") if f.name != "config.json" and f.is_file())


def write_atomically(file: Path, text: str) -> None:
    """``file`` holds ``text`` or what it held before, never a part: temporary file, fsync,
    rename."""
    file.parent.mkdir(parents=True, exist_ok=True)
    temporary = file.with_name(f".{file.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")
    fd = os.open(temporary, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as handle:
            handle.write(text)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(temporary, file)
    except BaseException:
        with suppress(FileNotFoundError):
            os.unlink(temporary)
        raise
