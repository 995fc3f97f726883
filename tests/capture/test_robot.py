"""The robot's RTDE state, decoded: moving, stopped, and why no sample may be taken.

The RTDE connection itself is tested against the controller emulator in test_loop.py.
"""

from __future__ import annotations

import numpy as np

from handeye_cli.capture.robot import RobotState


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

