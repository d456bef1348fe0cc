"""The pinhole camera as a torch operation: the oracle the compiled reprojection terms
(``unified_terms``) are checked against through autograd. The product's one projection is
:func:`retarget_framework.geometry.project` (numpy); the compiled kernels differentiate
their own in closed form."""

from __future__ import annotations

import torch

from retarget_plugins.reconstruction.unified_terms import MIN_DEPTH_M


def project(points: torch.Tensor, K: torch.Tensor) -> torch.Tensor:
    """(..., 2) pixels of (..., 3) camera points [m]; depth clamped at ``MIN_DEPTH_M``, as
    the compiled terms clamp it."""
    z = points[..., 2:3].clamp_min(MIN_DEPTH_M)
    xy = points[..., :2] / z
    return xy * torch.stack([K[0, 0], K[1, 1]]) + torch.stack([K[0, 2], K[1, 2]])
