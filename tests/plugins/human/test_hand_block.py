"""The 54-dim MHR hand block: layout, decode/encode round trips, anatomical limits."""

from __future__ import annotations

import numpy as np
import torch

from retarget_plugins.human import hand_block as hb

EXACT = 1e-10  # [rad] round trips through trigonometry, rounding only
# An encoded DoF at a limit moves inside by at most m·(1 − tanh 3) (SATURATION_CLIP).
AT_LIMIT_SHIFT = hb.LIMIT_MARGIN * (1.0 - hb.SATURATION_CLIP) + 1e-12  # [rad]

LO, HI = (torch.as_tensor(hb.HAND_DOF_LIMITS[:, i]) for i in (0, 1))


def _in_limit_dofs(rng: np.random.Generator, n: int, inset: float = 1e-3) -> torch.Tensor:
    u = torch.as_tensor(rng.uniform(size=(n, hb.N_HAND_DOFS)))
    return LO + inset + (HI - LO - 2 * inset) * u


def test_layout_matches_mhr() -> None:
    assert len(hb.HAND_DOF_NAMES) == 27 and hb.N_HAND_BLOCK == 54
    # formats.md §1.2 names at the recovered model indices.
    expected = {93: "pinky1_rx", 77: "pinky1_ry", 89: "pinky2_rz", 82: "middle1_rz",
                68: "thumb0_ry", 69: "thumb0_rz", 72: "thumb1_rz", 74: "thumb3_rz"}  # fmt: skip
    for model_index, name in expected.items():
        i = hb.HAND_DOF_MODEL_INDEX_RIGHT.index(model_index)
        assert hb.HAND_DOF_NAMES[i] == name
        assert hb.HAND_DOF_MODEL_INDEX_LEFT[i] == model_index + 27
    # Hinges are (sin, cos) pairs: pinky2 sits at 6:8, thumb0 (ry, rz) at 40:44.
    block = hb.euler_to_block(torch.zeros(1, 27, dtype=torch.float64))
    block[0, 6:8] = torch.tensor([np.sin(0.3), np.cos(0.3)])
    block[0, 40:44] = torch.tensor([np.sin(-0.2), np.cos(-0.2), np.sin(0.1), np.cos(0.1)])
    euler = hb.block_to_euler(block)[0]
    names = hb.HAND_DOF_NAMES
    assert abs(euler[names.index("pinky2_rz")] - 0.3) < EXACT
    assert abs(euler[names.index("thumb0_ry")] + 0.2) < EXACT
    assert abs(euler[names.index("thumb0_rz")] - 0.1) < EXACT
    others = [i for i, n in enumerate(names) if n not in ("pinky2_rz", "thumb0_ry", "thumb0_rz")]
    assert torch.all(euler[others].abs() < EXACT)


def test_six_d_joint_is_xyz_euler_of_the_first_two_columns() -> None:
    rx, ry, rz = 0.2, -0.3, 0.5
    cx, sx, cy, sy, cz, sz = np.cos(rx), np.sin(rx), np.cos(ry), np.sin(ry), np.cos(rz), np.sin(rz)
    Rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    Ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    Rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    R = Rz @ Ry @ Rx
    block = hb.euler_to_block(torch.zeros(1, 27, dtype=torch.float64))
    block[0, 0:6] = 2.5 * torch.as_tensor(np.concatenate([R[:, 0], R[:, 1]]))  # unnormalised
    euler = hb.block_to_euler(block)[0, :3].numpy()
    np.testing.assert_allclose(euler, [rx, ry, rz], atol=EXACT)


def test_decode_of_encode_reproduces_in_limit_dofs(rng: np.random.Generator) -> None:
    dofs = _in_limit_dofs(rng, 200, inset=1e-3)
    torch.testing.assert_close(hb.decode(hb.encode(dofs)), dofs, atol=EXACT, rtol=0)


def test_encode_of_decode_keeps_the_dofs(rng: np.random.Generator) -> None:
    block = torch.as_tensor(rng.normal(size=(300, 54)))
    dofs = hb.decode(block)
    again = hb.decode(hb.encode(dofs))
    assert torch.all((again - dofs).abs() <= AT_LIMIT_SHIFT)
    interior = ((dofs - LO) > 1e-3) & ((HI - dofs) > 1e-3)
    assert interior.float().mean() > 0.2
    assert torch.all((again - dofs)[interior].abs() < EXACT)


def test_limits_respected_for_any_block(rng: np.random.Generator) -> None:
    block = torch.as_tensor(10.0 * rng.normal(size=(2000, 54)))
    dofs = hb.decode(block)
    assert torch.all(dofs >= LO) and torch.all(dofs <= HI)
    # ...and the saturation is reached: some DoFs come within a margin of each limit.
    assert torch.all((HI - dofs).min(dim=0).values < hb.LIMIT_MARGIN)


def test_soft_limit_is_identity_inside_and_monotone() -> None:
    lo, hi = torch.tensor(-0.5, dtype=torch.float64), torch.tensor(1.0, dtype=torch.float64)
    m = hb.limit_margin(lo, hi)
    x = torch.linspace(-5, 5, 20001, dtype=torch.float64, requires_grad=True)
    y = hb.soft_limit(x, lo, hi, m)
    inside = (x > lo + m) & (x < hi - m)
    torch.testing.assert_close(y[inside], x[inside])
    (grad,) = torch.autograd.grad(y.sum(), x)
    assert torch.all(grad[x.abs() < 2.0] > 0)  # strictly increasing where it matters
    assert torch.all(torch.diff(y.detach()) >= 0)
    # The inverse is exact up to 3 margins into the saturation (SATURATION_CLIP).
    back = hb.soft_limit_inverse(y.detach(), lo, hi, m)
    invertible = (x > lo - 1.9 * m) & (x < hi + 1.9 * m)
    torch.testing.assert_close(back[invertible], x.detach()[invertible])


def test_sam3d_mean_decodes_to_a_relaxed_hand() -> None:
    dofs = hb.block_to_euler(hb.sam3d_block(np.zeros(54)))
    flexions = [hb.HAND_DOF_NAMES.index(f"{f}2_rz") for f in ("pinky", "ring", "middle", "index")]
    assert torch.all(dofs[flexions] > 0.1) and torch.all(dofs[flexions] < 0.5)
