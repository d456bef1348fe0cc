"""Cost per frame of the cross-arm clearance stage, per robot (a measurement, not a test).

For every registered robot the same two workloads: seeded, smooth arm motions (sums of
slow sinusoids in each joint's range normalised to [0, 1]), so the robots move alike
whatever their joint ranges: ``apart`` (±10% of the range about the reference posture,
arms relaxed at the sides: the common case of a clip) and ``approach`` (±30% about the
middle of the range: the arms cross often on the G1, never on the S01's wider shoulders),
and ``crossed``, which both robots must repair alike: from the reference into a
configuration whose arms are 5–20 mm through each other and back, one second each, for
five seeded configurations (rejection-sampled in the arm ranges; the same depth band on
every robot, so a repaired frame costs what the robot's geometry makes it cost, not how
deep its random crossings happen to be). Measured, as medians over ``--repeats``:

- ``setup_s``: building the arms' collision geometry (meshes, hulls, pairs) with an empty
  model cache (a robot's first run on a machine), ``cached_setup_s``: reading it from the
  cache (every later run; once per process and robot);
- ``check_ms``: one frame's check against the margin (a collision query with the margin
  as security margin, and the exact closest distance where it is nearer: what every
  frame of every conditioning round costs), and ``exact_ms``: every pair's distance;
- per workload, ``stage_ms``: the whole stage per frame, ``adjusted``: frames it moved,
  and ``repair_ms``: the stage's time beyond the check per adjusted frame.

    python benchmarks/clearance.py --out benchmarks/results/clearance.json

Issue 19 bounds the G1's per-frame cost at 2x the Haier S01's.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time
from pathlib import Path

from retarget_framework.threads import no_blas_thread_pool

no_blas_thread_pool()

import numpy as np  # noqa: E402
from machine import machine_info  # noqa: E402  (benchmarks/, the script's folder)

WORKLOADS = ("apart", "approach", "crossed")
CROSSED_DEPTH_M = (0.005, 0.020)  # how far through each other the crossed targets are [m]
CROSSED_TARGETS = 5
CROSSED_SAMPLES = 200_000  # rejection-sampling budget per target


def crossed_motion(kin, geo, frames: int, seed: int) -> np.ndarray:
    """(T, C) commands: reference → crossed configuration → reference, repeated for
    :data:`CROSSED_TARGETS` seeded targets and tiled to ``frames``."""
    from retarget_plugins.clearance.bilateral import frame_configurations

    rng = np.random.default_rng(seed)
    A = kin.arm_dof
    shallow, deep = CROSSED_DEPTH_M
    targets: list[np.ndarray] = []
    for _ in range(CROSSED_SAMPLES):
        q = kin.reference_commands.copy()
        q[:A] = rng.uniform(kin.arm_lower, kin.arm_upper)
        d = geo.distances(kin, frame_configurations(kin, q[None])[0], np.inf).min()
        if -deep < d < -shallow:
            targets.append(q)
            if len(targets) == CROSSED_TARGETS:
                break
    if not targets:
        raise RuntimeError(f"no crossed configuration found in {CROSSED_SAMPLES} samples")
    s = (1.0 - np.cos(np.linspace(0.0, np.pi, 30)))[:, None] / 2.0
    ref = kin.reference_commands[None]
    parts = []
    for q in targets:
        there = ref + s * (q - ref)
        parts += [there, there[::-1]]
    cycle = np.concatenate(parts)
    return np.tile(cycle, (-(-frames // cycle.shape[0]), 1))[:frames]


def motion(kin, workload: str, frames: int, seed: int) -> np.ndarray:
    """(T, C) commands: the reference's hands, arms on smooth seeded sinusoids."""
    rng = np.random.default_rng(seed)
    A = kin.arm_dof
    span = kin.arm_upper - kin.arm_lower
    t = np.arange(frames)[:, None] / 30.0
    freq = rng.uniform(0.1, 0.5, (3, A))  # [Hz]
    phase = rng.uniform(0.0, 2 * np.pi, (3, A))
    wave = np.sum(np.sin(2 * np.pi * freq[None] * t[:, None] + phase[None]), axis=1) / 3.0
    if workload == "apart":
        centre, amplitude = (kin.reference_commands[:A] - kin.arm_lower) / span, 0.1
    else:
        centre, amplitude = np.full(A, 0.5), 0.3
    u = np.clip(centre + amplitude * wave, 0.0, 1.0)
    q = np.tile(kin.reference_commands, (frames, 1))
    q[:, :A] = kin.arm_lower + u * span
    return q


def robots() -> dict[str, type]:
    """Installed robot options -> their config node types."""
    from retarget_framework.plugins.manager import complete_options, registered_entries

    complete = complete_options("robot")
    return {r.entry.name: r.entry.node for r in registered_entries() if r.entry.name in complete}


def measure(robot_name: str, frames: int, repeats: int, seed: int) -> dict:
    """One robot's setup, check, exact-distance and stage costs (the module docstring).

    Measured (2-core machine; the figures ``plugins/clearance/bilateral.py`` refers to,
    from this script's workloads as they were at the date, or an A/B of the two versions
    when the design choice was made; ``results/clearance.json`` holds the latest run):

    - the check (2026-12-22): a collision query with the margin as security margin,
      ~5 µs a frame on the Haier S01's 9 pairs of primitives, 5–11 µs on the G1's 25 pairs
      of mesh hulls (``check_ms``); every pair's exact distance 14 µs on the S01, 58 µs on
      the G1 (``exact_ms``).
    - ``MAX_PAIRS_PER_FRAME`` (2026-12-22): the G1's ``crossed`` workload solved with the
      three nearest pairs of a frame alone (no every-pair fallback) took 2.4 s instead of
      12.4 s with every pair, and left 62 instead of 74 frames closer than the margin.
    - the arms-only URDF (2026-12-22): loading all 52 of the G1's collision meshes took
      2.2 s, the arms' 10 take 0.6 s (``setup_s``, empty model cache).
    - the model cache keyed by the meshes' identity (2026-12-22): hashing the G1's 7.9 MB
      of meshes on every run cost a third of a cached read (``cached_setup_s``: 25 →
      20 ms).
    - proxies into Pinocchio's vectors (2026-12-22): each index into one from Python cost
      ~1 µs, the largest cost of the repair's loops; fetched once, 1,000 frames,
      interleaved A/B: S01 crossed 199.5 → 173.9 ms, G1 crossed 493.2 → 450.7 ms, G1
      approach 190.0 → 172.4 ms.
    - convex hulls for meshes (2026-12-22): GJK ~15x faster than on the triangle meshes;
      the G1's 25 arm pairs 0.11 ms a frame instead of 38 ms.
    - the distance gradients (2026-12-14): ~50× the cost of a frame's distances, so only
      the active pairs of the frames in a window get them.
    - ``np.cross`` on two 3-vectors (2026-12-22): ~10x the written-out products.
    """
    from hydra.utils import instantiate
    from omegaconf import OmegaConf

    from retarget_framework.types import RobotTrajectory
    from retarget_plugins.clearance.arm_geometry import ArmGeometry
    from retarget_plugins.clearance.bilateral import BilateralClearance, frame_configurations

    kin = instantiate(OmegaConf.structured(robots()[robot_name])).kinematics
    stage = BilateralClearance()
    with tempfile.TemporaryDirectory() as empty:
        previous = os.environ.get("XDG_CACHE_HOME")
        os.environ["XDG_CACHE_HOME"] = empty
        try:
            start = time.perf_counter()
            ArmGeometry(kin)
            setup = time.perf_counter() - start
            start = time.perf_counter()
            geo = ArmGeometry(kin)
            cached_setup = time.perf_counter() - start
        finally:
            if previous is None:
                os.environ.pop("XDG_CACHE_HOME")
            else:
                os.environ["XDG_CACHE_HOME"] = previous

    def per_frame(fn, frames: int) -> float:
        times = []
        for _ in range(repeats):
            start = time.perf_counter()
            fn()
            times.append(time.perf_counter() - start)
        return statistics.median(times) / frames * 1e3

    out: dict = {}
    for workload in WORKLOADS:
        q = (
            crossed_motion(kin, geo, frames, seed)
            if workload == "crossed"
            else motion(kin, workload, frames, seed)
        )
        configurations = frame_configurations(kin, q)
        trajectory = RobotTrajectory(
            sequence="bench",
            q=q,
            names=kin.command_names,
            fps=30.0,
            t=np.arange(frames) / 30.0,
            residual=np.zeros(frames),
        )
        check = per_frame(
            lambda c=configurations: [geo.closest(kin, x, stage.margin_m) for x in c], frames
        )
        exact = per_frame(
            lambda c=configurations: [geo.distances(kin, x, np.inf) for x in c], frames
        )
        adjusted = int(stage.adjust(trajectory, kin).adjusted.sum())
        stage_ms = per_frame(lambda tr=trajectory: stage.adjust(tr, kin), frames)
        out[workload] = {
            "check_ms": check,
            "exact_ms": exact,
            "stage_ms": stage_ms,
            "adjusted": adjusted,
            "repair_ms": (stage_ms - check) * frames / adjusted if adjusted else None,
        }
    return {
        "pairs": len(geo.pairs),
        "setup_s": setup,
        "cached_setup_s": cached_setup,
        "frames": frames,
        **out,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--robots", default="haier_s01,g1")
    parser.add_argument("--frames", type=int, default=1000)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    known = set(robots())
    results = {}
    for name in args.robots.split(","):
        if name not in known:
            print(f"robot {name!r} is not installed (installed: {sorted(known)}); skipped")
            continue
        results[name] = measure(name, args.frames, args.repeats, args.seed)
        r = results[name]
        print(
            f"{name}: {r['pairs']} pairs, setup {r['setup_s']:.2f} s "
            f"({r['cached_setup_s']:.3f} s from the cache)",
            flush=True,
        )
        for workload in WORKLOADS:
            w = r[workload]
            repair = "" if w["repair_ms"] is None else f", repair {w['repair_ms']:.1f} ms"
            print(
                f"  {workload}: check {w['check_ms']:.3f} ms/frame (every pair exact: "
                f"{w['exact_ms']:.3f}), stage {w['stage_ms']:.3f} ms/frame, "
                f"{w['adjusted']}/{r['frames']} frames adjusted{repair}",
                flush=True,
            )
    if "haier_s01" in results and "g1" in results:
        for workload in WORKLOADS:
            g1, s01 = results["g1"][workload], results["haier_s01"][workload]
            print(
                f"G1 / S01 per frame, {workload}: check {g1['check_ms'] / s01['check_ms']:.2f}x, "
                f"stage {g1['stage_ms'] / s01['stage_ms']:.2f}x"
            )
    if args.out:
        args.out.write_text(
            json.dumps(
                {
                    "results": results,
                    "machine": machine_info(),
                },
                indent=2,
            )
            + "\n"
        )


if __name__ == "__main__":
    main()
