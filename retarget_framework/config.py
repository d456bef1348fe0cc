"""Run-level structured config schema (the stage options come from plugins).

Schemas are plain (unfrozen) dataclasses: Hydra makes frozen nodes read-only, which
would break command-line overrides and sweeps.
"""

from __future__ import annotations

import functools
import os
from dataclasses import dataclass, field, make_dataclass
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
class _RunSettings:
    seed: int = 0
    progress: bool = True
    # Third-party libraries' log lines below WARNING (OpenGL, matplotlib, absl, ...) are
    # silenced unless verbose; the product's own INFO lines stay.
    verbose: bool = False
    output: OutputConfig = field(default_factory=OutputConfig)
    experiment: Any = None  # an experiment preset's declarations (experiment.comparisons)
    # The IK commands -> the written trajectory: steps and repeated groups of the command
    # stages (retarget_framework.conditioning; conf/config.yaml sets the default).
    conditioning: Any = None


def _run_config() -> type:
    """The primary config's schema: the run's own settings, then one field per stage of
    the stage table (its config key, selected in ``conf/config.yaml``'s defaults; ``robot``
    and ``solver`` are appended by the user, ``+robot=... +solver=...``)."""
    from retarget_framework.stages.table import STAGES

    stage_fields = [(s.config_key, Any, field(default=None)) for s in STAGES]
    return make_dataclass(
        "RunConfig",
        stage_fields,
        bases=(_RunSettings,),
        namespace={"__module__": __name__, "__doc__": _run_config.__doc__},
    )


RunConfig = _run_config()


@functools.cache
def register_schemas() -> None:
    """Store the run schema, and register the ``retarget.pid`` resolver that names a run's
    default directory (``conf/config.yaml``: ``hydra.run.dir``)."""
    from hydra.core.config_store import ConfigStore
    from omegaconf import OmegaConf

    ConfigStore.instance().store(name="run_schema", node=RunConfig, provider="retarget_framework")
    OmegaConf.register_new_resolver("retarget.pid", os.getpid, replace=True)
