"""Throughput and scaling benchmark of every pipeline stage (a measurement, not a test).

Runs the product's own per-sequence engine path (``engine.run_sequence``) with a clock
that records each stage, on fixed workloads:

- ``demo``: the 16 built-in demo sequences (1,5xx frames), once per registered solver
  and once per registered option of the other swappable stages (reconstruction, repair,
  hands, filter), so every installed plugin is measured;
- ``scaling``: one demo sequence stretched in time (``observer.frames_scale``) to about
  1,000 and 10,000 frames, measured in alternation (short, long, short, ...), every
  stage timed and its peak traced memory recorded;
- ``video``: end to end from a video file (``observer=video``) when that observer is
  registered: perception's time (MediaPipe, its cache disabled) against everything after
  it.

Each configuration gets ``--warmup`` untimed runs, then ``--repeats`` timed ones; a
stage's figure is the median over repeats of its total time on the workload, with the
interquartile range. Frames/s = workload frames / median seconds. Results go to a JSON
file and a markdown table beside it::

    python benchmarks/run.py --out benchmarks/results/latest.json
    python benchmarks/run.py --workloads demo --solvers batched,pinocchio --repeats 5

The figures behind design choices in the code (threading policy, the batched solver's
split and kernels, the repair's blocks, the compiled Viterbi) are in the "Measured"
sections of :func:`demo_workload` and :func:`scaling_workload`; :func:`threadpool_scan_s`
measures the scan for thread pools that the threading policy does once.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import platform
import subprocess
import tempfile
import time
import tracemalloc
from collections import defaultdict
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from retarget_framework.threads import no_blas_thread_pool

no_blas_thread_pool()  # what the `retarget` command does, before numpy loads

import numpy as np  # noqa: E402

from retarget_framework.engine import TIMED_STAGES  # noqa: E402

STAGES = tuple(TIMED_STAGES)  # whatever stages the engine times today
# The "retargeting stage": targets → IK → hands (with their clearance pass) → filters.
RETARGETING = tuple(s for s in STAGES if s in ("targets", "ik", "hands", "clearance", "filter"))
AFTER_PERCEPTION = STAGES[1:]
DEFAULT_ROBOT = "haier_s01"
FAST_SOLVER = "batched"
SCALING_SEQUENCE = "person"
SCALING_FRAMES = (1_000, 10_000)
DEFAULT_VIDEO = Path("/work/shared/data/videos/asl_house.mp4")
BASE_SINKS = ("trajectory", "metrics", "report", "frame_errors")  # the default sinks


class StageClock:
    """Duck-types the engine's clock: wall and main-process CPU seconds per stage,
    optionally peak traced memory.

    CPU seconds are what a stage computing in this process costs whatever else the
    machine runs (its wall time on a shared 2-core machine also counts waiting for a
    core); a stage working in child processes (the solver pool) shows only its
    coordination there.

    Measured so (2026-12-14, the ik stage alone on the 16 demo sequences' targets): with
    two BLAS threads on its 14×14 systems a solver used 1.9× the CPU of one thread for
    the same result, which is why ``ChunkedIKSolver.solve`` runs BLAS on one thread.
    """

    def __init__(self, trace_memory: bool = False) -> None:
        self.seconds: dict[str, float] = defaultdict(float)
        self.cpu_seconds: dict[str, float] = defaultdict(float)
        self.peak_bytes: dict[str, int] = defaultdict(int)
        self.trace_memory = trace_memory

    @contextlib.contextmanager
    def stage(self, name: str) -> Iterator[None]:
        if self.trace_memory:
            tracemalloc.reset_peak()
            base = tracemalloc.get_traced_memory()[0]
        start, cpu_start = time.perf_counter(), time.process_time()
        try:
            yield
        finally:
            self.seconds[name] += time.perf_counter() - start
            self.cpu_seconds[name] += time.process_time() - cpu_start
            if self.trace_memory:
                peak = tracemalloc.get_traced_memory()[1] - base
                self.peak_bytes[name] = max(self.peak_bytes[name], peak)


def registered(group: str) -> list[str]:
    from retarget_framework.plugins import options

    return sorted(options(group))


def build(overrides: list[str]) -> Any:
    from hydra import compose, initialize_config_module
    from hydra.core.global_hydra import GlobalHydra

    from retarget_framework.api import build_pipeline
    from retarget_framework.plugins import register_configs

    register_configs()
    GlobalHydra.instance().clear()
    with initialize_config_module("retarget_conf", version_base="1.3"):
        cfg = compose("config", overrides=["progress=false", *overrides])
    from retarget_framework import progress

    progress.set_enabled(False)
    pipe, settings = build_pipeline(cfg)
    # Only the default sinks: optional ones (video, rerun) are measured when selected.
    pipe.sinks = {k: v for k, v in pipe.sinks.items() if k in BASE_SINKS}
    return pipe, settings


def run_once(pipe: Any, settings: dict, trace_memory: bool = False) -> tuple[StageClock, int]:
    """One pass over every sequence of the pipeline's observer; (clock, frames)."""
    from retarget_framework.engine import run_sequence

    clock = StageClock(trace_memory)
    frames = 0
    with tempfile.TemporaryDirectory(prefix="retarget-bench-") as tmp:
        for name in pipe.observer.sequences():
            with clock.stage("observe"):
                observations = pipe.observer.observe(name)
            frames += observations.frames
            run_sequence(pipe, observations, clock, Path(tmp), settings)  # type: ignore[arg-type]
    return clock, frames


def peak_memory(pipe: Any, settings: dict) -> dict[str, int]:
    """Peak traced bytes of each stage over one more pass (tracemalloc slows the pass)."""
    tracemalloc.start()
    try:
        clock, _ = run_once(pipe, settings, trace_memory=True)
    finally:
        tracemalloc.stop()
    return dict(clock.peak_bytes)


def _pass_figures(clocks: list[tuple[StageClock, int]]) -> dict:
    """Per-stage medians of wall and CPU seconds over passes, as every workload reports them."""
    frames = clocks[0][1]
    stages = {}
    for stage in STAGES:
        wall = [c.seconds[stage] for c, _ in clocks]
        cpu = [c.cpu_seconds[stage] for c, _ in clocks]
        median = float(np.median(wall))
        stages[stage] = {
            "median_s": median,
            "iqr_s": float(np.subtract(*np.percentile(wall, [75, 25]))),
            "frames_per_s": frames / median if median > 0 else None,
            "cpu_median_s": float(np.median(cpu)),
            "passes_s": wall,
        }
    return {"frames": frames, "passes": len(clocks), "stages": stages}


def measure(overrides: list[str], warmup: int, repeats: int) -> dict:
    pipe, settings = build(overrides)
    for _ in range(warmup):
        run_once(pipe, settings)
    cpu_start = time.process_time()
    clocks = [run_once(pipe, settings) for _ in range(repeats)]
    cpu = time.process_time() - cpu_start
    figures = _pass_figures(clocks)
    frames, stages = figures["frames"], figures["stages"]
    runs = [clock.seconds for clock, _ in clocks]
    retarget = np.array([sum(r[s] for s in RETARGETING) for r in runs])
    after = np.array([sum(r[s] for s in AFTER_PERCEPTION) for r in runs])
    result: dict[str, Any] = {
        "overrides": overrides,
        "frames": frames,
        "repeats": repeats,
        "stages": stages,
        "retargeting": {
            "median_s": float(np.median(retarget)),
            "iqr_s": float(np.subtract(*np.percentile(retarget, [75, 25]))),
            "frames_per_s": frames / float(np.median(retarget)),
        },
        "after_perception_s": float(np.median(after)),
        "main_process_cpu_s_per_repeat": cpu / repeats,
        "load_average_after": os.getloadavg() if hasattr(os, "getloadavg") else None,
    }
    return result


def cpu_probe() -> float:
    """Seconds of a fixed single-core workload (a Python loop and small numpy products,
    median of 3): how fast this machine runs right now. The shared VMs this is measured
    on have varied by up to 2x within one day on unchanged code, so results are only
    comparable at a similar probe time (the probe is taken before and after the run)."""
    times = []
    a0 = np.random.default_rng(0).normal(size=(200, 200))
    for _ in range(3):
        start = time.perf_counter()
        total = 0
        for i in range(1_000_000):
            total += i * i
        a = a0
        for _ in range(20):
            a = np.tanh(a @ a * 1e-3)
        times.append(time.perf_counter() - start)
    return float(np.median(times))


def threadpool_scan_s() -> float:
    """Seconds of one scan for this process's BLAS and OpenMP pools (median of 5), with
    whatever libraries the workloads loaded (torch, Pinocchio): the cost
    ``retarget_framework.threads`` avoids repeating around every stage.

    Measured (2-core machine, 2026-12-14): ~2 ms with torch and Pinocchio loaded.
    """
    from threadpoolctl import ThreadpoolController

    times = []
    for _ in range(5):
        start = time.perf_counter()
        ThreadpoolController()
        times.append(time.perf_counter() - start)
    return float(np.median(times))


def machine() -> dict:
    cpu = platform.processor() or ""
    with contextlib.suppress(OSError):
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    load = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),) * 3
    commit = subprocess.run(
        ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=False
    ).stdout.strip()
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "load_average_at_start": load,
        "cpu_probe_s_at_start": cpu_probe(),
        "commit": commit,
        "date": time.strftime("%Y-%m-%d %H:%M:%S"),
    }


def _try(out: dict, key: str, overrides: list[str], args: argparse.Namespace) -> None:
    """Measure one configuration; a plugin that cannot run here is recorded as skipped."""
    print(f"[{key}] {' '.join(overrides)}", flush=True)
    try:
        out[key] = measure(overrides, args.warmup, args.repeats)
    except Exception as exc:
        out.setdefault("skipped", []).append(f"{key}: {type(exc).__name__}: {exc}")


def demo_workload(args: argparse.Namespace) -> dict:
    """Every solver on a fixed upstream; every option of the other stages with ``batched``.

    Measured (2-core machine, 2026-12-14 unless dated otherwise; the figures the code's
    comments refer to, each taken when its design choice was made, as an A/B of the two
    versions on this workload or on the sequences named; re-measure before relying on one,
    the shared machine's speed varies, see :func:`cpu_probe`):

    - ``retarget_framework.threads``: the default pipeline's ``batched`` IK, two workers,
      ran 1,137 frames/s with the main process's BLAS threads left spinning after each
      parallel call and 2,113 frames/s with them held to one thread (one worker: 1,420 and
      1,750).
    - ``BatchedSolver.min_frames_per_worker`` (the split over workers): the 16 demo
      sequences (~97 frames each) took 2.01 s of IK in one process (a bound of 256, which
      split none of them) and 1.57 s split over the two workers (32).
    - ``retarget_framework.batch_kinematics.chain_row``: numba's slice assignment cost ~10×
      the element-wise 3×3 loop it uses (a timing inside the kernel; its harness is not
      recorded).
    - ``retarget_framework.jit.jit_inline``: a call between compiled functions passed a
      helper's dozen arrays with reference counting, ~0.5 µs a call, most of the batched
      objective's per-row cost (4.3–11.8 µs a row called, 2.0–6.4 µs inlined); batched IK
      on the 1,552 demo frames, solver alone: 2,400 → 3,700 frames/s.
    - ``retarget_framework.batch_objective._frame_residuals`` called instead of inlined
      (2026-12-22): the batched solver ~10% slower per frame with one worker (7–14%:
      2,112 → 1,824–1,958 frames/s on six demo sequences' targets from their true motion),
      the price of the cold-start bound (``benchmarks/cold_start.py``).
    - ``FrameObjective.cost`` on the compiled row kernel instead of Pinocchio's
      ``evaluate``: ~4x faster a call (a per-call timing; its harness is not recorded);
      the per-frame solvers call it ~70 times a frame (placo's step acceptance ~48, every
      solver's candidate ranking ~20); ``placo`` on six demo sequences, one process, A/B
      in the same process: 65–69 → 77–83 frames/s.
    """
    robot = [f"+robot={args.robot}"]
    upstream = args.solver_upstream.split()
    out: dict[str, Any] = {"solvers": {}, "options": {}, "skipped": [], "upstream": upstream}
    solvers = args.solvers.split(",") if args.solvers else registered("solver")
    for solver in solvers:
        _try(out["solvers"], solver, [*robot, f"+solver={solver}", *upstream], args)
    out["skipped"] += out["solvers"].pop("skipped", [])
    fast = FAST_SOLVER if FAST_SOLVER in registered("solver") else solvers[0]
    for group in args.option_groups.split(","):
        for option in registered(group):
            _try(
                out["options"],
                f"{group}={option}",
                [*robot, f"+solver={fast}", f"{group}={option}"],
                args,
            )
    out["skipped"] += out["options"].pop("skipped", [])
    return out


def scaling_workload(args: argparse.Namespace) -> dict:
    """The short and the long sequence measured in alternation: short, long, short, ...,
    short. Each long pass is compared with the two short passes around it (their mean),
    so a drift of the shared machine's speed over the minutes the long passes take
    affects both sides of a ratio alike; the reported ratio is the median over the long
    passes, with its range. Peak memory comes from one more traced pass of each.

    Measured (2-core machine, 2026-12-14; ``batched``, ``person`` at about 1,000 and
    10,000 frames unless said otherwise; the figures the code's comments refer to, each an
    A/B of the two versions when the choice was made):

    - ``retarget_framework.threads`` (OpenMP, torch's intra-op pool, left unlimited): the
      long run's IK took 3.48 s instead of 2.81 s, and the hands stage used 0.43 CPU-s in
      0.30 s of wall time (0.22 s with the policy).
    - ``threads.no_blas_thread_pool``: OpenBLAS's pool threads, re-created in the parent
      after every fork of the solver pool, took 2 × 60 ms of CPU from the stage after the
      IK, which then ran 1.2× slower per frame on the long run than on the short one.
    - ``retarget_plugins.repair.roundtrip.detect``: one pass over the long run's 10,000
      frames of 2 × 21 × 3 landmarks allocated arrays beyond the CPU caches and cost 30%
      more per frame than blocks of ``DETECT_BLOCK_FRAMES``.
    - ``retarget_plugins.hands.viterbi``: on 9,907 frames the recursion as numpy
      operations per frame took 0.95 s, growing faster than the length; compiled, the
      hands stage's time-per-frame ratio went from 1.34 to 0.95 (21 µs a frame).
    """
    from retarget_plugins.observers.demo import DemoObserver

    base = DemoObserver(sequence=SCALING_SEQUENCE).observe(SCALING_SEQUENCE).frames
    out: dict[str, Any] = {"sequence": SCALING_SEQUENCE, "runs": {}}
    short, long = SCALING_FRAMES
    for solver in args.scaling_solvers.split(","):
        pipes = {
            n: build(
                [
                    f"+robot={args.robot}",
                    f"+solver={solver}",
                    f"observer.sequence={SCALING_SEQUENCE}",
                    f"observer.frames_scale={n / base}",
                ]
            )
            for n in SCALING_FRAMES
        }

        def one(n: int, solver: str = solver, pipes: dict = pipes) -> tuple[StageClock, int]:
            print(f"[scaling] solver={solver} frames~{n}", flush=True)
            return run_once(*pipes[n])

        one(short)  # warm-up: kernels, model loading
        smalls, larges = [one(short)], []
        for _ in range(max(1, args.scaling_repeats)):
            larges.append(one(long))
            smalls.append(one(short))
        runs = {n: _pass_figures(c) for n, c in ((short, smalls), (long, larges))}
        for n, (pipe, settings) in pipes.items():
            runs[n]["peak_traced_bytes"] = peak_memory(pipe, settings)
            runs[n]["load_average_after"] = os.getloadavg() if hasattr(os, "getloadavg") else None
        out["runs"].update({f"{solver}@{n}": r for n, r in runs.items()})
        n_small, n_large = smalls[0][1], larges[0][1]
        ratios = {}
        for stage in STAGES:
            paired: dict[str, list[float]] = {"seconds": [], "cpu_seconds": []}
            for i, (large, _) in enumerate(larges):
                for key, values in paired.items():
                    around = [getattr(smalls[j][0], key)[stage] for j in (i, i + 1)]
                    small = float(np.mean(around)) / n_small
                    if small > 0:
                        values.append(getattr(large, key)[stage] / n_large / small)
            mem = [runs[n]["peak_traced_bytes"][stage] / runs[n]["frames"] for n in SCALING_FRAMES]
            ratios[stage] = {
                "time_per_frame_ratio": float(np.median(paired["seconds"]))
                if paired["seconds"]
                else None,
                "time_per_frame_ratio_range": [min(paired["seconds"]), max(paired["seconds"])]
                if paired["seconds"]
                else None,
                "cpu_time_per_frame_ratio": float(np.median(paired["cpu_seconds"]))
                if paired["cpu_seconds"]
                else None,
                "memory_per_frame_ratio": mem[1] / mem[0] if mem[0] else None,
            }
        out[f"ratios_{solver}"] = ratios
    return out


def video_workload(args: argparse.Namespace) -> dict:
    if "video" not in registered("observer"):
        return {"skipped": "observer=video is not registered"}
    path = Path(args.video)
    if not path.is_file():
        return {"skipped": f"no video at {path}"}
    print(f"[video] {path.name}", flush=True)
    r = measure(
        [
            f"+robot={args.robot}",
            f"+solver={FAST_SOLVER}",
            "observer=video",
            f"observer.path={path}",
            # Perception's own time is MediaPipe's: its cache would make "observe" a file
            # read (0.01 s) and the fraction meaningless, so every repeat recomputes it.
            "observer.cache=false",
        ],
        args.warmup,
        args.repeats,
    )
    observe = r["stages"]["observe"]["median_s"]
    r["after_perception_fraction"] = r["after_perception_s"] / observe if observe else None
    r["after_perception_s_by_stage"] = {s: r["stages"][s]["median_s"] for s in AFTER_PERCEPTION}
    return r


def fmt(x: float) -> str:
    return "—" if x is None or not np.isfinite(x) else (f"{x:,.0f}" if x >= 100 else f"{x:.1f}")


def ratio(x: float | None) -> str:
    return "—" if x is None else f"{x:.2f}"


def _range(bounds: list[float] | None) -> str:
    return "" if not bounds or bounds[0] == bounds[1] else f" [{bounds[0]:.2f}–{bounds[1]:.2f}]"


def markdown(results: dict) -> str:
    m = results["machine"]
    lines = [
        "# Benchmark results",
        "",
        f"{m['date']}, commit {m['commit']}, {m['cpu']} ({m['cores']} cores), Python "
        f"{m['python']}, numpy {m['numpy']}; load average at start "
        f"{', '.join(f'{x:.1f}' for x in m['load_average_at_start'])}; CPU probe "
        f"(`cpu_probe`, lower = faster) {m['cpu_probe_s_at_start']:.3f} s at the start, "
        f"{m.get('cpu_probe_s_at_end', float('nan')):.3f} s at the end; one scan for the "
        f"thread pools {1e3 * m.get('threadpool_scan_s_at_end', float('nan')):.1f} ms.",
        "",
    ]
    for name in ("demo", "scaling"):
        if isinstance(results.get(name), dict) and isinstance(results[name].get("skipped"), str):
            lines += [f"## {name}", "", f"Skipped: {results[name]['skipped']}", ""]
    demo = results.get("demo")
    if demo and "solvers" in demo:
        any_run = next(iter([*demo["solvers"].values(), *demo["options"].values()]))
        lines += [
            f"## Demo workload: 16 sequences, {any_run['frames']} frames — frames/s (median over "
            f"{any_run['repeats']} repeats; IQR in seconds)",
            "",
            "| configuration | "
            + " | ".join(STAGES)
            + " | retargeting (targets+ik+hands+clearance+filter) |",
            "|---" * (len(STAGES) + 2) + "|",
        ]
        upstream = " ".join(demo["upstream"])
        rows = [(f"solver={k} ({upstream})", v) for k, v in demo["solvers"].items()]
        rows += [(f"{k} (solver={FAST_SOLVER})", v) for k, v in demo["options"].items()]
        for name, r in rows:
            cells = [
                f"{fmt(r['stages'][s]['frames_per_s'])} ±{r['stages'][s]['iqr_s']:.2f}s"
                for s in STAGES
            ]
            rt = r["retargeting"]
            lines.append(
                f"| {name} | "
                + " | ".join(cells)
                + f" | **{fmt(rt['frames_per_s'])}** ±{rt['iqr_s']:.2f}s |"
            )
        for note in demo["skipped"]:
            lines.append(f"\nSkipped: {note}")
        lines.append(
            "\nCells: frames/s of the stage over the workload, ± the IQR of its seconds. Rows "
            "other than the solver comparison run the default pipeline with that one option."
        )
        lines.append("")
    scaling = results.get("scaling")
    if scaling and "runs" in scaling:
        for key, ratios in scaling.items():
            if not key.startswith("ratios_"):
                continue
            solver = key.removeprefix("ratios_")
            small, large = (scaling["runs"][f"{solver}@{n}"] for n in SCALING_FRAMES)
            lines += [
                f"## Scaling ({solver}): {small['frames']} vs {large['frames']} frames of "
                f"`{scaling['sequence']}` stretched in time",
                "",
                f"{large['passes']} long passes, each between two short ones ({small['passes']} "
                "short passes); seconds are medians over passes. A ratio is the long pass's "
                "time per frame ÷ the mean of the two short passes around it: the median over "
                "the long passes [range].",
                "",
                "| stage | s (small) | s (large) | time/frame ratio (≤ 1.15 = linear) "
                "| CPU s (small) | CPU s (large) | CPU time/frame ratio "
                "| peak MiB (small) | peak MiB (large) | memory/frame ratio |",
                "|---" * 10 + "|",
            ]
            for stage in STAGES:
                time_ratio = ratios[stage]["time_per_frame_ratio"]
                cpu_ratio = ratios[stage].get("cpu_time_per_frame_ratio")
                memory_ratio = ratios[stage]["memory_per_frame_ratio"]
                lines.append(
                    f"| {stage} | {small['stages'][stage]['median_s']:.3f} | "
                    f"{large['stages'][stage]['median_s']:.3f} | {ratio(time_ratio)}"
                    f"{_range(ratios[stage].get('time_per_frame_ratio_range'))} | "
                    f"{small['stages'][stage].get('cpu_median_s', float('nan')):.3f} | "
                    f"{large['stages'][stage].get('cpu_median_s', float('nan')):.3f} | "
                    f"{ratio(cpu_ratio)} | "
                    f"{small['peak_traced_bytes'][stage] / 2**20:.1f} | "
                    f"{large['peak_traced_bytes'][stage] / 2**20:.1f} | {ratio(memory_ratio)} |"
                )
            lines.append(
                "\nCPU: main-process CPU seconds (robust to other load on the machine; the "
                "solver pool's workers are not counted). Load average after the small and "
                "large runs: "
                + "; ".join(
                    ", ".join(f"{x:.1f}" for x in run.get("load_average_after") or ())
                    for run in (small, large)
                )
                + "."
            )
            lines.append("")
    video = results.get("video")
    if video:
        lines.append("## Video end to end")
        lines.append("")
        if "skipped" in video:
            lines.append(f"Skipped: {video['skipped']}")
        else:
            obs = video["stages"]["observe"]["median_s"]
            share = 100 * video["after_perception_fraction"]
            lines.append(
                f"{video['frames']} frames: perception (observe: MediaPipe, cache disabled) "
                f"{obs:.2f} s, every stage after it {video['after_perception_s']:.2f} s = "
                f"{share:.1f}% of perception."
            )
            by_stage = video.get("after_perception_s_by_stage", {})
            if by_stage:
                lines.append("")
                lines.append(
                    "After perception, by stage: "
                    + ", ".join(f"{k} {v:.3f} s" for k, v in by_stage.items())
                    + "."
                )
        lines.append("")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=Path("benchmarks/results/latest.json"))
    parser.add_argument(
        "--workloads", default="demo,scaling,video", help="comma list of demo,scaling,video"
    )
    parser.add_argument(
        "--solvers", default="", help="comma list (default: every registered solver)"
    )
    parser.add_argument("--scaling-solvers", default=FAST_SOLVER)
    parser.add_argument("--robot", default=DEFAULT_ROBOT)
    parser.add_argument("--warmup", type=int, default=1)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument(
        "--scaling-repeats", type=int, default=3, help="long passes, each between two short"
    )
    parser.add_argument("--video", default=str(DEFAULT_VIDEO))
    parser.add_argument(
        "--solver-upstream",
        default="reconstruction=framewise repair=none",
        help="overrides that fix the stages before the solver when solvers are compared",
    )
    parser.add_argument(
        "--option-groups",
        default="reconstruction,repair,hands,filter",
        help="groups whose every registered option is measured (with the batched solver)",
    )
    args = parser.parse_args(argv)
    workloads = [w for w in args.workloads.split(",") if w]
    unknown = set(workloads) - {"demo", "scaling", "video"}
    if unknown:
        parser.error(f"unknown workloads {sorted(unknown)}; valid: demo, scaling, video")
    results: dict[str, Any] = {"machine": machine()}
    runners = {"demo": demo_workload, "scaling": scaling_workload, "video": video_workload}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    for w in workloads:
        try:
            results[w] = runners[w](args)
        except Exception as exc:
            results[w] = {"skipped": f"{type(exc).__name__}: {exc}"}
        results["machine"]["cpu_probe_s_at_end"] = cpu_probe()
        results["machine"]["threadpool_scan_s_at_end"] = threadpool_scan_s()
        # Written after every workload, so a late failure keeps the earlier numbers.
        args.out.write_text(json.dumps(results, indent=2, sort_keys=True))
        table = markdown(results)
        args.out.with_suffix(".md").write_text(table + "\n")
    print(table)


if __name__ == "__main__":
    main()
