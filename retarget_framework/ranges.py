"""Valid ranges of numeric options, declared on the schema and checked in one place.

A config schema (the dataclass a :class:`~retarget_framework.plugins.ConfigEntry` names)
states each numeric field's range with :func:`ranges`::

    @ranges(sigma_frames=at_least(0.0, "0 = no smoothing"), truncate=greater(0.0))
    @dataclass
    class GaussianFilterConfig: ...

The ranges are stored in the fields' ``metadata`` (``RANGE_KEY``), so they travel with the
schema to subclasses, and :func:`check_ranges` checks a composed node against them before
its stage is built (``api.build_stage``): an out-of-range value fails with the option's path,
the range and the reason, whichever plugin declared it. Ranges that depend on other
values or on the sequence (candidates ≤ library size; a resampled length) are checked by
the stage that knows them. ``None`` passes (an optional option left unset).
"""

from __future__ import annotations

import dataclasses
import math
import types
from collections.abc import Callable
from typing import Any, TypeVar

from retarget_framework.errors import ConfigError

RANGE_KEY = "retarget_range"
T = TypeVar("T")


@dataclasses.dataclass(frozen=True)
class Range:
    """low ≤ (or <) value ≤ (or <) high; ``None`` = unbounded on that side."""

    low: float | None = None
    high: float | None = None
    low_open: bool = False
    high_open: bool = False
    reason: str = ""

    def contains(self, value: float) -> bool:
        if not math.isfinite(value):  # no option means anything by NaN or infinity
            return False
        if self.low is not None and (value <= self.low if self.low_open else value < self.low):
            return False
        return not (
            self.high is not None and (value >= self.high if self.high_open else value > self.high)
        )

    def describe(self) -> str:
        parts = []
        if self.low is not None:
            parts.append(f"{'>' if self.low_open else '>='} {self.low:g}")
        if self.high is not None:
            parts.append(f"{'<' if self.high_open else '<='} {self.high:g}")
        return " and ".join(parts) or "any number"

    def outside(self) -> list[float]:
        """Values just outside the range (for tests that enumerate the schemas)."""
        out = [math.nan, math.inf]
        if self.low is not None:
            out.append(self.low if self.low_open else self.low - 1.0)
        if self.high is not None:
            out.append(self.high if self.high_open else self.high + 1.0)
        return out


def at_least(low: float, reason: str = "") -> Range:
    return Range(low=low, reason=reason)


def greater(low: float, reason: str = "") -> Range:
    return Range(low=low, low_open=True, reason=reason)


def between(low: float, high: float, reason: str = "") -> Range:
    return Range(low=low, high=high, reason=reason)


def anything(reason: str = "") -> Range:
    """A numeric option any finite value of which is valid (a seed, an offset)."""
    return Range(reason=reason)


def ranges(**declared: Range) -> Callable[[type[T]], type[T]]:
    """Class decorator (above ``@dataclass``): store each field's :class:`Range` in its
    metadata. A name that is not a field of the class is an error (a typo would silently
    leave the field unchecked)."""

    def apply(cls: type[T]) -> type[T]:
        fields = {f.name: f for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
        unknown = sorted(set(declared) - set(fields))
        if unknown:
            raise TypeError(f"{cls.__qualname__} has no field(s) {unknown} to give a range")
        for name, value in declared.items():
            f = fields[name]
            f.metadata = types.MappingProxyType({**f.metadata, RANGE_KEY: value})
        return cls

    return apply


def field_range(f: dataclasses.Field) -> Range | None:
    value = f.metadata.get(RANGE_KEY)
    return value if isinstance(value, Range) else None


def check_ranges(node: Any, what: str) -> None:
    """Every ranged numeric field of a composed structured node (``DictConfig`` whose type
    is a schema dataclass; nested schema fields too) within its range, else a
    :class:`ConfigError` naming ``what.<field>``, the value, the range and its reason."""
    from omegaconf import DictConfig, OmegaConf

    if not isinstance(node, DictConfig):
        return
    schema = OmegaConf.get_type(node)
    if schema is None or not dataclasses.is_dataclass(schema):
        return
    for f in dataclasses.fields(schema):
        if f.name not in node or OmegaConf.is_missing(node, f.name):
            continue
        value = node[f.name]
        if isinstance(value, DictConfig):
            check_ranges(value, f"{what}.{f.name}")
            continue
        declared = field_range(f)
        if declared is None or value is None or isinstance(value, bool):
            continue
        if not isinstance(value, int | float):
            continue  # the schema's type check (OmegaConf) owns non-numbers
        if not declared.contains(value):
            why = f" ({declared.reason})" if declared.reason else ""
            raise ConfigError(
                f"{what}.{f.name}={value!r} is out of range: valid values are "
                f"{declared.describe()}{why}"
            )
