"""Intrinsic calibration from board detections (OpenCV layer): the one ``handeye intrinsics``
and a ``handeye solve`` without a camera file both use.

OpenCV's ``calibrateCameraExtended`` fits the pinhole matrix and one of three lens
models, stopping as :data:`CALIBRATION_CRITERIA` says:

* ``5``: ``k1, k2, p1, p2, k3`` (OpenCV's default),
* ``8``: the rational model, adds ``k4, k5, k6`` (wide-angle lenses),
* ``14``: rational + thin prism ``s1..s4`` + tilted sensor ``tx, ty``.

Besides the RMS (overall and per image) the report says how well the images pin the
model down: the fraction of a coarse grid over the image that detected corners
cover (distortion is extrapolated, not measured, where no corner ever fell, above
all in the image corners), and how many views tilt the board enough to separate
the focal length from the distance.
"""

from __future__ import annotations

from dataclasses import field
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from handeye_cli.core.board import Board
from handeye_cli.core.camera import CameraIntrinsics
from handeye_cli.core.errors import DetectionError, UsageError, option
from handeye_cli.core.geometry import rotation_from_rotvec, stack_transforms
from handeye_cli.core.model import Detection
from handeye_cli.core.records import record
from handeye_cli.vision.targets.base import MIN_CORNERS_FOR_POSE

#: Lens models: number of distortion coefficients -> calibrateCamera flags.
MODELS: dict[int, int] = {5: 0, 8: cv2.CALIB_RATIONAL_MODEL,
                          14: cv2.CALIB_RATIONAL_MODEL | cv2.CALIB_THIN_PRISM_MODEL | cv2.CALIB_TILTED_MODEL}
#: Coverage grid over the image (columns, rows).
COVERAGE_GRID = (8, 6)
#: Warn below this fraction of grid cells covered by corners.
MIN_COVERAGE = 0.6
#: A view counts as tilted when the board normal is this far (degrees) from the optical axis.
TILTED_VIEW_DEG = 20.0
#: Fewest tilted views for a well-separated focal length.
MIN_TILTED_VIEWS = 3
#: Fewest images worth a warning-free calibration.
MIN_IMAGES = 10
MIN_CALIBRATION_IMAGES = 3
#: When the fit stops: 200 iterations, or a step below 1e-12, whatever OpenCV's default
#: (30 iterations in OpenCV 4). Chosen by held-out reprojection RMS (calibrate on half the
#: images, fit the board pose of each image of the other half; 11 splits, both ways) on
#: calib_data and the four shared sessions: the same to 9 digits as OpenCV 5.1's default and
#: OpenCV 4's on four; 0.1230 px against 0.1241 px (5.1's default) and 0.1448 px (30
#: iterations) on pumpkin_small_rotations, whose fronto-parallel views converge slowly.
CALIBRATION_CRITERIA = (cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS, 200, 1e-12)


@record(frozen=False)
class IntrinsicsReport:
    """An intrinsic calibration and how much to trust it.

    Attributes
    ----------
    camera : the calibrated intrinsics (``source="calibrated"``, overall RMS in
        ``calibration_rms_px``).
    model : 5, 8 or 14 distortion coefficients.
    images : names of the images used, in order.
    skipped : image name -> why it was not used.
    per_image_rms_px : (N,) RMS reprojection error of each used image, pixels.
    corners : (N,) corners per used image.
    tilt_deg : (N,) angle between the board normal and the optical axis per image.
    std_camera : standard deviations (1 sigma) of ``fx, fy, cx, cy`` in pixels, from
        OpenCV's estimate (``stdDeviationsIntrinsics``).
    coverage : (rows, cols) bool, grid cells over the image in which some corner was detected.
    warnings : what to improve.
    """

    camera: CameraIntrinsics
    model: int
    images: list[str]
    skipped: dict[str, str]
    per_image_rms_px: NDArray[np.float64]
    corners: NDArray[np.int64]
    tilt_deg: NDArray[np.float64]
    std_camera: dict[str, float]
    coverage: NDArray[np.bool_]
    warnings: list[str] = field(default_factory=list)

    @property
    def rms_px(self) -> float:
        return float(self.camera.calibration_rms_px or 0.0)

    @property
    def coverage_fraction(self) -> float:
        return float(self.coverage.mean())


def coverage_grid(detections: list[Detection], image_size: tuple[int, int],
                  grid: tuple[int, int] = COVERAGE_GRID) -> NDArray[np.bool_]:
    """Cells of a (cols, rows) grid over the image that hold at least one detected corner.

    Returns
    -------
    covered : (rows, cols) bool
    """
    cols, rows = grid
    w, h = image_size
    covered = np.zeros((rows, cols), dtype=bool)
    for det in detections:
        pts = np.asarray(det.image_points, dtype=float)
        c = np.clip((pts[:, 0] / w * cols).astype(int), 0, cols - 1)
        r = np.clip((pts[:, 1] / h * rows).astype(int), 0, rows - 1)
        covered[r, c] = True
    return covered


def _grid_picture(covered: NDArray[np.bool_]) -> str:
    return " / ".join("".join("#" if v else "." for v in row) for row in covered)


def coverage_warnings(covered: NDArray[np.bool_]) -> list[str]:
    """Warnings for a coverage grid: the image corners first, then the overall fraction."""
    out = []
    rows, cols = covered.shape
    names = {(0, 0): "top-left", (0, cols - 1): "top-right", (rows - 1, 0): "bottom-left",
             (rows - 1, cols - 1): "bottom-right"}
    empty = [name for (r, c), name in names.items() if not covered[r, c]]
    if empty:
        out.append(
            f"no board corner was detected in the {', '.join(empty)} corner(s) of the image: lens distortion there "
            "is extrapolated; add images with the board reaching into those corners"
        )
    frac = float(covered.mean())
    if frac < MIN_COVERAGE:
        out.append(f"detected corners cover only {100 * frac:.0f}% of a {cols}x{rows} grid over the image "
                   f"(rows top to bottom: {_grid_picture(covered)}): move the board over the empty ('.') regions")
    return out


def check_model(model: int) -> None:
    """Refuse a lens model that is not one of :data:`MODELS` (UsageError)."""
    if model not in MODELS:
        raise UsageError(f"{option('model')} must be 5, 8 or 14 distortion coefficients, got {model}")


def calibrate_detections(detections: list[Detection], image_size: tuple[int, int], model: int = 5,
                         board: Board | None = None) -> IntrinsicsReport:
    """Calibrate intrinsics from board detections of one camera.

    Parameters
    ----------
    detections : the board found in each image; those with fewer than
        :data:`~handeye_cli.vision.targets.base.MIN_CORNERS_FOR_POSE` corners are skipped.
    image_size : (width, height) pixels.
    model : distortion coefficients, a key of :data:`MODELS`.
    board : the board, when its detector sees its points off their projection
        (:meth:`~handeye_cli.core.board.Board.point_bias_px`: circle centres): the camera is
        then calibrated again with each image's points moved by the bias at the pose and
        through the intrinsics of the first calibration (on a rendered 7x7 grid of 17.5 mm
        circles, 20 views at 1280x960, fx and fy were 0.21 px low without, 0.01 px off with it).

    Raises
    ------
    UsageError
        ``model`` is not 5, 8 or 14.
    DetectionError
        Fewer than 3 detections with enough corners, or OpenCV's fit failed.
    """
    check_model(model)
    usable = [d for d in detections if len(d.corner_ids) >= MIN_CORNERS_FOR_POSE]
    skipped = {
        d.image: f"only {len(d.corner_ids)} corners" for d in detections if len(d.corner_ids) < MIN_CORNERS_FOR_POSE
    }
    if len(usable) < MIN_CALIBRATION_IMAGES:
        raise DetectionError(
            f"only {len(usable)} images with the board found: at least {MIN_CALIBRATION_IMAGES} are needed to "
            f"calibrate a camera ({MIN_IMAGES}-20 recommended, tilted and covering the whole image)"
        )
    obj = [d.object_points.astype(np.float32).reshape(-1, 1, 3) for d in usable]

    def fit(points: list[NDArray[np.float64]]) -> tuple[Any, ...]:
        img = [p.astype(np.float32).reshape(-1, 1, 2) for p in points]
        try:
            return tuple(cv2.calibrateCameraExtended(obj, img, image_size, None, None, flags=MODELS[model],
                                                     criteria=CALIBRATION_CRITERIA))
        except cv2.error as err:
            raise DetectionError(
                f"OpenCV could not calibrate the camera from these images ({str(err).strip().splitlines()[-1]})"
            ) from err

    rms, k, dist, rvecs, tvecs, std_in, _, per_view = fit([d.image_points for d in usable])
    if board is not None:
        biases = [board.point_bias_px(d.corner_ids, stack_transforms(rotation_from_rotvec(np.ravel(r)), np.ravel(t)),
                                      np.asarray(k, dtype=float), np.asarray(dist, dtype=float).ravel())
                  for d, r, t in zip(usable, rvecs, tvecs)]
        if any(b is not None for b in biases):
            rms, k, dist, rvecs, tvecs, std_in, _, per_view = fit(
                [d.image_points if b is None else d.image_points - b for d, b in zip(usable, biases)])
    dist = np.asarray(dist, dtype=float).ravel()[:model]
    if dist.size < model:
        dist = np.r_[dist, np.zeros(model - dist.size)]
    camera = CameraIntrinsics(np.asarray(k, dtype=float), dist, image_size, "calibrated", float(rms))
    std = np.asarray(std_in, dtype=float).ravel()
    cos_tilt = [abs(rotation_from_rotvec(np.asarray(r, dtype=float).ravel())[2, 2]) for r in rvecs]
    tilt = np.array([np.rad2deg(np.arccos(np.clip(c, 0.0, 1.0))) for c in cos_tilt])
    covered = coverage_grid(usable, image_size)
    report = IntrinsicsReport(
        camera=camera,
        model=model,
        images=[d.image for d in usable],
        skipped=skipped,
        per_image_rms_px=np.asarray(per_view, dtype=float).ravel(),
        corners=np.array([len(d.corner_ids) for d in usable], dtype=np.int64),
        tilt_deg=tilt,
        std_camera={"fx": float(std[0]), "fy": float(std[1]), "cx": float(std[2]), "cy": float(std[3])},
        coverage=covered,
    )
    report.warnings = quality_warnings(report)
    return report


def quality_warnings(report: IntrinsicsReport) -> list[str]:
    """What makes a calibration doubtful: few images, coverage, tilt, outlier images, uncertainty."""
    out = []
    n = len(report.images)
    if n < MIN_IMAGES:
        out.append(f"only {n} images: use {MIN_IMAGES}-20 for a reliable calibration")
    out += coverage_warnings(report.coverage)
    n_tilted = int(np.count_nonzero(report.tilt_deg >= TILTED_VIEW_DEG))
    if n_tilted < MIN_TILTED_VIEWS:
        out.append(f"only {n_tilted} of {n} views tilt the board by {TILTED_VIEW_DEG:g} deg or more (largest "
                   f"{report.tilt_deg.max():.0f} deg): focal length and board distance are poorly separated; add views "
                   "with the board tilted 20-45 deg about different axes")
    rms = report.per_image_rms_px
    median = float(np.median(rms))
    bad = [f"{name} {r:.2f} px" for name, r in zip(report.images, rms) if r > max(3.0 * median, 1.0)]
    if bad:
        out.append(f"images with a much larger reprojection error than the median {median:.2f} px: {', '.join(bad)} "
                   "(blurred, a wrong detection, or a lens model too simple): check or remove them")
    fx = float(report.camera.camera_matrix[0, 0])
    if report.std_camera["fx"] > 0.005 * fx:
        out.append(f"the focal length is uncertain by {100 * report.std_camera['fx'] / fx:.1f}% (1 sigma): "
                   "add tilted views covering the whole image")
    if report.model > 5 and n < 15:
        out.append(f"the {report.model}-coefficient model from {n} images may fit noise: use 15 or more images, "
                   f"or {option('model', 5)}")
    return out


