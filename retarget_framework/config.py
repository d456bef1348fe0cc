"""Run-level structured config schema (the stage options come from plugins).

Schemas are plain (unfrozen) dataclasses: Hydra makes frozen nodes read-only, which
would break command-line overrides and sweeps.
"""

from __future__ import annotations

import functools
import os
from dataclasses import dataclass, field
from typing import Any


@dataclass
class OutputConfig:
    """Where and what a run writes.

    Attributes:
        dir: output directory; ``None`` means Hydra's run directory.
        video: also write ``side_by_side.mp4`` (MuJoCo offscreen render).
        rerun: also write ``recording.rrd``.
    """

    dir: str | None = None
    video: bool = False
    rerun: bool = False


@dataclass
class RunConfig:
    """The primary config. Stage groups are selected in ``conf/config.yaml``'s defaults;
    ``robot`` and ``solver`` are appended by the user (``+robot=... +solver=...``)."""

    seed: int = 0
    progress: bool = True
    # Third-party libraries' log lines below WARNING (OpenGL, matplotlib, absl, ...) are
    # silenced unless verbose; the product's own INFO lines stay.
    verbose: bool = False
    output: OutputConfig = field(default_factory=OutputConfig)
    observer: Any = None
    reconstruction: Any = None
    repair: Any = None
    targets: Any = None
    solver: Any = None
    robot: Any = None
    hands: Any = None
    clearance: Any = None
    filter: Any = None
    resample: Any = None
    limits: Any = None
    validator: Any = None
    human: Any = None
    experiment: Any = None
    sinks: Any = None


@functools.cache
def register_schemas() -> None:
    """Store the run schema, and register the ``retarget.pid`` resolver that names a run's
    default directory (``conf/config.yaml``: ``hydra.run.dir``)."""
    from hydra.core.config_store import ConfigStore
    from omegaconf import OmegaConf

    ConfigStore.instance().store(name="run_schema", node=RunConfig, provider="retarget_framework")
    OmegaConf.register_new_resolver("retarget.pid", os.getpid, replace=True)
