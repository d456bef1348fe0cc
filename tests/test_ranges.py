"""Numeric options' ranges: declared on every schema field, checked before a stage is built."""

from __future__ import annotations

import dataclasses
import math
import types
import typing

import pytest
from omegaconf import OmegaConf

from retarget_framework.errors import ConfigError
from retarget_framework.ranges import (
    Range,
    at_least,
    between,
    check_ranges,
    field_range,
    greater,
    ranges,
)


def _schemas() -> dict[str, type]:
    """'group/option' -> the schema dataclass of every registered config entry."""
    from retarget_framework.plugins import register_configs
    from retarget_framework.plugins.manager import registered_entries

    register_configs()
    return {f"{r.entry.group}/{r.entry.name}": r.entry.node for r in registered_entries()}


def _numeric(kind: object) -> type | None:
    args = (
        typing.get_args(kind)
        if typing.get_origin(kind) in (typing.Union, types.UnionType)
        else (kind,)
    )
    if bool in args:
        return None
    for a in args:
        if a in (int, float):
            return a  # type: ignore[return-value]
    return None


def _fields(schema: type, prefix: str = "") -> list[tuple[str, dataclasses.Field, type]]:
    """(dotted path, field, numeric type) of every numeric field, nested schemas too."""
    out = []
    hints = typing.get_type_hints(schema)
    for f in dataclasses.fields(schema):
        kind = hints[f.name]
        if isinstance(kind, type) and dataclasses.is_dataclass(kind):
            out.extend(_fields(kind, f"{prefix}{f.name}."))
        elif (numeric := _numeric(kind)) is not None:
            out.append((prefix + f.name, f, numeric))
    return out


SCHEMAS = _schemas()
CASES = [
    (entry, path, f, numeric)
    for entry, schema in sorted(SCHEMAS.items())
    for path, f, numeric in _fields(schema)
]


def test_every_numeric_option_declares_its_range_and_its_default_is_inside() -> None:
    missing = [f"{entry}: {path}" for entry, path, f, _ in CASES if field_range(f) is None]
    assert not missing, f"numeric options without a declared range: {missing}"
    outside = []
    for entry, path, f, _ in CASES:
        default = f.default
        if default is dataclasses.MISSING or default is None or isinstance(default, str):
            continue  # no default, unset, or an interpolation (resolved when composed)
        declared = field_range(f)
        assert declared is not None
        if not declared.contains(default):
            outside.append(f"{entry}: {path}={default!r} not {declared.describe()}")
    assert not outside, outside
    assert len(CASES) > 100  # the enumeration reaches every plugin's schema


@pytest.mark.parametrize(
    ("entry", "path", "f", "numeric"), CASES, ids=[f"{c[0]}:{c[1]}" for c in CASES]
)
def test_a_value_outside_the_range_is_refused_naming_the_option(entry, path, f, numeric) -> None:
    group = entry.split("/")[0]
    declared = field_range(f)
    assert declared is not None
    for value in declared.outside():
        if numeric is int and not (math.isfinite(value) and value == int(value)):
            continue  # an int field cannot hold NaN or 0.5: the type check refuses those
        node = OmegaConf.structured(SCHEMAS[entry])
        OmegaConf.update(node, path, int(value) if numeric is int else value, merge=False)
        with pytest.raises(ConfigError, match=rf"{group}\.{path}=.* is out of range: valid"):
            check_ranges(node, group)


def test_range_descriptions_and_membership() -> None:
    assert greater(0.0).describe() == "> 0" and not greater(0.0).contains(0.0)
    assert at_least(1).describe() == ">= 1" and at_least(1).contains(1)
    r = between(0.0, 1.0, "a confidence")
    assert r.describe() == ">= 0 and <= 1" and r.contains(1.0) and not r.contains(1.5)
    assert not r.contains(math.nan) and not at_least(0.0).contains(math.inf)
    assert Range(0.0, 1.0, low_open=True).outside()[2:] == [0.0, 2.0]


def test_a_range_for_a_field_that_does_not_exist_is_an_error() -> None:
    with pytest.raises(TypeError, match=r"no field\(s\) \['sigmaa'\]"):

        @ranges(sigmaa=greater(0.0))
        @dataclasses.dataclass
        class Schema:
            sigma: float = 1.0


def test_the_command_line_refuses_an_out_of_range_value_before_building(tmp_path) -> None:
    """Composed as a run composes it, through api.build_stage (exit 2 on the command line)."""
    from retarget_framework.api import build_stage, compose_config

    cfg = compose_config(["+robot=haier_s01", "+solver=placo", "solver.weights.palm=-1"])
    with pytest.raises(ConfigError, match=r"solver\.weights\.palm=-1.0 is out of range"):
        build_stage(cfg.solver, "solver")
    cfg = compose_config(["+robot=haier_s01", "+solver=placo", "hands.min_dwell_frames=0"])
    with pytest.raises(ConfigError, match=r"hands\.min_dwell_frames=0 is out of range: valid "):
        build_stage(cfg.hands, "hands")
