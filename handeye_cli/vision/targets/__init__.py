"""The calibration targets, one module each, and their registry by the board file's ``type``.

Each target class (:class:`handeye_cli.vision.targets.base.Target`) carries its own
facts: points, size, pitch and point grid (what :class:`handeye_cli.core.board.Board`
declares for core/), its bounds, its board-file mapping, its page drawing and
caption, its texture, its detector. The code that uses targets looks the class up in
:data:`TARGETS` and calls those; it never asks which class a board is.

A new target type is a new module here with its class and one entry in :data:`TARGETS`
(docs/architecture.md).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from handeye_cli.vision.targets.aprilgrid import AprilGrid
from handeye_cli.vision.targets.base import Target
from handeye_cli.vision.targets.charuco import CharucoBoard, DictionarySpec
from handeye_cli.vision.targets.chessboard import Chessboard
from handeye_cli.vision.targets.circles import CircleGrid

#: The target classes by the board file's ``type``, in the order messages list them.
TARGETS: dict[str, type[Target]] = {target.type: target for target in (CharucoBoard, Chessboard, CircleGrid, AprilGrid)}

__all__ = ["TARGETS", "AprilGrid", "CharucoBoard", "Chessboard", "CircleGrid", "DictionarySpec", "Target",
           "board_texture"]


def board_texture(board: Target, px_per_square: int = 100) -> NDArray[np.uint8]:
    """Grey image of the board's printed area (``size_m``, no margin), ``px_per_square`` pixels per its
    ``unit_m`` (a square, a circle spacing, a tag), checked against the bounds first. Pixel (u, v)
    covers target-frame x in ``[u, u+1] * width_m / width_px`` (and y likewise)."""
    board.check_counts()
    return board.texture(px_per_square)
