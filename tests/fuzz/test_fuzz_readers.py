"""Fuzzing every file reader with mutated real files from ``../shared/data``.

Each reader gets :data:`READER_EXAMPLES` generated cases. A case starts from real data
(SAM 3D Body outputs, MediaPipe Holistic ``.pose`` recordings, the MediaPipe Hands 3D
joints, a clip of a real video) and corrupts it at two levels:

- **bytes**: flips, truncations, insertions, zeroed or duplicated runs anywhere in the
  file (what a partial copy or a bad disk does). Zip archives check a CRC per member, so
  for ``.npz`` files the same mutations are also applied *inside* a member and the archive
  re-zipped with a valid CRC: that reaches the ``.npy`` header parser and the restricted
  unpickler, which a CRC failure would otherwise shield;
- **structure**: a key dropped or renamed, NaN/inf bursts, a wrong shape, dtype or rank,
  huge values, empty arrays, an object array where numbers belong (what a different tool
  version or the wrong file gives).

The property, for every case: the reader either returns :class:`Observations` (whose
constructor checks shapes and confidences) or raises the project's
:class:`RetargetError` with a message. Any other exception type is a bug.

Hypothesis runs derandomized (a fixed sequence of cases per test), without a database,
so CI sees the same cases on every run.
"""

from __future__ import annotations

import io
import json
import re
import tempfile
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from retarget_framework.errors import RetargetError
from retarget_framework.safe_load import load_npz
from retarget_framework.types import Observations

DATA = Path(__file__).resolve().parents[2] / ".." / "shared" / "data"
SAM3D = sorted((DATA / "sam3d_body").glob("img_subj0*.npz"))
POSE_FILES = sorted((DATA / "pose").glob("*.pose"))
HAND3D = DATA / "hand3d" / "hand_open_close_right_joints.npz"
VIDEO = DATA / "videos" / "asl_house.mp4"

# Corrupted inputs overflow and divide by zero on purpose; the outcomes are checked instead.
pytestmark = pytest.mark.filterwarnings("ignore::RuntimeWarning")

READER_EXAMPLES = 500  # per reader: the acceptance floor, all cheap (< 30 ms a case)
# MediaPipe costs ~0.3 s per case even on a 4-frame 160x120 clip (graph start-up), so the
# decoder path gets fewer cases; most mutations already fail in OpenCV's probe (fast) and
# the MediaPipe output itself is fuzzed through its cache file (500 cases) below.
VIDEO_EXAMPLES = 25
POSE_FRAMES = 6  # the .pose recordings are cut to this many frames: the parser is the target
POSE_FIRST = 6  # from this frame: recording b shows its hand from frame 7 on
CLIP_FRAMES = 4
CLIP_SIZE = (160, 120)  # (width, height) [px]
SAMPLE_FOCAL_PX = 2535.266  # [px] the SAM 3D Body samples' focal length (not in the files)
SAMPLE_IMAGE_SIZE = [1920, 890]  # [px]

FUZZ = settings(
    max_examples=READER_EXAMPLES,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)


# ------------------------------------------------------------------------- mutations


@st.composite
def byte_mutations(draw: st.DrawFn, data: bytes) -> bytes:
    """1-4 random byte-level corruptions of ``data``; half of the positions fall in the
    first 512 bytes, where headers live."""
    out = bytearray(data)
    for _ in range(draw(st.integers(1, 4))):
        n = len(out)
        head = draw(st.booleans())
        pos = draw(st.integers(0, max(0, min(n, 512) - 1 if head else n - 1)))
        kind = draw(st.sampled_from(("flip", "set", "truncate", "insert", "zero", "duplicate")))
        if kind == "flip" and n:
            out[pos] ^= 1 << draw(st.integers(0, 7))
        elif kind == "set" and n:
            out[pos] = draw(st.integers(0, 255))
        elif kind == "truncate":
            del out[pos:]
        elif kind == "insert":
            out[pos:pos] = draw(st.binary(min_size=1, max_size=64))
        elif kind == "zero":
            length = draw(st.integers(1, 256))
            out[pos : pos + length] = bytes(len(out[pos : pos + length]))
        elif kind == "duplicate":
            length = draw(st.integers(1, 256))
            out[pos:pos] = out[pos : pos + length]
    return bytes(out)


def _numeric_keys(arrays: dict[str, Any]) -> list[str]:
    return [k for k, v in arrays.items() if isinstance(v, np.ndarray) and v.dtype.kind in "fiub"]


@st.composite
def array_mutations(draw: st.DrawFn, arrays: dict[str, Any], keys: list[str]) -> dict[str, Any]:
    """1-3 structural corruptions of a dict of arrays (one SAM 3D Body person, a cache...)."""
    out = dict(arrays)
    for _ in range(draw(st.integers(1, 3))):
        present = [k for k in keys if k in out] or list(out)
        if not present:
            break
        key = draw(st.sampled_from(present))
        value = out[key]
        kind = draw(
            st.sampled_from(
                (
                    "drop", "rename", "nan", "inf", "huge", "truncate", "flatten", "add_axis",
                    "dtype", "empty", "scalar", "object", "string", "negative",
                )
            )
        )  # fmt: skip
        arr = np.asarray(value) if not isinstance(value, dict | list) else None
        if kind == "drop":
            del out[key]
        elif kind == "rename":
            out[key + "_x"] = out.pop(key)
        elif arr is None or arr.dtype.kind not in "fiub":
            out[key] = np.float64(draw(st.floats(allow_nan=True, allow_infinity=True)))
        elif kind in ("nan", "inf", "huge", "negative"):
            changed = arr.astype(np.float64, copy=True).reshape(-1)
            if changed.size:
                start = draw(st.integers(0, changed.size - 1))
                stop = draw(st.integers(start + 1, changed.size))
                fill = {"nan": np.nan, "inf": np.inf, "huge": 1e300, "negative": -1.0}[kind]
                changed[start:stop] = fill if kind != "negative" else -np.abs(changed[start:stop])
            out[key] = changed.reshape(arr.shape).astype(arr.dtype if kind != "nan" else float)
        elif kind == "truncate" and arr.ndim:
            axis = draw(st.integers(0, arr.ndim - 1))
            out[key] = np.take(arr, range(draw(st.integers(0, arr.shape[axis]))), axis=axis)
        elif kind == "flatten":
            out[key] = arr.reshape(-1)
        elif kind == "add_axis":
            out[key] = arr[None]
        elif kind == "dtype":
            dtype = draw(st.sampled_from(("int8", "bool", "float16", "complex64", "uint64")))
            with np.errstate(all="ignore"):
                out[key] = arr.astype(dtype)
        elif kind == "empty":
            out[key] = np.zeros((0, *arr.shape[1:]), dtype=arr.dtype)
        elif kind == "scalar":
            out[key] = np.float64(draw(st.floats(allow_nan=True, allow_infinity=True)))
        elif kind == "object":
            out[key] = np.array([{"x": 1}, None], dtype=object)
        elif kind == "string":
            out[key] = np.array(["not", "numbers"])
    return out


def _npz_bytes(arrays: dict[str, Any]) -> bytes:
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)  # pickles object members: what a stranger's file may hold
    return buffer.getvalue()


@st.composite
def npz_member_mutation(draw: st.DrawFn, archive: bytes) -> bytes:
    """Corrupt the bytes of one member of an ``.npz`` and re-zip it with a valid CRC."""
    with zipfile.ZipFile(io.BytesIO(archive)) as z:
        members = {name: z.read(name) for name in z.namelist()}
    name = draw(st.sampled_from(sorted(members)))
    members[name] = draw(byte_mutations(members[name]))
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as z:
        for member, content in members.items():
            z.writestr(member, content)
    return buffer.getvalue()


@st.composite
def mutated_npz(draw: st.DrawFn, arrays: dict[str, Any], keys: list[str] | None = None) -> bytes:
    """A corrupted ``.npz`` of ``arrays``: structural, member-byte or file-byte level."""
    level = draw(st.sampled_from(("structure", "structure", "member", "file")))
    if level == "structure":
        return _npz_bytes(draw(array_mutations(arrays, keys or sorted(arrays))))
    clean = _npz_bytes(arrays)
    return draw(npz_member_mutation(clean) if level == "member" else byte_mutations(clean))


def _outcome(read: Callable[[], Observations | None]) -> str:
    """Run a reader: 'ok' (valid Observations) or 'error' (a RetargetError); anything
    else propagates and fails the test."""
    try:
        result = read()
    except RetargetError as exc:
        assert str(exc).strip(), "a project error must carry a message"
        event(f"error: {type(exc).__name__}")
        return "error"
    if result is not None:
        assert isinstance(result, Observations)
    event("ok")
    return "ok"


def _real_sam3d(i: int) -> dict[str, np.ndarray]:
    with np.load(SAM3D[i], allow_pickle=False) as f:
        return {k: f[k] for k in f.files}


SAM3D_KEYS = ["pred_keypoints_3d", "pred_keypoints_2d", "pred_cam_t", "bbox", "pred_joint_coords"]


# ------------------------------------------------------------------------- sam3d_body


@FUZZ
@given(data=st.data())
def test_sam3d_body_reader_survives_mutated_files(data: st.DataObject) -> None:
    from retarget_plugins.observers.sam3d_body.observer import Sam3dBodyObserver

    people = [_real_sam3d(i) for i in range(3)]
    bad = data.draw(st.integers(0, 2), label="mutated frame")
    keys = [k for k in SAM3D_KEYS if k in people[bad]] + ["pred_vertices"]
    content = data.draw(mutated_npz(people[bad], keys), label="file")
    focal = data.draw(st.sampled_from([SAMPLE_FOCAL_PX] * 6 + [None, -1.0, float("nan")]))
    fps = data.draw(st.sampled_from([30.0] * 8 + [0.0, float("inf")]))
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "clip"
        root.mkdir()
        for t, person in enumerate(people):
            target = root / f"{t:04d}.npz"
            if t == bad:
                target.write_bytes(content)
            else:
                np.savez(target, **person)
        _outcome(
            lambda: Sam3dBodyObserver(
                str(root), focal_px=focal, image_size=SAMPLE_IMAGE_SIZE, fps=fps
            ).observe("clip")
        )


# ------------------------------------------------------------------------- sam_body4d


def _body4d_frame(people: list[dict[str, Any]] | None) -> bytes:
    data = None if people is None else np.array([*people, None], dtype=object)[:-1]
    return _npz_bytes({"data": data})


@FUZZ
@given(data=st.data())
def test_sam_body4d_reader_survives_mutated_pickles(data: st.DataObject) -> None:
    """The pickled layout through the restricted unpickler (``allow_pickle=True``) and the
    refusal path (``False``): a corrupted pickle never escapes as a pickle error."""
    from retarget_plugins.observers.sam_body4d import SamBody4dObserver

    people = [_real_sam3d(i) for i in range(3)]
    for p in people:
        p.pop("pred_vertices")  # SAM-Body4D does not save vertices; smaller pickles
    bad = data.draw(st.integers(0, 2), label="mutated frame")
    level = data.draw(st.sampled_from(("person", "container", "bytes")))
    if level == "person":
        content = _body4d_frame([data.draw(array_mutations(people[bad], SAM3D_KEYS))])
    elif level == "container":
        weird: Any = data.draw(
            st.sampled_from(
                ([], [people[bad], people[bad]], ["text"], [1.5], [[people[bad]]], [None])
            )
        )
        content = _body4d_frame(weird)
    else:
        content = data.draw(npz_member_mutation(_body4d_frame([people[bad]])))
    allow = data.draw(st.booleans(), label="allow_pickle")
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "clip" / "mhr_params"
        out.mkdir(parents=True)
        for t, person in enumerate(people):
            raw = content if t == bad else _body4d_frame([person])
            (out / f"{t:08d}_data.npz").write_bytes(raw)
        _outcome(
            lambda: SamBody4dObserver(
                str(out.parent),
                allow_pickle=allow,
                focal_px=SAMPLE_FOCAL_PX,
                image_size=SAMPLE_IMAGE_SIZE,
            ).observe("clip")
        )


# ------------------------------------------------------------------------- pose_file


_POSE_CUT: dict[Path, bytes] = {}


def _cut_pose(path: Path) -> bytes:
    """The real recording cut to :data:`POSE_FRAMES` frames (re-serialised)."""
    if path not in _POSE_CUT:
        from pose_format import Pose
        from pose_format.numpy import NumPyPoseBody

        pose = Pose.read(path.read_bytes())
        body = NumPyPoseBody(
            fps=pose.body.fps,
            data=pose.body.data[POSE_FIRST : POSE_FIRST + POSE_FRAMES],
            confidence=pose.body.confidence[POSE_FIRST : POSE_FIRST + POSE_FRAMES],
        )
        buffer = io.BytesIO()
        Pose(pose.header, body).write(buffer)
        _POSE_CUT[path] = buffer.getvalue()
    return _POSE_CUT[path]


@FUZZ
@given(data=st.data())
def test_pose_file_reader_survives_mutated_recordings(data: st.DataObject) -> None:
    pytest.importorskip("pose_format")
    from retarget_plugins.observers.pose_file.observer import PoseFileObserver

    source = data.draw(st.sampled_from(POSE_FILES), label="recording")
    content = data.draw(byte_mutations(_cut_pose(source)), label="file")
    person = data.draw(st.sampled_from([0, 0, 0, 1, -1]))
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "clip.pose"
        path.write_bytes(content)
        _outcome(lambda: PoseFileObserver(path=str(path), person=person).observe("clip"))


def test_cut_pose_recordings_read_cleanly() -> None:
    """Control: the unmutated cut recordings are valid input, so the fuzz starts from
    files the reader accepts."""
    pytest.importorskip("pose_format")
    from retarget_plugins.observers.pose_file.observer import PoseFileObserver

    for source in POSE_FILES:
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "clip.pose"
            path.write_bytes(_cut_pose(source))
            assert PoseFileObserver(path=str(path)).observe("clip").frames == POSE_FRAMES


# ------------------------------------------------------------------------- dyn_hamr


def _write_dyn_hamr(root: Path, hand_2d: np.ndarray, joints_camera: np.ndarray) -> None:
    """Dyn-HaMR's layout (track_preds JSONs + world results) from real hands."""
    T = hand_2d.shape[0]
    for side, tid in ((0, "000"), (1, "001")):
        folder = root / "track_preds" / "clip" / tid
        folder.mkdir(parents=True)
        for t in range(T):
            points = np.concatenate([hand_2d[t, side], np.full((21, 1), 0.9)], axis=1)
            (folder / f"{t:06d}_keypoints.json").write_text(
                json.dumps({"people": [{"pose_keypoints_2d": points.reshape(-1).tolist()}]})
            )
    (root / "opt").mkdir()
    np.savez(root / "opt" / "clip_000120_world_results.npz", **_dyn_hamr_results(joints_camera))


def _dyn_hamr_results(joints_camera: np.ndarray) -> dict[str, np.ndarray]:
    T = joints_camera.shape[0]
    return {
        "is_right": np.array([[0] * T, [1] * T]),
        "pose_body": np.zeros((2, T, 15, 3)),
        "betas": np.zeros((2, 10)),
        "trans": np.zeros((2, T, 3)),
        "root_orient": np.zeros((2, T, 3)),
        "intrins": np.tile([SAMPLE_FOCAL_PX, SAMPLE_FOCAL_PX, 960.0, 445.0], (T, 1)),
        "joints_camera": joints_camera.transpose(1, 0, 2, 3),
    }


_JSON_VALUES = st.recursive(
    st.none() | st.booleans() | st.floats() | st.integers() | st.text(max_size=5),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=5), inner),
    max_leaves=8,
)


@FUZZ
@given(data=st.data())
def test_dyn_hamr_reader_survives_mutated_tracks_and_results(data: st.DataObject) -> None:
    from retarget_plugins.observers.dyn_hamr import DynHamrObserver

    body = _dyn_hamr_body()
    target = data.draw(st.sampled_from(("json_bytes", "json_value", "results", "missing")))
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        _write_dyn_hamr(root, body.hand_2d, body.init_hand_3d)
        jsons = sorted((root / "track_preds").rglob("*.json"))
        victim = data.draw(st.sampled_from(jsons), label="file")
        if target == "json_bytes":
            victim.write_bytes(data.draw(byte_mutations(victim.read_bytes())))
        elif target == "json_value":
            doc = json.loads(victim.read_text())
            where = data.draw(st.sampled_from(("root", "people", "person", "keypoints")))
            value = data.draw(_JSON_VALUES)
            if where == "root":
                doc = value
            elif where == "people":
                doc["people"] = value
            elif where == "person":
                doc["people"][0] = value
            else:
                doc["people"][0]["pose_keypoints_2d"] = value
            victim.write_text(json.dumps(doc))
        elif target == "results":
            results = root / "opt" / "clip_000120_world_results.npz"
            arrays = _dyn_hamr_results(body.init_hand_3d)
            results.write_bytes(data.draw(mutated_npz(arrays)))
        else:
            victim.unlink()
        _outcome(lambda: DynHamrObserver(str(root), image_size=SAMPLE_IMAGE_SIZE).observe("clip"))


_BODY: list[Observations] = []


def _dyn_hamr_body() -> Observations:
    """Real hands (2D, camera 3D) from the SAM 3D Body samples, read once."""
    if not _BODY:
        from retarget_plugins.observers.sam3d_body.observer import Sam3dBodyObserver

        _BODY.append(
            Sam3dBodyObserver(
                str(DATA / "sam3d_body"), focal_px=SAMPLE_FOCAL_PX, image_size=SAMPLE_IMAGE_SIZE
            ).observe("sam3d_body")
        )
    return _BODY[0]


# ------------------------------------------------------------------------- generic npz


@FUZZ
@given(content=mutated_npz({"joints": np.load(HAND3D)["joints"][:8], "fps": np.array(30.0)}))
def test_npz_loader_survives_mutated_hand3d(content: bytes) -> None:
    """The loader every npz reader goes through, on the real MediaPipe Hands 3D joints
    (cut to 8 frames), with and without ``allow_pickle``; then the same file through the
    sam3d_body reader, which must say it is the wrong kind of file."""
    from retarget_plugins.observers.sam3d_body.observer import Sam3dBodyObserver

    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "clip"
        root.mkdir()
        path = root / "0000.npz"
        path.write_bytes(content)
        for allow in (False, True):
            try:
                loaded = load_npz(path, allow_pickle=allow)
            except RetargetError as exc:
                assert str(path) in str(exc)
            else:
                assert all(isinstance(k, str) for k in loaded)
        _outcome(
            lambda: Sam3dBodyObserver(
                str(root), focal_px=SAMPLE_FOCAL_PX, image_size=SAMPLE_IMAGE_SIZE
            ).observe("clip")
        )


# ------------------------------------------------------------------------- video


@pytest.fixture(scope="module")
def clip(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 4-frame 160x120 cut of a real signing video, written with OpenCV."""
    cv2 = pytest.importorskip("cv2")
    pytest.importorskip("mediapipe")
    out = tmp_path_factory.mktemp("clip") / "asl.mp4"
    cap = cv2.VideoCapture(str(VIDEO))
    writer = cv2.VideoWriter(str(out), cv2.VideoWriter_fourcc(*"mp4v"), 25.0, CLIP_SIZE)
    try:
        for _ in range(CLIP_FRAMES):
            ok, frame = cap.read()
            assert ok
            writer.write(cv2.resize(frame, CLIP_SIZE))
    finally:
        writer.release()
        cap.release()
    return out


@pytest.fixture(scope="module")
def cached_observer(clip: Path, tmp_path_factory: pytest.TempPathFactory) -> Any:
    """A video observer whose MediaPipe output sits in its cache (run once)."""
    from retarget_plugins.observers.video.observer import VideoObserver

    cache = tmp_path_factory.mktemp("cache")
    observer = VideoObserver(path=str(clip), cache_dir=str(cache), require_body=False)
    observer.perceive()
    assert observer.cache_file.is_file()
    return observer


def test_video_reader_survives_mutated_clips(clip: Path) -> None:
    """Bytes of a real clip mutated: OpenCV's probe or MediaPipe's output, never a crash.
    (An inner ``@given`` so the module-scoped clip is built once.)"""
    from retarget_plugins.observers.video.observer import VideoObserver

    original = clip.read_bytes()

    @settings(FUZZ, max_examples=VIDEO_EXAMPLES)
    @given(content=byte_mutations(original))
    def case(content: bytes) -> None:
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "asl.mp4"
            path.write_bytes(content)
            _outcome(
                lambda: VideoObserver(path=str(path), cache=False, require_body=False).observe(
                    "asl"
                )
            )

    case()


def test_video_cache_reader_survives_mutated_cache(cached_observer: Any) -> None:
    """A damaged perception cache is either ignored (recomputed) or gives valid
    observations; MediaPipe is not re-run here: the cache reader and the conversion of
    MediaPipe's arrays are the targets."""
    from retarget_plugins.observers.video.geometry import default_intrinsics
    from retarget_plugins.observers.video.observations import observations_from_perception

    observer = cached_observer
    with np.load(observer.cache_file, allow_pickle=False) as f:
        arrays = {k: f[k] for k in f.files}
    original = observer.cache_file.read_bytes()

    @settings(FUZZ)
    @given(content=mutated_npz(arrays))
    def case(content: bytes) -> None:
        observer.cache_file.write_bytes(content)
        perception = observer.cached()
        if perception is None:
            return  # unreadable: the observer recomputes it
        K = default_intrinsics(perception.width, perception.height, None)
        _outcome(
            lambda: observations_from_perception(
                perception, K, sequence="asl", mirrored=False, source="asl.mp4"
            )
        )

    try:
        case()
    finally:
        observer.cache_file.write_bytes(original)


# ------------------------------------------------------------------------- no code on load


class _WritesMarker:
    """Unpickling this calls ``open(marker, "w")``: a stand-in for arbitrary code."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self) -> tuple[object, tuple[str, str]]:
        return (open, (str(self.marker), "w"))


@pytest.mark.parametrize("allow_pickle", [False, True])
def test_malicious_frame_through_the_observer_never_runs(
    tmp_path: Path, allow_pickle: bool
) -> None:
    """A SAM-Body4D frame whose pickle would create a file: refused by the observer whether
    or not the user allowed pickles, and the file is never created."""
    from retarget_framework.errors import InputError
    from retarget_plugins.observers.sam_body4d import SamBody4dObserver

    marker = tmp_path / "pwned"
    person = {k: v for k, v in _real_sam3d(0).items() if k != "pred_vertices"}
    out = tmp_path / "clip" / "mhr_params"
    out.mkdir(parents=True)
    (out / "00000000_data.npz").write_bytes(_body4d_frame([{**person, "x": _WritesMarker(marker)}]))
    with pytest.raises(InputError, match=r"00000000_data\.npz"):
        SamBody4dObserver(
            str(out.parent), allow_pickle=allow_pickle, focal_px=SAMPLE_FOCAL_PX,
            image_size=SAMPLE_IMAGE_SIZE,
        )  # fmt: skip
    assert not marker.exists()


def test_no_loader_in_the_code_base_unpickles_by_default() -> None:
    """Static check of every Python source: no ``torch.load`` without ``weights_only=True``,
    no ``allow_pickle=True`` literal in a load call, no ``pickle.load(s)`` outside the
    restricted unpickler's module."""
    root = Path(__file__).resolve().parents[2]
    sources = [
        p
        for folder in ("retarget_framework", "plugins", "benchmarks")
        for p in (root / folder).rglob("*.py")
        if "build" not in p.parts
    ]
    offenders = []
    for path in sources:
        text = path.read_text()
        for m in re.finditer(r"torch\.load\(([^)]*)\)", text):
            if "weights_only=True" not in m.group(1):
                offenders.append(f"{path}: {m.group(0)}")
        for m in re.finditer(r"np\.load\(([^)]*)\)", text):
            if text[max(0, m.start() - 2) : m.start()] == "``":
                continue  # quoted in a docstring
            if "allow_pickle=True" in m.group(1) or "allow_pickle" not in m.group(1):
                offenders.append(f"{path}: {m.group(0)}")
        if path.name != "safe_load.py" and re.search(r"pickle\.loads?\(", text):
            offenders.append(f"{path}: pickle.load")
    assert not offenders, offenders


def test_a_cache_whose_mask_is_not_boolean_is_recomputed(cached_observer: Any) -> None:
    """Found by the fuzz above: a damaged cache whose `pose_found` mask had become a float
    array passed the reader and failed in the conversion with numpy's bitwise_and."""
    observer = cached_observer
    with np.load(observer.cache_file, allow_pickle=False) as f:
        arrays = {k: f[k] for k in f.files}
    original = observer.cache_file.read_bytes()
    try:
        for name in ("pose_found", "hand_found"):
            damaged = {**arrays, name: arrays[name].astype(np.float64)}
            buffer = io.BytesIO()
            np.savez(buffer, **damaged)
            observer.cache_file.write_bytes(buffer.getvalue())
            assert observer.cached() is None
        observer.cache_file.write_bytes(original)
        assert observer.cached() is not None
    finally:
        observer.cache_file.write_bytes(original)
