"""The arms' candidates: each elbow's two depths and each wrist's two given its elbow,
under the arm priors in the lifted torso's axes (reaching forward, not behind the frontal
plane, the elbow's range, the hand's apparent size, hands outside the body); and the
relaxed arm an arm never seen hangs in."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from retarget_framework.types import BoolArray, FloatArray
from retarget_plugins.observers.lift2d.geometry import (
    FLEXION_SIGMA_RAD,
    direction,
    hinge,
    segment_candidates,
)
from retarget_plugins.observers.lift2d.lengths import LENGTH_SIGMA

__all__ = ["ArmCandidates", "TorsoAxes", "arm_candidates", "inside_body_cost", "relaxed_arm_torso"]

# Arm priors, in units of the segment's length along the torso's forward axis (its
# forward component: 0.3 is 17°): signing and grasping hold the elbows a little and the
# forearms well in front of the frontal plane (the demo's 16 sequences: upper arm 12°,
# forearm 28° on average; MediaPipe's world landmarks of the three real signing clips in
# ../shared/data: 27-46° and 46-50°); how far behind the frontal plane an elbow (or the
# wrist, or the bent forearm) goes before it costs one unit.
UPPER_FORWARD = 0.3
FOREARM_FORWARD = 0.55
FORWARD_SIGMA = 0.4
BEHIND_SIGMA = 0.25
# Hands stay outside the body: the chest's and the face's front surface lies
# BODY_FRONT_M in front of the shoulder line (chest depth plus a wrist's half-thickness),
# over CHEST_HALF_WIDTH of the shoulder width and the torso's height; the head over
# HEAD_HALF_WIDTH_M and HEAD_HEIGHT_M above the shoulders. Points more than BODY_BACK_M
# behind the shoulder line are behind the body (a hand behind the back), not inside it.
BODY_FRONT_M = 0.12
BODY_BACK_M = 0.12
BODY_SURFACE_SIGMA_M = 0.03
CHEST_HALF_WIDTH = 0.4
HEAD_HALF_WIDTH_M = 0.09
HEAD_HEIGHT_M = 0.30
# A hand's apparent size gives its wrist's depth to this fraction (hand sizes vary by
# ~7 % once the body's size is fixed; the palm fit adds a few %).
HAND_DEPTH_SIGMA = 0.06
ELBOW_MAX_FLEXION_RAD = 2.6  # the rig's elbow_bend limit


class TorsoAxes(NamedTuple):
    """The lifted torso per frame: shoulder midpoint (T, 3) [m], axes X left, Y up,
    Z forward (T, 3) in camera coordinates, shoulder width and torso length [m]."""

    origin: FloatArray
    X: FloatArray
    Y: FloatArray
    Z: FloatArray
    width: float
    length: float


class ArmCandidates(NamedTuple):
    """Both arms' 4 states per frame (2 elbow × 2 wrist candidates, state = 2·elbow +
    wrist): elbows, wrists (T, 2, 4, 3) [m], their prior costs (T, 2, 4) (0 where the arm
    is unseen) and the points continuity compares (T, 2, 4, 2, 3), shoulder-relative."""

    elbows: FloatArray
    wrists: FloatArray
    cost: FloatArray
    points: FloatArray


def arm_candidates(
    sh: FloatArray,
    el_ray: FloatArray,
    wr_ray: FloatArray,
    el_ok: BoolArray,
    wr_ok: BoolArray,
    upper: float,
    fore: float,
    torso: TorsoAxes,
    noise_m: FloatArray,
    hand_depth_m: FloatArray,
) -> ArmCandidates:
    """Elbow and wrist candidates of both arms (``sh`` (T, 2, 3) shoulders [m], rays
    (T, 2, 3), seen masks (T, 2), ``noise_m`` (T,) a keypoint's noise at the body's depth
    [m], ``hand_depth_m`` (T, 2) the depth of the wrist the hand's size implies, NaN where
    unknown) under the arm priors."""
    T = sh.shape[0]
    fwd = torso.Z[:, None, None, :]  # (T, 1, 1, 3) against (T, 2, G, 3)

    def elbow_prior(children: FloatArray) -> FloatArray:
        forward = np.sum((children - sh[:, :, None]) * fwd, axis=-1) / upper
        return hinge(-forward / BEHIND_SIGMA) + ((forward - UPPER_FORWARD) / FORWARD_SIGMA) ** 2

    sigma_seg = np.hypot(LENGTH_SIGMA, noise_m[:, None] / np.array([upper, fore]))  # (T, 2)
    elbows, el_cost = segment_candidates(sh, el_ray, upper, sigma_seg[:, :1] * upper, elbow_prior)
    fwd4 = torso.Z[:, None, None, None, :]
    left4 = torso.X[:, None, None, None, :]
    up4_axis = torso.Y[:, None, None, None, :]
    origin = torso.origin[:, None, None, None]
    sh4 = sh[:, :, None, None]
    el4 = elbows[:, :, :, None]
    up4 = direction(elbows - sh[:, :, None])[:, :, :, None]
    hand_z = hand_depth_m[:, :, None, None]

    def wrist_prior(children: FloatArray) -> FloatArray:
        fa = children - el4  # (T, 2, 2, G, 3)
        forward = np.sum(fa * fwd4, axis=-1) / fore
        cost = ((forward - FOREARM_FORWARD) / FORWARD_SIGMA) ** 2
        reach = np.sum((children - sh4) * fwd4, axis=-1) / (upper + fore)
        cost += hinge(-reach / BEHIND_SIGMA)
        fn = direction(fa)
        cos = np.sum(fn * up4, axis=-1)
        bent = fn - cos[..., None] * up4  # the forearm's part across the upper arm
        cost += hinge(-np.sum(bent * fwd4, axis=-1) / BEHIND_SIGMA)
        flexion = np.arccos(np.clip(cos, -1.0, 1.0))
        cost += hinge((flexion - ELBOW_MAX_FLEXION_RAD) / FLEXION_SIGMA_RAD)
        # The hand's apparent size: an average hand that large lies at hand_z.
        size = ((children[..., 2] - hand_z) / (HAND_DEPTH_SIGMA * hand_z)) ** 2
        cost += np.where(np.isfinite(size), size, 0.0)
        # Hands stay outside the body: in front of the chest and the face.
        rel = children - origin
        local = np.stack(
            [np.sum(rel * left4, -1), np.sum(rel * up4_axis, -1), np.sum(rel * fwd4, -1)], -1
        )
        return cost + inside_body_cost(local, torso.width, torso.length)

    wrists, wr_cost = segment_candidates(
        elbows,
        np.repeat(wr_ray[:, :, None], 2, axis=2),
        fore,
        np.repeat(sigma_seg[:, 1:] * fore, 2, axis=1)[:, :, None],
        wrist_prior,
    )  # (T, 2, 2 elbow, 2 wrist, 3)
    elbows_s = np.repeat(elbows, 2, axis=2)
    wrists_s = wrists.reshape(T, 2, 4, 3)
    cost = np.repeat(el_cost, 2, axis=2) + np.where(wr_ok[..., None], wr_cost.reshape(T, 2, 4), 0.0)
    cost = np.where(el_ok[..., None] & np.isfinite(cost), cost, 0.0)
    # Wrist candidates only count where the wrist is seen; otherwise the elbow alone.
    pts = np.stack(
        [
            elbows_s - sh[:, :, None],
            np.where(wr_ok[..., None, None], wrists_s, np.nan) - sh[:, :, None],
        ],
        axis=3,
    )  # (T, 2, 4, 2, 3)
    pts = np.where(el_ok[..., None, None, None], pts, np.nan)
    return ArmCandidates(elbows_s, wrists_s, cost, pts)


def inside_body_cost(local: FloatArray, width: float, torso_length: float) -> FloatArray:
    """(...) cost of wrist points (..., 3) [m] in torso axes (shoulder-midpoint origin, X
    left, Y up, Z forward) lying inside the chest or the head: in front of the body's
    surface costs nothing, each BODY_SURFACE_SIGMA_M behind it one unit."""
    x, y, zf = local[..., 0], local[..., 1], local[..., 2]
    chest = (np.abs(x) < CHEST_HALF_WIDTH * width) & (y < 0.0) & (y > -torso_length)
    head = (np.abs(x) < HEAD_HALF_WIDTH_M) & (y >= 0.0) & (y < HEAD_HEIGHT_M)
    inside = (chest | head) & (zf > -BODY_BACK_M)
    return np.where(inside, hinge((BODY_FRONT_M - zf) / BODY_SURFACE_SIGMA_M), 0.0)


def relaxed_arm_torso(upper: float, fore: float) -> FloatArray:
    """(2, 3) elbow and wrist of a relaxed arm relative to its shoulder, torso axes (X left,
    Y up, Z forward) [m]: hanging, the elbow flexed 10° forward."""
    flex = np.radians(10.0)
    elbow = np.array([0.0, -upper, 0.0])
    wrist = elbow + fore * np.array([0.0, -np.cos(flex), np.sin(flex)])
    return np.stack([elbow, wrist])
