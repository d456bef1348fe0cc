"""The rig's shape: dimensions measured from landmarks, and the nearest-valid-frame index."""

from __future__ import annotations

import numpy as np
from rig_cases import observed, random_params

from retarget_plugins.human.rig.model import RigHumanModel
from retarget_plugins.human.rig.shape import RigShape, nearest_true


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
