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

Lengths may instead be given in millimetres with the keys ``square_length_mm`` and
``marker_length_mm``. A dictionary ``file`` is resolved relative to the board file.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

from handeye_cli.core.board import Board, CharucoBoard, Chessboard, DictionarySpec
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


def _length(data: dict[str, Any], key: str, where: str) -> float:
    if key in data:
        value, scale = data[key], 1.0
    elif f"{key}_mm" in data:
        value, scale = data[f"{key}_mm"], 1e-3
    else:
        raise BoardFileError(f"{where}: missing key '{key}' (metres) or '{key}_mm'")
    try:
        finite = not isinstance(value, bool) and isinstance(value, (int, float)) and math.isfinite(value)
    except OverflowError:  # an integer too large for a float
        finite = False
    if not finite or value <= 0:
        shown = repr(value) if len(repr(value)) <= 40 else repr(value)[:40] + "..."
        raise BoardFileError(f"{where}: '{key}' must be a positive length, got {shown}")
    length = float(value) * scale
    if length > 1.0:
        raise BoardFileError(
            f"{where}: '{key}' is {length:g} m; lengths are in metres (use '{key}_mm' for millimetres)"
        )
    return length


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


def board_from_mapping(data: dict[str, Any], where: str, base_dir: Path | None = None) -> Board:
    """Build a board from a parsed board file; ``where`` names the file in messages."""
    kind = data.get("type")
    if kind == "charuco":
        board = CharucoBoard(
            squares_x=_int(data, "squares_x", where, 2),
            squares_y=_int(data, "squares_y", where, 2),
            square_length=_length(data, "square_length", where),
            marker_length=_length(data, "marker_length", where),
            dictionary=_dictionary(data.get("dictionary"), where, base_dir or Path(".")),
            legacy_pattern=bool(data.get("legacy_pattern", False)),
        )
        check_board_size(board, where)
        if board.marker_length >= board.square_length:
            raise BoardFileError(
                f"{where}: marker_length ({board.marker_length:g} m) must be smaller than "
                f"square_length ({board.square_length:g} m)"
            )
        cv_charuco_board(board)  # unknown dictionary names and too-small dictionaries fail here
        return board
    if kind == "chessboard":
        chessboard = Chessboard(
            inner_corners_x=_int(data, "inner_corners_x", where, 2),
            inner_corners_y=_int(data, "inner_corners_y", where, 2),
            square_length=_length(data, "square_length", where),
        )
        check_board_size(chessboard, where)
        return chessboard
    raise BoardFileError(f"{where}: 'type' must be 'charuco' or 'chessboard', got {kind!r}")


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
    """The board-file mapping of a board (lengths in metres)."""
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
