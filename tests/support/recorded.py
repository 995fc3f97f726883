"""A stop-and-go session recorded by the real ur_rtde client against the RTDE emulator.

One emulator run replays a trajectory through stations where rendered images were
"taken" (``handeye_cli.pipeline.simulate``), recorded by
``RTDEReceiveInterface.startFileRecording`` with all ~157 default columns. Truth comes
from the trajectory definition (station times and poses), never from a reader under test.
Used by tests/io/test_recordings.py and the verify-with-a-recording tests
(``recorded`` fixture in tests/conftest.py).
"""

from __future__ import annotations

import shutil
import time
from pathlib import Path

import numpy as np
import pytest

from handeye_cli.core.geometry import pose_rotvec_from_transform
from handeye_cli.io.session import list_images
from handeye_cli.io.yamlio import write_yaml
from handeye_cli.pipeline.simulate import SimulateOptions, simulate_session
from tests.support.emulator_process import free_loopback_host, running_emulator

try:
    import rtde_receive
except ImportError:  # pragma: no cover - ur_rtde missing
    rtde_receive = None

#: for tests of the recorded session: skipped without ur_rtde, and slow (an emulator run)
def needs_ur_rtde(test):  # type: ignore[no-untyped-def]
    return pytest.mark.slow(pytest.mark.skipif(rtde_receive is None, reason="ur_rtde is not installed")(test))

START_S = 1000.0
TIME_SCALE = 4.0  # 125 Hz wall clock -> one package per 32 ms of controller time
N_IMAGES = 8
MOVE_S = 0.6
TRUE_OFFSET_S = START_S - 1718000000.0 - 0.437  # t_robot = t_host + offset


class RecordedSession:
    """What the module fixture produced, and the truth behind it."""

    def __init__(self, root: Path, sim, trajectory: dict, recording: Path, image_times: dict[str, float],
                 moving_image: str, dwell_intervals: list[tuple[float, float]]):
        self.root = root
        self.sim = sim
        self.trajectory = trajectory
        self.recording = recording
        self.image_times = image_times  # image name -> controller time it was "taken"
        self.moving_image = moving_image
        self.dwell_intervals = dwell_intervals  # controller times of every station's dwell

    @property
    def images(self) -> list[Path]:
        return list_images(self.root / "images")


def _schedule(trajectory: dict) -> tuple[list[tuple[float, float]], list[tuple[float, float]]]:
    """Dwell and move intervals (controller time) from the trajectory definition."""
    dwells, moves = [], []
    t = trajectory["start_time_s"]
    for k, station in enumerate(trajectory["stations"]):
        if k > 0:
            moves.append((t, t + trajectory["move_s"]))
            t += trajectory["move_s"]
        dwells.append((t, t + station["dwell_s"]))
        t += station["dwell_s"]
    return dwells, moves


def make_recorded_session(tmp_path_factory) -> RecordedSession:
    if rtde_receive is None:
        pytest.skip("ur_rtde is not installed")
    root = tmp_path_factory.mktemp("recorded")
    sim = simulate_session(root, SimulateOptions(n_poses=N_IMAGES, seed=11, image_size=(640, 480)))
    rng = np.random.default_rng(5)
    station_poses = pose_rotvec_from_transform(sim.gripper2base_reported)
    # an approach station before the first image and a retreat after the last, no images there
    first = station_poses[0] + np.r_[0.0, 0.03, 0.04, 0.1, -0.1, 0.05]
    last = station_poses[-1] + np.r_[0.02, 0.0, 0.05, -0.08, 0.1, 0.0]
    poses = [first, *station_poses, last]
    dwell = np.r_[1.0, rng.uniform(0.7, 1.1, N_IMAGES), 1.0]
    trajectory = {
        "start_time_s": START_S,
        "move_s": MOVE_S,
        "stations": [{"pose": [float(v) for v in p], "dwell_s": float(d)} for p, d in zip(poses, dwell)],
    }
    dwells, moves = _schedule(trajectory)
    end_s = dwells[-1][1]
    recording = root / "rtde_recording.csv"
    host = free_loopback_host()
    with running_emulator(trajectory, host, time_scale=TIME_SCALE):
        receiver = rtde_receive.RTDEReceiveInterface(host, 125.0, [])
        try:
            assert receiver.startFileRecording(str(recording))
            deadline = time.monotonic() + 30.0
            while receiver.getTimestamp() < end_s + 0.1 and time.monotonic() < deadline:
                time.sleep(0.005)
            assert receiver.stopFileRecording()
        finally:
            receiver.disconnect()
    # every image "taken" in the middle part of its station's dwell
    names = [f"{k:03d}.png" for k in range(N_IMAGES)]
    image_times = {}
    for k, name in enumerate(names):
        lo, hi = dwells[k + 1]
        image_times[name] = float(lo + (hi - lo) * rng.uniform(0.35, 0.65))
    # and one taken in the middle of the move to the fifth station
    moving = "moving.png"
    shutil.copyfile(root / "images" / "004.png", root / "images" / moving)
    lo, hi = moves[4]
    image_times[moving] = 0.5 * (lo + hi)
    return RecordedSession(root, sim, trajectory, recording, image_times, moving, dwells)


def write_session_times(path: Path, image_times: dict[str, float], host_offset_s: float | None = None) -> None:
    """session.yaml as handeye capture writes it: samples with controller and host time."""
    samples = []
    for name, t in image_times.items():
        entry = {"image": name, "host_time": t - TRUE_OFFSET_S}
        if host_offset_s is None:
            entry["controller_time"] = t
        samples.append(entry)
    data = {"setup": "eye-in-hand", "samples": samples}
    if host_offset_s is not None:
        data["clock_offset_s"] = host_offset_s
    write_yaml(path, data)


