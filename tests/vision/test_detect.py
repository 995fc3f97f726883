"""Detection (vision/detect.py and the targets' finders): every target is found in its own
texture; images are untrusted: sizes come from the header before decoding, the decoders'
own messages stay off the terminal, and detection is bounded (boards, the SB fallback)."""

from __future__ import annotations

import struct
import time
import zlib
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest

from handeye_cli.core.errors import BoardFileError, ImageFileError
from handeye_cli.pipeline.simulate import SimulateOptions, simulate_session
from handeye_cli.vision import detect
from handeye_cli.vision.detect import (
    MAX_IMAGE_PIXELS,
    UNREADABLE,
    BoardDetector,
    detect_images,
    image_header_size,
    read_gray,
)
from handeye_cli.vision.targets import TARGETS, Chessboard, CircleGrid, board_texture, chessboard

from .test_targets import EXAMPLES


@pytest.mark.parametrize("kind", list(TARGETS))
def test_every_registered_target_is_found_in_its_own_texture(kind):
    board = EXAMPLES[kind]
    texture = board_texture(board, 40)
    white = 0 if getattr(board, "white_on_black", False) else 255
    image = cv2.GaussianBlur(cv2.copyMakeBorder(texture, 80, 80, 80, 80, cv2.BORDER_CONSTANT, value=white), (0, 0), 1.0)
    detection = BoardDetector(board).detect(image, "texture.png").detection
    assert detection is not None and detection.image == "texture.png"
    assert detection.image_size == (image.shape[1], image.shape[0])
    np.testing.assert_array_equal(detection.corner_ids, np.arange(board.corner_count))  # all, in id order
    np.testing.assert_array_equal(detection.object_points, board.corner_points())
    # pixel (u, v) covers [u, u + 1] of the texture: a point at x sits at pixel 80 + x * 40 / unit - 0.5
    expected = 80 + board.corner_points()[:, :2] * 40 / board.unit_m - 0.5
    assert np.abs(detection.image_points - expected).max() < 0.5


def test_what_is_not_found_is_said_per_target():
    blank = np.full((300, 400), 255, np.uint8)
    reasons = {kind: BoardDetector(board).detect(blank, "blank.png").reason for kind, board in EXAMPLES.items()}
    assert reasons == {"charuco": "no board markers found", "chessboard": "chessboard not found",
                       "circles": "asymmetric circle grid not found", "aprilgrid": "no AprilTags found"}


def test_white_on_black_circles_are_found_as_printed_and_inverted(tmp_path):
    board = CircleGrid(5, 4, 0.03, white_on_black=True)
    texture = board_texture(board, 60)
    assert texture[0, 0] == 0 and texture[60, 60] == 255  # black area, white circle at the first centre
    simulate_session(tmp_path / "s", SimulateOptions(n_poses=3, seed=2, image_size=(640, 480)), board=board, jobs=2)
    for path in sorted((tmp_path / "s" / "images").glob("*.png")):
        gray = read_gray(path)
        for image in (gray, cv2.bitwise_not(gray)):  # either polarity: the other one is tried
            for b in (board, replace(board, white_on_black=False)):
                assert BoardDetector(b).detect(image, path.name).detection is not None


def png_bomb(path: Path, width: int, height: int) -> Path:
    """A valid grey PNG of ``width`` x ``height`` zeros: under 1 MB on disk for 100+ megapixels."""
    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    comp = zlib.compressobj(9)
    row = b"\x00" * (width + 1)
    body = b"".join(comp.compress(row) for _ in range(height)) + comp.flush()
    header = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header) + chunk(b"IDAT", body) + chunk(b"IEND", b""))
    return path


@pytest.fixture(scope="module")
def bomb(tmp_path_factory) -> Path:
    """11000 x 10000 (110 megapixels, just past the limit) in about 0.3 MB."""
    return png_bomb(tmp_path_factory.mktemp("bomb") / "bomb.png", 11000, 10000)


def _noise(shape=(123, 457, 3)) -> np.ndarray:
    return (np.random.default_rng(0).random(shape) * 255).astype(np.uint8)


@pytest.mark.parametrize(
    "ext, params",
    [(".png", []), (".jpg", []), (".jpg", [cv2.IMWRITE_JPEG_PROGRESSIVE, 1]), (".bmp", []), (".tif", []),
     (".pgm", []), (".ppm", []), (".pbm", []), (".pam", []), (".webp", []), (".webp", [cv2.IMWRITE_WEBP_QUALITY, 101])],
)
def test_header_sizes_of_every_format_opencv_writes(tmp_path, ext, params):
    img = _noise()[:, :, 0] if ext in (".pgm", ".pbm") else _noise()
    ok, buf = cv2.imencode(ext, img, params)
    assert ok
    path = tmp_path / f"x{ext}"
    path.write_bytes(buf.tobytes())
    assert image_header_size(path) == (457, 123)
    assert read_gray(path).shape == (123, 457)


def test_jpeg_frame_header_after_large_metadata(tmp_path):
    ok, buf = cv2.imencode(".jpg", _noise())
    data = buf.tobytes()
    app = b"\xff\xe1" + struct.pack(">H", 65535) + b"\x00" * 65533  # a full-size EXIF-like segment
    path = tmp_path / "exif.jpg"
    path.write_bytes(data[:2] + app * 3 + data[2:])
    assert image_header_size(path) == (457, 123)
    assert read_gray(path).shape == (123, 457)


@pytest.mark.parametrize(
    "content",
    [b"not a png", b"\x89PNG\r\n\x1a\n", b"\xff\xd8\xff", b"GIF89a" + b"\x00" * 20, b"P5\n# only a comment\n",
     b"RIFF\x00\x00\x00\x00WEBPVP8 ", b"II*\x00\xff\xff\xff\x7f", b""],
)
def test_unknown_or_cut_headers_are_unreadable_not_decoded(tmp_path, content):
    path = tmp_path / "x.png"
    path.write_bytes(content)
    assert read_gray(path) is None
    if content:
        with pytest.raises(ImageFileError, match="unreadable image file"):
            image_header_size(path)


def test_a_decompression_bomb_is_refused_from_its_header(bomb):
    start = time.perf_counter()
    with pytest.raises(ImageFileError) as err:
        read_gray(bomb)
    assert time.perf_counter() - start < 0.5
    assert str(err.value) == (
        f"{bomb}: 11000x10000 pixels (110 megapixels), more than the {MAX_IMAGE_PIXELS / 1e6:.3g} megapixels "
        "handeye decodes: not a calibration image"
    )
    # in a session the image is skipped with that reason
    (outcome,) = detect_images([bomb], Chessboard(9, 6, 0.02), jobs=1)
    assert outcome.detection is None and outcome.reason.startswith("11000x10000 pixels (110 megapixels)")


def test_a_huge_file_is_refused_before_it_is_read(tmp_path, monkeypatch):
    monkeypatch.setattr(detect, "MAX_IMAGE_FILE_BYTES", 1000)
    ok, buf = cv2.imencode(".bmp", _noise())
    path = tmp_path / "big.bmp"
    path.write_bytes(buf.tobytes())
    with pytest.raises(ImageFileError, match=r"MB file, more than the 0 MB handeye reads as an image"):
        read_gray(path)


def _damaged_files(tmp_path: Path) -> tuple[Path, Path]:
    """A JPEG with junk before its end marker (decodes; libjpeg warns) and a PNG with a bad byte (libpng errors)."""
    ok, buf = cv2.imencode(".jpg", _noise((480, 640, 3)))
    data = buf.tobytes()
    jpeg = tmp_path / "junk.jpg"
    jpeg.write_bytes(data[:-2] + b"\x00\x11\x22" + data[-2:])
    ok, buf = cv2.imencode(".png", _noise((64, 64, 3)))
    damaged = bytearray(buf.tobytes())
    damaged[60] ^= 0xFF
    png = tmp_path / "bad.png"
    png.write_bytes(bytes(damaged))
    return jpeg, png


def test_decoder_messages_stay_off_file_descriptor_2(tmp_path, capfd, monkeypatch):
    jpeg, png = _damaged_files(tmp_path)
    monkeypatch.delenv("HANDEYE_DEBUG", raising=False)
    capfd.readouterr()
    assert read_gray(jpeg).shape == (480, 640)  # junk after the data: still an image
    assert read_gray(png) is None
    assert capfd.readouterr().err == ""
    # the messages exist (libjpeg and libpng write them to fd 2): HANDEYE_DEBUG=1 lets them through
    monkeypatch.setenv("HANDEYE_DEBUG", "1")
    read_gray(jpeg)
    read_gray(png)
    err = capfd.readouterr().err
    assert "Corrupt JPEG data" in err and "libpng error" in err


def test_oversized_boards_are_refused_by_the_detector():
    with pytest.raises(BoardFileError, match="more than 1000 squares along a side"):
        BoardDetector(Chessboard(5000, 5000, 0.001))


def _chessboard_image(board: Chessboard, px: int, margin: int) -> np.ndarray:
    tex = board_texture(board, px_per_square=px)
    img = np.full((tex.shape[0] + 2 * margin, tex.shape[1] + 2 * margin), 255, np.uint8)
    img[margin:-margin, margin:-margin] = tex
    return cv2.GaussianBlur(img, (0, 0), 1.0)


def test_the_sb_fallback_searches_large_images_at_bounded_size(monkeypatch):
    board = Chessboard(9, 6, 0.02)
    img = _chessboard_image(board, 60, 100)  # 800 x 620
    # the corner k = (col, row) sits at margin + (col + 1) * px, pixel centres at integers
    cols, rows = np.meshgrid(np.arange(9), np.arange(6))
    truth = np.c_[cols.ravel(), rows.ravel()] * 60.0 + 100 + 60 - 0.5
    searched: list[tuple[int, int]] = []
    real_sb = cv2.findChessboardCornersSB

    def spy_sb(gray, pattern, flags):
        searched.append(gray.shape)
        return real_sb(gray, pattern, flags=flags)

    monkeypatch.setattr(chessboard.cv2, "findChessboardCorners", lambda *a, **k: (False, None))
    monkeypatch.setattr(chessboard.cv2, "findChessboardCornersSB", spy_sb)
    monkeypatch.setattr(chessboard, "SB_MAX_PIXELS", 120_000)
    found = board.detector()(img)
    assert not isinstance(found, str)
    ids, pts = found
    assert searched[0][0] * searched[0][1] <= 120_000  # searched at the bounded size ...
    order = pts if pts[0, 0] < pts[-1, 0] else pts[::-1]
    assert np.abs(order - truth).max() < 0.2  # ... and refined at full resolution


def test_unreadable_reason_is_kept_for_sessions(tmp_path):
    (tmp_path / "a.png").write_bytes(b"not a png")
    (outcome,) = detect_images([tmp_path / "a.png"], Chessboard(9, 6, 0.02), jobs=1)
    assert outcome.reason == UNREADABLE == "unreadable image file"


def test_the_board_pose_fitted_in_the_detection_threads_is_the_one_fitted_after(tmp_path):
    # detect_images_then runs the pose fit in the worker that detected the image: the same
    # numbers, bit for bit, as the fit after detection; nothing for an image without the board.
    from handeye_cli.io.board_file import load_board
    from handeye_cli.io.camera_file import load_camera
    from handeye_cli.vision.detect import detect_images_then, estimate_target2cam

    simulate_session(tmp_path / "s", SimulateOptions(n_poses=6, seed=5, image_size=(640, 480)))
    board = load_board(tmp_path / "s" / "board.yaml")
    camera = load_camera(tmp_path / "s" / "camera.yaml")
    images = sorted((tmp_path / "s" / "images").iterdir())
    blank = tmp_path / "blank.png"
    cv2.imwrite(str(blank), np.full((480, 640), 128, np.uint8))
    paths = [*images, blank]
    for jobs in (1, 2):
        found = detect_images_then(paths, board, lambda det: estimate_target2cam(det, camera), jobs=jobs)
        plain = detect_images(paths, board, jobs=jobs)
        assert [o.image for o, _ in found] == [o.image for o in plain] == [p.name for p in paths]
        assert found[-1] == (plain[-1], None) and plain[-1].detection is None
        for (outcome, pose), alone in zip(found[:-1], plain[:-1]):
            assert alone.detection is not None and outcome.detection is not None and pose is not None
            assert np.array_equal(outcome.detection.image_points, alone.detection.image_points)
            target2cam, rms = estimate_target2cam(alone.detection, camera)
            assert np.array_equal(pose[0], target2cam) and pose[1] == rms
