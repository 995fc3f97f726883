"""vision.board: split from core.board."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from handeye_cli.core.board import Board, CharucoBoard, DictionarySpec
from handeye_cli.core.errors import BoardFileError


def cv_dictionary(spec: DictionarySpec) -> cv2.aruco.Dictionary:
    """The OpenCV dictionary a :class:`DictionarySpec` stands for.

    Raises
    ------
    BoardFileError
        For an unknown predefined name or an unreadable dictionary file.
    """
    if spec.name is not None:
        code = getattr(cv2.aruco, spec.name, None) if spec.name.startswith("DICT_") else None
        if not isinstance(code, int):
            known = ", ".join(sorted(n for n in dir(cv2.aruco) if n.startswith("DICT_"))[:6])
            raise BoardFileError(
                f"unknown ArUco dictionary {spec.name!r}: use a cv2.aruco predefined name "
                f"such as {known}, ..."
            )
        return cv2.aruco.getPredefinedDictionary(code)
    if spec.file is not None:
        path = Path(spec.file)
        if not path.is_file():
            raise BoardFileError(f"dictionary file {path} does not exist")
        try:
            fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
            dictionary = cv2.aruco.Dictionary()
            ok = fs.isOpened() and dictionary.readDictionary(fs.root())
        except (cv2.error, SystemError) as err:
            raise BoardFileError(f"{path}: not an OpenCV dictionary file ({err})") from err
        if not ok or dictionary.bytesList is None or len(dictionary.bytesList) == 0:
            raise BoardFileError(
                f"{path}: not an OpenCV dictionary file (write one with Dictionary.writeDictionary)"
            )
        return dictionary
    if spec.generate_markers is None or spec.generate_bits is None:
        raise BoardFileError("dictionary.generate needs 'markers' and 'bits'")
    return cv2.aruco.extendDictionary(
        int(spec.generate_markers), int(spec.generate_bits), randomSeed=int(spec.generate_seed)
    )


def cv_charuco_board(board: CharucoBoard) -> cv2.aruco.CharucoBoard:
    """The ``cv2.aruco.CharucoBoard`` of a :class:`CharucoBoard` (lengths in metres)."""
    dictionary = cv_dictionary(board.dictionary)
    needed = (board.squares_x * board.squares_y) // 2
    if len(dictionary.bytesList) < needed:
        raise BoardFileError(
            f"the board needs {needed} markers but dictionary {board.dictionary.describe()} has "
            f"only {len(dictionary.bytesList)}: use a larger dictionary"
        )
    cv_board = cv2.aruco.CharucoBoard(
        (board.squares_x, board.squares_y), board.square_length, board.marker_length, dictionary
    )
    cv_board.setLegacyPattern(board.legacy_pattern)
    return cv_board


def board_texture(board: Board, px_per_square: int = 100) -> NDArray[np.uint8]:
    """Grey image of the board with exactly ``px_per_square`` pixels per square, no margin.

    Pixel (u, v) covers target-frame x in ``[u, u+1] * square_length / px_per_square``.
    """
    if isinstance(board, CharucoBoard):
        size = (board.squares_x * px_per_square, board.squares_y * px_per_square)
        return cv_charuco_board(board).generateImage(size, marginSize=0, borderBits=1)
    nx, ny = board.inner_corners_x + 1, board.inner_corners_y + 1
    cells = (np.add.outer(np.arange(ny), np.arange(nx)) % 2 == 0)
    img = np.where(cells, 0, 255).astype(np.uint8)
    return np.kron(img, np.ones((px_per_square, px_per_square), dtype=np.uint8))
