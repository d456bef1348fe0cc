"""retarget-report: the bootstrap on cases with known answers, sweep discovery and pairing,
and the written tables, on synthetic sweep directories (no pipeline runs)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from retarget_framework.errors import InputError
from retarget_framework.report import (
    BootstrapSettings,
    bootstrap_ci,
    build_report,
    find_comparisons,
    load_sweep,
    main,
    parse_overrides,
    swept_keys,
)

ROW_KEYS = {
    "comparison",
    "metric",
    "n",
    "baseline_mean",
    "variant_mean",
    "mean_diff",
    "ci_low",
    "ci_high",
}
# The statistics tests use 3-sequence sweeps: min_n=1 lets them reach the interval.
FAST = BootstrapSettings(resamples=2_000, seed=0, min_n=1)


def test_identical_runs_give_a_zero_width_interval_at_zero() -> None:
    assert bootstrap_ci(np.zeros(16)) == (0.0, 0.0)


def test_a_constant_shift_gives_that_shift() -> None:
    low, high = bootstrap_ci(np.full(16, 2.5))
    assert low == pytest.approx(2.5, abs=1e-12) and high == pytest.approx(2.5, abs=1e-12)


def test_interval_matches_the_sampling_distribution_of_the_mean(rng) -> None:
    # For n large the bootstrap distribution of the mean is ~ N(mean, s²/n): the 95%
    # interval is mean ± 1.96 s/√n within Monte-Carlo error.
    d = rng.normal(1.0, 2.0, size=400)
    low, high = bootstrap_ci(d, resamples=20_000, seed=1)
    half = 1.959964 * d.std(ddof=0) / np.sqrt(d.size)
    assert low == pytest.approx(d.mean() - half, abs=0.02)
    assert high == pytest.approx(d.mean() + half, abs=0.02)


def test_bootstrap_is_deterministic_for_a_seed_and_varies_with_it(rng) -> None:
    d = rng.normal(size=16)
    assert bootstrap_ci(d, seed=3) == bootstrap_ci(d, seed=3)
    assert bootstrap_ci(d, seed=3) != bootstrap_ci(d, seed=4)


def test_bootstrap_rejects_empty_or_nan_input() -> None:
    with pytest.raises(InputError):
        bootstrap_ci(np.array([]))
    with pytest.raises(InputError):
        bootstrap_ci(np.array([1.0, np.nan]))


def test_parse_overrides_normalises_prefixes_and_booleans() -> None:
    parsed = parse_overrides(
        [
            "+robot=haier_s01",
            "++solver=placo",
            "targets.bilateral=False",
            "hydra.job.num=3",
            "~validator",
        ]
    )
    assert parsed == {
        "robot": "haier_s01",
        "solver": "placo",
        "targets.bilateral": "false",
        "~validator": "",
    }


def _job(root: Path, num: int, overrides: list[str], sequences: dict[str, dict]) -> None:
    job = root / str(num)
    (job / ".hydra").mkdir(parents=True)
    (job / ".hydra" / "overrides.yaml").write_text("".join(f"- {o}\n" for o in overrides))
    (job / "summary.json").write_text(json.dumps({"sequences": sequences}))


def _metrics(palm: float, forearm: float, agree: float = float("nan")) -> dict:
    return {
        "frames": 90,
        "timing.ik_s": 1.0,
        "retarget.palm_deg_mean": palm,
        "retarget.forearm_deg_mean": forearm,
        "retarget.height_order_agreement": agree,
        "validation.finite": 1.0,
        "validation.joint_limit_violations": 0,
        "validation.min_clearance_m": 0.1,
    }


COMMON = ["+robot=haier_s01", "+solver=placo", "+experiment=ablation_palm"]


def _palm_sweep(root: Path, shift: float = 3.0) -> dict[str, float]:
    baseline = {"a": 10.0, "b": 12.0, "c": 9.0}
    _job(
        root,
        0,
        [*COMMON, "targets.palm_calibration=False"],
        {s: _metrics(p, 5.0, 0.5) for s, p in baseline.items()},
    )
    _job(
        root,
        1,
        [*COMMON, "targets.palm_calibration=True"],
        {s: _metrics(p - shift, 5.0, 1.0) for s, p in baseline.items()},
    )
    return baseline


def test_a_constant_improvement_is_reported_exactly_with_sign(tmp_path: Path) -> None:
    _palm_sweep(tmp_path, shift=3.0)
    report = build_report(tmp_path, FAST)
    (comparison,) = report.comparisons
    assert comparison.name == "Palm calibration"
    rows = {r["metric"]: r for r in comparison.rows}
    palm = rows["retarget.palm_deg_mean"]
    assert set(palm) == ROW_KEYS and palm["n"] == 3
    # Lower error is better: the improvement is baseline - variant = +3.
    assert palm["mean_diff"] == pytest.approx(3.0) and palm["ci_low"] == pytest.approx(3.0)
    assert palm["baseline_mean"] == pytest.approx(31 / 3)
    # Higher agreement is better: +0.5.
    assert rows["retarget.height_order_agreement"]["mean_diff"] == pytest.approx(0.5)
    # Unchanged metrics give zero; timing is never compared.
    assert rows["retarget.forearm_deg_mean"]["ci_high"] == 0.0
    assert not any(m.startswith("timing.") or m == "frames" for m in rows)


def test_sequences_are_paired_by_name_and_nan_pairs_dropped(tmp_path: Path) -> None:
    _job(
        tmp_path,
        0,
        ["targets=absolute_position"],
        {"x": _metrics(20.0, 10.0), "y": _metrics(float("nan"), 12.0), "z": _metrics(1.0, 1.0)},
    )
    # The variant ran x and y only, in another order.
    _job(
        tmp_path,
        1,
        ["targets=relative_geometry"],
        {"y": _metrics(5.0, 4.0), "x": _metrics(15.0, 6.0)},
    )
    (comparison,) = build_report(tmp_path, FAST).comparisons
    assert comparison.name == "Relative geometry"
    rows = {r["metric"]: r for r in comparison.rows}
    assert rows["retarget.palm_deg_mean"]["n"] == 1  # y is NaN on one side, z unpaired
    assert rows["retarget.palm_deg_mean"]["mean_diff"] == pytest.approx(5.0)
    assert rows["retarget.forearm_deg_mean"]["n"] == 2
    assert rows["retarget.forearm_deg_mean"]["mean_diff"] == pytest.approx(6.0)


def test_jobs_split_by_sequence_merge_into_one_variant(tmp_path: Path) -> None:
    for num, (value, seq) in enumerate(
        [("none", "a"), ("none", "b"), ("gaussian", "a"), ("gaussian", "b")]
    ):
        _job(tmp_path, num, [f"filter={value}", f"observer.sequence={seq}"], {seq: _metrics(1, 1)})
    variants = load_sweep(tmp_path)
    assert [sorted(v.sequences) for v in variants] == [["a", "b"], ["a", "b"]]
    assert swept_keys(variants) == ["filter"]
    (comparison,) = find_comparisons(variants)
    assert comparison.name == "Gaussian conditioning"


def test_sequence_folders_come_from_the_summary_or_the_naming_rule(tmp_path: Path) -> None:
    """Per-frame traces are read from each sequence's own folder: the one summary.json
    records, or for a summary without the record the writer's rule (a recorded folder
    that would leave the job is not followed)."""
    job = tmp_path / "0"
    job.mkdir()
    sequences = {name: _metrics(1, 1) for name in ("日本", "中国", "thank you", "person")}
    directories = {"日本": "_-cf2abf0c5be3", "中国": "../elsewhere"}
    (job / "summary.json").write_text(
        json.dumps({"sequences": sequences, "directories": directories})
    )
    (variant,) = load_sweep(tmp_path)
    assert {n: d.relative_to(job).as_posix() for n, d in variant.sequence_dirs.items()} == {
        "日本": "_-cf2abf0c5be3",
        "中国": "_-f0e9521611bb",
        "thank you": "thank_you-844347e54f00",
        "person": "person",
    }


def test_crossed_sweeps_compare_within_each_context(tmp_path: Path) -> None:
    num = 0
    for solver in ("placo", "pinocchio"):
        for value in ("false", "true"):
            _job(
                tmp_path,
                num,
                [f"+solver={solver}", f"targets.bilateral={value}"],
                {"a": _metrics(1, 1, 0.5 if value == "false" else 1.0)},
            )
            num += 1
    names = sorted(c.name for c in find_comparisons(load_sweep(tmp_path)))
    assert "Bilateral relation (solver=placo)" in names
    assert "Bilateral relation (solver=pinocchio)" in names
    # The other swept key is compared too, within each bilateral setting.
    assert "solver: placo → pinocchio (targets.bilateral=false)" in names


def test_unknown_sweeps_compare_against_the_first_value(tmp_path: Path) -> None:
    for num, sigma in enumerate(("1.25", "2.0", "3.0")):
        _job(tmp_path, num, [f"filter.sigma={sigma}"], {"a": _metrics(1, 1)})
    names = [c.name for c in find_comparisons(load_sweep(tmp_path))]
    assert names == ["filter.sigma: 1.25 → 2.0", "filter.sigma: 1.25 → 3.0"]


def test_a_jobs_recorded_preset_names_its_comparison(tmp_path: Path) -> None:
    """A third party's preset (not installed here) declares its comparison in the jobs'
    configs: the report takes its name, baseline and headline from there."""
    declared = """experiment:
  comparisons:
    wider_kernel:
      name: Wider kernel
      key: filter.sigma
      baseline: "3.0"
      variant: "1.25"
      table: III
      headline: [retarget.palm_deg_mean]
"""
    for num, sigma in enumerate(("1.25", "3.0")):
        _job(tmp_path, num, [f"filter.sigma={sigma}"], {"a": _metrics(1 + num, 1)})
        (tmp_path / str(num) / ".hydra" / "config.yaml").write_text(declared)
    (comparison,) = find_comparisons(load_sweep(tmp_path))
    assert comparison.name == "Wider kernel"
    assert comparison.baseline.overrides["filter.sigma"] == "3.0"
    assert comparison.headline == ("retarget.palm_deg_mean",) and comparison.table == "III"


def test_cli_writes_markdown_json_and_plots(tmp_path: Path, capsys) -> None:
    _palm_sweep(tmp_path)
    main([str(tmp_path), "--resamples", "500", "--min-n", "1"])
    rows = json.loads((tmp_path / "report.json").read_text())
    assert rows and all(set(r) == ROW_KEYS for r in rows)
    md = (tmp_path / "report.md").read_text()
    assert "## Table II" in md and "| Palm calibration | Palm error (°) | 3 |" in md
    assert "## Simulation validation" in md and "## Per-sequence metrics" in md
    assert (tmp_path / "paired_palm_calibration.png").stat().st_size > 1000
    assert "report.md" in capsys.readouterr().out


def test_a_directory_without_jobs_is_a_clear_error(tmp_path: Path, capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        main([str(tmp_path)])
    assert exc.value.code == 1  # an input error: 2 is for usage (options)
    assert "summary.json" in capsys.readouterr().err


def _strict(text: str) -> object:
    def refuse(constant: str) -> float:
        raise ValueError(f"not JSON: {constant}")

    return json.loads(text, parse_constant=refuse)


def test_too_few_paired_sequences_get_no_interval(tmp_path: Path, capsys) -> None:
    """3 paired sequences < the default --min-n 5: the means are reported, no paired
    difference and no interval (a bootstrap over 1 sequence gave "3.157 [3.157, 3.157]")."""
    _palm_sweep(tmp_path, shift=3.0)
    main([str(tmp_path)])  # plots too: a refused row has no interval to draw
    rows = {r["metric"]: r for r in _strict((tmp_path / "report.json").read_text())}
    palm = rows["retarget.palm_deg_mean"]
    assert palm["n"] == 3 and palm["refused"] == "n = 3 < --min-n 5"
    assert palm["mean_diff"] is None and palm["ci_low"] is None and palm["ci_high"] is None
    assert palm["baseline_mean"] == pytest.approx(31 / 3)
    md = (tmp_path / "report.md").read_text()
    assert "no interval (n = 3 < --min-n 5)" in md
    assert "fewer than 5 paired sequences" in md and "[3.000, 3.000]" not in md


def test_intervals_from_small_n_are_marked(tmp_path: Path) -> None:
    baseline = {name: 10.0 + i for i, name in enumerate("abcdef")}
    for num, (value, shift) in enumerate([("False", 0.0), ("True", 2.0)]):
        _job(
            tmp_path,
            num,
            [*COMMON, f"targets.palm_calibration={value}"],
            {s: _metrics(p - shift, 5.0) for s, p in baseline.items()},
        )
    main([str(tmp_path), "--no-plots", "--resamples", "500"])
    md = (tmp_path / "report.md").read_text()
    assert (
        "| Palm calibration | Palm error (°) | 6 | 12.500 | 10.500 | 2.000 [2.000, 2.000] ‡ |" in md
    )
    assert "‡ " in md and "fewer than 10 paired sequences" in md


def test_unfinished_and_failed_jobs_are_named(tmp_path: Path, capsys) -> None:
    _palm_sweep(tmp_path)
    stopped = tmp_path / "2"
    (stopped / ".hydra").mkdir(parents=True)
    (stopped / "INCOMPLETE").write_text(
        "this run stopped before it finished; complete sequences: a\n"
    )
    (tmp_path / "3" / ".hydra").mkdir(parents=True)
    main([str(tmp_path), "--no-plots", "--min-n", "1"])
    err = capsys.readouterr().err
    assert f"warning: skipped job {stopped}: unfinished: this run stopped" in err
    assert "3: failed or still running: no summary.json, no marker" in err
    md = (tmp_path / "report.md").read_text()
    assert "**2 job(s) skipped**" in md
    assert "- `2`: unfinished: this run stopped before it finished; complete sequences: a" in md


def test_a_file_is_not_taken_for_a_missing_sweep(tmp_path: Path, capsys) -> None:
    path = tmp_path / "summary.txt"
    path.write_text("not a sweep")
    with pytest.raises(SystemExit) as exc:
        main([str(path)])
    assert exc.value.code == 1
    assert "is a file, not a sweep directory" in capsys.readouterr().err
