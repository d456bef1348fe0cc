"""The arms' collision model (plugins/clearance/arm_geometry.py): built once per URDF and
cached, the cached model measuring what the built one measures."""

from __future__ import annotations

import numpy as np
import pytest

from retarget_plugins.clearance import arm_geometry as module
from retarget_plugins.clearance.arm_geometry import ArmGeometry

GJK_TOL_M = 1e-9  # two GJK runs of one pair from different warm starts [m]


def test_the_arms_collision_model_is_cached_and_a_damaged_cache_is_rebuilt(
    haier, tmp_path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Loading the meshes and building their hulls (0.37 s on the G1) is done once; the
    cached model measures the same distances; a damaged file is not read but rebuilt."""
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    q = haier.configuration(haier.reference_commands)
    built = ArmGeometry(haier)
    files = sorted((tmp_path / "retarget-framework" / "collision").glob("*.bin"))
    assert len(files) == 1 and files[0].with_suffix(".sha256").is_file()

    def no_reduction(*_: object) -> None:
        raise AssertionError("a cached model is read without reducing the URDF")

    with monkeypatch.context() as patch:
        patch.setattr(module, "arm_collision_urdf", no_reduction)
        cached = ArmGeometry(haier)
    assert cached.pairs == built.pairs
    np.testing.assert_array_equal(
        cached.distances(haier, q, np.inf), built.distances(haier, q, np.inf)
    )
    files[0].write_bytes(files[0].read_bytes()[:-7] + b"damaged")
    rebuilt = ArmGeometry(haier)
    # (built's GJK is warm-started by its earlier query: equal to GJK's tolerance.)
    np.testing.assert_allclose(
        rebuilt.distances(haier, q, np.inf), built.distances(haier, q, np.inf), atol=GJK_TOL_M
    )
    assert not files[0].read_bytes().endswith(b"damaged")  # rewritten
    assert ArmGeometry(haier).pairs == built.pairs  # and read again
