"""Progress bars for long stages (tqdm on stderr; silenced with ``progress=false``)."""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from typing import TypeVar

from tqdm import tqdm

T = TypeVar("T")
_enabled = True


def set_enabled(enabled: bool) -> None:
    global _enabled
    _enabled = enabled


def progress(
    items: Iterable[T], *, desc: str, unit: str = "it", total: int | None = None
) -> Iterator[T]:
    """Iterate with a progress bar showing the rate (e.g. frames/s) when enabled."""
    yield from tqdm(
        items,
        desc=desc,
        unit=unit,
        total=total,
        disable=not _enabled,
        leave=False,
        dynamic_ncols=True,
    )
