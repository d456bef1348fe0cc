"""The plots sink: three PNGs beside the report, embedded by it, redrawn on every run."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from visual_cases import context, demo_result

from retarget_framework.errors import ConfigError
from retarget_plugins.sinks.files import REPORT_MD, ReportSink
from retarget_plugins.sinks.plots import PLOT_FILES, PlotsSink, state_runs

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _image(path):
    import cv2

    image = cv2.imread(str(path))
    assert image is not None, path
    return image


def test_runs_of_equal_states() -> None:
    assert state_runs(["a", "a", "b", "a", "a", "a"]) == [(0, 2, "a"), (2, 1, "b"), (3, 3, "a")]
    assert state_runs([]) == []


def test_three_plots_written_and_embedded_in_the_report(haier, tmp_path) -> None:
    result = demo_result(haier, states_raw=True)
    ctx = context(tmp_path)
    written = PlotsSink().write(result, ctx)
    assert [p.name for p in written] == list(PLOT_FILES)
    for path in written:
        assert path.read_bytes()[:8] == PNG_SIGNATURE
        image = _image(path)
        assert image.shape[0] > 100 and image.shape[1] > 400
        assert image.std() > 10  # drawn content, not a blank canvas
    assert not list(ctx.sequence_dir.glob(".*"))  # no temporary file left behind
    ReportSink().write(result, ctx)
    report = (ctx.sequence_dir / REPORT_MD).read_text()
    for name in PLOT_FILES:
        assert f"]({name})" in report
    assert report.index("## Plots") < report.index("## Warnings")


def test_plots_are_redrawn_from_each_run(haier, tmp_path) -> None:
    result = demo_result(haier)
    ctx = context(tmp_path)
    PlotsSink().write(result, ctx)
    first = {name: (ctx.sequence_dir / name).read_bytes() for name in PLOT_FILES}
    q = result.trajectory.q.copy()
    q[:, : haier.arm_dof] *= 0.5
    changed = dataclasses.replace(result, trajectory=dataclasses.replace(result.trajectory, q=q))
    PlotsSink().write(changed, ctx)
    commands = (ctx.sequence_dir / "joint_commands.png").read_bytes()
    assert commands != first["joint_commands.png"]


def test_hand_state_timeline_shows_raw_and_decoded_bands(haier, tmp_path) -> None:
    """Raw states differ from decoded ones every fifth frame: the raw band has more runs."""
    result = demo_result(haier, states_raw=True)
    assert result.hands.states_raw is not None and result.hands.states is not None
    raw, decoded = result.hands.states_raw[0], result.hands.states[0]
    assert len(state_runs(raw)) > len(state_runs(decoded)) == 2
    path = PlotsSink().plot_hand_states(result, tmp_path / "states.png")
    image = _image(path).astype(np.float64)
    colourful = np.ptp(image, axis=-1) > 40  # saturated band pixels
    assert colourful.mean() > 0.05


def test_report_without_plots_has_no_plot_section(haier, tmp_path) -> None:
    result = demo_result(haier)
    ctx = context(tmp_path)
    assert PlotsSink(enabled=False).write(result, ctx) == []
    ReportSink().write(result, ctx)
    assert "## Plots" not in (ctx.sequence_dir / REPORT_MD).read_text()


def test_bad_dpi_names_the_option() -> None:
    with pytest.raises(ConfigError, match=r"sinks\.plots\.dpi"):
        PlotsSink(dpi=5)
