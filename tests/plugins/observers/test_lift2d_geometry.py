"""The lift's geometry on analytic cases: ray-sphere roots, a segment's candidates with an
exact length, rays of unit depth."""

from __future__ import annotations

import numpy as np

from retarget_plugins.observers.lift2d.geometry import ray_sphere, rays, segment_candidates


def _angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    a = a / np.linalg.norm(a, axis=-1, keepdims=True)
    b = b / np.linalg.norm(b, axis=-1, keepdims=True)
    return np.degrees(np.arccos(np.clip(np.sum(a * b, axis=-1), -1.0, 1.0)))


def test_ray_sphere_known_roots_and_the_touching_case() -> None:
    parent = np.array([0.3, 0.0, 2.0])
    roots, touching = ray_sphere(parent, np.array([0.0, 0.0, 1.0]), np.array(0.5))
    np.testing.assert_allclose(roots, [[0.0, 0.0, 1.6], [0.0, 0.0, 2.4]], atol=1e-12)
    assert not touching
    # A segment shorter than the ray's distance: the nearest point, both roots.
    roots, touching = ray_sphere(parent, np.array([0.0, 0.0, 2.0]), np.array(0.2))
    np.testing.assert_allclose(roots, [[0.0, 0.0, 2.0]] * 2, atol=1e-12)
    assert touching


def test_segment_candidates_with_an_exact_length_are_the_ray_sphere_roots(
    rng: np.random.Generator,
) -> None:
    parent = rng.uniform([-0.3, -0.3, 1.8], [0.3, 0.3, 2.6], (50, 3))
    child = parent + 0.3 * rng.normal(size=(50, 3)) / np.sqrt(3)
    length = np.linalg.norm(child - parent, axis=-1)
    ray = child / child[:, 2:3]
    exact, _ = ray_sphere(parent, ray, length)
    found, cost = segment_candidates(
        parent, ray, length, 0.01 * length, lambda c: np.zeros(c.shape[:-1])
    )
    # A grid of 2.5 % of the length refined by a parabola through its best three points:
    # the candidates' directions are the roots' within 1° (worst where the two roots
    # nearly meet and the cost is not a parabola), typically far closer.
    angle = _angle_deg(found - parent[:, None], exact - parent[:, None])
    assert angle.max() < 1.0 and np.median(angle) < 0.05
    # The cost reported is the best grid point's (within half a step of the root: at most
    # ~1.25 % of the length off, 1.6 units at σ = 1 %), equal on both branches (the
    # length is symmetric about the ray's nearest point and the prior is flat).
    assert cost.max() < 2.0
    np.testing.assert_allclose(cost[:, 0], cost[:, 1], rtol=1e-9, atol=1e-12)


def test_rays_have_unit_depth() -> None:
    K = np.array([[500.0, 0, 320], [0, 400.0, 240], [0, 0, 1]])
    r = rays(np.array([[320.0, 240.0], [820.0, 640.0]]), K)
    np.testing.assert_allclose(r, [[0.0, 0.0, 1.0], [1.0, 1.0, 1.0]])
