"""Configurations of the reconstructions implemented on torch (``unified`` and the
baselines ``video_level`` and ``late_fusion``), and their config-store entries.

They live apart from the implementations so that registering the plugins (which every
``retarget`` command does before it reads its input) imports no torch: a bad input is
refused in well under a second instead of after torch's import. The ``_target_`` strings
name the implementations, imported only when a run builds the stage.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from omegaconf import MISSING

from retarget_framework.plugins import ConfigEntry
from retarget_framework.ranges import at_least, greater, ranges

# Keys of HumanMotion.params the unified reconstruction stores (besides the model inputs).
CAM_INCREMENTS = "cam_increments"  # (T, 3) [m] per-frame camera-translation increments
HAND_CONFIDENCE = "hand_confidence"  # (T, 2) hand-tracker confidence per frame in [0, 1]
NON_MODEL_KEYS = (CAM_INCREMENTS, HAND_CONFIDENCE)


@ranges(
    body=at_least(0.0, "a term weight; 0 drops the term"),
    body_3d=at_least(0.0, "a term weight; 0 drops the term"),
    hand_2d=at_least(0.0, "a term weight; 0 drops the term"),
    hand_3d=at_least(0.0, "a term weight; 0 drops the term"),
    prior=at_least(0.0, "a term weight; 0 drops the term"),
    temporal=at_least(0.0, "a term weight; 0 drops the term"),
)
@dataclass
class UnifiedWeights:
    """The λ of eq. 4 (relative trust of each term; 0 switches a term off)."""

    body: float = 1.0
    body_3d: float = 1.0
    hand_2d: float = 1.0
    hand_3d: float = 1.0
    prior: float = 1.0
    # Lighter than the paper's balance (1.0 before the 3D body term): with the depth carried
    # by evidence, the smoothing's bias on fast signing costs more than its noise reduction
    # gains. Realistic demo, 16 sequences, 200 iterations per stage, truth upper arm /
    # forearm [deg]: 1.46/1.80 at 0.1, 1.46/1.87 at 0.2, 1.49/1.93 at 0.3, 1.55/2.07 at
    # 0.5, 1.78/2.39 at 1.0; 0.2 keeps more of the smoothing at no cost.
    temporal: float = 0.2


@ranges(
    body_px=greater(0.0, "an expected residual size (a divisor)"),
    body_3d_m=greater(0.0, "an expected residual size (a divisor)"),
    hand_px=greater(0.0, "an expected residual size (a divisor)"),
    local_3d=greater(0.0, "an expected residual size (a divisor)"),
    arm_rad=greater(0.0, "an expected residual size (a divisor)"),
    hand_block=greater(0.0, "an expected residual size (a divisor)"),
    cam_m=greater(0.0, "an expected residual size (a divisor)"),
    accel_arm_m=greater(0.0, "an expected residual size (a divisor)"),
    accel_hand_m=greater(0.0, "an expected residual size (a divisor)"),
    accel_cam_m=greater(0.0, "an expected residual size (a divisor)"),
    accel_arm_rad=greater(0.0, "an expected residual size (a divisor)"),
)
@dataclass
class UnifiedScales:
    """Expected residual sizes σ (what one "typical error" of each term is).

    Attributes:
        body_px: body 2D keypoint error [px] (video-level body trackers: a few px).
        body_3d_m: error of the frame-wise 3D body estimate's arm landmarks relative to
            its neck [m] (MediaPipe's world landmarks and SAM 3D Body: 1-3 cm).
        hand_px: hand 2D landmark error [px] (dedicated hand trackers are sharper).
        local_3d: palm-normalised local hand error [palm scales] (~0.1 ≈ 8 mm).
        arm_rad: prior spread of the arm parameters around the initialisation [rad].
        hand_block: prior spread of the hand-block entries around the initialisation
            (6D columns and sin/cos pairs, unit scale: ~0.5 ≈ 30°).
        cam_m: prior spread of the camera-translation increments [m] (a frame-wise
            monocular depth is off by centimetres).
        accel_arm_m: second difference of the arm landmarks [m/frame²].
        accel_hand_m: second difference of the hand landmarks [m/frame²].
        accel_cam_m: second difference of the camera translation [m/frame²].
        accel_arm_rad: second difference of the arm parameters (clavicle, shoulder,
            elbow, forearm twist and wrist angles) [rad/frame²]. The forearm twist and
            wrist angles move no arm landmark, so without it nothing but the loose
            hand-landmark term keeps the palm orientation from following the hand
            tracker's per-frame noise.
    """

    body_px: float = 6.0
    body_3d_m: float = 0.02
    hand_px: float = 3.0
    local_3d: float = 0.1
    arm_rad: float = 0.5
    hand_block: float = 0.5
    cam_m: float = 0.1
    accel_arm_m: float = 0.01
    accel_hand_m: float = 0.015
    accel_cam_m: float = 0.003
    accel_arm_rad: float = 0.02


@ranges(
    arm_iterations=at_least(0, "L-BFGS iterations"),
    hand_iterations=at_least(0, "L-BFGS iterations"),
    threads=at_least(0, "worker threads; 0 = one per core"),
    window_frames=at_least(2, "[frames]"),
    window_overlap=at_least(0, "[frames], below window_frames"),
    root_smoothing_frames=at_least(0.0, "sigma [frames]; 0 = none"),
)
@dataclass
class UnifiedConfig:
    """``reconstruction=unified``: joint body--hand optimisation (module docstring).

    Attributes:
        human: the human model (``${human}``: the run's ``human=`` choice).
        weights: λ of each term.
        scales: σ of each term.
        robust: robust loss ρ on the normalised squared residuals: cauchy, huber or l2.
        arm_iterations: L-BFGS iterations of stage 1 (arms and camera).
        hand_iterations: L-BFGS iterations of stage 2 (hands released).
        threads: torch intra-op threads while optimising.
        hand_init: what the hand blocks start from (and the model's hand dimensions are
            aggregated over): ``tracker`` (the hand tracker's wrist-local geometry at
            the frame-wise wrist, where seen) or ``framewise`` (the frame-wise hands).
        window_frames: a longer sequence is optimised in temporal windows of this many
            frames (:func:`windows`), so time and memory grow linearly with its length
            and every window converges as well as a short sequence does in the fixed
            budget; a sequence this short or shorter is one window.
        window_overlap: frames consecutive windows share; their solutions are blended
            there with linear weights, so the seams carry no jump.
        root_smoothing_frames: σ [frames] of the Gaussian that smooths the torso (the
            model's root rotation and translation) taken from the frame-wise body model
            before the optimisation, 0 = as given. The root is not optimised, and every
            arm and palm direction in the camera frame turns with it: the frame-wise fit's
            per-frame torso jitter otherwise reappears in every segment (on the realistic
            demo: arm directions 1.7°, palm 2.9° frame-to-frame jitter about their
            smoothed course, 0.2°/0.2° in the true motion).
    """

    _target_: str = "retarget_plugins.reconstruction.unified.reconstructor.Unified"
    human: Any = MISSING  # conf/<group>/<name>.yaml sets ${human}
    weights: UnifiedWeights = field(default_factory=UnifiedWeights)
    scales: UnifiedScales = field(default_factory=UnifiedScales)
    robust: str = "cauchy"
    arm_iterations: int = 200
    hand_iterations: int = 200
    threads: int = 1
    hand_init: str = "tracker"
    window_frames: int = 512
    window_overlap: int = 64
    root_smoothing_frames: float = 2.0


HAND_INITS = ("tracker", "framewise")


def body_only_weights() -> UnifiedWeights:
    # The paper's baseline as measured before unified gained its 3D body term: body 2D
    # and the original temporal weight (unified's lighter one relies on that term).
    return UnifiedWeights(hand_2d=0.0, hand_3d=0.0, body_3d=0.0, temporal=1.0)


@ranges(
    arm_iterations=at_least(0, "L-BFGS iterations"),
    threads=at_least(0, "worker threads; 0 = one per core"),
)
@dataclass
class VideoLevelConfig:
    """``reconstruction=video_level``: the human model on body 2D only (module docstring).

    Attributes:
        human: the human model (``${human}``).
        weights: λ of the terms (the hand terms are always off; the frame-wise 3D body
            term off by default: the video-level role sees body 2D only).
        scales: σ of the terms (see ``reconstruction=unified``).
        robust: robust loss on the body reprojection.
        arm_iterations: L-BFGS iterations on arms and camera.
        threads: torch intra-op threads.
    """

    _target_: str = "retarget_plugins.reconstruction.baselines.VideoLevel"
    human: Any = MISSING  # conf/<group>/<name>.yaml sets ${human}
    weights: UnifiedWeights = field(default_factory=body_only_weights)
    scales: UnifiedScales = field(default_factory=UnifiedScales)
    robust: str = "cauchy"
    arm_iterations: int = 30
    threads: int = 1


@dataclass
class LateFusionConfig:
    _target_: str = "retarget_plugins.reconstruction.baselines.LateFusion"


def config_entries() -> list[ConfigEntry]:
    return [
        ConfigEntry(
            "reconstruction",
            "unified",
            UnifiedConfig,
            "joint body-hand optimisation of one human-model state (the paper's eq. 4)",
        ),
        ConfigEntry(
            "reconstruction",
            "video_level",
            VideoLevelConfig,
            "human model fitted to video-level body 2D only, frame-wise hands (baseline)",
        ),
        ConfigEntry(
            "reconstruction",
            "late_fusion",
            LateFusionConfig,
            "frame-wise body with the hand tracker's local hands grafted at the wrists (baseline)",
        ),
    ]
