"""``handeye board check``: what detection makes of one image, and an annotated copy of it.

The corners are found exactly as ``handeye solve`` finds them
(:class:`handeye_cli.vision.detect.BoardDetector`); the markers of a board that has them
are counted too (:meth:`handeye_cli.vision.targets.base.Target.find_markers`: a ChArUco
board with corners but few markers points at a wrong dictionary, marker size or legacy
pattern).
"""

from __future__ import annotations

import os
from dataclasses import field
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from handeye_cli.core.camera import CameraIntrinsics
from handeye_cli.core.errors import DataError, UsageError
from handeye_cli.core.model import Detection
from handeye_cli.core.records import record
from handeye_cli.vision.detect import BoardDetector, estimate_target2cam, read_gray
from handeye_cli.vision.targets.base import Target


@record(frozen=False)
class BoardCheck:
    """Detection on one image.

    Attributes
    ----------
    image : path of the image.
    image_size : (width, height) pixels.
    board : the board looked for.
    detection : the corners (as the solver would use them), or None.
    reason : why there is no detection.
    corners_total : inner corners the board has.
    markers_found, markers_total : markers found / on the board (boards with markers: ChArUco).
    marker_corners : (M, 4, 2) pixel corners of the markers found; ``marker_ids`` (M,).
    target2cam : (4, 4) board pose when a camera was given and the pose could be found.
    pnp_rms_px : RMS reprojection error of that pose, pixels.
    why_not_found : when the board is not found, what the image tells of why
        (:meth:`~handeye_cli.core.board.Board.why_not_found`), or None.
    """

    image: Path
    image_size: tuple[int, int]
    board: Target
    detection: Detection | None
    reason: str | None
    corners_total: int
    markers_found: int | None = None
    markers_total: int | None = None
    marker_corners: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 4, 2)))
    marker_ids: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    target2cam: NDArray[np.float64] | None = None
    pnp_rms_px: float | None = None
    why_not_found: str | None = None

    @property
    def corners_found(self) -> int:
        return 0 if self.detection is None else len(self.detection.corner_ids)

    def summary_lines(self) -> list[str]:
        """Human lines for the terminal."""
        w, h = self.image_size
        lines = [f"{self.image.name}: {w}x{h}, board {self.board.describe()}"]
        if self.markers_total is not None:
            lines.append(f"markers: {self.markers_found} of {self.markers_total} found")
        lines.append(f"corners: {self.corners_found} of {self.corners_total} found")
        if self.detection is not None and self.corners_found:
            pts = self.detection.image_points
            lo, hi = pts.min(axis=0), pts.max(axis=0)
            lines.append(f"corners span x {lo[0]:.0f}-{hi[0]:.0f} px, y {lo[1]:.0f}-{hi[1]:.0f} px "
                         f"({100 * (hi[0] - lo[0]) * (hi[1] - lo[1]) / (w * h):.0f}% of the image)")
        if self.target2cam is not None:
            dist = float(np.linalg.norm(self.target2cam[:3, 3]))
            tilt = float(np.rad2deg(np.arccos(np.clip(abs(self.target2cam[2, 2]), 0.0, 1.0))))
            lines.append(f"board pose: {dist * 1000:.0f} mm from the camera, tilted {tilt:.1f} deg, "
                         f"reprojection RMS {self.pnp_rms_px:.3f} px")
        if self.reason:
            lines.append(f"not usable: {self.reason}")
        return lines


def find_board_file(image: Path) -> Path | None:
    """``board.yaml`` beside the image, or in its parent folder (a session's ``images/``)."""
    for folder in (image.parent, image.parent.parent):
        if (folder / "board.yaml").is_file():
            return folder / "board.yaml"
    return None


def check_image(image: str | os.PathLike[str], board: Target, camera: CameraIntrinsics | None = None) -> BoardCheck:
    """Detect the board in one image file.

    Raises
    ------
    UsageError
        The image file does not exist or is not a regular file.
    DataError
        The file is not a readable image.
    """
    path = Path(image)
    if not path.is_file():
        raise UsageError(f"image {path} is not a regular file" if path.exists() else f"image {path} does not exist")
    gray = read_gray(path)
    if gray is None:
        raise DataError(f"{path}: not a readable image (PNG, JPEG, ...)")
    size = (int(gray.shape[1]), int(gray.shape[0]))
    outcome = BoardDetector(board).detect(gray, path.name)
    check = BoardCheck(path, size, board, outcome.detection, outcome.reason, board.corner_count)
    markers = board.find_markers(gray)
    if markers is not None:
        check.marker_corners, check.marker_ids, check.markers_total = markers
        check.markers_found = len(check.marker_ids)
    if outcome.detection is None:
        check.why_not_found = board.why_not_found(gray)
    if camera is not None and outcome.detection is not None:
        if camera.image_size is not None and camera.image_size != size:
            raise DataError(
                f"the camera file is for {camera.image_size[0]}x{camera.image_size[1]} images but {path.name} is "
                f"{size[0]}x{size[1]}: use the camera file of this resolution"
            )
        try:
            check.target2cam, check.pnp_rms_px = estimate_target2cam(outcome.detection, camera)
        except ValueError as err:
            check.reason = str(err)
    return check


def annotate(check: BoardCheck) -> NDArray[np.uint8]:
    """Colour copy of the image with markers (blue, ids), corners (green, ids) and the
    board origin (corner id 0, red) with an arrow towards the next corner (the board's x axis).
    """
    gray = read_gray(check.image)
    if gray is None:  # pragma: no cover - check_image read it already
        raise DataError(f"{check.image}: not a readable image")
    img = cv2.cvtColor(gray, cv2.COLOR_GRAY2BGR)
    scale = max(1.0, max(check.image_size) / 1000.0)
    thick = max(1, round(scale))
    for quad, marker_id in zip(check.marker_corners, check.marker_ids):
        pts = np.round(quad).astype(np.int32)
        cv2.polylines(img, [pts], True, (255, 120, 0), thick, cv2.LINE_AA)
        cv2.putText(img, str(marker_id), tuple(int(v) for v in quad.mean(axis=0)), cv2.FONT_HERSHEY_SIMPLEX,
                    0.45 * scale, (255, 120, 0), thick, cv2.LINE_AA)
    det = check.detection
    if det is not None and len(det.corner_ids):
        radius = round(4 * scale)
        for cid, (u, v) in zip(det.corner_ids, det.image_points):
            centre = (round(u), round(v))
            cv2.circle(img, centre, radius, (0, 200, 0), thick, cv2.LINE_AA)
            cv2.putText(img, str(int(cid)), (centre[0] + radius, centre[1] - radius), cv2.FONT_HERSHEY_SIMPLEX,
                        0.35 * scale, (0, 160, 0), thick, cv2.LINE_AA)
        first = det.image_points[0]
        cv2.circle(img, (round(first[0]), round(first[1])), 3 * radius, (0, 0, 255), 2 * thick, cv2.LINE_AA)
        if len(det.image_points) > 1:
            cv2.arrowedLine(img, tuple(round(v) for v in first), tuple(round(v) for v in det.image_points[1]),
                            (0, 0, 255), 2 * thick, cv2.LINE_AA, tipLength=0.3)
    text = f"corners {check.corners_found}/{check.corners_total}"
    if check.markers_total is not None:
        text = f"markers {check.markers_found}/{check.markers_total}, " + text
    if check.reason:
        text += f" - {check.reason}"
    for colour, width in (((0, 0, 0), 4 * thick), ((0, 255, 255), thick)):  # yellow text on a black outline
        cv2.putText(img, text, (int(10 * scale), int(30 * scale)), cv2.FONT_HERSHEY_SIMPLEX, 0.8 * scale, colour, width,
                    cv2.LINE_AA)
    return img
