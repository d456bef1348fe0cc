"""Metrics: one family of a sequence's metrics, measured on its finished result."""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Any

from retarget_framework.stages.sink import SequenceResult


@dataclass(frozen=True)
class Measurement:
    """What a metric family measured on one sequence.

    Attributes:
        values: metric key -> value (NaN where undefined); keys are ``<family>.<name>``.
        nan_reasons: NaN metric key -> why it is undefined (report.md says it).
        series: per-frame series behind the values (name -> array with frames first,
            frame-aligned with the motion), for the per-frame sinks.
    """

    values: dict[str, Any]
    nan_reasons: dict[str, str] = field(default_factory=dict)
    series: dict[str, Any] = field(default_factory=dict)


class Metric(ABC):
    """A family of metrics (``metrics.<name>=<option>``).

    The engine measures every configured family, in configuration order, after the
    conditioning and before validation; the values land in ``result.metrics`` (the
    sinks' ``metrics.json`` and ``report.md``). A family reads ``result.metrics`` for
    what earlier stages reported (a repairer's statistics) and may leave those keys alone.
    """

    @abstractmethod
    def measure(self, result: SequenceResult) -> Measurement:
        """This family's metrics of one sequence."""

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"
