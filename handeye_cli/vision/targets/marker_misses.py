"""Why a board of square markers (ChArUco, AprilGrid) is not found in an image: what the image tells.

Asked only after a detection failed (:meth:`handeye_cli.core.board.Board.why_not_found`), so it
may take its time (a few tenths of a second an image): OpenCV's marker search with its default
parameters is run with the board's dictionary, then with the other predefined dictionaries.

* The markers decode in another dictionary: the board file names the wrong one (the most
  common reason a printed board is "never found").
* Marker-shaped squares are seen but decode in none: with fewer than
  :data:`MIN_READABLE_PX_PER_BIT` pixels per marker bit (the square's side over its bits and
  border) they are too small, or too blurred, to read; with more, the focus, the exposure or
  the marker border.
* Nothing marker-shaped is seen: the board is not in view, lit or sharp.
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

#: The predefined dictionaries a board's markers are tried in when its own finds none. The
#: ``_1000`` ones hold the ``_50``, ``_100`` and ``_250`` ones of their size as their first markers.
OTHER_DICTIONARIES = ("DICT_4X4_1000", "DICT_5X5_1000", "DICT_6X6_1000", "DICT_7X7_1000", "DICT_ARUCO_ORIGINAL",
                      "DICT_APRILTAG_16h5", "DICT_APRILTAG_25h9", "DICT_APRILTAG_36h10", "DICT_APRILTAG_36h11")
#: Fewest markers another dictionary must decode to be named (a wrong dictionary decodes a few
#: markers of a board by chance: 4 of 35 on a rendered 5x5 board read as 4x4).
MIN_OTHER_MARKERS = 6
#: Fewest pixels per marker bit at which a sharp marker is read (OpenCV samples each bit on a
#: grid of 4 px by default and needs the bit's edges resolved; 2.7 px per bit with a 2-pixel blur
#: reads none).
MIN_READABLE_PX_PER_BIT = 3.5
#: Fewest marker-shaped squares that are evidence of the board (rather than of clutter).
MIN_SQUARES = 4


def _search(gray: NDArray[np.uint8], dictionary: cv2.aruco.Dictionary,
            border_bits: int) -> tuple[NDArray[np.int32], list[NDArray[np.float32]]]:
    params = cv2.aruco.DetectorParameters()
    params.markerBorderBits = border_bits
    _, ids, rejected = cv2.aruco.ArucoDetector(dictionary, params).detectMarkers(gray)
    return (np.zeros(0, np.int32) if ids is None else ids.ravel()), list(rejected)


def why_markers_not_found(gray: NDArray[np.uint8], dictionary: cv2.aruco.Dictionary, name: str,
                          border_bits: int = 1) -> str | None:
    """What the image says about a board of ``dictionary``'s markers (called ``name``) not found in it.

    Returns None when the board's own markers are read (two or more): the failure is then not
    the markers' (too few corners between them, say) and the caller's reason stands.
    """
    ids, rejected = _search(gray, dictionary, border_bits)
    if len(ids) >= 2:
        return None
    best: tuple[int, str, NDArray[np.int32]] | None = None
    for other in OTHER_DICTIONARIES:
        if other == name:
            continue
        found, _ = _search(gray, cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, other)), border_bits)
        if len(found) >= MIN_OTHER_MARKERS and (best is None or len(found) > best[0]):
            best = len(found), other, found
    if best is not None:
        count, other, found = best
        top = int(found.max())
        if other.endswith("_1000"):  # the smallest of the size that holds the ids read
            other = next(other[:-4] + f"{n}" for n in (50, 100, 250, 1000) if top < n)
        return (f"its markers decode as {other} markers ({count} of them, ids {int(found.min())}-{top}), "
                f"not as {name}: give the board file the printed board's dictionary")
    if len(rejected) < MIN_SQUARES:
        return "nothing shaped like a marker is seen: check that the board is in view, lit and in focus"
    sides = [float(np.mean(np.linalg.norm(np.roll(q.reshape(4, 2), 1, axis=0) - q.reshape(4, 2), axis=1)))
             for q in rejected]
    px_per_bit = float(np.median(sides)) / (dictionary.markerSize + 2 * border_bits)
    if px_per_bit < MIN_READABLE_PX_PER_BIT:
        return (f"{len(rejected)} marker-shaped squares are seen, {px_per_bit:.1f} px per marker bit: too few "
                f"pixels to read them ({MIN_READABLE_PX_PER_BIT:g} or more needed, sharp): bring the camera "
                "closer, use a board with larger markers or a higher resolution, and focus the lens")
    return (f"{len(rejected)} marker-shaped squares are seen ({px_per_bit:.1f} px per marker bit) but none decodes "
            f"as {name} or another predefined dictionary: check the focus, the exposure and the board file's "
            "dictionary")
