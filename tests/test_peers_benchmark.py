"""The peer benchmark's GMR-style baseline (``benchmarks/peers.py``) is a working IK: on
targets made by the robot's own forward kinematics it recovers the elbow and wrist
positions and the palm orientation, so the benchmark compares against a fair peer."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("mink")
pytest.importorskip("daqp")

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"
# GMR's stop rule (stop once a step lowers the error norm by <= 1e-3) leaves the moving
# target a few mm behind; held still, the target is reached.
TRACKING_TOLERANCE_M = 1e-2  # [m] during the reach
POSITION_TOLERANCE_M = 2e-3  # [m] after the hold
PALM_TOLERANCE_DEG = 1.0
REACH_FRAMES = 40  # from the reference pose to the goal
HOLD_FRAMES = 20  # then at the goal


@pytest.fixture(scope="module")
def peers():
    sys.path.insert(0, str(BENCHMARKS))  # peers.py imports its sibling machine.py
    try:
        spec = importlib.util.spec_from_file_location("peers_benchmark", BENCHMARKS / "peers.py")
        assert spec is not None and spec.loader is not None
        module = importlib.util.module_from_spec(spec)
        sys.modules[spec.name] = module  # dataclasses look their module up there
        spec.loader.exec_module(module)
    finally:
        sys.path.remove(str(BENCHMARKS))
    return module


def test_gmr_style_ik_recovers_forward_kinematics_targets(peers, haier, rng):
    lo, hi = haier.arm_lower, haier.arm_upper
    goal = lo + (hi - lo) * rng.uniform(0.3, 0.7, size=haier.arm_dof)
    start = haier.reference_commands[: haier.arm_dof]
    ramp = np.r_[np.linspace(0.0, 1.0, REACH_FRAMES), np.ones(HOLD_FRAMES)]
    path = start + ramp[:, None] * (goal - start)  # (T, A) [rad]
    truth = haier.features_batch(path)
    targets = peers.FrameTargets(truth.elbow, truth.wrist, truth.palm_rotation)

    ik = peers.GmrStyleIK(haier)
    q = ik.solve(targets)

    achieved = haier.features_batch(q)
    for role in ("elbow", "wrist"):
        error = np.linalg.norm(getattr(achieved, role) - getattr(truth, role), axis=-1)
        assert error.max() < TRACKING_TOLERANCE_M, (role, error.max())
        assert error[-1].max() < POSITION_TOLERANCE_M, (role, error[-1])
    relative = np.einsum("hji,hjk->hik", achieved.palm_rotation[-1], truth.palm_rotation[-1])
    cos = np.clip((np.trace(relative, axis1=-2, axis2=-1) - 1) / 2, -1.0, 1.0)
    assert np.degrees(np.arccos(cos)).max() < PALM_TOLERANCE_DEG
    assert np.all((q >= lo - 1e-6) & (q <= hi + 1e-6))
