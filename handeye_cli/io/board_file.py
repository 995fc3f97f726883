"""Board files (YAML): read and write :mod:`handeye_cli.core.board` descriptions.

ChArUco::

    type: charuco
    squares_x: 8            # squares along the board's x axis
    squares_y: 6
    square_length: 0.030    # metres
    marker_length: 0.022    # metres
    dictionary: DICT_5X5_100          # or {generate: {markers: 17, bits: 5, seed: 42}} or {file: dict.yaml}
    legacy_pattern: false

Chessboard::

    type: chessboard
    inner_corners_x: 9
    inner_corners_y: 6
    square_length: 0.025    # metres

Circle grid (OpenCV's ``findCirclesGrid``)::

    type: circles
    pattern: symmetric      # or asymmetric (every other row shifted by one spacing)
    circles_x: 10           # circles along the board's x axis (per row)
    circles_y: 10           # rows
    spacing: 0.0254         # metres between neighbouring centres (asymmetric: between rows)
    diameter: 0.0127        # optional, metres (default half the spacing)
    white_on_black: false   # optional

AprilGrid, as Kalibr writes its target file (``type`` is optional then)::

    target_type: 'aprilgrid'
    tagCols: 6
    tagRows: 6
    tagSize: 0.088          # metres, a tag's black square
    tagSpacing: 0.3         # the gap between tags as a fraction of tagSize
    border_bits: 2          # optional (handeye's): the tags' black border, bits (Kalibr: 2)

Lengths may instead be given in millimetres with the keys ``square_length_mm``,
``marker_length_mm``, ``spacing_mm``, ``diameter_mm``, ``tagSize_mm``. A dictionary
``file`` is resolved relative to the board file. See ``docs/boards.md``.

Every length is at least :data:`MIN_BOARD_LENGTH_M` and at most :data:`MAX_BOARD_LENGTH_M`,
and the whole board at most :data:`MAX_BOARD_SIDE_M` a side, wherever the file comes from
(``handeye board create`` builds its boards through :func:`board_from_mapping` too).
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

from handeye_cli.core.board import (
    CIRCLE_PATTERNS,
    AprilGrid,
    Board,
    CharucoBoard,
    Chessboard,
    CircleGrid,
    DictionarySpec,
)
from handeye_cli.core.errors import BoardFileError
from handeye_cli.io.yamlio import load_yaml_mapping, write_yaml
from handeye_cli.vision.board import check_board_size, check_generated_dictionary, cv_charuco_board


def _int(data: dict[str, Any], key: str, where: str, minimum: int) -> int:
    if key not in data:
        raise BoardFileError(f"{where}: missing key '{key}'")
    value = data[key]
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        shown = repr(value) if len(repr(value)) <= 40 else repr(value)[:40] + "..."
        raise BoardFileError(f"{where}: '{key}' must be a whole number >= {minimum}, got {shown}")
    return value


#: Smallest length of a board (a square, marker, circle, spacing or tag), metres. A printed
#: millimetre is 12 dots of a 300 dpi printer, and the smallest square ``handeye board
#: create`` ever took; smaller values (1e-300 printed a 0.0 x 0.0 mm board) are unit slips.
MIN_BOARD_LENGTH_M = 1e-3
#: Largest single length, metres: a larger one is a length in millimetres written as metres.
MAX_BOARD_LENGTH_M = 1.0
#: Largest side of a whole board, metres: more than any printed target (an A0 sheet is
#: 1.19 m; a wall-sized banner a few metres) that a camera of a robot cell sees whole.
MAX_BOARD_SIDE_M = 4.0
#: The keys of each board type's pitch (its size is the pitch times its counts).
_PITCH_KEYS = {
    "charuco": ("square_length",),
    "chessboard": ("square_length",),
    "circles": ("spacing",),
    "aprilgrid": ("tagSize", "tagSpacing"),
}


def _given(data: dict[str, Any], key: str) -> str:
    """The key a length was given with: ``key`` (metres) or ``key_mm``."""
    return key if key in data or f"{key}_mm" not in data else f"{key}_mm"


def _length(data: dict[str, Any], key: str, where: str) -> float:
    """The length at ``key`` (metres) or ``key_mm``, in metres, within the bounds above."""
    given = _given(data, key)
    if given not in data:
        raise BoardFileError(f"{where}: missing key '{key}' (metres) or '{key}_mm'")
    value, unit = data[given], "mm" if given.endswith("_mm") else "m"
    try:
        finite = not isinstance(value, bool) and isinstance(value, (int, float)) and math.isfinite(value)
    except OverflowError:  # an integer too large for a float
        finite = False
    if not finite or value <= 0:
        shown = repr(value) if len(repr(value)) <= 40 else repr(value)[:40] + "..."
        raise BoardFileError(f"{where}: '{given}' must be a positive length, got {shown}")
    length = float(value) / 1000.0 if unit == "mm" else float(value)  # correctly rounded: 9 mm is 0.009
    if length > MAX_BOARD_LENGTH_M and unit == "m":
        raise BoardFileError(
            f"{where}: '{given}' is {length:g} m; lengths are in metres (use '{key}_mm' for millimetres)"
        )
    if length > MAX_BOARD_LENGTH_M:
        raise BoardFileError(
            f"{where}: '{given}' is {float(value):g} mm, more than the {MAX_BOARD_LENGTH_M * 1000:g} mm a length "
            "of a printed board can be: not a printable board"
        )
    if length < MIN_BOARD_LENGTH_M:
        raise BoardFileError(
            f"{where}: '{given}' is {float(value):g} {unit}, less than the {MIN_BOARD_LENGTH_M * 1000:g} mm "
            f"a printed board's features need: not a printable board"
            + ("" if unit == "mm" else f" (lengths are in metres; '{key}_mm' takes millimetres)")
        )
    return length


def _check_size(board: Board, data: dict[str, Any], where: str) -> None:
    """Refuse a board beyond the counts of :func:`check_board_size` or larger than :data:`MAX_BOARD_SIDE_M`."""
    check_board_size(board, where)
    width, height = board.size_m
    if max(width, height) > MAX_BOARD_SIDE_M:
        keys = ", ".join(repr(_given(data, key)) for key in _PITCH_KEYS[board.type])
        raise BoardFileError(
            f"{where}: the board ({board.describe()}) would measure {width:g} x {height:g} m, more than "
            f"{MAX_BOARD_SIDE_M:g} m a side: not a printable board (check {keys} and the counts)"
        )


def _dictionary(value: Any, where: str, base_dir: Path) -> DictionarySpec:
    if isinstance(value, str):
        return DictionarySpec(name=value)
    if isinstance(value, dict) and len(value) == 1 and "generate" in value:
        gen = value["generate"]
        if not isinstance(gen, dict):
            raise BoardFileError(f"{where}: dictionary.generate must map markers, bits, seed")
        markers = _int(gen, "markers", f"{where}: dictionary.generate", 1)
        bits = _int(gen, "bits", f"{where}: dictionary.generate", 3)
        seed = gen.get("seed", 0)
        if isinstance(seed, bool) or not isinstance(seed, int):
            raise BoardFileError(f"{where}: dictionary.generate.seed must be a whole number")
        check_generated_dictionary(markers, bits, seed, f"{where}: dictionary.generate")
        return DictionarySpec(generate_markers=markers, generate_bits=bits, generate_seed=seed)
    if isinstance(value, dict) and len(value) == 1 and "file" in value:
        if not isinstance(value["file"], str):
            raise BoardFileError(f"{where}: dictionary.file must be a path")
        return DictionarySpec(file=str((base_dir / value["file"]).resolve()))
    raise BoardFileError(
        f"{where}: 'dictionary' must be a predefined name (DICT_5X5_100), "
        "{generate: {markers, bits, seed}} or {file: path}"
    )


#: Kalibr's ``tagSpacing`` (gap / tag size) accepted: tags that touch or are far apart are not a grid.
TAG_SPACING_RANGE = (0.05, 2.0)
BOARD_TYPES = ("charuco", "chessboard", "circles", "aprilgrid")


def _bool(data: dict[str, Any], key: str, where: str) -> bool:
    value = data.get(key, False)
    if not isinstance(value, bool):
        raise BoardFileError(f"{where}: '{key}' must be true or false, got {str(value)[:40]!r}")
    return value


def _circle_grid(data: dict[str, Any], where: str) -> CircleGrid:
    pattern = data.get("pattern", "symmetric")
    if pattern not in CIRCLE_PATTERNS:
        raise BoardFileError(f"{where}: 'pattern' must be symmetric or asymmetric, got {str(pattern)[:40]!r}")
    has_diameter = "diameter" in data or "diameter_mm" in data
    board = CircleGrid(
        circles_x=_int(data, "circles_x", where, 2 if pattern == "symmetric" else 1),
        circles_y=_int(data, "circles_y", where, 2 if pattern == "symmetric" else 3),
        spacing=_length(data, "spacing", where),
        pattern=pattern,
        diameter=_length(data, "diameter", where) if has_diameter else None,
        white_on_black=_bool(data, "white_on_black", where),
    )
    _check_size(board, data, where)
    if board.corner_count < 4:
        raise BoardFileError(f"{where}: a circle grid needs at least 4 circles, got {board.corner_count}")
    # symmetric: neighbours are spacing apart; asymmetric: rows are (the printed page
    # draws each row of circles in its own band)
    if board.diameter_m >= board.spacing:
        raise BoardFileError(
            f"{where}: 'diameter' ({board.diameter_m:g} m) must be smaller than 'spacing' ({board.spacing:g} m)"
        )
    return board


def _aprilgrid(data: dict[str, Any], where: str) -> AprilGrid:
    for key in ("tagCols", "tagRows", "tagSpacing"):  # tagSize or tagSize_mm: _length says which is missing
        if key not in data:
            raise BoardFileError(f"{where}: missing key '{key}' (a Kalibr aprilgrid target file)")
    spacing = data["tagSpacing"]
    low, high = TAG_SPACING_RANGE
    if isinstance(spacing, bool) or not isinstance(spacing, (int, float)) or not low <= spacing <= high:
        raise BoardFileError(
            f"{where}: 'tagSpacing' is the gap between tags as a fraction of tagSize, {low:g} to {high:g} "
            f"(Kalibr's example: 0.3), got {str(spacing)[:40]!r}"
        )
    border = data.get("border_bits", 2)
    if border not in (1, 2) or isinstance(border, bool):
        raise BoardFileError(f"{where}: 'border_bits' must be 1 or 2 (Kalibr prints 2), got {str(border)[:40]!r}")
    board = AprilGrid(
        tag_cols=_int(data, "tagCols", where, 1),
        tag_rows=_int(data, "tagRows", where, 1),
        tag_size=_length(data, "tagSize", where),
        tag_spacing=float(spacing),
        border_bits=int(border),
    )
    _check_size(board, data, where)
    if board.tag_count < 2:
        raise BoardFileError(f"{where}: an AprilGrid needs at least 2 tags, got {board.tag_count}")
    return board


def board_from_mapping(data: dict[str, Any], where: str, base_dir: Path | None = None) -> Board:
    """Build a board from a parsed board file; ``where`` names the file in messages."""
    kind = data.get("type")
    kalibr = data.get("target_type")
    if kalibr is not None and kind in (None, "aprilgrid"):
        if kalibr != "aprilgrid":
            raise BoardFileError(
                f"{where}: Kalibr target_type {str(kalibr)[:40]!r} is not read (only 'aprilgrid'): "
                "describe the board in a handeye board file (docs/boards.md)"
            )
        kind = "aprilgrid"
    if kind == "circles":
        return _circle_grid(data, where)
    if kind == "aprilgrid":
        return _aprilgrid(data, where)
    if kind == "charuco":
        board = CharucoBoard(
            squares_x=_int(data, "squares_x", where, 2),
            squares_y=_int(data, "squares_y", where, 2),
            square_length=_length(data, "square_length", where),
            marker_length=_length(data, "marker_length", where),
            dictionary=_dictionary(data.get("dictionary"), where, base_dir or Path(".")),
            legacy_pattern=bool(data.get("legacy_pattern", False)),
        )
        _check_size(board, data, where)
        if board.marker_length >= board.square_length:
            raise BoardFileError(
                f"{where}: marker_length ({board.marker_length:g} m) must be smaller than "
                f"square_length ({board.square_length:g} m)"
            )
        try:
            cv_charuco_board(board)  # unknown dictionary names and too-small dictionaries fail here
        except BoardFileError as err:
            raise BoardFileError(f"{where}: {err}") from err
        return board
    if kind == "chessboard":
        chessboard = Chessboard(
            inner_corners_x=_int(data, "inner_corners_x", where, 2),
            inner_corners_y=_int(data, "inner_corners_y", where, 2),
            square_length=_length(data, "square_length", where),
        )
        _check_size(chessboard, data, where)
        return chessboard
    raise BoardFileError(
        f"{where}: 'type' must be one of {', '.join(BOARD_TYPES)} (or a Kalibr 'target_type: aprilgrid'), "
        f"got {str(kind)[:40]!r}"
    )


def load_board(path: str | os.PathLike[str]) -> Board:
    """Read a board file.

    Raises
    ------
    BoardFileError
        Missing file, invalid YAML, missing or invalid keys, unknown dictionary.
    """
    p = Path(path)
    data = load_yaml_mapping(p, "board", BoardFileError)
    return board_from_mapping(data, str(p), p.parent)


def board_to_mapping(board: Board) -> dict[str, Any]:
    """The board-file mapping of a board (lengths in metres).

    An AprilGrid is written with Kalibr's keys (and ``type``), so Kalibr reads the file too.
    """
    if isinstance(board, CircleGrid):
        out: dict[str, Any] = {
            "type": "circles",
            "pattern": board.pattern,
            "circles_x": board.circles_x,
            "circles_y": board.circles_y,
            "spacing": board.spacing,
        }
        if board.diameter is not None:  # else the default, half the spacing
            out["diameter"] = board.diameter
        if board.white_on_black:
            out["white_on_black"] = True
        return out
    if isinstance(board, AprilGrid):
        return {
            "type": "aprilgrid",
            "target_type": "aprilgrid",
            "tagCols": board.tag_cols,
            "tagRows": board.tag_rows,
            "tagSize": board.tag_size,
            "tagSpacing": board.tag_spacing,
            "border_bits": board.border_bits,
        }
    if isinstance(board, Chessboard):
        return {
            "type": "chessboard",
            "inner_corners_x": board.inner_corners_x,
            "inner_corners_y": board.inner_corners_y,
            "square_length": board.square_length,
        }
    spec = board.dictionary
    dictionary: Any
    if spec.name is not None:
        dictionary = spec.name
    elif spec.file is not None:
        dictionary = {"file": spec.file}
    else:
        dictionary = {
            "generate": {"markers": spec.generate_markers, "bits": spec.generate_bits, "seed": spec.generate_seed}
        }
    return {
        "type": "charuco",
        "squares_x": board.squares_x,
        "squares_y": board.squares_y,
        "square_length": board.square_length,
        "marker_length": board.marker_length,
        "dictionary": dictionary,
        "legacy_pattern": board.legacy_pattern,
    }


def write_board(path: str | os.PathLike[str], board: Board) -> None:
    """Write a board file atomically."""
    write_yaml(path, board_to_mapping(board), header="# handeye board file; lengths in metres\n")
