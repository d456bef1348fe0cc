"""Plots beside ``report.md``: error traces, command traces, the hand-state timeline.

Three PNG files per sequence, regenerated on every run and embedded by the report sink
(which runs after this one):

- ``forearm_palm_errors.png``: per-frame forearm-direction and palm-orientation errors
  [deg] of both arms against the reconstructed human (the engine's per-frame series
  behind ``retarget.forearm_deg_mean`` / ``retarget.palm_deg_mean``);
- ``joint_commands.png``: every command before (thin, dashed) and after conditioning
  (solid) — arms and hand channels per side [rad];
- ``hand_states.png``: per hand, the classifier's raw states, the decoded states and,
  with a synthetic source, the true states as colour bands over time.

Figures are drawn with matplotlib's Agg canvas directly (no pyplot: no global figure
state, no display backend) and written atomically.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from retarget_framework.errors import ConfigError
from retarget_framework.io import atomic_path, prepare_matplotlib
from retarget_framework.stages.sink import RunContext, SequenceResult, Sink
from retarget_framework.types import SIDES, FloatArray

ERRORS_PNG = "forearm_palm_errors.png"
COMMANDS_PNG = "joint_commands.png"
HAND_STATES_PNG = "hand_states.png"
PLOT_FILES = (ERRORS_PNG, COMMANDS_PNG, HAND_STATES_PNG)

ERROR_PANELS = (
    ("retarget.forearm_deg", "forearm direction"),
    ("retarget.palm_deg", "palm orientation"),
)
SIDE_COLORS = ("tab:orange", "tab:blue")  # left, right (as in the video and the recording)
STATE_CMAP = "tab20"
FIGURE_WIDTH_IN = 10.0


@dataclass(frozen=True)
class StateRow:
    label: str
    states: Sequence[str]


def _figure(height_in: float, rows: int, cols: int = 1, sharex: bool = True) -> tuple[Any, Any]:
    prepare_matplotlib()
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(FIGURE_WIDTH_IN, height_in))
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, cols, sharex=sharex, squeeze=False)
    return fig, axes


def _save(fig: Any, path: Path, dpi: int) -> Path:
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        fig.savefig(f, format="png", dpi=dpi)
    return path


def state_runs(states: Sequence[str]) -> list[tuple[int, int, str]]:
    """(start, length, state) of each run of equal consecutive states."""
    runs: list[tuple[int, int, str]] = []
    for t, state in enumerate(states):
        if runs and runs[-1][2] == state:
            start, length, _ = runs[-1]
            runs[-1] = (start, length + 1, state)
        else:
            runs.append((t, 1, state))
    return runs


class PlotsSink(Sink):
    """The report's PNG figures (module docstring).

    Attributes:
        enabled: draw the figures (the report embeds the ones that exist).
        dpi: resolution of the PNG files [dots per inch].
    """

    def __init__(self, enabled: bool = True, dpi: int = 80) -> None:
        if not isinstance(dpi, int) or not 20 <= dpi <= 600:
            raise ConfigError(f"sinks.plots.dpi must be an integer in [20, 600], got {dpi!r}")
        self.enabled = bool(enabled)
        self.dpi = dpi

    def write(self, result: SequenceResult, context: RunContext) -> list[Path]:
        if not self.enabled:
            return []
        directory = context.sequence_dir
        directory.mkdir(parents=True, exist_ok=True)
        return [
            self.plot_errors(result, directory / ERRORS_PNG),
            self.plot_commands(result, directory / COMMANDS_PNG),
            self.plot_hand_states(result, directory / HAND_STATES_PNG),
        ]

    def plot_errors(self, result: SequenceResult, path: Path) -> Path:
        fps = result.motion.fps
        fig, axes = _figure(4.2, len(ERROR_PANELS))
        for ax, (key, title) in zip(axes[:, 0], ERROR_PANELS, strict=True):
            values = result.series.get(key)
            ax.set_title(f"{title} error", fontsize=10)
            ax.set_ylabel("deg")
            ax.grid(alpha=0.3)
            if values is None:
                ax.text(0.5, 0.5, "not computed", ha="center", va="center", transform=ax.transAxes)
                continue
            err: FloatArray = np.asarray(values, dtype=np.float64)
            t_s = np.arange(err.shape[0]) / fps
            for h, side in enumerate(SIDES):
                scored = np.isfinite(err[:, h])
                label = (
                    f"{side} (mean {np.mean(err[scored, h]):.2f}°)"
                    if scored.any()
                    else f"{side} (not scored)"
                )
                ax.plot(t_s, err[:, h], color=SIDE_COLORS[h], lw=1.3, label=label)
            ax.legend(loc="upper right", fontsize=8)
        axes[-1, 0].set_xlabel("time [s]")
        fig.subplots_adjust(left=0.07, right=0.98, top=0.93, bottom=0.12, hspace=0.45)
        return _save(fig, path, self.dpi)

    def plot_commands(self, result: SequenceResult, path: Path) -> Path:
        robot = result.robot
        raw, final = result.trajectory_before_filter, result.trajectory
        groups = [(f"{side} arm", robot.arm_slice(h)) for h, side in enumerate(SIDES)]
        groups += [(f"{side} hand", robot.hand_slice(h)) for h, side in enumerate(SIDES)]
        fig, axes = _figure(7.5, len(groups))
        t_raw = raw.t - raw.t[0] if raw.frames else raw.t
        t_final = final.t - final.t[0] if final.frames else final.t
        for ax, (title, sl) in zip(axes[:, 0], groups, strict=True):
            # One plot call per block (the colour cycle restarts, so a joint keeps its
            # colour before and after): far fewer artists than one call per joint.
            ax.plot(t_raw, raw.q[:, sl], lw=0.8, ls="--", alpha=0.7)
            ax.set_prop_cycle(None)
            ax.plot(t_final, final.q[:, sl], lw=1.3, label=list(final.names[sl]))
            ax.set_title(f"{title}: before (dashed) and after (solid) conditioning", fontsize=9)
            ax.set_ylabel("rad")
            ax.grid(alpha=0.3)
            ax.legend(loc="center left", bbox_to_anchor=(1.0, 0.5), fontsize=6, frameon=False)
        axes[-1, 0].set_xlabel("time [s]")
        fig.subplots_adjust(left=0.07, right=0.76, top=0.95, bottom=0.07, hspace=0.55)
        return _save(fig, path, self.dpi)

    def plot_hand_states(self, result: SequenceResult, path: Path) -> Path:
        hands, obs = result.hands, result.observations
        truth = obs.truth.hand_states if obs.truth is not None else None
        per_side: list[list[StateRow]] = []
        for h in range(len(SIDES)):
            rows = []
            if hands.states_raw is not None:
                rows.append(StateRow("raw", hands.states_raw[h]))
            if hands.states is not None:
                rows.append(StateRow("decoded", hands.states[h]))
            if truth is not None:
                rows.append(StateRow("truth", truth[h]))
            per_side.append(rows)
        names = sorted({s for rows in per_side for row in rows for s in row.states})
        cmap = _colormap(STATE_CMAP)
        color = {name: cmap(i % 20) for i, name in enumerate(names)}
        fig, axes = _figure(3.6, len(SIDES))
        fps = result.motion.fps
        for h, ax in enumerate(axes[:, 0]):
            rows = per_side[h]
            ax.set_title(f"{SIDES[h]} hand state", fontsize=10)
            if not rows:
                ax.text(
                    0.5, 0.5, "no hand states", ha="center", va="center", transform=ax.transAxes
                )
                ax.set_yticks([])
                continue
            for r, row in enumerate(rows):
                runs = state_runs(row.states)
                ax.broken_barh(
                    [(start / fps, length / fps) for start, length, _ in runs],
                    (r - 0.4, 0.8),
                    facecolors=[color[state] for _, _, state in runs],
                )
            ax.set_yticks(range(len(rows)), [row.label for row in rows])
            ax.set_ylim(-0.6, len(rows) - 0.4)
        axes[-1, 0].set_xlabel("time [s]")
        axes[-1, 0].set_xlim(0.0, max(1, result.motion.frames) / fps)
        handles = [_patch(color[name], name) for name in names]
        if handles:
            fig.legend(handles=handles, loc="center right", fontsize=8, frameon=False)
        fig.subplots_adjust(left=0.09, right=0.84, top=0.9, bottom=0.16, hspace=0.7)
        return _save(fig, path, self.dpi)

    def __repr__(self) -> str:
        return f"PlotsSink(enabled={self.enabled}, dpi={self.dpi})"


def _colormap(name: str) -> Any:
    prepare_matplotlib()
    import matplotlib

    return matplotlib.colormaps[name]


def _patch(color: Any, label: str) -> Any:
    prepare_matplotlib()
    from matplotlib.patches import Patch

    return Patch(facecolor=color, label=label)
