"""Batched, differentiable rotation helpers (torch) shared by the human models.

Euler angles follow MHR's convention (``formats.md`` §1.1): XYZ angles ``(rx, ry, rz)``
compose as ``R = Rz(rz) · Ry(ry) · Rx(rx)``. The 6-D rotation representation is the
first two *columns* of the matrix, ``[R[:, 0], R[:, 1]]``, orthonormalised by
Gram-Schmidt (SAM 3D Body's ``batchXYZfrom6D`` layout).
"""

from __future__ import annotations

import torch

EPS_NORM = 1e-12  # guards the normalisations of the 6-D decode against zero vectors


def rot_x(a: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) rotations about x by angles (...) [rad]."""
    c, s = torch.cos(a), torch.sin(a)
    o, z = torch.ones_like(a), torch.zeros_like(a)
    return torch.stack([o, z, z, z, c, -s, z, s, c], dim=-1).unflatten(-1, (3, 3))


def rot_y(a: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) rotations about y by angles (...) [rad]."""
    c, s = torch.cos(a), torch.sin(a)
    o, z = torch.ones_like(a), torch.zeros_like(a)
    return torch.stack([c, z, s, z, o, z, -s, z, c], dim=-1).unflatten(-1, (3, 3))


def rot_z(a: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) rotations about z by angles (...) [rad]."""
    c, s = torch.cos(a), torch.sin(a)
    o, z = torch.ones_like(a), torch.zeros_like(a)
    return torch.stack([c, -s, z, s, c, z, z, z, o], dim=-1).unflatten(-1, (3, 3))


def euler_xyz_to_matrix(angles: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) ``Rz·Ry·Rx`` from (..., 3) XYZ Euler angles [rad], in one stack."""
    c, s = torch.cos(angles), torch.sin(angles)
    cx, cy, cz = c.unbind(-1)
    sx, sy, sz = s.unbind(-1)
    return torch.stack(
        [
            cy * cz,
            sx * sy * cz - cx * sz,
            cx * sy * cz + sx * sz,
            cy * sz,
            sx * sy * sz + cx * cz,
            cx * sy * sz - sx * cz,
            -sy,
            sx * cy,
            cx * cy,
        ],
        dim=-1,
    ).unflatten(-1, (3, 3))


def matrix_to_euler_xyz(R: torch.Tensor) -> torch.Tensor:
    """(..., 3) XYZ Euler angles of (..., 3, 3) rotations, ``ry`` in [-π/2, π/2].

    Unique away from the gimbal lock |ry| = π/2; every joint that uses it keeps its ``ry``
    limits well inside (-π/2, π/2).
    """
    cos_y = torch.sqrt(R[..., 0, 0] ** 2 + R[..., 1, 0] ** 2)
    rx = torch.atan2(R[..., 2, 1], R[..., 2, 2])
    ry = torch.atan2(-R[..., 2, 0], cos_y)
    rz = torch.atan2(R[..., 1, 0], R[..., 0, 0])
    return torch.stack([rx, ry, rz], dim=-1)


def rotation_6d_to_matrix(d6: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) rotations from (..., 6) = two unnormalised columns, by Gram-Schmidt."""
    a1, a2 = d6[..., :3], d6[..., 3:]
    x = a1 / torch.linalg.vector_norm(a1, dim=-1, keepdim=True).clamp_min(EPS_NORM)
    z = torch.linalg.cross(x, a2)
    z = z / torch.linalg.vector_norm(z, dim=-1, keepdim=True).clamp_min(EPS_NORM)
    y = torch.linalg.cross(z, x)
    return torch.stack([x, y, z], dim=-1)


def matrix_to_rotation_6d(R: torch.Tensor) -> torch.Tensor:
    """(..., 6) first two columns of (..., 3, 3) rotations."""
    return torch.cat([R[..., :, 0], R[..., :, 1]], dim=-1)


def rotation_between(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) minimal rotation taking direction ``a`` onto direction ``b`` (..., 3).

    Rodrigues about ``a × b``; antiparallel pairs (undefined axis) turn about any axis
    orthogonal to ``a``.
    """
    a = a / torch.linalg.vector_norm(a, dim=-1, keepdim=True).clamp_min(EPS_NORM)
    b = b / torch.linalg.vector_norm(b, dim=-1, keepdim=True).clamp_min(EPS_NORM)
    axis = torch.linalg.cross(a, b)
    sin = torch.linalg.vector_norm(axis, dim=-1)
    cos = (a * b).sum(-1)
    # Fallback axis for antiparallel vectors: a × e for the basis vector least aligned with a.
    basis = torch.eye(3, dtype=a.dtype, device=a.device)[a.abs().argmin(dim=-1)]
    fallback = torch.linalg.cross(a, basis)
    axis = torch.where((sin > 1e-9)[..., None], axis, fallback)
    axis = axis / torch.linalg.vector_norm(axis, dim=-1, keepdim=True).clamp_min(EPS_NORM)
    angle = torch.atan2(sin, cos)
    return axis_angle_to_matrix(axis * angle[..., None])


def axis_angle_to_matrix(v: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) rotations from (..., 3) rotation vectors [rad] (Rodrigues)."""
    angle = torch.linalg.vector_norm(v, dim=-1, keepdim=True)
    k = v / angle.clamp_min(EPS_NORM)
    kx, ky, kz = k.unbind(-1)
    zero = torch.zeros_like(kx)
    K = torch.stack([zero, -kz, ky, kz, zero, -kx, -ky, kx, zero], dim=-1).unflatten(-1, (3, 3))
    s = torch.sin(angle)[..., None]
    c = torch.cos(angle)[..., None]
    eye = torch.eye(3, dtype=v.dtype, device=v.device).expand(K.shape)
    return eye + s * K + (1.0 - c) * (K @ K)


def procrustes_rotation(source: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """(..., 3, 3) rotation R minimising Σ|R·source_i − target_i|² over (..., N, 3) points.

    Both point sets must already be centred on corresponding origins (Kabsch without the
    translation); the reflection case is corrected so det(R) = +1.
    """
    H = source.transpose(-1, -2) @ target  # (..., 3, 3) = Σ s_i t_iᵀ
    U, _, Vh = torch.linalg.svd(H)
    d = torch.sign(torch.linalg.det(Vh.transpose(-1, -2) @ U.transpose(-1, -2)))
    D = torch.diag_embed(torch.stack([torch.ones_like(d), torch.ones_like(d), d], dim=-1))
    return Vh.transpose(-1, -2) @ D @ U.transpose(-1, -2)
