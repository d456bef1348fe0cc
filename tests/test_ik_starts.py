"""The start library: the palm stage's starts."""

from __future__ import annotations

import numpy as np

from retarget_framework.ik.config import SolverConfig
from retarget_framework.ik.starts import DISTAL_DISTINCT_RAD, StartLibrary
from retarget_framework.objective import FrameObjective
from retarget_framework.objective_terms import frame_targets
from retarget_framework.robot_check import round_trip_targets

SEED = 20261214


def test_distal_starts_keep_the_arm_and_spread_the_wrist(haier):
    config = SolverConfig()
    objective = FrameObjective(haier, config.weights)
    library = StartLibrary(objective, config.library_size, config.seed)
    q_true, targets = round_trip_targets(haier, 4, SEED + 13)
    for t in range(targets.frames):
        ft = frame_targets(targets, t)
        q = q_true[t].copy()
        q[~objective.proximal] = haier.reference_commands[: haier.arm_dof][~objective.proximal]
        starts = library.distal_starts(q, ft, 3)
        assert 1 <= len(starts) <= 3
        np.testing.assert_array_equal(starts[0], library.best_distal(q, ft))
        for start in starts:
            np.testing.assert_array_equal(start[objective.proximal], q[objective.proximal])
        for side in range(2):
            cols = objective.side_mask[side] & ~objective.proximal
            for a in range(1, len(starts)):
                for b in range(a):
                    gap = np.max(np.abs(starts[a][cols] - starts[b][cols]))
                    # a side either moved to a distinct entry or kept the first's wrist
                    assert gap > DISTAL_DISTINCT_RAD or np.array_equal(
                        starts[a][cols], starts[0][cols]
                    )
