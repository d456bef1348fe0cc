"""The ``multi`` observer: several sources of one video merged by frame index.

``conf/observer/paper.yaml`` is the paper's combination (SAM 3D Body + SAM-Body4D +
Dyn-HaMR)::

    retarget +robot=haier_s01 +solver=pinocchio observer=paper \\
        observer.sources.sam3d_body.path=out/sam3d observer.sources.sam_body4d.path=out/b4d \\
        observer.sources.dyn_hamr.path=out/dynhamr observer.image_size=[1920,1080]

Hydra instantiates each entry of ``sources`` (its own observer config, ``_target_``
included) before this class, so it receives ready observers, in the order they are
listed: that order is the merge priority (:func:`retarget_framework.observations.
merge_observations` gives the rules). ``fps``, ``image_size``, ``focal_px`` and
``allow_pickle`` here are defaults the preset interpolates into every source.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from omegaconf import MISSING

from retarget_framework.errors import ConfigError, InputError
from retarget_framework.observations import ALIGN_MODES, merge_observations
from retarget_framework.plugins import ConfigEntry
from retarget_framework.ranges import greater, ranges
from retarget_framework.stages.observer import Observer
from retarget_framework.types import Observations

__all__ = ["MultiObserver", "MultiObserverConfig", "config_entries"]


@ranges(
    fps=greater(0.0, "[frames/s]"),
    focal_px=greater(0.0, "[px]"),
)
@dataclass
class MultiObserverConfig:
    """Schema of ``observer=multi`` (and the ``paper`` preset built on it).

    Attributes:
        sources: ``{name: observer config}``, highest merge priority first.
        align: ``strict`` (frame counts must match) or ``truncate`` (keep the common
            first frames, noted in the report).
        sequence: the merged sequence's name; default the first source's.
        fps, image_size, focal_px, allow_pickle: shared values the presets pass to every
            source (``${...fps}``); not used by the merge itself.
    """

    _target_: str = "retarget_plugins.observers.multi.MultiObserver"
    sources: dict[str, Any] = MISSING
    align: str = "strict"
    sequence: str | None = None
    fps: float = 30.0
    image_size: list[int] | None = None
    focal_px: float | None = None
    allow_pickle: bool = False


def config_entries() -> list[ConfigEntry]:
    """This module's entries for the observers' registration hook."""
    return [
        ConfigEntry(
            group="observer",
            name="multi",
            node=MultiObserverConfig,
            description="several observation sources of one video merged by frame index "
            "(list them under observer.sources)",
        ),
        ConfigEntry(
            group="observer",
            name="paper",
            node=MultiObserverConfig,
            description="the paper's sources merged: SAM 3D Body (initialisation) + "
            "SAM-Body4D (body keypoints, validity) + Dyn-HaMR (hands)",
        ),
    ]


class MultiObserver(Observer):
    """Merges the sequences of several observers by frame index.

    Sequences are matched by name when every source yields the same names; when every
    source yields exactly one sequence (each reads one video's outputs, named after its
    own directory), those are merged under ``sequence`` or the first source's name.
    """

    def __init__(
        self,
        sources: Mapping[str, Observer],
        align: str = "strict",
        sequence: str | None = None,
        fps: float = 30.0,
        image_size: Sequence[int] | None = None,
        focal_px: float | None = None,
        allow_pickle: bool = False,
    ) -> None:
        del fps, image_size, focal_px, allow_pickle  # consumed by the sources' configs
        if not sources:
            raise ConfigError(
                "observer=multi needs at least one source: observer.sources.<name>=..., "
                "or use the preset observer=paper"
            )
        bad = {k: type(v).__name__ for k, v in sources.items() if not isinstance(v, Observer)}
        if bad:
            raise ConfigError(
                f"observer.sources entries must be observer configs with a _target_; got {bad}"
            )
        if align not in ALIGN_MODES:
            raise ConfigError(f"observer.align={align!r} is not valid; valid: {list(ALIGN_MODES)}")
        self.sources = dict(sources)
        self.align = align
        names = {key: src.sequences() for key, src in self.sources.items()}
        first = next(iter(names.values()))
        if all(n == first for n in names.values()):
            self._plan = {s: {key: s for key in names} for s in first}
        elif all(len(n) == 1 for n in names.values()):
            merged = sequence or first[0]
            self._plan = {merged: {key: n[0] for key, n in names.items()}}
        else:
            raise InputError(
                "observer.sources yield different sequences, so they cannot be paired: "
                + "; ".join(f"{key}: {n}" for key, n in names.items())
            )
        if sequence is not None and len(self._plan) == 1:
            self._plan = {sequence: next(iter(self._plan.values()))}
        # Merged now, so mismatched sources fail the run before any output is written.
        self._merged = {name: self._merge(name, pairing) for name, pairing in self._plan.items()}

    def _merge(self, sequence: str, pairing: Mapping[str, str]) -> Observations:
        parts = [self.sources[key].observe(name) for key, name in pairing.items()]
        return merge_observations(parts, align=self.align, sequence=sequence)

    def sequences(self) -> list[str]:
        return list(self._plan)

    def observe(self, sequence: str) -> Observations:
        merged = self._merged.get(sequence)
        if merged is None:
            raise ConfigError(
                f"multi observer has no sequence {sequence!r}; valid: {self.sequences()}"
            )
        return merged

    def __repr__(self) -> str:
        inner = ", ".join(f"{k}={v!r}" for k, v in self.sources.items())
        return f"MultiObserver(align={self.align!r}, sources={{{inner}}})"
