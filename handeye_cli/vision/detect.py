"""Target detection, board pose estimation and intrinsic calibration (the OpenCV layer).

Image points are in pixels with OpenCV's convention (the centre of the top-left
pixel is (0, 0)); object points are in the target frame (see :mod:`handeye_cli.core.board`),
metres. ``target2cam`` maps target-frame points into the camera frame (OpenCV's
``rvec, tvec`` from ``solvePnP``).
"""

from __future__ import annotations

import os
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor, as_completed
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from handeye_cli.core.board import Board, CharucoBoard, Chessboard
from handeye_cli.core.camera import CameraIntrinsics
from handeye_cli.core.geometry import rotation_from_rotvec, transform_from_rotation_translation
from handeye_cli.core.model import Detection, DetectionOutcome
from handeye_cli.vision.board import cv_charuco_board

#: Fewest corners for a board pose; fewer leave the pose poorly determined.
MIN_CORNERS_FOR_POSE = 6






class BoardDetector:
    """Detects one board in grey images; build once, call for many images."""

    def __init__(self, board: Board) -> None:
        self.board = board
        self._points = board.corner_points()
        if isinstance(board, CharucoBoard):
            self._cv_board = cv_charuco_board(board)
            self._detector = cv2.aruco.CharucoDetector(self._cv_board)
            # A second pass that looks for the markers the first one missed near where the
            # board says they are: rosi_charuco's 2.png has 4 corners without it, 6+ with.
            # It costs ~7% more per image, so it only runs when the first pass missed corners.
            refine = cv2.aruco.CharucoParameters()
            refine.tryRefineMarkers = True
            self._refining_detector = cv2.aruco.CharucoDetector(self._cv_board, refine, cv2.aruco.DetectorParameters())

    def detect(self, gray: NDArray[np.uint8], image: str) -> DetectionOutcome:
        """Find the board in a grey image; ``image`` names it in the outcome."""
        size = (int(gray.shape[1]), int(gray.shape[0]))
        if isinstance(self.board, CharucoBoard):
            corners, ids, marker_corners, _ = self._detector.detectBoard(gray)
            if ids is None or len(ids) < self.board.corner_count:
                again = self._refining_detector.detectBoard(gray)
                if again[1] is not None and (ids is None or len(again[1]) > len(ids)):
                    corners, ids, marker_corners, _ = again
            n_markers = 0 if marker_corners is None else len(marker_corners)
            if ids is None or len(ids) == 0:
                why = "no board markers found" if n_markers == 0 else f"{n_markers} markers but no ChArUco corners"
                return DetectionOutcome(image, None, why)
            ids = ids.reshape(-1).astype(np.int64)
            pts = corners.reshape(-1, 2).astype(float)
            if len(ids) < MIN_CORNERS_FOR_POSE:
                return DetectionOutcome(image, None, f"only {len(ids)} corners (need {MIN_CORNERS_FOR_POSE})")
            if self._cv_board.checkCharucoCornersCollinear(ids.reshape(-1, 1).astype(np.int32)):
                return DetectionOutcome(image, None, f"the {len(ids)} corners found lie on one line")
        else:
            ids, pts = self._detect_chessboard(gray, self.board)
            if ids is None:
                return DetectionOutcome(image, None, "chessboard not found")
        order = np.argsort(ids)
        ids, pts = ids[order], pts[order]
        return DetectionOutcome(image, Detection(image, size, ids, pts, self._points[ids]))

    @staticmethod
    def _detect_chessboard(
        gray: NDArray[np.uint8], board: Chessboard
    ) -> tuple[NDArray[np.int64] | None, NDArray[np.float64]]:
        """Chessboard corners: the classic detector refined by ``cornerSubPix``, else the SB one.

        On the real ViSP session the classic corners fit their board poses better than
        ``findChessboardCornersSB``'s (PnP RMS 0.42 against 0.48 px), and OpenCV's Park
        method on them lands 0.02 mm from the published result (0.66 mm with SB).
        """
        pattern = (board.inner_corners_x, board.inner_corners_y)
        found, corners = cv2.findChessboardCorners(
            gray, pattern, flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
        )
        if found:
            pts = corners.reshape(-1, 2)
            spacing = float(np.median(np.linalg.norm(np.diff(pts.reshape(pattern[1], pattern[0], 2), axis=1), axis=2)))
            half = int(np.clip(0.4 * spacing, 2, 11))  # the search window must stay inside a square
            corners = cv2.cornerSubPix(
                gray,
                corners,
                (half, half),
                (-1, -1),
                (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 100, 1e-4),
            )
        else:
            flags = cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY
            found, corners = cv2.findChessboardCornersSB(gray, pattern, flags=flags)
            if not found:
                return None, np.zeros((0, 2))
        pts = corners.reshape(-1, 2).astype(float)
        # OpenCV may return the corners from either end (its choice depends on per-thread
        # state); take the order whose first row runs towards image +x, so the order only
        # flips when the camera rolls by more than 90 degrees (handeye_cli.core.flips decides those).
        d = pts[board.inner_corners_x - 1] - pts[0]
        if d[0] < 0 or (d[0] == 0 and d[1] < 0):
            pts = pts[::-1].copy()
        return np.arange(len(pts), dtype=np.int64), pts


def read_gray(path: str | os.PathLike[str]) -> NDArray[np.uint8] | None:
    """Read an image as 8-bit grey; None when it cannot be read."""
    data = np.fromfile(str(path), dtype=np.uint8) if Path(path).is_file() else None
    if data is None or data.size == 0:
        return None
    img = cv2.imdecode(data, cv2.IMREAD_GRAYSCALE)
    return img


def _detect_file(detector: BoardDetector, path: str) -> DetectionOutcome:
    name = Path(path).name
    gray = read_gray(path)
    if gray is None:
        return DetectionOutcome(name, None, "unreadable image file")
    return detector.detect(gray, name)


def detect_images(
    paths: Sequence[str | os.PathLike[str]],
    board: Board,
    jobs: int | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> list[DetectionOutcome]:
    """Detect the board in every image, in parallel over ``jobs`` threads.

    OpenCV releases the GIL while it decodes images and detects markers, so threads
    run in parallel without the start-up cost (and the fork hazards) of processes.
    Each thread has its own detector.

    Parameters
    ----------
    paths : image files.
    board : the target.
    jobs : worker threads; None or 0 means all cores, 1 runs in this thread.
    progress : called as ``progress(done, total)`` after each image.

    Returns
    -------
    list of DetectionOutcome, in the order of ``paths``.
    """
    files = [str(p) for p in paths]
    n_jobs = jobs or os.cpu_count() or 1
    n_jobs = max(1, min(n_jobs, len(files)))
    if n_jobs == 1:
        detector = BoardDetector(board)
        outcomes: list[DetectionOutcome] = []
        for k, f in enumerate(files):
            outcomes.append(_detect_file(detector, f))
            if progress:
                progress(k + 1, len(files))
        return outcomes
    local = threading.local()

    def work(path: str) -> DetectionOutcome:
        if not hasattr(local, "detector"):
            local.detector = BoardDetector(board)
        return _detect_file(local.detector, path)

    results: list[DetectionOutcome | None] = [None] * len(files)
    # One image per thread: OpenCV's own worker threads would only compete with ours
    # (50 images 1280x960, 2 cores: 0.87 s with them, 0.83 s without).
    opencv_threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        with ThreadPoolExecutor(max_workers=n_jobs) as pool:
            futures = {pool.submit(work, f): k for k, f in enumerate(files)}
            for done, fut in enumerate(as_completed(futures), start=1):
                results[futures[fut]] = fut.result()
                if progress:
                    progress(done, len(files))
    finally:
        cv2.setNumThreads(opencv_threads)
    return [r for r in results if r is not None]


def estimate_target2cam(detection: Detection, camera: CameraIntrinsics) -> tuple[NDArray[np.float64], float]:
    """Pose of the target in the camera frame from one detection.

    Uses IPPE for the planar target (both of its solutions are tried) refined by
    Levenberg-Marquardt on the reprojection error.

    Returns
    -------
    target2cam : (4, 4), metres.
    rms_px : RMS reprojection error of the detected corners under that pose, pixels.
    """
    obj = detection.object_points.astype(np.float64)
    img = detection.image_points.astype(np.float64)
    k, d = camera.camera_matrix, camera.dist_coeffs
    n, rvecs, tvecs, errs = cv2.solvePnPGeneric(obj, img, k, d, flags=cv2.SOLVEPNP_IPPE)
    if n == 0:
        raise ValueError(f"{detection.image}: no board pose found")
    best = int(np.argmin(np.asarray(errs).ravel()))
    rvec, tvec = cv2.solvePnPRefineLM(obj, img, k, d, rvecs[best].copy(), tvecs[best].copy())
    proj, _ = cv2.projectPoints(obj, rvec, tvec, k, d)
    rms = float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - img) ** 2, axis=1))))
    pose = transform_from_rotation_translation(rotation_from_rotvec(rvec.ravel()), tvec.ravel())
    return pose, rms


def project_points(
    object_points: NDArray[np.float64], target2cam: NDArray[np.float64], camera: CameraIntrinsics
) -> NDArray[np.float64]:
    """Pixel coordinates (K, 2) of target-frame points (K, 3) seen through ``target2cam``."""
    rvec, _ = cv2.Rodrigues(np.asarray(target2cam[:3, :3], dtype=np.float64))
    proj, _ = cv2.projectPoints(
        np.asarray(object_points, dtype=np.float64),
        rvec,
        target2cam[:3, 3].astype(np.float64),
        camera.camera_matrix,
        camera.dist_coeffs,
    )
    return proj.reshape(-1, 2)


def calibrate_intrinsics(
    detections: Sequence[Detection], image_size: tuple[int, int], flags: int = 0
) -> tuple[CameraIntrinsics, list[float]]:
    """Intrinsic calibration (OpenCV ``calibrateCamera``) from board detections.

    Returns
    -------
    camera : intrinsics with ``source="calibrated"`` and the overall RMS (pixels).
    per_image_rms_px : RMS reprojection error of each detection, pixels.
    """
    usable = [d for d in detections if len(d.corner_ids) >= MIN_CORNERS_FOR_POSE]
    if len(usable) < 3:
        raise ValueError(f"only {len(usable)} images with a board: at least 3 are needed to calibrate a camera")
    obj = [d.object_points.astype(np.float32) for d in usable]
    img = [d.image_points.astype(np.float32) for d in usable]
    rms, k, dist, rvecs, tvecs = cv2.calibrateCamera(obj, img, image_size, None, None, flags=flags)
    camera = CameraIntrinsics(k, dist.ravel(), image_size, "calibrated", float(rms))
    per_image = []
    for o, i, r, t in zip(obj, img, rvecs, tvecs):
        proj, _ = cv2.projectPoints(o, r, t, k, dist)
        per_image.append(float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - i) ** 2, axis=1)))))
    return camera, per_image
