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

from handeye_cli.core.board import AprilGrid, Board, CharucoBoard, Chessboard, CircleGrid, DictionarySpec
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
#: The dictionary of AprilGrid tags (Kalibr's tag family 36h11).
APRILTAG_DICTIONARY = "DICT_APRILTAG_36h11"
#: Tags of that dictionary: the most an AprilGrid can have.
APRILTAG_36H11_TAGS = 587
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
    elif isinstance(board, CircleGrid):
        sides = (board.circles_x, board.circles_y)
        counts = f"{board.circles_x}x{board.circles_y} circles"
    elif isinstance(board, AprilGrid):
        sides = (board.tag_cols, board.tag_rows)
        counts = f"{board.tag_cols}x{board.tag_rows} tags"
        if board.tag_count > APRILTAG_36H11_TAGS:
            raise BoardFileError(
                f"{where}: {counts} is {board.tag_count} tags, more than the {APRILTAG_36H11_TAGS} of the "
                "AprilTag 36h11 family: use fewer tagCols or tagRows"
            )
    else:
        sides = (board.squares_x, board.squares_y)
        counts = f"{board.squares_x}x{board.squares_y} squares"
    noun = "inner corners" if isinstance(board, (Chessboard, CharucoBoard)) else "points"
    if max(sides) > MAX_BOARD_SQUARES_PER_SIDE:
        raise BoardFileError(
            f"{where}: {counts} is more than {MAX_BOARD_SQUARES_PER_SIDE} squares along a side: not a printable board"
        )
    if board.corner_count > MAX_BOARD_CORNERS:
        raise BoardFileError(
            f"{where}: {counts} is {board.corner_count} {noun}, more than the {MAX_BOARD_CORNERS} "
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


def aprilgrid_dictionary() -> cv2.aruco.Dictionary:
    """OpenCV's AprilTag 36h11 dictionary (the tags of an :class:`AprilGrid`)."""
    return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, APRILTAG_DICTIONARY))


def marker_black_rects(
    bits: NDArray[np.uint8], x0: float, y0: float, step: float
) -> list[tuple[float, float, float, float]]:
    """Black areas of a marker bitmap (cells x cells, black < 128) as (x0, y0, x1, y1) rectangles.

    The bitmap's top-left corner is at (``x0``, ``y0``) and each cell is ``step`` wide
    (metres, target frame); runs of black cells along a row are merged.
    """
    out: list[tuple[float, float, float, float]] = []
    rows, cols = bits.shape
    for r in range(rows):
        c = 0
        while c < cols:
            if bits[r, c] >= 128:
                c += 1
                continue
            c_end = c
            while c_end < cols and bits[r, c_end] < 128:
                c_end += 1
            out.append((x0 + c * step, y0 + r * step, x0 + c_end * step, y0 + (r + 1) * step))
            c = c_end
    return out


def aprilgrid_black_rects_m(board: AprilGrid) -> list[tuple[float, float, float, float]]:
    """Black areas of an AprilGrid in its target frame: (x0, y0, x1, y1) metres, disjoint.

    Each tag is ``Dictionary.generateImageMarker(tag_id, 6 + 2 border_bits,
    borderBits=border_bits)`` scaled to ``tag_size`` with its top-left corner at
    :meth:`AprilGrid.tag_origins`; runs of black cells along a row are merged.
    """
    check_board_size(board)
    dictionary = aprilgrid_dictionary()
    cells = dictionary.markerSize + 2 * board.border_bits
    step = board.tag_size / cells
    out: list[tuple[float, float, float, float]] = []
    for tag, (x0, y0) in enumerate(board.tag_origins()):
        bits = dictionary.generateImageMarker(tag, cells, borderBits=board.border_bits)
        out += marker_black_rects(bits, x0, y0, step)
    return out


def _coverage_1d(lo: float, hi: float, n: int) -> tuple[int, NDArray[np.float64]]:
    """First pixel and the covered fraction of each pixel of [lo, hi] (pixel units) on 0..n."""
    first = max(0, int(np.floor(lo)))
    last = min(n, int(np.ceil(hi)))
    u = np.arange(first, last, dtype=float)
    return first, np.clip(np.minimum(u + 1.0, hi) - np.maximum(u, lo), 0.0, 1.0)


def rasterise_rects(
    rects_m: list[tuple[float, float, float, float]], size_m: tuple[float, float], shape: tuple[int, int]
) -> NDArray[np.uint8]:
    """White image (height, width) = ``shape`` with the disjoint black rectangles at their exact area coverage.

    The image covers ``[0, size_m[0]] x [0, size_m[1]]`` of the target frame.
    """
    height, width = shape
    black = np.zeros(shape)
    sx, sy = width / size_m[0], height / size_m[1]
    for x0, y0, x1, y1 in rects_m:
        u0, cu = _coverage_1d(x0 * sx, x1 * sx, width)
        v0, cv = _coverage_1d(y0 * sy, y1 * sy, height)
        black[v0:v0 + len(cv), u0:u0 + len(cu)] += np.outer(cv, cu)
    return np.rint(255.0 * (1.0 - np.clip(black, 0.0, 1.0))).astype(np.uint8)


def _disk_tile(radius_px: float, supersample: int = 8) -> tuple[NDArray[np.float64], int]:
    """Area coverage of a disk centred on a pixel corner, and the tile's half size ``R`` (centre at (R, R))."""
    half = int(np.ceil(radius_px)) + 1
    n = 2 * half
    sub = (np.arange(n * supersample) + 0.5) / supersample - half
    inside = (sub[:, None] ** 2 + sub[None, :] ** 2) <= radius_px**2
    return inside.reshape(n, supersample, n, supersample).mean(axis=(1, 3)), half


def circle_grid_texture(board: CircleGrid, px_per_spacing: int) -> NDArray[np.uint8]:
    """Grey image of a circle grid's printed area, ``px_per_spacing`` pixels per ``spacing``.

    Every centre falls on a pixel corner; each disk is drawn at its exact area coverage
    (8 x 8 samples a pixel), so its grey-level centroid is its centre.
    """
    w_m, h_m = board.size_m
    width, height = round(w_m / board.spacing) * px_per_spacing, round(h_m / board.spacing) * px_per_spacing
    tile, half = _disk_tile(board.diameter_m / board.spacing * px_per_spacing / 2.0)
    ink = np.zeros((height, width))
    for x, y, _ in board.corner_points():
        u, v = round(x / board.spacing * px_per_spacing), round(y / board.spacing * px_per_spacing)
        u0, v0 = u - half, v - half
        a0, b0 = max(0, -u0), max(0, -v0)
        a1, b1 = min(tile.shape[1], width - u0), min(tile.shape[0], height - v0)
        ink[v0 + b0:v0 + b1, u0 + a0:u0 + a1] += tile[b0:b1, a0:a1]
    ink = np.clip(ink, 0.0, 1.0)
    level = ink if board.white_on_black else 1.0 - ink
    return np.rint(255.0 * level).astype(np.uint8)


def board_texture(board: Board, px_per_square: int = 100) -> NDArray[np.uint8]:
    """Grey image of the board's printed area (``board.size_m``), no margin.

    ``px_per_square`` pixels per square (chessboard, ChArUco), per ``spacing`` (circle
    grid) or per ``tag_size`` (AprilGrid, whose image then has ``round(size / pixel)``
    pixels a side and its tags drawn at exact area coverage). Pixel (u, v) covers
    target-frame x in ``[u, u+1] * width_m / width_px`` (and y likewise).
    """
    check_board_size(board)
    if isinstance(board, CharucoBoard):
        size = (board.squares_x * px_per_square, board.squares_y * px_per_square)
        return cv_charuco_board(board).generateImage(size, marginSize=0, borderBits=1)
    if isinstance(board, CircleGrid):
        return circle_grid_texture(board, px_per_square)
    if isinstance(board, AprilGrid):
        w_m, h_m = board.size_m
        per_m = px_per_square / board.tag_size
        shape = (max(1, round(h_m * per_m)), max(1, round(w_m * per_m)))
        return rasterise_rects(aprilgrid_black_rects_m(board), board.size_m, shape)
    nx, ny = board.inner_corners_x + 1, board.inner_corners_y + 1
    cells = (np.add.outer(np.arange(ny), np.arange(nx)) % 2 == 0)
    img = np.where(cells, 0, 255).astype(np.uint8)
    return np.kron(img, np.ones((px_per_square, px_per_square), dtype=np.uint8))
