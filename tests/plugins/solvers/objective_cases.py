"""Shared objective test cases: random frame targets, and the configurations away from
the objective's singular points where finite differences are accurate.

Imported by the solver test modules (pytest puts this directory on ``sys.path``).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from retarget_framework.objective import FrameObjective
from retarget_framework.objective_terms import FrameTargets
from retarget_framework.types import N_HANDS, RIGHT

MIN_SIN_FOR_FD = 0.05  # keep flexion/bend and the palm log away from their singular points


def random_frame_targets(rng: np.random.Generator) -> FrameTargets:
    """One frame's targets, both arms active, every term present and weighted."""

    def unit(n: int) -> np.ndarray:
        v = rng.normal(size=(n, 3))
        return v / np.linalg.norm(v, axis=-1, keepdims=True)

    return FrameTargets(
        active=np.ones(N_HANDS, dtype=bool),
        palm_rotation=Rotation.random(N_HANDS, random_state=int(rng.integers(1 << 31))).as_matrix(),
        palm_weight=rng.uniform(0.5, 1.0, N_HANDS),
        upper_arm=unit(N_HANDS),
        forearm=unit(N_HANDS),
        flexion=rng.uniform(0.2, 2.0, N_HANDS),
        bend_dir=unit(N_HANDS),
        bend_weight=rng.uniform(0.5, 1.0, N_HANDS),
        elbow_position=rng.normal(scale=0.3, size=(N_HANDS, 3)),
        wrist_position=rng.normal(scale=0.3, size=(N_HANDS, 3)),
        relation=np.array([rng.uniform(0.2, 1.5), rng.uniform(-1.0, 1.0)]),
        bilateral_weight=1.0,
    )


def well_conditioned(objective: FrameObjective, q: np.ndarray, ft: FrameTargets) -> bool:
    """Away from the arm-straight, palm-log-at-π and crossed-wrists (|Δy| = 0) points."""
    robot = objective.robot
    feats = robot.features(robot.configuration_from_arms(q))
    for side in range(N_HANDS):
        u = feats.elbow[side] - feats.shoulder[side]
        f = feats.wrist[side] - feats.elbow[side]
        s = np.linalg.norm(np.cross(u, f)) / (np.linalg.norm(u) * np.linalg.norm(f))
        rel = ft.palm_rotation[side].T @ feats.palm_rotation[side]
        if s < MIN_SIN_FOR_FD or (np.trace(rel) - 1.0) / 2.0 < -1.0 + MIN_SIN_FOR_FD:
            return False
    return abs(feats.wrist[RIGHT, 1] - feats.wrist[0, 1]) > 1e-3
