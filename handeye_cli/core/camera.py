"""Camera intrinsics: the pinhole matrix and OpenCV's lens distortion model."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

#: Distortion vector lengths OpenCV accepts: none, (k1, k2, p1, p2), + k3, + k4..k6 (rational),
#: + s1..s4 (thin prism), + tau_x, tau_y (tilt). The one list: every length check uses it.
DISTORTION_LENGTHS: tuple[int, ...] = (0, 4, 5, 8, 12, 14)


def distortion_lengths_text(lengths: tuple[int, ...] = DISTORTION_LENGTHS) -> str:
    """``lengths`` as prose for messages and docs: ``"0, 4, 5, 8, 12 or 14"``."""
    return ", ".join(str(n) for n in lengths[:-1]) + f" or {lengths[-1]}"


@dataclass(frozen=True)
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
            raise ValueError(
                "Expected distortion_coefficients of length "
                f"{distortion_lengths_text(DISTORTION_LENGTHS[1:])}, got {d.size}"
            )
        if not np.all(np.isfinite(d)):
            raise ValueError("distortion_coefficients contain NaN or infinite values")
        object.__setattr__(self, "camera_matrix", k)
        object.__setattr__(self, "dist_coeffs", d)
