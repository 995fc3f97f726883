"""Grids of circles, found by OpenCV's ``findCirclesGrid`` (``type: circles``; keys in docs/boards.md).

Centre id ``k`` is column ``col = k % circles_x`` and row ``row = k // circles_x``, at
``((col + 1) s, (row + 1) s, 0)`` (symmetric) or ``((2 col + row % 2 + 1) s, (row + 1) s, 0)``
(asymmetric, OpenCV's calibration sample shifted by ``(s, s)``): the origin is the outer
corner of a margin of one spacing around the centres, as for chessboards.
"""

from __future__ import annotations

import math
from dataclasses import asdict
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from handeye_cli.core.board import PointGrid
from handeye_cli.core.errors import BoardFileError, option
from handeye_cli.core.projection import project_camera_points
from handeye_cli.core.records import record
from handeye_cli.vision.targets.base import Finder, Found, Rects, Target, fmt_mm, read_flag, read_length, read_whole

CIRCLE_PATTERNS = ("symmetric", "asymmetric")
#: Default circle diameter, as a fraction of ``spacing`` (symmetric grids: half the
#: distance between neighbours; asymmetric: ``spacing`` is half a row's pitch, see
#: :class:`CircleGrid`, so the diagonal neighbours are ``sqrt(2) spacing`` apart).
DEFAULT_DIAMETER_RATIO = 0.5
#: A printed circle is a stack of this tall strips (metres), each as wide as the circle's
#: area in it (so the stack has the circle's area and centroid), within CIRCLE_STRIPS.
CIRCLE_STRIP_M = 0.15e-3
CIRCLE_STRIPS = (16, 128)
#: Blob areas the circle-grid finder accepts, pixels: the smallest dot (OpenCV's default;
#: smaller ones let letters' holes in), and the largest as a fraction of the image
#: (OpenCV's default of 5000 px loses close views).
MIN_CIRCLE_AREA_PX = 25.0
MAX_CIRCLE_AREA_FRACTION = 0.05
#: Points of a circle's outline whose projected polygon's centroid stands for the blob's
#: (:meth:`CircleGrid.point_bias_px`; the polygon's own error is second order in 1/M).
CIRCLE_OUTLINE_POINTS = 96


@record
class CircleGrid(Target):
    """A grid of circles.

    Attributes
    ----------
    circles_x, circles_y : circles along the board's x axis (per row) and y axis (rows);
        OpenCV's ``patternSize``.
    spacing : metres. Symmetric grid: between neighbouring centres. Asymmetric grid (as in
        OpenCV's calibration sample): rows are ``spacing`` apart and every other row is
        shifted by ``spacing``, so centres in a row are ``2 spacing`` apart.
    pattern : ``"symmetric"`` or ``"asymmetric"``.
    diameter : circle diameter, metres (default ``0.5 spacing``).
    white_on_black : white circles on a black area (the detector also tries the
        inverted image when the grid is not found, so this matters for printing).
    """

    circles_x: int
    circles_y: int
    spacing: float
    pattern: str = "symmetric"
    diameter: float | None = None
    white_on_black: bool = False

    type = "circles"
    count_noun = "circles"
    pitch_keys = ("spacing",)
    unit_name = "circle spacing"
    size_options = f"{option('spacing_mm')}, fewer {option('grid')} circles"

    @property
    def symmetric(self) -> bool:
        return self.pattern == "symmetric"

    @property
    def diameter_m(self) -> float:
        return self.diameter if self.diameter is not None else DEFAULT_DIAMETER_RATIO * self.spacing

    @property
    def corner_count(self) -> int:
        """Number of circles (ids 0..count-1)."""
        return self.circles_x * self.circles_y

    @property
    def size_m(self) -> tuple[float, float]:
        """Width and height of the printed area (centres plus a margin of one spacing)."""
        return self.point_grid().extent_m

    @property
    def feature_pitch_m(self) -> float:
        return float(self.spacing)

    def corner_points(self) -> NDArray[np.float64]:
        """Circle centres in the target frame, shape (corner_count, 3), metres, by id."""
        return self.point_grid().points()

    def point_grid(self) -> PointGrid:
        return PointGrid(self.circles_x, self.circles_y, self.spacing, staggered=not self.symmetric)

    def point_bias_px(self, ids: NDArray[np.int64], target2cam: NDArray[np.float64], camera_matrix: NDArray[np.float64],
                      dist_coeffs: NDArray[np.float64]) -> NDArray[np.float64]:
        """How far the centre the finder sees is from the image of the circle's centre (pixels, (K, 2)).

        The finder takes the centroid of each dark blob (OpenCV's ``SimpleBlobDetector``), and
        the image of a circle seen at an angle is an ellipse whose centroid is not the image
        of the circle's centre: perspective draws the nearer half larger. The shift grows
        with the circle's size and tilt, the same way in every image of a pose: on a 7x7 grid
        of 17.5 mm circles at 0.6 m, 1280x960 (renders), 0.089 px RMS, where the corner noise
        is 0.033 px; it biased the board poses' depth and the hand-eye translation by 0.2-0.9
        mm, 5-10 times its stated 1-sigma (docs/boards.md). This is the centroid of the circle's outline
        (:data:`CIRCLE_OUTLINE_POINTS` points) projected through the lens model, less the
        projection of its centre.
        """
        centres = self.corner_points()[np.asarray(ids, dtype=np.int64)]
        angle = np.linspace(0.0, 2.0 * np.pi, CIRCLE_OUTLINE_POINTS, endpoint=False)
        ring = np.stack([np.cos(angle), np.sin(angle), np.zeros_like(angle)], axis=1) * (self.diameter_m / 2.0)
        rot, shift = target2cam[:3, :3], target2cam[:3, 3]
        outline = (centres[:, None, :] + ring[None]) @ rot.T + shift  # (K, M, 3) in the camera frame
        px = project_camera_points(outline.reshape(-1, 3), camera_matrix, dist_coeffs).reshape(len(centres), -1, 2)
        x, y = px[..., 0], px[..., 1]
        x1, y1 = np.roll(x, -1, axis=1), np.roll(y, -1, axis=1)
        cross = x * y1 - x1 * y
        area6 = 3.0 * cross.sum(axis=1)  # six times the polygon's signed area
        centroid = np.stack([((x + x1) * cross).sum(axis=1), ((y + y1) * cross).sum(axis=1)], axis=1) / area6[:, None]
        return centroid - project_camera_points(centres @ rot.T + shift, camera_matrix, dist_coeffs)

    def describe(self) -> str:
        colour = ", white on black" if self.white_on_black else ""
        return (f"{self.pattern} circle grid {self.circles_x}x{self.circles_y}, "
                f"{self.spacing * 1000:g} mm spacing, {self.diameter_m * 1000:g} mm circles{colour}")

    @property
    def grid_counts(self) -> tuple[int, int]:
        return self.circles_x, self.circles_y

    @classmethod
    def from_mapping(cls, data: dict[str, Any], where: str, base_dir: Path) -> CircleGrid:
        pattern = data.get("pattern", "symmetric")
        if pattern not in CIRCLE_PATTERNS:
            raise BoardFileError(f"{where}: 'pattern' must be symmetric or asymmetric, got {str(pattern)[:40]!r}")
        has_diameter = "diameter" in data or "diameter_mm" in data
        board = cls(circles_x=read_whole(data, "circles_x", where, 2 if pattern == "symmetric" else 1),
                    circles_y=read_whole(data, "circles_y", where, 2 if pattern == "symmetric" else 3),
                    spacing=read_length(data, "spacing", where), pattern=pattern,
                    diameter=read_length(data, "diameter", where) if has_diameter else None,
                    white_on_black=read_flag(data, "white_on_black", where))
        board.check_printable(data, where)
        if board.corner_count < 4:
            raise BoardFileError(f"{where}: a circle grid needs at least 4 circles, got {board.corner_count}")
        # symmetric: neighbours are spacing apart; asymmetric: rows are (the printed page
        # draws each row of circles in its own band)
        if board.diameter_m >= board.spacing:
            raise BoardFileError(
                f"{where}: 'diameter' ({board.diameter_m:g} m) must be smaller than 'spacing' ({board.spacing:g} m)"
            )
        return board

    def to_mapping(self) -> dict[str, Any]:
        """``pattern`` first; ``diameter`` (default: half the spacing) and ``white_on_black`` only when set."""
        given = {key: value for key, value in asdict(self).items() if value is not None and value is not False}
        return {"type": self.type, "pattern": given.pop("pattern"), **given}

    def caption(self) -> str:
        colour = ", white on black" if self.white_on_black else ""
        return (f"{self.pattern} circle grid {self.circles_x}x{self.circles_y}, spacing {fmt_mm(self.spacing)} mm, "
                f"diameter {fmt_mm(self.diameter_m)} mm{colour}")

    def black_rects_m(self) -> Rects:
        """The printed area as horizontal strips.

        Each circle is a stack of strips (:data:`CIRCLE_STRIP_M` tall) whose widths give
        each strip the circle's area within it: the stack has the circle's area and, by
        symmetry, its centre. White on black: the printed area (``size_m``) minus those
        strips. Circle rows do not overlap (the diameter is below the row spacing).
        """
        r = self.diameter_m / 2.0
        n = int(min(max(math.ceil(self.diameter_m / CIRCLE_STRIP_M), CIRCLE_STRIPS[0]), CIRCLE_STRIPS[1]))
        h = self.diameter_m / n
        half_widths = [
            (_disk_area_below(-r + (j + 1) * h, r) - _disk_area_below(-r + j * h, r)) / (2.0 * h) for j in range(n)
        ]
        rows: dict[float, list[float]] = {}
        for x, y, _ in self.corner_points():
            rows.setdefault(round(float(y), 12), []).append(float(x))
        width, height = self.size_m
        out: Rects = []
        top = 0.0
        for yc in sorted(rows):
            xs = sorted(rows[yc])
            if self.white_on_black and yc - r > top:
                out.append((0.0, top, width, yc - r))
            for j, w in enumerate(half_widths):
                y0, y1 = yc - r + j * h, yc - r + (j + 1) * h
                if not self.white_on_black:
                    out.extend((x - w, y0, x + w, y1) for x in xs)
                    continue
                left = 0.0
                for x in xs:
                    out.append((left, y0, x - w, y1))
                    left = x + w
                out.append((left, y0, width, y1))
            top = yc + r
        if self.white_on_black and top < height:
            out.append((0.0, top, width, height))
        return out

    def texture(self, px_per_unit: int) -> NDArray[np.uint8]:
        """``px_per_unit`` pixels per ``spacing``: every centre falls on a pixel corner; each disk
        is drawn at its exact area coverage (8 x 8 samples a pixel), so its grey-level centroid
        is its centre."""
        w_m, h_m = self.size_m
        width, height = round(w_m / self.spacing) * px_per_unit, round(h_m / self.spacing) * px_per_unit
        tile, half = _disk_tile(self.diameter_m / self.spacing * px_per_unit / 2.0)
        ink = np.zeros((height, width))
        for x, y, _ in self.corner_points():
            u, v = round(x / self.spacing * px_per_unit), round(y / self.spacing * px_per_unit)
            u0, v0 = u - half, v - half
            a0, b0 = max(0, -u0), max(0, -v0)
            a1, b1 = min(tile.shape[1], width - u0), min(tile.shape[0], height - v0)
            ink[v0 + b0:v0 + b1, u0 + a0:u0 + a1] += tile[b0:b1, a0:a1]
        ink = np.clip(ink, 0.0, 1.0)
        level = ink if self.white_on_black else 1.0 - ink
        return np.rint(255.0 * level).astype(np.uint8)

    def detector(self) -> Finder:
        return self._find

    def _find(self, gray: NDArray[np.uint8]) -> Found:
        """Circle centres by ``findCirclesGrid``, on the image and then on its inverse.

        Dark dots are tried first unless the board is ``white_on_black``; the other
        polarity is tried when the grid is not found. A symmetric grid's order is made
        right-handed (a mirror image cannot be a view of the board) with its first row
        running towards image +x where that is a matter of choice; the turns that remain
        are resolved by :mod:`handeye_cli.core.flips`.
        """
        pattern = (self.circles_x, self.circles_y)
        flags = cv2.CALIB_CB_SYMMETRIC_GRID if self.symmetric else cv2.CALIB_CB_ASYMMETRIC_GRID
        params = cv2.SimpleBlobDetector_Params()
        params.minArea = MIN_CIRCLE_AREA_PX
        params.maxArea = max(MIN_CIRCLE_AREA_PX + 1.0, MAX_CIRCLE_AREA_FRACTION * gray.size)
        finder = cv2.SimpleBlobDetector_create(params)
        inverted = cv2.bitwise_not(gray)
        tries = (inverted, gray) if self.white_on_black else (gray, inverted)
        centres = None
        for searched in tries:
            for extra in (0, cv2.CALIB_CB_CLUSTERING):
                found, centres = cv2.findCirclesGrid(searched, pattern, flags=flags | extra, blobDetector=finder)
                if found:
                    break
            if found:
                break
        if not found or centres is None:
            return f"{self.pattern} circle grid not found"
        pts = np.asarray(centres, dtype=float).reshape(self.circles_y, self.circles_x, 2)
        if self.symmetric:
            pts = _right_handed_grid(pts)
        return np.arange(self.corner_count, dtype=np.int64), pts.reshape(-1, 2).copy()


def _disk_area_below(y: float, r: float) -> float:
    """Area of a disk of radius r below height y (from its centre; y in [-r, r])."""
    y = min(max(y, -r), r)
    return y * math.sqrt(max(r * r - y * y, 0.0)) + r * r * math.asin(y / r) + 0.5 * math.pi * r * r


def _disk_tile(radius_px: float, supersample: int = 8) -> tuple[NDArray[np.float64], int]:
    """Area coverage of a disk centred on a pixel corner, and the tile's half size ``R`` (centre at (R, R))."""
    half = int(np.ceil(radius_px)) + 1
    n = 2 * half
    sub = (np.arange(n * supersample) + 0.5) / supersample - half
    inside = (sub[:, None] ** 2 + sub[None, :] ** 2) <= radius_px**2
    return inside.reshape(n, supersample, n, supersample).mean(axis=(1, 3)), half


def _right_handed_grid(pts: NDArray[np.float64]) -> NDArray[np.float64]:
    """A (rows, cols, 2) grid of image points in an order that a view of the board can have.

    The board's x (along a row) and y (down the columns) axes, seen from the front, turn
    clockwise in the image (x right, y down): a grid found mirrored has its rows
    reversed. Of the two orders a half turn apart, the one whose first row runs
    towards image +x is taken (as for chessboards).
    """
    along = pts[0, -1] - pts[0, 0]
    down = pts[-1, 0] - pts[0, 0]
    if along[0] * down[1] - along[1] * down[0] < 0:
        pts = pts[:, ::-1]
        along = -along
    if along[0] < 0 or (along[0] == 0 and along[1] < 0):
        pts = pts[::-1, ::-1]
    return np.ascontiguousarray(pts)
