"""What core/ knows of a calibration target (board): the :class:`Board` base class, and point grids.

The target frame (``target``) of every board: origin at the outer top-left corner of the
board's printed area (``size_m``, what the page and the texture draw), x to the right
along a row, y down, z into the board (right-handed). Object points are in metres with
z = 0, numbered by id (``corner_points()[k]`` is point id ``k``).

The target types are the classes of :mod:`handeye_cli.vision.targets`, one module each,
which also draw, detect and read them (:class:`handeye_cli.vision.targets.base.Target`);
core/ uses only what :class:`Board` declares, so it stays numpy only.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import ClassVar

import numpy as np
from numpy.typing import NDArray

from handeye_cli.core.records import record


@record
class PointGrid:
    """A rectangular grid of points: id ``k`` at column ``k % columns``, row ``k // columns``.

    Point (col, row) is at ``((col + 1) spacing, (row + 1) spacing, 0)`` (symmetric
    grids: chessboard inner corners, symmetric circle grids) or, when ``staggered``,
    ``((2 col + row % 2 + 1) spacing, (row + 1) spacing, 0)`` (asymmetric circle grids).
    """

    columns: int
    rows: int
    spacing: float
    staggered: bool = False

    @property
    def extent_m(self) -> tuple[float, float]:
        """(width, height) of the area the grid is centred in, metres (one spacing of margin)."""
        across = 2 * self.columns + 1 if self.staggered else self.columns + 1
        return across * self.spacing, (self.rows + 1) * self.spacing

    def points(self) -> NDArray[np.float64]:
        """The points in the target frame, shape (columns * rows, 3), metres, by id."""
        ids = np.arange(self.columns * self.rows)
        col, row = ids % self.columns, ids // self.columns
        pts = np.zeros((len(ids), 3))
        pts[:, 0] = (2 * col + row % 2 + 1 if self.staggered else col + 1) * self.spacing
        pts[:, 1] = (row + 1) * self.spacing
        return pts


class Board(ABC):
    """A calibration target as core/ sees it: numbers only.

    Attributes
    ----------
    type : the board file's ``type`` of this kind of target (``"charuco"``, ...).
    corner_count : number of points (ids ``0 .. corner_count - 1``).
    size_m : (width, height) of the printed area, metres.
    feature_pitch_m : distance between neighbouring features, metres (a square, the
        centre spacing of a circle grid, a tag plus its gap).
    """

    type: ClassVar[str]

    @property
    @abstractmethod
    def corner_count(self) -> int: ...

    @property
    @abstractmethod
    def size_m(self) -> tuple[float, float]: ...

    @property
    @abstractmethod
    def feature_pitch_m(self) -> float: ...

    @abstractmethod
    def corner_points(self) -> NDArray[np.float64]:
        """Points in the target frame, shape (corner_count, 3), metres, by id."""

    def point_grid(self) -> PointGrid | None:
        """The grid the points form when a detector may number them from either end (see
        :mod:`handeye_cli.core.flips`); None when every point is told apart (coded targets)."""
        return None

    def point_bias_px(self, ids: NDArray[np.int64], target2cam: NDArray[np.float64], camera_matrix: NDArray[np.float64],
                      dist_coeffs: NDArray[np.float64]) -> NDArray[np.float64] | None:
        """(K, 2) pixels: where the detector sees the points ``ids`` less where they project, for the
        board at ``target2cam`` seen through the intrinsics; None when it sees them where they
        project. Corners (chessboard, ChArUco, AprilGrid) are points of the image itself: None.
        A circle's centre is not (:meth:`handeye_cli.vision.targets.circles.CircleGrid.point_bias_px`)."""
        return None

    def why_not_found(self, gray: NDArray[np.uint8]) -> str | None:
        """Why the board's detector finds nothing in the 8-bit grey image ``gray``, as far as the image
        tells (markers of another dictionary, too few pixels per marker bit, a layout of the board's
        markers the board file gets wrong), or None: nothing more
        to say than "not found". Asked only after a detection failed; may take a few tenths of a
        second (:meth:`handeye_cli.vision.targets.charuco.CharucoBoard.why_not_found`)."""
        return None

    @abstractmethod
    def describe(self) -> str:
        """One line saying what the board is, for messages."""
