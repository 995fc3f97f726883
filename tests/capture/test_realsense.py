"""``--camera realsense:RECORDING.db3`` through the real pyrealsense2: a recording made here, played back as a camera.

The recording is made by the test itself with pyrealsense2's own ``software_device`` and
``recorder`` (2.59 writes ``.db3``, the rosbag2 layout the RealSense Viewer records): a
colour stream with the render's intrinsics (Brown-Conrady, OpenCV's five coefficients),
and frames rendered for the stations the RTDE emulator replays, like test_loop.py's
video: the view of station k while the robot dwells there, plain grey while it moves.
The backend plays it at its recorded frame times, so it keeps step with the emulator as
the video does. The capture writes the recording's intrinsics to the session as
camera.yaml, and solve with it lands on the render's truth.
"""

from __future__ import annotations

import gc
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pytest
import yaml
from click.testing import CliRunner

from handeye_cli.app.cli import main
from handeye_cli.capture.camera import CameraError, CameraSource
from handeye_cli.capture.cameras import DeviceCameraError
from handeye_cli.capture.cameras.realsense import open_camera
from handeye_cli.core.geometry import pose_rotvec_from_transform
from handeye_cli.io.board_file import write_board
from handeye_cli.io.camera_file import load_camera
from handeye_cli.pipeline.simulate import default_camera, default_rig, simulate_poses
from handeye_cli.vision.render import render_view
from handeye_cli.vision.targets import board_texture
from tests.capture.session_files import csv_rows, solve_error_mm_deg
from tests.conftest import one_line_error
from tests.support.emulator_process import free_loopback_host, running_emulator

# exc_type: pyrealsense2 installed but unable to load the system's libusb-1.0 raises ImportError, not
# ModuleNotFoundError, which pytest 9 would report as an error of this module rather than skip it
rs = pytest.importorskip("pyrealsense2", exc_type=ImportError,
                         reason="pyrealsense2 (the realsense extra) is not installed, or cannot load the "
                                "system's libusb-1.0 (apt-get install libusb-1.0-0)")

try:
    import rtde_receive
except ImportError:  # pragma: no cover - ur_rtde missing
    rtde_receive = None
needs_ur_rtde = pytest.mark.skipif(rtde_receive is None, reason="ur_rtde is not installed")

IMAGE_SIZE = (640, 480)
FPS = 10
TIME_SCALE = 2.0  # controller seconds per wall second
DWELL_S = 2.0  # controller seconds at each station (1 s of wall time)
MOVE_S = 1.0
SETTLE_S = 0.4
STATIONS = 8
SERIAL = "843112070001"


@dataclass
class Recording:
    path: Path
    intrinsics: object  # the rs.intrinsics written
    trajectory: dict
    board_file: Path
    cam2gripper: np.ndarray
    frames: int


def record(path: Path, images: list[np.ndarray], camera, fps: int = FPS, spacing_s: float = 0.005) -> object:
    """Write ``images`` (grey) as a RealSense colour recording with ``camera``'s intrinsics; the rs.intrinsics.

    The frames' timestamps are ``fps`` apart; they are pushed ``spacing_s`` apart in wall
    time, which the recorder stores too (a playback in real time would play them at those
    wall times).
    """
    height, width = images[0].shape[:2]
    device = rs.software_device()
    device.register_info(rs.camera_info.name, "Intel RealSense D435 (software device)")
    device.register_info(rs.camera_info.serial_number, SERIAL)
    sensor = device.add_sensor("RGB Camera")
    intr = rs.intrinsics()
    intr.width, intr.height = width, height
    k = camera.camera_matrix
    intr.fx, intr.fy, intr.ppx, intr.ppy = k[0, 0], k[1, 1], k[0, 2], k[1, 2]
    intr.model, intr.coeffs = rs.distortion.brown_conrady, [float(c) for c in camera.dist_coeffs]
    stream = rs.video_stream()
    stream.type, stream.index, stream.uid = rs.stream.color, 0, 0
    stream.width, stream.height, stream.fps, stream.bpp, stream.fmt = width, height, fps, 3, rs.format.rgb8
    stream.intrinsics = intr
    profile = sensor.add_video_stream(stream).as_video_stream_profile()
    recorder = rs.recorder(str(path), device)  # before the sensor starts
    sensor.open(profile)
    sensor.start(rs.frame_queue(len(images) + 1))
    kept = []
    for n, grey in enumerate(images):
        pixels = np.ascontiguousarray(np.repeat(grey[:, :, None], 3, axis=2))
        kept.append(pixels)  # the frame refers to the array until it is written
        frame = rs.software_video_frame()
        frame.pixels, frame.bpp, frame.stride = pixels, 3, width * 3
        frame.timestamp, frame.domain, frame.frame_number = n * 1000.0 / fps, rs.timestamp_domain.system_time, n
        frame.profile = profile
        sensor.on_video_frame(frame)
        time.sleep(spacing_s)
    sensor.stop()
    sensor.close()
    recorder.pause()
    del recorder, device, sensor
    gc.collect()  # the file is complete when the recorder is gone
    return intr


@pytest.fixture(scope="module")
def recording(tmp_path_factory) -> Recording:
    folder = tmp_path_factory.mktemp("realsense")
    rig = replace(default_rig("eye-in-hand", camera=default_camera(IMAGE_SIZE)), distance_m=(0.35, 0.6))
    sim = simulate_poses(rig, STATIONS, np.random.default_rng(11))
    poses = pose_rotvec_from_transform(sim.gripper2base_true)
    texture = board_texture(rig.board, px_per_square=120)
    grey = np.full(IMAGE_SIZE[::-1], 128, np.uint8)
    images: list[np.ndarray] = []
    for k, target2cam in enumerate(sim.target2cam):
        view = render_view(texture, rig.board.size_m, target2cam, replace(rig.camera, image_size=IMAGE_SIZE),
                           np.random.default_rng(200 + k))
        if k > 0:
            images += [grey] * round(MOVE_S / TIME_SCALE * FPS)
        images += [view] * round((DWELL_S / TIME_SCALE + (4.0 if k == STATIONS - 1 else 0.0)) * FPS)
    path = folder / "cell.db3"
    intr = record(path, images, rig.camera)
    trajectory = {"move_s": MOVE_S, "stations": [{"pose": p.tolist(), "dwell_s": DWELL_S} for p in poses]}
    write_board(folder / "board.yaml", rig.board)
    return Recording(path, intr, trajectory, folder / "board.yaml", rig.cam2hand, len(images))


def run(*args: object):
    return CliRunner().invoke(main, [str(a) for a in args])


def test_a_recording_plays_as_a_camera_at_its_recorded_frame_rate(recording):
    camera = CameraSource(f"realsense:{recording.path}")
    camera.open()
    try:
        start = time.monotonic()
        frames = [camera.fresh_frame(after=time.monotonic(), frames=1) for _ in range(6)]
        elapsed = frames[-1].monotonic - frames[0].monotonic
        assert camera.image_size == IMAGE_SIZE
        assert frames[0].image.shape == (480, 640, 3)
        assert "Intel RealSense D435 (software device) (serial 843112070001), colour 640x480 rgb8 10 fps" \
            in camera.describe()
        meta = camera.metadata()
        assert meta["backend"] == "realsense" and meta["serial"] == SERIAL and meta["recording"] == str(recording.path)
    finally:
        camera.close()
    # 5 frame periods of 0.1 s between the first and the sixth frame read: paced, not read as fast as they decode
    assert elapsed >= 0.45, (elapsed, start)


def test_the_end_of_a_recording_stops_the_camera_with_its_reason(tmp_path):
    path = tmp_path / "short.db3"
    record(path, [np.full((48, 64), 40 * k, np.uint8) for k in range(4)], default_camera((64, 48)), spacing_s=0.02)
    camera = CameraSource(f"realsense:{path}")
    camera.open()
    levels = []
    try:
        with pytest.raises(CameraError) as stopped:
            for _ in range(10):
                levels.append(int(camera.fresh_frame(after=time.monotonic(), frames=1).image[0, 0, 0]))
    finally:
        camera.close()
    assert str(stopped.value) == "the recording short.db3 ended after 4 frames"
    assert levels[-3:] == [40, 80, 120]  # in order, none repeated (the first may be read before the loop asks)


class StallingPipeline(rs.pipeline):
    """The real pipeline, with the process held 0.3 s right after it starts (a host busy elsewhere)."""

    def start(self, *args):
        profile = super().start(*args)
        time.sleep(0.3)
        return profile


def test_a_recording_loses_no_frame_when_the_host_stalls_as_its_playback_starts(tmp_path, monkeypatch):
    # A playback starts in real time: had the backend turned that off only after the start, the
    # stall would let the four frames (pushed 20 ms apart) play and all but the last be dropped.
    path = tmp_path / "short.db3"
    record(path, [np.full((48, 64), 40 * k, np.uint8) for k in range(4)], default_camera((64, 48)), spacing_s=0.02)
    monkeypatch.setattr(rs, "pipeline", StallingPipeline)
    camera = open_camera(str(path), [])
    levels = []
    try:
        with pytest.raises(DeviceCameraError, match="ended after 4 frames"):
            for _ in range(10):
                image = camera.grab()
                if image is not None:
                    levels.append(int(image[0, 0, 0]))
    finally:
        camera.close()
    assert levels == [0, 40, 80, 120]


@needs_ur_rtde
@pytest.mark.slow
def test_auto_capture_from_a_realsense_recording_writes_its_intrinsics_and_solves_to_the_truth(tmp_path, recording):
    host = free_loopback_host()
    session = tmp_path / "session"
    with running_emulator(recording.trajectory, host, time_scale=TIME_SCALE):
        res = run("capture", "--robot", host, "--camera", f"realsense:{recording.path}", "--out", session,
                  "--board", recording.board_file, "--auto", "--count", STATIONS, "--settle", SETTLE_S,
                  "--min-motion", "5,25")
    assert res.exit_code == 0, res.output + res.stderr
    assert f"stopped: count reached; {STATIONS} samples ({STATIONS} added this run)" in res.output
    assert (f"camera.yaml: intrinsics recorded in cell.db3 (Intel RealSense D435 (software device), serial {SERIAL}, "
            "colour stream 640x480 rgb8 10 fps, model brown_conrady)") in res.output
    assert len(csv_rows(session)) == STATIONS
    # camera.yaml holds the recording's intrinsics (float32 in librealsense), with their origin in its first comment
    text = (session / "camera.yaml").read_text()
    assert text.splitlines()[2].startswith("# intrinsics: intrinsics recorded in cell.db3")
    written = load_camera(session / "camera.yaml")
    intr = recording.intrinsics
    assert written.image_size == (intr.width, intr.height)
    np.testing.assert_array_equal(written.camera_matrix, np.array(
        [[np.float32(intr.fx), 0, np.float32(intr.ppx)], [0, np.float32(intr.fy), np.float32(intr.ppy)], [0, 0, 1]],
        dtype=float))
    np.testing.assert_array_equal(written.dist_coeffs, np.array([np.float32(c) for c in intr.coeffs], dtype=float))
    meta = yaml.safe_load((session / "session.yaml").read_text())["runs"][0]["camera"]
    assert meta["backend"] == "realsense" and meta["recording"] == str(recording.path)
    # solve reads camera.yaml like any camera file, and lands on the render's truth
    mm, deg, output = solve_error_mm_deg(session, recording.cam2gripper)
    assert "focal length: kept from the camera file" in output  # the focal check, as for any camera file
    assert mm < 0.3 and deg < 0.03, (mm, deg)


@needs_ur_rtde
@pytest.mark.slow
def test_the_live_view_shows_the_realsense_frames_while_capturing(tmp_path, recording):
    """--view with a device camera: the page's preview is the recording's frames, with the board's corners."""
    import json
    import re
    import subprocess
    import sys
    import urllib.request

    host = free_loopback_host()
    session = tmp_path / "session"
    argv = [sys.executable, "-m", "handeye_cli", "capture", "--robot", host, "--camera", f"realsense:{recording.path}",
            "--out", str(session), "--board", str(recording.board_file), "--auto", "--count", "3", "--settle",
            str(SETTLE_S), "--view", "127.0.0.1:0"]
    with running_emulator(recording.trajectory, host, time_scale=TIME_SCALE):
        process = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                   stdin=subprocess.DEVNULL)
        try:
            url = None
            assert process.stdout is not None
            for line in process.stdout:
                found = re.search(r"live view: (http://127\.0\.0\.1:\d+/)", line)
                if found:
                    url = found.group(1)
                    break
            assert url is not None, "no live view line"
            previews, states = [], []
            while process.poll() is None and len(previews) < 3:
                try:
                    with urllib.request.urlopen(url + "frame.jpg?after=-1", timeout=5) as reply:
                        if reply.status == 200:
                            previews.append(reply.read())
                    with urllib.request.urlopen(url + "state.json", timeout=5) as reply:
                        states.append(json.loads(reply.read()))
                except OSError:  # the capture closed the page at its end
                    break
                time.sleep(0.2)
            out, err = process.communicate(timeout=120)
        finally:
            if process.poll() is None:
                process.kill()
    assert process.returncode == 0, out + err
    assert "stopped: count reached; 3 samples (3 added this run)" in out
    assert previews and all(p.startswith(b"\xff\xd8") for p in previews), "no JPEG preview of the camera"
    assert any(s["robot"] and s["robot"]["category"] == "ready" for s in states)


@needs_ur_rtde
@pytest.mark.parametrize(("camera", "options", "code", "expected"), [
    ("realsense:{tmp}/missing.db3", (), 1, "error: no RealSense recording {tmp}/missing.db3: give a .db3 or .bag file"),
    ("realsense:{tmp}/board.yaml", (), 1, "error: cannot play the RealSense recording {tmp}/board.yaml ("),
    ("realsense:999999999999", (), 1, "error: no RealSense with serial 999999999999 (connected: none)"),
    ("realsense:{recording}", ("exposure=100",), 2,
     "error: camera realsense:{recording}: cannot set exposure: a recording plays as it was recorded"),
])
def test_bad_realsense_sources_are_one_line(tmp_path, recording, camera, options, code, expected):
    write_board(tmp_path / "board.yaml", default_rig("eye-in-hand").board)
    fill = {"tmp": tmp_path, "recording": recording.path}
    flags = [a for o in options for a in ("--camera-option", o)]
    res = run("capture", "--robot", "127.0.0.1", "--camera", camera.format(**fill), *flags, "--out",
              tmp_path / "session", "--board", tmp_path / "board.yaml", "--auto")
    assert res.exit_code == code, res.output + res.stderr
    assert one_line_error(res).startswith(expected.format(**fill)), one_line_error(res)
    assert not (tmp_path / "session").exists()
