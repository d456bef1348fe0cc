"""Reading a sweep: its jobs, their overrides and records, merged into variants."""

from __future__ import annotations

import sys
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from retarget_framework.errors import InputError
from retarget_framework.io import (
    INCOMPLETE_MARKER,
    loads_json,
    sequence_folder,
)
from retarget_framework.report.labels import (
    DEFAULT_MARGIN_M,
    SEQUENCE_KEYS,
    KnownComparison,
    comparisons_of,
    normalise_value,
)


# -- loading ---------------------------------------------------------------------------------
@dataclass
class Variant:
    """Jobs of a sweep with the same overrides (apart from the sequence selection)."""

    overrides: dict[str, str]  # normalised key -> value
    jobs: list[Path] = field(default_factory=list)
    sequences: dict[str, dict[str, Any]] = field(default_factory=dict)  # name -> metrics
    sequence_dirs: dict[str, Path] = field(default_factory=dict)
    margin_m: float = DEFAULT_MARGIN_M
    notes: list[str] = field(default_factory=list)
    comparisons: list[KnownComparison] = field(default_factory=list)  # its config declares

    def label(self, keys: Iterable[str]) -> str:
        parts = [f"{k}={self.overrides.get(k, '<default>')}" for k in keys]
        return ", ".join(parts) if parts else "(single configuration)"


def parse_overrides(lines: Sequence[str]) -> dict[str, str]:
    """Hydra override strings -> {key: value}, ``+``/``++`` prefixes dropped.

    Deletions (``~key``) are kept as ``{"~key": ""}`` so they still distinguish variants.
    """
    out: dict[str, str] = {}
    for line in lines:
        text = str(line).strip()
        if text.startswith("~"):
            out[text.split("=", 1)[0]] = ""
            continue
        key, sep, value = text.lstrip("+").partition("=")
        if not sep:
            continue
        if key.startswith("hydra.") or key.startswith("hydra/"):
            continue
        out[key] = normalise_value(value)
    return out


def _job_dirs(sweep_dir: Path) -> list[Path]:
    if (sweep_dir / "summary.json").is_file():
        return [sweep_dir]
    found = sorted(
        {p.parent for p in sweep_dir.glob("*/summary.json")}
        | {p.parent for p in sweep_dir.glob("*/*/summary.json")}
    )

    def order(path: Path) -> tuple[int, str]:
        rel = path.relative_to(sweep_dir).parts[0]
        return (int(rel), str(path)) if rel.isdigit() else (sys.maxsize, str(path))

    return sorted(found, key=order)


@dataclass(frozen=True)
class SkippedJob:
    """A job of the sweep with no ``summary.json``: not in any table."""

    path: Path
    reason: str


def skipped_jobs(sweep_dir: Path) -> list[SkippedJob]:
    """The sweep's job directories that hold no finished result, with why: unfinished
    (its ``INCOMPLETE`` marker, which names the sequences it completed) or failed (a job
    directory without a summary or a marker). A job is a numbered sub-directory or one
    holding a Hydra record or a marker."""
    sweep_dir = Path(sweep_dir)
    if (sweep_dir / "summary.json").is_file() or not sweep_dir.is_dir():
        return []
    out = []
    for child in sorted(
        sweep_dir.iterdir(), key=lambda p: (not p.name.isdigit(), len(p.name), p.name)
    ):
        if not child.is_dir() or (child / "summary.json").is_file():
            continue
        if any(child.glob("*/summary.json")):
            continue  # a job whose summary lies one level down
        marker = child / INCOMPLETE_MARKER
        if marker.is_file():
            try:
                first = marker.read_text(errors="replace").strip().splitlines()[0]
            except (OSError, IndexError):
                first = "its INCOMPLETE marker is unreadable"
            out.append(SkippedJob(child, f"unfinished: {first}"))
        elif child.name.isdigit() or (child / ".hydra").is_dir():
            out.append(SkippedJob(child, "failed or still running: no summary.json, no marker"))
    return out


def _load_json(path: Path) -> Any:
    try:
        return loads_json(path.read_text())
    except (OSError, ValueError) as exc:
        raise InputError(f"cannot read {path}: {exc}") from exc


def _sequence_folder(name: str, directories: Any) -> str:
    """A sequence's folder in its job: as ``summary.json`` records it, or by the writer's
    rule for summaries from before the record (a recorded folder that is not one safe
    path component is not followed)."""
    folder = directories.get(name) if isinstance(directories, dict) else None
    if isinstance(folder, str) and sequence_folder(folder) == folder:
        return folder
    return sequence_folder(name)


def _job_config(job: Path) -> tuple[dict[str, str], float, list[KnownComparison]]:
    """(overrides, clearance margin [m], declared comparisons) of a job from its ``.hydra``
    directory."""
    from omegaconf import OmegaConf

    overrides: dict[str, str] = {}
    margin = DEFAULT_MARGIN_M
    comparisons: list[KnownComparison] = []
    hydra_dir = job / ".hydra"
    if not hydra_dir.is_dir():
        hydra_dir = job.parent / ".hydra"  # a job whose summary lies one level down
    overrides_file = hydra_dir / "overrides.yaml"
    if overrides_file.is_file():
        loaded = OmegaConf.to_container(OmegaConf.load(overrides_file))
        if not isinstance(loaded, list):
            raise InputError(f"{overrides_file} should hold a list of override strings")
        overrides = parse_overrides([str(x) for x in loaded])
    config_file = hydra_dir / "config.yaml"
    if config_file.is_file():
        cfg = OmegaConf.load(config_file)
        value = OmegaConf.select(cfg, "validator.margin_m", default=None)
        if value is not None:
            margin = float(value)
        comparisons = comparisons_of(cfg, str(config_file))
    return overrides, margin, comparisons


def load_sweep(sweep_dir: Path) -> list[Variant]:
    """The variants of a sweep (or of one run directory), jobs in job-number order."""
    sweep_dir = Path(sweep_dir)
    if sweep_dir.exists() and not sweep_dir.is_dir():
        raise InputError(
            f"{sweep_dir} is a file, not a sweep directory: give the directory `retarget -m` "
            "wrote (hydra.sweep.dir, default multirun/<date>/<time>) or one run's directory"
        )
    if not sweep_dir.is_dir():
        raise InputError(f"sweep directory {sweep_dir} does not exist")
    jobs = _job_dirs(sweep_dir)
    if not jobs:
        raise InputError(
            f"{sweep_dir} holds no finished job: expected <job>/summary.json (a `retarget -m` "
            "sweep directory) or summary.json (one run); unfinished jobs have an INCOMPLETE file"
        )
    variants: dict[tuple[tuple[str, str], ...], Variant] = {}
    for job in jobs:
        overrides, margin, comparisons = _job_config(job)
        variant_keys = {k: v for k, v in overrides.items() if k not in SEQUENCE_KEYS}
        key = tuple(sorted(variant_keys.items()))
        variant = variants.setdefault(key, Variant(overrides=variant_keys, margin_m=margin))
        variant.comparisons += [c for c in comparisons if c not in variant.comparisons]
        variant.jobs.append(job)
        summary = _load_json(job / "summary.json")
        sequences = summary.get("sequences") if isinstance(summary, dict) else None
        if not isinstance(sequences, dict):
            raise InputError(f"{job / 'summary.json'} has no 'sequences' object")
        directories = summary.get("directories")
        for name, metrics in sequences.items():
            if name in variant.sequences:
                variant.notes.append(
                    f"sequence {name!r} ran twice for {variant.label(variant_keys)}; "
                    f"kept {variant.sequence_dirs[name].parent}, ignored {job}"
                )
                continue
            variant.sequences[name] = metrics
            variant.sequence_dirs[name] = job / _sequence_folder(name, directories)
    return list(variants.values())


def swept_keys(variants: Sequence[Variant]) -> list[str]:
    """Override keys whose value differs between variants, in first-seen order."""
    keys: list[str] = []
    for v in variants:
        keys.extend(k for k in v.overrides if k not in keys)
    return [k for k in keys if len({v.overrides.get(k) for v in variants}) > 1]
