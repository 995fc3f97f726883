"""Hostile but realistic input files: each is one error naming the file (and line), at once
and in bounded memory, or a clear answer; never an internal error."""

from __future__ import annotations

import os
import tracemalloc

import numpy as np
import pytest

from handeye_cli.core.errors import BoardFileError, CameraFileError, PoseFileError
from handeye_cli.io import poses as poses_module
from handeye_cli.io import recordings as recordings_module
from handeye_cli.io.board_file import load_board
from handeye_cli.io.camera_file import load_camera
from handeye_cli.io.poses import MAX_IMAGE_ROWS, read_pose_table, read_robot_csv
from handeye_cli.io.recordings import read_recording, sniff_recording
from handeye_cli.io.tables import MAX_LINE_CHARS
from handeye_cli.vision.targets.base import MAX_BOARD_CORNERS
from handeye_cli.vision.targets.charuco import GENERATED_BITS, MAX_GENERATED_MARKERS, cv_dictionary

HEADER = "image,x,y,z,rx,ry,rz\n"
ROW = "{:03d}.png,0.4,0.1,0.3,0,3,0\n"


# ------------------------------------------------------------------ pose tables


def test_a_bad_row_early_in_a_huge_file_fails_at_once_in_little_memory(tmp_path):
    path = tmp_path / "robot.csv"
    with open(path, "w") as fh:
        fh.write(HEADER + "".join(ROW.format(k) for k in range(20)) + "bad.png,0.4,abc,0.3,0,3,0\n")
        fh.write("x.png,0.4,0.1,0.3,0,3,0\n" * 1_000_000)  # 24 MB after the bad row
    tracemalloc.start()
    try:
        # line 22, not the MAX_IMAGE_ROWS cap the 1000000 rows after it would reach: the rows
        # after the bad one are never parsed
        with pytest.raises(PoseFileError, match=r"robot.csv:22: column 'y': 'abc' is not a number"):
            read_robot_csv(path)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert 1_000_000 > MAX_IMAGE_ROWS
    assert peak < 2_000_000  # the file is read a line at a time (it read all 24 MB before)


def test_an_overlong_csv_field_names_file_and_line(tmp_path):
    path = tmp_path / "robot.csv"
    path.write_text(HEADER + ROW.format(0) + '"' + "a" * 300_000 + '",0.4,0.1,0.3,0,3,0\n')
    with pytest.raises(PoseFileError, match=r"robot.csv:3: not a valid CSV row \(field larger than field limit"):
        read_robot_csv(path)


def test_an_endless_line_is_refused_after_the_limit(tmp_path):
    path = tmp_path / "robot.csv"
    with open(path, "w") as fh:
        fh.write(HEADER + ROW.format(0))
        fh.write("1" * (3 * MAX_LINE_CHARS))
    with pytest.raises(PoseFileError, match=f"robot.csv:3: a line longer than {MAX_LINE_CHARS} characters"):
        read_robot_csv(path)


def test_too_many_rows_for_a_per_image_table(tmp_path, monkeypatch):
    monkeypatch.setattr(poses_module, "MAX_IMAGE_ROWS", 50)
    path = tmp_path / "robot.csv"
    path.write_text("x,y,z,rx,ry,rz\n" + "0.4,0.1,0.3,0,3,0\n" * 60)
    with pytest.raises(PoseFileError, match=r"robot.csv:52: more than 50 rows, the most handeye reads from a per-im"):
        read_robot_csv(path)
    assert MAX_IMAGE_ROWS == 100_000


def test_a_long_image_name_is_not_a_file_name(tmp_path):
    path = tmp_path / "robot.csv"
    path.write_text(HEADER + "a" * 5000 + ".png,0.4,0.1,0.3,0,3,0\n")
    with pytest.raises(PoseFileError, match="column 'image' holds 5004 characters"):
        read_robot_csv(path)


def test_not_utf8_names_the_line(tmp_path):
    path = tmp_path / "robot.csv"
    path.write_bytes((HEADER + ROW.format(0)).encode() + b"caf\xe9.png,0.4,0.1,0.3,0,3,0\n")
    with pytest.raises(PoseFileError, match=r"robot.csv:3: the robot pose file is not UTF-8 text"):
        read_robot_csv(path)


def test_a_fifo_is_refused_without_blocking(tmp_path):
    fifo = tmp_path / "robot.csv"
    os.mkfifo(fifo)
    with pytest.raises(PoseFileError, match=r"is a FIFO \(named pipe\), not a regular file"):
        read_robot_csv(fifo)
    assert sniff_recording(fifo) is None
    with pytest.raises(PoseFileError, match="robot recording .* is a FIFO"):
        read_recording(fifo)


@pytest.mark.parametrize(
    "row, message",
    [
        # no 300-digit number, and no mm hint: in millimetres it would still be 1e305 m
        ("1e308,0.1,0.3,0,3,0", r"column 'x' is 1e\+308 m: positions up to 1e\+308 m are beyond any robot's reach "
                                r"even as millimetres \(the limit is 20 m\): check the pose columns"),
        ("2500,0.1,0.3,0,3,0",
         r"column 'x' is 2500 m: positions up to 2500 m \(a 2500 m reach\).*pass `pose_units='mm'`"),
        # 2 pi + 0.717: a rotation wound once more, not degrees
        ("0.4,0.1,0.3,0,7.0,0", r"rotation vector of 7 rad in columns rx,ry,rz: more than a full turn .*the same "
                                r"rotation as 0\.7168 rad"),
        ("0.4,0.1,0.3,0,90,0", r"rotation vector of 90 rad.*look like degrees; pass `angle_units='deg'`"),
    ],
)
def test_hints_fit_the_numbers(tmp_path, row, message):
    path = tmp_path / "robot.csv"
    path.write_text("x,y,z,rx,ry,rz\n" + row + "\n")
    with pytest.raises(PoseFileError, match=message) as err:
        read_pose_table(path)
    assert len(str(err.value)) < 300
    if "1e+308" in row or "1e308" in row:
        assert "`pose_units='mm'`" not in str(err.value)
    if "7.0" in row:
        assert "`angle_units='deg'`" not in str(err.value)


def test_huge_values_in_messages_are_cut(tmp_path):
    path = tmp_path / "robot.csv"
    path.write_text("x,y,z,rx,ry,rz\n" + "9" * 10_000 + "x,0,0,0,0,0\n")
    with pytest.raises(PoseFileError, match=r"is not a number") as err:
        read_pose_table(path)
    assert len(str(err.value)) < 300


# -------------------------------------------------------------------- recordings


def _recording(path, rows: int) -> None:
    header = "timestamp," + ",".join(f"actual_TCP_pose_{i}" for i in range(6))
    with open(path, "w") as fh:
        fh.write(header + "\n")
        for k in range(rows):
            fh.write(f"{k * 0.008:.6f},0.4,0.1,0.3,0,3,0\n")


def test_a_recording_is_bounded_in_rows(tmp_path, monkeypatch):
    _recording(tmp_path / "rec.csv", 100)
    assert len(read_recording(tmp_path / "rec.csv").timestamps_s) == 100
    monkeypatch.setattr(recordings_module, "MAX_LOG_ROWS", 10)
    with pytest.raises(PoseFileError, match=r"rec.csv:12: more than 10 rows, the most handeye reads from a recording"):
        read_recording(tmp_path / "rec.csv")


def test_a_binary_recording_is_bounded_in_records(tmp_path, monkeypatch):
    header = ["timestamp", *(f"actual_TCP_pose_{i}" for i in range(6))]
    dtype = np.dtype([(f"f{k}", ">f8") for k in range(7)])
    records = np.zeros(20, dtype=dtype)
    records["f0"] = np.arange(20) * 0.008
    records["f1"], records["f3"], records["f5"] = 0.4, 0.3, 3.0
    path = tmp_path / "rec.bin"
    path.write_bytes((" ".join(header) + "\n" + " ".join(["DOUBLE"] * 7) + "\n").encode() + records.tobytes())
    rec = read_recording(path)
    assert rec.format == "record-binary" and np.allclose(rec.timestamps_s, records["f0"])
    monkeypatch.setattr(recordings_module, "MAX_LOG_ROWS", 10)
    with pytest.raises(PoseFileError, match=r"rec.bin: 20 records, more than the 10 handeye reads"):
        read_recording(path)


# ------------------------------------------------------------------ camera files


def _opencv_camera(path, rows: int, cols: int, values: int) -> None:
    data = ", ".join(["1000.0"] * values)
    path.write_text(f"%YAML:1.0\n---\ncamera_matrix: !!opencv-matrix\n   rows: {rows}\n   cols: {cols}\n   dt: d\n"
                    f"   data: [ {data} ]\n")


@pytest.mark.parametrize("rows, cols, values", [(3, 5, 4), (3, 3, 8), (100_000, 100_000, 9)])
def test_a_matrix_header_that_disagrees_with_its_data(tmp_path, rows, cols, values):
    path = tmp_path / "camera.yaml"
    _opencv_camera(path, rows, cols, values)
    tracemalloc.start()
    try:
        with pytest.raises(CameraFileError) as err:
            load_camera(path)
    finally:
        tracemalloc.stop()
    assert str(err.value) == (
        f"{path}: 'camera_matrix' says rows {rows} x cols {cols} but its data hold {values} values: "
        "fix rows/cols or the data"
    )


@pytest.mark.parametrize(
    "extra, message",
    [
        ("image_width: 1.0e+30\nimage_height: 720\n", "image_width/image_height must be whole numbers from 1 to"),
        ("image_width: -960\nimage_height: 720\n", "image_width/image_height must be whole numbers from 1 to"),
        ("image_width: 960.5\nimage_height: 720\n", "image_width/image_height must be whole numbers from 1 to"),
    ],
)
def test_camera_image_sizes_are_checked(tmp_path, extra, message):
    path = tmp_path / "camera.yaml"
    path.write_text("image_width: 960\nimage_height: 720\n".replace("image_width: 960\nimage_height: 720\n", extra)
                    + "camera_matrix: [1000, 0, 480, 0, 1000, 360, 0, 0, 1]\n")
    with pytest.raises(CameraFileError, match=message):
        load_camera(path)


def test_camera_file_that_is_a_folder_or_fifo(tmp_path):
    (tmp_path / "camera.yaml").mkdir()
    with pytest.raises(CameraFileError, match="is a folder, not a regular file"):
        load_camera(tmp_path / "camera.yaml")
    os.mkfifo(tmp_path / "cam.yaml")
    with pytest.raises(CameraFileError, match="is a FIFO"):
        load_camera(tmp_path / "cam.yaml")


# ------------------------------------------------------------------- board files


def _tripwire(what: str):
    def reached(*args: object, **kwargs: object) -> None:
        raise AssertionError(f"{what} was reached: the board file was not refused before the expensive step")

    return reached


def _charuco(dictionary: str) -> str:
    return ("type: charuco\nsquares_x: 8\nsquares_y: 6\nsquare_length: 0.03\nmarker_length: 0.022\n"
            f"dictionary: {dictionary}\n")


@pytest.mark.parametrize(
    "text, message",
    [
        (_charuco("{generate: {markers: 1000000, bits: 5}}"),
         f"markers must be 1 to {MAX_GENERATED_MARKERS}, got 1000000"),
        (_charuco("{generate: {markers: 30, bits: 1000}}"),
         f"bits \\(the marker size, bits per side\\) must be {GENERATED_BITS[0]} to {GENERATED_BITS[1]}, got 1000"),
        (_charuco("{generate: {markers: 30, bits: 5, seed: 99999999999999}}"), "seed must be 0 to 2147483647"),
        ("type: chessboard\ninner_corners_x: 100000\ninner_corners_y: 100000\nsquare_length: 0.02\n",
         "100000x100000 inner corners is more than 1000 squares along a side"),
        ("type: chessboard\ninner_corners_x: 500\ninner_corners_y: 500\nsquare_length: 0.001\n",
         f"500x500 inner corners is 250000 inner corners, more than the {MAX_BOARD_CORNERS}"),
        ("type: charuco\nsquares_x: 300\nsquares_y: 300\nsquare_length: 0.003\nmarker_length: 0.002\n"
         "dictionary: DICT_4X4_50\n", "300x300 squares is 89401 inner corners"),
        ("type: chessboard\ninner_corners_x: 9\ninner_corners_y: 6\nsquare_length: " + "9" * 500 + "\n",
         r"'square_length' must be a positive length, got 9999.*\.\.\.$"),
    ],
)
def test_board_files_beyond_the_limits_are_refused_at_once(tmp_path, monkeypatch, text, message):
    import cv2

    # The expensive steps of a board beyond the limits are OpenCV's: generating the markers
    # of a dictionary (minutes for 1000000 of them) and building the ChArUco board (its
    # corners and markers). Refused at once = refused before either is called.
    monkeypatch.setattr(cv2.aruco, "extendDictionary", _tripwire("cv2.aruco.extendDictionary"))
    monkeypatch.setattr(cv2.aruco, "CharucoBoard", _tripwire("cv2.aruco.CharucoBoard"))
    path = tmp_path / "board.yaml"
    path.write_text(text)
    with pytest.raises(BoardFileError, match=message):
        load_board(path)


def test_generated_dictionaries_are_built_once(monkeypatch):
    import cv2

    from handeye_cli.vision.targets import DictionarySpec
    from handeye_cli.vision.targets import charuco as charuco_module

    calls = []
    extend = cv2.aruco.extendDictionary

    def counted(*args: object, **kwargs: object) -> object:
        calls.append(args)
        return extend(*args, **kwargs)

    monkeypatch.setattr(cv2.aruco, "extendDictionary", counted)
    charuco_module._generated.cache_clear()  # an earlier test may have built this one
    spec = DictionarySpec(generate_markers=200, generate_bits=6, generate_seed=7)
    first = cv_dictionary(spec)
    second = cv_dictionary(spec)
    assert len(calls) == 1  # generated once (seconds of work), the second from the cache
    assert np.array_equal(first.bytesList, second.bytesList) and first is not second
