import cv2
import numpy as np
import pytest

from handeye_cli.core.camera import DISTORTION_LENGTHS
from handeye_cli.core.projection import (
    distort,
    distort_with_jacobian,
    full_distortion,
    project_camera_points,
    project_with_jacobian,
)


def _random_distortion(rng: np.random.Generator, n_dist: int) -> np.ndarray:
    """OpenCV coefficients of length n_dist, ~0.05 each (tilt angles ~0.05 rad = ~3 degrees)."""
    return rng.normal(scale=0.05, size=n_dist)


@pytest.mark.parametrize("n_dist", DISTORTION_LENGTHS)
def test_matches_opencv_project_points(rng, n_dist):
    pts = np.c_[rng.uniform(-0.3, 0.3, (300, 2)), rng.uniform(0.4, 1.2, 300)]
    k = np.array([[1000.0, 0, 640], [0, 1010.0, 480], [0, 0, 1]])
    dist = _random_distortion(rng, n_dist)
    ref, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), k, dist if n_dist else None)
    assert np.abs(project_camera_points(pts, k, dist) - ref.reshape(-1, 2)).max() < 1e-9


def test_bad_distortion_length():
    with pytest.raises(ValueError, match="length 0, 4, 5, 8, 12 or 14, got 3"):
        project_camera_points(np.ones((2, 3)), np.eye(3), np.zeros(3))


def test_distort_needs_the_full_vector():
    with pytest.raises(ValueError, match=r"Expected dist14 with shape \(14,\).*got \(5,\)"):
        distort(np.zeros(3), np.zeros(3), np.zeros(5))


@pytest.mark.parametrize("n_dist", DISTORTION_LENGTHS)
def test_analytic_jacobian_matches_central_differences(rng, n_dist):
    pts = np.c_[rng.uniform(-0.3, 0.3, (100, 2)), rng.uniform(0.4, 1.2, 100)]
    k = np.array([[1000.0, 0.5, 640], [0, 1010.0, 480], [0, 0, 1]])
    dist = _random_distortion(rng, n_dist)
    uv, jac = project_with_jacobian(pts, k, dist)
    assert np.array_equal(uv, project_camera_points(pts, k, dist))
    h = 1e-6
    for a in range(3):
        step = np.zeros(3)
        step[a] = h
        num = (project_camera_points(pts + step, k, dist) - project_camera_points(pts - step, k, dist)) / (2 * h)
        assert np.abs(jac[:, :, a] - num).max() < 1e-4 * max(1.0, np.abs(num).max())


@pytest.mark.parametrize("n_dist", DISTORTION_LENGTHS)
def test_distortion_jacobian_matches_central_differences(rng, n_dist):
    """d(xd, yd)/d(x, y) of the normalised point, as the renderer's Newton iteration uses it."""
    x, y = rng.uniform(-0.6, 0.6, (2, 500))
    d = full_distortion(_random_distortion(rng, n_dist))
    xd, yd, j00, j01, j10, j11 = distort_with_jacobian(x, y, d)
    plain = distort(x, y, d)
    assert np.array_equal(xd, plain[0]) and np.array_equal(yd, plain[1])
    analytic = np.stack([[j00, j01], [j10, j11]])  # (2, 2, N): [output, input]
    # Central differences: truncation ~h^2 * |f'''| ~ 1e-12, rounding ~1e-16 / h = 1e-10,
    # against entries of size ~1, so 1e-8 is a wide margin that still catches a wrong term.
    h = 1e-6
    numeric = np.empty_like(analytic)
    for col, (dx, dy) in enumerate(((h, 0.0), (0.0, h))):
        plus = distort(x + dx, y + dy, d)
        minus = distort(x - dx, y - dy, d)
        for row in range(2):
            numeric[row, col] = (plus[row] - minus[row]) / (2 * h)
    assert np.abs(analytic - numeric).max() < 1e-8
    if n_dist:  # a zero coefficient would hide its term's derivative
        assert np.abs(analytic - np.eye(2)[:, :, None]).max() > 1e-3


@pytest.mark.parametrize("n_dist", DISTORTION_LENGTHS)
def test_distort_keeps_float32(rng, n_dist):
    """The renderer checks interpolated rays in float32: the model must not widen them.

    Except for a tilted sensor, whose (float64) tilt matrix promotes the result to float64.
    """
    d = full_distortion(_random_distortion(rng, n_dist))
    x, y = rng.uniform(-0.5, 0.5, (2, 100)).astype(np.float32)
    reference = distort(x.astype(float), y.astype(float), d)
    for out, ref in zip(distort(x, y, d.astype(np.float32)), reference, strict=True):
        assert out.dtype == (np.float64 if n_dist == 14 else np.float32)
        assert np.abs(out - ref).max() < 1e-6  # float32 rounding of values ~0.5
