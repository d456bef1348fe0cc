"""Unified reconstruction throughput and scaling (a measurement, not a test).

Times ``reconstruction=unified`` (model initialisation + both optimisation stages) on
the ``person`` demo sequence with realistic perception, stretched in time
(``frames_scale``) to about 100, 300 and 1,000 frames, and reports frames/s and the time
per frame relative to the shortest run (1.00 = linear). Each length gets ``--warmup``
untimed passes and ``--repeats`` timed ones; the figure is the median::

    python benchmarks/reconstruction.py
    python benchmarks/reconstruction.py --frames 100,300,1000 --repeats 3 --out x.json

``--accuracy`` instead reconstructs the 16 demo sequences (realistic perception) once and
prints the Table I figures, averaged over sequences, with the throughput: the check that a
speed change keeps the accuracy::

    python benchmarks/reconstruction.py --accuracy --out accuracy.json
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from retarget_framework.metrics_reconstruction import reconstruction_metrics, truth_metrics
from retarget_plugins.human.rig.model import RigHumanModel
from retarget_plugins.observers.demo import DemoObserver
from retarget_plugins.reconstruction.unified.reconstructor import Unified
from retarget_plugins.repair.roundtrip import RoundTrip

SEQUENCE = "person"
BASE_FRAMES = 106  # the sequence's length at 30 frames/s


def measure(frames: int, warmup: int, repeats: int) -> dict[str, float]:
    """Seconds of ``unified`` and of the ``roundtrip`` repair on ``person`` stretched to
    about ``frames`` frames (medians over ``repeats``).

    Measured (2-core machine, 2026-12-14; the figures ``plugins/reconstruction/unified/``
    refers to, each an A/B of the two versions when the choice was made):

    - the landmark terms and the rig's forward as torch operations, before their compiled
      kernels: about 10 ms of per-operation overhead per evaluation of the objective,
      whatever the length;
    - ``retarget_framework.lbfgs`` on numpy instead of ``torch.optim.LBFGS`` with torch's
      autograd: the autograd and per-tensor overhead was about half of the
      reconstruction's time (``asl_house``: 0.49–0.56 → 0.23 s, the same result);
    - one L-BFGS over every frame (``window_frames`` above the length) instead of
      windows: final stage-2 objective per frame 90.0 at 992 frames, 94.5 at 9,907;
    - ``regenerate`` (the repair's forward through the rig) on 10,000 frames: 0.14 s on
      one torch thread, 1.1–1.5 s on two (~8x; it had made the repair 4.6x super-linear
      in ``benchmarks/run.py``'s scaling run).
    """
    scale = (frames - 1) / (BASE_FRAMES - 1)
    obs = DemoObserver(sequence=SEQUENCE, frames_scale=scale).observe(SEQUENCE)
    seconds, repair_seconds = [], []
    for i in range(warmup + repeats):
        start = time.perf_counter()
        motion = Unified(RigHumanModel()).reconstruct(obs)
        mid = time.perf_counter()
        RoundTrip(RigHumanModel()).repair(motion)
        end = time.perf_counter()
        if i >= warmup:
            seconds.append(mid - start)
            repair_seconds.append(end - mid)
    s = float(np.median(seconds))
    return {
        "frames": obs.frames,
        "reconstruct_s": s,
        "reconstruct_fps": obs.frames / s,
        "repair_s": float(np.median(repair_seconds)),
    }


ACCURACY_KEYS = (
    "reconstruction.hand_2d_px_mean",
    "reconstruction.hand_2d_px_p95",
    "truth.fingertip_mm_mean",
    "truth.wrist_mm_mean",
    "reconstruction.accel_mm_p95",
)


def accuracy() -> dict[str, Any]:
    """Table I figures of ``reconstruction=unified`` on every demo sequence (realistic)."""
    per_sequence: dict[str, dict[str, float]] = {}
    seconds, frames = 0.0, 0
    for name in DemoObserver(sequence="all").sequences():
        obs = DemoObserver(sequence=name, perception="realistic").observe(name)
        start = time.perf_counter()
        motion = Unified(RigHumanModel()).reconstruct(obs)
        seconds += time.perf_counter() - start
        frames += obs.frames
        m, _ = reconstruction_metrics(motion, obs)
        t, _ = truth_metrics(motion, obs.truth)
        per_sequence[name] = {k: float({**m, **t}[k]) for k in ACCURACY_KEYS}
    mean = {k: float(np.mean([r[k] for r in per_sequence.values()])) for k in ACCURACY_KEYS}
    return {"mean": mean, "frames": frames, "seconds": seconds, "sequences": per_sequence}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", default="100,300,1000", help="comma-separated lengths")
    parser.add_argument("--warmup", type=int, default=1)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", type=Path, default=None, help="write the results as JSON")
    parser.add_argument(
        "--accuracy", action="store_true", help="Table I figures on the 16 demo sequences"
    )
    args = parser.parse_args()
    if args.accuracy:
        result = accuracy()
        print(
            f"unified reconstruction, 16 demo sequences, {result['frames']} frames, "
            f"{result['frames'] / result['seconds']:.1f} frames/s; mean over sequences:"
        )
        for key, value in result["mean"].items():
            print(f"  {key}: {value:.3f}")
        if args.out is not None:
            args.out.write_text(json.dumps(result, indent=2))
        return
    rows = [measure(int(n), args.warmup, args.repeats) for n in args.frames.split(",")]
    per_frame0 = rows[0]["reconstruct_s"] / rows[0]["frames"]
    print(f"unified reconstruction, {SEQUENCE!r}, realistic perception, {os.cpu_count()} cores")
    print("| frames | reconstruct s | frames/s | time/frame vs shortest | repair s |")
    print("|---:|---:|---:|---:|---:|")
    for r in rows:
        r["per_frame_ratio"] = r["reconstruct_s"] / r["frames"] / per_frame0
        print(
            f"| {r['frames']} | {r['reconstruct_s']:.2f} | {r['reconstruct_fps']:.1f} "
            f"| {r['per_frame_ratio']:.2f} | {r['repair_s']:.3f} |"
        )
    if args.out is not None:
        args.out.write_text(json.dumps({"sequence": SEQUENCE, "runs": rows}, indent=2))


if __name__ == "__main__":
    main()
