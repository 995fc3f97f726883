"""Camera files: OpenCV FileStorage (YAML, XML, JSON) and ROS ``camera_info`` YAML.

OpenCV FileStorage keys: ``camera_matrix`` (3x3), ``distortion_coefficients``
(4, 5, 8, 12 or 14 values, or left out: the lengths of
:data:`handeye_cli.core.camera.DISTORTION_LENGTHS`, which
:class:`~handeye_cli.core.camera.CameraIntrinsics` checks), optional ``image_width``,
``image_height``. ROS ``camera_info`` YAML: ``camera_matrix: {rows, cols, data}``,
``distortion_coefficients: {data}``, ``image_width``, ``image_height``.

A camera file is untrusted: it must be a regular file of at most
:data:`MAX_CAMERA_FILE_BYTES`, a matrix whose ``rows``/``cols`` disagree with its
``data`` is one error naming the file, and image sizes must be whole numbers from 1 to
:data:`MAX_IMAGE_SIDE`. The intrinsics must be those of a real camera
(:func:`handeye_cli.core.camera.check_intrinsics_bounds`, with the bounds of
:mod:`handeye_cli.core.limits`): focal lengths, principal point, distortion
coefficients, no skew. A ROS ``distortion_model`` other than ``plumb_bob`` or
``rational_polynomial`` (e.g. ``equidistant``, a fisheye model) is refused: its
coefficients mean something else in OpenCV's standard model. The same checks apply to
the intrinsics a result file holds (:func:`camera_from_mapping`).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from handeye_cli.core.camera import ROS_DISTORTION_MODELS, CameraIntrinsics, check_intrinsics_bounds
from handeye_cli.core.errors import CameraFileError
from handeye_cli.core.limits import MAX_IMAGE_SIDE_PX, check_bounded
from handeye_cli.io.atomic import atomic_write_text, input_file_problem
from handeye_cli.io.yamlio import MAX_YAML_BYTES, is_opencv_filestorage, load_yaml_mapping

#: Largest camera file read, bytes (a real one is under 2 kB).
MAX_CAMERA_FILE_BYTES = MAX_YAML_BYTES
#: Largest image width or height a camera file may state, pixels.
MAX_IMAGE_SIDE = MAX_IMAGE_SIDE_PX


def _intrinsics(where: str, k: Any, d: Any, width: Any, height: Any) -> CameraIntrinsics:
    try:
        k_arr = np.asarray(k, dtype=float).reshape(3, 3)
    except (TypeError, ValueError, OverflowError) as err:
        raise CameraFileError(f"{where}: camera_matrix must hold 9 numbers (3x3)") from err
    try:
        d_arr = np.zeros(0) if d is None else np.asarray(d, dtype=float).ravel()
    except (TypeError, ValueError, OverflowError) as err:
        raise CameraFileError(f"{where}: distortion_coefficients must be numbers") from err
    size = None
    if width is not None and height is not None:
        try:
            size = (int(width), int(height))
        except (TypeError, ValueError, OverflowError) as err:
            raise CameraFileError(f"{where}: image_width/image_height must be whole numbers") from err
        if not all(1 <= v <= MAX_IMAGE_SIDE for v in size) or size != (float(width), float(height)):
            raise CameraFileError(f"{where}: image_width/image_height must be whole numbers from 1 "
                                  f"to {MAX_IMAGE_SIDE}, got {str(width)[:20]} x {str(height)[:20]}")
    try:
        return check_intrinsics_bounds(CameraIntrinsics(k_arr, d_arr, size, "file"))
    except ValueError as err:
        raise CameraFileError(f"{where}: {err}") from err


def _cv_reason(err: Exception) -> str:
    """The one informative line of an OpenCV error ("(-215:Assertion failed) ... in function 'read'")."""
    lines = [ln.strip() for ln in str(err).splitlines() if ln.strip()]
    text = lines[-1] if lines else type(err).__name__
    return text.split(" error: ", 1)[-1]


def _matrix(p: Path, node: Any, key: str) -> Any:
    """A FileStorage matrix node as an array; one error naming the file when it is malformed.

    ``rows`` x ``cols`` (x channels) must match the number of ``data`` values, checked
    before OpenCV allocates the matrix (a header of 100000 x 100000 would ask for 80 GB).
    """
    if not node.isMap():
        raise CameraFileError(f"{p}: '{key}' is not an opencv-matrix (rows, cols, dt, data)")
    rows, cols, dt, data = (node.getNode(k) for k in ("rows", "cols", "dt", "data"))
    if not rows.empty() and not cols.empty() and data.isSeq():
        if not (rows.isInt() and cols.isInt()):
            raise CameraFileError(f"{p}: '{key}': rows and cols must be whole numbers")
        n_rows, n_cols = rows.real(), cols.real()
        kind = dt.string() if dt.isString() else "d"
        digits = "".join(ch for ch in (kind or "") if ch.isdigit())
        channels = int(digits) if digits and len(digits) <= 2 else 1
        if n_rows * n_cols * channels != data.size():
            raise CameraFileError(f"{p}: '{key}' says rows {n_rows:g} x cols {n_cols:g} but its data "
                                  f"hold {data.size()} values: fix rows/cols or the data")
    try:
        return node.mat()
    except (cv2.error, SystemError) as err:
        raise CameraFileError(f"{p}: '{key}' is not a valid opencv-matrix ({_cv_reason(err)})") from err


def _load_opencv(p: Path) -> CameraIntrinsics:
    try:
        fs = cv2.FileStorage(str(p), cv2.FILE_STORAGE_READ)
    except (cv2.error, SystemError) as err:
        first = str(err).strip().splitlines()[-1] if str(err).strip() else "parse error"
        raise CameraFileError(f"{p}: not a readable OpenCV FileStorage camera file ({first})") from err
    try:
        if not fs.isOpened():
            raise CameraFileError(f"{p}: not a readable OpenCV FileStorage camera file")
        k_node = fs.getNode("camera_matrix")
        if k_node.empty():
            raise CameraFileError(f"{p}: missing 'camera_matrix'")
        k = _matrix(p, k_node, "camera_matrix")
        d_node = fs.getNode("distortion_coefficients")
        d = None if d_node.empty() else _matrix(p, d_node, "distortion_coefficients")
        if k is None:
            raise CameraFileError(f"{p}: 'camera_matrix' is not a matrix")
        w_node, h_node = fs.getNode("image_width"), fs.getNode("image_height")
        try:
            width = None if w_node.empty() else w_node.real()
            height = None if h_node.empty() else h_node.real()
        except (cv2.error, SystemError) as err:
            raise CameraFileError(f"{p}: image_width/image_height must be numbers ({_cv_reason(err)})") from err
    finally:
        fs.release()
    return _intrinsics(str(p), k, d, width, height)


def _load_ros(p: Path) -> CameraIntrinsics:
    data = load_yaml_mapping(p, "camera", CameraFileError)
    k = data.get("camera_matrix")
    if isinstance(k, dict):
        k = k.get("data")
    if k is None:
        raise CameraFileError(f"{p}: missing 'camera_matrix' (expected OpenCV FileStorage or ROS camera_info)")
    d = data.get("distortion_coefficients", data.get("D"))
    if isinstance(d, dict):
        d = d.get("data")
    model = data.get("distortion_model")
    if model not in (None, "") and model not in ROS_DISTORTION_MODELS:  # left out or empty: not said
        models = " or ".join(ROS_DISTORTION_MODELS)
        raise CameraFileError(f"{p}: distortion_model {str(model)[:40]!r} is not one handeye reads ({models}, OpenCV's "
                              "model): calibrate the camera with one of those")
    return _intrinsics(str(p), k, d, data.get("image_width"), data.get("image_height"))


def load_camera(path: str | os.PathLike[str]) -> CameraIntrinsics:
    """Read camera intrinsics from an OpenCV FileStorage or ROS camera_info file.

    Raises
    ------
    CameraFileError
        Missing file, unparsable file, missing or malformed keys.
    """
    p = Path(path)
    problem = input_file_problem(p)
    if problem is not None:
        raise CameraFileError(f"camera file {p} {problem}")
    try:
        with open(p, "rb") as fh:
            head = fh.read(65536).decode("utf-8", errors="replace")
            size = os.fstat(fh.fileno()).st_size
    except OSError as err:
        raise CameraFileError(f"{p}: cannot read the camera file ({err.strerror or err})") from err
    if size > MAX_CAMERA_FILE_BYTES:
        raise CameraFileError(
            f"{p}: the camera file is larger than {MAX_CAMERA_FILE_BYTES // (1024 * 1024)} MB, the most handeye reads"
        )
    if p.suffix.lower() in (".xml", ".json") or "opencv-matrix" in head or is_opencv_filestorage(head):
        return _load_opencv(p)
    return _load_ros(p)


def camera_to_mapping(camera: CameraIntrinsics) -> dict[str, Any]:
    """Plain mapping of intrinsics for the result file (ROS-like layout, pixels)."""
    out: dict[str, Any] = {"camera_matrix": camera.camera_matrix.tolist(),
                           "distortion_coefficients": camera.dist_coeffs.tolist()}
    if camera.image_size is not None:
        out["image_width"], out["image_height"] = camera.image_size
    out["source"] = camera.source
    if camera.calibration_rms_px is not None:
        out["calibration_rms_px"] = float(camera.calibration_rms_px)
    return out


def camera_from_mapping(data: Any, where: str) -> CameraIntrinsics:
    """Intrinsics from :func:`camera_to_mapping`'s layout (as stored in a result file)."""
    if not isinstance(data, dict):
        raise CameraFileError(f"{where}: 'camera' must be a mapping")
    cam = _intrinsics(where, data.get("camera_matrix"), data.get("distortion_coefficients"), data.get("image_width"),
                      data.get("image_height"))
    rms = data.get("calibration_rms_px")
    if rms is not None and (isinstance(rms, bool) or not isinstance(rms, (int, float))):
        raise CameraFileError(f"{where}: calibration_rms_px must be a number, got {str(rms)[:40]!r}")
    if rms is not None:
        try:
            check_bounded(rms, "calibration_rms_px", 0.0, MAX_IMAGE_SIDE_PX, " px")
        except ValueError as err:
            raise CameraFileError(f"{where}: {err}") from err
    return CameraIntrinsics(cam.camera_matrix, cam.dist_coeffs, cam.image_size, str(data.get("source", "file")),
                            None if rms is None else float(rms))


def write_camera(path: str | os.PathLike[str], camera: CameraIntrinsics, comment: str | None = None) -> None:
    """Write intrinsics as an OpenCV FileStorage YAML file, atomically; ``comment`` (one line) heads it as ``# ...``."""
    def mat(name: str, arr: np.ndarray) -> str:
        rows, cols = arr.shape
        data = ", ".join(repr(float(v)) for v in arr.ravel())
        return f"{name}: !!opencv-matrix\n   rows: {rows}\n   cols: {cols}\n   dt: d\n   data: [ {data} ]\n"

    text = "%YAML:1.0\n---\n"
    if comment is not None:
        text += "# " + " ".join(comment.split()) + "\n"
    if camera.image_size is not None:
        text += f"image_width: {camera.image_size[0]}\nimage_height: {camera.image_size[1]}\n"
    text += mat("camera_matrix", camera.camera_matrix)
    text += mat("distortion_coefficients", camera.dist_coeffs.reshape(1, -1))
    atomic_write_text(path, text)
