"""A session read through a robot model (pipeline/session_input.py, pipeline/joint_poses.py): which
poses a session's robot.csv gives, the joint angles the solve gets, a result's correction applied."""

from __future__ import annotations

import csv
import math

import numpy as np
import pytest

from handeye_cli.core.errors import DataError, UsageError
from handeye_cli.core.geometry import rotvec_from_rotation
from handeye_cli.core.kinematics import PRESETS
from handeye_cli.io.poses import CAPTURE_JOINT_COLUMNS
from handeye_cli.pipeline.joint_poses import RobotModelOptions, holds_joints_only, with_kinematics
from handeye_cli.pipeline.session_input import SessionInput, open_session
from handeye_cli.pipeline.solve import SolveOptions

UR5E = PRESETS["ur5e"]


def write_session(tmp_path, rng, columns, n=4):
    """A session folder: n blank images, board.yaml, and a robot.csv of ``columns`` (pose columns:
    the UR5e's FK of the joint columns moved 5 mm in x, so that they differ from it)."""
    (tmp_path / "images").mkdir()
    q = rng.uniform(-2.0, 2.0, size=(n, 6))
    g2b = UR5E.tcp2base(q)
    with open(tmp_path / "robot.csv", "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(columns)
        for k in range(n):
            (tmp_path / "images" / f"{k:03d}.png").write_bytes(b"")
            values = {"image": f"{k:03d}.png", "x": g2b[k, 0, 3] + 0.005, "y": g2b[k, 1, 3], "z": g2b[k, 2, 3],
                      **dict(zip(("rx", "ry", "rz"), rotvec_from_rotation(g2b[k, :3, :3]))),
                      **dict(zip(CAPTURE_JOINT_COLUMNS, q[k]))}
            writer.writerow([repr(float(values[c])) if c != "image" else values[c] for c in columns])
    (tmp_path / "board.yaml").write_text("type: charuco\nsquares_x: 5\nsquares_y: 4\nsquare_length: 0.03\n"
                                         "marker_length: 0.022\ndictionary: DICT_5X5_100\n")
    return q


BOTH = ["image", "x", "y", "z", "rx", "ry", "rz", *CAPTURE_JOINT_COLUMNS]


def opened_poses(tmp_path, robot):
    with open_session(SessionInput(tmp_path, robot=robot)) as opened:
        joint = opened.joint_space
        return (None if joint is None else joint[1]), opened.joint_angles_rad()


def test_a_model_makes_the_poses_its_fk_of_the_joints_and_hands_the_angles_on(tmp_path, rng):
    q = write_session(tmp_path, rng, BOTH)
    poses, angles = opened_poses(tmp_path, RobotModelOptions("ur5e"))
    np.testing.assert_allclose(poses.gripper2base, UR5E.tcp2base(q), rtol=0, atol=1e-12)
    assert poses.image_names == [f"{k:03d}.png" for k in range(4)]
    assert set(angles) == set(poses.image_names)
    for k, name in enumerate(poses.image_names):
        np.testing.assert_array_equal(angles[name], q[k])
    # no model: the pose columns, as always
    assert opened_poses(tmp_path, RobotModelOptions()) == (None, None)
    assert not holds_joints_only(tmp_path / "robot.csv")


def test_joint_columns_alone_are_a_joint_space_session_that_needs_a_model(tmp_path, rng):
    q = write_session(tmp_path, rng, ["image", *CAPTURE_JOINT_COLUMNS])
    assert holds_joints_only(tmp_path / "robot.csv")
    with pytest.raises(UsageError, match=r"holds joint angles and no TCP poses: .*`robot_model=ur5e\|PATH.urdf"):
        opened_poses(tmp_path, RobotModelOptions())
    poses, _ = opened_poses(tmp_path, RobotModelOptions("ur5e"))
    np.testing.assert_allclose(poses.gripper2base, UR5E.tcp2base(q), rtol=0, atol=1e-12)


def test_a_results_joint_offsets_are_added_to_the_model(tmp_path, rng):
    q = write_session(tmp_path, rng, BOTH)
    refinement = {"kinematics": "joint-offsets", "joint_offset_2_deg": 0.05, "joint_offset_3_deg": -0.08,
                  "joint_offset_4_deg": 0.07, "joint_offset_5_deg": -0.06, "joint_offset_5_sigma_deg": 0.001}
    with open_session(SessionInput(tmp_path, robot=RobotModelOptions("ur5e"))) as opened:
        corrected = opened.corrected_by(refinement, "r.yaml").joint_space[1]
        plain = opened.corrected_by({}, "r.yaml").joint_space[1]
        chose_none = opened.corrected_by({"kinematics": "none"}, "r.yaml").joint_space[1]
    offsets = np.deg2rad([0.0, 0.05, -0.08, 0.07, -0.06, 0.0])
    np.testing.assert_allclose(corrected.gripper2base, UR5E.with_joint_offsets(offsets).tcp2base(q), rtol=0, atol=1e-12)
    np.testing.assert_allclose(plain.gripper2base, UR5E.tcp2base(q), rtol=0, atol=1e-12)
    np.testing.assert_array_equal(chose_none.gripper2base, plain.gripper2base)
    # a result with a correction, verified without the model, or with one that cannot be applied
    with open_session(SessionInput(tmp_path)) as opened:
        with pytest.raises(UsageError, match=r"r.yaml was solved with the joint-offsets correction"):
            opened.corrected_by(refinement, "r.yaml")
    for bad, match in (({"kinematics": "links"}, "links correction cannot be applied"),
                       ({"kinematics": "dh", "dh_d_2_mm": 80.0}, r"dh_d_2_mm is 80.0, not a number of millimetres"),
                       ({**refinement, "joint_offset_3_deg": math.nan}, "joint_offset_3_deg is nan"),
                       ({**refinement, "joint_offset_3_deg": "x"}, "joint_offset_3_deg is 'x'")):
        with open_session(SessionInput(tmp_path, robot=RobotModelOptions("ur5e"))) as opened:
            with pytest.raises(DataError, match=match):
                opened.corrected_by(bad, "r.yaml").joint_angles_rad()


def test_a_results_dh_deltas_are_added_to_the_models_dh_parameters(tmp_path, rng):
    q = write_session(tmp_path, rng, BOTH)
    refinement = {"kinematics": "dh", "dh_theta_2_deg": 0.06, "dh_d_2_mm": 0.4, "dh_a_2_mm": -0.3,
                  "dh_alpha_1_deg": 0.02, "dh_a_3_mm": 0.25, "dh_d_2_sigma_mm": 0.01, "dh_d_2_pinned": True}
    with open_session(SessionInput(tmp_path, robot=RobotModelOptions("ur5e"))) as opened:
        corrected = opened.corrected_by(refinement, "r.yaml").joint_space[1]
    assert UR5E.dh is not None
    truth = UR5E.with_dh(UR5E.dh.with_deltas(delta_theta_rad=np.deg2rad([0, 0.06, 0, 0, 0, 0]),
                                             delta_d_m=[0, 0.4e-3, 0, 0, 0, 0],
                                             delta_a_m=[0, -0.3e-3, 0.25e-3, 0, 0, 0],
                                             delta_alpha_rad=np.deg2rad([0.02, 0, 0, 0, 0, 0])))
    np.testing.assert_allclose(corrected.gripper2base, truth.tcp2base(q), rtol=0, atol=1e-12)
    assert np.abs(corrected.gripper2base[:, :3, 3] - UR5E.tcp2base(q)[:, :3, 3]).max() > 2e-4  # it moved the poses


def test_the_correction_asked_for_reaches_the_solve_options(tmp_path, rng):
    write_session(tmp_path, rng, BOTH)
    angles = {"000.png": np.zeros(6)}
    opts = with_kinematics(SolveOptions(), RobotModelOptions("ur5e", "joint-offsets"), angles)
    assert opts.kinematics == "joint-offsets" and opts.robot_model is UR5E and set(opts.joint_angles_rad) == {"000.png"}
    for robot in (RobotModelOptions("ur5e", "none"), RobotModelOptions()):
        # none: the model's poses as they are; no model: the pose columns
        assert with_kinematics(SolveOptions(), robot, angles) == SolveOptions()
    # auto: the model choice decides, given the model and the joint angles
    auto = with_kinematics(SolveOptions(), RobotModelOptions("ur5e", "auto"), angles)
    assert auto.kinematics == "auto" and auto.robot_model is UR5E and set(auto.joint_angles_rad) == {"000.png"}
    for kwargs, match in (({"kinematics": "wobble"}, "unknown kinematic correction 'wobble'"),
                          ({"base_frame": "base"}, "name links of a URDF robot model, and none was given")):
        with pytest.raises(UsageError, match=match):
            RobotModelOptions(**kwargs)
    # a correction without a model: refused for a session on disk (a bag may bring its robot_description)
    with pytest.raises(UsageError, match="corrects the robot's kinematic model, and none was given"):
        SessionInput(tmp_path, robot=RobotModelOptions(kinematics="joint-offsets"))
