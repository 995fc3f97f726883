"""The OpenCV objects of a board description (:mod:`handeye_cli.core.board`), within bounds.

A board file is untrusted: a generated dictionary costs OpenCV seconds per thousand
markers and grows without bound with the marker size, and detection and the board's own
arrays grow with its corner count. The limits below are beyond any real target and are
checked before OpenCV is called: :data:`MAX_GENERATED_MARKERS` markers of
:data:`GENERATED_BITS` bits for ``extendDictionary`` (OpenCV 5.1 on 2 cores: 1000
markers of 7 bits 7.5 s, of 8 bits 14 s; 4000 of 6 bits over a minute), at most
:data:`MAX_BOARD_CORNERS` inner corners and :data:`MAX_BOARD_SQUARES_PER_SIDE` squares
per side.
"""

from __future__ import annotations

import functools
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from handeye_cli.core.board import Board, CharucoBoard, Chessboard, DictionarySpec
from handeye_cli.core.errors import BoardFileError

#: Most markers of a generated dictionary (the largest predefined one, DICT_ARUCO_ORIGINAL, has 1024).
MAX_GENERATED_MARKERS = 1024
#: Marker sizes (bits per side) of a generated dictionary (predefined ones use 4 to 7).
GENERATED_BITS = (3, 7)
#: The random seed of a generated dictionary is an OpenCV ``int``.
MAX_SEED = 2**31 - 1
#: Most inner corners of a board (a 100 x 100 chessboard; real ones have a few hundred).
MAX_BOARD_CORNERS = 10_000
#: Most squares along one side of a board.
MAX_BOARD_SQUARES_PER_SIDE = 1000
#: Largest dictionary file read, bytes (DICT_ARUCO_ORIGINAL written out is about 60 kB).
MAX_DICTIONARY_FILE_BYTES = 16 * 1024 * 1024


def check_generated_dictionary(markers: int, bits: int, seed: int, where: str = "dictionary.generate") -> None:
    """Refuse a generated dictionary OpenCV cannot build in reasonable time.

    Raises
    ------
    BoardFileError
        Markers beyond 1..:data:`MAX_GENERATED_MARKERS`, bits beyond :data:`GENERATED_BITS`,
        a seed beyond 0..:data:`MAX_SEED`; the message names the limit.
    """
    low, high = GENERATED_BITS
    if not 1 <= markers <= MAX_GENERATED_MARKERS:
        raise BoardFileError(
            f"{where}: markers must be 1 to {MAX_GENERATED_MARKERS}, got {markers}: "
            "a board needs (squares_x * squares_y) / 2 markers"
        )
    if not low <= bits <= high:
        raise BoardFileError(
            f"{where}: bits (the marker size, bits per side) must be {low} to {high}, got {bits} "
            "(predefined dictionaries use 4 to 7)"
        )
    if not 0 <= seed <= MAX_SEED:
        raise BoardFileError(f"{where}: seed must be 0 to {MAX_SEED}, got {seed}")


def check_board_size(board: Board, where: str = "board") -> None:
    """Refuse a board beyond :data:`MAX_BOARD_CORNERS` corners or :data:`MAX_BOARD_SQUARES_PER_SIDE` squares a side.

    Raises
    ------
    BoardFileError
        The message names the limit.
    """
    if isinstance(board, Chessboard):
        sides = (board.inner_corners_x + 1, board.inner_corners_y + 1)
        counts = f"{board.inner_corners_x}x{board.inner_corners_y} inner corners"
    else:
        sides = (board.squares_x, board.squares_y)
        counts = f"{board.squares_x}x{board.squares_y} squares"
    if max(sides) > MAX_BOARD_SQUARES_PER_SIDE:
        raise BoardFileError(
            f"{where}: {counts} is more than {MAX_BOARD_SQUARES_PER_SIDE} squares along a side: not a printable board"
        )
    if board.corner_count > MAX_BOARD_CORNERS:
        raise BoardFileError(
            f"{where}: {counts} is {board.corner_count} inner corners, more than the {MAX_BOARD_CORNERS} "
            "handeye detects: check the board file"
        )


@functools.lru_cache(maxsize=8)
def _generated(markers: int, bits: int, seed: int) -> tuple[np.ndarray, int, int]:
    """(bytesList, markerSize, maxCorrectionBits) of ``extendDictionary``: built once per process."""
    dictionary = cv2.aruco.extendDictionary(markers, bits, randomSeed=seed)
    return np.array(dictionary.bytesList), int(dictionary.markerSize), int(dictionary.maxCorrectionBits)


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
            raise BoardFileError(f"dictionary file {path} does not exist" if not path.exists()
                                 else f"dictionary file {path} is not a regular file")
        if path.stat().st_size > MAX_DICTIONARY_FILE_BYTES:
            raise BoardFileError(
                f"{path}: a dictionary file larger than {MAX_DICTIONARY_FILE_BYTES // (1024 * 1024)} MB is not read"
            )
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
    markers, bits, seed = int(spec.generate_markers), int(spec.generate_bits), int(spec.generate_seed)
    check_generated_dictionary(markers, bits, seed)
    bytes_list, marker_size, max_correction = _generated(markers, bits, seed)
    return cv2.aruco.Dictionary(bytes_list.copy(), marker_size, max_correction)


def cv_charuco_board(board: CharucoBoard) -> cv2.aruco.CharucoBoard:
    """The ``cv2.aruco.CharucoBoard`` of a :class:`CharucoBoard` (lengths in metres).

    Raises
    ------
    BoardFileError
        A board or dictionary beyond the limits of this module, an unknown or too small dictionary.
    """
    check_board_size(board)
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
    check_board_size(board)
    if isinstance(board, CharucoBoard):
        size = (board.squares_x * px_per_square, board.squares_y * px_per_square)
        return cv_charuco_board(board).generateImage(size, marginSize=0, borderBits=1)
    nx, ny = board.inner_corners_x + 1, board.inner_corners_y + 1
    cells = (np.add.outer(np.arange(ny), np.arange(nx)) % 2 == 0)
    img = np.where(cells, 0, 255).astype(np.uint8)
    return np.kron(img, np.ones((px_per_square, px_per_square), dtype=np.uint8))
