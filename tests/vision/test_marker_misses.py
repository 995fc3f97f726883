"""Why a marker board is not found (vision/targets/marker_misses.py): the wrong dictionary, markers too
small or blurred to read, nothing in view; on rendered images, through the board, a solve and board check."""

from __future__ import annotations

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

from handeye_cli.app.cli import main
from handeye_cli.core.camera import CameraIntrinsics
from handeye_cli.core.errors import DetectionError
from handeye_cli.core.geometry import rotation_from_rpy
from handeye_cli.io.board_file import write_board
from handeye_cli.io.poses import RobotPoses
from handeye_cli.pipeline.observe import DetectionPass, gather_observations
from handeye_cli.vision.render import RenderStyle, charuco_texture, render_view
from handeye_cli.vision.targets import AprilGrid, CharucoBoard, Chessboard, DictionarySpec
from handeye_cli.vision.targets.aprilgrid import aprilgrid_dictionary
from handeye_cli.vision.targets.charuco import cv_charuco_board
from handeye_cli.vision.targets.marker_misses import why_markers_not_found
from tests.conftest import one_line_error

PRINTED = CharucoBoard(10, 7, 0.030, 0.022, DictionarySpec(name="DICT_5X5_100"))
SIZE = (640, 480)
K = np.array([[600.0, 0.0, 320.0], [0.0, 600.0, 240.0], [0.0, 0.0, 1.0]])
CAMERA = CameraIntrinsics(K, np.zeros(5), SIZE)


def _view(distance_m: float, blur_px: float, seed: int = 1) -> np.ndarray:
    """A rendered 640x480 image of the printed board (5x5 markers) centred at ``distance_m``."""
    texture, extent = charuco_texture(cv_charuco_board(PRINTED), 40)
    target2cam = np.eye(4)
    target2cam[:3, :3] = rotation_from_rpy(np.radians([-12.0, 8.0, 20.0]))
    centre = np.array([extent[0] / 2, extent[1] / 2, 0.0])
    target2cam[:3, 3] = np.array([0.0, 0.0, distance_m]) - target2cam[:3, :3] @ centre
    return render_view(texture, extent, target2cam, CAMERA, np.random.default_rng(seed),
                       RenderStyle(blur_sigma_px=blur_px, noise_sigma=2.0))


def test_a_board_file_with_another_dictionary_is_named_with_the_one_the_markers_decode_as():
    image = _view(0.5, 0.6)
    assert PRINTED.why_not_found(image) is None  # its own markers are read: nothing to add
    for name in ("DICT_4X4_50", "DICT_6X6_250", "DICT_APRILTAG_36h11"):
        wrong = CharucoBoard(10, 7, 0.030, 0.022, DictionarySpec(name=name))
        assert isinstance(wrong.detector()(image), str)  # not found
        why = wrong.why_not_found(image)
        assert why is not None and why.startswith("its markers decode as DICT_5X5_50 markers (")
        assert why.endswith(f"not as {name}: give the board file the printed board's dictionary")
        count = int(why.split("(")[1].split(" ")[0])
        assert 20 <= count <= 35  # of the board's 35 markers


def test_markers_too_small_and_blurred_to_read_are_counted_with_their_pixels_per_bit():
    image = _view(1.1, 2.0)  # the markers ~17 px across, 2 px of blur: unreadable
    assert isinstance(PRINTED.detector()(image), str)
    why = PRINTED.why_not_found(image)
    assert why is not None and "marker-shaped squares are seen, " in why and "too few pixels to read them" in why
    squares = int(why.split(" ")[0])
    px_per_bit = float(why.split("seen, ")[1].split(" px")[0])
    assert 20 <= squares <= 40 and 1.5 < px_per_bit < 3.5


def test_an_image_without_a_board_says_nothing_marker_shaped_is_seen():
    plain = np.random.default_rng(0).normal(128, 10, (480, 640)).clip(0, 255).astype(np.uint8)
    why = why_markers_not_found(plain, cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_5X5_100), "DICT_5X5_100")
    assert why == "nothing shaped like a marker is seen: check that the board is in view, lit and in focus"
    grid = AprilGrid(6, 6, 0.030, 0.3)
    assert grid.why_not_found(plain) == why
    assert why_markers_not_found(plain, aprilgrid_dictionary(), "DICT_APRILTAG_36h11", 2) == why
    assert Chessboard(9, 6, 0.030).why_not_found(plain) is None  # no markers: nothing more to say


def replace_rows(poses: RobotPoses, rows: list[int]) -> RobotPoses:
    assert poses.image_names is not None
    return RobotPoses(poses.gripper2base[rows], [poses.image_names[k] for k in rows], poses.source,
                      [poses.lines[k] for k in rows])


def _session(tmp_path, image: np.ndarray, n: int = 3):
    images = tmp_path / "images"
    images.mkdir()
    for k in range(n):
        cv2.imwrite(str(images / f"{k:03d}.png"), image)
    names = [f"{k:03d}.png" for k in range(n)]
    poses = RobotPoses(np.tile(np.eye(4), (n, 1, 1)), names, "robot.csv", list(range(2, n + 2)))
    return images, poses


@pytest.mark.parametrize("board, expected", [
    (CharucoBoard(10, 7, 0.030, 0.022, DictionarySpec(name="DICT_4X4_50")),
     "in 000.png, its markers decode as DICT_5X5_50 markers ("),
    (PRINTED, "in 000.png, "),
])
def test_a_session_where_the_board_is_found_in_no_image_says_why(tmp_path, board, expected):
    image = _view(0.5, 0.6) if board is not PRINTED else _view(1.1, 2.0)
    images, poses = _session(tmp_path, image)
    with pytest.raises(DetectionError) as err:
        gather_observations(images, poses, board, CAMERA, "eye-in-hand", DetectionPass())
    message = str(err.value)
    assert message.startswith(f"the board ({board.describe()}) was found in none of the 3 images (")
    assert expected in message and "\n" not in message
    assert ("too few pixels to read them" in message) == (board is PRINTED)


def test_board_check_gives_the_reason_in_its_error(tmp_path):
    cv2.imwrite(str(tmp_path / "view.png"), _view(0.5, 0.6))
    write_board(tmp_path / "board.yaml", CharucoBoard(10, 7, 0.030, 0.022, DictionarySpec(name="DICT_6X6_250")))
    result = CliRunner().invoke(main, ["board", "check", str(tmp_path / "view.png")])
    assert result.exit_code == 1
    last = one_line_error(result)  # one line, no traceback
    assert last.startswith("error: view.png: no board markers found (ChArUco 10x7 squares")
    assert "its markers decode as DICT_5X5_50 markers" in last and last.endswith("printed board's dictionary")


def test_a_session_that_lost_half_its_images_notes_what_they_show(tmp_path):
    images = tmp_path / "images"
    images.mkdir()
    views = [_view(0.5, 0.6, seed=1), _view(0.52, 0.6, seed=2), _view(1.1, 2.0, seed=3), _view(1.15, 2.0, seed=4)]
    for k, view in enumerate(views):
        cv2.imwrite(str(images / f"{k:03d}.png"), view)
    g2b = np.tile(np.eye(4), (4, 1, 1))
    g2b[:, 0, 3] = [0.0, 0.05, 0.10, 0.15]
    poses = RobotPoses(g2b, [f"{k:03d}.png" for k in range(4)], "robot.csv", [2, 3, 4, 5])
    obs = gather_observations(images, poses, PRINTED, CAMERA, "eye-in-hand", DetectionPass())
    assert obs.images == ["000.png", "001.png"]
    note = next(n for n in obs.notes if n.startswith("the board was not found in 2 of 4 images; in 002.png, "))
    assert "too few pixels to read them" in note
    # one image lost of four: no note (its skip line says it)
    obs = gather_observations(images, replace_rows(poses, [0, 1, 2]), PRINTED, CAMERA, "eye-in-hand",
                              DetectionPass())
    assert not any(n.startswith("the board was not found") for n in obs.notes)


def test_intrinsics_from_images_where_the_board_is_never_found_say_why(tmp_path):
    images, _ = _session(tmp_path, _view(1.1, 2.0))
    write_board(tmp_path / "board.yaml", PRINTED)
    result = CliRunner().invoke(main, ["intrinsics", str(images), "--board", str(tmp_path / "board.yaml"),
                                       "-o", str(tmp_path / "camera.yaml")])
    assert result.exit_code == 1, result.output
    last = one_line_error(result)
    assert "was found in none of the 3 images in" in last and "): in 000.png, " in last
    assert "too few pixels to read them" in last and not (tmp_path / "camera.yaml").exists()


def test_a_board_file_with_another_layout_of_the_same_markers_is_named_with_the_keys_to_set():
    """The markers are the board's, but the board file lays them out otherwise: square counts
    swapped, counted as inner corners, or OpenCV's other pattern of an even number of rows (a
    board made before OpenCV 4.6). No corners interpolate; the layout that gives them is named."""
    printed = CharucoBoard(10, 6, 0.030, 0.022, DictionarySpec(name="DICT_5X5_100"))
    texture, extent = charuco_texture(cv_charuco_board(printed), 40)
    target2cam = np.eye(4)
    target2cam[:3, :3] = rotation_from_rpy(np.radians([-12.0, 8.0, 20.0]))
    target2cam[:3, 3] = np.array([0.0, 0.0, 0.5]) - target2cam[:3, :3] @ np.array([extent[0] / 2, extent[1] / 2, 0])
    image = render_view(texture, extent, target2cam, CAMERA, np.random.default_rng(2),
                        RenderStyle(blur_sigma_px=0.6, noise_sigma=2.0))
    assert not isinstance(printed.detector()(image), str) and printed.why_not_found(image) is None
    for wrong, what, keys in [
        (CharucoBoard(10, 6, 0.030, 0.022, printed.dictionary, legacy_pattern=True),
         "OpenCV's pattern since 4.6", "legacy_pattern: false"),
        (CharucoBoard(6, 10, 0.030, 0.022, printed.dictionary), "squares_x and squares_y swapped",
         "squares_x: 10, squares_y: 6"),
        (CharucoBoard(9, 5, 0.030, 0.022, printed.dictionary), "counts inner corners", "squares_x: 10, squares_y: 6"),
    ]:
        assert isinstance(wrong.detector()(image), str)  # not found
        why = wrong.why_not_found(image)
        assert why is not None and "-square board (" in why and what in why, why
        assert why.endswith(f"0 as the board file says: set {keys} in the board file"), why
        corners = int(why.split(" give ")[1].split(" ")[0])
        assert corners >= 30  # of the board's 45
