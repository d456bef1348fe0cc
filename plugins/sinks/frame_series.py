"""``frame_errors`` sink: the per-frame evaluation series behind a sequence's metrics.

Writes ``frame_errors.npz`` with every array of :attr:`SequenceResult.series` (frames
first, NaN where a frame is not scored), so that ``retarget-report`` can plot per-frame
error traces of a sweep without re-running it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from retarget_framework.io import atomic_save_npz
from retarget_framework.plugins import ConfigEntry
from retarget_framework.stages.sink import RunContext, SequenceResult, Sink

FRAME_ERRORS_NPZ = "frame_errors.npz"


@dataclass
class FrameErrorsSinkConfig:
    _target_: str = "retarget_plugins.sinks.frame_series.FrameErrorsSink"


class FrameErrorsSink(Sink):
    """``frame_errors.npz``: ``result.series`` (float64 arrays) and ``fps``."""

    def write(self, result: SequenceResult, context: RunContext) -> list[Path]:
        context.sequence_dir.mkdir(parents=True, exist_ok=True)
        arrays = {k: np.asarray(v, dtype=np.float64) for k, v in result.series.items()}
        arrays["fps"] = np.asarray(result.motion.fps, dtype=np.float64)
        return [atomic_save_npz(context.sequence_dir / FRAME_ERRORS_NPZ, **arrays)]


def config_entries() -> list[ConfigEntry]:
    return [
        ConfigEntry(
            "sink",
            "frame_errors",
            FrameErrorsSinkConfig,
            "frame_errors.npz: per-frame retargeting errors behind the metrics",
        )
    ]
