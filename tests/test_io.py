"""Atomic output: old content survives a failed write, no temporary file is left behind."""

from __future__ import annotations

import ast
import json
import math
import os
import threading
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from retarget_framework.errors import RetargetError
from retarget_framework.io import (
    TEMP_SUFFIX,
    OutputError,
    atomic_path,
    atomic_save_npz,
    atomic_write_bytes,
    atomic_write_json,
    atomic_write_text,
    claim_run_dir,
    loads_json,
)


def _leftovers(directory: Path) -> list[Path]:
    return [p for p in directory.iterdir() if p.name.endswith(TEMP_SUFFIX)]


def test_write_text_and_bytes_replace_content(tmp_path: Path) -> None:
    path = tmp_path / "a.txt"
    atomic_write_text(path, "first\n")
    atomic_write_text(path, "second\r\n")
    assert path.read_bytes() == b"second\r\n"  # no newline translation
    atomic_write_bytes(path, b"\x00\x01")
    assert path.read_bytes() == b"\x00\x01"
    assert _leftovers(tmp_path) == []


def test_written_file_has_umask_permissions_not_mkstemp_0600(tmp_path: Path) -> None:
    reference = tmp_path / "plain.txt"
    reference.write_text("x")
    path = atomic_write_text(tmp_path / "atomic.txt", "x")
    assert (path.stat().st_mode & 0o777) == (reference.stat().st_mode & 0o777)


@pytest.mark.parametrize("error", [RuntimeError("boom"), KeyboardInterrupt()])
def test_failed_writer_leaves_old_file_and_no_temp(tmp_path: Path, error: BaseException) -> None:
    path = tmp_path / "metrics.json"
    path.write_text('{"old": 1}')
    with pytest.raises(type(error)), atomic_path(path) as tmp:
        with open(tmp, "w") as f:
            f.write('{"new": ')  # half-written
            f.flush()
        raise error
    assert json.loads(path.read_text()) == {"old": 1}
    assert _leftovers(tmp_path) == []
    assert sorted(p.name for p in tmp_path.iterdir()) == ["metrics.json"]


def test_interrupt_inside_numpy_writer_keeps_old_npz(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = tmp_path / "trajectory.npz"
    atomic_save_npz(path, q=np.zeros((2, 2)))

    def interrupted(*args: object, **kwargs: object) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(np.lib.format, "write_array", interrupted)
    with pytest.raises(KeyboardInterrupt):
        atomic_save_npz(path, q=np.ones((3, 3)))
    with np.load(path, allow_pickle=False) as data:
        np.testing.assert_array_equal(data["q"], np.zeros((2, 2)))
    assert _leftovers(tmp_path) == []


def test_atomic_path_renames_on_success(tmp_path: Path) -> None:
    path = tmp_path / "out.bin"
    with atomic_path(path) as tmp:
        assert tmp.parent == tmp_path and tmp != path
        tmp.write_bytes(b"done")
        assert not path.exists()  # nothing visible until the block succeeds
    assert path.read_bytes() == b"done"
    assert _leftovers(tmp_path) == []


def test_npz_keeps_suffix_and_loads_without_pickle(tmp_path: Path) -> None:
    path = atomic_save_npz(tmp_path / "x.npz", a=np.arange(3.0), names=np.array(["l", "r"]))
    assert path == tmp_path / "x.npz" and path.is_file()
    assert not (tmp_path / "x.npz.npz").exists()
    with np.load(path, allow_pickle=False) as data:
        assert data["names"].dtype.kind == "U"
        np.testing.assert_array_equal(data["a"], np.arange(3.0))


def test_npz_refuses_object_arrays(tmp_path: Path) -> None:
    with pytest.raises(OutputError, match="object dtype"):
        atomic_save_npz(tmp_path / "x.npz", names=np.array(["a", None], dtype=object))
    assert list(tmp_path.iterdir()) == []


def test_missing_directory_is_an_error_naming_the_path(tmp_path: Path) -> None:
    path = tmp_path / "missing" / "a.txt"
    with pytest.raises(RetargetError, match=str(path)):
        atomic_write_text(path, "x")


MARKER = "INCOMPLETE"
RESULTS = ("summary.json", "*/trajectory.npz")


def _claim(base: Path) -> tuple[Path, bool]:
    return claim_run_dir(base, MARKER, RESULTS)


def test_claim_takes_a_new_or_free_directory_and_holds_it_with_the_marker(
    tmp_path: Path,
) -> None:
    base = tmp_path / "a" / "b" / "run"  # parents are created
    assert _claim(base) == (base, True)
    assert (base / MARKER).is_file()
    # Held by a run (its marker), or by a run that died (the marker stays): never shared.
    assert _claim(base) == (tmp_path / "a" / "b" / "run-1", True)
    free = tmp_path / "hydra"
    free.mkdir()
    (free / "cli.log").write_text("Hydra's log, written before the run starts\n")
    assert _claim(free) == (free, False)  # a directory without results is taken as it is


@pytest.mark.parametrize("result", ["summary.json", "person/trajectory.npz"])
def test_claim_never_reuses_a_directory_with_results(tmp_path: Path, result: str) -> None:
    base = tmp_path / "run"
    (base / result).parent.mkdir(parents=True)
    (base / result).write_text("an earlier run's result")
    (tmp_path / "run-1").write_text("a file, not a directory")
    claimed, created = _claim(base)
    assert (claimed, created) == (tmp_path / "run-2", True)
    assert not (base / MARKER).exists()  # the finished directory was not touched
    assert sorted(p.name for p in base.rglob("*")) == sorted(Path(result).parts)


def test_claim_gives_racing_processes_distinct_directories(tmp_path: Path) -> None:
    """Eight claimers released at once on one name: eight directories, one marker each
    (the old look-then-write helper handed an existing empty directory to all of them)."""
    base = tmp_path / "run"
    base.mkdir()
    racers = 8
    barrier = threading.Barrier(racers)

    def claim(_: int) -> Path:
        barrier.wait()
        return _claim(base)[0]

    with ThreadPoolExecutor(racers) as pool:
        claimed = list(pool.map(claim, range(racers)))
    assert len(set(claimed)) == racers
    assert set(claimed) == {base} | {tmp_path / f"run-{i}" for i in range(1, racers)}
    assert all((d / MARKER).is_file() for d in claimed)


def test_claim_names_the_directory_it_cannot_create(tmp_path: Path) -> None:
    (tmp_path / "file").write_text("")
    with pytest.raises(OutputError, match=str(tmp_path / "file")):
        _claim(tmp_path / "file" / "run")


@pytest.mark.skipif(os.geteuid() == 0, reason="root ignores directory permissions")
def test_unwritable_directory_raises_output_error(tmp_path: Path) -> None:
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        with pytest.raises(OutputError, match="locked"):
            atomic_write_text(locked / "a.txt", "x")
    finally:
        locked.chmod(0o700)


def test_npz_is_byte_reproducible(tmp_path: Path) -> None:
    import time

    a = atomic_save_npz(tmp_path / "a.npz", q=np.arange(6.0).reshape(2, 3), names=np.array(["x"]))
    time.sleep(2.1)  # zip time stamps have a 2 s resolution
    b = atomic_save_npz(tmp_path / "b.npz", q=np.arange(6.0).reshape(2, 3), names=np.array(["x"]))
    assert a.read_bytes() == b.read_bytes()


@pytest.mark.parametrize(
    ("name", "expected"),
    [
        ("person", "person"),
        ("../../etc", "_.._etc"),
        ("/abs/path", "_abs_path"),
        ("a b?c", "a_b_c"),
    ],
)
def test_safe_child_stays_inside(tmp_path: Path, name: str, expected: str) -> None:
    from retarget_framework.io import safe_child

    child = safe_child(tmp_path, name)
    assert child.parent == tmp_path.resolve() and child.name == expected


def test_safe_child_rejects_empty_names(tmp_path: Path) -> None:
    from retarget_framework.io import OutputError, safe_child

    with pytest.raises(OutputError, match="no usable characters"):
        safe_child(tmp_path, "...")


@pytest.mark.parametrize("name", ["person", "thank_you", "clip-01.v2", "A.b_c-9"])
def test_a_safe_sequence_name_is_its_own_folder(name: str) -> None:
    from retarget_framework.io import sequence_folder

    assert sequence_folder(name) == name


def test_names_that_sanitise_alike_get_distinct_stable_folders() -> None:
    """Before, ``日本`` and ``中国`` both went to ``_``: the last trajectory overwrote the
    first. The folder is the sanitised name and a hash of the original, the same in every
    run (pinned: readers of earlier runs rely on it)."""
    from retarget_framework.io import sequence_folder

    assert sequence_folder("日本") == "_-cf2abf0c5be3"
    assert sequence_folder("中国") == "_-f0e9521611bb"
    assert sequence_folder("a b") == "a_b-c8687a08aa5d" != sequence_folder("a_b")
    assert sequence_folder("a?b") != sequence_folder("a b")


@pytest.mark.parametrize("name", ["", ".", "..", ".hidden", "../../etc", "x" * 300, "é" * 200])
def test_every_sequence_folder_is_one_safe_component(tmp_path: Path, name: str) -> None:
    from retarget_framework.io import MAX_FOLDER_CHARS, NAME_HASH_CHARS, safe_child, sequence_folder

    folder = sequence_folder(name)
    assert len(folder) <= MAX_FOLDER_CHARS + 1 + NAME_HASH_CHARS
    assert not folder.startswith(".") and "/" not in folder
    assert safe_child(tmp_path, folder) == tmp_path.resolve() / folder
    (tmp_path / folder).mkdir()  # the filesystem takes it


def test_folders_of_one_run_differ_even_up_to_case() -> None:
    """``Person`` and ``person`` are one folder on macOS's and Windows' filesystems."""
    from retarget_framework.io import sequence_folders

    folders = sequence_folders(["person", "Person", "日本", "中国", "_-cf2abf0c5be3"])
    assert folders["person"] == "person" and folders["日本"] == "_-cf2abf0c5be3"
    assert len({f.casefold() for f in folders.values()}) == 5
    assert folders["Person"].startswith("Person-")


def test_a_sequence_listed_twice_is_refused() -> None:
    from retarget_framework.io import sequence_folders

    with pytest.raises(OutputError, match="lists sequence 'clip' twice"):
        sequence_folders(["clip", "other", "clip"])


def _strict_json(text: str) -> Any:
    """Parse RFC 8259 JSON: a bare NaN or Infinity is an error."""
    return json.loads(text, parse_constant=lambda c: (_ for _ in ()).throw(ValueError(c)))


def test_json_writes_undefined_numbers_as_null_at_any_depth(tmp_path: Path) -> None:
    value = {
        "nan": float("nan"),
        "inf": -np.inf,
        "numpy": np.float32("nan"),
        "count": np.int64(3),
        "flag": np.bool_(True),
        "nested": {"rows": [{"ci_low": float("inf"), "n": 2}, (1.5, float("nan"))]},
        "name": "日本",
    }
    path = atomic_write_json(tmp_path / "a.json", value)
    strict = _strict_json(path.read_text(encoding="utf-8"))
    assert strict == {
        "nan": None,
        "inf": None,
        "numpy": None,
        "count": 3,
        "flag": True,
        "nested": {"rows": [{"ci_low": None, "n": 2}, [1.5, None]]},
        "name": "日本",
    }
    back = loads_json(path.read_text(encoding="utf-8"))
    assert math.isnan(back["nan"]) and math.isnan(back["nested"]["rows"][1][1])
    assert back["count"] == 3 and back["nested"]["rows"][0]["n"] == 2


def test_loads_json_still_reads_the_bare_nan_of_older_files() -> None:
    assert math.isnan(loads_json('{"x": NaN}')["x"])


def test_json_that_cannot_be_written_names_the_file_and_leaves_none(tmp_path: Path) -> None:
    path = tmp_path / "metrics.json"
    with pytest.raises(OutputError, match=r"metrics\.json as JSON: .*not JSON serializable"):
        atomic_write_json(path, {"q": np.zeros(2)})
    assert list(tmp_path.iterdir()) == []


# json.dumps calls allowed outside io.json_text, and why: nothing else may write JSON.
JSON_DUMPS_ALLOWED = {
    "retarget_framework/io.py": "json_text itself",
    "plugins/observers/video/cache.py": "the perception cache key: hashed, never written",
}


def test_every_json_the_product_writes_goes_through_the_strict_helper() -> None:
    """A new writer calling ``json.dump(s)`` itself would write bare NaN again."""
    root = Path(__file__).resolve().parents[1]
    calls = []
    for path in sorted([*root.glob("retarget_framework/**/*.py"), *root.glob("plugins/**/*.py")]):
        relative = path.relative_to(root).as_posix()
        if relative.startswith("plugins/robots/g1/build/"):
            continue
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if (
                isinstance(node, ast.Attribute)
                and node.attr in ("dump", "dumps")
                and isinstance(node.value, ast.Name)
                and node.value.id == "json"
            ) or (
                isinstance(node, ast.ImportFrom)
                and node.module == "json"
                and any(a.name in ("dump", "dumps") for a in node.names)
            ):
                calls.append(relative)
    assert sorted(set(calls)) == sorted(JSON_DUMPS_ALLOWED), calls


def test_user_cache_dir_prefers_the_variable_then_xdg(tmp_path: Path, monkeypatch) -> None:
    from retarget_framework.io import user_cache_dir

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert user_cache_dir("thing") == tmp_path / "xdg" / "thing"
    assert (tmp_path / "xdg" / "thing").is_dir()
    monkeypatch.setenv("RETARGET_TEST_CACHE", str(tmp_path / "mine"))
    assert user_cache_dir("thing", env="RETARGET_TEST_CACHE") == tmp_path / "mine"
    # create=False names the place and creates nothing.
    assert user_cache_dir("other", create=False) == tmp_path / "xdg" / "other"
    assert not (tmp_path / "xdg" / "other").exists()


def test_an_unwritable_cache_home_degrades_to_a_temporary_directory(
    tmp_path: Path, monkeypatch, caplog
) -> None:
    """A home that cannot hold a cache (here a path under a file: root ignores permission
    bits) gave chained tracebacks in the G1 plugin; now a warning and a temporary cache."""
    import tempfile

    from retarget_framework.io import user_cache_dir

    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    monkeypatch.setenv("XDG_CACHE_HOME", str(blocker / "cache"))
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path / "tmp"))
    with caplog.at_level("WARNING"):
        path = user_cache_dir("thing")
    assert path == tmp_path / "tmp" / f"retarget-{os.getuid()}" / "thing" and path.is_dir()
    assert "is not writable" in caplog.text and "XDG_CACHE_HOME" in caplog.text
    caplog.clear()
    with caplog.at_level("WARNING"):
        assert user_cache_dir("thing") == path  # asked again (a sink, a worker): said once
    assert "is not writable" not in caplog.text
    monkeypatch.setattr(tempfile, "tempdir", str(blocker / "tmp"))
    with pytest.raises(OutputError, match="no writable cache directory for thing"):
        user_cache_dir("thing")


def test_matplotlib_gets_a_cache_only_where_its_own_config_dir_is_unwritable(
    tmp_path: Path, monkeypatch
) -> None:
    from retarget_framework.io import prepare_matplotlib

    monkeypatch.setenv("MPLCONFIGDIR", "")  # recorded, so the value set below is undone
    monkeypatch.delenv("MPLCONFIGDIR")
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path / "config"))
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    prepare_matplotlib.cache_clear()
    prepare_matplotlib()
    assert "MPLCONFIGDIR" not in os.environ  # writable: the user's matplotlib settings stay
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    monkeypatch.setenv("XDG_CONFIG_HOME", str(blocker / "config"))
    prepare_matplotlib.cache_clear()
    prepare_matplotlib()
    assert os.environ["MPLCONFIGDIR"] == str(tmp_path / "cache" / "retarget-framework/matplotlib")
    prepare_matplotlib.cache_clear()
