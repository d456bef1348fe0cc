"""Merging the observations of several perception sources by frame index (the paper's setup:
SAM 3D Body for frame-wise initialisation, SAM-Body4D for video-level body keypoints and
frame validity, Dyn-HaMR for hands).

Merge rules (``parts`` are in priority order, first = highest):

- **Frames.** Every part must have the same frame count. With ``align="truncate"`` the
  merge keeps the first ``min(T)`` frames of every part and says so in ``notes``.
- **Frame rate, image size.** Must agree (fps within :data:`FPS_RTOL`): merging by frame
  index is only meaningful for one video, and truncation cannot repair a different rate.
- **Validity.** A frame is valid when every part with *body* evidence (``body_2d`` or
  ``init_body_3d``) calls it valid: the frame-wise source must have an estimate to start
  from and the video-level tracker must agree the person is there. Hand-only parts (a
  hand tracker cannot tell an absent person from a lowered hand) do not vote; when no
  part has body evidence, validity is the OR of the parts.
- **Body 2D.** Parts with ``body_2d`` are combined per keypoint by confidence-weighted
  mean, with confidence = the largest of theirs. For the paper's squared reprojection term
  ``Σ_s c_s‖x − u_s‖²`` equals ``(Σ c_s)‖x − ū‖²`` plus a constant with ū the weighted
  mean, so one observation at ū stands in for both sources; large disagreements (a
  different person tracked) are reported in ``notes``.
- **Hands.** Per frame and hand, the hand fields come from the first part in *hand
  order* that saw that hand (confidence > 0): hand-only parts (no body evidence: a
  dedicated hand reconstructor such as Dyn-HaMR) first, then the others in priority
  order. A frame the hand tracker missed thus falls back to the body model's hand,
  counted in ``notes``.
- **Initialisation.** ``init_body_3d``, ``init_hand_3d`` and the intrinsics come from the
  first part with ``init_body_3d`` (the frame-wise source: its 3D is consistent with its
  camera); ``init_params`` is the union of the parts' dicts, the first part winning a
  name clash.
"""

from __future__ import annotations

import zlib
from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from retarget_framework.errors import ConfigError, InputError, choices
from retarget_framework.stages.observer import Observer
from retarget_framework.types import BoolArray, FloatArray, Observations

__all__ = ["ALIGN_MODES", "FPS_RTOL", "merge_observations"]

ALIGN_MODES = ("strict", "truncate")
FPS_RTOL = 1e-6  # relative frame-rate difference still treated as one rate
INTRINSICS_RTOL = 1e-3  # relative focal difference between parts worth a note
BODY_DISAGREEMENT_PX = 25.0  # median body-2D distance between parts worth a note [px]


def _describe(parts: Sequence[Observations]) -> str:
    return "; ".join(
        f"{'+'.join(p.sources) or p.sequence}: {p.frames} frames at {p.fps:g} fps, "
        f"{p.image_size[0]}x{p.image_size[1]} px"
        for p in parts
    )


def _name(part: Observations) -> str:
    return "+".join(part.sources) or part.sequence


def _cut(part: Observations, T: int) -> Observations:
    """The first ``T`` frames of ``part`` (every per-frame field; the ground truth covers
    the whole sequence and is dropped)."""
    return part if part.frames == T else part.frames_slice(0, T)


def _check_alignment(parts: Sequence[Observations], align: str) -> tuple[int, list[str]]:
    if align not in ALIGN_MODES:
        raise ConfigError(f"observer.align={align!r} is not valid; valid: {choices(ALIGN_MODES)}")
    notes: list[str] = []
    fps0 = parts[0].fps
    if any(abs(p.fps - fps0) > FPS_RTOL * fps0 for p in parts):
        raise InputError(
            "the observation sources disagree on the frame rate, so their frames cannot be "
            f"merged by index ({_describe(parts)}); set each source's fps to the video's "
            "rate (observer.sources.<name>.fps)"
        )
    sizes = {p.image_size for p in parts}
    if len(sizes) > 1:
        raise InputError(
            "the observation sources disagree on the image size, so they cannot come from "
            f"one video ({_describe(parts)}); fix the sources' image_size"
        )
    counts = [p.frames for p in parts]
    T = min(counts)
    if len(set(counts)) > 1:
        if align != "truncate":
            raise InputError(
                f"the observation sources have different frame counts ({_describe(parts)}); "
                "give sources of the same frames, or set observer.align=truncate to keep "
                f"the first {T} frames of each"
            )
        notes.append(
            f"observer.align=truncate: kept the first {T} frames of each source "
            f"({_describe(parts)})"
            + ("; the ground truth was dropped" if any(p.truth is not None for p in parts) else "")
        )
    return T, notes


def _present(value: FloatArray | None) -> FloatArray:
    assert value is not None  # callers filter on presence first
    return value


def _has_body(part: Observations) -> bool:
    return part.body_2d is not None or part.init_body_3d is not None


def _merge_body_2d(
    parts: Sequence[Observations], notes: list[str]
) -> tuple[FloatArray | None, FloatArray | None]:
    with_body = [p for p in parts if p.body_2d is not None and p.body_2d_conf is not None]
    if not with_body:
        return None, None
    if len(with_body) == 1:
        return with_body[0].body_2d, with_body[0].body_2d_conf
    points = np.stack([_present(p.body_2d) for p in with_body])  # (S, T, K, 2)
    conf = np.stack([_present(p.body_2d_conf) for p in with_body])  # (S, T, K)
    conf = np.where(np.all(np.isfinite(points), axis=-1), conf, 0.0)
    points = np.where(conf[..., None] > 0, points, 0.0)
    total = conf.sum(axis=0)  # (T, K)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = (conf[..., None] * points).sum(axis=0) / total[..., None]
    mean[total <= 0] = np.nan
    ref = with_body[0]
    for other, other_points, other_conf in zip(with_body[1:], points[1:], conf[1:], strict=True):
        both = (conf[0] > 0) & (other_conf > 0)
        if both.any():
            gap = float(np.median(np.linalg.norm(points[0][both] - other_points[both], axis=-1)))
            if gap > BODY_DISAGREEMENT_PX:
                notes.append(
                    f"body 2D of {_name(ref)} and {_name(other)} differ by {gap:.1f} px "
                    "(median over shared keypoints): they may track different people"
                )
    return mean, conf.max(axis=0)


def _pick_hands(
    parts: Sequence[Observations], T: int, notes: list[str]
) -> dict[str, np.ndarray | None]:
    """Per (frame, hand) fields from the first part in hand order that saw the hand."""
    order = [p for p in parts if not _has_body(p)] + [p for p in parts if _has_body(p)]
    out: dict[str, np.ndarray | None] = {}
    for field_2d, field_conf, seen_axis in (
        ("hand_2d", "hand_2d_conf", (2,)),
        ("hand_local_3d", "hand_local_conf", ()),
    ):
        providers = [
            p
            for p in order
            if getattr(p, field_2d) is not None and getattr(p, field_conf) is not None
        ]
        if not providers:
            out[field_2d] = out[field_conf] = None
            continue
        values = getattr(providers[0], field_2d).copy()
        conf = getattr(providers[0], field_conf).copy()
        chosen = np.zeros((T, 2), dtype=np.int64)
        for rank, p in enumerate(providers):
            p_conf = getattr(p, field_conf)
            seen = (p_conf > 0).any(axis=seen_axis) if seen_axis else p_conf > 0  # (T, 2)
            current = (conf > 0).any(axis=seen_axis) if seen_axis else conf > 0
            take = seen & ~current if rank > 0 else np.zeros_like(seen)
            values[take] = getattr(p, field_2d)[take]
            conf[take] = p_conf[take]
            chosen[take] = rank
        fallback = int((chosen > 0).sum())
        if fallback:
            notes.append(
                f"{field_2d}: {fallback} (frame, hand) slot(s) not seen by "
                f"{_name(providers[0])} were taken from a lower-priority source"
            )
        out[field_2d], out[field_conf] = values, conf
    return out


def merge_observations(
    parts: Sequence[Observations], *, align: str = "strict", sequence: str | None = None
) -> Observations:
    """Merge several sources' observations of one video into one :class:`Observations`.

    Args:
        parts: the sources, highest priority first (see the module docstring for the rules).
        align: ``"strict"`` (frame counts must match) or ``"truncate"`` (keep the common
            prefix, noted in ``notes``).
        sequence: the merged sequence's name; default the first part's.

    Raises:
        InputError: no parts, or the parts disagree on frame count (strict), fps or image
            size; the message lists every source's count, fps and size.
        ConfigError: ``align`` is not one of :data:`ALIGN_MODES`.
    """
    if not parts:
        raise InputError("merge_observations needs at least one source")
    T, notes = _check_alignment(parts, align)
    parts = [_cut(p, T) for p in parts]
    if len(parts) == 1:
        return replace(parts[0], notes=(*parts[0].notes, *notes))

    body_parts = [p for p in parts if _has_body(p)]
    valid: BoolArray
    if body_parts:
        valid = np.logical_and.reduce([p.valid for p in body_parts])
    else:
        valid = np.logical_or.reduce([p.valid for p in parts])

    init = next((p for p in parts if p.init_body_3d is not None), parts[0])
    for p in parts:
        if p is not init and not np.allclose(
            p.intrinsics[:2, :2], init.intrinsics[:2, :2], rtol=INTRINSICS_RTOL
        ):
            notes.append(
                f"focal length of {_name(p)} ({p.intrinsics[0, 0]:.1f} px) differs from "
                f"{_name(init)} ({init.intrinsics[0, 0]:.1f} px); using {_name(init)}'s"
            )
    init_params: dict[str, FloatArray] = {}
    for p in [init, *(q for q in parts if q is not init)]:
        for key, value in p.init_params.items():
            init_params.setdefault(key, value)

    body_2d, body_2d_conf = _merge_body_2d(parts, notes)
    hands = _pick_hands(parts, T, notes)
    return Observations(
        sequence=sequence or parts[0].sequence,
        fps=parts[0].fps,
        image_size=parts[0].image_size,
        intrinsics=init.intrinsics,
        valid=valid,
        sources=tuple(s for p in parts for s in p.sources),
        body_2d=body_2d,
        body_2d_conf=body_2d_conf,
        hand_2d=hands["hand_2d"],
        hand_2d_conf=hands["hand_2d_conf"],
        hand_local_3d=hands["hand_local_3d"],
        hand_local_conf=hands["hand_local_conf"],
        init_body_3d=init.init_body_3d,
        init_body_3d_conf=init.init_body_3d_conf,
        init_hand_3d=init.init_hand_3d,
        init_params=init_params,
        truth=next((p.truth for p in parts if p.truth is not None), None),
        video_path=next((p.video_path for p in parts if p.video_path is not None), None),
        notes=tuple(
            [f"{_name(p)}: {n}" for p in parts for n in p.notes] + notes  # provenance first
        ),
    )


NOISE_OPTION = "noise_px"  # the option every observer gets (plugins.manager.register_configs)


def perturb_keypoints(observations: Observations, noise_px: float, seed: int) -> Observations:
    """``observations`` with seeded Gaussian noise of ``noise_px`` [px] (per coordinate)
    on every seen 2D keypoint (body and hands); unseen ones stay unseen. The generator is
    seeded by ``seed`` and the sequence's name, so each sequence is perturbed the same
    way in every run and whatever else the run holds."""
    if noise_px == 0:
        return observations
    key = zlib.crc32(observations.sequence.encode("utf-8"))
    rng = np.random.default_rng([int(seed), key])
    changes: dict[str, FloatArray] = {}
    for name in ("body_2d", "hand_2d"):
        value = getattr(observations, name)
        if value is None:
            continue
        noisy = value + noise_px * rng.standard_normal(value.shape)
        changes[name] = np.where(np.isfinite(value), noisy, value)
    note = f"observer.noise_px={noise_px:g}: seeded Gaussian noise on every 2D keypoint"
    return replace(observations, **changes, notes=(*observations.notes, note))  # type: ignore[arg-type]


class NoisyObserver(Observer):
    """Any observer with :func:`perturb_keypoints` applied to what it observes: the
    ``observer.noise_px=`` option, so every input can be tested for robustness to
    keypoint noise (the command line wraps the configured observer when it is > 0)."""

    def __init__(self, inner: Observer, noise_px: float, seed: int) -> None:
        if isinstance(noise_px, bool) or not isinstance(noise_px, (int, float)):
            raise ConfigError(
                f"observer.noise_px must be a number of pixels >= 0, got {noise_px!r}"
            )
        if not (np.isfinite(noise_px) and noise_px >= 0):
            raise ConfigError(f"observer.noise_px must be a number of pixels >= 0, got {noise_px}")
        self.inner = inner
        self.noise_px = float(noise_px)
        self.seed = int(seed)

    def sequences(self) -> list[str]:
        return self.inner.sequences()

    def observe(self, sequence: str) -> Observations:
        return perturb_keypoints(self.inner.observe(sequence), self.noise_px, self.seed)

    def __repr__(self) -> str:
        return f"{self.inner!r} + noise_px={self.noise_px:g} (seed {self.seed})"
