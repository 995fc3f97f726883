"""The robot's RTDE state, decoded: moving, stopped, and why no sample may be taken.

The RTDE connection itself is tested against the controller emulator in test_loop.py; the
last test runs against a real controller when HANDEYE_TEST_ROBOT names one.
"""

from __future__ import annotations

import os

import numpy as np
import pytest

from handeye_cli.capture.robot import RobotSource, RobotState, query_controller_version


def _state(pose, speed=(0.0,) * 6, robot_mode=7, safety_mode=1, bits=1, t=1000.0) -> RobotState:
    return RobotState(t, 0.0, np.asarray(pose, float), np.asarray(speed, float), robot_mode, safety_mode, bits)


def test_robot_state_says_why_no_capture():
    pose = [0.4, 0.0, 0.3, 0.0, 3.1, 0.0]
    assert _state(pose).blocker() is None and not _state(pose).moving
    assert _state(pose, safety_mode=3, bits=(1 << 2) | (1 << 10)).blocker().startswith("protective stop")
    assert _state(pose, safety_mode=7).blocker().startswith("emergency stop")
    assert _state(pose, bits=1 << 7).blocker().startswith("emergency stop")
    assert _state(pose, robot_mode=0).blocker().startswith("robot disconnected")
    assert _state(pose, speed=(0.002, 0, 0, 0, 0, 0)).moving
    assert _state(pose, speed=(0, 0, 0, 0, 0.01, 0)).moving
    assert not _state(pose, speed=(0.0005, 0, 0, 0, 0, 0.001)).moving



@pytest.mark.hardware
@pytest.mark.skipif(not os.environ.get("HANDEYE_TEST_ROBOT"), reason="no robot: set HANDEYE_TEST_ROBOT=HOST")
def test_a_real_controller_streams_a_plausible_tcp_pose():
    """On a real UR controller (or URSim): the version answers and the TCP pose is a rigid transform."""
    host = os.environ["HANDEYE_TEST_ROBOT"]
    assert query_controller_version(host) is not None
    robot = RobotSource(host)
    robot.open()
    try:
        state = robot.read()
    finally:
        robot.close()
    g2b = state.gripper2base
    np.testing.assert_allclose(g2b[:3, :3] @ g2b[:3, :3].T, np.eye(3), atol=1e-9)
    assert 0.05 < np.linalg.norm(g2b[:3, 3]) < 2.0  # metres: within a UR arm's reach
    assert np.all(np.abs(state.joints_rad) <= 2 * np.pi + 1e-9)  # actual_q: radians, within UR's joint limits
