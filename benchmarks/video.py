"""The video observer's perception choices, measured on the shared clips (a measurement,
not a test).

Each figure backs a design choice of ``plugins/observers/video/``; the code says why, the
numbers are here. Last run 2026-12-24 on the 2-core VM at a load average of ~8 (timings
slower than an idle machine's), ``benchmarks/results/video.json``:

- ``imports``: a fresh interpreter imports OpenCV in 0.21 s, then MediaPipe in another
  0.89 s (previously quoted: ~0.8 s). So the observer checks a file
  with OpenCV alone (``mediapipe._import_cv2``), and a bad file is refused without paying
  for MediaPipe.
- ``probe``: ``probe_video`` demuxes and decodes every frame of a clip before a run writes
  anything: 2.6 ms per frame on ``hand_open_close.mp4`` (1280×720, 621 frames;
  previously quoted: ~2 ms), little next to MediaPipe's pass.
- ``thresholds``: frames of ``asl_house.mp4`` (73) in which the observer sees both hands
  at ``hand_min_detection_confidence`` 0.1 (the default): 25; at 0.5: 21 (previously
  quoted: 15). The geometric assignment drops a detection far from a wrist, so
  the low threshold costs nothing there.
- ``holistic``: frames of ``hand_open_close.mp4`` (621, a hand close-up without a torso)
  in which MediaPipe Holistic finds a hand: 110; MediaPipe Hands on the whole frame: all
  621. Holistic looks for hands only where it sees a body, so the observer runs Hands.
- ``false_first``: frames of ``hand_open_close.mp4`` (no body, so the tracker's label picks
  the side) in which ``assign_hands`` keeps MediaPipe's second detection over its most
  confident one: 20; in 14 of them the first is a false, tiny "hand" (median palm 11 px)
  at the image's bottom edge (below 92 % of its height), in the other 6 a second
  detection of the real hand (previously quoted: 10 tiny ones). Of
  two detections claiming one side, the rule keeps the one continuing that side's last
  hand, not the most confident.

Run (``--only`` picks some of the figures; ``holistic`` is the slow one)::

    python benchmarks/video.py --out benchmarks/results/video.json
    python benchmarks/video.py --only imports,probe
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from machine import machine_info

from retarget_framework.native_output import filtered_stderr
from retarget_plugins.observers.video.geometry import assign_hands, palm_size
from retarget_plugins.observers.video.mediapipe import mediapipe_chatter, probe_video
from retarget_plugins.observers.video.observer import VideoObserver

VIDEOS = Path("/work/shared/data/videos")
SIGNING = VIDEOS / "asl_house.mp4"
CLOSE_UP = VIDEOS / "hand_open_close.mp4"
THRESHOLDS = (0.1, 0.5)  # hand_min_detection_confidence: the default and MediaPipe's own
NO_GATE_PX = np.inf  # frames without a body are assigned by label, not by distance
TINY_PALM_FRACTION = 0.5  # a dropped first detection this much smaller than the kept one


def import_seconds(statement: str, before: str = "") -> float:
    """Seconds a fresh interpreter spends on ``statement`` (after ``before``, untimed)."""
    code = (
        f"import time\n{before}\nt = time.perf_counter()\n{statement}\n"
        "print(time.perf_counter() - t)"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    done.check_returncode()
    return float(done.stdout.strip().splitlines()[-1])


def imports(repeats: int) -> dict[str, Any]:
    cv2 = [import_seconds("import cv2") for _ in range(repeats)]
    mp = [import_seconds("import mediapipe", before="import cv2") for _ in range(repeats)]
    return {"cv2_median_s": statistics.median(cv2), "mediapipe_median_s": statistics.median(mp)}


def probe(repeats: int) -> dict[str, Any]:
    seconds, frames = [], 0
    for _ in range(repeats):
        start = time.perf_counter()
        width, height, _, frames = probe_video(CLOSE_UP, None)
        seconds.append(time.perf_counter() - start)
    median = statistics.median(seconds)
    return {
        "video": CLOSE_UP.name,
        "size": [width, height],
        "frames": frames,
        "median_s": median,
        "per_frame_ms": 1000 * median / frames,
    }


def thresholds(_: int) -> dict[str, Any]:
    """Frames with both hands seen, per detection threshold (MediaPipe run afresh)."""
    out: dict[str, Any] = {"video": SIGNING.name}
    with tempfile.TemporaryDirectory() as cache:
        for threshold in THRESHOLDS:
            observer = VideoObserver(
                path=str(SIGNING), hand_min_detection_confidence=threshold, cache_dir=cache
            )
            obs = observer.observe(SIGNING.stem)
            seen = np.asarray(obs.hand_local_conf) > 0
            out[f"both_hands_frames_at_{threshold:g}"] = int(seen.all(axis=1).sum())
            out["frames"] = obs.frames
    return out


def holistic(_: int) -> dict[str, Any]:
    """Frames of the close-up in which Holistic, and Hands (the observer's perception, from
    its cache when present), find a hand."""
    import cv2
    import mediapipe as mp

    hands = VideoObserver(path=str(CLOSE_UP), require_body=False).perceive()
    found = 0
    cap = cv2.VideoCapture(str(CLOSE_UP))
    try:
        with filtered_stderr(mediapipe_chatter), mp.solutions.holistic.Holistic() as model:
            for _ in range(hands.frames):
                ok, bgr = cap.read()
                if not ok:
                    break
                result = model.process(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
                found += (result.left_hand_landmarks or result.right_hand_landmarks) is not None
    finally:
        cap.release()
    return {
        "video": CLOSE_UP.name,
        "frames": hands.frames,
        "holistic_hand_frames": found,
        "hands_hand_frames": int(hands.hand_found.any(axis=1).sum()),
    }


def false_first(_: int) -> dict[str, Any]:
    """Frames of the close-up whose first (most confident) detection is dropped for the
    second, which continues the hand, and the dropped detections' palm size and place."""
    p = VideoObserver(path=str(CLOSE_UP), require_body=False).perceive()
    hand_px = p.hand_norm[..., :2] * np.array([p.width, p.height], dtype=np.float64)
    label_side = np.where(p.hand_label == 0, 1, 0)  # a plain (not mirrored) camera view
    no_body = np.zeros(p.frames, dtype=bool)
    side = assign_hands(
        hand_px[:, :, 0],
        p.hand_found,
        label_side,
        np.full((p.frames, 2, 2), np.nan),
        no_body,
        np.full(p.frames, NO_GATE_PX),
    )
    second = (side[:, 0] < 0) & (side[:, 1] >= 0) & p.hand_found[:, 0]
    dropped_palm = palm_size(hand_px[second, 0])
    tiny = dropped_palm < TINY_PALM_FRACTION * palm_size(hand_px[second, 1])
    dropped_y = hand_px[second, 0, 0, 1][tiny] / p.height
    return {
        "video": CLOSE_UP.name,
        "frames": p.frames,
        "second_kept_frames": int(second.sum()),
        "tiny_first_frames": int(tiny.sum()),
        "tiny_palm_px_median": float(np.median(dropped_palm[tiny])) if tiny.any() else None,
        "tiny_wrist_y_over_height_min": float(dropped_y.min()) if tiny.any() else None,
    }


FIGURES: dict[str, Callable[[int], dict[str, Any]]] = {
    "imports": imports,
    "probe": probe,
    "thresholds": thresholds,
    "holistic": holistic,
    "false_first": false_first,
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--only", default=",".join(FIGURES), help="comma-separated figures")
    parser.add_argument("--repeats", type=int, default=3, help="for the timings")
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    names = [n for n in args.only.split(",") if n]
    unknown = sorted(set(names) - set(FIGURES))
    if unknown:
        parser.error(f"unknown figure(s) {unknown}; valid: {', '.join(FIGURES)}")
    results = {}
    for name in names:
        results[name] = FIGURES[name](args.repeats)
        print(f"{name}: {json.dumps(results[name])}", flush=True)
    if args.out:
        payload = {"results": results, "machine": machine_info()}
        args.out.write_text(json.dumps(payload, indent=2) + "\n")


if __name__ == "__main__":
    main()
