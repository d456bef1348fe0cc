"""The ``rig`` human model: geometry, Jacobian, limits, batching, shape and the fit."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from retarget_framework.errors import ConfigError, InputError
from retarget_framework.plugins import options
from retarget_framework.types import HAND_INDEX, HAND_LITTLE, HAND_MIDDLE, HAND_THUMB
from retarget_plugins.human import hand_block as hb
from retarget_plugins.human.rig import (
    ARM_LIMITS,
    ARM_PARAMETER_NAMES,
    HAND_PARAMETER_NAMES,
    R_FACING_CAMERA,
    RigHumanModel,
    RigShape,
    nearest_true,
)
from retarget_plugins.observers.demo import DemoObserver

EXACT = 1e-12  # [m] same arithmetic, rounding only
FD_STEP = 1e-6  # central-difference step [rad]
FD_TOL = 1e-5  # Jacobian agreement
FIT_BODY_MM = 2.0  # mean body landmark error of the fit round trip [mm]
FIT_HAND_MM = 5.0  # mean hand landmark error of the fit round trip [mm]
LIMIT_INSET = 1e-3  # [rad] samples stay this far inside the limits


def _rotation(rng: np.random.Generator, max_angle: float) -> np.ndarray:
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    a = rng.uniform(-max_angle, max_angle)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(a) * K + (1 - np.cos(a)) * K @ K


def random_params(rng: np.random.Generator, T: int) -> dict[str, torch.Tensor]:
    """In-limit arms and hand DoFs; torsos turned up to 0.5 rad from facing the camera."""
    lo, hi = ARM_LIMITS[:, 0] + LIMIT_INSET, ARM_LIMITS[:, 1] - LIMIT_INSET
    arms = lo + (hi - lo) * rng.uniform(size=(T, 2, 10))
    dlo, dhi = hb.HAND_DOF_LIMITS[:, 0] + LIMIT_INSET, hb.HAND_DOF_LIMITS[:, 1] - LIMIT_INSET
    dofs = torch.as_tensor(dlo + (dhi - dlo) * rng.uniform(size=(T, 2, 27)))
    R = np.stack([_rotation(rng, 0.5) @ R_FACING_CAMERA for _ in range(T)])
    t = np.array([0.0, -0.3, 2.5]) + 0.2 * rng.normal(size=(T, 3))
    return {
        "arms": torch.as_tensor(arms),
        "hands": hb.encode(dofs),
        "root_rotation": torch.as_tensor(R),
        "root_translation": torch.as_tensor(t),
    }


def observed(params: dict[str, torch.Tensor], model: RigHumanModel) -> tuple[np.ndarray, ...]:
    """(body_3d (T, K, 3) in BODY_KEYPOINTS layout with hips, hands (T, 2, 21, 3))."""
    lm = model.forward(params)
    T = lm.body.shape[0]
    body = np.full((T, 10, 3), np.nan)
    body[:, 1:8] = lm.body.numpy()
    R, t = params["root_rotation"].numpy(), params["root_translation"].numpy()
    # Hips 0.5 m straight below the rest shoulders' midpoint (torso axes), so the torso
    # frame measured from the landmarks is the one they were made with.
    mid = model.shape.clavicle.mean(axis=0)
    for k, x in ((8, 0.1), (9, -0.1)):
        body[:, k] = t + np.einsum("tij,j->ti", R, mid + np.array([x, -0.5, 0.0]))
    return body, lm.hands.numpy()


@pytest.fixture
def model() -> RigHumanModel:
    return RigHumanModel()


def test_registered_and_named() -> None:
    assert {"rig", "mhr"} <= set(options("human"))
    assert len(ARM_PARAMETER_NAMES) == 20 and ARM_PARAMETER_NAMES[0] == "l_clavicle_rx"
    assert ARM_PARAMETER_NAMES[10:] == tuple(
        n.replace("l_", "r_", 1) for n in ARM_PARAMETER_NAMES[:10]
    )
    assert ARM_PARAMETER_NAMES[19] == "r_wrist_rz" and HAND_PARAMETER_NAMES[27] == "r_pinky1_rx"
    with pytest.raises(ConfigError, match="float16"):
        RigHumanModel(dtype="float16")


def test_neutral_pose_hangs_the_arms_palms_in(model: RigHumanModel) -> None:
    zero = {
        "arms": torch.zeros(1, 2, 10, dtype=torch.float64),
        "hands": hb.encode(torch.zeros(1, 2, 27, dtype=torch.float64)),
        "root_rotation": torch.as_tensor(R_FACING_CAMERA)[None],
        "root_translation": torch.zeros(1, 3, dtype=torch.float64),
    }
    lm = model.forward(zero)
    body, hands = lm.body[0].numpy(), lm.hands[0].numpy()
    s = model.shape
    assert body[1, 0] > 0 > body[2, 0]  # the left shoulder is on the image's right (+x)
    for side in (0, 1):
        shoulder, elbow, wrist = body[1 + side], body[3 + side], body[5 + side]
        np.testing.assert_allclose(elbow - shoulder, [0, s.upper_arm[side], 0], atol=EXACT)
        np.testing.assert_allclose(wrist - elbow, [0, s.forearm[side], 0], atol=EXACT)
        h = hands[side]
        np.testing.assert_allclose(h[0], wrist, atol=EXACT)
        assert h[HAND_MIDDLE[3], 1] > h[HAND_MIDDLE[0], 1] > wrist[1]  # fingers point down
        # Palm toward the thigh: thumb and index forward (toward the camera, -z).
        assert h[HAND_THUMB[3], 2] < h[HAND_LITTLE[0], 2]
        assert h[HAND_INDEX[0], 2] < h[HAND_LITTLE[0], 2]
    # The sides mirror each other through the sagittal plane (x -> -x here).
    np.testing.assert_allclose(hands[1] * [-1, 1, 1], hands[0], atol=EXACT)


def test_segment_lengths_hold_in_every_pose(model: RigHumanModel, rng) -> None:
    lm = model.forward(random_params(rng, 50))
    s = model.shape
    for side in (0, 1):
        up = torch.linalg.vector_norm(lm.body[:, 3 + side] - lm.body[:, 1 + side], dim=-1)
        fore = torch.linalg.vector_norm(lm.body[:, 5 + side] - lm.body[:, 3 + side], dim=-1)
        assert torch.allclose(up, torch.tensor(s.upper_arm[side], dtype=up.dtype), atol=EXACT)
        assert torch.allclose(fore, torch.tensor(s.forearm[side], dtype=up.dtype), atol=EXACT)
        tip = torch.linalg.vector_norm(lm.hands[:, side, 8] - lm.hands[:, side, 7], dim=-1)
        assert torch.allclose(tip, torch.tensor(s.finger_phalanges[side, 0, 2]), atol=EXACT)


def test_landmark_jacobian_matches_central_differences(model: RigHumanModel, rng) -> None:
    p = random_params(rng, 2)

    def landmarks(arms: torch.Tensor, hands: torch.Tensor) -> torch.Tensor:
        lm = model.forward({**p, "arms": arms, "hands": hands})
        return torch.cat([lm.body.flatten(), lm.hands.flatten()])

    arms = p["arms"].clone().requires_grad_(True)
    hands = p["hands"].clone().requires_grad_(True)
    assert torch.autograd.gradcheck(landmarks, (arms, hands), eps=FD_STEP, atol=FD_TOL)


def test_limits_respected_for_any_parameters(model: RigHumanModel, rng) -> None:
    params = {
        "arms": torch.as_tensor(5.0 * rng.normal(size=(500, 2, 10))),
        "hands": torch.as_tensor(5.0 * rng.normal(size=(500, 2, 54))),
    }
    angles = model.joint_angles(params)
    lo, hi = torch.as_tensor(ARM_LIMITS[:, 0]), torch.as_tensor(ARM_LIMITS[:, 1])
    assert torch.all(angles["arms"] >= lo) and torch.all(angles["arms"] <= hi)
    dlo, dhi = (torch.as_tensor(hb.HAND_DOF_LIMITS[:, i]) for i in (0, 1))
    assert torch.all(angles["hand_dofs"] >= dlo) and torch.all(angles["hand_dofs"] <= dhi)
    # In-limit arm parameters are the joint angles themselves.
    inner = random_params(rng, 20)["arms"]
    lim = model.limited_arms(inner)
    inside = (inner > lo + 0.1) & (inner < hi - 0.1)
    torch.testing.assert_close(lim[inside], inner[inside], atol=EXACT, rtol=0)


def test_frames_are_independent(model: RigHumanModel, rng) -> None:
    p = random_params(rng, 4)
    arms = p["arms"].clone().requires_grad_(True)
    hands = p["hands"].clone().requires_grad_(True)
    lm = model.forward({**p, "arms": arms, "hands": hands})
    g_arms, g_hands = torch.autograd.grad(lm.body[1].sum() + lm.hands[1].sum(), (arms, hands))
    others = [0, 2, 3]
    assert torch.all(g_arms[others] == 0) and torch.all(g_hands[others] == 0)
    assert g_arms[1].abs().sum() > 0 and g_hands[1].abs().sum() > 0
    alone = model.forward({k: v[1:2] for k, v in p.items()})
    torch.testing.assert_close(alone.hands[0], lm.hands[1].detach(), atol=EXACT, rtol=0)


def test_fit_reproduces_landmarks_of_random_poses(model: RigHumanModel, rng) -> None:
    T = 120
    body, hands = observed(random_params(rng, T), model)
    fit = model.fit_to_landmarks(body, hands, np.ones(T, dtype=bool))
    assert fit["arms"].shape == (T, 2, 10) and fit["hands"].shape == (T, 2, 54)
    lm = model.forward(fit)
    e_body = 1e3 * np.linalg.norm(lm.body.numpy() - body[:, 1:8], axis=-1)  # [mm]
    e_hand = 1e3 * np.linalg.norm(lm.hands.numpy() - hands, axis=-1)
    assert e_body.mean() < FIT_BODY_MM and e_hand.mean() < FIT_HAND_MM
    assert np.percentile(e_hand, 95) < FIT_HAND_MM


def test_fit_with_noise_stays_at_the_noise_level(model: RigHumanModel, rng) -> None:
    T, sigma = 40, 0.003  # [m] per axis
    body, hands = observed(random_params(rng, T), model)
    noisy_b = body + sigma * rng.normal(size=body.shape)
    noisy_h = hands + sigma * rng.normal(size=hands.shape)
    lm = model.forward(model.fit_to_landmarks(noisy_b, noisy_h, np.ones(T, dtype=bool)))
    # A 3-D Gaussian of σ per axis has mean norm ≈ 1.6σ: the fit's residual must stay
    # below it, and so must its error against the clean landmarks (it filters, not adds).
    for clean, noisy, fitted in (
        (body[:, 1:8], noisy_b[:, 1:8], lm.body),
        (hands, noisy_h, lm.hands),
    ):
        assert np.linalg.norm(fitted.numpy() - noisy, axis=-1).mean() < 1.6 * sigma
        assert np.linalg.norm(fitted.numpy() - clean, axis=-1).mean() < 1.6 * sigma


def test_fit_of_a_frame_depends_on_its_chunk_only(rng) -> None:
    """The polish solves chunks of ``fit_chunk_frames`` frames: a frame's fit is the same
    in a longer sequence (one LBFGS over every frame would couple them all)."""
    T, sigma = 24, 0.003  # [m] noise: every frame needs the polish
    body, hands = observed(random_params(rng, T), RigHumanModel())
    body += sigma * rng.normal(size=body.shape)
    hands += sigma * rng.normal(size=hands.shape)
    half, ok = T // 2, np.ones(T, dtype=bool)
    alone = RigHumanModel(fit_chunk_frames=half).fit_to_landmarks(
        body[:half], hands[:half], ok[:half]
    )
    chunked = RigHumanModel(fit_chunk_frames=half).fit_to_landmarks(body, hands, ok)
    joint = RigHumanModel(fit_chunk_frames=T).fit_to_landmarks(body, hands, ok)
    for key in ("arms", "hands"):
        # (batched closed-form arithmetic rounds differently by batch size)
        torch.testing.assert_close(chunked[key][:half], alone[key], rtol=0, atol=1e-9)
        assert not torch.allclose(joint[key][:half], alone[key], rtol=0, atol=1e-6)
    for bad in (0, 2.5, True, "64"):
        with pytest.raises(ConfigError, match="fit_chunk_frames must be an integer >= 1"):
            RigHumanModel(fit_chunk_frames=bad)  # type: ignore[arg-type]


def test_fit_without_hands_and_with_invalid_frames(model: RigHumanModel, rng) -> None:
    T = 10
    body, _ = observed(random_params(rng, T), model)
    valid = np.ones(T, dtype=bool)
    valid[3] = False
    body[5] = np.nan
    fit = model.fit_to_landmarks(body, None, valid)
    lm = model.forward(fit)
    good = [t for t in range(T) if t not in (3, 5)]
    err = np.linalg.norm(lm.body.numpy()[good] - body[good, 1:8], axis=-1)
    assert err.mean() < 1e-3 * FIT_BODY_MM
    torch.testing.assert_close(hb.decode(fit["hands"]), torch.zeros(T, 2, 27, dtype=torch.float64))
    torch.testing.assert_close(fit["root_translation"][5], fit["root_translation"][4])
    with pytest.raises(InputError, match="no valid frame"):
        model.fit_to_landmarks(body, None, np.zeros(T, dtype=bool))


def test_shape_from_observations_recovers_dimensions(rng) -> None:
    d = RigShape.default()
    true = RigShape(
        clavicle=d.clavicle * 1.1,
        upper_arm=np.array([0.28, 0.29]),
        forearm=np.array([0.24, 0.23]),
        finger_mcp=d.finger_mcp * 0.9,
        finger_phalanges=d.finger_phalanges * 1.05,
        thumb_cmc=d.thumb_cmc * 1.1,
        thumb_segments=d.thumb_segments * 0.95,
    )
    model = RigHumanModel(shape=true)
    p = random_params(rng, 30)
    p["arms"][..., 0:3] = 0.0  # clavicles at rest: the shoulder line is the torso's X
    body, hands = observed(p, model)
    hands[:5] = np.nan  # unseen frames are skipped
    est = RigShape.from_observations(body, hands, np.ones(30, dtype=bool))
    for name in ("upper_arm", "forearm", "finger_phalanges", "thumb_segments", "finger_mcp"):
        np.testing.assert_allclose(getattr(est, name), getattr(true, name), atol=1e-9)
    np.testing.assert_allclose(est.clavicle, true.clavicle, atol=1e-9)
    no_hands = RigShape.from_observations(body, None, np.ones(30, dtype=bool))
    np.testing.assert_allclose(no_hands.finger_phalanges, d.finger_phalanges)


def test_initialise_reproduces_the_demo_sequence() -> None:
    obs = DemoObserver().observe("grasp_right_mid")
    model = RigHumanModel()
    params = model.initialise(obs)
    lm = model.forward(params)
    e_body = np.linalg.norm(lm.body.numpy() - obs.init_body_3d[:, 1:8], axis=-1)
    e_hand = np.linalg.norm(lm.hands.numpy() - obs.init_hand_3d, axis=-1)
    assert e_body.mean() < 1e-3 * FIT_BODY_MM and e_hand.mean() < 1e-3 * FIT_HAND_MM
    np.testing.assert_allclose(model.shape.upper_arm, 0.30, atol=1e-9)  # the demo's arm


def test_the_fitted_shape_travels_as_state_to_another_instance(rng) -> None:
    """state()/with_state(): a fresh rig given a fitted rig's state forms the same
    landmarks from the same params; the fitted instance is not changed."""
    d = RigShape.default()
    fitted = RigHumanModel(shape=dataclasses.replace(d, upper_arm=np.array([0.33, 0.27])))
    p = random_params(rng, 4)
    fresh = RigHumanModel()
    rebuilt = fresh.with_state(fitted.state())
    assert rebuilt is not fresh and fresh.shape is not rebuilt.shape
    np.testing.assert_array_equal(rebuilt.forward(p).hands, fitted.forward(p).hands)
    assert not np.allclose(fresh.forward(p).hands, fitted.forward(p).hands)
    assert fresh.with_state({}) is fresh
    with pytest.raises(InputError, match="rig shape has the fields"):
        fresh.with_state({"upper_arm": np.ones(2)})


def test_a_model_without_state_refuses_one() -> None:
    from retarget_framework.stages.human_model import HumanModel

    class Stateless(HumanModel):
        def parameter_sizes(self) -> dict[str, int]:
            return {}

        def forward(self, params):  # type: ignore[no-untyped-def]
            raise AssertionError

        def initialise(self, observations):  # type: ignore[no-untyped-def]
            raise AssertionError

    model = Stateless()
    assert model.state() == {} and model.with_state({}) is model
    with pytest.raises(InputError, match=r"constants \['scale'\].*same human model"):
        model.with_state({"scale": np.ones(())})


def test_float32_forward(rng) -> None:
    p = random_params(rng, 3)
    lm64 = RigHumanModel().forward(p)
    lm32 = RigHumanModel(dtype="float32").forward({k: v.float() for k, v in p.items()})
    assert lm32.hands.dtype == torch.float32
    torch.testing.assert_close(lm32.hands.double(), lm64.hands, atol=1e-5, rtol=0)


def test_nearest_true_matches_the_dense_table(rng: np.random.Generator) -> None:
    # The O(T) replacement of the T x T |i - j| argmin the fit used to hold frames
    # without a body at the nearest usable frame: same index, earlier one on a tie.
    for T in (1, 2, 7, 60):
        for p in (0.1, 0.5, 1.0):
            mask = rng.random(T) < p
            mask[rng.integers(T)] = True
            idx = np.arange(T)
            good = idx[mask]
            dense = good[np.abs(idx[:, None] - good[None, :]).argmin(axis=1)]
            np.testing.assert_array_equal(nearest_true(mask), dense)
    np.testing.assert_array_equal(nearest_true(np.array([1, 0, 0, 0, 1], bool)), [0, 0, 0, 4, 4])
