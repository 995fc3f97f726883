"""The result file (``handeye.yaml``) written by ``handeye solve``; every key is in docs/conventions.md.

A transform block (``transform``, ``target``) has the keys::

    name: cam2gripper                   # <src>2<dst>: maps points in src into dst
    matrix: [[...], [...], [...], [0, 0, 0, 1]]   # 4x4, metres
    translation: [x, y, z]              # metres
    quaternion_wxyz: [w, x, y, z]       # Hamilton, scalar first, w >= 0
    rotation_vector: [rx, ry, rz]       # axis * angle, radians
    rpy_deg: [roll, pitch, yaw]         # fixed-axis x-y-z (ROS/URDF), degrees

Reading, the matrix is the transform; the other keys say it again and must agree with
it (to :data:`AGREE_M` and :data:`AGREE_RAD`) when present, so that a file edited in one
place only is refused rather than verified or exported with the number not looked at.
A ``format_version`` other than :data:`FORMAT_VERSION` is refused (a newer handeye's file).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

from handeye_cli._version import __version__
from handeye_cli.core.camera import CameraIntrinsics
from handeye_cli.core.errors import ResultFileError, UsageError
from handeye_cli.core.geometry import (
    check_transform,
    quaternion_wxyz_from_rotation,
    rotation_angle,
    rotation_from_quaternion_wxyz,
    rotation_from_rotvec,
    rotation_from_rpy,
    rotvec_from_rotation,
    rpy_from_rotation,
)
from handeye_cli.core.model import TARGET_NAMES, TRANSFORM_NAMES, CalibrationResult
from handeye_cli.io.camera_file import camera_from_mapping, camera_to_mapping
from handeye_cli.io.yamlio import load_yaml_mapping, write_yaml

FORMAT_NAME = "handeye-result"
FORMAT_VERSION = 1
#: How far a block's translation may be from its matrix's, metres (files hold 17 digits).
AGREE_M = 1e-6
#: How far a block's quaternion, rotation vector or RPY may be from its matrix's rotation, radians.
AGREE_RAD = 1e-6


def transform_block(name: str, a2b: np.ndarray) -> dict[str, Any]:
    """The YAML block of one transform: matrix, translation, quaternion, rotation vector, RPY."""
    rot = a2b[:3, :3]
    return {
        "name": name,
        "matrix": [[float(v) for v in row] for row in a2b],
        "translation": [float(v) for v in a2b[:3, 3]],
        "quaternion_wxyz": [float(v) for v in quaternion_wxyz_from_rotation(rot)],
        "rotation_vector": [float(v) for v in rotvec_from_rotation(rot)],
        "rpy_deg": [float(v) for v in np.rad2deg(rpy_from_rotation(rot))],
    }


def result_to_mapping(result: CalibrationResult) -> dict[str, Any]:
    """The result file's mapping of a :class:`CalibrationResult`."""
    figures = result.summary_figures()
    out: dict[str, Any] = {
        "format": FORMAT_NAME,
        "format_version": FORMAT_VERSION,
        "handeye_version": __version__,
        "setup": result.setup,
        "method": result.method,
        "transform": transform_block(result.transform_name, result.transform),
        "target": transform_block(result.target_name, result.target),
        "camera": camera_to_mapping(result.camera),
        "images": {
            "used": list(result.images_used),
            "skipped": dict(result.images_skipped),
        },
        "residuals": {
            **figures,
            "motions_used": result.motions_used,
            "motions_dropped_near_0_or_180_deg": result.motions_dropped,
            "singular_values": [float(v) for v in result.singular_values],
            "per_image": {
                name: {
                    "reprojection_rms_px": r.reprojection_rms_px,
                    "reprojection_max_px": r.reprojection_max_px,
                    "target_translation_mm": r.target_translation_mm,
                    "target_rotation_deg": r.target_rotation_deg,
                    "pnp_rms_px": r.pnp_rms_px,
                    "corners": r.corners,
                }
                for name, r in zip(result.images_used, result.residuals)
            },
        },
        "warnings": list(result.warnings),
    }
    if result.transform_sigma is not None and result.target_sigma is not None:
        out["uncertainty"] = {
            "transform": sigma_block(result.transform_sigma),
            "target": sigma_block(result.target_sigma),
        }
    if result.closed_form is not None:
        out["closed_form"] = {
            "method": result.method.split("+")[0],
            "transform": transform_block(result.transform_name, result.closed_form[0]),
            "target": transform_block(result.target_name, result.closed_form[1]),
        }
    if result.outliers:
        out["images"]["bad_poses"] = dict(result.outliers)
    if result.corner_order_reversed:
        out["images"]["corner_order_reversed"] = list(result.corner_order_reversed)
    if result.notes:
        out["notes"] = list(result.notes)
    if result.refinement:
        out["refinement"] = dict(result.refinement)
    if result.model_choice:
        out["model_choice"] = dict(result.model_choice)
    return out


def sigma_block(sigma: np.ndarray) -> dict[str, Any]:
    """1-sigma of a transform: translation per axis of its destination frame (mm), rotation
    about the axes of its source frame (deg)."""
    return {
        "translation_mm": [float(v) * 1000.0 for v in sigma[:3]],
        "rotation_deg": [float(np.rad2deg(v)) for v in sigma[3:6]],
    }


def write_result(path: str | os.PathLike[str], result: CalibrationResult) -> None:
    """Write the result file atomically (temporary name, then rename)."""
    header = (
        "# handeye result. Frames: <src>2<dst> maps points in src into dst. Metres, radians;\n"
        "# quaternion_wxyz is (w, x, y, z). Keys: docs/conventions.md\n"
    )
    write_yaml(path, result_to_mapping(result), header=header)


def transform_from_block(data: dict[str, Any], key: str, expected_name: str, where: str) -> np.ndarray:
    """The 4x4 matrix of the transform block ``data[key]`` named ``expected_name``, checked.

    Raises
    ------
    ResultFileError
        Missing, misnamed, not a rigid transform, or its other keys contradict the matrix.
    """
    block = data.get(key)
    if not isinstance(block, dict) or "matrix" not in block:
        raise ResultFileError(f"{where}: missing '{key}.matrix'")
    if block.get("name") != expected_name:
        raise ResultFileError(
            f"{where}: '{key}.name' is {block.get('name')!r} but a {data.get('setup')} result has {expected_name!r}"
        )
    try:
        matrix = check_transform(np.asarray(block["matrix"], dtype=float), f"{key}.matrix")
    except (TypeError, ValueError, OverflowError) as err:
        raise ResultFileError(f"{where}: {err}") from err
    _check_agreement(block, key, matrix, where)
    return matrix


def _vector(block: dict[str, Any], key: str, name: str, size: int, where: str) -> np.ndarray | None:
    if name not in block:
        return None
    try:
        value = np.asarray(block[name], dtype=float)
    except (TypeError, ValueError, OverflowError):
        value = np.zeros(0)
    if value.shape != (size,) or not np.all(np.isfinite(value)):
        raise ResultFileError(f"{where}: '{key}.{name}' must be {size} finite numbers")
    return value


def _check_agreement(block: dict[str, Any], key: str, matrix: np.ndarray, where: str) -> None:
    """Refuse a block whose translation, quaternion, rotation vector or RPY contradict its matrix."""
    translation = _vector(block, key, "translation", 3, where)
    if translation is not None:
        off = float(np.linalg.norm(translation - matrix[:3, 3]))
        if off > AGREE_M:
            raise ResultFileError(
                f"{where}: '{key}.translation' is {off * 1000:.4g} mm from the translation of '{key}.matrix': "
                "the file was edited in one place; make them agree (the matrix is what handeye uses)"
            )
    rotations = {
        "quaternion_wxyz": (4, rotation_from_quaternion_wxyz),
        "rotation_vector": (3, rotation_from_rotvec),
        "rpy_deg": (3, lambda v: rotation_from_rpy(np.deg2rad(v))),
    }
    for name, (size, to_matrix) in rotations.items():
        value = _vector(block, key, name, size, where)
        if value is None:
            continue
        try:
            rotation = to_matrix(value)
        except ValueError as err:  # a zero quaternion
            raise ResultFileError(f"{where}: '{key}.{name}': {err}") from err
        off = float(rotation_angle(rotation.T @ matrix[:3, :3]))
        if off > AGREE_RAD or (name == "quaternion_wxyz" and abs(float(np.linalg.norm(value)) - 1.0) > 1e-6):
            raise ResultFileError(
                f"{where}: '{key}.{name}' is a rotation {np.rad2deg(off):.4g} deg from that of '{key}.matrix'"
                + (f" (norm {np.linalg.norm(value):.6g}, not 1)" if name == "quaternion_wxyz" else "")
                + ": the file was edited in one place; make them agree (the matrix is what handeye uses)"
            )


def load_result_mapping(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Read and check a result file; return its mapping with ``transform``/``target`` as arrays.

    Raises
    ------
    ResultFileError
        Not a handeye result, unknown setup, malformed transforms or camera.
    """
    p = Path(path)
    data = load_yaml_mapping(p, "result", ResultFileError)
    if data.get("format") != FORMAT_NAME:
        raise ResultFileError(
            f"{p}: not a handeye result file (no 'format: {FORMAT_NAME}'); write one with handeye solve"
        )
    version = data.get("format_version", FORMAT_VERSION)
    if version != FORMAT_VERSION or isinstance(version, bool):
        shown = repr(version) if len(repr(version)) <= 20 else repr(version)[:20] + "..."
        raise ResultFileError(
            f"{p}: format_version {shown} is not the version {FORMAT_VERSION} this handeye "
            f"{__version__} reads: read it with the handeye that wrote it, or solve again"
        )
    setup = data.get("setup")
    if setup not in TRANSFORM_NAMES:
        raise ResultFileError(f"{p}: 'setup' must be eye-in-hand or eye-to-hand, got {setup!r}")
    out = dict(data)
    out["transform_matrix"] = transform_from_block(data, "transform", TRANSFORM_NAMES[setup], str(p))
    out["target_matrix"] = transform_from_block(data, "target", TARGET_NAMES[setup], str(p))
    out["camera_intrinsics"] = camera_from_mapping(data.get("camera"), f"{p}: camera") if "camera" in data else None
    return out


def _frozen(a: Any) -> np.ndarray:
    arr = np.array(a, dtype=float)
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True)
class LoadedResult:
    """A result file (``handeye.yaml``) as read back by :func:`load_result`.

    Attributes
    ----------
    setup : ``"eye-in-hand"`` or ``"eye-to-hand"``.
    transform : (4, 4) read-only, the answer: ``cam2gripper`` (eye-in-hand, the camera's
        pose in the gripper/TCP frame) or ``cam2base`` (eye-to-hand, the camera's pose in
        the robot base frame); metres.
    target : (4, 4) read-only, the board pose: ``target2base`` (eye-in-hand) or
        ``target2gripper`` (eye-to-hand).
    camera : the intrinsics the solve used, or None if the file has none.
    method : the solver that produced ``transform``.
    path : the file it was read from.
    data : the whole file as a mapping, read-only at the top level (residuals, images,
        warnings, uncertainty...).
    """

    setup: str
    transform: np.ndarray
    target: np.ndarray
    camera: CameraIntrinsics | None
    method: str
    path: Path
    data: Mapping[str, Any]

    @property
    def transform_name(self) -> str:
        """``cam2gripper`` or ``cam2base``."""
        return TRANSFORM_NAMES[self.setup]

    @property
    def target_name(self) -> str:
        """``target2base`` or ``target2gripper``."""
        return TARGET_NAMES[self.setup]

    @property
    def images_used(self) -> list[str]:
        """Image names that entered the solve."""
        images = self.data.get("images")
        used = images.get("used") if isinstance(images, dict) else None
        return [str(n) for n in used] if isinstance(used, list) else []

    @property
    def per_image_pnp_rms_px(self) -> dict[str, float]:
        """Image name -> RMS of its own board-pose fit at solve time (a fingerprint of the images)."""
        residuals = self.data.get("residuals")
        per_image = residuals.get("per_image") if isinstance(residuals, dict) else None
        out: dict[str, float] = {}
        for name, block in per_image.items() if isinstance(per_image, dict) else []:
            if isinstance(block, dict) and isinstance(block.get("pnp_rms_px"), (int, float)):
                out[str(name)] = float(block["pnp_rms_px"])
        return out


def load_result(path: str | os.PathLike[str]) -> LoadedResult:
    """Read a result file written by ``handeye solve`` or :func:`write_result`.

    Returns
    -------
    LoadedResult
        ``transform`` and ``target`` exactly as written (the file holds every float
        with 17 significant digits).

    Raises
    ------
    UsageError
        The path does not exist or is a folder (exit status 2).
    ResultFileError
        Not a handeye result, unknown setup, malformed transforms or camera (exit status 1).
    """
    p = Path(path)
    if not p.exists():
        raise UsageError(f"result file {p} does not exist: give the handeye.yaml written by handeye solve")
    if p.is_dir():
        raise UsageError(f"{p} is a folder: give the result file (handeye.yaml) written by handeye solve")
    data = load_result_mapping(p)
    raw = {k: v for k, v in data.items() if k not in ("transform_matrix", "target_matrix", "camera_intrinsics")}
    return LoadedResult(
        setup=str(data["setup"]),
        transform=_frozen(data["transform_matrix"]),
        target=_frozen(data["target_matrix"]),
        camera=data["camera_intrinsics"],
        method=str(data.get("method", "")),
        path=p,
        data=MappingProxyType(raw),
    )
