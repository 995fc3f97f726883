"""The touch test's tool orientation and path clearance (numpy only, no robot)."""

from __future__ import annotations

import math

import numpy as np

from handeye_cli.capture.touch import path_clearance_m, tool_orientation
from handeye_cli.core.geometry import rotation_angle, transform_from_pose_rotvec, transform_from_rotation_translation


def test_the_tool_axis_is_turned_into_the_board_by_the_smallest_rotation(rng):
    for _ in range(20):
        start = transform_from_pose_rotvec(np.r_[rng.normal(size=3) * 0.3, rng.normal(size=3)])
        down = rng.normal(size=3)
        down /= np.linalg.norm(down)
        axis = np.array([0.0, 0.0, 1.0])
        rotation = tool_orientation(start, axis, down)
        np.testing.assert_allclose(rotation @ axis, down, atol=1e-12)
        np.testing.assert_allclose(rotation.T @ rotation, np.eye(3), atol=1e-12)
        # the smallest turn: exactly the angle between the tool axis now and the direction into the board
        turned = float(rotation_angle(start[:3, :3].T @ rotation))
        assert math.isclose(turned, math.acos(np.clip((start[:3, :3] @ axis) @ down, -1, 1)), abs_tol=1e-9)
    start = np.eye(4)
    np.testing.assert_allclose(tool_orientation(start, np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, 1.0])),
                               np.eye(3))
    flipped = tool_orientation(start, np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, -1.0]))  # a half turn
    np.testing.assert_allclose(flipped @ [0, 0, 1.0], [0, 0, -1.0], atol=1e-12)


def test_the_clearance_follows_the_tip_along_a_turning_move():
    """A moveL whose ends hold the tip 50 mm above the board but whose rotation swings a 300 mm tip
    down on the way (to 18 mm): the clearance is the path's lowest point, not the ends'."""
    plane_point, normal = np.zeros(3), np.array([0.0, 0.0, 1.0])
    tip2tcp = transform_from_rotation_translation(np.eye(3), [0.0, 0.0, 0.3])
    pointing_down = transform_from_pose_rotvec([0.0, 0.0, 0.35, math.pi, 0.0, 0.0])  # tip at z = 0.05
    level = transform_from_pose_rotvec([0.0, 0.0, 0.05, 0.0, math.pi / 2, 0.0])  # tip beside it, at z = 0.05
    for a, b in ((pointing_down, level), (level, pointing_down)):
        ends = [float(normal @ (m @ tip2tcp)[:3, 3]) for m in (a, b)]
        np.testing.assert_allclose(ends, [0.05, 0.05], atol=1e-12)
        assert 0.01 < path_clearance_m(a, b, tip2tcp, plane_point, normal) < 0.03
    # a pure translation keeps it
    moved = pointing_down.copy()
    moved[:3, 3] += [0.2, -0.1, 0.0]
    assert math.isclose(path_clearance_m(pointing_down, moved, tip2tcp, plane_point, normal), 0.05, abs_tol=1e-12)
