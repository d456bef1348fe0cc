"""Cold start: the main job from an empty compiled-kernel cache, then warm.

The first run after a fresh install compiles every numba kernel it uses and writes them
to the product's kernel cache (``RETARGET_KERNEL_CACHE``, see ``retarget_framework.jit``);
every later run loads them. This measures both, end to end, as a user runs them:

    python benchmarks/cold_start.py --out benchmarks/results/cold_start.json
    python benchmarks/cold_start.py --overrides +robot=haier_s01 +solver=batched

Each pass is a fresh ``retarget`` process (the README's main job by default) in an empty
temporary output directory; ``--repeats`` alternates cold (a new, empty kernel cache) and
warm (the cache the cold pass filled) passes, so a drift of the machine's speed hits
both. The acceptance bound (issue 19) is cold ≤ warm + 30 s on a 2-core machine.

Measured so (2026-12-22, 2 workers): before the IK's parent process solved one frame
before forking its pool (``ChunkedIKSolver._solve_frames``), every worker compiled the
kernels again at once, and a cold start took 27 s more.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from machine import machine_info

MAIN_JOB = ["+robot=haier_s01", "+solver=placo"]


def run_once(overrides: list[str], kernel_cache: Path) -> float:
    """Wall seconds of one ``retarget`` process with the given kernel cache."""
    env = {**os.environ, "RETARGET_KERNEL_CACHE": str(kernel_cache)}
    env.pop("NUMBA_CACHE_DIR", None)
    with tempfile.TemporaryDirectory() as out:
        command = [
            sys.executable,
            "-c",
            "from retarget_framework.cli import main; main()",
            *overrides,
            "progress=false",
            f"output.dir={out}/run",
        ]
        start = time.perf_counter()
        done = subprocess.run(command, env=env, capture_output=True, text=True)
        seconds = time.perf_counter() - start
    if done.returncode != 0:
        raise SystemExit(f"retarget failed ({done.returncode}):\n{done.stderr[-2000:]}")
    return seconds


def main() -> None:
    """Alternate cold and warm passes; print and write both and their difference.

    Measured (2-core machine, 2026-12-22; the figure
    ``retarget_framework/batch_objective.py`` refers to): with ``_frame_residuals`` inlined
    into its two callers, compiling them took 31 s of the first run (on the IK warm-up)
    and the main job ran cold − warm +33.5 / +41.4 s, over the bound; compiled on its own,
    the helper takes 23 s next to the reconstruction's 21 s on the other core, and cold
    73.9 / 74.0 s against warm 48.4 / 47.6 s, +25.5 / +26.4 s.
    """
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--overrides", nargs="*", default=MAIN_JOB)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    cold, warm = [], []
    for i in range(args.repeats):
        with tempfile.TemporaryDirectory() as cache:
            cold.append(run_once(args.overrides, Path(cache)))
            warm.append(run_once(args.overrides, Path(cache)))
        print(f"pass {i + 1}: cold {cold[-1]:.1f} s, warm {warm[-1]:.1f} s", flush=True)
    result = {
        "overrides": args.overrides,
        "cold_s": cold,
        "warm_s": warm,
        "cold_median_s": statistics.median(cold),
        "warm_median_s": statistics.median(warm),
        "cold_minus_warm_s": statistics.median(c - w for c, w in zip(cold, warm, strict=True)),
        "machine": machine_info(),
    }
    print(
        f"cold {result['cold_median_s']:.1f} s, warm {result['warm_median_s']:.1f} s, "
        f"cold - warm {result['cold_minus_warm_s']:.1f} s (median of {args.repeats})"
    )
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
