"""One session input (:mod:`handeye_cli.pipeline.session_input`): opened once, used by solve and verify alike."""

from __future__ import annotations

import shutil

import pytest

from handeye_cli.core.errors import UsageError
from handeye_cli.pipeline.bags import BagOptions
from handeye_cli.pipeline.calibrate import solve_files
from handeye_cli.pipeline.poses import PoseSourceOptions
from handeye_cli.pipeline.session_input import SessionInput, open_session
from handeye_cli.pipeline.verify import VerifyChecks, verify_session


def test_a_setup_that_is_neither_is_refused_in_domain_words():
    with pytest.raises(UsageError, match="setup must be eye-in-hand or eye-to-hand, got 'sideways'"):
        SessionInput("s", setup="sideways")


def test_paths_are_paths_and_a_path_is_a_session_with_the_defaults(tmp_path):
    session = SessionInput.of(str(tmp_path))
    assert session == SessionInput(tmp_path) and session.source == tmp_path
    assert session.poses == PoseSourceOptions() and SessionInput.of(session) is session


@pytest.mark.parametrize(
    "folds, message",
    [("five", "`cv_folds='five'` is not a number of folds"), (1, "`cv_folds=1`: cross-validation needs 2 folds"),
     ("1", "`cv_folds=1`: cross-validation needs 2 folds")],
)
def test_verify_checks_name_the_setting_not_the_flag(folds, message):
    with pytest.raises(UsageError, match=message):
        VerifyChecks(cv_folds=folds)
    with pytest.raises(UsageError, match="`max_rms_px` must be a positive number of pixels, got 0"):
        VerifyChecks(max_rms_px=0)
    assert VerifyChecks(cv_folds=" LOO ").folds_for(12) == 12 and VerifyChecks(cv_folds="3").folds_for(12) == 3


def test_an_output_that_is_a_folder_is_refused_before_any_work(eye_in_hand_session, tmp_path):
    with pytest.raises(UsageError, match="`output` .* is a folder: give a file name"):
        solve_files(eye_in_hand_session, output=tmp_path)


@pytest.mark.slow
def test_solve_and_verify_read_images_and_a_pose_file_from_one_input(eye_in_hand_session, tmp_path):
    """The same SessionInput (images folder + pose file elsewhere) solves, then verifies through the API."""
    images = tmp_path / "imgs"
    shutil.copytree(eye_in_hand_session / "images", images)
    poses = shutil.copy(eye_in_hand_session / "robot.csv", tmp_path / "poses.csv")
    session = SessionInput(images, poses, board=eye_in_hand_session / "board.yaml",
                           camera=eye_in_hand_session / "camera.yaml", setup="eye-in-hand")
    with open_session(session) as opened:
        assert (*opened.shown, opened.default_output) == (images, poses, tmp_path / "handeye.yaml")
    solved = solve_files(session, jobs=2)
    assert solved.output == tmp_path / "handeye.yaml" and solved.output.is_file()
    sv = verify_session(solved.output, session, max_rms_px=1.0, jobs=2)
    assert sv.images_dir == images and sv.robot_poses == poses
    assert sv.verification.passed and sv.verification.camera_source == str(eye_in_hand_session / "camera.yaml")
    assert {c.name for c in sv.verification.images} >= set(solved.result.images_used)


@pytest.mark.slow
def test_bag_options_without_a_session_name_the_result_folder(solved_eye_in_hand):
    """No session given: the result's folder is the session, and bag options are refused naming it."""
    with pytest.raises(UsageError, match=f"apply to ROS bags .*; {solved_eye_in_hand.parent} is not one"):
        verify_session(solved_eye_in_hand, SessionInput(bags=BagOptions(image_topic="/camera/image_raw")))
