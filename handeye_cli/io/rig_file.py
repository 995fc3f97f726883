"""Rig files: the truth of a virtual rig, for the simulated camera ``--camera sim:RIG``.

A rig is what ``handeye simulate`` draws a session from: a camera (intrinsics with the
image size), a board, a setup and the true transforms. Its file has the keys of the
``ground_truth.yaml`` that ``handeye simulate`` writes into every session, so a simulated
session folder is a rig as it stands::

    setup: eye-in-hand                  # or eye-to-hand
    transform: {name: cam2gripper, matrix: [[...], ...]}   # eye-to-hand: cam2base
    target: {name: target2base, matrix: [[...], ...]}      # eye-to-hand: target2gripper
    camera: {camera_matrix: ..., distortion_coefficients: ..., image_width: ..., image_height: ...}
    board: board.yaml                   # optional: the board file, relative to the rig file
    image: {blur_px: 0.6, sensor_noise: 2.0}   # optional: rendering quality
    robot_model_true: {preset: ur5e, delta_theta_rad: [...], delta_d_m: [...], ...}   # optional

``robot_model_true`` makes the rig a digital twin of an arm whose true kinematics differ
from the nominal model its controller reports poses with (the preset plus these DH
deltas, :func:`handeye_cli.io.robot_model.perturbed_arm_from_block`): the simulated
camera then renders from the true forward kinematics of the joint angles.

``camera`` may also be the name of a camera file (relative to the rig file). The
transform blocks are those of the result file (:mod:`handeye_cli.io.result_file`): the
matrix is the transform, the other keys must agree with it. Everything is read with
``yaml.safe_load`` and checked; a bad rig is a one-line :class:`RigFileError`.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from handeye_cli.core.board import Board
from handeye_cli.core.camera import CameraIntrinsics
from handeye_cli.core.errors import DataError
from handeye_cli.core.kinematics import PerturbedArm
from handeye_cli.core.model import TARGET_NAMES, TRANSFORM_NAMES
from handeye_cli.core.records import record
from handeye_cli.io.robot_model import perturbed_arm_from_block
from handeye_cli.io.yamlio import load_yaml_mapping

Array = NDArray[np.float64]

#: The file a session folder's rig is read from.
SESSION_RIG_FILE = "ground_truth.yaml"
#: Rendering quality when the rig does not say (that of ``handeye simulate``'s default).
DEFAULT_BLUR_PX = 0.6
DEFAULT_SENSOR_NOISE = 2.0


class RigFileError(DataError):
    """A rig file is missing, malformed or inconsistent (exit status 1)."""


@record
class Rig:
    """A virtual rig.

    Attributes
    ----------
    setup : ``"eye-in-hand"`` or ``"eye-to-hand"``.
    board : the target.
    camera : intrinsics, with the image size.
    cam2hand : (4, 4) the true answer: cam2gripper (eye-in-hand) or cam2base (eye-to-hand), metres
        (the names of :class:`handeye_cli.core.plan.PlanSetup`).
    target2world : (4, 4) the board's pose: target2base (eye-in-hand) or target2gripper (eye-to-hand), metres.
    blur_px : 1-sigma optical blur of the rendered images, pixels.
    sensor_noise : 1-sigma sensor noise of the rendered images, grey levels.
    path : the file it was read from.
    arm : the true kinematics of a twin's arm (``robot_model_true``), None when the arm is
        where its controller reports it.
    """

    setup: str
    board: Board
    camera: CameraIntrinsics
    cam2hand: Array
    target2world: Array
    blur_px: float
    sensor_noise: float
    path: Path
    arm: PerturbedArm | None = None

    def target2cam(self, gripper2base: Array) -> Array:
        """(4, 4) the board in the camera frame with the TCP at ``gripper2base`` (4, 4), metres."""
        if self.setup == "eye-in-hand":
            # target2cam = cam2gripper^-1 @ gripper2base^-1 @ target2base
            return np.linalg.inv(self.cam2hand) @ np.linalg.inv(gripper2base) @ self.target2world
        # eye-to-hand: target2cam = cam2base^-1 @ gripper2base @ target2gripper
        return np.linalg.inv(self.cam2hand) @ gripper2base @ self.target2world


def _relative_file(value: Any, key: str, base: Path, where: str) -> Path:
    if not isinstance(value, str) or not value.strip():
        raise RigFileError(f"{where}: '{key}' must be a file name, got {str(value)[:40]!r}")
    path = (base / value).resolve()
    if not path.is_relative_to(base.resolve()):
        raise RigFileError(f"{where}: the {key} file {value} is not in {base}: rig files name files beside them")
    if not path.is_file():
        raise RigFileError(f"{where}: the {key} file {value} is not in {base}")
    return path


def _quality(data: Any, where: str) -> tuple[float, float]:
    if data is None:
        return DEFAULT_BLUR_PX, DEFAULT_SENSOR_NOISE
    if not isinstance(data, dict):
        raise RigFileError(f"{where}: 'image' must be a mapping with blur_px and sensor_noise")
    values = []
    for key, default, high in (("blur_px", DEFAULT_BLUR_PX, 50.0), ("sensor_noise", DEFAULT_SENSOR_NOISE, 255.0)):
        value = data.get(key, default)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not (
                math.isfinite(value) and 0 <= value <= high):
            raise RigFileError(f"{where}: image.{key} must be a number in [0, {high:g}], got {str(value)[:40]!r}")
        values.append(float(value))
    return values[0], values[1]


def load_rig(path: str | os.PathLike[str]) -> Rig:
    """Read a rig file, or the ``ground_truth.yaml`` of a simulated session folder.

    Raises
    ------
    RigFileError
        No such file, not a rig, a bad transform, camera or board (naming the file and key).
    """
    from handeye_cli.io.board_file import load_board  # loads OpenCV: not when this module is imported
    from handeye_cli.io.camera_file import camera_from_mapping, load_camera
    from handeye_cli.io.result_file import transform_from_block

    p = Path(path)
    if p.is_dir():
        if not (p / SESSION_RIG_FILE).is_file():
            raise RigFileError(
                f"{p} has no {SESSION_RIG_FILE}: give a rig file or a session written by handeye simulate"
            )
        p = p / SESSION_RIG_FILE
    if not p.is_file():
        raise RigFileError(f"rig file {p} does not exist: give a rig file or a session written by handeye simulate")
    data = load_yaml_mapping(p, "rig", RigFileError)
    where = str(p)
    setup = data.get("setup")
    if not isinstance(setup, str) or setup not in TRANSFORM_NAMES:  # a list or a mapping is no key
        raise RigFileError(f"{where}: 'setup' must be eye-in-hand or eye-to-hand, got {str(setup)[:40]!r}")
    try:
        cam2hand = transform_from_block(data, "transform", TRANSFORM_NAMES[setup], where)
        target2world = transform_from_block(data, "target", TARGET_NAMES[setup], where)
    except DataError as err:
        raise RigFileError(str(err)) from err
    camera_value = data.get("camera")
    try:
        if isinstance(camera_value, str):
            camera = load_camera(_relative_file(camera_value, "camera", p.parent, where))
        else:
            camera = camera_from_mapping(camera_value, f"{where}: camera")
        board = load_board(_relative_file(data.get("board", "board.yaml"), "board", p.parent, where))
    except RigFileError:
        raise
    except DataError as err:
        raise RigFileError(f"{where}: {err}") from err
    if camera.image_size is None:
        raise RigFileError(f"{where}: the camera has no image size: add image_width and image_height")
    blur_px, sensor_noise = _quality(data.get("image"), where)
    arm = None
    if data.get("robot_model_true") is not None:
        try:
            arm = perturbed_arm_from_block(data["robot_model_true"], where)
        except DataError as err:
            raise RigFileError(str(err)) from err
    return Rig(str(setup), board, camera, cam2hand, target2world, blur_px, sensor_noise, p, arm)


__all__ = ["Rig", "RigFileError", "load_rig"]
