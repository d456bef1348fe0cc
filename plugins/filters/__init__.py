"""Conditioning filters (``filter=``, ``resample=``, ``limits=``): the Gaussian, the
resampling and the velocity limits."""

from __future__ import annotations

from retarget_framework.plugins import ConfigEntry, hookimpl


@hookimpl
def retarget_framework_register() -> list[ConfigEntry]:
    from retarget_plugins.filters import limits, smoothing

    return [*smoothing.config_entries(), *limits.config_entries()]
