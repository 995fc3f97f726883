"""A filmed calibration: a continuous frame sequence while the arm moves through stations,
and the ur_rtde recording of the same run.

The arm (the RTDE controller emulator, a separate process) moves through stations drawn by
the simulator's rig, dwelling at each; the real ur_rtde client records the run
(``startFileRecording``). Frames are rendered at a fixed rate over the whole run from the
arm's pose at each frame's time (the emulator's own trajectory model), named by the host
clock (``frame_<host seconds>.png``, host = controller time - the clock offset), so that
``handeye solve`` has to pick the still frames itself (``--max-speed``) and match them by
time. During a dwell the frame is rendered from the station's true pose; the recording
holds the reported (noisy) one, as a real robot's does.
Used by tests/app/test_video_session.py and benchmarks/video_session.py.
"""

from __future__ import annotations

import os
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from handeye_cli.core.camera import CameraIntrinsics
from handeye_cli.core.geometry import invert_transform, pose_rotvec_from_transform, transform_from_pose_rotvec
from handeye_cli.io.board_file import write_board
from handeye_cli.io.camera_file import write_camera
from handeye_cli.pipeline.simulate import PRINT_MARGIN_M, default_camera, default_rig, simulate_poses
from handeye_cli.vision.render import RenderStyle, render_view
from handeye_cli.vision.targets import board_texture
from tests.support import rtde_emulator as emu
from tests.support.emulator_process import free_loopback_host, running_emulator

#: controller time of the trajectory's start, and the host clock's offset from it:
#: t_controller = t_host + CLOCK_OFFSET_S
START_S = 500.0
CLOCK_OFFSET_S = START_S - 1_718_000_000.0 - 0.271


@dataclass(frozen=True)
class VideoSession:
    root: Path  # images/ (the frames), board.yaml, camera.yaml
    recording: Path  # the ur_rtde recording
    cam2gripper: np.ndarray  # the truth
    frames: int
    still_frames: int  # frames taken during a dwell, away from its ends
    seconds: float  # controller time covered


def make_video_session(
    root: Path, stations: int = 8, fps: float = 10.0, dwell_s: float = 1.0, move_s: float = 1.0,
    image_size: tuple[int, int] = (640, 480), seed: int = 3, time_scale: float = 8.0,
) -> VideoSession:
    import rtde_receive

    rng = np.random.default_rng(seed)
    rig = default_rig("eye-in-hand", camera=default_camera(image_size))
    sim = simulate_poses(rig, stations, rng)
    trajectory = {
        "start_time_s": START_S,
        "move_s": move_s,
        "stations": [{"pose": [float(v) for v in pose_rotvec_from_transform(g)], "dwell_s": dwell_s}
                     for g in sim.gripper2base_reported],
    }
    model = emu.Trajectory.from_dict(trajectory)
    root.mkdir(parents=True, exist_ok=True)
    recording = root / "rtde_recording.csv"
    host = free_loopback_host()
    with running_emulator(trajectory, host, time_scale=time_scale):
        receiver = rtde_receive.RTDEReceiveInterface(host, 125.0, [])
        try:
            assert receiver.startFileRecording(str(recording))
            deadline = time.monotonic() + 60.0 + model.duration_s / time_scale
            while receiver.getTimestamp() < START_S + model.duration_s + 0.2 and time.monotonic() < deadline:
                time.sleep(0.005)
            assert receiver.stopFileRecording()
        finally:
            receiver.disconnect()
    # dwell intervals (trajectory time) of each station
    dwells, t = [], 0.0
    for k in range(stations):
        if k:
            t += move_s
        dwells.append((t, t + dwell_s))
        t += dwell_s
    texture = board_texture(rig.board, px_per_square=120)
    extent = rig.board.size_m
    images = root / "images"
    images.mkdir(exist_ok=True)
    taus = np.arange(0.0, model.duration_s, 1.0 / fps)
    still = 0

    def render(k_tau: tuple[int, float]) -> None:
        k, tau = k_tau
        station = next((s for s, (lo, hi) in enumerate(dwells) if lo <= tau <= hi), None)
        if station is not None:
            g2b = sim.gripper2base_true[station]
        else:
            g2b = transform_from_pose_rotvec(model.tcp2base_at(tau))
        target2cam = invert_transform(g2b @ rig.cam2hand) @ rig.target2world
        img = render_view(texture, extent, target2cam,
                          CameraIntrinsics(rig.camera.camera_matrix, rig.camera.dist_coeffs, image_size),
                          np.random.default_rng(seed * 100_000 + k), RenderStyle(margin_m=PRINT_MARGIN_M))
        host_s = START_S + tau - CLOCK_OFFSET_S
        cv2.imwrite(str(images / f"frame_{host_s:.4f}.png"), img)

    with ThreadPoolExecutor(max_workers=os.cpu_count() or 1) as pool:
        list(pool.map(render, enumerate(taus)))
    for tau in taus:
        still += any(lo + 0.1 <= tau <= hi - 0.1 for lo, hi in dwells)
    write_board(root / "board.yaml", rig.board)
    write_camera(root / "camera.yaml", rig.camera)
    return VideoSession(root, recording, rig.cam2hand, len(taus), still, float(model.duration_s))
