"""Why the objective has its own compiled ``log3`` (a measurement, not a test).

The palm term of eq. (14) takes the SO(3) log of R*ᵀ R(q) and, for its Jacobian, Jlog3,
once per arm and row. Pinocchio provides both (``pin.log3``, ``pin.Jlog3``), but only as
Python calls: the compiled objective (:mod:`retarget_framework.batch_objective`, one
kernel per row) could use them only by leaving the kernel for every row and arm. This
times, per rotation:

- ``compiled``: :func:`~retarget_framework.so3.log3` and
  :func:`~retarget_framework.so3.jlog3`, the kernels' own functions, over a
  batch of rotations (what a row of the kernel pays);
- ``pinocchio``: ``pin.log3`` and ``pin.Jlog3`` called per rotation from Python (what a
  row would pay, before the cost of splitting the kernel around the call);

and, for scale, one row of the whole objective with Jacobians (every term, both arms, so
two log3 + Jlog3 each): :meth:`BatchObjective.normal_equations` per row over a batch, and
:meth:`FrameObjective.evaluate` per call (the per-frame solvers' one-row view)::

    python benchmarks/log3.py --out benchmarks/results/log3.json

Recorded when the per-frame objective became the compiled one's one-row case (2026-12-24,
this project's 2-core machine shared with other jobs, load average ~5; four runs, median
of 15 passes each): log3 + Jlog3 0.38–0.58 µs per rotation compiled, 1.16–1.57 µs for
Pinocchio's from Python; an objective row with Jacobians 10.7–12.8 µs batched, 47–48 µs
per ``FrameObjective.evaluate`` call. Pinocchio's pair in place of the compiled one, twice a
row, would add 10–20% to a batched row, before the cost of splitting the kernel around it.

The same change, as an A/B of the two versions in one process (not a script here): the old
``FrameObjective.evaluate`` on Pinocchio's kinematics, ``log3`` and ``Jlog3`` took 217 µs
a call with Jacobians and 112 µs without, the compiled one 31 and 24 µs (same targets
every call); the ``pinocchio`` solver, one worker, 60 round-trip frames
(``tests/plugins/solvers/solver_cases.round_trip_targets``), ran 27–34 frames/s before and
48–64 after.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pinocchio as pin
from machine import machine_info
from scipy.spatial.transform import Rotation

from retarget_framework.batch_objective import BatchObjective, RowTargets
from retarget_framework.objective import FrameObjective
from retarget_framework.objective_terms import ALL_TERMS, FrameTargets, ObjectiveWeights
from retarget_framework.robot_check import load_robot
from retarget_framework.so3 import jlog3, log3
from retarget_framework.types import N_HANDS

ROTATIONS = 20_000  # per timed batch
ROWS = 2_000  # objective rows per timed batch
CALLS = 2_000  # FrameObjective.evaluate calls per timed pass
CALLS_PER_TARGETS = 50  # of them with one frame's targets (~a frame's solve)
SEED = 0


def median_us(run: Callable[[], None], count: int, repeats: int) -> float:
    """Median over ``repeats`` passes (after one untimed) of one pass's µs per item."""
    run()
    seconds = []
    for _ in range(repeats):
        start = time.perf_counter()
        run()
        seconds.append(time.perf_counter() - start)
    return 1e6 * float(np.median(seconds)) / count


def random_targets(rng: np.random.Generator, rows: int) -> list[FrameTargets]:
    """Targets with every term present and both arms active."""

    def unit(n: int) -> np.ndarray:
        v = rng.normal(size=(n, 3))
        return v / np.linalg.norm(v, axis=-1, keepdims=True)

    return [
        FrameTargets(
            active=np.ones(N_HANDS, dtype=bool),
            palm_rotation=Rotation.random(N_HANDS, random_state=rng).as_matrix(),
            palm_weight=np.ones(N_HANDS),
            upper_arm=unit(N_HANDS),
            forearm=unit(N_HANDS),
            flexion=rng.uniform(0.2, 2.0, N_HANDS),
            bend_dir=unit(N_HANDS),
            bend_weight=np.ones(N_HANDS),
            elbow_position=rng.normal(scale=0.3, size=(N_HANDS, 3)),
            wrist_position=rng.normal(scale=0.3, size=(N_HANDS, 3)),
            relation=np.array([0.8, 0.0]),
            bilateral_weight=1.0,
        )
        for _ in range(rows)
    ]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--robot", default="haier_s01")
    parser.add_argument("--out", type=Path, default=None, help="write the results as JSON")
    args = parser.parse_args()
    rng = np.random.default_rng(SEED)
    R = Rotation.random(ROTATIONS, random_state=SEED).as_matrix()
    w = log3(R)

    def compiled() -> None:
        log3(R)
        jlog3(w)

    def pinocchio() -> None:
        for r in R:
            pin.log3(r)
            pin.Jlog3(r)

    kin = load_robot(args.robot).kinematics
    weights = ObjectiveWeights()
    batch, frame = BatchObjective(kin, weights), FrameObjective(kin, weights)
    fts = random_targets(rng, ROWS)
    one_rows = [RowTargets.from_frame(ft, weights) for ft in fts]
    rt = RowTargets(*(np.concatenate(parts) for parts in zip(*one_rows, strict=True)))
    q = rng.uniform(kin.arm_lower, kin.arm_upper, size=(ROWS, kin.arm_dof))
    cols = np.arange(kin.arm_dof)
    free = np.ones((ROWS, kin.arm_dof))
    rows = np.arange(ROWS)

    def batched_rows() -> None:
        batch.normal_equations(q, rt, rows, ALL_TERMS, cols, free)

    one_free = np.ones(kin.arm_dof, dtype=bool)

    def frame_calls() -> None:
        for n in range(CALLS):
            ft = fts[n // CALLS_PER_TARGETS]  # a frame's solve reuses its targets
            frame.evaluate(q[n], ft, ALL_TERMS, one_free, frame.q_anchor)

    result = {
        "log3_jlog3_us": {
            "compiled": median_us(compiled, ROTATIONS, args.repeats),
            "pinocchio": median_us(pinocchio, ROTATIONS, args.repeats),
        },
        "objective_row_us": {
            "batched_normal_equations": median_us(batched_rows, ROWS, args.repeats),
            "frame_objective_evaluate": median_us(frame_calls, CALLS, args.repeats),
        },
    }
    pair = result["log3_jlog3_us"]
    row = result["objective_row_us"]
    print(f"log3 + Jlog3 per rotation: compiled {pair['compiled']:.3f} µs, "
          f"pinocchio from Python {pair['pinocchio']:.3f} µs")  # fmt: skip
    print(f"objective row with Jacobians ({args.robot}, every term): batched "
          f"{row['batched_normal_equations']:.2f} µs, FrameObjective.evaluate "
          f"{row['frame_objective_evaluate']:.2f} µs")  # fmt: skip
    if args.out is not None:
        result = {"machine": machine_info(), "robot": args.robot, **result}
        args.out.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
