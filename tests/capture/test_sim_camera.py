"""The simulated camera ``--camera sim:RIG``: the rig's board as seen from the TCP pose the controller reports.

The controller is the RTDE emulator (a separate process) driven by the real ur_rtde
client; the board pose recovered from each rendered frame is compared with the rig's chain
at the pose the emulator reported.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
import yaml

from handeye_cli.capture.camera import CameraSource, parse_camera_source
from handeye_cli.core.errors import UsageError
from handeye_cli.core.geometry import transform_difference, transform_from_pose_rotvec
from handeye_cli.io.rig_file import load_rig
from handeye_cli.vision.detect import BoardDetector, estimate_target2cam
from tests.conftest import ROOT
from tests.support.emulator_process import free_loopback_host, running_emulator

pytest.importorskip("rtde_receive")
pytestmark = pytest.mark.slow

SAMPLE = ROOT / "calib_data"


def test_sim_source_names_a_rig(tmp_path):
    assert parse_camera_source(f"sim:{SAMPLE}") == ("sim", str(SAMPLE.resolve()))
    with pytest.raises(UsageError, match="no rig file"):
        parse_camera_source(f"sim:{tmp_path / 'missing.yaml'}")
    with pytest.raises(UsageError, match="needs the robot"):
        CameraSource(f"sim:{SAMPLE}").open()


def test_frames_show_the_board_from_the_reported_pose():
    """Each frame taken while the arm stands still shows the board from the pose the controller
    reports then (read by a receiver of the test's own before and after the frame), at both stations."""
    rtde_receive = pytest.importorskip("rtde_receive")
    truth = yaml.safe_load((SAMPLE / "ground_truth.yaml").read_text())
    poses = [np.array(truth["gripper2base_true"][name]) for name in ("000.png", "005.png")]
    rig = load_rig(SAMPLE)
    detector = BoardDetector(rig.board)
    host = free_loopback_host()
    # station 0 is held 10 s: a loaded machine (load 14 on 2 cores) rendered no frame within 2 s
    trajectory = {"move_s": 0.5, "stations": [{"pose": poses[0].tolist(), "dwell_s": 10.0},
                                              {"pose": poses[1].tolist(), "dwell_s": 60}]}
    with running_emulator(trajectory, host):
        receiver = rtde_receive.RTDEReceiveInterface(host, 125.0, ["actual_TCP_pose", "actual_TCP_speed"])
        camera = CameraSource(f"sim:{SAMPLE}", robot_host=host)
        camera.open()
        try:
            assert camera.image_size == (1280, 960) and "simulated" in camera.describe()
            seen: dict[int, int] = {}  # station -> frame number
            deadline = time.monotonic() + 90.0  # a hang guard only: the second station is reached 10.5 s on
            while len(seen) < 2 and time.monotonic() < deadline:
                before = np.array(receiver.getActualTCPPose())
                frame = camera.fresh_frame(after=time.monotonic())
                after = np.array(receiver.getActualTCPPose())
                station = next((k for k, pose in enumerate(poses) if np.allclose(before, pose, atol=1e-9)), None)
                if station is None or not np.array_equal(before, after):
                    time.sleep(0.05)  # moving between the stations: no known pose for this frame
                    continue
                detection = detector.detect(frame.image, "frame").detection
                assert detection is not None and len(detection.corner_ids) == rig.board.corner_count
                target2cam, _ = estimate_target2cam(detection, rig.camera)
                dt, dr = transform_difference(target2cam, rig.target2cam(transform_from_pose_rotvec(before)))
                # a single-view PnP pose of a rendered 1280x960 board: measured 0.012 / 0.022 mm and
                # 0.021 / 0.006 deg; a frame rendered from the other station would be off by centimetres
                assert dt < 0.5e-3 and np.degrees(dr) < 0.1, (station, dt, np.degrees(dr))
                seen.setdefault(station, frame.number)
            assert sorted(seen) == [0, 1] and seen[1] > seen[0], seen
        finally:
            camera.close()
            del receiver
