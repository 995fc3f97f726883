"""``handeye simulate``: photo-like calibration sessions of a virtual rig, with ground truth.

A rig is a camera (pinhole + OpenCV distortion), a board, a setup and the true
hand-eye transform. Robot poses are drawn so that the board is fully in view from
varied viewpoints (tilts of 15-40 degrees, distances from ``distance_m``), the
images are rendered by :mod:`handeye_cli.vision.render`, and the robot poses written to
``robot.csv`` carry realistic noise. ``ground_truth.yaml`` holds the true
``transform`` and ``target`` in the result file's schema and the true intrinsics.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from handeye_cli.core.board import Board, CharucoBoard, DictionarySpec
from handeye_cli.core.camera import CameraIntrinsics
from handeye_cli.core.errors import UsageError
from handeye_cli.core.geometry import (
    invert_transform,
    pose_rotvec_from_transform,
    rotation_from_rotvec,
    transform_from_pose_rotvec,
    transform_from_rotation_translation,
)
from handeye_cli.core.model import TARGET_NAMES, TRANSFORM_NAMES
from handeye_cli.io.atomic import atomic_write_bytes
from handeye_cli.io.board_file import write_board
from handeye_cli.io.camera_file import camera_to_mapping, write_camera
from handeye_cli.io.poses import write_robot_csv
from handeye_cli.io.result_file import transform_block
from handeye_cli.io.yamlio import write_yaml
from handeye_cli.vision.board import board_texture
from handeye_cli.vision.render import render_view

Array = NDArray[np.float64]

#: White paper around the printed board in rendered images, metres.
PRINT_MARGIN_M = 0.012


@dataclass(frozen=True)
class ImageQuality:
    """How clean the rendered images are: optical blur and sensor noise.

    blur_px : 1-sigma of the Gaussian point spread, pixels.
    sensor_noise : 1-sigma of the additive sensor noise, grey levels (of 255).

    The default (0.6 px, 2 grey levels) gives ChArUco corners about 0.04 px of noise
    per coordinate at 960x720; ``REAL_LIKE`` (1.0 px, 8 grey levels) about 0.085 px,
    the level of the cleanest real session in ``../shared/data`` (pumpkin, 0.08 px;
    visp 0.31 px, rosi 0.54 px).
    """

    blur_px: float = 0.6
    sensor_noise: float = 2.0


#: Images about as noisy as the cleanest real sessions (see :class:`ImageQuality`).
REAL_LIKE = ImageQuality(blur_px=1.0, sensor_noise=8.0)


def default_board() -> CharucoBoard:
    """The sample board: 10 x 7 squares of 30 mm, 22 mm markers, DICT_5X5_100."""
    return CharucoBoard(10, 7, 0.030, 0.022, DictionarySpec(name="DICT_5X5_100"))


def default_camera(image_size: tuple[int, int] = (1280, 960)) -> CameraIntrinsics:
    """A machine-vision camera with a 6 mm-class lens: mild barrel distortion."""
    w, h = image_size
    f = 1.1 * w
    k = np.array([[f, 0.0, w / 2 - 3.5], [0.0, f * 1.001, h / 2 + 2.25], [0.0, 0.0, 1.0]])
    return CameraIntrinsics(k, np.array([-0.11, 0.09, 0.0004, -0.0003, -0.02]), image_size, "file")


@dataclass(frozen=True)
class RigSpec:
    """A virtual calibration rig and how to sample its poses.

    Attributes
    ----------
    setup : ``"eye-in-hand"`` or ``"eye-to-hand"``.
    board, camera : the target and the true intrinsics.
    cam2hand : (4, 4) the true answer, ``cam2gripper`` or ``cam2base``.
    target2world : (4, 4) the true board pose, ``target2base`` or ``target2gripper``.
    distance_m : (min, max) camera-to-board distance.
    tilt_deg : (min, max) angle between the optical axis and the board normal.
    robot_noise_mm, robot_noise_deg : 1-sigma noise of the reported robot poses
        (per axis, applied in the TCP frame).
    """

    setup: str
    board: Board
    camera: CameraIntrinsics
    cam2hand: Array
    target2world: Array
    distance_m: tuple[float, float] = (0.45, 0.75)
    tilt_deg: tuple[float, float] = (12.0, 40.0)
    robot_noise_mm: float = 0.1
    robot_noise_deg: float = 0.01


def default_rig(setup: str, board: Board | None = None, camera: CameraIntrinsics | None = None) -> RigSpec:
    """A plausible UR-sized rig for either setup."""
    board = board or default_board()
    camera = camera or default_camera()
    if setup == "eye-in-hand":
        # Camera 60 mm beside and 50 mm ahead of the flange, looking along the tool axis.
        cam2gripper = transform_from_pose_rotvec([0.062, -0.041, 0.048, 0.02, -0.035, np.pi / 2 + 0.03])
        # Board flat on the table, printed side up (its z axis, into the board, points down).
        target2base = transform_from_pose_rotvec([0.45, -0.12, 0.01, np.pi, 0.0, 0.1])
        return RigSpec(setup, board, camera, cam2gripper, target2base)
    if setup == "eye-to-hand":
        # Camera on a stand 1 m from the base, looking down at the work area (image rows point down).
        eye = np.array([0.55, 1.05, 0.75])
        cam2base = transform_from_rotation_translation(
            _look_at(eye, np.array([0.45, 0.35, 0.25]), np.array([0.0, 0.0, -1.0])), eye
        )
        # Board on a plate on the flange, 80 mm out along the tool axis.
        target2gripper = transform_from_pose_rotvec([-0.15, -0.105, 0.08, 0.0, 0.0, 0.0])
        return RigSpec(setup, board, camera, cam2base, target2gripper, distance_m=(0.55, 0.9))
    raise UsageError(f"setup must be eye-in-hand or eye-to-hand, got {setup!r}")


def _look_at(eye: Array, centre: Array, up_hint: Array) -> Array:
    """Rotation (cam2ref) of a camera at ``eye`` whose optical axis (+z) points at ``centre``."""
    z = centre - eye
    z /= np.linalg.norm(z)
    x = np.cross(up_hint, z)
    if np.linalg.norm(x) < 1e-6:
        x = np.cross([1.0, 0.0, 0.0], z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return np.stack([x, y, z], axis=1)


def board_in_view(rig: RigSpec, target2cam: Array, margin_px: float = 25.0) -> bool:
    """True when every outer corner of the board projects inside the image with a margin."""
    w_m, h_m = rig.board.size_m
    m = PRINT_MARGIN_M
    corners = np.array([[-m, -m, 0], [w_m + m, -m, 0], [w_m + m, h_m + m, 0], [-m, h_m + m, 0]], dtype=float)
    cam_pts = (target2cam[:3, :3] @ corners.T).T + target2cam[:3, 3]
    if np.any(cam_pts[:, 2] < 0.05):
        return False
    normal_cam = target2cam[:3, 2]  # board z (into the board), seen from the front: z_cam . normal > 0
    if normal_cam @ (cam_pts.mean(axis=0) / np.linalg.norm(cam_pts.mean(axis=0))) < 0.2:
        return False
    rvec, _ = cv2.Rodrigues(target2cam[:3, :3])
    proj, _ = cv2.projectPoints(corners, rvec, target2cam[:3, 3], rig.camera.camera_matrix, rig.camera.dist_coeffs)
    proj = proj.reshape(-1, 2)
    w, h = rig.camera.image_size or (1280, 960)
    return bool(np.all((proj > margin_px) & (proj < np.array([w, h]) - margin_px)))


def sample_target2cam(rig: RigSpec, rng: np.random.Generator) -> Array:
    """One board pose in the camera frame from the rig's distance and tilt ranges, fully in view."""
    w_m, h_m = rig.board.size_m
    centre = np.array([w_m / 2, h_m / 2, 0.0])
    for _ in range(2000):
        dist = rng.uniform(*rig.distance_m)
        tilt = np.deg2rad(rng.uniform(*rig.tilt_deg))
        azimuth = rng.uniform(0, 2 * np.pi)
        # camera on the front side of the board: target -z is towards the viewer
        direction = np.array([np.sin(tilt) * np.cos(azimuth), np.sin(tilt) * np.sin(azimuth), -np.cos(tilt)])
        aim = centre + np.r_[rng.normal(scale=0.15 * w_m), rng.normal(scale=0.15 * h_m), 0.0]
        eye = aim + dist * direction
        cam2target_rot = _look_at(eye, aim, np.array([0.0, -1.0, 0.0]))
        roll = rotation_from_rotvec([0.0, 0.0, rng.normal(scale=np.deg2rad(25.0))])
        cam2target = transform_from_rotation_translation(cam2target_rot @ roll, eye)
        target2cam = invert_transform(cam2target)
        if board_in_view(rig, target2cam):
            return target2cam
    raise UsageError("cannot place the board fully in view: use a smaller board or a larger distance range")


def perturb(a2b: Array, rng: np.random.Generator, sigma_m: float, sigma_rad: float) -> Array:
    """``a2b`` followed by a small random motion in the a frame (per-axis sigmas)."""
    delta = transform_from_pose_rotvec(np.r_[rng.normal(scale=sigma_m, size=3), rng.normal(scale=sigma_rad, size=3)])
    return a2b @ delta


@dataclass
class SimulatedSession:
    """What :func:`simulate_poses` draws: true and reported poses per image."""

    rig: RigSpec
    target2cam: Array  # (N, 4, 4) true board poses in the camera frame
    gripper2base_true: Array  # (N, 4, 4)
    gripper2base_reported: Array  # (N, 4, 4) with robot noise (and planted errors)
    bad_poses: dict[int, tuple[float, float]] = field(default_factory=dict)  # index -> (mm, deg) planted error


def simulate_poses(rig: RigSpec, n_poses: int, rng: np.random.Generator, bad_poses: int = 0) -> SimulatedSession:
    """Draw ``n_poses`` robot poses for a rig; plant ``bad_poses`` grossly wrong robot poses.

    A bad pose is off by 4-8 mm and 1.5-3 degrees, as when a pose is recorded while the
    arm still moves.
    """
    t2c = np.array([sample_target2cam(rig, rng) for _ in range(n_poses)])
    g2b_true = []
    for target2cam in t2c:
        if rig.setup == "eye-in-hand":
            # target2base = gripper2base @ cam2gripper @ target2cam
            g2b_true.append(rig.target2world @ invert_transform(rig.cam2hand @ target2cam))
        else:
            # target2gripper = base2gripper @ cam2base @ target2cam
            base2gripper = rig.target2world @ invert_transform(rig.cam2hand @ target2cam)
            g2b_true.append(invert_transform(base2gripper))
    g2b_true_arr = np.array(g2b_true)
    reported = np.array(
        [perturb(g, rng, rig.robot_noise_mm * 1e-3, np.deg2rad(rig.robot_noise_deg)) for g in g2b_true_arr]
    )
    planted: dict[int, tuple[float, float]] = {}
    if bad_poses:
        for idx in rng.choice(n_poses, size=bad_poses, replace=False):
            mm, deg = rng.uniform(4.0, 8.0), rng.uniform(1.5, 3.0)
            axis_t = rng.normal(size=3)
            axis_r = rng.normal(size=3)
            delta = transform_from_pose_rotvec(
                np.r_[axis_t / np.linalg.norm(axis_t) * mm * 1e-3, axis_r / np.linalg.norm(axis_r) * np.deg2rad(deg)]
            )
            reported[idx] = reported[idx] @ delta
            planted[int(idx)] = (float(mm), float(deg))
    return SimulatedSession(rig, t2c, g2b_true_arr, reported, planted)


def _render_to_file(
    texture: np.ndarray, extent: tuple[float, float], camera: CameraIntrinsics, target2cam: Array, seed: int, path: str,
    quality: ImageQuality,
) -> None:
    img = render_view(
        texture, extent, target2cam, camera.camera_matrix, camera.dist_coeffs,
        camera.image_size or (1280, 960), np.random.default_rng(seed), margin_m=PRINT_MARGIN_M,
        blur_sigma_px=quality.blur_px, noise_sigma=quality.sensor_noise,
    )
    ok, buf = cv2.imencode(".png", img)
    if not ok:  # pragma: no cover
        raise RuntimeError(f"cannot encode {path}")
    atomic_write_bytes(path, buf.tobytes())


def write_session(
    out_dir: str | os.PathLike[str], sim: SimulatedSession, seed: int, jobs: int | None = None,
    quality: ImageQuality = ImageQuality(),
) -> Path:
    """Render the images and write a full session folder plus ``ground_truth.yaml``."""
    out = Path(out_dir)
    images = out / "images"
    images.mkdir(parents=True, exist_ok=True)
    names = [f"{k:03d}.png" for k in range(len(sim.target2cam))]
    rig = sim.rig
    texture = board_texture(rig.board, px_per_square=120)
    jobs_n = max(1, min(jobs or os.cpu_count() or 1, len(names)))
    # Threads: OpenCV's remap and filters and numpy's large-array arithmetic release the GIL.
    with ThreadPoolExecutor(jobs_n) as pool:
        futures = [
            pool.submit(_render_to_file, texture, rig.board.size_m, rig.camera, t2c, seed * 100003 + k, str(images / n),
                        quality)
            for k, (t2c, n) in enumerate(zip(sim.target2cam, names))
        ]
        for fut in futures:
            fut.result()
    write_robot_csv(out / "robot.csv", names, pose_rotvec_from_transform(sim.gripper2base_reported))
    write_board(out / "board.yaml", rig.board)
    write_camera(out / "camera.yaml", rig.camera)
    write_yaml(
        out / "session.yaml",
        {
            "setup": rig.setup,
            "simulated": True,
            "seed": seed,
            "robot_noise_mm": rig.robot_noise_mm,
            "robot_noise_deg": rig.robot_noise_deg,
            "image_blur_px": quality.blur_px,
            "image_sensor_noise": quality.sensor_noise,
        },
        header="# handeye session file\n",
    )
    write_yaml(
        out / "ground_truth.yaml",
        {
            "setup": rig.setup,
            "transform": transform_block(TRANSFORM_NAMES[rig.setup], rig.cam2hand),
            "target": transform_block(TARGET_NAMES[rig.setup], rig.target2world),
            "camera": camera_to_mapping(replace(rig.camera, source="truth")),
            "robot_noise": {"translation_mm": rig.robot_noise_mm, "rotation_deg": rig.robot_noise_deg},
            "bad_poses": {
                names[k]: {"translation_mm": mm, "rotation_deg": deg} for k, (mm, deg) in sim.bad_poses.items()
            },
            "gripper2base_true": {
                n: pose_rotvec_from_transform(g).tolist() for n, g in zip(names, sim.gripper2base_true)
            },
        },
        header="# handeye simulate: the truth behind this session (gripper2base_true: x,y,z m, rotation vector rad)\n",
    )
    return out


def simulate_session(
    out_dir: str | os.PathLike[str],
    setup: str = "eye-in-hand",
    n_poses: int = 20,
    seed: int = 0,
    image_size: tuple[int, int] = (1280, 960),
    robot_noise_mm: float = 0.1,
    robot_noise_deg: float = 0.01,
    bad_poses: int = 0,
    board: Board | None = None,
    jobs: int | None = None,
    quality: ImageQuality = ImageQuality(),
) -> SimulatedSession:
    """Simulate a session of ``n_poses`` images into ``out_dir``; return what was drawn."""
    if n_poses < 3:
        raise UsageError(f"--poses must be at least 3, got {n_poses}")
    if bad_poses < 0 or bad_poses >= n_poses:
        raise UsageError(f"--bad-poses must be between 0 and {n_poses - 1}, got {bad_poses}")
    rig = default_rig(setup, board=board, camera=default_camera(image_size))
    rig = replace(rig, robot_noise_mm=robot_noise_mm, robot_noise_deg=robot_noise_deg)
    rng = np.random.default_rng(seed)
    sim = simulate_poses(rig, n_poses, rng, bad_poses=bad_poses)
    write_session(out_dir, sim, seed, jobs=jobs, quality=quality)
    return sim
