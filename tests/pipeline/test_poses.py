"""Robot poses matched to images (:mod:`handeye_cli.pipeline.poses`): per-image tables and time-stamped logs."""

from __future__ import annotations

import math
import os
import re
from pathlib import Path

import numpy as np
import pytest

from handeye_cli.core.errors import DataError, PoseFileError, SessionError, UsageError
from handeye_cli.core.geometry import transform_from_pose_rotvec
from handeye_cli.core.still import SpeedLimit
from handeye_cli.io.poses import write_robot_csv
from handeye_cli.io.yamlio import write_yaml
from handeye_cli.pipeline.poses import (
    PoseSourceOptions,
    board_poses_from_detection,
    load_poses_for_images,
    parse_max_speed,
)


def _images(folder: Path, names: list[str]) -> list[Path]:
    folder.mkdir(exist_ok=True)
    for n in names:
        (folder / n).write_bytes(b"not really a png")
    return [folder / n for n in names]


def test_parse_max_speed():
    assert parse_max_speed("none") == SpeedLimit(math.inf, math.inf)
    assert parse_max_speed("10") == SpeedLimit(0.01, math.radians(1.0))


# ----------------------------------------------------------------- per-image tables


def test_per_image_table_is_aligned_to_the_images(tmp_path):
    files = _images(tmp_path / "img", ["img1.png", "img2.png", "img10.png"])
    poses = np.array([[0.4, 0, 0.3, 0, 3, 0], [0.5, 0, 0.3, 0, 3, 0]])
    write_robot_csv(tmp_path / "robot.csv", ["img10.png", "img1.png"], poses)
    result, _, skipped = load_poses_for_images(files, tmp_path / "robot.csv", None)
    assert result.image_names == ["img1.png", "img10.png"]
    np.testing.assert_allclose(result.gripper2base, transform_from_pose_rotvec(poses[::-1]))
    assert skipped == {"img2.png": "no row in robot.csv"}
    write_robot_csv(tmp_path / "bad.csv", ["img1.png", "img3.png"], poses)
    with pytest.raises(SessionError, match=r"bad.csv:3: image 'img3.png' not found"):
        load_poses_for_images(files, tmp_path / "bad.csv", None)
    # no image column: rows in natural file order, counts must agree
    (tmp_path / "rows.csv").write_text("x,y,z,rx,ry,rz\n0.4,0,0.3,0,3,0\n0.5,0,0.3,0,3,0\n0.6,0,0.3,0,3,0\n")
    result, _, _ = load_poses_for_images(files, tmp_path / "rows.csv", None)
    assert result.image_names == ["img1.png", "img2.png", "img10.png"]
    np.testing.assert_allclose(result.gripper2base[:, 0, 3], [0.4, 0.5, 0.6])
    with pytest.raises(SessionError, match="2 images in .* but 3 poses"):
        load_poses_for_images(files[:2], tmp_path / "rows.csv", None)


@pytest.mark.parametrize("values, message", [
    ({"time_offset": "soon"}, re.escape("`time_offset` must be the clock offset in seconds (a finite number) or "
                                        "`time_offset='auto'`, got 'soon'")),
    ({"time_offset": math.nan}, "`time_offset` must be the clock offset in seconds .*, got nan"),
    ({"time_offset": True}, "`time_offset` must be .*, got True"),
    ({"window_s": -3}, "PoseSourceOptions.window_s, the half-width of the still window around an image, must be "
                       "seconds above 0 and at most 10, got -3"),
    ({"window_s": math.inf}, "PoseSourceOptions.window_s, .* got inf"),
    ({"max_speed": SpeedLimit(math.nan, 1.0)}, r"`max_speed` must be a speed limit whose two speeds are above 0"),
    ({"max_speed": SpeedLimit(0.0, 1.0)}, "`max_speed` must be a speed limit"),
    ({"max_speed": 5}, "`max_speed` must be a speed limit .*, got 5"),
])
def test_time_options_no_pose_file_could_use_are_refused_even_for_a_per_image_table(tmp_path, values, message):
    # a per-image table uses none of them: they are refused all the same, as a typo in them would be
    files = _images(tmp_path / "img", ["a.png", "b.png"])
    write_robot_csv(tmp_path / "robot.csv", ["a.png", "b.png"], np.array([[0.4, 0, 0.3, 0, 3, 0]] * 2))
    with pytest.raises(UsageError, match=message):
        load_poses_for_images(files, tmp_path / "robot.csv", None, PoseSourceOptions(**values))
    good = {"time_offset": 0.25, "window_s": 10.0, "max_speed": SpeedLimit(math.inf, math.inf)}
    result, notes, _ = load_poses_for_images(files, tmp_path / "robot.csv", None, PoseSourceOptions(**good))
    assert result.image_names == ["a.png", "b.png"]
    assert any("`time_offset` are not used" in n for n in notes)


def test_options_that_do_not_apply_are_usage_errors(tmp_path):
    files = _images(tmp_path / "img", ["a.png"])
    write_robot_csv(tmp_path / "robot.csv", ["a.png"], np.array([[0.4, 0, 0.3, 0, 3, 0]]))
    with pytest.raises(UsageError, match="`pose_field` applies to RTDE recordings"):
        load_poses_for_images(files, tmp_path / "robot.csv", None, PoseSourceOptions(pose_field="target_TCP_pose"))
    rec = tmp_path / "rec.csv"
    rec.write_text("timestamp," + ",".join(f"actual_TCP_pose_{i}" for i in range(6)) + "\n1.0,0.4,0,0.3,0,3,0\n"
                   "1.008,0.4,0,0.3,0,3,0\n")
    with pytest.raises(UsageError, match="always metres and rotation vectors"):
        load_poses_for_images(files, rec, None, {"pose_units": "mm"})
    with pytest.raises(PoseFileError, match=r"robot.csv:1: no 'timestamp' column in the header: not an RTDE recording"):
        load_poses_for_images(files, tmp_path / "robot.csv", None, PoseSourceOptions(pose_format="ur-rtde"))


# ------------------------------------------------------------------ time-stamped logs


def _log(path: Path, t: np.ndarray, x: np.ndarray, ry: float = 3.0) -> Path:
    rows = [f"{ti:.6f},{xi:.6f},0,0.3,0,{ry},0" for ti, xi in zip(t, x)]
    path.write_text("time,x,y,z,rx,ry,rz\n" + "\n".join(rows) + "\n")
    return path


def test_pose_log_with_time_column_and_given_offset(tmp_path):
    # another robot's log: degrees, a time column, still at x = 0.4 until 2 s, then moving
    t = np.arange(0.0, 4.0, 0.01)
    x = 0.4 + 0.1 * np.clip(t - 2.0, 0.0, 1.0)
    log = _log(tmp_path / "log.csv", t, x, ry=180.0)
    files = _images(tmp_path / "img", ["shot_1.000.png", "shot_2.500.png", "shot_3.700.png"])
    opts = PoseSourceOptions(angle_units="deg", image_time_regex=r"shot_(?P<t>[0-9.]+)\.png", time_offset=0.25)
    result, notes, skipped = load_poses_for_images(files, log, None, opts)
    assert result.image_names == ["shot_1.000.png", "shot_3.700.png"]
    np.testing.assert_allclose(result.gripper2base[:, 0, 3], [0.4, 0.5], atol=1e-9)
    np.testing.assert_allclose(result.gripper2base[0, :3, :3],
                               transform_from_pose_rotvec([0, 0, 0, 0, np.pi, 0])[:3, :3], atol=1e-9)
    assert "moved (100.0 mm/s" in skipped["shot_2.500.png"]
    assert any("matched to images by time" in n for n in notes)
    assert any("clock offset +0.2500 s (`time_offset`)" in n for n in notes)
    assert result.lines == [2 + 125, 2 + 395]  # line of the nearest log row


def test_session_times_and_file_modification_times(tmp_path):
    t = np.arange(100.0, 104.0, 0.01)
    log = _log(tmp_path / "log.csv", t, np.full_like(t, 0.4))
    files = _images(tmp_path / "img", ["a.png", "b.png"])
    session = tmp_path / "session.yaml"
    # host times with the offset capture measured
    write_yaml(session, {"clock_offset_s": -1_699_999_899.0,
                         "samples": [{"image": "a.png", "host_time": 1_700_000_000.0},
                                     {"image": "b.png", "host_time": 1_700_000_002.5}]})
    result, notes, skipped = load_poses_for_images(files, log, session)
    assert result.image_names == ["a.png", "b.png"] and not skipped
    assert any("(clock_offset_s)" in n for n in notes)
    # nothing in session.yaml: modification times, flagged, and outside the log's clock
    write_yaml(session, {"setup": "eye-in-hand"})
    for k, f in enumerate(files):
        os.utime(f, (1_700_000_000.0 + k, 1_700_000_000.0 + k))
    with pytest.raises(DataError, match="lie outside the robot recording"):
        load_poses_for_images(files, log, session)
    result, notes, _ = load_poses_for_images(files, log, session, PoseSourceOptions(time_offset=-1_699_999_899.0))
    assert result.image_names == ["a.png", "b.png"]
    assert any("UNRELIABLE" in n for n in notes)
    for f in files:
        os.utime(f, (1_700_000_000.0, 1_700_000_000.0))
    with pytest.raises(DataError, match="same modification time"):
        load_poses_for_images(files, log, session)


def test_no_image_gets_a_pose_is_an_error(tmp_path):
    t = np.arange(0.0, 2.0, 0.01)
    log = _log(tmp_path / "log.csv", t, 0.4 + 0.1 * t)  # always moving
    files = _images(tmp_path / "img", ["shot_0.5.png", "shot_1.5.png"])
    with pytest.raises(DataError, match="no image got a robot pose .* 2 taken while the arm moved.*raise `max_speed`"):
        load_poses_for_images(files, log, None, PoseSourceOptions(image_time_regex=r"shot_(?P<t>[0-9.]+)\.png"))
    # the advice is right: with the limit raised above the arm's 100 mm/s both images get a pose
    result, _, skipped = load_poses_for_images(
        files, log, None,
        PoseSourceOptions(image_time_regex=r"shot_(?P<t>[0-9.]+)\.png", max_speed=parse_max_speed("150")),
    )
    assert result.image_names == ["shot_0.5.png", "shot_1.5.png"] and not skipped


def test_detections_from_the_offset_pass_are_reused(eye_in_hand_session):
    # --time-offset auto detects the board to estimate the clock offset; gather_observations
    # must take those outcomes instead of detecting every image a second time.
    from handeye_cli.core.model import DetectionOutcome
    from handeye_cli.io.board_file import load_board
    from handeye_cli.io.camera_file import load_camera
    from handeye_cli.io.poses import read_robot_csv
    from handeye_cli.io.session import list_images
    from handeye_cli.pipeline.observe import DetectionPass, gather_observations

    s = eye_in_hand_session
    board, camera = load_board(s / "board.yaml"), load_camera(s / "camera.yaml")
    kept: dict = {}
    found = board_poses_from_detection(board, camera, jobs=1, keep=kept)(list_images(s / "images"))
    assert sorted(kept) == sorted(p.name for p in list_images(s / "images")) and len(found) == len(kept)
    poses = read_robot_csv(s / "robot.csv")
    fresh = gather_observations(s / "images", poses, board, camera, "eye-in-hand", DetectionPass(jobs=1))
    reused = gather_observations(s / "images", poses, board, camera, "eye-in-hand",
                                 DetectionPass(jobs=1, detected=kept))
    assert reused.images == fresh.images
    np.testing.assert_allclose(reused.target2cam, fresh.target2cam, atol=1e-12)
    # what is passed in is what is used: an outcome planted for one image decides that image
    first = fresh.images[0]
    planted = {**kept, first: DetectionOutcome(first, None, "planted outcome")}
    obs = gather_observations(s / "images", poses, board, camera, "eye-in-hand",
                              DetectionPass(jobs=1, detected=planted))
    assert first not in obs.images and obs.skipped[first] == "planted outcome"
