"""Fuzzing the whole pipeline with corrupted observations.

Every case cuts 0-12 frames from a built-in demo sequence (realistic perception noise,
both hands, signs and grasps) and corrupts them the way perception stacks do: dropped
frames, NaN/inf bursts behind non-zero confidences, swapped hands, a hand never seen,
a person who leaves the frame, no body at all, extreme or collapsed poses, random
confidences. It then runs the engine (reconstruction → repair → targets → IK → hands →
clearance → filter → validation → trajectory/metrics/report sinks) into a fresh directory.

The property: the run either finishes with finite commands inside the joint limits, or
raises the project's :class:`RetargetError` with a message and leaves no result behind.
Any other exception type is a bug.

Cost is bounded for CI: ``+solver=batched`` (the vectorised solver) with 2 candidates and
a small start library, the cheap sinks only; derandomized, no example database.
"""

from __future__ import annotations

import dataclasses
import json
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from retarget_framework.errors import RetargetError
from retarget_framework.stages import Observer
from retarget_framework.types import N_HANDS, OBSERVATION_FRAME_FIELDS, Observations

# Corrupted inputs overflow and divide by zero on purpose; the numbers are checked instead.
pytestmark = pytest.mark.filterwarnings("ignore::RuntimeWarning")

PIPELINE_EXAMPLES = 200
MAX_FRAMES = 12
LIMIT_TOL_RAD = 1e-9  # commands may touch a limit, not cross it [rad]
SEQUENCES = ("person", "good", "thank_you", "grasp_right_mid", "grasp_left_high")
RECONSTRUCTIONS = ("unified", "framewise")
OVERRIDES = [
    "+robot=haier_s01",
    "+solver=batched",
    "solver.candidates=2",
    "solver.library_size=256",
    "solver.workers=1",
    "progress=false",
    "~sinks.plots",
    "~sinks.rerun",
    "~sinks.video",
    "~sinks.frame_errors",
]
PER_FRAME = tuple(f for f in OBSERVATION_FRAME_FIELDS if f != "valid")
POINTS = ("body_2d", "hand_2d", "init_body_3d", "init_hand_3d", "hand_local_3d")
HAND_FIELDS = ("hand_2d", "hand_2d_conf", "hand_local_3d", "hand_local_conf", "init_hand_3d")
CONF_OF = {
    "body_2d": "body_2d_conf",
    "init_body_3d": "body_2d_conf",
    "hand_2d": "hand_2d_conf",
    "init_hand_3d": "hand_2d_conf",
    "hand_local_3d": "hand_local_conf",
}


class _Given(Observer):
    """An observer that yields one prepared sequence."""

    def __init__(self, observations: Observations) -> None:
        self.observations = observations

    def sequences(self) -> list[str]:
        return [self.observations.sequence]

    def observe(self, sequence: str) -> Observations:
        return self.observations


_CACHE: dict[str, Any] = {}


def _pipeline(reconstruction: str) -> tuple[Any, dict[str, Any]]:
    if reconstruction not in _CACHE:
        from hydra import compose, initialize_config_module

        from retarget_framework import progress
        from retarget_framework.api import build_pipeline
        from retarget_framework.plugins import register_configs

        register_configs()
        progress.set_enabled(False)
        with initialize_config_module(config_module="retarget_conf", version_base="1.3"):
            cfg = compose("config", overrides=[*OVERRIDES, f"reconstruction={reconstruction}"])
        _CACHE[reconstruction] = build_pipeline(cfg)
    return _CACHE[reconstruction]


def _demo(name: str) -> Observations:
    key = f"demo:{name}"
    if key not in _CACHE:
        from retarget_plugins.observers.demo import DemoObserver

        _CACHE[key] = DemoObserver(sequence=name).observe(name)
    return _CACHE[key]


@st.composite
def corrupted_observations(draw: st.DrawFn) -> tuple[Observations, dict[str, Any]]:
    """A base sequence and the corrupted fields to replace in it (built inside the test:
    a field set the Observations constructor refuses is a valid outcome too)."""
    base = _demo(draw(st.sampled_from(SEQUENCES)))
    T = draw(st.integers(0, MAX_FRAMES))
    start = draw(st.integers(0, base.frames - T))
    arrays: dict[str, Any] = {"valid": base.valid[start : start + T].copy()}
    for name in PER_FRAME:
        value = getattr(base, name)
        arrays[name] = None if value is None else value[start : start + T].copy()

    def span() -> slice:
        if T == 0:
            return slice(0, 0)
        a = draw(st.integers(0, T - 1))
        return slice(a, draw(st.integers(a + 1, T)))

    kinds = draw(
        st.lists(
            st.sampled_from(
                (
                    "drop", "nan_burst", "inf_burst", "swap_hands", "hand_never_seen",
                    "leave", "no_body", "extreme", "collapse", "conf_random", "behind_camera",
                )
            ),
            max_size=4,
        ),
    )  # fmt: skip
    for kind in kinds:
        event(kind)
        s = span()
        if kind == "drop":  # perception returned nothing for these frames
            arrays["valid"][s] = False
            for name in PER_FRAME:
                if arrays[name] is not None:
                    arrays[name][s] = 0.0 if name.endswith("conf") else np.nan
        elif kind in ("nan_burst", "inf_burst"):  # corrupt values behind a confident score
            name = draw(st.sampled_from(POINTS))
            arrays[name][s] = np.nan if kind == "nan_burst" else np.inf
        elif kind == "swap_hands":
            for name in HAND_FIELDS:
                arrays[name][s] = arrays[name][s][:, ::-1].copy()
        elif kind == "hand_never_seen":
            side = draw(st.integers(0, N_HANDS - 1))
            for name in HAND_FIELDS:
                arrays[name][:, side] = 0.0 if name.endswith("conf") else np.nan
        elif kind == "leave":  # the person walks out: frames invalid, stale data kept
            arrays["valid"][s] = False
        elif kind == "no_body":
            arrays["init_body_3d"][:] = np.nan
            arrays["body_2d"][:] = np.nan
            arrays["body_2d_conf"][:] = 0.0
        elif kind == "extreme":
            name = draw(st.sampled_from(("init_body_3d", "init_hand_3d", "hand_local_3d")))
            scale = draw(st.sampled_from((1e-6, 50.0, 1e6, -1.0)))
            arrays[name][s] = arrays[name][s] * scale
        elif kind == "collapse":  # every keypoint at one place (a degenerate skeleton)
            name = draw(st.sampled_from(("init_body_3d", "init_hand_3d")))
            arrays[name][s] = arrays[name][s][:, :1]
        elif kind == "conf_random":
            name = draw(
                st.sampled_from(
                    ("body_2d_conf", "hand_2d_conf", "hand_local_conf", "init_body_3d_conf")
                )
            )
            seed = draw(st.integers(0, 2**16))
            arrays[name] = np.random.default_rng(seed).uniform(size=arrays[name].shape)
        elif kind == "behind_camera":
            name = draw(st.sampled_from(("init_body_3d", "init_hand_3d")))
            arrays[name][s, ..., 2] *= -1.0
    return base, {
        "sequence": f"fuzz_{base.sequence}",
        "truth": None,
        "init_params": {},
        "notes": (),
        **arrays,
    }


@settings(
    max_examples=PIPELINE_EXAMPLES,
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
@given(case=corrupted_observations(), reconstruction=st.sampled_from(RECONSTRUCTIONS))
def test_pipeline_finishes_in_limits_or_raises_a_project_error(
    case: tuple[Observations, dict[str, Any]], reconstruction: str
) -> None:
    from retarget_framework.engine import INCOMPLETE_MARKER, run

    pipe, run_settings = _pipeline(reconstruction)
    robot = pipe.robot.kinematics
    base, fields = case
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run"
        try:
            observations = dataclasses.replace(base, **fields)
            pipe = dataclasses.replace(pipe, observer=_Given(observations))
            summary = run(pipe, out, run_settings)
        except RetargetError as exc:
            assert str(exc).strip()
            event(f"error: {type(exc).__name__}")
            # Nothing that parses as a complete result is left behind.
            assert not (out / "summary.json").exists()
            assert not out.exists() or not any(out.glob("*/trajectory.npz"))
            return
        event(f"ok ({reconstruction})")
        assert not (out / INCOMPLETE_MARKER).exists()
        seq = out / observations.sequence
        with np.load(seq / "trajectory.npz", allow_pickle=False) as npz:
            q = npz["q"]
        assert q.ndim == 2 and q.shape[1] == robot.n_commands and q.shape[0] >= 1
        assert np.all(np.isfinite(q))
        assert np.all(q >= robot.lower - LIMIT_TOL_RAD) and np.all(q <= robot.upper + LIMIT_TOL_RAD)
        metrics = json.loads((seq / "metrics.json").read_text())
        assert metrics["validation.finite"] in (1, 1.0, True)
        assert metrics["validation.joint_limit_violations"] == 0
        assert summary["sequences"][observations.sequence]["frames"] == observations.frames


@pytest.mark.parametrize("frames", [0, 1])
def test_zero_and_one_frame_sequences(frames: int) -> None:
    """The edge lengths explicitly (the fuzz draws them too): an empty sequence is a
    project error naming it, leaving nothing behind; a single frame retargets."""
    from retarget_framework.engine import run

    base = _demo("person")
    cut = {
        name: getattr(base, name)[:frames]
        for name in ("valid", *PER_FRAME)
        if getattr(base, name) is not None
    }
    pipe, run_settings = _pipeline("framewise")
    obs = dataclasses.replace(base, truth=None, **cut)
    pipe = dataclasses.replace(pipe, observer=_Given(obs))
    with tempfile.TemporaryDirectory() as tmp:
        if frames == 0:
            with pytest.raises(RetargetError, match=r"sequence 'person' holds no frame"):
                run(pipe, Path(tmp) / "run", run_settings)
            assert not (Path(tmp) / "run").exists()  # nothing written, no marker left
        else:
            summary = run(pipe, Path(tmp) / "run", run_settings)
            assert summary["sequences"]["person"]["frames"] == 1
