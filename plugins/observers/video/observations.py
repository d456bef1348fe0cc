"""MediaPipe's raw landmarks (a :class:`~.perception.Perception`) as :class:`Observations`:
the pose checked against the hands, placed in the camera, each hand given its side and
its 3D; and a rotated recording's landmarks turned upright first."""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from retarget_framework.errors import InputError
from retarget_framework.types import (
    BODY_KEYPOINTS,
    HAND_WRIST,
    N_HAND_LANDMARKS,
    N_HANDS,
    SIDES,
    FloatArray,
    Observations,
)
from retarget_plugins.observers.mediapipe_layout import (
    POSE33_ELBOW,
    POSE33_TO_BODY,
    POSE33_WRIST,
    map_body,
)
from retarget_plugins.observers.upright import (
    turn_camera_xy,
    turn_px,
    turned_size,
    upright_quarter_turns,
)
from retarget_plugins.observers.video.geometry import (
    HAND_GATE_FOREARMS,
    MIN_GATE_PX,
    MIN_PLACE_VISIBILITY,
    assign_hands,
    palm_size,
    place_in_camera,
    similarity_align,
)
from retarget_plugins.observers.video.perception import Perception

__all__ = ["observations_from_perception", "turned_perception", "upright_turns"]

# A pose is implausible when a detected hand's palm (mean wrist-MCP distance, ~0.09 m) is
# wider than this fraction of the pose's shoulder width (~0.38 m, ratio ~0.25 face-on):
# 0.8 leaves room for a turned torso and a hand held near the camera.
MAX_PALM_TO_SHOULDER = 0.8
# When most frames with both a pose and a hand fail that test, the pose is a hallucination
# throughout (MediaPipe Pose keeps "tracking" it) and is dropped from every frame.
IMPLAUSIBLE_BODY_FRACTION = 0.5
BODY_WRIST = (BODY_KEYPOINTS.index("left_wrist"), BODY_KEYPOINTS.index("right_wrist"))


def upright_turns(perception: Perception) -> int:
    """Quarter turns of a rotated recording
    (:func:`~retarget_plugins.observers.upright.upright_quarter_turns` on the body keypoints
    MediaPipe Pose saw with visibility of at least :data:`.geometry.MIN_PLACE_VISIBILITY`;
    0: upright)."""
    p = perception
    pose_px = p.pose_norm[..., :2] * np.array([p.width, p.height], dtype=np.float64)
    body_2d, conf = map_body(pose_px, p.pose_visibility, POSE33_TO_BODY)
    seen = (conf >= MIN_PLACE_VISIBILITY) & p.pose_found[:, None]
    return upright_quarter_turns(np.where(seen[..., None], body_2d, np.nan), seen)


def turned_perception(perception: Perception, k: int) -> Perception:
    """The perception of the recording turned counter-clockwise by k quarter turns: image
    coordinates about the image's centre (width and height swap for odd k), the relative
    depths kept in pixels, the camera-aligned world landmarks about the depth axis."""
    p = perception
    W, H = turned_size(k, p.width, p.height)
    size_in = np.array([p.width, p.height], dtype=np.float64)
    size_out = np.array([W, H], dtype=np.float64)

    def norm(points: FloatArray) -> FloatArray:
        out = np.array(points, dtype=np.float64, copy=True)
        out[..., :2] = turn_px(points[..., :2] * size_in, k, p.width, p.height) / size_out
        out[..., 2] = points[..., 2] * p.width / W  # relative depth in x scale: same pixels
        return out

    return replace(
        p,
        width=W,
        height=H,
        pose_norm=norm(p.pose_norm),
        pose_world=turn_camera_xy(p.pose_world, k),
        hand_norm=norm(p.hand_norm),
        hand_world=turn_camera_xy(p.hand_world, k),
    )


def observations_from_perception(
    perception: Perception, K: FloatArray, *, sequence: str, mirrored: bool, source: str
) -> Observations:
    """Turn MediaPipe's raw landmarks into :class:`Observations` (camera geometry, sides).

    Raises:
        InputError: no person (body or hand) in any frame.
    """
    p = perception
    T, W, H = p.frames, p.width, p.height
    scale_px = np.array([W, H], dtype=np.float64)
    notes: list[str] = []

    # Body: 2D keypoints with visibility, plausibility against the hands, 3D placement.
    pose_px = p.pose_norm[..., :2] * scale_px
    hand_px = p.hand_norm[..., :2] * scale_px  # (T, D, 21, 2)
    body = p.pose_found.copy()
    shoulder_px = np.linalg.norm(pose_px[:, 11] - pose_px[:, 12], axis=-1)
    palm_px = np.where(p.hand_found, palm_size(hand_px), 0.0)  # (T, D)
    with np.errstate(invalid="ignore"):
        implausible = body & (palm_px.max(axis=1) > MAX_PALM_TO_SHOULDER * shoulder_px)
    both = body & p.hand_found.any(axis=1)
    if both.any() and implausible.sum() > IMPLAUSIBLE_BODY_FRACTION * both.sum():
        notes.append(
            f"video: the body model's pose is smaller than the hand in {int(implausible.sum())} "
            f"of {int(both.sum())} frames with a hand (a close-up of a hand, no torso in view): "
            "no body is used"
        )
        body[:] = False
    elif implausible.any():
        notes.append(f"video: implausible body pose dropped in {int(implausible.sum())} frame(s)")
        body &= ~implausible
    weight = np.where(p.pose_visibility >= MIN_PLACE_VISIBILITY, p.pose_visibility, 0.0)
    weight[~body] = 0.0
    translation, reproj_px = place_in_camera(p.pose_world, pose_px, weight, K)
    body &= np.isfinite(translation).all(axis=1)
    body_2d, body_conf = map_body(pose_px, p.pose_visibility, POSE33_TO_BODY)
    body_world, _ = map_body(p.pose_world, p.pose_visibility, POSE33_TO_BODY)
    init_body = body_world + translation[:, None, :]
    body_2d[~body] = np.nan
    body_conf[~body] = 0.0
    init_body[~body] = np.nan
    if body.any():
        notes.append(
            f"video: body placed in the camera with a median reprojection error of "
            f"{np.nanmedian(reproj_px[body]):.1f} px"
        )

    # Hands: assign detections to the person's wrists, then camera-axes geometry.
    wrist_px = pose_px[:, list(POSE33_WRIST)]  # (T, 2, 2)
    elbow_px = pose_px[:, list(POSE33_ELBOW)]
    forearm_px = np.nan_to_num(np.linalg.norm(wrist_px - elbow_px, axis=-1)).max(axis=1)
    gate = np.maximum(HAND_GATE_FOREARMS * forearm_px, MIN_GATE_PX)
    # MediaPipe Hands labels as if the image were a mirrored selfie: in a plain camera view
    # its "Left" is the person's right hand.
    label_side = np.where(p.hand_label == 0, 0 if mirrored else 1, 1 if mirrored else 0)
    side_of = assign_hands(
        hand_px[:, :, HAND_WRIST], p.hand_found, label_side, wrist_px, body, gate
    )
    dropped = p.hand_found & (side_of < 0)
    if (dropped & body[:, None]).any():
        notes.append(
            f"video: {int((dropped & body[:, None]).sum())} hand detection(s) farther than "
            f"{HAND_GATE_FOREARMS:g} forearm length from both of the body's wrists were dropped"
        )
    if (dropped & ~body[:, None]).any():
        notes.append(
            f"video: {int((dropped & ~body[:, None]).sum())} second detection(s) of an "
            "already seen hand in frames without a body were dropped"
        )
    if body.any() and p.hand_found.any():
        agree = (side_of >= 0) & (side_of == label_side)
        assigned = int((side_of >= 0).sum())
        if assigned and agree.sum() < assigned:
            notes.append(
                f"video: the hand tracker's label disagreed with the body geometry on "
                f"{assigned - int(agree.sum())} of {assigned} assigned hands (geometry used)"
            )

    hand_2d = np.full((T, N_HANDS, N_HAND_LANDMARKS, 2), np.nan)
    hand_conf = np.zeros((T, N_HANDS, N_HAND_LANDMARKS))
    hand_local = np.full((T, N_HANDS, N_HAND_LANDMARKS, 3), np.nan)
    local_conf = np.zeros((T, N_HANDS))
    init_hand = np.full((T, N_HANDS, N_HAND_LANDMARKS, 3), np.nan)
    t_idx, d_idx = np.nonzero(side_of >= 0)
    if t_idx.size:
        sides = side_of[t_idx, d_idx]
        world = p.hand_world[t_idx, d_idx]  # (N, 21, 3) [m]
        # The hand's image evidence in pixels with MediaPipe's relative depth (x scale).
        image = np.concatenate(
            [hand_px[t_idx, d_idx] - K[:2, 2], p.hand_norm[t_idx, d_idx, :, 2:] * W], axis=-1
        )
        R, s = similarity_align(world, image)
        local = np.einsum("nij,npj->npi", R, world - world[:, :1])
        # Weak perspective: s [px/m] = f / depth of the hand's centroid.
        centroid = np.einsum("nij,nj->ni", R, world.mean(axis=1) - world[:, 0])
        depth = K[0, 0] / np.maximum(s, 1e-9) - centroid[:, 2]
        wrist_ray = np.concatenate(
            [(hand_px[t_idx, d_idx, 0] - K[:2, 2]) / np.diag(K)[:2], np.ones((t_idx.size, 1))],
            axis=-1,
        )

        wrist_kp = np.asarray(BODY_WRIST)[sides]
        # With a body, the hand's wrist sits at the body wrist's depth on the hand's own
        # wrist ray: the hand then reprojects onto its own landmarks while its depth comes
        # from the whole-body fit, far better conditioned than one hand's image size.
        body_depth = init_body[t_idx, wrist_kp, 2]
        depth = np.where(np.isfinite(body_depth), body_depth, depth)
        anchor = wrist_ray * depth[:, None]
        hand_2d[t_idx, sides] = hand_px[t_idx, d_idx]
        hand_conf[t_idx, sides] = 1.0
        hand_local[t_idx, sides] = local
        local_conf[t_idx, sides] = 1.0
        init_hand[t_idx, sides] = local + anchor[:, None, :]

    hand_seen = local_conf > 0
    valid = body | hand_seen.any(axis=1)
    if not valid.any():
        raise InputError(
            f"{source}: no person found in any of its {T} frames (MediaPipe Pose saw no body "
            "and Hands no hand); check that the video shows a person, or lower "
            "observer.body_min_confidence / observer.hand_min_detection_confidence"
        )
    counts = ", ".join(
        f"{SIDES[side]} hand {int(hand_seen[:, side].sum())}" for side in range(N_HANDS)
    )
    notes.insert(0, f"video: {T} frames; body in {int(body.sum())}, {counts}")
    if not body.any():
        notes.append(
            "video: no body in any frame: the arms are not observed (init_body_3d is NaN "
            "throughout); the reconstruction starts from relaxed arms, the arm of a seen hand "
            "holding it (human=rig), and retargets the hands"
        )
    return Observations(
        sequence=sequence,
        fps=p.fps,
        image_size=(W, H),
        intrinsics=K,
        valid=valid,
        sources=("video",),
        body_2d=body_2d,
        body_2d_conf=body_conf,
        hand_2d=hand_2d,
        hand_2d_conf=hand_conf,
        hand_local_3d=hand_local,
        hand_local_conf=local_conf,
        init_body_3d=init_body,
        init_body_3d_conf=body_conf,  # a world landmark MediaPipe is unsure of is a guess
        init_hand_3d=init_hand,
        notes=tuple(notes),
    )
