"""``solver.*``: the settings every frame-wise solver shares, and their check."""

from __future__ import annotations

from dataclasses import dataclass, field

from retarget_framework.continuity import check_continuity
from retarget_framework.errors import ConfigError
from retarget_framework.objective_terms import ObjectiveWeights
from retarget_framework.ranges import anything, at_least, ranges
from retarget_framework.wrist_fade import FADE_FRAMES, check_fade_frames


@ranges(
    candidates=at_least(1, "starts per frame, at most library_size"),
    library_size=at_least(1, "joint-space samples"),
    max_iterations=at_least(1, "iterations per stage"),
    tolerance=at_least(0.0, "[cost]"),
    screen_tolerance=at_least(0.0, "[cost]"),
    branches=at_least(1, "branches per side"),
    branch_tolerance=at_least(0.0, "[cost]"),
    distal_starts=at_least(1, "palm-stage starts per branch"),
    seed=anything("any integer seed"),
    workers=at_least(0, "processes; 0 = automatic"),
    continuity_weight=at_least(0.0, "[cost / rad²]"),
    continuity_candidates=at_least(1, "configurations kept per frame"),
    continuity_tolerance=at_least(0.0, "relative residual"),
    wrist_fade_frames=at_least(0, "[frames]; 0 = off"),
)
@dataclass
class SolverConfig:
    """Settings every frame-wise solver shares (``solver.*`` on the command line).

    Attributes:
        weights: the λ of eq. (14).
        candidates: initialization candidates per frame: the reference, then the nearest
            entries of the start library.
        library_size: joint-space samples per robot in the start library.
        max_iterations: iteration budget per stage.
        tolerance: stop when the cost decreases by less than this [cost].
        screen_tolerance: the same for stage 1, which runs from every candidate only to
            find each arm's branch (stages 2-4 refine the kept branches, stage 4 with all
            joints and terms at ``tolerance``), so it need not converge as tightly [cost].
        bilateral: run stage 2 (the bilateral relation) on bilateral frames.
        branches: arm branches per side carried past stage 1: the best stage-1 fit of
            each arm, plus up to ``branches - 1`` distinct alternatives per side whose
            stage-1 cost is within ``branch_tolerance`` of it (see
            :func:`~retarget_framework.ik.schedule.branch_starts`).
        branch_tolerance: stage-1 cost gap within which an alternative branch is kept
            [cost]; 1e-3 ≈ a 1.8° direction residual.
        distal_starts: palm-stage starts per kept branch
            (:meth:`~retarget_framework.ik.starts.StartLibrary.distal_starts`):
            the nearest library wrist configuration and distinct alternatives.
        seed: seed of the start library (the same library for every frame).
        workers: processes solving frame chunks in parallel; 0 = automatic (one per
            available core, as long as every worker gets enough frames to pay for its
            start-up). Results do not depend on it.
        continuity: how each frame's configuration is chosen among its candidates:
            ``viterbi`` (the default: a dynamic programme over frames trades each
            candidate's residual against the joint-space step to its neighbours,
            :mod:`retarget_framework.continuity`) or ``none`` (the paper's per-frame
            lowest residual).
        continuity_weight: w of that trade [cost / rad²].
        continuity_candidates: distinct final configurations each frame keeps for it.
        continuity_tolerance: how much worse than its frame's best a candidate may fit
            and still be chosen, relative (plus 1e-4 cost, about a 0.6° direction
            residual). Where the frame's best fits its targets (residual ≈ 0) nothing
            worse is ever taken; where no configuration reaches them (an arm overhead
            beyond the robot's range, residual ~0.1) a continuous branch up to
            (1 + tolerance)× the best residual may be, because a 180° flip in one frame
            is not a motion an arm can make. The default's measurement is in
            ``conf/experiment/ablation_continuity.yaml``.
        wrist_fade_frames: unseen-hand frames next to a seen one over which the wrist
            joints turn toward (or back from) the seen frame's, after the continuity
            selection (:mod:`retarget_framework.wrist_fade`); 0 = the wrist switches in
            the first frame the hand is seen.
    """

    weights: ObjectiveWeights = field(default_factory=ObjectiveWeights)
    candidates: int = 6
    library_size: int = 2048
    max_iterations: int = 40
    tolerance: float = 1e-10
    screen_tolerance: float = 1e-6
    bilateral: bool = True
    branches: int = 2
    branch_tolerance: float = 1e-3
    distal_starts: int = 2
    seed: int = 0
    workers: int = 0
    continuity: str = "viterbi"
    continuity_weight: float = 0.1
    continuity_candidates: int = 4
    continuity_tolerance: float = 4.0
    wrist_fade_frames: int = FADE_FRAMES


def check_solver_config(config: SolverConfig) -> None:
    """Raise :class:`ConfigError` naming the first ``solver.*`` option out of range."""
    c = config
    for name, value, least in (
        ("max_iterations", c.max_iterations, 1),
        ("candidates", c.candidates, 1),
        ("library_size", c.library_size, 1),
        ("workers", c.workers, 0),
        ("branches", c.branches, 1),
        ("distal_starts", c.distal_starts, 1),
    ):
        if value < least:
            raise ConfigError(f"solver.{name} must be >= {least}, got {value}")
    if c.candidates > c.library_size:
        # The candidates are drawn from the start library (a numpy broadcast error in a
        # worker process before this check).
        raise ConfigError(
            f"solver.candidates={c.candidates} exceeds solver.library_size="
            f"{c.library_size}: the starts are drawn from the library; valid: candidates "
            "<= library_size"
        )
    for name, tol in (
        ("branch_tolerance", c.branch_tolerance),
        ("tolerance", c.tolerance),
        ("screen_tolerance", c.screen_tolerance),
    ):
        if not tol >= 0.0:
            raise ConfigError(f"solver.{name} must be >= 0, got {tol}")
    check_continuity(
        c.continuity, c.continuity_weight, c.continuity_candidates, c.continuity_tolerance
    )
    check_fade_frames(c.wrist_fade_frames)
