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

import importlib
from collections.abc import Iterator, Mapping
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from handeye_cli.vision.targets.base import Target

if TYPE_CHECKING:
    from handeye_cli.vision.targets.aprilgrid import AprilGrid
    from handeye_cli.vision.targets.charuco import CharucoBoard, DictionarySpec
    from handeye_cli.vision.targets.chessboard import Chessboard
    from handeye_cli.vision.targets.circles import CircleGrid

#: The board file's ``type`` -> the module here that defines its target and the class, in the
#: order messages list them; a module is imported when its type is first looked up.
_TARGET_CLASSES = {"charuco": ("charuco", "CharucoBoard"), "chessboard": ("chessboard", "Chessboard"),
                   "circles": ("circles", "CircleGrid"), "aprilgrid": ("aprilgrid", "AprilGrid")}
#: The names this package gives from its target modules, loaded on first use (PEP 562).
_LAZY_NAMES = {**{name: module for module, name in _TARGET_CLASSES.values()}, "DictionarySpec": "charuco"}


class _Targets(Mapping[str, type[Target]]):
    """The target classes by type; the names, ``in`` and ``len`` import no target module."""

    def __getitem__(self, kind: str) -> type[Target]:
        module, name = _TARGET_CLASSES[kind]  # KeyError for a type that is no target
        target: type[Target] = getattr(importlib.import_module(f"{__name__}.{module}"), name)
        return target

    def __contains__(self, kind: object) -> bool:
        return kind in _TARGET_CLASSES

    def __iter__(self) -> Iterator[str]:
        return iter(_TARGET_CLASSES)

    def __len__(self) -> int:
        return len(_TARGET_CLASSES)


#: The target classes by the board file's ``type``, in the order messages list them.
TARGETS: Mapping[str, type[Target]] = _Targets()

__all__ = ["TARGETS", "AprilGrid", "CharucoBoard", "Chessboard", "CircleGrid", "DictionarySpec", "Target",
           "board_texture"]


def __getattr__(name: str) -> Any:
    if name in _LAZY_NAMES:
        return getattr(importlib.import_module(f"{__name__}.{_LAZY_NAMES[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def board_texture(board: Target, px_per_square: int = 100) -> NDArray[np.uint8]:
    """Grey image of the board's printed area (``size_m``, no margin), ``px_per_square`` pixels per its
    ``unit_m`` (a square, a circle spacing, a tag), checked against the bounds first. Pixel (u, v)
    covers target-frame x in ``[u, u+1] * width_m / width_px`` (and y likewise)."""
    board.check_counts()
    return board.texture(px_per_square)
