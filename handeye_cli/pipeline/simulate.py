"""``handeye simulate``: photo-like calibration sessions of a virtual rig, with ground truth.

A rig is a camera (pinhole + OpenCV distortion), a board, a setup and the true
hand-eye transform. Robot poses are drawn so that the board is fully in view from
varied viewpoints (tilts of 15-40 degrees, distances from ``distance_m``), the
images are rendered by :mod:`handeye_cli.vision.render`, and the robot poses written to
``robot.csv`` carry realistic noise. ``ground_truth.yaml`` holds the true
``transform`` and ``target`` in the result file's schema and the true intrinsics.

The rigs are ones that can exist (tests/pipeline/test_simulate.py checks every point):
the camera always sees the board's printed face; eye-in-hand, the board lies face up on
the table and the camera looks down at it from the tool; eye-to-hand, the board is on a
plate on the flange facing away from it (out along the tool axis), and the camera stands
in front of the tool, outside the arm's reach, never behind the flange.

Every option is checked when its :class:`SimulateOptions` is made, before anything is
written; :func:`simulate_session` writes the session into a temporary folder that becomes
``out_dir`` only at the end: a run that fails leaves nothing behind that it created.
"""

from __future__ import annotations

import math
import os
import shutil
import tempfile
from collections.abc import Iterator, Mapping
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import field, replace
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from handeye_cli.core.board import Board
from handeye_cli.core.camera import CameraIntrinsics
from handeye_cli.core.errors import UsageError, option
from handeye_cli.core.geometry import (
    invert_transform,
    pose_rotvec_from_transform,
    rotation_from_rotvec,
    transform_from_pose_rotvec,
    transform_from_rotation_translation,
)
from handeye_cli.core.limits import is_whole_number
from handeye_cli.core.model import SETUPS, TARGET_NAMES, TRANSFORM_NAMES
from handeye_cli.core.records import record
from handeye_cli.core.threads import worker_count
from handeye_cli.io.atomic import atomic_write_bytes, atomic_write_text
from handeye_cli.io.board_file import write_board
from handeye_cli.io.camera_file import camera_to_mapping, write_camera
from handeye_cli.io.poses import format_robot_csv, write_robot_csv
from handeye_cli.io.result_file import transform_block
from handeye_cli.io.yamlio import write_yaml
from handeye_cli.vision.render import RenderStyle, render_view
from handeye_cli.vision.targets import CharucoBoard, DictionarySpec, board_texture

Array = NDArray[np.float64]

#: White paper around the printed board in rendered images, metres.
PRINT_MARGIN_M = 0.012

#: Rendered image size limits (pixels). Rendering takes about 85 bytes of memory per pixel
#: and render job (measured: 185 MB at 1280x960, 500 MB at 2560x1920), so 40 megapixels
#: is about 3.4 GB per job; 8192 px a side covers every machine-vision sensor.
MIN_IMAGE_SIDE_PX = 64
MAX_IMAGE_SIDE_PX = 8192
MAX_IMAGE_MEGAPIXELS = 40

#: Largest optical blur (1-sigma, pixels). OpenCV's Gaussian blur costs time in proportion
#: to sigma (1280x960: 0.06 s at 20 px, 1.2 s at 100 px, 139 s at 1000 px), and at 50 px
#: the 30 mm squares of the default board (about 85 px wide at 0.5 m) are long gone.
MAX_BLUR_PX = 50.0

#: Largest sensor noise (1-sigma, grey levels): the images are 8-bit.
MAX_SENSOR_NOISE = 255.0


def _check_float(keyword: str, value: float, high: float | None = None, unit: str = "") -> None:
    """Refuse a ``value`` that is not finite, >= 0 and at most ``high`` (:class:`UsageError` naming ``keyword``)."""
    what = "a finite number >= 0" if high is None else f"a finite number from 0 to {high:g}{unit}"
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)) \
            or not math.isfinite(value) or value < 0 or (high is not None and value > high):
        raise UsageError(f"{option(keyword)} must be {what}, got {value!r}")


@record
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

    def __post_init__(self) -> None:
        _check_float("blur_px", self.blur_px, MAX_BLUR_PX, " px")
        _check_float("sensor_noise", self.sensor_noise, MAX_SENSOR_NOISE, " grey levels")

    @property
    def style(self) -> RenderStyle:
        """How :func:`~handeye_cli.vision.render.render_view` renders the board printed with a
        :data:`PRINT_MARGIN_M` border, with this blur and noise."""
        return RenderStyle(margin_m=PRINT_MARGIN_M, blur_sigma_px=self.blur_px, noise_sigma=self.sensor_noise)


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


@record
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
    robot : ``"6-axis"`` (poses tilted freely, :func:`default_rig`) or ``"scara"`` (4 DOF:
        x, y, z and a yaw about the base z, the tool pointing down, :func:`scara_rig`). A
        SCARA arm reports the pose of its 4 joints: the reported poses are 4-DOF ones, the
        true poses differ from them by the robot noise (in all 6 axes).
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
    robot: str = "6-axis"


#: The robots :func:`simulate_poses` can move: a 6-axis arm, or a SCARA (4 DOF: x, y, z, yaw).
ROBOTS = ("6-axis", "scara")
#: A SCARA's yaw range the poses are drawn from (about base z), degrees.
SCARA_YAW_DEG = 100.0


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
        # Camera on a stand beside the robot, 1.4 m from the base (outside the arm's reach)
        # and 0.9 m up, looking down at the space in front of the robot where the arm holds
        # the board up to it (image rows point down).
        eye = np.array([0.5, 1.0, 0.9])
        cam2base = transform_from_rotation_translation(
            _look_at(eye, np.array([0.4, 0.3, 0.4]), np.array([0.0, 0.0, -1.0])), eye
        )
        # Board on a plate on the flange, centred on the tool axis 80 mm out, its printed face
        # facing away from the flange: a half turn about the TCP's x axis, so the board's z
        # (into the board) is the TCP's -z and its front faces along the tool axis, towards
        # the camera in front of the tool.
        w_m, h_m = board.size_m
        target2gripper = transform_from_pose_rotvec([-w_m / 2, h_m / 2, 0.08, np.pi, 0.0, 0.0])
        return RigSpec(setup, board, camera, cam2base, target2gripper, distance_m=(0.55, 0.9))
    raise UsageError(f"setup must be eye-in-hand or eye-to-hand, got {setup!r}")


def scara_rig(setup: str, board: Board | None = None, camera: CameraIntrinsics | None = None) -> RigSpec:
    """A SCARA (4-axis) rig for either setup: the tool points down (TCP z = base -z).

    Eye-in-hand: the camera beside the flange, 110 mm down the tool axis, looking down with
    its optical axis 8 degrees off the tool axis; the board flat on the table, face up.
    Eye-to-hand: the board on a plate under the flange, 80 mm down the tool axis, face down
    (:func:`default_rig`'s plate); the camera on the table looking up at it, 50 mm below the
    base's xy plane. In both, the translation of ``cam2hand`` along base z (eye-to-hand) or
    the tool axis (eye-in-hand) is what a SCARA's motions leave open.
    """
    board = board or default_board()
    camera = camera or default_camera()
    if setup == "eye-in-hand":
        cam2gripper = transform_from_pose_rotvec([0.055, -0.035, 0.11, 0.12, -0.08, np.pi / 2 + 0.03])
        target2base = transform_from_pose_rotvec([0.40, -0.10, 0.02, np.pi, 0.0, 0.1])
        return RigSpec(setup, board, camera, cam2gripper, target2base, distance_m=(0.5, 0.75), robot="scara")
    if setup == "eye-to-hand":
        eye = np.array([0.35, 0.05, -0.05])
        cam2base = transform_from_rotation_translation(
            _look_at(eye, eye + np.array([0.05, -0.03, 1.0]), np.array([0.0, -1.0, 0.0])), eye
        )
        w_m, h_m = board.size_m
        target2gripper = transform_from_pose_rotvec([-w_m / 2, h_m / 2, 0.08, np.pi, 0.0, 0.0])
        return RigSpec(setup, board, camera, cam2base, target2gripper, distance_m=(0.5, 0.75), robot="scara")
    raise UsageError(f"setup must be eye-in-hand or eye-to-hand, got {setup!r}")


def scara_pose(x_m: float, y_m: float, z_m: float, yaw_rad: float) -> Array:
    """(4, 4) gripper2base of a SCARA: the TCP at (x, y, z), turned by ``yaw_rad`` about base z, tool z down."""
    return transform_from_rotation_translation(
        rotation_from_rotvec([0.0, 0.0, yaw_rad]) @ rotation_from_rotvec([np.pi, 0.0, 0.0]), np.array([x_m, y_m, z_m])
    )


def sample_scara_pose(rig: RigSpec, rng: np.random.Generator) -> Array:
    """One 4-DOF robot pose (gripper2base, ideal) of a SCARA rig with the whole board in view.

    A yaw within +-:data:`SCARA_YAW_DEG`, a camera-to-board distance from ``distance_m``; x, y
    put the point of the board the camera looks at near the board's centre.
    """
    w_m, h_m = rig.board.size_m
    centre_target = np.array([w_m / 2, h_m / 2, 0.0, 1.0])
    for _ in range(2000):
        yaw = np.deg2rad(rng.uniform(-SCARA_YAW_DEG, SCARA_YAW_DEG))
        dist = rng.uniform(*rig.distance_m)
        g2b = scara_pose(0.0, 0.0, 0.0, yaw)
        jitter = np.r_[rng.normal(scale=0.3 * w_m), rng.normal(scale=0.3 * h_m), 0.0]
        if rig.setup == "eye-in-hand":
            aim = (rig.target2world @ centre_target)[:3] + jitter
            cam_axis = g2b[:3, :3] @ rig.cam2hand[:3, 2]
            eye = aim - dist * cam_axis  # the camera dist back along its optical axis from the point it aims at
            g2b[:3, 3] = eye - g2b[:3, :3] @ rig.cam2hand[:3, 3]
            target2cam = invert_transform(g2b @ rig.cam2hand) @ rig.target2world
        else:
            aim = rig.cam2hand[:3, 3] + dist * rig.cam2hand[:3, 2] + jitter
            g2b[:3, 3] = aim - g2b[:3, :3] @ (rig.target2world @ centre_target)[:3]
            target2cam = invert_transform(rig.cam2hand) @ g2b @ rig.target2world
        if board_in_view(rig, target2cam):
            return g2b
    raise UsageError("cannot place the board fully in view of the SCARA rig: use a smaller board")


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


@record(frozen=False)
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
    if rig.robot == "scara":
        return _simulate_scara_poses(rig, n_poses, rng, bad_poses)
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
    return SimulatedSession(rig, t2c, g2b_true_arr, reported, _plant_bad_poses(reported, rng, bad_poses))


def _simulate_scara_poses(rig: RigSpec, n_poses: int, rng: np.random.Generator, bad_poses: int) -> SimulatedSession:
    """:func:`simulate_poses` for a SCARA: 4-DOF poses reported, the true ones off by the robot noise."""
    reported = np.array([sample_scara_pose(rig, rng) for _ in range(n_poses)])
    g2b_true = np.array(
        [perturb(g, rng, rig.robot_noise_mm * 1e-3, np.deg2rad(rig.robot_noise_deg)) for g in reported]
    )
    if rig.setup == "eye-in-hand":
        t2c = invert_transform(g2b_true @ rig.cam2hand) @ rig.target2world
    else:
        t2c = invert_transform(rig.cam2hand) @ g2b_true @ rig.target2world
    planted = _plant_bad_poses(reported, rng, bad_poses)
    return SimulatedSession(rig, t2c, g2b_true, reported, planted)


def _plant_bad_poses(reported: Array, rng: np.random.Generator, bad_poses: int) -> dict[int, tuple[float, float]]:
    """Make ``bad_poses`` of the ``reported`` poses (changed in place) grossly wrong; index -> (mm, deg)."""
    n_poses = len(reported)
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
    return planted


def _render_to_file(
    texture: np.ndarray, extent: tuple[float, float], camera: CameraIntrinsics, target2cam: Array, seed: int, path: str,
    quality: ImageQuality,
) -> None:
    img = render_view(texture, extent, target2cam, replace(camera, image_size=camera.image_size or (1280, 960)),
                      np.random.default_rng(seed), quality.style)
    ok, buf = cv2.imencode(".png", img)
    if not ok:  # pragma: no cover
        raise RuntimeError(f"cannot encode {path}")
    atomic_write_bytes(path, buf.tobytes())


def write_session(
    out_dir: str | os.PathLike[str], sim: SimulatedSession, seed: int, jobs: int | None = None,
    quality: ImageQuality = ImageQuality(), *, joints_rad: Array | None = None,
    truth_extra: Mapping[str, object] | None = None,
) -> Path:
    """Render the images and write a full session folder plus ``ground_truth.yaml``.

    ``joints_rad`` (N, 6), radians, base joint first: robot.csv gets the columns ``handeye
    capture`` writes (the poses, empty time columns, the joint angles). ``truth_extra``:
    more keys of ``ground_truth.yaml`` (:mod:`handeye_cli.pipeline.simulate_joints`' true arm).
    """
    out = Path(out_dir)
    images = out / "images"
    images.mkdir(parents=True, exist_ok=True)
    names = [f"{k:03d}.png" for k in range(len(sim.target2cam))]
    rig = sim.rig
    texture = board_texture(rig.board, px_per_square=120)
    jobs_n = worker_count(jobs, len(names))
    # Threads: OpenCV's remap and filters and numpy's large-array arithmetic release the GIL.
    with ThreadPoolExecutor(jobs_n) as pool:
        futures = [
            pool.submit(_render_to_file, texture, rig.board.size_m, rig.camera, t2c, seed * 100003 + k, str(images / n),
                        quality)
            for k, (t2c, n) in enumerate(zip(sim.target2cam, names))
        ]
        try:
            for fut in futures:
                fut.result()
        except BaseException:
            for fut in futures:  # a failed image (or Ctrl-C): do not render the rest
                fut.cancel()
            raise
    poses_rotvec = pose_rotvec_from_transform(sim.gripper2base_reported)
    if joints_rad is None:
        write_robot_csv(out / "robot.csv", names, poses_rotvec)
    else:
        atomic_write_text(out / "robot.csv", format_robot_csv(names, poses_rotvec, [(None, None)] * len(names),
                                                              decimals=None, joints_rad=list(joints_rad)))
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
            "robot": rig.robot,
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
            **(truth_extra or {}),
        },
        header="# handeye simulate: the truth behind this session (gripper2base_true: x,y,z m, rotation vector rad)\n",
    )
    return out


def check_image_size(image_size: tuple[int, int]) -> tuple[int, int]:
    """Return ``(width, height)`` if it is a renderable image size, else raise :class:`UsageError`.

    Each side from :data:`MIN_IMAGE_SIDE_PX` to :data:`MAX_IMAGE_SIDE_PX` pixels, and at
    most :data:`MAX_IMAGE_MEGAPIXELS` megapixels in all.
    """
    try:
        w, h = (int(v) for v in image_size)
    except (TypeError, ValueError) as err:
        raise UsageError(f"image size must be (width, height) in pixels, got {image_size!r}") from err
    text = f"{w}x{h}"
    if w < MIN_IMAGE_SIDE_PX or h < MIN_IMAGE_SIDE_PX:
        raise UsageError(f"image size {text} is too small (at least {MIN_IMAGE_SIDE_PX}x{MIN_IMAGE_SIDE_PX})")
    if w > MAX_IMAGE_SIDE_PX or h > MAX_IMAGE_SIDE_PX or w * h > MAX_IMAGE_MEGAPIXELS * 1_000_000:
        raise UsageError(
            f"image size {text} ({w * h / 1e6:.1f} megapixels) is too large: at most "
            f"{MAX_IMAGE_SIDE_PX} px a side and {MAX_IMAGE_MEGAPIXELS} megapixels"
        )
    return w, h


#: The most images a simulated session has. The benchmarks' largest is 10,000 (1.7 GB at
#: 640x480); a typo of a few more zeros would render for days and fill the disk.
MAX_SIMULATED_POSES = 100_000


@record
class SimulateOptions:
    """What :func:`simulate_session` draws and renders, each checked when the options are made.

    Attributes
    ----------
    setup : ``"eye-in-hand"`` or ``"eye-to-hand"`` (see :func:`default_rig`).
    n_poses : images to render, from 3 to :data:`MAX_SIMULATED_POSES`.
    seed : seed of every random draw (the same seed, the same session), >= 0.
    image_size : (width, height) pixels, within :func:`check_image_size`'s limits.
    robot_noise_mm, robot_noise_deg : 1-sigma of the reported robot poses per axis, >= 0.
    bad_poses : robot poses made grossly wrong (4-8 mm, 1.5-3 deg), fewer than ``n_poses``.
    quality : the images' blur and sensor noise.
    robot : one of :data:`ROBOTS`: ``"6-axis"`` (:func:`default_rig`) or ``"scara"``
        (:func:`scara_rig`: 4-DOF poses, x, y, z and a yaw about base z).

    Raises
    ------
    UsageError
        An option out of range, named by its keyword.
    """

    setup: str = "eye-in-hand"
    n_poses: int = 20
    seed: int = 0
    image_size: tuple[int, int] = (1280, 960)
    robot_noise_mm: float = 0.1
    robot_noise_deg: float = 0.01
    bad_poses: int = 0
    quality: ImageQuality = field(default_factory=ImageQuality)
    robot: str = "6-axis"

    def __post_init__(self) -> None:
        if self.robot not in ROBOTS:
            raise UsageError(f"{option('robot')} must be one of {', '.join(ROBOTS)}, got {self.robot!r}")
        if self.setup not in SETUPS:
            raise UsageError(f"{option('setup')} must be eye-in-hand or eye-to-hand, got {self.setup!r}")
        if not is_whole_number(self.n_poses) or self.n_poses < 3:
            raise UsageError(f"{option('n_poses')} must be at least 3, got {self.n_poses}")
        if self.n_poses > MAX_SIMULATED_POSES:
            raise UsageError(f"{option('n_poses')} must be at most {MAX_SIMULATED_POSES}, got {self.n_poses}: "
                             "a session of that many images takes days to render and fills the disk")
        if not is_whole_number(self.bad_poses) or not 0 <= self.bad_poses < self.n_poses:
            raise UsageError(f"{option('bad_poses')} must be between 0 and {self.n_poses - 1}, got {self.bad_poses}")
        if not is_whole_number(self.seed) or self.seed < 0:
            raise UsageError(f"{option('seed')} must be an integer >= 0, got {self.seed!r}")
        object.__setattr__(self, "image_size", check_image_size(self.image_size))
        _check_float("robot_noise_mm", self.robot_noise_mm)
        _check_float("robot_noise_deg", self.robot_noise_deg)


def check_out_dir(out: Path) -> None:
    """Refuse an ``out_dir`` that is a file, a non-empty folder, or under a file."""
    if os.path.lexists(out) and not out.is_dir():
        raise UsageError(f"{out} is a file, not a folder: give a new (or empty) folder for the session")
    if out.is_dir():
        try:
            if any(out.iterdir()):
                raise UsageError(f"{out} exists and is not empty: choose a new folder")
        except OSError as err:
            raise UsageError(f"cannot read {out}: {err.strerror or err}: choose a new folder") from err
        return
    for parent in Path(os.path.abspath(out)).parents:
        if os.path.lexists(parent):
            if not parent.is_dir():
                raise UsageError(f"cannot create {out}: {parent} is a file, not a folder")
            return


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        try:
            path.unlink()
        except FileNotFoundError:
            pass


@contextmanager
def staged_folder(out_dir: Path) -> Iterator[Path]:
    """A temporary folder to write the session into; it becomes ``out_dir`` when the block ends.

    ``out_dir`` does not exist: the temporary folder is made beside it (with any missing
    parent folders) and renamed to it. ``out_dir`` is an empty folder: the temporary folder
    is made inside it (same file system, no rights needed on the parent; the folder itself
    is kept, with its mode and whoever has it open) and its entries are moved up into it.
    On any error everything made here is removed again (``out_dir`` is left as it was) and
    an ``OSError`` becomes a :class:`UsageError`.
    """
    out = Path(os.path.abspath(out_dir))
    existed = out.is_dir()
    made_parents: list[Path] = []  # folders created above out, outermost first
    tmp: Path | None = None
    moved: list[Path] = []
    try:
        if existed:
            tmp = Path(tempfile.mkdtemp(prefix=".handeye-simulate-", suffix=".tmp", dir=out))
        else:
            missing = [p for p in reversed(out.parents) if not os.path.lexists(p)]
            for folder in missing:
                folder.mkdir()
                made_parents.append(folder)
            tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent))
            mask = os.umask(0)
            os.umask(mask)
            os.chmod(tmp, 0o777 & ~mask)  # mkdtemp makes it private (0700); give it a plain mkdir's mode
        yield tmp
        if existed:
            for entry in sorted(tmp.iterdir()):
                dest = out / entry.name
                if os.path.lexists(dest):
                    raise UsageError(f"{out_dir} is no longer empty ({entry.name} appeared): choose a new folder")
                os.rename(entry, dest)
                moved.append(dest)
            tmp.rmdir()
        else:
            os.rename(tmp, out)
    except BaseException as err:
        for dest in moved:
            _remove(dest)
        if tmp is not None:
            _remove(tmp)
        for folder in reversed(made_parents):
            try:
                folder.rmdir()
            except OSError:
                break
        if isinstance(err, OSError):
            raise UsageError(f"cannot write {out_dir}: {err.strerror or err}: choose a writable folder") from err
        raise


def simulate_session(
    out_dir: str | os.PathLike[str],
    options: SimulateOptions = SimulateOptions(),
    board: Board | None = None,
    jobs: int | None = None,
) -> SimulatedSession:
    """Simulate a session of ``options.n_poses`` images into ``out_dir``; return what was drawn.

    ``out_dir`` must be a new folder or an empty one. The options are checked when they
    are made (:class:`SimulateOptions`), before anything is written; the session is
    rendered into a temporary folder that becomes ``out_dir`` at the end, so a run that
    fails (an error, Ctrl-C) leaves ``out_dir`` as it was and no folder it made behind.
    ``board`` is the target (default: :func:`default_board`), ``jobs`` the render threads
    (None: all cores).

    Raises
    ------
    UsageError
        ``out_dir`` is a file or a folder that is not empty; the board cannot be placed
        in view; ``out_dir`` cannot be written.
    """
    o = options
    out = Path(out_dir)
    check_out_dir(out)
    rig = (scara_rig if o.robot == "scara" else default_rig)(o.setup, board=board, camera=default_camera(o.image_size))
    rig = replace(rig, robot_noise_mm=float(o.robot_noise_mm), robot_noise_deg=float(o.robot_noise_deg))
    rng = np.random.default_rng(o.seed)
    sim = simulate_poses(rig, o.n_poses, rng, bad_poses=o.bad_poses)
    with staged_folder(out) as staging:
        write_session(staging, sim, o.seed, jobs=jobs, quality=o.quality)
    return sim
