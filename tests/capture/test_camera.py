"""Camera sources: classifying ``--camera``, and a video file played like a live camera."""

from __future__ import annotations

import time

import cv2
import numpy as np

from handeye_cli.capture.camera import CameraSource, parse_camera_source


def test_parse_camera_source():
    assert parse_camera_source("0") == ("device", 0)
    assert parse_camera_source("rtsp://cam/1") == ("url", "rtsp://cam/1")
    assert parse_camera_source("v4l2src ! videoconvert ! appsink")[0] == "gstreamer"


def test_video_file_plays_at_its_frame_rate_and_loops(tmp_path):
    path = tmp_path / "ramp.avi"
    fps, levels = 20.0, [20, 60, 100, 140, 180]  # frame k of the file is uniformly grey levels[k]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, (64, 48))
    for level in levels:
        writer.write(np.full((48, 64, 3), level, np.uint8))
    writer.release()
    camera = CameraSource(str(path))
    before = time.monotonic()
    camera.open()
    try:
        assert (camera.kind, camera.fps, camera.frame_count, camera.image_size) == ("file", fps, 5, (64, 48))
        time.sleep(0.6)  # 12 frame periods: the 5-frame file has looped twice
        for _ in range(3):
            mark = time.monotonic()
            frame = camera.fresh_frame(after=mark)
            assert frame.monotonic > mark  # never a frame buffered before the request
            # frame n is delivered n / fps after opening (a little later under load, never earlier)
            late = (frame.monotonic - before) * fps - frame.number
            assert -1.0 < late < 5.0, late
            # and shows frame n mod 5 of the file: it plays in real time and loops
            assert abs(float(frame.image.mean()) - levels[frame.number % 5]) < 6
            assert abs(frame.host_time - time.time()) < 1.0
        assert camera.loops >= 2
    finally:
        camera.close()
