"""The command line before Hydra (retarget_framework/arguments.py): each bad command line
refused with one line naming what is wrong and what is valid."""

from __future__ import annotations

from pathlib import Path

import pytest
from cli_commands import RETARGET, run_command

from retarget_framework.errors import ConfigError, InputError


def test_a_path_split_by_the_shell_is_named_with_the_quoting(tmp_path: Path) -> None:
    """An unquoted path with a space becomes two words; Hydra said "mismatched input ...
    expecting ID". Quoted as one word, the same path runs (Hydra takes inner spaces)."""
    out = run_command(*RETARGET, "+robot=haier_s01", "+solver=batched", "observer=pose_file",
               f"observer.path={tmp_path}/my", "clip.pose")  # fmt: skip
    assert out.returncode == 2 and "Traceback" not in out.stderr
    assert "'clip.pose' is not an override (key=value)" in out.stderr
    assert f'"observer.path={tmp_path}/my clip.pose"' in out.stderr
    from retarget_framework.arguments import check_bare_words

    check_bare_words(["~sinks.plots", "--cfg", "job", "-m", "filter=none"])  # not bare words


def test_valid_appends_pass_the_typo_check() -> None:
    from retarget_framework.arguments import check_appended
    from retarget_framework.plugins import register_configs

    register_configs()
    check_appended(
        [
            "+robot=haier_s01",
            "+solver=placo",
            "+experiment=ablation_palm",
            "+observer@observer.sources.body=sam3d_body",
            "+solver.new_option=1",
            "++anything=1",
            "+hydra.job.env_set.X=1",
        ]
    )


def test_a_missing_or_empty_input_is_refused_before_any_plugin_loads(tmp_path: Path) -> None:
    """Exit 1 naming the path, no results directory, and no plugin imported (the early
    check runs before registration: `benchmarks/refusal.py` measures the time)."""
    empty = tmp_path / "empty.mp4"
    empty.write_bytes(b"")
    for path, reason in ((empty, "the file is empty (0 bytes)"), (tmp_path / "no.mp4", "no such")):
        out_dir = tmp_path / f"run-{path.name}"
        out = run_command(*RETARGET, "+robot=haier_s01", "+solver=placo", "observer=video",
                   f"observer.path={path}", f"output.dir={out_dir}")  # fmt: skip
        assert out.returncode == 1 and "Traceback" not in out.stderr
        assert f"observer.path='{path}'" in out.stderr and reason in out.stderr
        assert not out_dir.exists()
    from retarget_framework.arguments import check_input_path

    check_input_path([f"observer.path={tmp_path}"])  # a folder (pose_file reads folders)
    check_input_path(["-m", f"observer.path={empty},{empty}"])  # sweeps: the observers check
    with pytest.raises(InputError, match="empty"):
        check_input_path([f"++observer.path={empty}"])


def test_a_valid_sweep_passes_the_check_without_running() -> None:
    from retarget_framework.arguments import check_sweep
    from retarget_framework.plugins import register_configs

    register_configs()
    check_sweep(["-m", "+robot=haier_s01", "+solver=placo", "solver.continuity=none,viterbi",
                 "hands=handshape,none", "filter.sigma_frames=range(1,3)",
                 "+experiment=ablation_palm", "hydra.sweep.dir=/nonexistent"])  # fmt: skip
    with pytest.raises(ConfigError, match="max_iteration"):  # a fixed option's typo
        check_sweep(["-m", "+robot=haier_s01", "+solver=placo", "solver.max_iteration=3"])
    # filter=none has no sigma: that job of the sweep would fail, so the check does.
    with pytest.raises(ConfigError, match="sigma_frames"):
        check_sweep(["-m", "+robot=haier_s01", "+solver=placo", "filter=gaussian,none",
                     "filter.sigma_frames=1.0"])  # fmt: skip


def test_a_sweep_over_conditioning_lists_and_metric_families_is_checked() -> None:
    from retarget_framework.arguments import check_sweep
    from retarget_framework.plugins import register_configs

    register_configs()
    check_sweep(["-m", "+robot=haier_s01", "+solver=batched",
                 "conditioning=[clearance,filter],[filter,[limits,clearance]]",
                 "metrics.roundtrip.detector.jump=0.3,0.4"])  # fmt: skip
    with pytest.raises(ConfigError, match=r"conditioning=\[filter,smooth\].*'smooth' is not"):
        check_sweep(["-m", "+robot=haier_s01", "+solver=batched",
                     "conditioning=[filter],[filter,smooth]"])  # fmt: skip
