"""``handeye board create`` and ``handeye board check`` as functions.

:func:`create_board` writes a board file and its printable page (page layout and
encoders: :mod:`handeye_cli.io.board_page`); :func:`check_board_image` detects the board
in one image as ``handeye solve`` would (:mod:`handeye_cli.vision.board_check`) and
writes an annotated copy.
"""

from __future__ import annotations

import os
from dataclasses import field
from pathlib import Path

import cv2

from handeye_cli.core.errors import Metavar, UsageError, option
from handeye_cli.core.records import record
from handeye_cli.io.atomic import atomic_write_bytes
from handeye_cli.io.board_page import IMAGE_SUFFIXES, PageLayout, check_dpi, layout_page, write_page
from handeye_cli.vision.board_check import BoardCheck, annotate
from handeye_cli.vision.targets import Target


@record
class CreatedBoard:
    """What :func:`create_board` wrote."""

    layout: PageLayout
    board_file: Path | None
    image_file: Path | None
    dpi: int | None
    warnings: list[str] = field(default_factory=list)


def create_board(board: Target, board_file: str | os.PathLike[str] | None, image_file: str | os.PathLike[str] | None,
                 paper: str | None = None, dpi: int = 300) -> CreatedBoard:
    """Write a board file and/or a printable page of the board.

    Parameters
    ----------
    board : the board to print.
    board_file : where to write the matching board file (None: do not).
    image_file : ``.png``, ``.svg`` or ``.pdf`` page (None: do not).
    paper : ``A4``, ``A3`` or ``letter``; None: the first of :data:`~handeye_cli.io.board_page.AUTO_PAPERS` that fits.
    dpi : resolution of a PNG page (72-600).

    Raises
    ------
    UsageError
        Unknown paper, image suffix or DPI; a board that does not fit the paper.
    """
    from handeye_cli.io.board_file import write_board

    layout = layout_page(board, paper)  # fails before anything is written
    image_path = Path(image_file) if image_file is not None else None
    if image_path is not None:
        if image_path.suffix.lower() not in IMAGE_SUFFIXES:
            raise UsageError(f"{option('image_file')} {image_path}: the file name must end in .png, .svg or .pdf, "
                             f"got {image_path.suffix or 'no suffix'!r}")
        if image_path.suffix.lower() == ".png":
            check_dpi(dpi)
        if not image_path.parent.is_dir():
            raise UsageError(f"cannot write {image_path}: folder {image_path.parent} does not exist")
    board_path = Path(board_file) if board_file is not None else None
    if board_path is not None and not board_path.parent.is_dir():
        raise UsageError(f"cannot write {board_path}: folder {board_path.parent} does not exist")
    if image_path is not None:
        write_page(image_path, layout, dpi)
    if board_path is not None:
        write_board(board_path, _portable(board, board_path))
    png = image_path is not None and image_path.suffix.lower() == ".png"
    return CreatedBoard(layout, board_path, image_path, dpi if png else None,
                        board.print_warnings(dpi if png else None))


def _portable(board: Target, board_path: Path) -> Target:
    """The board with the files it names (a dictionary file) named relative to the board file's folder."""
    folder = board_path.resolve().parent
    return board.with_files(lambda file: os.path.relpath(Path(file).resolve(), folder))


def write_annotated(path: str | os.PathLike[str], check: BoardCheck) -> None:
    """Write :func:`annotate`'s image (format from the suffix: .png, .jpg), atomically."""
    p = Path(path)
    suffix = p.suffix.lower() or ".png"
    try:
        ok, buf = cv2.imencode(suffix, annotate(check))
    except cv2.error as err:
        raise UsageError(f"-o {p}: cannot write images of type {suffix!r}: use .png or .jpg") from err
    if not ok:
        raise UsageError(f"-o {p}: cannot write images of type {suffix!r}: use .png or .jpg")
    atomic_write_bytes(p, buf.tobytes())


def check_board_image(image: str | os.PathLike[str], board_file: str | os.PathLike[str] | None = None,
                      camera_file: str | os.PathLike[str] | None = None,
                      output: str | os.PathLike[str] | None = None) -> tuple[BoardCheck, Target]:
    """Detect the board in one image; write the annotated copy to ``output`` if given.

    ``board_file`` None: board.yaml beside the image or in its parent folder.

    Returns
    -------
    (what detection found, the board looked for)
    """
    from handeye_cli.io.atomic import input_file_problem, refuse_overwriting_inputs
    from handeye_cli.io.board_file import load_board
    from handeye_cli.io.camera_file import load_camera
    from handeye_cli.vision.board_check import check_image, find_board_file

    path = Path(image)
    problem = input_file_problem(path)
    if problem is not None:
        raise UsageError(f"image {path} {problem}: give an image file")
    if board_file is None:
        found = find_board_file(path)
        if found is None:
            raise UsageError(f"no board file given and no board.yaml beside {path} or in its parent folder: pass "
                             f"{option('board_file', Metavar('FILE'))}")
        board_path = found
    else:
        board_path = Path(board_file)
        problem = input_file_problem(board_path)
        if problem is not None:
            raise UsageError(f"board file {board_path} {problem}")
    out = None if output is None else Path(output)
    if out is not None and not out.parent.is_dir():
        raise UsageError(f"cannot write {out}: folder {out.parent} does not exist")
    refuse_overwriting_inputs([("-o", out)], [path, board_path, camera_file])
    board_obj = load_board(board_path)
    camera_obj = load_camera(camera_file) if camera_file is not None else None
    check = check_image(path, board_obj, camera_obj)
    if out is not None:
        write_annotated(out, check)
    return check, board_obj
