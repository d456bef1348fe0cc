"""MediaPipe's 33-landmark pose mapped onto the body keypoints."""

from __future__ import annotations

import numpy as np

from retarget_framework.types import BODY_KEYPOINTS
from retarget_plugins.observers.mediapipe_layout import POSE33_TO_BODY, map_body


def test_pose33_map_derives_the_neck_from_the_shoulders(rng: np.random.Generator) -> None:
    pts = rng.normal(size=(2, 33, 3))
    conf = rng.uniform(size=(2, 33))
    body, c = map_body(pts, conf, POSE33_TO_BODY)
    k = {name: i for i, name in enumerate(BODY_KEYPOINTS)}
    np.testing.assert_allclose(body[:, k["left_wrist"]], pts[:, 15])
    np.testing.assert_allclose(body[:, k["right_hip"]], pts[:, 24])
    np.testing.assert_allclose(body[:, k["neck"]], 0.5 * (pts[:, 11] + pts[:, 12]))
    np.testing.assert_allclose(c[:, k["neck"]], np.minimum(conf[:, 11], conf[:, 12]))
