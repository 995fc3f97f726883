"""The :class:`Target` base class of the target modules, its bounds, and the helpers they share.

A board is untrusted (a board file): detection and the board's own arrays grow with its
corner count, so at most :data:`MAX_BOARD_CORNERS` points and
:data:`MAX_BOARD_SQUARES_PER_SIDE` squares (circles, tags) a side are accepted, checked
before OpenCV is called (:meth:`Target.check_counts`). A board file's lengths are
:data:`~handeye_cli.core.limits.MIN_BOARD_LENGTH_M` to
:data:`~handeye_cli.core.limits.MAX_BOARD_LENGTH_M`, the board at most
:data:`~handeye_cli.core.limits.MAX_BOARD_SIDE_M` a side (:func:`read_length`, :meth:`Target.check_printable`).
"""

from __future__ import annotations

import math
from abc import abstractmethod
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import Any, ClassVar, TypeVar

import numpy as np
from numpy.typing import NDArray

from handeye_cli.core.board import Board
from handeye_cli.core.errors import BoardFileError, option
from handeye_cli.core.limits import MAX_BOARD_LENGTH_M, MAX_BOARD_SIDE_M, MIN_BOARD_LENGTH_M, is_whole_number

#: Most inner corners of a board (a 100 x 100 chessboard; real ones have a few hundred).
MAX_BOARD_CORNERS = 10_000
#: Most squares along one side of a board.
MAX_BOARD_SQUARES_PER_SIDE = 1000
#: Fewest corners for a board pose; fewer leave the pose poorly determined.
MIN_CORNERS_FOR_POSE = 6
#: Smallest marker cell (one bit) worth printing, in printer pixels.
MIN_BIT_PX = 3.0
MM_PER_INCH = 25.4

#: Black rectangles in the target frame: (x0, y0, x1, y1), metres.
Rects = list[tuple[float, float, float, float]]
#: What a target's finder returns for one grey image: (ids (K,), pixels (K, 2)) or why not.
Found = tuple[NDArray[np.int64], NDArray[np.float64]] | str
Finder = Callable[[NDArray[np.uint8]], Found]
#: Markers found in an image: pixel corners (M, 4, 2), ids (M,), and how many the board has.
Markers = tuple[NDArray[np.float64], NDArray[np.int64], int]

T = TypeVar("T", bound="Target")


class Target(Board):
    """A calibration target: :class:`handeye_cli.core.board.Board` (what core/ uses) and
    what needs OpenCV or the board file: bounds, board-file mapping, page, texture, detector.

    Class attributes each target sets: ``type`` (the board file's), ``count_noun`` (what
    :attr:`grid_counts` counts: ``"squares"``, ``"inner corners"``, ...), ``pitch_keys`` (the
    board-file keys of its pitch, named when the board is too large), ``unit_name`` (the
    length that sets its scale, as its page names it: ``"square"``) and ``size_options``
    (the board-creation settings that set its size, named with :func:`~handeye_cli.core.errors.option`).
    """

    count_noun: ClassVar[str]
    pitch_keys: ClassVar[tuple[str, ...]]
    unit_name: ClassVar[str]
    size_options: ClassVar[str]

    @property
    def unit_m(self) -> float:
        """The length :attr:`unit_name` names, metres: ``handeye board create``'s ``--square-mm`` and alike."""
        return self.feature_pitch_m

    @property
    def squares(self) -> tuple[int, int] | None:
        """Chessboard squares along x and y (ChArUco, chessboard); None for boards without squares."""
        return None

    # ------------------------------------------------------------------ bounds

    @property
    @abstractmethod
    def grid_counts(self) -> tuple[int, int]:
        """Its counts along x and y, of :attr:`count_noun`, as a board file gives them."""

    def check_counts(self, where: str = "board") -> None:
        """Refuse (BoardFileError naming the limit) a board beyond :data:`MAX_BOARD_CORNERS` points or
        :data:`MAX_BOARD_SQUARES_PER_SIDE` squares (circles, tags) a side. The points of a board of squares
        are its inner corners."""
        counts = "{}x{} {}".format(*self.grid_counts, self.count_noun)
        if max(self.squares or self.grid_counts) > MAX_BOARD_SQUARES_PER_SIDE:
            raise BoardFileError(f"{where}: {counts} is more than {MAX_BOARD_SQUARES_PER_SIDE} squares along a side: "
                                 "not a printable board")
        if self.corner_count > MAX_BOARD_CORNERS:
            points = "points" if self.squares is None else "inner corners"
            raise BoardFileError(
                f"{where}: {counts} is {self.corner_count} {points}, more than the {MAX_BOARD_CORNERS} handeye "
                "detects: check the board file"
            )

    def check_printable(self, data: dict[str, Any], where: str) -> None:
        """:meth:`check_counts`, and refuse a board larger than
        :data:`~handeye_cli.core.limits.MAX_BOARD_SIDE_M` a side (``data``: its board file)."""
        self.check_counts(where)
        width, height = self.size_m
        if max(width, height) > MAX_BOARD_SIDE_M:
            keys = ", ".join(repr(given_key(data, key)) for key in self.pitch_keys)
            raise BoardFileError(
                f"{where}: the board ({self.describe()}) would measure {width:g} x {height:g} m, more than "
                f"{MAX_BOARD_SIDE_M:g} m a side: not a printable board (check {keys} and the counts)"
            )

    # ------------------------------------------------------------------ board file

    @classmethod
    @abstractmethod
    def from_mapping(cls: type[T], data: dict[str, Any], where: str, base_dir: Path) -> T:
        """The board a parsed board file describes, checked; ``where`` names the file in messages,
        ``base_dir`` resolves the files it names. Raises BoardFileError."""

    def to_mapping(self) -> dict[str, Any]:
        """The board-file mapping of the board (lengths in metres, keys in the order written): by
        default ``type`` and the dataclass fields, which are the board file's keys."""
        return {"type": self.type, **asdict(self)}

    @property
    def referenced_files(self) -> tuple[str, ...]:
        """Files the board file names (a ChArUco dictionary file), as paths."""
        return ()

    def with_files(self: T, rename: Callable[[str], str]) -> T:
        """The same board with each of :attr:`referenced_files` renamed by ``rename``."""
        return self

    # ------------------------------------------------------------------ page, texture, detection

    @abstractmethod
    def caption(self) -> str:
        """The first text line of its printed page: what the board is, in the units of the board file."""

    @abstractmethod
    def black_rects_m(self) -> Rects:
        """Black areas of the printed board in its target frame, disjoint (the page draws them)."""

    @abstractmethod
    def texture(self, px_per_unit: int) -> NDArray[np.uint8]:
        """Grey image of the printed area, ``px_per_unit`` pixels per :attr:`unit_m`."""

    def print_warnings(self, dpi: int | None) -> list[str]:
        """Things that make the printed board hard to detect (``dpi``: of a PNG page, None for others)."""
        return []

    @abstractmethod
    def detector(self) -> Finder:
        """A finder of its points in grey images, with its own OpenCV objects (one per thread):
        ids (K,) and pixels (K, 2) in any order, or why nothing was found."""

    def find_markers(self, gray: NDArray[np.uint8]) -> Markers | None:
        """The board's markers seen in an image (``handeye board check`` counts them); None if it has none."""
        return None


# ---------------------------------------------------------------------- board-file keys


def _shown(value: Any) -> str:
    return repr(value) if len(repr(value)) <= 40 else repr(value)[:40] + "..."


def read_whole(data: dict[str, Any], key: str, where: str, minimum: int) -> int:
    """The whole number at ``key``, at least ``minimum``."""
    if key not in data:
        raise BoardFileError(f"{where}: missing key '{key}'")
    value = data[key]
    if not is_whole_number(value) or value < minimum:
        raise BoardFileError(f"{where}: '{key}' must be a whole number >= {minimum}, got {_shown(value)}")
    return value


def read_flag(data: dict[str, Any], key: str, where: str) -> bool:
    """The true/false at ``key`` (default false)."""
    value = data.get(key, False)
    if not isinstance(value, bool):
        raise BoardFileError(f"{where}: '{key}' must be true or false, got {str(value)[:40]!r}")
    return value


def given_key(data: dict[str, Any], key: str) -> str:
    """The key a length was given with: ``key`` (metres) or ``key_mm``."""
    return key if key in data or f"{key}_mm" not in data else f"{key}_mm"


def read_length(data: dict[str, Any], key: str, where: str) -> float:
    """The length at ``key`` (metres) or ``key_mm``, in metres, within the bounds above."""
    given = given_key(data, key)
    if given not in data:
        raise BoardFileError(f"{where}: missing key '{key}' (metres) or '{key}_mm'")
    value, unit = data[given], "mm" if given.endswith("_mm") else "m"
    try:
        finite = not isinstance(value, bool) and isinstance(value, (int, float)) and math.isfinite(value)
    except OverflowError:  # an integer too large for a float
        finite = False
    if not finite or value <= 0:
        raise BoardFileError(f"{where}: '{given}' must be a positive length, got {_shown(value)}")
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


# ---------------------------------------------------------------------- drawing


def fmt_mm(value_m: float) -> str:
    """A length in millimetres as a page caption gives it (at most 3 decimals, no trailing zeros)."""
    return f"{value_m * 1000:.3f}".rstrip("0").rstrip(".")


def small_cell_warning(what: str, bit_mm: float, dpi: int | None, length: str) -> list[str]:
    """The warning that a printed marker cell of ``bit_mm`` is below :data:`MIN_BIT_PX` pixels at ``dpi``;
    ``length`` is the keyword of the length that sets the cell (``marker_mm``)."""
    if dpi is None or bit_mm / MM_PER_INCH * dpi >= MIN_BIT_PX:
        return []
    return [f"a {what} cell is {bit_mm:.2f} mm = {bit_mm / MM_PER_INCH * dpi:.1f} px at {dpi} dpi: "
            f"raise {option('dpi')} or {option(length)} (at least {MIN_BIT_PX:g} px per cell)"]


def marker_black_rects(bits: NDArray[np.uint8], x0: float, y0: float, step: float) -> Rects:
    """Black areas of a marker bitmap (cells x cells, black < 128) as (x0, y0, x1, y1) rectangles.

    The bitmap's top-left corner is at (``x0``, ``y0``) and each cell is ``step`` wide
    (metres, target frame); runs of black cells along a row are merged.
    """
    out: Rects = []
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


def pixel_coverage(lo: float, hi: float, n: int) -> tuple[int, NDArray[np.float64]]:
    """First pixel and the covered fraction of each pixel of [lo, hi] (pixel units) on 0..n."""
    first = max(0, math.floor(lo))
    last = min(n, math.ceil(hi))
    u = np.arange(first, last, dtype=float)
    return first, np.clip(np.minimum(u + 1.0, hi) - np.maximum(u, lo), 0.0, 1.0)


def rasterise_spans(spans: list[Any], shape: tuple[int, int], dtype: Any = np.float64,
                    band: int = 0) -> NDArray[np.uint8]:
    """White image (height, width) = ``shape`` with disjoint black rectangles at their exact area coverage.

    ``spans`` holds each rectangle's :func:`pixel_coverage` along x and along y; their
    coverage is summed in ``dtype``, ``band`` rows at a time (0: all at once).
    """
    height, width = shape
    image = np.empty(shape, dtype=np.uint8)
    for top in range(0, height, band or height):
        bottom = min(top + (band or height), height)
        black = np.zeros((bottom - top, width), dtype=dtype)
        for (cx0, cov_x), (cy0, cov_y) in spans:
            r0, r1 = max(cy0, top), min(cy0 + cov_y.size, bottom)
            if cov_x.size and r1 > r0:
                cover = np.outer(cov_y[r0 - cy0:r1 - cy0], cov_x).astype(dtype)
                black[r0 - top:r1 - top, cx0:cx0 + cov_x.size] += cover
        image[top:bottom] = np.rint(255.0 * (1.0 - np.clip(black, 0.0, 1.0))).astype(np.uint8)
    return image


def rasterise_rects(rects_m: Rects, size_m: tuple[float, float], shape: tuple[int, int]) -> NDArray[np.uint8]:
    """:func:`rasterise_spans` of rectangles in metres on an image covering ``[0, size_m[0]] x [0, size_m[1]]``."""
    height, width = shape
    sx, sy = width / size_m[0], height / size_m[1]
    spans = [(pixel_coverage(x0 * sx, x1 * sx, width), pixel_coverage(y0 * sy, y1 * sy, height))
             for x0, y0, x1, y1 in rects_m]
    return rasterise_spans(spans, shape)
