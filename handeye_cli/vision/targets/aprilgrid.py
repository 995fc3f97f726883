"""Kalibr's AprilGrid of AprilTags 36h11 (``type: aprilgrid``, or Kalibr's target file; keys in docs/boards.md).

Tag ``t`` is in column ``t % tag_cols`` and, counted from the bottom as printed, row
``t // tag_cols`` (Kalibr's layout: tag 0 at the bottom left); in the target frame
(origin at the outer corner of the top-left tag as printed, y down) its top-left
corner is at ``(col p, (tag_rows - 1 - row_from_bottom) p)``, ``p = tag_size (1 + tag_spacing)``.
Corner id ``4 t + k``: k = 0 bottom-left, 1 bottom-right, 2 top-right, 3 top-left of
the tag as printed (Kalibr's counter-clockwise order from the tag's origin).
"""

from __future__ import annotations

from dataclasses import astuple
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from handeye_cli.core.errors import BoardFileError, option
from handeye_cli.core.records import record
from handeye_cli.vision.targets.base import (
    Finder,
    Found,
    Rects,
    Target,
    fmt_mm,
    marker_black_rects,
    rasterise_rects,
    read_length,
    read_whole,
    small_cell_warning,
)
from handeye_cli.vision.targets.marker_misses import why_markers_not_found

#: The dictionary of AprilGrid tags (Kalibr's tag family 36h11).
APRILTAG_DICTIONARY = "DICT_APRILTAG_36h11"
#: Tags of that dictionary: the most an AprilGrid can have.
APRILTAG_36H11_TAGS = 587
#: Data bits per side of an AprilTag 36h11 (the marker's black border comes on top).
ARUCO_DATA_BITS_36H11 = 6
#: Kalibr's ``tagSpacing`` (gap / tag size) accepted: tags that touch or are far apart are not a grid.
TAG_SPACING_RANGE = (0.05, 2.0)
#: Where along each tag edge its profile is sampled (fractions of the edge), and how many.
EDGE_SAMPLE_SPAN = (0.12, 0.88)
EDGE_SAMPLES = 16
#: Fewest AprilGrid tags for a board pose (4 corners each).
MIN_TAGS_FOR_POSE = 2


@record
class AprilGrid(Target):
    """A Kalibr AprilGrid: ``tag_cols`` x ``tag_rows`` AprilTags 36h11, ids row by row from the bottom left.

    Attributes
    ----------
    tag_cols, tag_rows : tags along the board's x axis and y axis (Kalibr's ``tagCols``,
        ``tagRows``).
    tag_size : side of a tag's black square, metres (Kalibr's ``tagSize``).
    tag_spacing : the gap between neighbouring tags as a fraction of ``tag_size``
        (Kalibr's ``tagSpacing``).
    border_bits : width of a tag's black border in bits: 2 as Kalibr prints them (its
        ``blackTagBorder``), 1 as OpenCV's ``generateImageMarker`` draws by default. The
        tag's 6 x 6 data bits and its border fill ``tag_size``.
    """

    tag_cols: int
    tag_rows: int
    tag_size: float
    tag_spacing: float
    border_bits: int = 2

    type = "aprilgrid"
    count_noun = "tags"
    pitch_keys = ("tagSize", "tagSpacing")
    unit_name = "tag"
    size_options = f"{option('tag_mm')}, fewer {option('grid')} tags"

    @property
    def pitch(self) -> float:
        """Distance between the same corners of neighbouring tags, metres."""
        return self.tag_size * (1.0 + self.tag_spacing)

    @property
    def tag_count(self) -> int:
        return self.tag_cols * self.tag_rows

    @property
    def corner_count(self) -> int:
        """Number of tag corners (ids 0..count-1; 4 per tag)."""
        return 4 * self.tag_count

    @property
    def size_m(self) -> tuple[float, float]:
        """Width and height of the tags' area (no margin beyond the outer tags)."""
        gap = self.tag_size * self.tag_spacing
        return self.tag_cols * self.pitch - gap, self.tag_rows * self.pitch - gap

    @property
    def feature_pitch_m(self) -> float:
        return float(self.pitch)

    @property
    def unit_m(self) -> float:
        return self.tag_size

    def tag_origins(self) -> NDArray[np.float64]:
        """Top-left corner (x, y) of each tag as printed, shape (tag_count, 2), metres, by tag id."""
        tags = np.arange(self.tag_count)
        col, row_up = tags % self.tag_cols, tags // self.tag_cols
        return np.stack([col * self.pitch, (self.tag_rows - 1 - row_up) * self.pitch], axis=1)

    def corner_points(self) -> NDArray[np.float64]:
        """Tag corners in the target frame, shape (corner_count, 3), metres, by id ``4 t + k``."""
        s = self.tag_size
        # k = 0 bottom-left, 1 bottom-right, 2 top-right, 3 top-left (y down: bottom is +s)
        offsets = np.array([[0.0, s], [s, s], [s, 0.0], [0.0, 0.0]])
        pts = np.zeros((self.corner_count, 3))
        pts[:, :2] = (self.tag_origins()[:, None, :] + offsets[None]).reshape(-1, 2)
        return pts

    def describe(self) -> str:
        return (f"AprilGrid {self.tag_cols}x{self.tag_rows} tags 36h11, {self.tag_size * 1000:g} mm tags, "
                f"spacing {self.tag_spacing:g} ({self.tag_size * self.tag_spacing * 1000:g} mm gaps)")

    @property
    def grid_counts(self) -> tuple[int, int]:
        return self.tag_cols, self.tag_rows

    def check_counts(self, where: str = "board") -> None:
        """Also refuse more tags than the AprilTag 36h11 family has (:data:`APRILTAG_36H11_TAGS`)."""
        if self.tag_count > APRILTAG_36H11_TAGS:
            raise BoardFileError(
                f"{where}: {self.tag_cols}x{self.tag_rows} tags is {self.tag_count} tags, more than the "
                f"{APRILTAG_36H11_TAGS} of the AprilTag 36h11 family: use fewer tagCols or tagRows"
            )
        super().check_counts(where)

    @classmethod
    def from_mapping(cls, data: dict[str, Any], where: str, base_dir: Path) -> AprilGrid:
        for key in ("tagCols", "tagRows", "tagSpacing"):  # tagSize or tagSize_mm: read_length says which is missing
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
        board = cls(tag_cols=read_whole(data, "tagCols", where, 1), tag_rows=read_whole(data, "tagRows", where, 1),
                    tag_size=read_length(data, "tagSize", where), tag_spacing=float(spacing), border_bits=int(border))
        board.check_printable(data, where)
        if board.tag_count < 2:
            raise BoardFileError(f"{where}: an AprilGrid needs at least 2 tags, got {board.tag_count}")
        return board

    def to_mapping(self) -> dict[str, Any]:
        """Kalibr's keys (and ``type``), so Kalibr reads the file too."""
        keys = ("tagCols", "tagRows", "tagSize", "tagSpacing", "border_bits")  # in the order of the fields
        return {"type": self.type, "target_type": "aprilgrid", **dict(zip(keys, astuple(self), strict=True))}

    def caption(self) -> str:
        return (f"AprilGrid {self.tag_cols}x{self.tag_rows} tags 36h11, tag {fmt_mm(self.tag_size)} mm, "
                f"tagSpacing {self.tag_spacing:g}, black border {self.border_bits} bits")

    def black_rects_m(self) -> Rects:
        """Each tag is ``Dictionary.generateImageMarker(tag_id, 6 + 2 border_bits,
        borderBits=border_bits)`` scaled to ``tag_size`` with its top-left corner at
        :meth:`tag_origins`; runs of black cells along a row are merged."""
        self.check_counts()
        dictionary = aprilgrid_dictionary()
        cells = dictionary.markerSize + 2 * self.border_bits
        step = self.tag_size / cells
        out: Rects = []
        for tag, (x0, y0) in enumerate(self.tag_origins()):
            bits = dictionary.generateImageMarker(tag, cells, borderBits=self.border_bits)
            out += marker_black_rects(bits, x0, y0, step)
        return out

    def texture(self, px_per_unit: int) -> NDArray[np.uint8]:
        """``px_per_unit`` pixels per ``tag_size``: ``round(size / pixel)`` pixels a side, the tags
        drawn at exact area coverage."""
        w_m, h_m = self.size_m
        per_m = px_per_unit / self.tag_size
        shape = (max(1, round(h_m * per_m)), max(1, round(w_m * per_m)))
        return rasterise_rects(self.black_rects_m(), self.size_m, shape)

    def print_warnings(self, dpi: int | None) -> list[str]:
        bit_mm = self.tag_size * 1000.0 / (aprilgrid_dictionary().markerSize + 2 * self.border_bits)
        return small_cell_warning("tag", bit_mm, dpi, "tag_mm")

    def why_not_found(self, gray: NDArray[np.uint8]) -> str | None:
        """Tags of another family, too few pixels per tag bit, or nothing tag-shaped
        (:func:`~handeye_cli.vision.targets.marker_misses.why_markers_not_found`)."""
        return why_markers_not_found(gray, aprilgrid_dictionary(), APRILTAG_DICTIONARY, self.border_bits)

    def detector(self) -> Finder:
        """OpenCV's ``ArucoDetector`` on ``DICT_APRILTAG_36h11`` with the board's border, corners
        moved onto the tags' fitted edges (:func:`_refine_quads`)."""
        params = cv2.aruco.DetectorParameters()
        params.markerBorderBits = self.border_bits
        params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
        tag_detector = cv2.aruco.ArucoDetector(aprilgrid_dictionary(), params)

        def find(gray: NDArray[np.uint8]) -> Found:
            """Tag corners as ids ``4 t + k``.

            OpenCV gives each marker's corners top-left, top-right, bottom-right, bottom-left
            of the marker as printed: Kalibr's k is ``3 - opencv_index``. Ids beyond the grid
            and repeated ids (a tag of another board in view) are left out.
            """
            corners, tag_ids, _ = tag_detector.detectMarkers(gray)
            if tag_ids is None or len(tag_ids) == 0:
                return "no AprilTags found"
            tags = np.asarray(tag_ids).reshape(-1).astype(np.int64)
            quads = np.asarray(corners, dtype=float).reshape(-1, 4, 2)
            unique, counts = np.unique(tags, return_counts=True)
            keep = (tags < self.tag_count) & np.isin(tags, unique[counts == 1])
            if np.count_nonzero(keep) < MIN_TAGS_FOR_POSE:
                return (f"only {np.count_nonzero(keep)} AprilGrid tags (need {MIN_TAGS_FOR_POSE})" if keep.any()
                        else f"{len(tags)} AprilTags but none of this {self.tag_cols}x{self.tag_rows} grid")
            tags, quads = tags[keep], quads[keep]
            cells = 2 * self.border_bits + ARUCO_DATA_BITS_36H11
            quads = _refine_quads(gray, quads, cells, self.border_bits, self.tag_spacing)
            kalibr_k = np.array([3, 2, 1, 0])  # Kalibr corner k is OpenCV corner 3 - k
            ids = (4 * tags[:, None] + np.arange(4)[None]).reshape(-1)
            return ids, quads[:, kalibr_k].reshape(-1, 2)

        return find


def aprilgrid_dictionary() -> cv2.aruco.Dictionary:
    """OpenCV's AprilTag 36h11 dictionary (the tags of an :class:`AprilGrid`)."""
    return cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, APRILTAG_DICTIONARY))


def _refine_quads(gray: NDArray[np.uint8], quads: NDArray[np.float64], cells: int, border_bits: int,
                  gap_ratio: float) -> NDArray[np.float64]:
    """Tag corners (T, 4, 2) moved to the intersections of the tag's four fitted edges.

    A tag's outer edge (black inside, white gap outside) is sampled at
    :data:`EDGE_SAMPLES` places along :data:`EDGE_SAMPLE_SPAN` of its length; at each the
    edge sits at the gradient-weighted centre of the grey profile across it, and a
    line is fitted through them (total least squares). Each corner is the crossing
    of its two edges. ``cornerSubPix`` on these L-shaped corners is biased outwards by
    about 0.2 px under blur (the board pose's distance with it); the edges are not.
    A tag whose edges cannot be measured keeps its corners.
    """
    gray_f = gray.astype(np.float32)
    n_tags = len(quads)
    start = quads
    end = np.roll(quads, -1, axis=1)  # edge e runs from corner e to corner e+1
    side = np.linalg.norm(end - start, axis=2)  # (T, 4)
    bit_px = side.min(axis=1) / cells
    reach = np.clip(np.minimum(0.7 * border_bits * bit_px, 0.45 * gap_ratio * cells * bit_px), 1.0, 4.0)  # (T,)
    direction = (end - start) / np.maximum(side, 1e-9)[..., None]
    centre = quads.mean(axis=1)
    normal = np.stack([-direction[..., 1], direction[..., 0]], axis=-1)
    mid = 0.5 * (start + end)
    outward = np.sign(np.sum((mid - centre[:, None]) * normal, axis=2, keepdims=True))
    normal = normal * np.where(outward == 0, 1.0, outward)  # pointing out of the tag (dark to bright)
    t = np.linspace(*EDGE_SAMPLE_SPAN, EDGE_SAMPLES)
    steps = 33  # samples across an edge, 1/4 px apart at the longest reach
    unit = np.linspace(-1.0, 1.0, steps)
    offsets = unit[None, :] * reach[:, None]  # (T, P)
    base = start[:, :, None] + t[None, None, :, None] * (end - start)[:, :, None]  # (T, 4, S, 2)
    pts = base[:, :, :, None, :] + offsets[:, None, None, :, None] * normal[:, :, None, None, :]  # (T, 4, S, P, 2)
    flat = pts.reshape(-1, steps, 2).astype(np.float32)
    prof = cv2.remap(gray_f, flat[..., 0], flat[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    prof = prof.reshape(n_tags, 4, EDGE_SAMPLES, steps).astype(float)
    grad = np.clip(np.diff(prof, axis=3), 0.0, None)
    at = 0.5 * (offsets[:, 1:] + offsets[:, :-1])  # (T, P-1)
    weight = grad.sum(axis=3)
    shift = (grad * at[:, None, None, :]).sum(axis=3) / np.maximum(weight, 1e-9)  # (T, 4, S)
    edge_pts = base + shift[..., None] * normal[:, :, None, :]
    # line through each edge's points: centroid and principal direction
    mean = edge_pts.mean(axis=2)
    dev = edge_pts - mean[:, :, None]
    cov = np.einsum("tesi,tesj->teij", dev, dev)
    _, vecs = np.linalg.eigh(cov)
    line_dir = vecs[..., :, 1]  # (T, 4, 2) largest eigenvector
    # corner e is the crossing of edge e-1 (ending there) and edge e (starting there)
    p1, d1 = np.roll(mean, 1, axis=1), np.roll(line_dir, 1, axis=1)
    p2, d2 = mean, line_dir
    det = d1[..., 0] * (-d2[..., 1]) - d1[..., 1] * (-d2[..., 0])
    rhs = p2 - p1
    s1 = (rhs[..., 0] * (-d2[..., 1]) - rhs[..., 1] * (-d2[..., 0])) / np.where(np.abs(det) < 1e-9, np.nan, det)
    refined = p1 + s1[..., None] * d1
    contrast = prof.max(axis=3) - prof.min(axis=3)
    ok = (np.all(np.isfinite(refined), axis=(1, 2))
          & np.all(np.linalg.norm(refined - quads, axis=2) < 1.5 + 0.5 * reach[:, None], axis=1)
          & np.all(contrast.min(axis=2) > 20.0, axis=1))
    return np.where(ok[:, None, None], refined, quads)
