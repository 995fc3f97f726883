"""Plain chessboards, described by their inner corners (``type: chessboard``; keys in docs/boards.md).

Corner id ``k`` is at column ``k % inner_corners_x`` and row ``k // inner_corners_x``:
target-frame point ``((col + 1) s, (row + 1) s, 0)``, so that the origin is the board's
outer corner as for ChArUco boards. The top-left square is black.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from handeye_cli.core.board import PointGrid
from handeye_cli.core.errors import option
from handeye_cli.core.records import record
from handeye_cli.vision.targets.base import Finder, Found, Rects, Target, fmt_mm, read_length, read_whole

#: ``findChessboardCornersSB`` needs about 250 bytes per pixel (2 megapixels: 580 MB; 12
#: megapixels: 2.5 GB, 9.5 s): larger images are searched at this size and the corners
#: found refined at full resolution.
SB_MAX_PIXELS = 2_000_000


@record
class Chessboard(Target):
    """A plain chessboard.

    A chessboard looks alike after a half turn when its inner corner counts are both even
    or both odd, so the detected corner order can flip between images
    (:mod:`handeye_cli.core.flips` resolves it).
    """

    inner_corners_x: int
    inner_corners_y: int
    square_length: float

    type = "chessboard"
    count_noun = "inner corners"
    pitch_keys = ("square_length",)
    unit_name = "square"
    size_options = f"{option('square_mm')}, fewer {option('squares')}"

    @property
    def corner_count(self) -> int:
        return self.inner_corners_x * self.inner_corners_y

    @property
    def size_m(self) -> tuple[float, float]:
        return self.point_grid().extent_m

    @property
    def feature_pitch_m(self) -> float:
        return float(self.square_length)

    def corner_points(self) -> NDArray[np.float64]:
        return self.point_grid().points()

    def point_grid(self) -> PointGrid:
        return PointGrid(self.inner_corners_x, self.inner_corners_y, self.square_length)

    def describe(self) -> str:
        return (f"chessboard {self.inner_corners_x}x{self.inner_corners_y} inner corners, "
                f"{self.square_length * 1000:g} mm squares")

    @property
    def grid_counts(self) -> tuple[int, int]:
        return self.inner_corners_x, self.inner_corners_y

    @property
    def squares(self) -> tuple[int, int]:
        return self.inner_corners_x + 1, self.inner_corners_y + 1

    @classmethod
    def from_mapping(cls, data: dict[str, Any], where: str, base_dir: Path) -> Chessboard:
        board = cls(inner_corners_x=read_whole(data, "inner_corners_x", where, 2),
                    inner_corners_y=read_whole(data, "inner_corners_y", where, 2),
                    square_length=read_length(data, "square_length", where))
        board.check_printable(data, where)
        return board

    def caption(self) -> str:
        return (f"chessboard {self.inner_corners_x + 1}x{self.inner_corners_y + 1} squares "
                f"({self.inner_corners_x}x{self.inner_corners_y} inner corners), "
                f"square {fmt_mm(self.square_length)} mm")

    def black_rects_m(self) -> Rects:
        """The squares whose row + column is even (the top-left square is black, as in the texture)."""
        s = self.square_length
        nx, ny = self.squares
        return [(c * s, r * s, (c + 1) * s, (r + 1) * s) for r in range(ny) for c in range(nx) if (r + c) % 2 == 0]

    def texture(self, px_per_unit: int) -> NDArray[np.uint8]:
        nx, ny = self.squares
        cells = (np.add.outer(np.arange(ny), np.arange(nx)) % 2 == 0)
        img = np.where(cells, 0, 255).astype(np.uint8)
        return np.kron(img, np.ones((px_per_unit, px_per_unit), dtype=np.uint8))

    def detector(self) -> Finder:
        return self._find

    def _find(self, gray: NDArray[np.uint8]) -> Found:
        """Chessboard corners: the classic detector refined by ``cornerSubPix``, else the SB one.

        On the real ViSP session the classic corners fit their board poses better than
        ``findChessboardCornersSB``'s (PnP RMS 0.42 against 0.48 px), and OpenCV's Park
        method on them lands 0.02 mm from the published result (0.66 mm with SB).
        """
        pattern = (self.inner_corners_x, self.inner_corners_y)
        found, corners = cv2.findChessboardCorners(gray, pattern,
                                                   flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE)
        if found:
            corners = _refine_corners(gray, corners, pattern)
        else:
            flags = cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY
            scale = 1.0
            searched = gray
            if gray.size > SB_MAX_PIXELS:  # SB's memory grows with the pixels: search a smaller copy
                scale = math.sqrt(SB_MAX_PIXELS / gray.size)
                searched = cv2.resize(gray, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
            found, corners = cv2.findChessboardCornersSB(searched, pattern, flags=flags)
            if not found:
                return "chessboard not found"
            if scale != 1.0:  # back to full resolution (pixel centres at integers), refined there
                corners = _refine_corners(gray, (np.asarray(corners) + 0.5) / scale - 0.5, pattern)
        pts = corners.reshape(-1, 2).astype(float)
        # OpenCV may return the corners from either end (its choice depends on per-thread
        # state); take the order whose first row runs towards image +x, so the order only
        # flips when the camera rolls by more than 90 degrees (handeye_cli.core.flips decides those).
        d = pts[self.inner_corners_x - 1] - pts[0]
        if d[0] < 0 or (d[0] == 0 and d[1] < 0):
            pts = pts[::-1].copy()
        return np.arange(len(pts), dtype=np.int64), pts


def _refine_corners(gray: NDArray[np.uint8], corners: ArrayLike, pattern: tuple[int, int]) -> NDArray[np.float32]:
    """``cornerSubPix`` with a search window that stays inside a square."""
    start = np.ascontiguousarray(corners, dtype=np.float32)
    pts = start.reshape(-1, 2)
    spacing = float(np.median(np.linalg.norm(np.diff(pts.reshape(pattern[1], pattern[0], 2), axis=1), axis=2)))
    half = int(np.clip(0.4 * spacing, 2, 11))
    refined = cv2.cornerSubPix(gray, start, (half, half), (-1, -1),
                               (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 100, 1e-4))
    return np.asarray(refined, dtype=np.float32)
