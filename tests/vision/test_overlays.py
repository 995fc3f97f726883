"""Drawing an overlay from plain arrays: corners, magnified error vectors, board axes, header, legend."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from handeye_cli.core.camera import CameraIntrinsics
from handeye_cli.vision.overlays import (
    AXIS_BGR,
    DETECTED_BGR,
    ERROR_BGR,
    board_axes_px,
    draw_overlay,
    error_magnification,
    jpeg_bytes,
    png_bytes,
    read_color,
)

W, H = 640, 480


def near(img: np.ndarray, bgr: tuple[int, int, int], tol: int = 40) -> np.ndarray:
    return np.all(np.abs(img.astype(int) - np.array(bgr)) < tol, axis=2)


def test_magnification_is_a_round_number_that_makes_errors_visible():
    m = error_magnification([np.array([0.2, 0.3, 0.4]), np.array([0.25])], 960)
    assert m in (1, 2, 5, 10, 20, 50, 100, 200, 500, 1000)
    assert 10 <= m * 0.4 <= 60  # the 90th-percentile error drawn at ~24 px (2.5% of 960)
    assert error_magnification([np.array([30.0])], 960) == 1.0  # large errors are drawn as they are
    assert error_magnification([np.zeros(3)], 960) == 1.0 and error_magnification([], 960) == 1.0
    assert error_magnification([np.array([1e-6])], 960) == 1000.0  # capped


def test_corners_and_error_vectors_are_drawn_where_given():
    grey = np.full((H, W), 100, np.uint8)
    detected = np.array([[200.0, 240.0], [400.0, 240.0]])
    predicted = detected + [1.0, 0.0]  # 1 px to the right, drawn 10 times as long
    out = draw_overlay(grey, detected, predicted, 10.0, "000.png  RMS 1.00 px")
    assert out.shape == (H, W, 3) and out.dtype == np.uint8
    assert np.all(grey == 100)  # the input is not drawn on
    for x, y in detected.astype(int):
        ring = near(out[y - 7 : y + 8, x - 7 : x + 8], DETECTED_BGR)
        assert ring.sum() > 10 and not ring[7, 7]  # a circle around the corner, not a dot on it
        assert near(out[y - 1 : y + 2, x + 7 : x + 10], ERROR_BGR).any()  # the vector, past the circle
        assert not near(out[y - 1 : y + 2, x - 10 : x - 7], ERROR_BGR).any()  # and only towards the prediction
    # Header and legend bands darken the top and bottom rows; the middle keeps its grey.
    assert out[2, W - 3].max() < 100 and out[H - 3, W - 3].max() < 100
    assert np.all(out[H // 2 - 60, W // 2] == 100)


def test_axes_are_drawn_only_near_the_image():
    grey = np.full((H, W), 100, np.uint8)
    no_corners = np.zeros((0, 2))
    plain = draw_overlay(grey, no_corners, no_corners, 1.0, "t")
    axes = np.array([[320.0, 240.0], [420.0, 240.0], [320.0, 340.0], [300.0, 200.0]])
    drawn = draw_overlay(grey, no_corners, no_corners, 1.0, "t", axes)
    assert near(drawn[235:246, 340:400], AXIS_BGR[0]).sum() > 50  # the x arrow, red, to the right
    assert near(drawn[260:320, 315:326], AXIS_BGR[1]).sum() > 50  # the y arrow, green, down
    far = draw_overlay(grey, no_corners, no_corners, 1.0, "t", axes * 1e4)
    assert np.array_equal(far, plain)
    nan = draw_overlay(grey, no_corners, no_corners, 1.0, "t", np.full((4, 2), np.nan))
    assert np.array_equal(nan, plain)


def test_board_axes_project_through_the_intrinsics():
    camera = CameraIntrinsics(np.array([[800.0, 0, 320], [0, 800.0, 240], [0, 0, 1]]), np.zeros(5), (W, H))
    target2cam = np.eye(4)
    target2cam[2, 3] = 1.0  # board 1 m in front, facing the camera
    px = board_axes_px(target2cam, camera, 0.1)
    assert px.shape == (4, 2)
    np.testing.assert_allclose(px[:3], [[320, 240], [400, 240], [320, 320]], atol=1e-9)
    assert px[3, 0] == pytest.approx(320) and px[3, 1] == pytest.approx(240)  # z points along the optical axis


def test_images_read_and_encode(tmp_path):
    assert read_color(tmp_path / "none.png") is None
    (tmp_path / "empty.png").write_bytes(b"")
    assert read_color(tmp_path / "empty.png") is None
    (tmp_path / "junk.png").write_bytes(b"not an image")
    assert read_color(tmp_path / "junk.png") is None
    grey = (np.arange(W * H) % 251).astype(np.uint8).reshape(H, W)
    data = png_bytes(grey)
    assert data is not None
    (tmp_path / "g.png").write_bytes(data)
    color = read_color(tmp_path / "g.png")
    assert color.shape == (H, W, 3) and np.array_equal(color[..., 1], grey)  # PNG is lossless
    wide = np.zeros((300, 2000, 3), np.uint8)
    small = cv2.imdecode(np.frombuffer(jpeg_bytes(wide), np.uint8), cv2.IMREAD_COLOR)
    assert small.shape == (154, 1024, 3)  # shrunk to 1024 px wide, aspect kept (300 * 1024 / 2000 = 153.6)
    assert cv2.imdecode(np.frombuffer(jpeg_bytes(color), np.uint8), cv2.IMREAD_COLOR).shape == (H, W, 3)
