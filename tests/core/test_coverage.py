"""Coverage of a capture: the spread of the sample poses and board views, and the hint for the next pose."""

from __future__ import annotations

import numpy as np
import pytest

from handeye_cli.core.coverage import ViewGeometry, hint_camera, next_pose_hint, pose_spread, view_from_target2cam
from handeye_cli.core.geometry import transform_from_pose_rotvec


def test_pose_spread_and_hints():
    base = transform_from_pose_rotvec([0.4, 0.0, 0.3, np.pi, 0.0, 0.0])
    one = pose_spread(base[None])
    assert next_pose_hint(one).startswith("move to a pose tilted")

    def turned(rotvec, shift=(0.0, 0.0, 0.0)):
        return base @ transform_from_pose_rotvec([*shift, *rotvec])

    small = pose_spread(np.array([base, turned([0.1, 0, 0])]))
    assert small.rotation_deg == pytest.approx(np.degrees(0.1))
    assert next_pose_hint(small).startswith("more rotation needed")
    one_axis = pose_spread(np.array([base, turned([0.5, 0, 0]), turned([-0.4, 0, 0], (0.1, 0, 0))]))
    assert one_axis.rotation_axes == 1 and one_axis.rotation_deg == pytest.approx(np.degrees(0.9))
    assert one_axis.translation_mm == pytest.approx(100.0)
    assert next_pose_hint(one_axis).startswith("rotate about a different axis")
    two_axes = pose_spread(np.array([base, turned([0.5, 0, 0]), turned([0, 0.5, 0])]))
    assert two_axes.rotation_axes == 2
    views = [ViewGeometry(0.0, y, 0.0, 0.5) for y in (-20.0, 0.0, 20.0)]
    flat_x = pose_spread(np.array([base, turned([0.5, 0, 0]), turned([0, 0.5, 0])]), views)
    assert next_pose_hint(flat_x).startswith("tilt about the camera's x axis")


def test_view_from_target2cam_reads_tilt_roll_and_distance():
    points = np.array([[-0.1, -0.05, 0.0], [0.1, -0.05, 0.0], [0.1, 0.05, 0.0], [-0.1, 0.05, 0.0]])  # centre 0
    facing = transform_from_pose_rotvec([0.0, 0.0, 0.5, 0.0, 0.0, np.radians(30.0)])  # rolled 30 deg, 0.5 m away
    view = view_from_target2cam(facing, points)
    assert (view.tilt_x_deg, view.tilt_y_deg) == pytest.approx((0.0, 0.0), abs=1e-12)
    assert view.roll_deg == pytest.approx(30.0, abs=1e-12) and view.distance_m == pytest.approx(0.5, abs=1e-12)
    tilted = transform_from_pose_rotvec([0.0, 0.0, 0.5, np.radians(20.0), 0.0, 0.0])  # top edge turned away
    assert view_from_target2cam(tilted, points).tilt_x_deg == pytest.approx(-20.0, abs=1e-12)


def test_hint_camera_is_a_pinhole_of_focal_length_the_image_width():
    camera = hint_camera((640, 480))
    np.testing.assert_array_equal(camera.camera_matrix, [[640, 0, 320], [0, 640, 240], [0, 0, 1]])
    assert camera.image_size == (640, 480) and not np.any(camera.dist_coeffs)
