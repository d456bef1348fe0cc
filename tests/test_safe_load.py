"""The no-pickle npz loader: plain arrays load, object arrays are refused or decoded by the
restricted unpickler, and a crafted pickle never runs."""

from __future__ import annotations

import io
import pickle
import zipfile
from pathlib import Path

import numpy as np
import pytest

from retarget_framework.errors import InputError
from retarget_framework.safe_load import RestrictedUnpickler, check_plain, load_npz, npz_keys

SAMPLES = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "sam3d_body"


class _WritesMarker:
    """Unpickling this calls ``open(marker, "w")``: a stand-in for arbitrary code."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self) -> tuple[object, tuple[str, str]]:
        return (open, (str(self.marker), "w"))


def _malicious_npz(path: Path, marker: Path) -> Path:
    payload = np.empty(1, dtype=object)
    payload[0] = {"pred_keypoints_3d": np.zeros((70, 3)), "evil": _WritesMarker(marker)}
    np.savez(path, data=payload, plain=np.arange(3))
    return path


def test_plain_archive_round_trips(tmp_path: Path, rng: np.random.Generator) -> None:
    arrays = {"a": rng.normal(size=(4, 3)), "b": np.arange(5, dtype=np.int32), "s": np.array("x")}
    np.savez(tmp_path / "p.npz", **arrays)
    loaded = load_npz(tmp_path / "p.npz")
    assert set(loaded) == set(arrays)
    for key, value in arrays.items():
        np.testing.assert_array_equal(loaded[key], value)
        assert loaded[key].dtype == value.dtype


def test_compressed_and_fortran_archives_load(tmp_path: Path, rng: np.random.Generator) -> None:
    a = np.asfortranarray(rng.normal(size=(3, 5)))
    np.savez_compressed(tmp_path / "c.npz", a=a)
    np.testing.assert_array_equal(load_npz(tmp_path / "c.npz")["a"], a)


@pytest.mark.parametrize("name", [f"img_subj0{i}.npz" for i in range(4)])
def test_real_sam3d_body_files_load_without_pickle(name: str) -> None:
    path = SAMPLES / name
    loaded = load_npz(path)
    with np.load(path, allow_pickle=False) as reference:
        assert set(loaded) == set(reference.files)
        for key in reference.files:
            np.testing.assert_array_equal(loaded[key], reference[key])
    assert npz_keys(path)["pred_keypoints_3d"] == ((70, 3), np.dtype(np.float32))


def test_object_members_are_refused_by_default(tmp_path: Path) -> None:
    np.savez(tmp_path / "o.npz", data=np.array([{"x": np.zeros(2)}], dtype=object))
    with pytest.raises(InputError, match=r"o\.npz.*'data'.*object array.*allow_pickle=true"):
        load_npz(tmp_path / "o.npz", option="observer.allow_pickle")


def test_plain_containers_decode_with_allow_pickle(tmp_path: Path) -> None:
    person = {"kp": np.arange(6.0).reshape(2, 3), "f": np.float32(2.5), "mask": None}
    np.savez(tmp_path / "l.npz", data=np.array([person, None], dtype=object))
    np.savez(tmp_path / "n.npz", data=None)
    loaded = load_npz(tmp_path / "l.npz", allow_pickle=True)["data"]
    assert isinstance(loaded, list) and len(loaded) == 2 and loaded[1] is None
    np.testing.assert_array_equal(loaded[0]["kp"], person["kp"])
    assert loaded[0]["f"] == np.float32(2.5) and loaded[0]["mask"] is None
    assert load_npz(tmp_path / "n.npz", allow_pickle=True)["data"] is None


def test_numpy1_module_path_resolves() -> None:
    # numpy 1.x writes numpy.core.multiarray._reconstruct; it must load under numpy 2 too.
    data = pickle.dumps(np.array([1, None], dtype=object), protocol=3)
    old = data.replace(b"numpy._core.multiarray", b"numpy.core.multiarray")
    value = RestrictedUnpickler(io.BytesIO(old)).load()
    assert value.tolist() == [1, None]


def test_malicious_pickle_never_runs(tmp_path: Path) -> None:
    marker = tmp_path / "pwned"
    path = _malicious_npz(tmp_path / "evil.npz", marker)
    # Control: the payload is live (pickle.loads of the raw member would create the marker).
    with zipfile.ZipFile(path) as z, z.open("data.npy") as fp:
        np.lib.format.read_magic(fp)
        np.lib.format.read_array_header_1_0(fp)
        raw = fp.read()
    pickle.loads(raw)
    assert marker.exists()
    marker.unlink()

    with pytest.raises(InputError, match=r"evil\.npz.*'data'.*object array"):
        load_npz(path)
    assert not marker.exists()
    with pytest.raises(InputError, match=r"evil\.npz.*refusing to load global (builtins|io)\.open"):
        load_npz(path, allow_pickle=True)
    assert not marker.exists()


def test_header_shape_mismatch_is_refused(tmp_path: Path) -> None:
    # A header promising shape (2,) around a pickle of something else.
    buffer = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        buffer, {"descr": "|O", "fortran_order": False, "shape": (2,)}
    )
    buffer.write(pickle.dumps({"not": "an array"}, protocol=3))
    with zipfile.ZipFile(tmp_path / "h.npz", "w") as z:
        z.writestr("data.npy", buffer.getvalue())
    with pytest.raises(InputError, match="header promises an object array"):
        load_npz(tmp_path / "h.npz", allow_pickle=True)


def test_not_an_archive_and_missing_file(tmp_path: Path) -> None:
    (tmp_path / "bad.npz").write_bytes(b"not a zip")
    with pytest.raises(InputError, match=r"bad\.npz: not a readable \.npz"):
        load_npz(tmp_path / "bad.npz")
    with pytest.raises(InputError, match="no such file"):
        load_npz(tmp_path / "absent.npz")


def test_check_plain_rejects_foreign_objects() -> None:
    check_plain({"a": [np.zeros(2), (1, "x", None)]}, "ok")
    with pytest.raises(InputError, match=r"where\['a'\]\[0\].*set"):
        check_plain({"a": [{1, 2}]}, "where")
    with pytest.raises(InputError, match="dict key 3"):
        check_plain({3: 1}, "where")
