import cv2
import numpy as np
import pytest

from handeye_cli.core.projection import project_camera_points


@pytest.mark.parametrize("n_dist", [0, 4, 5, 8, 12, 14])
def test_matches_opencv_project_points(rng, n_dist):
    pts = np.c_[rng.uniform(-0.3, 0.3, (300, 2)), rng.uniform(0.4, 1.2, 300)]
    k = np.array([[1000.0, 0, 640], [0, 1010.0, 480], [0, 0, 1]])
    dist = rng.normal(scale=0.05, size=n_dist)
    ref, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), k, dist if n_dist else None)
    assert np.abs(project_camera_points(pts, k, dist) - ref.reshape(-1, 2)).max() < 1e-9


def test_bad_distortion_length():
    with pytest.raises(ValueError, match="length 0, 4, 5, 8, 12 or 14, got 3"):
        project_camera_points(np.ones((2, 3)), np.eye(3), np.zeros(3))


@pytest.mark.parametrize("n_dist", [0, 5, 8, 12, 14])
def test_analytic_jacobian_matches_central_differences(rng, n_dist):
    from handeye_cli.core.projection import project_with_jacobian

    pts = np.c_[rng.uniform(-0.3, 0.3, (100, 2)), rng.uniform(0.4, 1.2, 100)]
    k = np.array([[1000.0, 0.5, 640], [0, 1010.0, 480], [0, 0, 1]])
    dist = rng.normal(scale=0.05, size=n_dist)
    uv, jac = project_with_jacobian(pts, k, dist)
    assert np.abs(uv - project_camera_points(pts, k, dist)).max() < 1e-9
    h = 1e-6
    for a in range(3):
        step = np.zeros(3)
        step[a] = h
        num = (project_camera_points(pts + step, k, dist) - project_camera_points(pts - step, k, dist)) / (2 * h)
        assert np.abs(jac[:, :, a] - num).max() < 1e-4 * max(1.0, np.abs(num).max())
