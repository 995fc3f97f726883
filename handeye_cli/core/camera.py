"""Camera intrinsics: the pinhole matrix and OpenCV's lens distortion model."""

from __future__ import annotations

from dataclasses import field

import numpy as np
from numpy.typing import NDArray

from handeye_cli.core.limits import (
    MAX_DISTORTION_COEFFICIENT,
    MAX_FOCAL_PX,
    MAX_IMAGE_SIDE_PX,
    MAX_SENSOR_TILT_RAD,
    MIN_FOCAL_PX,
    PRINCIPAL_POINT_MARGIN,
)
from handeye_cli.core.records import record

#: Distortion vector lengths OpenCV accepts: none, (k1, k2, p1, p2), + k3, + k4..k6 (rational),
#: + s1..s4 (thin prism), + tau_x, tau_y (tilt). The one list: every length check uses it.
DISTORTION_LENGTHS: tuple[int, ...] = (0, 4, 5, 8, 12, 14)
#: ROS ``distortion_model`` names whose coefficients are those of OpenCV's model (the
#: others, such as ``equidistant``, a fisheye model, mean something else).
ROS_DISTORTION_MODELS: tuple[str, ...] = ("plumb_bob", "rational_polynomial")
#: OpenCV's names of the distortion coefficients, in their order.
DISTORTION_NAMES: tuple[str, ...] = ("k1", "k2", "p1", "p2", "k3", "k4", "k5", "k6", "s1", "s2", "s3", "s4", "tau_x",
                                     "tau_y")


def distortion_lengths_text(lengths: tuple[int, ...] = DISTORTION_LENGTHS) -> str:
    """``lengths`` as prose for messages and docs: ``"0, 4, 5, 8, 12 or 14"``."""
    return ", ".join(str(n) for n in lengths[:-1]) + f" or {lengths[-1]}"


@record
class CameraIntrinsics:
    """Intrinsics of one camera, in OpenCV's model.

    Attributes
    ----------
    camera_matrix : (3, 3) ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]``, pixels.
    dist_coeffs : (k,) OpenCV distortion ``(k1, k2, p1, p2[, k3[, k4, k5, k6[, s1..s4[, tx, ty]]]])``,
        k in ``DISTORTION_LENGTHS`` (0, 4, 5, 8, 12 or 14).
    image_size : (width, height) in pixels, or None when the file did not say.
    source : where they came from: ``"file"`` or ``"calibrated"`` (from the session's images).
    calibration_rms_px : RMS reprojection error of the intrinsic calibration, when calibrated.
    """

    camera_matrix: NDArray[np.float64]
    dist_coeffs: NDArray[np.float64] = field(default_factory=lambda: np.zeros(5))
    image_size: tuple[int, int] | None = None
    source: str = "file"
    calibration_rms_px: float | None = None

    def __post_init__(self) -> None:
        k = np.asarray(self.camera_matrix, dtype=float)
        if k.shape != (3, 3):
            raise ValueError(f"Expected camera_matrix with shape (3, 3), got {k.shape}")
        if not np.all(np.isfinite(k)) or k[0, 0] <= 0 or k[1, 1] <= 0:
            raise ValueError(f"camera_matrix needs positive finite focal lengths, got {k.tolist()}")
        d = np.asarray(self.dist_coeffs, dtype=float).ravel()
        if d.size not in DISTORTION_LENGTHS:
            # named without 0: a file states 4 or more coefficients, or leaves them out
            raise ValueError("Expected distortion_coefficients of length "
                             f"{distortion_lengths_text(DISTORTION_LENGTHS[1:])}, got {d.size}")
        if not np.all(np.isfinite(d)):
            raise ValueError("distortion_coefficients contain NaN or infinite values")
        object.__setattr__(self, "camera_matrix", k)
        object.__setattr__(self, "dist_coeffs", d)


def check_intrinsics_bounds(camera: CameraIntrinsics) -> CameraIntrinsics:
    """Return ``camera`` after checking it could be a real camera: the bounds of :mod:`handeye_cli.core.limits`.

    Checked, in the file's words (``camera_matrix``, ``distortion_coefficients``):

    * ``camera_matrix`` is ``[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]``: no skew (OpenCV's
      projection ignores it, so a skewed matrix would be used two ways), ``fx`` and ``fy``
      in [:data:`~handeye_cli.core.limits.MIN_FOCAL_PX`, :data:`~handeye_cli.core.limits.MAX_FOCAL_PX`];
    * ``cx``, ``cy`` within :data:`~handeye_cli.core.limits.PRINCIPAL_POINT_MARGIN` image
      sizes of the image (of :data:`~handeye_cli.core.limits.MAX_IMAGE_SIDE_PX` without an image size);
    * every distortion coefficient within
      :data:`~handeye_cli.core.limits.MAX_DISTORTION_COEFFICIENT` by magnitude, the tilt
      angles ``tau_x``, ``tau_y`` within :data:`~handeye_cli.core.limits.MAX_SENSOR_TILT_RAD`.

    ``CameraIntrinsics`` itself has already checked shapes, finiteness and positive focal
    lengths; the file readers check the image size.

    Raises
    ------
    ValueError
        The first value out of bounds, named by its key, with the bound.
    """
    k = camera.camera_matrix
    size = camera.image_size
    if k[0, 1] != 0.0:
        raise ValueError(f"camera_matrix has a skew of {k[0, 1]:.6g} (row 1, column 2), which OpenCV's projection "
                         "ignores: give a calibration without skew (that entry 0)")
    if k[1, 0] != 0.0 or k[2].tolist() != [0.0, 0.0, 1.0]:
        raise ValueError(f"camera_matrix must be [[fx, 0, cx], [0, fy, cy], [0, 0, 1]], got {k.tolist()}")
    for name, f in (("fx", k[0, 0]), ("fy", k[1, 1])):
        if not MIN_FOCAL_PX <= f <= MAX_FOCAL_PX:
            raise ValueError(f"camera_matrix {name} is {f:.6g} px, outside [{MIN_FOCAL_PX:g}, {MAX_FOCAL_PX:g}] px, "
                             "the focal lengths of real cameras: calibrate the camera again")
    width, height = size if size is not None else (MAX_IMAGE_SIDE_PX, MAX_IMAGE_SIDE_PX)
    for name, c, side in (("cx", k[0, 2], width), ("cy", k[1, 2], height)):
        low, high = -PRINCIPAL_POINT_MARGIN * side, (1.0 + PRINCIPAL_POINT_MARGIN) * side
        if not low <= c <= high:
            raise ValueError(
                f"camera_matrix {name} is {c:.6g} px, outside [{low:g}, {high:g}] px: the principal point lies "
                f"within {PRINCIPAL_POINT_MARGIN:g} image size of the image: calibrate the camera again"
            )
    for name, v in zip(DISTORTION_NAMES, camera.dist_coeffs):
        tilt = name.startswith("tau")
        bound, unit = (MAX_SENSOR_TILT_RAD, " rad") if tilt else (MAX_DISTORTION_COEFFICIENT, "")
        if abs(v) > bound:
            raise ValueError(f"distortion_coefficients {name} is {v:.6g}{unit}, beyond {bound:.6g}{unit} by magnitude, "
                             "where the lens model means nothing: calibrate the camera again")
    return camera
