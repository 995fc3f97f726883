"""pipeline.intrinsics: split from vision.intrinsics."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

from handeye_cli.core.board import Board
from handeye_cli.core.errors import DetectionError, SessionError, UsageError
from handeye_cli.io.session import list_images
from handeye_cli.vision.detect import detect_images
from handeye_cli.vision.intrinsics import IntrinsicsReport, calibrate_detections


def calibrate_session_images(
    images_dir: str | os.PathLike[str],
    board: Board,
    model: int = 5,
    jobs: int | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> IntrinsicsReport:
    """Detect the board in every image of a folder and calibrate the camera.

    Raises
    ------
    SessionError
        No images in the folder, or images of different sizes.
    DetectionError
        The board is found in fewer than 3 images.
    """
    folder = Path(images_dir)
    if not folder.is_dir():
        raise UsageError(f"images folder {folder} does not exist")
    files = list_images(folder)
    if not files:
        raise SessionError(f"no images (.png, .jpg, ...) in {folder}: nothing to calibrate from")
    outcomes = detect_images(files, board, jobs=jobs, progress=progress)
    found = [o.detection for o in outcomes if o.detection is not None]
    skipped = {o.image: o.reason or "not detected" for o in outcomes if o.detection is None}
    if not found:
        reasons = sorted(set(skipped.values()))
        raise DetectionError(
            f"the board ({board.describe()}) was found in none of the {len(files)} images in {folder} "
            f"({'; '.join(reasons[:3])}): check the board file matches the printed board"
        )
    sizes = sorted({d.image_size for d in found})
    if len(sizes) > 1:
        raise SessionError(f"images have different sizes {sizes}: calibrate one camera at one resolution")
    report = calibrate_detections(found, sizes[0], model)
    report.skipped = {**skipped, **report.skipped}
    return report
