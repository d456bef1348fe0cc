"""Running MediaPipe: its native chatter on stderr is recognised, real errors are not."""

from __future__ import annotations

from retarget_plugins.observers.video.mediapipe import mediapipe_chatter


def test_mediapipe_chatter_is_recognised_and_errors_are_not() -> None:
    chatter = [
        "W0000 00:00:1797923646.028821    2869 inference_feedback_manager.cc:114] Feedback "
        "manager requires a model with a single signature inference.",
        "I0000 00:00:1797923646.1 2867 gl_context.cc:369] GL version: 3.2",
        "INFO: Created TensorFlow Lite XNNPACK delegate for CPU.",
        "WARNING: All log messages before absl::InitializeLog() is called are written to STDERR",
    ]
    assert all(mediapipe_chatter(line) for line in chatter)
    kept = [
        "E0000 00:00:1797923646.1 2867 calculator_graph.cc:887] a real failure",
        "error: observer.path: no such file",
        "MediaPipe asl_house.mp4:  10%|#         | 7/73",
    ]
    assert not any(mediapipe_chatter(line) for line in kept)
