"""Fuzzing the command line: random override strings for every config group.

For each group, cases pick one of its installed options and one of that option's keys
(or a made-up key), and a value of any shape: numbers far outside sensible ranges
(negative, zero, huge, NaN, inf), the wrong type (a string, a list, a bool, null),
strings with the override grammar's special characters. Each case is composed and the
group's stage built in-process, exactly as a run starts (``api.compose_config``,
``api.build_stage``; no pipeline runs).

The property: the case ends in a valid configuration (the stage is built) or in the
project's :class:`RetargetError` with a message. A traceback from Hydra, OmegaConf or a
stage's constructor (``TypeError``, ``ValueError``, ...) is a bug.

Hypothesis runs derandomized, without a database: CI sees the same cases on every run.
"""

from __future__ import annotations

import dataclasses
import typing
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from retarget_framework.errors import RetargetError

EXAMPLES_PER_GROUP = 25
BASE = ["+robot=haier_s01", "+solver=batched"]


def _groups() -> dict[str, dict[str, list[str]]]:
    """group -> option -> its dotted keys (nested dataclasses flattened)."""
    from retarget_framework.plugins import register_configs
    from retarget_framework.plugins.manager import registered_entries

    register_configs()
    out: dict[str, dict[str, list[str]]] = {}
    for registered in registered_entries():
        entry = registered.entry
        out.setdefault(entry.group, {})[entry.name] = _keys(entry.node)
    return out


def _keys(node: type, prefix: str = "") -> list[str]:
    keys = []
    hints = typing.get_type_hints(node)
    for f in dataclasses.fields(node):
        if f.name.startswith("_"):
            continue
        kind = hints.get(f.name)
        if isinstance(kind, type) and dataclasses.is_dataclass(kind):
            keys.extend(_keys(kind, f"{prefix}{f.name}."))
        else:
            keys.append(prefix + f.name)
    return keys


GROUPS = _groups()

values = st.one_of(
    st.integers(min_value=-(10**12), max_value=10**12).map(str),
    st.sampled_from(["0", "-1", "1e308", "-1e308", "nan", "inf", "-inf", "1e-320", "0.5"]),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.sampled_from(["true", "false", "null", "[]", "[1,2]", "{a:1}", "''", "abc"]),
    st.text(alphabet="abc/._-=,:'\"[]{}() \\$", min_size=0, max_size=12),
)


def _case(group: str) -> st.SearchStrategy[tuple[str, str, str]]:
    options = GROUPS[group]
    return st.sampled_from(sorted(options)).flatmap(
        lambda name: st.tuples(
            st.just(name),
            st.one_of(
                st.sampled_from(options[name] or ["missing"]),
                st.text("abcxyz_", min_size=1, max_size=8),
            ),
            values,
        )
    )


def _selection(group: str, option: str) -> list[str]:
    if group in ("robot", "solver"):
        return [o for o in BASE if not o.startswith(f"+{group}=")] + [f"+{group}={option}"]
    if group in ("sink", "sinks"):
        return [*BASE, f"+sinks@sinks.{option}={option}"]
    return [*BASE, f"{group}={option}"]


def _build_group(cfg: Any, group: str) -> None:
    from retarget_framework.api import build_stage, instantiate_observer

    if group == "observer":
        instantiate_observer(cfg.observer, int(cfg.get("seed", 0)))
    elif group in ("sink", "sinks"):
        for name, node in (cfg.get("sinks") or {}).items():
            build_stage(node, f"sinks.{name}")
    elif cfg.get(group) is not None:
        build_stage(cfg[group], group)


@pytest.mark.slow
@pytest.mark.parametrize("group", sorted(GROUPS))
def test_any_override_of_a_group_is_a_configuration_or_a_product_error(group: str) -> None:
    from retarget_framework.api import compose_config

    prefix = "sinks" if group == "sink" else group

    @settings(
        max_examples=EXAMPLES_PER_GROUP,
        derandomize=True,
        database=None,
        deadline=None,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much],
    )
    @given(_case(group))
    def check(case: tuple[str, str, str]) -> None:
        option, key, value = case
        selection = _selection(group, option)
        path = f"{prefix}.{option}.{key}" if prefix == "sinks" else f"{prefix}.{key}"
        try:
            cfg = compose_config([*selection, f"{path}={value}"])
            _build_group(cfg, group)
        except RetargetError as exc:
            assert str(exc).strip(), "a product error carries a message"

    check()
