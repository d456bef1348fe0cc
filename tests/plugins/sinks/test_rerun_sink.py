"""The rerun sink: the recording loads with the SDK and holds every entity for every frame."""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from visual_cases import context, demo_result

from retarget_framework.errors import ConfigError
from retarget_plugins.sinks.rerun import RECORDING_RRD, RerunSink

FK_TOL_M = 1e-6  # logged transforms are float32 in rerun: ~1e-7 m at 1 m [m]


def _read(path: Path) -> tuple[dict[str, set[int]], set[str], dict[str, list[Any]]]:
    """Per entity: the frame indices logged; the static entities; the record batches."""
    from rerun.chunk import RrdReader

    frames: dict[str, set[int]] = defaultdict(set)
    static: set[str] = set()
    batches: dict[str, list[Any]] = defaultdict(list)
    for chunk in RrdReader(path).stream():
        batch = chunk.to_record_batch()
        batches[chunk.entity_path].append(batch)
        if chunk.is_static:
            static.add(chunk.entity_path)
        elif "frame" in chunk.timeline_names:
            frames[chunk.entity_path].update(batch.column("frame").to_pylist())
    return frames, static, batches


@pytest.fixture(scope="module")
def recording(haier, tmp_path_factory):
    result = demo_result(haier)
    ctx = context(tmp_path_factory.mktemp("rerun"))
    written = RerunSink(enabled=True).write(result, ctx)
    return result, written, _read(written[0])


def test_recording_holds_every_entity_for_every_frame(recording) -> None:
    result, written, (frames, static, _) = recording
    assert [p.name for p in written] == [RECORDING_RRD]
    T = result.observations.frames
    every_frame = set(range(T))
    per_frame = [
        "/camera/image",
        "/camera/observed/demo/body",
        "/camera/observed/demo/hand_left",
        "/camera/observed/demo/hand_right",
        "/camera/reprojected/body",
        "/camera/reprojected/hand_left",
        "/camera/reprojected/hand_right",
        "/world/human/skeleton",
        "/world/human/hand_left",
        "/world/human/hand_right",
        "/world/targets/left/upper_arm",
        "/world/targets/right/forearm",
        "/world/targets/right/palm",
        "/plots/errors/forearm/left",
        "/plots/errors/palm/right",
        "/plots/residual",
    ]
    per_frame += [f"/plots/commands/{n}" for n in result.trajectory.names]
    per_frame += [f"/plots/commands_raw/{n}" for n in result.trajectory.names]
    for entity in per_frame:
        assert frames.get(entity) == every_frame, entity
    assert {"/camera", "/world", "/world/human"} <= static
    robot = [e for e in frames if e.startswith("/world/robot/")]
    # every visual shape of the Haier URDF (27), each static shape + a pose per frame
    assert len(robot) == 27
    assert all(frames[e] == every_frame and e in static for e in robot)


def test_observations_carry_their_confidence(recording) -> None:
    result, _, (_, _, batches) = recording
    batch = next(
        b for b in batches["/camera/observed/demo/hand_right"] if "frame" in b.schema.names
    )
    assert "confidence" in batch.schema.names
    row = batch.column("frame").to_pylist().index(3)
    logged = np.asarray(batch.column("confidence")[row].as_py())
    expected = result.observations.hand_2d_conf[3, 1]
    np.testing.assert_allclose(logged, expected[expected >= 0.05], rtol=1e-6)


def test_robot_poses_are_pinocchio_forward_kinematics(recording, haier) -> None:
    import pinocchio as pin

    result, _, (_, _, batches) = recording
    entity = "/world/robot/right_hand_link_0"
    batch = next(b for b in batches[entity] if "frame" in b.schema.names)
    order = batch.column("frame").to_pylist()
    translations = batch.column("Transform3D:translation").to_pylist()
    geom = pin.buildGeomFromUrdf(
        haier.model, str(haier.description.urdf_path), pin.GeometryType.VISUAL
    )
    gdata = pin.GeometryData(geom)
    g = geom.getGeometryId("right_hand_link_0")
    moved = 0.0
    for frame in (0, len(order) // 2, len(order) - 1):
        q = haier.configuration(result.trajectory.q[frame])
        pin.forwardKinematics(haier.model, haier.data, q)
        pin.updateGeometryPlacements(haier.model, haier.data, geom, gdata)
        logged = np.asarray(translations[order.index(frame)][0])
        np.testing.assert_allclose(logged, gdata.oMg[g].translation, atol=FK_TOL_M)
        moved = max(moved, float(np.linalg.norm(logged - translations[order.index(0)][0])))
    assert moved > 0.05  # the hand really moves in the fixture's arm motion [m]


def test_disabled_sink_writes_nothing(haier, tmp_path) -> None:
    ctx = context(tmp_path)
    assert RerunSink(enabled=False).write(demo_result(haier), ctx) == []
    assert not (ctx.sequence_dir / RECORDING_RRD).exists()


def test_bad_jpeg_quality_names_the_option() -> None:
    with pytest.raises(ConfigError, match=r"sinks\.rerun\.jpeg_quality"):
        RerunSink(jpeg_quality=0)
