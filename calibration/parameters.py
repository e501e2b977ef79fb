"""The parameters a calibration fits: configuration fields named by their dotted path.

``--fit NAME[=LO:HI[:log]]`` names a field of :class:`~twin.TwinConfig` by its path through the
nested records (``gyro.turn_on_bias_sigma_dps``, ``nails.placement_sigma_m``,
``vehicle.track_width_ratio_sigma``, ``heading_filter.r_gyro_angle_rad2``). Only real-valued
fields can be fitted (a count or a switch has no neighbourhood for an optimiser to search).

**Bounds.** Without ``=LO:HI`` the bounds are the field's own validation limits (pydantic's
``ge``/``le``), which every field declares. A field whose lower or upper limit is missing or
open (``gt``, ``lt``: a value that must be *above* 0 has no smallest value to start a search
at) is refused unless bounds are given. Given bounds must lie within the field's limits, and
the configuration must validate at both ends (a cross-field rule, say the cruise speed below
the wheels' top speed, is checked there too).

**Scaling.** The optimiser works on u ∈ [0, 1] per parameter: linearly,
θ = lo + u·(hi − lo), or logarithmically, log θ = log lo + u·(log hi − log lo), when asked
(``:log``) or when lo > 0 and hi/lo ≥ :data:`AUTO_LOG_RATIO` (a range of two decades and more,
as the heading filter's variances have, would otherwise spend the whole search near its top).
The starting point is the field's value in the base configuration, clipped into the bounds.
"""

import math
import re
import types
import typing
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import annotated_types
import pydantic

from twin import TwinConfig

#: Bounds this many times apart (lo > 0) are searched on a log scale unless told otherwise.
AUTO_LOG_RATIO = 100.0
#: How a fitted value is rounded for the scenario file (significant digits).
SIGNIFICANT_DIGITS = 6

_SPEC = re.compile(
    r"^(?P<name>[A-Za-z_][A-Za-z0-9_]*(?:\.[A-Za-z_][A-Za-z0-9_]*)*)"
    r"(?:=(?P<low>[^:]+):(?P<high>[^:]+)(?::(?P<scale>lin|log))?)?$"
)


class ParameterError(ValueError):
    """A ``--fit`` that cannot be used; the message names it and says why."""


@dataclass(frozen=True, slots=True)
class FitSpec:
    """What ``--fit`` said: a dotted field name, and bounds and a scale if given."""

    name: str
    bounds: tuple[float, float] | None = None
    scale: str | None = None

    @classmethod
    def parse(cls, text: str) -> "FitSpec":
        match = _SPEC.fullmatch(text.strip())
        if match is None:
            raise ParameterError(
                f"--fit {text!r}: give a field's dotted name, optionally with bounds and a "
                "scale: NAME, NAME=LO:HI or NAME=LO:HI:log (e.g. gyro.turn_on_bias_sigma_dps=0:1)"
            )
        bounds = None
        if match["low"] is not None:
            try:
                low, high = float(match["low"]), float(match["high"])
            except ValueError:
                raise ParameterError(f"--fit {text!r}: LO and HI must be numbers") from None
            if not (math.isfinite(low) and math.isfinite(high)) or not low < high:
                raise ParameterError(f"--fit {text!r}: the bounds need finite LO < HI")
            bounds = (low, high)
        return cls(match["name"], bounds, match["scale"])


@dataclass(frozen=True, slots=True)
class FitParameter:
    """One fitted field: its bounds, scale, starting value and what the field is."""

    name: str
    low: float
    high: float
    start: float
    log: bool
    bounds_from: str
    description: str

    def value(self, u: float) -> float:
        """The field's value at u ∈ [0, 1]."""
        u = min(max(u, 0.0), 1.0)
        if self.log:
            return math.exp(math.log(self.low) + u * (math.log(self.high) - math.log(self.low)))
        return self.low + u * (self.high - self.low)

    def unit(self, value: float) -> float:
        """u ∈ [0, 1] of a value of the field."""
        if self.log:
            u = (math.log(value) - math.log(self.low)) / (math.log(self.high) - math.log(self.low))
        else:
            u = (value - self.low) / (self.high - self.low)
        return min(max(u, 0.0), 1.0)

    def slope(self, u: float) -> float:
        """dθ/du at u: converts an uncertainty in u into the field's own unit."""
        if self.log:
            return self.value(u) * (math.log(self.high) - math.log(self.low))
        return self.high - self.low

    def as_dict(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "low": self.low,
            "high": self.high,
            "scale": "log" if self.log else "linear",
            "bounds_from": self.bounds_from,
            "start": self.start,
            "description": self.description,
        }


def rounded(value: float) -> float:
    """``value`` to :data:`SIGNIFICANT_DIGITS` significant digits, as the scenario file has it."""
    return float(f"{value:.{SIGNIFICANT_DIGITS}g}")


def _model_class(annotation: Any) -> type[pydantic.BaseModel] | None:
    if isinstance(annotation, type) and issubclass(annotation, pydantic.BaseModel):
        return annotation
    return None


def _is_real(annotation: Any) -> bool:
    """Whether a field holds a real number (``float``, or ``float | None``)."""
    if annotation is float:
        return True
    origin = typing.get_origin(annotation)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(annotation) if a is not type(None)]
        return args == [float]
    return False


def field_info(name: str) -> pydantic.fields.FieldInfo:
    """The pydantic field at the dotted ``name`` of :class:`~twin.TwinConfig`."""
    model: type[pydantic.BaseModel] = TwinConfig
    parts = name.split(".")
    for depth, part in enumerate(parts):
        fields = model.model_fields
        if part not in fields:
            where = ".".join(parts[:depth]) or "the configuration"
            known = ", ".join(sorted(fields))
            raise ParameterError(f"--fit {name}: {where} has no field {part!r} (it has {known})")
        info = fields[part]
        if depth == len(parts) - 1:
            nested = _model_class(info.annotation)
            if nested is not None:
                raise ParameterError(
                    f"--fit {name}: a record of fields, not a number: name one of its fields "
                    f"({', '.join(sorted(nested.model_fields))})"
                )
            return info
        nested = _model_class(info.annotation)
        if nested is None:
            raise ParameterError(f"--fit {name}: {'.'.join(parts[: depth + 1])} is not a record")
        model = nested
    raise ParameterError(f"--fit {name}: empty name")  # pragma: no cover (the regex has a part)


def _limits(info: pydantic.fields.FieldInfo) -> tuple[float | None, float | None, str]:
    """The field's closed lower and upper limits (None: missing or open), and why."""
    low = high = None
    notes = []
    for item in info.metadata:
        if isinstance(item, annotated_types.Ge):
            low = float(typing.cast(float, item.ge))
        elif isinstance(item, annotated_types.Le):
            high = float(typing.cast(float, item.le))
        elif isinstance(item, annotated_types.Gt):
            notes.append(f"> {item.gt}")
        elif isinstance(item, annotated_types.Lt):
            notes.append(f"< {item.lt}")
    return low, high, ", ".join(notes)


def value_at(tree: Mapping[str, Any], name: str) -> Any:
    """The value at the dotted ``name`` of a configuration dump (None where absent)."""
    node: Any = tree
    for part in name.split("."):
        if not isinstance(node, Mapping) or part not in node:
            return None
        node = node[part]
    return node


def with_value(tree: Mapping[str, Any], name: str, value: Any) -> dict[str, Any]:
    """A copy of the (partial) configuration tree with ``value`` at the dotted ``name``."""
    head, _, rest = name.partition(".")
    result = dict(tree)
    if rest:
        inner = result.get(head)
        result[head] = with_value(inner if isinstance(inner, Mapping) else {}, rest, value)
    else:
        result[head] = value
    return result


def resolve(
    spec: FitSpec,
    base_tree: Mapping[str, Any],
    build: typing.Callable[[Mapping[str, Any]], TwinConfig],
) -> FitParameter:
    """The parameter ``spec`` names, its bounds checked against the field and the configuration.

    ``base_tree`` is the base scenario's configuration tree and ``build`` makes a validated
    configuration of a tree (raising :class:`ValueError` with the field named).
    """
    info = field_info(spec.name)
    if not _is_real(info.annotation):
        kind = getattr(info.annotation, "__name__", str(info.annotation))
        raise ParameterError(
            f"--fit {spec.name}: a field of type {kind} cannot be fitted (only real numbers "
            "can: a count or a switch has no neighbourhood to search)"
        )
    field_low, field_high, open_limits = _limits(info)
    if spec.bounds is None:
        if field_low is None or field_high is None:
            why = f"its limits are open ({open_limits})" if open_limits else "it has no limits"
            raise ParameterError(
                f"--fit {spec.name}: {why}, so there is no range to search: give bounds, "
                f"{spec.name}=LO:HI"
            )
        low, high, bounds_from = field_low, field_high, "field"
    else:
        low, high = spec.bounds
        bounds_from = "given"
        if (field_low is not None and low < field_low) or (
            field_high is not None and high > field_high
        ):
            raise ParameterError(
                f"--fit {spec.name}={low:g}:{high:g}: beyond the field's limits "
                f"[{field_low if field_low is not None else '-inf'}, "
                f"{field_high if field_high is not None else 'inf'}]"
            )
    log = spec.scale == "log" or (spec.scale is None and low > 0 and high / low >= AUTO_LOG_RATIO)
    if log and low <= 0:
        raise ParameterError(f"--fit {spec.name}: a log scale needs LO > 0 (got {low:g})")
    for end in (low, high):
        try:
            build(with_value(base_tree, spec.name, end))
        except ValueError as error:
            raise ParameterError(
                f"--fit {spec.name}: the configuration is not valid at {end:g}: {error}"
            ) from None
    base_value = value_at(build(base_tree).model_dump(), spec.name)
    if isinstance(base_value, int | float) and low <= float(base_value) <= high:
        start = float(base_value)
    else:
        start = math.sqrt(low * high) if log else 0.5 * (low + high)
    return FitParameter(
        name=spec.name,
        low=low,
        high=high,
        start=start,
        log=log,
        bounds_from=bounds_from,
        description=info.description or "",
    )
