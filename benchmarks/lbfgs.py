"""The project's L-BFGS against scipy's L-BFGS-B on the unified reconstruction (a
measurement, not a test).

``retarget_framework.lbfgs.minimize`` is a numpy port of ``torch.optim.LBFGS``. This runs
``reconstruction=unified`` (rig model, default options) with it and, in the same process,
with ``scipy.optimize.minimize(method="L-BFGS-B", jac=True)`` put in its place through
``unittest.mock.patch`` (:func:`scipy_minimize`, an adapter with the port's signature):
the same objective and gradient callable, the same starting point (stage 1; stage 2
starts from each optimiser's own stage 1) and the same budget. The two arms alternate
(A B A B ...; ``--repeats`` timed passes of each after ``--warmup`` untimed
reconstructions of one sequence per arm), so a drift of the shared machine's speed hits
both. Workloads: the 16 demo sequences with realistic perception, and a real ``.pose``
file (``--pose``; MediaPipe Holistic of a signing clip, ``/work/shared/data``)::

    python benchmarks/lbfgs.py --out benchmarks/results/lbfgs.json
    python benchmarks/lbfgs.py --quick          # 2 demo sequences, one pass of each arm
    python benchmarks/lbfgs.py --sites unified,fit   # scipy in the rig's fit too

Budgets. The reconstruction asks for ``max_iter`` iterations and ``max_eval``
evaluations per stage (200 and 305). One iteration is one search direction and its line
search in both (the port's ``n_iter``, scipy's ``nit``, counted at each accepted step), so
``maxiter = max_iter``. Both count every objective call, the one at x0 included, and both
stop only after a finished iteration: the port once ``evaluations >= max_eval``, scipy once
``nfev > maxfun``, so ``maxfun = max_eval - 1``. The line searches differ: the port's
(torch's strong Wolfe) may spend whatever the budget has left, scipy's (Moré–Thuente)
at most ``maxls = 20`` per iteration whatever the budget, so scipy can end up to 19
evaluations over; the table gives the evaluations spent. Tolerances: ``gtol =
tolerance_grad`` (both on the largest gradient component); ``ftol = tolerance_change``,
scipy's relative to ``max(|f|, 1)`` where the port's is absolute (and also on the
step): at the reconstruction's 1e-14 neither stops on them, the iteration budget ends
both stages (scipy's stop message says so, in the JSON; the port ran its 200 line
searches in every call of the full run, counted once). History: ``maxcor =
history_size`` (20).

Reported per arm and workload: wall and CPU (``time.process_time``) seconds of the whole
reconstruction (model initialisation and fit included) and of the optimiser calls, of
those the optimiser's own time (the calls' time outside the objective), objective
evaluations, the final objective per frame of each stage (the objective is already
divided by the frames; frame-weighted over sequences), and what a reconstruction is for:
the hand 2D reprojection error, and on the demo the true wrist and fingertip errors
(``retarget_framework.metrics_reconstruction``). Times are medians over passes with
their range; the objectives and errors are the same in every pass (the JSON says so).
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import statistics
import time
from collections.abc import Callable, Iterator
from contextlib import ExitStack, contextmanager
from dataclasses import asdict, dataclass, field
from pathlib import Path
from types import SimpleNamespace
from typing import Any
from unittest import mock

from retarget_framework.threads import no_blas_thread_pool, single_threaded

no_blas_thread_pool()  # what the `retarget` command does, before numpy loads

import numpy as np  # noqa: E402
import scipy  # noqa: E402
import scipy.optimize  # noqa: E402
from machine import machine_info  # noqa: E402  (benchmarks/, the script's folder)

from retarget_framework import lbfgs, metrics_reconstruction  # noqa: E402
from retarget_framework.types import Observations  # noqa: E402
from retarget_plugins.human.rig import fit  # noqa: E402
from retarget_plugins.human.rig.model import RigHumanModel  # noqa: E402
from retarget_plugins.observers.demo import DemoObserver  # noqa: E402
from retarget_plugins.observers.pose_file.observer import PoseFileObserver  # noqa: E402
from retarget_plugins.reconstruction.unified import reconstructor  # noqa: E402

ARMS = ("ours", "scipy")
SITES = {"unified": reconstructor, "fit": fit}  # modules that call lbfgs.minimize
DEFAULT_POSE = Path("/work/shared/data/pose2d/football_holistic.pose")
QUICK_SEQUENCES = ("person", "grasp_right_mid")
SCIPY_MAXLS = 20  # scipy's default line-search cap per iteration [evaluations]
OUTCOME_KEYS = (
    "reconstruction.hand_2d_px_mean",
    "truth.wrist_mm_mean",
    "truth.fingertip_mm_mean",
)


@dataclass
class Call:
    """One optimiser call: where, what it spent and what it reached."""

    site: str  # "unified.arms", "unified.hands" (the two stages) or "fit"
    frames: int  # the sequence's frames (the weight of its per-frame objective)
    variables: int
    evaluations: int
    start_value: float
    value: float
    wall_s: float
    cpu_s: float
    objective_wall_s: float  # of wall_s, inside the objective
    objective_cpu_s: float  # of cpu_s, inside the objective
    scipy_iterations: int | None = None
    scipy_message: str | None = None


@dataclass
class Recorder:
    """The calls of the reconstruction running now (``frames``: its sequence's length)."""

    frames: int = 0
    calls: list[Call] = field(default_factory=list)


def scipy_minimize(
    fun: lbfgs.Objective,
    x0: np.ndarray,
    max_iter: int = 20,
    max_eval: int | None = None,
    history_size: int = 100,
    tolerance_grad: float = 1e-7,
    tolerance_change: float = 1e-9,
    lr: float = 1.0,
) -> tuple[lbfgs.LBFGSResult, scipy.optimize.OptimizeResult]:
    """``lbfgs.minimize``'s arguments on ``scipy.optimize.minimize(method="L-BFGS-B")``
    with the budget matched as the module docstring says; its result and scipy's."""
    if lr != 1.0:
        raise ValueError(f"scipy's L-BFGS-B has no step scale; lr must be 1, got {lr}")
    if max_eval is None:
        max_eval = max_iter * 5 // 4  # the port's (torch's) default
    start: list[float] = []

    def first_value(x: np.ndarray) -> tuple[float, np.ndarray]:
        value, grad = fun(x)
        if not start:
            start.append(value)
        return value, grad

    res = scipy.optimize.minimize(
        first_value,
        np.array(x0, dtype=np.float64),
        jac=True,
        method="L-BFGS-B",
        options={
            "maxiter": max_iter,
            "maxfun": max(max_eval - 1, 1),
            "maxcor": history_size,
            "gtol": tolerance_grad,
            "ftol": tolerance_change,
            "maxls": SCIPY_MAXLS,
        },
    )
    return lbfgs.LBFGSResult(res.x, float(res.fun), start[0], int(res.nfev)), res


def recording(recorder: Recorder, site: str, arm: str) -> Callable[..., lbfgs.LBFGSResult]:
    """A stand-in for ``lbfgs.minimize`` at ``site`` that runs ``arm``'s optimiser and
    records the call."""

    def minimize(fun: lbfgs.Objective, x0: np.ndarray, **options: Any) -> lbfgs.LBFGSResult:
        name = site
        if site == "unified":
            # The stage is the objective's bound argument (``hand_stage``).
            if not isinstance(fun, functools.partial):
                raise RuntimeError("unified's objective is no longer partial(objective, stage)")
            name = "unified.hands" if fun.args[0] else "unified.arms"
        inside_wall = inside_cpu = 0.0

        def timed(x: np.ndarray) -> tuple[float, np.ndarray]:
            nonlocal inside_wall, inside_cpu
            w, c = time.perf_counter(), time.process_time()
            out = fun(x)
            inside_wall += time.perf_counter() - w
            inside_cpu += time.process_time() - c
            return out

        wall, cpu = time.perf_counter(), time.process_time()
        res = None
        if arm == "scipy":
            result, res = scipy_minimize(timed, x0, **options)
        else:
            result = lbfgs.minimize(timed, x0, **options)
        recorder.calls.append(
            Call(
                site=name,
                frames=recorder.frames,
                variables=int(x0.size),
                evaluations=result.evaluations,
                start_value=result.start_value,
                value=result.value,
                wall_s=time.perf_counter() - wall,
                cpu_s=time.process_time() - cpu,
                objective_wall_s=inside_wall,
                objective_cpu_s=inside_cpu,
                scipy_iterations=None if res is None else int(res.nit),
                scipy_message=None if res is None else str(res.message),
            )
        )
        return result

    return minimize


@contextmanager
def optimiser(arm: str, sites: list[str], recorder: Recorder) -> Iterator[None]:
    """Every ``site`` calls ``arm``'s optimiser (recorded); the others stay on the port."""
    with ExitStack() as stack:
        for site, module in SITES.items():
            use = arm if site in sites else "ours"
            stand_in = SimpleNamespace(minimize=recording(recorder, site, use))
            stack.enter_context(mock.patch.object(module, "lbfgs", stand_in))
        yield


def workloads(sequences: list[str], poses: list[Path]) -> dict[str, list[Observations]]:
    demo = [DemoObserver(sequence=s, perception="realistic").observe(s) for s in sequences]
    out = {"demo": demo}
    for path in poses:
        observer = PoseFileObserver(str(path))
        out[path.stem] = [observer.observe(s) for s in observer.sequences()]
    return out


def run_pass(arm: str, sites: list[str], observations: list[Observations]) -> dict[str, Any]:
    """One reconstruction of every sequence with ``arm``'s optimiser at ``sites``."""
    recorder = Recorder()
    wall = cpu = 0.0
    outcomes: dict[str, list[tuple[int, float]]] = {k: [] for k in OUTCOME_KEYS}
    # The engine runs every stage so (retarget_framework.threads). With OpenBLAS's pool,
    # stage 2's vector products (over 10,000 entries) were split over the busy cores:
    # ``person`` took 4.0 s instead of 1.0 s with the port, at a load average of ~5.
    with single_threaded(), optimiser(arm, sites, recorder):
        for obs in observations:
            recorder.frames = obs.frames
            w, c = time.perf_counter(), time.process_time()
            motion = reconstructor.Unified(RigHumanModel()).reconstruct(obs)
            wall += time.perf_counter() - w
            cpu += time.process_time() - c
            metrics = {
                **metrics_reconstruction.reconstruction_metrics(motion, obs)[0],
                **metrics_reconstruction.truth_metrics(motion, obs.truth)[0],
            }
            for key in OUTCOME_KEYS:
                if np.isfinite(metrics[key]):
                    outcomes[key].append((obs.frames, float(metrics[key])))
    per_site: dict[str, dict[str, Any]] = {}
    for site in sorted({c.site for c in recorder.calls}):
        calls = [c for c in recorder.calls if c.site == site]
        frames = np.array([c.frames for c in calls], dtype=np.float64)
        per_site[site] = {
            "calls": len(calls),
            "evaluations": sum(c.evaluations for c in calls),
            "wall_s": sum(c.wall_s for c in calls),
            "cpu_s": sum(c.cpu_s for c in calls),
            "own_wall_s": sum(c.wall_s - c.objective_wall_s for c in calls),
            "own_cpu_s": sum(c.cpu_s - c.objective_cpu_s for c in calls),
            "start_per_frame": float(np.average([c.start_value for c in calls], weights=frames)),
            "value_per_frame": float(np.average([c.value for c in calls], weights=frames)),
        }
    return {
        "arm": arm,
        "wall_s": wall,
        "cpu_s": cpu,
        "sites": per_site,
        # Frame-weighted over the sequences that have the figure.
        "outcome": {
            k: float(np.average([v for _, v in rows], weights=[n for n, _ in rows]))
            for k, rows in outcomes.items()
            if rows
        },
        "calls": [asdict(c) for c in recorder.calls],
    }


def compared(site: str, sites: list[str]) -> bool:
    """Whether ``site`` ("unified.arms", ...) is one where the arms' optimisers differ."""
    return site.split(".")[0] in sites


def summarise(passes: list[dict[str, Any]], sites: list[str]) -> dict[str, Any]:
    """Medians (and ranges) over one arm's passes, the optimiser's figures summed over the
    compared sites; whether the results repeated."""

    def spread(values: list[float]) -> dict[str, float]:
        return {"median": statistics.median(values), "min": min(values), "max": max(values)}

    def optimiser_s(key: str) -> dict[str, float]:
        return spread(
            [sum(s[key] for n, s in p["sites"].items() if compared(n, sites)) for p in passes]
        )

    finals = [[c["value"] for c in p["calls"]] for p in passes]
    return {
        "passes": len(passes),
        "wall_s": spread([p["wall_s"] for p in passes]),
        "cpu_s": spread([p["cpu_s"] for p in passes]),
        "optimiser_wall_s": optimiser_s("wall_s"),
        "optimiser_cpu_s": optimiser_s("cpu_s"),
        "optimiser_own_wall_s": optimiser_s("own_wall_s"),
        "optimiser_own_cpu_s": optimiser_s("own_cpu_s"),
        "sites": {
            name: {k: s[k] for k in ("calls", "evaluations", "start_per_frame", "value_per_frame")}
            for name, s in passes[0]["sites"].items()
        },
        "outcome": passes[0]["outcome"],
        "repeatable": all(f == finals[0] for f in finals),
        "scipy_messages": sorted(
            {c["scipy_message"] for c in passes[0]["calls"] if c["scipy_message"]}
        ),
    }


def table(summary: dict[str, dict[str, dict[str, Any]]], sites: list[str]) -> str:
    """Markdown: one row per workload and optimiser."""

    def s(x: dict[str, float]) -> str:
        return f"{x['median']:.2f} ({x['min']:.2f}–{x['max']:.2f})"

    names = sorted(
        {n for w in summary.values() for a in w.values() for n in a["sites"] if compared(n, sites)}
    )
    short = " / ".join(n.removeprefix("unified.") for n in names)
    lines = [
        "| workload | optimiser | wall s | CPU s | L-BFGS wall s | L-BFGS CPU s "
        f"| L-BFGS CPU s outside the objective | evaluations {short} "
        f"| final objective per frame {short} | hand 2D px | true wrist mm "
        "| true fingertip mm |",
        "|---|---|" + "---:|" * 10,
    ]
    for workload, arms in summary.items():
        for arm, r in arms.items():
            label = "scipy L-BFGS-B" if arm == "scipy" else "ours (torch port)"
            cells = [workload, label]
            cells += [s(r[k]) for k in ("wall_s", "cpu_s", "optimiser_wall_s")]
            cells += [s(r[k]) for k in ("optimiser_cpu_s", "optimiser_own_cpu_s")]
            cells.append(" / ".join(str(r["sites"][n]["evaluations"]) for n in names))
            cells.append(" / ".join(f"{r['sites'][n]['value_per_frame']:.6g}" for n in names))
            cells += [f"{r['outcome'].get(k, float('nan')):.3f}" for k in OUTCOME_KEYS]
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> None:
    """Run both optimisers on the workloads in alternation; print the table, write JSON.

    Measured (2-core machine, 2026-12-24, load average 5.4–5.6 so wall times are about
    twice the CPU times; scipy 1.17.1, numpy 2.3.5; ``benchmarks/results/lbfgs.json``, 5
    passes of each; the figure ``retarget_framework/lbfgs.py`` refers to):

    - demo, 16 sequences, 1,552 frames: CPU 7.4 s with the port, 8.8 s with scipy's
      L-BFGS-B (+19 %; wall 15.4 s and 19.4 s), of which the optimiser itself, outside
      the objective, 1.6 s and 3.0 s over the same 6,400 iterations (0.25 and 0.46 ms
      each; in a profile the difference is L-BFGS-B's compiled core, ``setulb``, which
      runs its machinery for bounds (Cauchy point, subspace minimisation) with none set,
      not scipy's Python wrapper);
      evaluations 3,331 / 3,299 (arms / hands stage) and 3,306 / 3,302; final objective
      per frame 14.5902 / 49.369 and 14.5902 / 49.361; hand 2D error 2.832 px both, true
      wrist error 25.79 and 25.80 mm, fingertip 26.15 and 26.16 mm;
    - ``football_holistic.pose`` (62 frames): CPU 0.31 s and 0.37 s; final objective per
      frame 4.0389 / 28.718 and 4.0388 / 28.726; hand 2D error 1.418 and 1.419 px;
    - with scipy in the rig's fit too (``--sites unified,fit``, 3 passes, load average
      ~7): demo CPU 7.8 s and 9.5 s, the fit's final objective 3,079.9 and 3,080.6 mm²
      (squared landmark error summed per frame, averaged), the true errors again equal
      to 0.01 mm.

    The final objectives and errors were the same in every pass of each optimiser.
    """
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sequences", default="all", help="demo sequences (comma-separated)")
    parser.add_argument("--pose", default=str(DEFAULT_POSE), help=".pose files (comma-separated)")
    parser.add_argument("--sites", default="unified", help=f"where scipy runs: {','.join(SITES)}")
    parser.add_argument("--warmup", type=int, default=1, help="untimed rounds (one sequence)")
    parser.add_argument("--repeats", type=int, default=5, help="timed passes of each arm")
    parser.add_argument("--quick", action="store_true", help="2 demo sequences, one pass each")
    parser.add_argument("--out", type=Path, default=None, help="write the results as JSON")
    args = parser.parse_args()
    sites = args.sites.split(",")
    unknown = set(sites) - set(SITES)
    if unknown:
        parser.error(f"--sites: unknown {sorted(unknown)}; valid: {', '.join(SITES)}")
    if args.quick:
        args.sequences, args.repeats = ",".join(QUICK_SEQUENCES), 1
    names = (
        DemoObserver(sequence="all").sequences()
        if args.sequences == "all"
        else args.sequences.split(",")
    )
    poses = [Path(p) for p in args.pose.split(",") if p]
    data = workloads(names, poses)
    machine = {**machine_info(), "scipy": scipy.__version__, "numpy": np.__version__}
    for _ in range(args.warmup):  # kernels loaded or compiled, scipy's first call
        for arm in ARMS:
            run_pass(arm, sites, data["demo"][:1])
    passes: dict[str, dict[str, list[dict[str, Any]]]] = {w: {a: [] for a in ARMS} for w in data}
    for _ in range(args.repeats):
        for arm in ARMS:  # A B A B ...
            for workload, observations in data.items():
                passes[workload][arm].append(run_pass(arm, sites, observations))
    summary = {w: {a: summarise(p, sites) for a, p in arms.items()} for w, arms in passes.items()}
    for by_arm in passes.values():  # the calls repeat (``repeatable``): the first pass's
        for runs in by_arm.values():
            for run in runs[1:]:
                del run["calls"]
    frames = {w: sum(o.frames for o in obs) for w, obs in data.items()}
    print(
        f"unified reconstruction (rig, default options); {os.cpu_count()} cores, load "
        f"average {machine['load_average'][0]:.1f} at the start, "
        f"{os.getloadavg()[0]:.1f} at the end; {args.repeats} passes of each optimiser, "
        "alternating; medians (range)"
    )
    print(", ".join(f"{w}: {len(data[w])} sequences, {frames[w]} frames" for w in data))
    print(table(summary, sites))
    for workload, results in summary.items():
        for arm, r in results.items():
            if not r["repeatable"]:
                print(f"note: {workload}/{arm}: the final objectives differ between passes")
            if r["scipy_messages"]:
                print(f"{workload}/{arm}: scipy stopped with: {'; '.join(r['scipy_messages'])}")
    if args.out is not None:
        result = {
            "machine": {**machine, "load_average_at_end": os.getloadavg()},
            "settings": {
                "sequences": names,
                "pose": [str(p) for p in poses],
                "sites": sites,
                "warmup": args.warmup,
                "repeats": args.repeats,
                "scipy_maxls": SCIPY_MAXLS,
            },
            "frames": frames,
            "table": table(summary, sites),
            "summary": summary,
            "passes": passes,
        }
        args.out.write_text(json.dumps(result, indent=2) + "\n")


if __name__ == "__main__":
    main()
