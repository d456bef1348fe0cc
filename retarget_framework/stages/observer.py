"""Observation sources."""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Iterator

from retarget_framework.types import Observations


class Observer(ABC):
    """Produces one :class:`Observations` per sequence it reads (a video, a directory...)."""

    @abstractmethod
    def sequences(self) -> list[str]:
        """Names of the sequences this observer will yield, in order."""

    @abstractmethod
    def observe(self, sequence: str) -> Observations:
        """Read (or generate) the observations of one sequence."""

    def __iter__(self) -> Iterator[Observations]:
        for name in self.sequences():
            yield self.observe(name)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(sequences={self.sequences()!r})"
