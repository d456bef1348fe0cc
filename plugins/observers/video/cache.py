"""The perception cache: MediaPipe's raw output of a video as ``.npz`` (no pickle), keyed
by the video's sha256, the perception settings and MediaPipe's version, so re-running
with other retargeting settings skips MediaPipe."""

from __future__ import annotations

import hashlib
import json
import logging
from pathlib import Path
from typing import Any

import numpy as np

from retarget_framework.io import atomic_save_npz, user_cache_dir
from retarget_plugins.observers.video.mediapipe import mediapipe_version
from retarget_plugins.observers.video.perception import Perception

__all__ = ["cache_path", "default_cache_dir", "file_sha256", "read_cache", "write_cache"]

log = logging.getLogger(__name__)

CACHE_FORMAT = 1  # bump when the cached arrays change meaning


def default_cache_dir(create: bool = True) -> Path:
    """``$XDG_CACHE_HOME/retarget_framework/perception`` (or a temporary fallback, with a
    warning, where it cannot be written: :func:`~retarget_framework.io.user_cache_dir`)."""
    return user_cache_dir(str(Path("retarget_framework") / "perception"), create=create)


def file_sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


def cache_path(cache_dir: Path, video: Path, sha256: str, settings: dict[str, Any]) -> Path:
    """Where the perception of ``video`` (content ``sha256``) under ``settings`` is stored:
    named by the video's stem and a digest of everything that changes MediaPipe's output."""
    key = json.dumps(
        {
            "sha256": sha256,
            "format": CACHE_FORMAT,
            "mediapipe": mediapipe_version(),
            **settings,
        },
        sort_keys=True,
    )
    digest = hashlib.sha256(key.encode()).hexdigest()[:20]
    return cache_dir / f"{video.stem}-{digest}.npz"


def read_cache(path: Path) -> Perception | None:
    """The perception stored at ``path``; ``None`` when there is none or it is damaged (a
    warning: the caller recomputes it)."""
    if not path.is_file():
        return None
    try:
        with np.load(path, allow_pickle=False) as data:
            return Perception.from_arrays(data)
    except Exception as exc:  # a damaged cache entry is recomputed, not fatal
        log.warning("ignoring unreadable perception cache %s: %s", path, exc)
        return None


def write_cache(path: Path, perception: Perception) -> None:
    """Store ``perception`` at ``path`` atomically; a failure is a warning (an unwritable
    cache costs time, not correctness)."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_save_npz(path, **perception.arrays())
    except Exception as exc:  # an unwritable cache costs time, not correctness
        log.warning("cannot write perception cache %s: %s", path, exc)
