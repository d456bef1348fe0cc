"""How fast a bad input is refused, end to end as a user runs it (a measurement, not a test).

Each case is a fresh ``retarget`` process on the main job's robot and solver with one bad
``observer.path``, cold (a new, empty compiled-kernel cache: what a first run after an
install lacks) and warm; the wall time to its exit and the exit code are recorded:

    python benchmarks/refusal.py --out benchmarks/results/refusal.json

Issue 20 bounds the empty video at 5 s on a cold start. A missing or empty input is
refused before any plugin is imported (``arguments.check_input_path``); a file that exists but
is not a video is refused by the video observer, after plugin registration.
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

JOB = ["+robot=haier_s01", "+solver=placo", "observer=video"]


def cases(folder: Path) -> dict[str, Path]:
    empty = folder / "empty.mp4"
    empty.write_bytes(b"")
    garbage = folder / "garbage.mp4"
    garbage.write_bytes(b"not a video\n" * 100)
    return {"empty video": empty, "missing file": folder / "missing.mp4", "garbage video": garbage}


def run_once(path: Path, kernel_cache: Path, out: Path) -> tuple[float, int]:
    env = {**os.environ, "RETARGET_KERNEL_CACHE": str(kernel_cache)}
    env.pop("NUMBA_CACHE_DIR", None)
    command = [
        sys.executable,
        "-c",
        "from retarget_framework.cli import main; main()",
        *JOB,
        f"observer.path={path}",
        f"output.dir={out}",
    ]
    start = time.perf_counter()
    done = subprocess.run(command, env=env, capture_output=True, text=True)
    return time.perf_counter() - start, done.returncode


def main() -> None:
    """Every case cold and warm, ``--repeats`` times; print and write the medians.

    Measured (2-core machine, 2026-12-22; the figures ``retarget_framework/cli.py``,
    ``retarget_framework/stages/human_model.py`` and ``plugins/filters/smoothing.py``
    refer to):

    - plugin registration imports torch, MuJoCo and Pinocchio: ~4 s. A missing or empty
      input, refused before it, took 0.45 s cold (5.7 s when it was refused after
      registration); the garbage video, refused by the observer after it, 5.34 / 5.33 s
      cold / warm.
    - the stage ABCs importing torch only for type checking saved ~1.3 s of registration
      and of every input refused after it.
    - a setting refused before any work instead of run (``plugins/filters/smoothing.py``'s
      bounds, not a case here): ``resample.fps=1e6`` had run 284 s to 2.9 GB, not finished,
      when stopped; ``filter.sigma_frames=1e9`` raised a bare MemoryError.
    """
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    results: dict[str, dict] = {}
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        for name, path in cases(folder).items():
            cold, warm, codes = [], [], set()
            for i in range(args.repeats):
                with tempfile.TemporaryDirectory() as cache:
                    for times in (cold, warm):
                        seconds, code = run_once(path, Path(cache), folder / f"run-{name}-{i}")
                        times.append(seconds)
                        codes.add(code)
            results[name] = {
                "cold_median_s": statistics.median(cold),
                "warm_median_s": statistics.median(warm),
                "cold_s": cold,
                "warm_s": warm,
                "exit_codes": sorted(codes),
            }
            print(
                f"{name}: cold {results[name]['cold_median_s']:.2f} s, warm "
                f"{results[name]['warm_median_s']:.2f} s, exit {sorted(codes)}",
                flush=True,
            )
    if args.out:
        machine = machine_info()
        args.out.write_text(json.dumps({"results": results, "machine": machine}, indent=2) + "\n")


if __name__ == "__main__":
    main()
