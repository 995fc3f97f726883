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

Every number is checked against the physical limits of :mod:`handeye_cli.core.limits`
where the file is read, so that export, verify and the API never see an absurd one:
transforms rigid and within :data:`~handeye_cli.core.limits.MAX_TRANSLATION_M` (the
closed-form ones too), their other keys finite and bounded before they are compared,
the intrinsics those of a real camera (as a camera file's), the 1-sigma values and the
residuals finite and not negative, angles at most 180 degrees, counts whole numbers.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from handeye_cli._version import __version__
from handeye_cli.core.budget import ErrorBudget
from handeye_cli.core.errors import ResultFileError, UsageError
from handeye_cli.core.geometry import (
    quaternion_wxyz_from_rotation,
    rotation_angle,
    rotation_from_quaternion_wxyz,
    rotation_from_rotvec,
    rotation_from_rpy,
    rotvec_from_rotation,
    rpy_from_rotation,
)
from handeye_cli.core.limits import (
    MAX_ROTATION_VECTOR_RAD,
    MAX_TRANSLATION_M,
    check_bounded,
    check_cell_transform,
    check_translation,
    is_whole_number,
)
from handeye_cli.core.model import TARGET_NAMES, TRANSFORM_NAMES, CalibrationResult, ImageResidual, destination_frame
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
            "motions_used": int(result.motions_used),
            "motions_dropped_near_0_or_180_deg": int(result.motions_dropped),
            # unknown (NaN) when the closed form was an OpenCV method: then left out
            **({"singular_values": [float(v) for v in result.singular_values]}
               if np.all(np.isfinite(result.singular_values)) else {}),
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
    x_sigma, target_sigma = result.transform_sigma, result.target_sigma
    if x_sigma is not None and target_sigma is not None and np.all(np.isfinite(np.r_[x_sigma, target_sigma])):
        # a singular covariance gives NaN: no 1-sigma is known, and none is written
        out["uncertainty"] = {"transform": sigma_block(x_sigma), "target": sigma_block(target_sigma)}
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
    if result.fixed:
        out["fixed"] = dict(result.fixed)
    if result.budget is not None:
        out["error_budget"] = budget_block(result.budget, destination_frame(result.transform_name))
    return out


#: The ``error_budget`` keys that hold 3 figures in mm (the point's 1-sigma per axis, each part's).
_BUDGET_POINT = {
    "point_sigma_mm": "point_sigma_m",
    "point_sigma_robot_mm": "point_sigma_robot_m",
    "point_sigma_corners_mm": "point_sigma_corners_m",
}
#: ... the RMS lengths of the point's error, mm.
_BUDGET_TOTALS = {
    "point_total_mm": "point_total_m",
    "point_total_robot_mm": "point_total_robot_m",
    "point_total_corners_mm": "point_total_corners_m",
}


def budget_block(budget: ErrorBudget, point_frame: str) -> dict[str, Any]:
    """The ``error_budget`` block: X's 1-sigma per part, the working point and its 1-sigma (mm, deg).

    ``point_frame`` names the frame the point's 1-sigma is given per axis of (X's
    destination frame: ``gripper`` or ``base``).
    """
    return {
        "transform_robot": sigma_block(budget.x_sigma_robot),
        "transform_corners": sigma_block(budget.x_sigma_corners),
        "point_cam_mm": [float(v) * 1000.0 for v in budget.point_cam_m],
        "point_frame": point_frame,
        **{key: [float(v) * 1000.0 for v in getattr(budget, name)] for key, name in _BUDGET_POINT.items()},
        **{key: float(getattr(budget, name)) * 1000.0 for key, name in _BUDGET_TOTALS.items()},
        "limiting": budget.limiting,
        "advice": budget.advice,
    }


def sigma_block(sigma: np.ndarray) -> dict[str, Any]:
    """1-sigma of a transform: translation per axis of its destination frame (mm), rotation
    about the axes of its source frame (deg)."""
    return {
        "translation_mm": [float(v) * 1000.0 for v in sigma[:3]],
        "rotation_deg": [float(np.rad2deg(v)) for v in sigma[3:6]],
    }


def write_result(path: str | os.PathLike[str], result: CalibrationResult) -> None:
    """Write the result file atomically (temporary name, then rename).

    The file is first checked as its readers check it (:func:`check_result_mapping`), so
    that nothing is written that ``handeye verify`` or ``handeye export`` would refuse.

    Raises
    ------
    ResultFileError
        The result holds a value no result file may hold (a transform beyond the cell,
        a figure that is not finite); nothing is written (an earlier file is kept).
    """
    header = (
        "# handeye result. Frames: <src>2<dst> maps points in src into dst. Metres, radians;\n"
        "# quaternion_wxyz is (w, x, y, z). Keys: docs/conventions.md\n"
    )
    data = result_to_mapping(result)
    try:
        check_result_mapping(data, "the result")
    except ResultFileError as err:
        raise ResultFileError(f"{path} not written: its readers would refuse it ({err})") from err
    write_yaml(path, data, header=header)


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
            f"{where}: '{key}.name' is {block.get('name')!r} but an {data.get('setup')} result has {expected_name!r}"
        )
    return _block_matrix(block, key, where)


def _block_matrix(block: dict[str, Any], key: str, where: str) -> np.ndarray:
    """The matrix of a transform block, checked against the cell's limits and its other keys."""
    try:
        matrix = check_cell_transform(block["matrix"], f"'{key}.matrix'")
    except ValueError as err:
        raise ResultFileError(f"{where}: {err}: fix the file, or write it again") from err
    _check_agreement(block, key, matrix, where)
    return matrix


#: Per key of a transform block other than the matrix: its size, and the largest magnitude
#: of its values (checked before they are converted, so that nothing overflows) with its
#: unit; the translation is checked as a translation (``MAX_TRANSLATION_M``).
_VECTOR_KEYS: dict[str, tuple[int, float, str]] = {
    "translation": (3, MAX_TRANSLATION_M, " m"),
    "quaternion_wxyz": (4, 1.0 + AGREE_RAD, ""),  # a unit quaternion
    "rotation_vector": (3, MAX_ROTATION_VECTOR_RAD, " rad"),
    "rpy_deg": (3, 360.0, " deg"),  # each angle within a full turn
}


def _vector(block: dict[str, Any], key: str, name: str, where: str) -> np.ndarray | None:
    if name not in block:
        return None
    size, largest, unit = _VECTOR_KEYS[name]
    try:
        value = np.asarray(block[name], dtype=float)
    except (TypeError, ValueError, OverflowError):
        value = np.zeros(0)
    if value.shape != (size,) or not np.all(np.isfinite(value)):
        raise ResultFileError(f"{where}: '{key}.{name}' must be {size} finite numbers")
    try:
        if name == "translation":
            check_translation(value, f"'{key}.{name}'")
        else:
            check_bounded(value, f"'{key}.{name}'", -largest, largest, unit)
    except ValueError as err:
        raise ResultFileError(
            f"{where}: {err}: the file was edited; make it agree with the matrix (the matrix is what handeye uses)"
        ) from err
    return value


def _check_agreement(block: dict[str, Any], key: str, matrix: np.ndarray, where: str) -> None:
    """Refuse a block whose translation, quaternion, rotation vector or RPY contradict its matrix."""
    translation = _vector(block, key, "translation", where)
    if translation is not None:
        off = float(np.linalg.norm(translation - matrix[:3, 3]))
        if off > AGREE_M:
            raise ResultFileError(
                f"{where}: '{key}.translation' is {off * 1000:.4g} mm from the translation of '{key}.matrix': "
                "the file was edited in one place; make them agree (the matrix is what handeye uses)"
            )
    rotations = {
        "quaternion_wxyz": rotation_from_quaternion_wxyz,
        "rotation_vector": rotation_from_rotvec,
        "rpy_deg": lambda v: rotation_from_rpy(np.deg2rad(v)),
    }
    for name, to_matrix in rotations.items():
        value = _vector(block, key, name, where)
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
    return check_result_mapping(load_yaml_mapping(p, "result", ResultFileError), str(p))


def check_result_mapping(data: dict[str, Any], where: str) -> dict[str, Any]:
    """Check a result file's mapping (:func:`load_result_mapping`'s checks); ``where`` names it in messages.

    Returns
    -------
    The mapping with ``transform_matrix``, ``target_matrix`` (arrays) and ``camera_intrinsics`` added.

    Raises
    ------
    ResultFileError
        Not a handeye result, unknown setup, malformed or out-of-bounds transforms, camera or figures.
    """
    if data.get("format") != FORMAT_NAME:
        raise ResultFileError(
            f"{where}: not a handeye result file (no 'format: {FORMAT_NAME}'); write one with handeye solve"
        )
    version = data.get("format_version", FORMAT_VERSION)
    if version != FORMAT_VERSION or isinstance(version, bool):
        shown = repr(version) if len(repr(version)) <= 20 else repr(version)[:20] + "..."
        raise ResultFileError(
            f"{where}: format_version {shown} is not the version {FORMAT_VERSION} this handeye "
            f"{__version__} reads: read it with the handeye that wrote it, or solve again"
        )
    setup = data.get("setup")
    if not isinstance(setup, str) or setup not in TRANSFORM_NAMES:  # a list or a mapping is no key
        raise ResultFileError(f"{where}: 'setup' must be eye-in-hand or eye-to-hand, got {setup!r}")
    out = dict(data)
    out["transform_matrix"] = transform_from_block(data, "transform", TRANSFORM_NAMES[setup], where)
    out["target_matrix"] = transform_from_block(data, "target", TARGET_NAMES[setup], where)
    out["camera_intrinsics"] = camera_from_mapping(data.get("camera"), f"{where}: camera") if "camera" in data else None
    _check_closed_form(data, where)
    _check_figures(data, where)
    return out


def _transform_and_target(data: dict[str, Any], key: str, where: str) -> list[tuple[str, Any]]:
    """The ``transform`` and ``target`` entries present in the mapping ``data[key]`` (none without it)."""
    value = data.get(key)
    if value is None:
        return []
    if not isinstance(value, dict):
        raise ResultFileError(f"{where}: '{key}' must be a mapping with 'transform' and 'target'")
    return [(name, value[name]) for name in ("transform", "target") if value.get(name) is not None]


def _check_closed_form(data: dict[str, Any], where: str) -> None:
    """Refuse a ``closed_form`` block whose transforms are not those of a robot cell."""
    for key, block in _transform_and_target(data, "closed_form", where):
        if not isinstance(block, dict) or "matrix" not in block:
            raise ResultFileError(f"{where}: missing 'closed_form.{key}.matrix'")
        _block_matrix(block, f"closed_form.{key}", where)


#: The figures a result file states about itself: (smallest, largest, unit) per kind.
_PX = (0.0, math.inf, " px")
_MM = (0.0, math.inf, " mm")
_DEG = (0.0, 180.0, " deg")  # the angle of a rotation
#: ``residuals`` (per_image: each image's block), ``uncertainty`` (1-sigma per axis).
_RESIDUALS = {
    "reprojection_rms_px": _PX,
    "reprojection_max_px": _PX,
    "target_scatter_translation_mm": _MM,
    "target_scatter_rotation_deg": _DEG,
    "singular_values": (0.0, math.inf, ""),
}
_PER_IMAGE = {
    "reprojection_rms_px": _PX,
    "reprojection_max_px": _PX,
    "target_translation_mm": _MM,
    "target_rotation_deg": _DEG,
    "pnp_rms_px": _PX,
}
_COUNTS = ("motions_used", "motions_dropped_near_0_or_180_deg")
#: a 1-sigma from a linearised covariance may exceed 180 degrees about an axis the data leave open
_SIGMA = {"translation_mm": _MM, "rotation_deg": (0.0, math.inf, " deg")}  # 3 values each


def _figures(block: Any, kinds: dict[str, tuple[float, float, str]], key: str, where: str) -> None:
    if not isinstance(block, dict):
        raise ResultFileError(f"{where}: '{key}' must be a mapping")
    for name, (low, high, unit) in kinds.items():
        value = block.get(name)
        if value is None:
            continue
        try:
            if isinstance(value, bool) or (isinstance(value, list) and any(isinstance(v, bool) for v in value)):
                raise ValueError(f"'{key}.{name}' must be numbers, got {str(value)[:40]!r}")
            check_bounded(value, f"'{key}.{name}'", low, high, unit)
        except ValueError as err:
            raise ResultFileError(f"{where}: {err}: fix the file, or solve again") from err


def _count(value: Any, key: str, where: str) -> None:
    if value is not None and (not is_whole_number(value) or value < 0):
        raise ResultFileError(f"{where}: '{key}' must be a whole number >= 0, got {str(value)[:40]!r}")


def _check_figures(data: dict[str, Any], where: str) -> None:
    """Refuse residuals and 1-sigma values that are no figures (NaN, infinite, negative, not numbers)."""
    residuals = data.get("residuals")
    if residuals is not None:
        _figures(residuals, _RESIDUALS, "residuals", where)
        for name in _COUNTS:
            _count(residuals.get(name), f"residuals.{name}", where)
        per_image = residuals.get("per_image")
        if per_image is not None and not isinstance(per_image, dict):
            raise ResultFileError(f"{where}: 'residuals.per_image' must be a mapping of image names")
        for image, block in (per_image or {}).items():
            _figures(block, _PER_IMAGE, f"residuals.per_image.{image}", where)
            _count(block.get("corners"), f"residuals.per_image.{image}.corners", where)
    for key, block in _transform_and_target(data, "uncertainty", where):
        _sigma_figures(block, f"uncertainty.{key}", where)
    if "error_budget" in data:
        _check_budget(data["error_budget"], where)


def _sigma_figures(block: Any, key: str, where: str) -> None:
    """Refuse a 1-sigma block (``translation_mm``, ``rotation_deg``) that is not 3 figures each."""
    _figures(block, _SIGMA, key, where)
    for name in _SIGMA:
        if name in block and (not isinstance(block[name], list) or len(block[name]) != 3):
            raise ResultFileError(f"{where}: '{key}.{name}' must be 3 numbers, one per axis")


#: ``error_budget``: the point's 1-sigma per axis (3 values each) and its RMS lengths, mm.
_BUDGET_FIGURES = dict.fromkeys([*_BUDGET_POINT, *_BUDGET_TOTALS], _MM)


def _check_budget(block: Any, where: str) -> None:
    """Refuse an ``error_budget`` block with a key missing or a figure that is none."""
    if not isinstance(block, dict):
        raise ResultFileError(f"{where}: 'error_budget' must be a mapping")
    needed = ["transform_robot", "transform_corners", "point_cam_mm", *_BUDGET_FIGURES, "limiting", "advice"]
    missing = [key for key in needed if key not in block]
    if missing:
        raise ResultFileError(f"{where}: 'error_budget' has no '{missing[0]}': fix the file, or solve again")
    for key in ("transform_robot", "transform_corners"):
        _sigma_figures(block[key], f"error_budget.{key}", where)
        if not set(_SIGMA) <= set(block[key]):
            raise ResultFileError(f"{where}: 'error_budget.{key}' needs translation_mm and rotation_deg")
    _figures(block, _BUDGET_FIGURES, "error_budget", where)
    for key in ("point_cam_mm", *_BUDGET_POINT):
        value = block[key]
        if not isinstance(value, list) or len(value) != 3:
            raise ResultFileError(f"{where}: 'error_budget.{key}' must be 3 numbers, one per axis")
    for key in _BUDGET_TOTALS:
        if not isinstance(block[key], (int, float)) or isinstance(block[key], bool):
            raise ResultFileError(f"{where}: 'error_budget.{key}' must be one number (mm), "
                                  f"got {str(block[key])[:40]!r}: fix the file, or solve again")
    try:
        check_translation(np.asarray(block["point_cam_mm"], dtype=float) / 1000.0, "'error_budget.point_cam_mm'")
    except (TypeError, ValueError) as err:
        raise ResultFileError(f"{where}: {err}: fix the file, or solve again") from err
    if block["limiting"] not in ("robot", "corners"):
        raise ResultFileError(
            f"{where}: 'error_budget.limiting' must be robot or corners, got {str(block['limiting'])[:40]!r}"
        )


def _mapping(value: Any) -> dict[str, Any]:
    return value if isinstance(value, dict) else {}


def _strings(value: Any) -> list[str]:
    return [str(v) for v in value] if isinstance(value, list) else []


def _names(value: Any) -> dict[str, str]:
    return {str(k): str(v) for k, v in _mapping(value).items()}


def _figure(block: dict[str, Any], key: str) -> float:
    value = block.get(key)
    return float(value) if isinstance(value, (int, float)) and not isinstance(value, bool) else math.nan


def _residual(block: Any) -> ImageResidual:
    """One image's residuals as the file states them (NaN for a figure it leaves out)."""
    block = _mapping(block)
    corners = block.get("corners")
    return ImageResidual(**{key: _figure(block, key) for key in _PER_IMAGE},
                         corners=corners if isinstance(corners, int) else 0)


def _sigma(block: Any) -> np.ndarray:
    """(6,) 1-sigma in metres and radians from a file's ``uncertainty`` block (mm, deg)."""
    return np.r_[np.asarray(block["translation_mm"], dtype=float) / 1000.0,
                 np.deg2rad(np.asarray(block["rotation_deg"], dtype=float))]


def _budget(block: Any) -> ErrorBudget | None:
    """The :class:`ErrorBudget` of a checked ``error_budget`` block (mm, deg), or None without one."""
    if not isinstance(block, dict):
        return None
    return ErrorBudget(
        x_sigma_robot=_sigma(block["transform_robot"]),
        x_sigma_corners=_sigma(block["transform_corners"]),
        point_cam_m=np.asarray(block["point_cam_mm"], dtype=float) / 1000.0,
        **{name: np.asarray(block[key], dtype=float) / 1000.0 for key, name in _BUDGET_POINT.items()},
        **{name: float(block[key]) / 1000.0 for key, name in _BUDGET_TOTALS.items()},
        limiting=str(block["limiting"]),
        advice=str(block["advice"]),
    )


def result_from_mapping(data: dict[str, Any], path: Path | None = None) -> CalibrationResult:
    """The :class:`CalibrationResult` of a checked result mapping (:func:`check_result_mapping`).

    Keys an older file leaves out take the defaults of a result that does not state them:
    no residuals of an image (NaN figures), singular values unknown (NaN), no 1-sigma, no
    error budget.
    """
    images, residuals = _mapping(data.get("images")), _mapping(data.get("residuals"))
    used = _strings(images.get("used"))
    per_image = _mapping(residuals.get("per_image"))
    closed = _mapping(data.get("closed_form"))
    closed_form = None
    if "transform" in closed and "target" in closed:
        closed_form = (np.array(closed["transform"]["matrix"], dtype=float),
                       np.array(closed["target"]["matrix"], dtype=float))
    sigma = _mapping(data.get("uncertainty"))
    sigmas = [_sigma(sigma[key]) if set(_SIGMA) <= set(_mapping(sigma.get(key))) else None
              for key in ("transform", "target")]
    singular = residuals.get("singular_values")
    return CalibrationResult(
        setup=str(data["setup"]),
        transform=data["transform_matrix"],
        target=data["target_matrix"],
        camera=data["camera_intrinsics"],
        images_used=used,
        images_skipped=_names(images.get("skipped")),
        residuals=[_residual(per_image.get(name)) for name in used],
        method=str(data.get("method", "")),
        motions_used=int(residuals.get("motions_used") or 0),
        motions_dropped=int(residuals.get("motions_dropped_near_0_or_180_deg") or 0),
        singular_values=np.full(8, math.nan) if singular is None else np.atleast_1d(np.asarray(singular, dtype=float)),
        warnings=_strings(data.get("warnings")),
        closed_form=closed_form,
        transform_sigma=sigmas[0],
        target_sigma=sigmas[1],
        outliers=_names(images.get("bad_poses")),
        refinement=_mapping(data.get("refinement")),
        notes=_strings(data.get("notes")),
        corner_order_reversed=_strings(images.get("corner_order_reversed")),
        model_choice=_mapping(data.get("model_choice")),
        budget=_budget(data.get("error_budget")),
        fixed=_mapping(data.get("fixed")),
        path=path,
    )


def load_result(path: str | os.PathLike[str]) -> CalibrationResult:
    """Read a result file written by ``handeye solve`` or :func:`write_result`.

    Returns
    -------
    CalibrationResult
        The result as solve made it, ``transform`` and ``target`` exactly as written (the
        file holds every float with 17 significant digits), ``path`` the file; ``camera``
        is None when the file has none.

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
    return result_from_mapping(load_result_mapping(p), p)
