"""Rig files (``--camera sim:RIG``): a simulated session's ground_truth.yaml is a rig; bad rigs are one line."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
import yaml

from handeye_cli.core.geometry import invert_transform, transform_from_pose_rotvec
from handeye_cli.core.kinematics import PerturbedArm
from handeye_cli.io.rig_file import RigFileError, load_rig
from handeye_cli.io.robot_model import perturbed_arm_block
from tests.conftest import ROOT

SAMPLE = ROOT / "calib_data"


def test_a_simulated_session_is_a_rig():
    rig = load_rig(SAMPLE)
    truth = yaml.safe_load((SAMPLE / "ground_truth.yaml").read_text())
    assert rig.setup == "eye-in-hand" and rig.path.name == "ground_truth.yaml"
    np.testing.assert_array_equal(rig.cam2hand, truth["transform"]["matrix"])
    np.testing.assert_array_equal(rig.target2world, truth["target"]["matrix"])
    assert rig.camera.image_size == (1280, 960) and rig.board.corner_count == 54
    # target2cam = cam2gripper^-1 @ gripper2base^-1 @ target2base, the chain of the sample's truth
    gripper2base = transform_from_pose_rotvec(truth["gripper2base_true"]["000.png"])
    expected = invert_transform(rig.cam2hand) @ invert_transform(gripper2base) @ rig.target2world
    np.testing.assert_allclose(rig.target2cam(gripper2base), expected, atol=1e-12)


def test_eye_to_hand_chain(tmp_path):
    rig_file = tmp_path / "rig.yaml"
    shutil.copy(SAMPLE / "board.yaml", tmp_path / "board.yaml")
    shutil.copy(SAMPLE / "camera.yaml", tmp_path / "camera.yaml")
    cam2base = transform_from_pose_rotvec([0.5, 1.0, 0.9, 2.0, 0.1, 0.2])
    target2gripper = transform_from_pose_rotvec([-0.15, 0.1, 0.08, np.pi, 0, 0])
    rig_file.write_text(yaml.safe_dump({
        "setup": "eye-to-hand", "camera": "camera.yaml", "image": {"blur_px": 1.0, "sensor_noise": 8},
        "transform": {"name": "cam2base", "matrix": cam2base.tolist()},
        "target": {"name": "target2gripper", "matrix": target2gripper.tolist()},
    }))
    rig = load_rig(rig_file)
    assert (rig.blur_px, rig.sensor_noise) == (1.0, 8.0)
    gripper2base = transform_from_pose_rotvec([0.4, 0.3, 0.4, 0.1, 2.9, 0.0])
    np.testing.assert_allclose(rig.target2cam(gripper2base),
                               invert_transform(cam2base) @ gripper2base @ target2gripper, atol=1e-12)


@pytest.mark.parametrize(("edit", "message"), [
    (lambda d: d.update(setup="eye-on-base"), "'setup' must be eye-in-hand or eye-to-hand"),
    (lambda d: d.update(setup=["eye-in-hand"]),
     r"'setup' must be eye-in-hand or eye-to-hand, got \"\['eye-in-hand'\]\""),
    (lambda d: d.update(setup={"eye-in-hand": 1}), "'setup' must be eye-in-hand or eye-to-hand"),
    (lambda d: d["transform"].update(name="cam2base"), "'transform.name' is 'cam2base'"),
    (lambda d: d["target"].update(translation=[0, 0, 0]), "'target.translation' is .* mm from"),
    (lambda d: d.update(camera="nowhere.yaml"), "the camera file nowhere.yaml is not in"),
    (lambda d: d.update(board="../../etc/passwd"), "../../etc/passwd is not in .*: rig files name files beside"),
    (lambda d: d.update(image={"blur_px": -1}), r"image.blur_px must be a number in \[0, 50\]"),
    (lambda d: d["camera"].pop("image_width"), "image"),
    (lambda d: d.update(robot_model_true={"preset": "ur5e", "delta_d_m": [1.0] * 6}),
     r"robot_model_true.delta_d_m\[0\] is 1.0; a delta is a number within"),
    (lambda d: d.update(robot_model_true=[1, 2]), "robot_model_true must be a mapping"),
])
def test_bad_rigs_are_one_line_errors(tmp_path, edit, message):
    for name in ("board.yaml", "ground_truth.yaml"):
        shutil.copy(SAMPLE / name, tmp_path / name)
    data = yaml.safe_load((tmp_path / "ground_truth.yaml").read_text())
    edit(data)
    (tmp_path / "ground_truth.yaml").write_text(yaml.safe_dump(data))
    with pytest.raises(RigFileError, match=message) as caught:
        load_rig(tmp_path)
    assert "\n" not in str(caught.value)


def test_missing_rig(tmp_path):
    with pytest.raises(RigFileError, match="has no ground_truth.yaml"):
        load_rig(tmp_path)
    with pytest.raises(RigFileError, match="does not exist"):
        load_rig(tmp_path / "rig.yaml")


def test_a_twins_rig_carries_the_arms_true_kinematics(tmp_path):
    for name in ("board.yaml", "ground_truth.yaml"):
        shutil.copy(SAMPLE / name, tmp_path / name)
    assert load_rig(tmp_path).arm is None  # a rig without it: the arm is where the controller says
    arm = PerturbedArm.drawn("ur5e", np.random.default_rng(9))
    data = yaml.safe_load((tmp_path / "ground_truth.yaml").read_text())
    data["robot_model_true"] = perturbed_arm_block(arm)
    (tmp_path / "ground_truth.yaml").write_text(yaml.safe_dump(data))
    rig = load_rig(tmp_path)
    assert rig.arm is not None and rig.arm.preset == "ur5e"
    np.testing.assert_array_equal(rig.arm.delta.as_vector(), arm.delta.as_vector())
