"""``handeye intrinsics``: a session's board images -> a camera file.

:func:`calibrate_session` finds the images and the board file, detects the board,
calibrates (:func:`handeye_cli.vision.intrinsics.calibrate_detections`) and writes the
camera file; :func:`calibrate_session_images` is the part without files.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

from handeye_cli.core.board import Board
from handeye_cli.core.errors import DetectionError, Metavar, SessionError, UsageError, option
from handeye_cli.io.atomic import refuse_overwriting_inputs
from handeye_cli.io.board_file import load_board
from handeye_cli.io.camera_file import write_camera
from handeye_cli.io.session import list_images
from handeye_cli.pipeline.observe import NOT_FOUND_ADVICE, one_image_size, why_not_found_in
from handeye_cli.vision.detect import detect_images
from handeye_cli.vision.intrinsics import IntrinsicsReport, calibrate_detections, check_model


def calibrate_session_images(images_dir: str | os.PathLike[str], board: Board, model: int = 5, jobs: int | None = None,
                             progress: Callable[[int, int], None] | None = None) -> IntrinsicsReport:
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
        why = why_not_found_in(board, files) or NOT_FOUND_ADVICE
        raise DetectionError(f"the board ({board.describe()}) was found in none of the {len(files)} images in {folder} "
                             f"({'; '.join(reasons[:3])}): {why}")
    report = calibrate_detections(found, one_image_size(found, folder), model, board=board)
    report.skipped = {**skipped, **report.skipped}
    return report


def calibrate_session(session_dir: str | os.PathLike[str], output: str | os.PathLike[str] | None = None, model: int = 5,
                      board: str | os.PathLike[str] | None = None, force: bool = False, jobs: int | None = None,
                      progress: Callable[[int, int], None] | None = None) -> tuple[IntrinsicsReport, Path]:
    """Calibrate the camera from SESSION_DIR/images (or SESSION_DIR itself) and write the camera file.

    Parameters
    ----------
    session_dir : a session folder, or a folder of images with a board.yaml beside it.
    output : the camera file (default: camera.yaml in ``session_dir``, or in its parent when
        ``session_dir`` is a folder of images whose board.yaml is in the parent: the session
        folder, where ``handeye solve`` looks for it); an existing one is replaced only with ``force``.
    model : distortion coefficients, 5, 8 or 14.
    board : the board file (default: board.yaml in ``session_dir`` or its parent).

    Returns
    -------
    (the calibration report, the camera file written)
    """
    root = Path(session_dir)
    check_model(model)
    if not root.exists():
        raise UsageError(f"{root} does not exist: give a session folder (images/, board.yaml)")
    if not root.is_dir():
        raise UsageError(f"{root} is not a folder: give a session folder (images/, board.yaml)")
    images_dir = root / "images" if (root / "images").is_dir() else root
    if board is None:
        candidates = [root / "board.yaml", root.parent / "board.yaml"]
        board_file = next((c for c in candidates if c.is_file()), None)
        if board_file is None:
            raise SessionError(f"no board.yaml in {root}: describe the target in a board file and pass "
                               f"{option('board', Metavar('FILE'))}")
    else:
        board_file = Path(board)
        if not board_file.is_file():
            raise UsageError(f"board file {board_file} does not exist")
    # a session's images folder given (its board.yaml beside it): the camera file goes beside
    # it too, where handeye solve looks for it, not among the images
    home = root.parent if images_dir == root and not (root / "board.yaml").is_file() \
        and (root.parent / "board.yaml").is_file() else root
    out = Path(output) if output is not None else home / "camera.yaml"
    if not out.parent.is_dir():
        raise UsageError(f"cannot write {out}: folder {out.parent} does not exist")
    refuse_overwriting_inputs([("-o", out)], [board_file, *list_images(images_dir)])
    if out.exists() and not force:
        raise UsageError(
            f"{out} exists: pass {option('force')} to replace it or {option('output', Metavar('FILE'))} to write "
            "elsewhere"
        )
    report = calibrate_session_images(images_dir, load_board(board_file), model, jobs=jobs, progress=progress)
    write_camera(out, report.camera)
    return report, out
