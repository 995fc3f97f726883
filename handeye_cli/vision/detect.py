"""Target detection, board pose estimation and intrinsic calibration (the OpenCV layer).

Image points are in pixels with OpenCV's convention (the centre of the top-left
pixel is (0, 0)); object points are in the target frame (see :mod:`handeye_cli.core.board`),
metres. ``target2cam`` maps target-frame points into the camera frame (OpenCV's
``rvec, tvec`` from ``solvePnP``).

Image files are untrusted: a 1 MB PNG may decode to 30000 x 30000 pixels. Before
anything is decoded, the file's own header gives its size (PNG, JPEG, BMP, TIFF, PNM
and WebP headers are read here: OpenCV has no header-only read, and
``IMREAD_REDUCED_*`` still decodes a PNG at full size first), and files beyond
:data:`MAX_IMAGE_PIXELS` or :data:`MAX_IMAGE_FILE_BYTES` are refused; other formats
are not decoded at all. The decoders' own messages (libpng, libjpeg: "Corrupt JPEG
data ...", written straight to file descriptor 2) are kept off the terminal while an
image is decoded.
"""

from __future__ import annotations

import math
import os
import stat
import struct
import threading
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor, as_completed
from pathlib import Path
from typing import BinaryIO

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from handeye_cli.core.board import AprilGrid, Board, CharucoBoard, Chessboard, CircleGrid
from handeye_cli.core.camera import CameraIntrinsics
from handeye_cli.core.errors import ImageFileError
from handeye_cli.core.geometry import rotation_from_rotvec, transform_from_rotation_translation
from handeye_cli.core.model import Detection, DetectionOutcome
from handeye_cli.vision.board import aprilgrid_dictionary, check_board_size, cv_charuco_board

#: Fewest corners for a board pose; fewer leave the pose poorly determined.
MIN_CORNERS_FOR_POSE = 6

#: Data bits per side of an AprilTag 36h11 (the marker's black border comes on top).
ARUCO_DATA_BITS_36H11 = 6
#: Where along each tag edge its profile is sampled (fractions of the edge), and how many.
EDGE_SAMPLE_SPAN = (0.12, 0.88)
EDGE_SAMPLES = 16
#: Fewest AprilGrid tags for a board pose (4 corners each).
MIN_TAGS_FOR_POSE = 2
#: Blob areas the circle-grid finder accepts, pixels: the smallest dot (OpenCV's default;
#: smaller ones let letters' holes in), and the largest as a fraction of the image
#: (OpenCV's default of 5000 px loses close views).
MIN_CIRCLE_AREA_PX = 25.0
MAX_CIRCLE_AREA_FRACTION = 0.05

#: Largest image decoded, pixels. Beyond the largest machine-vision sensors (about 150
#: megapixels are rare; calibration cameras have 1 to 25). ChArUco detection of a
#: 108-megapixel image peaks at 570 MB per thread (OpenCV 5.1).
MAX_IMAGE_PIXELS = 100_000_000
#: Largest image file read, bytes (100 megapixels of 8-bit RGB, uncompressed, is 300 MB).
MAX_IMAGE_FILE_BYTES = 512 * 1024 * 1024
#: ``findChessboardCornersSB`` needs about 250 bytes per pixel (2 megapixels: 580 MB; 12
#: megapixels: 2.5 GB, 9.5 s): larger images are searched at this size and the corners
#: found refined at full resolution.
SB_MAX_PIXELS = 2_000_000
#: The formats whose headers are read (others are not decoded).
IMAGE_FORMATS = "PNG, JPEG, BMP, TIFF, PNM (PGM, PPM, PBM, PAM) or WebP"
#: Why an image was not read, when nothing more precise is known.
UNREADABLE = "unreadable image file"


# ------------------------------------------------------------------ image headers


class _Unusable(Exception):
    """An image that is not decoded; ``beyond_limits`` when it is refused for its size."""

    def __init__(self, reason: str, beyond_limits: bool = False) -> None:
        super().__init__(reason)
        self.beyond_limits = beyond_limits


def _exact(fh: BinaryIO, n: int) -> bytes:
    data = fh.read(n)
    if len(data) != n:
        raise _Unusable(UNREADABLE)
    return data


def _png_size(fh: BinaryIO) -> tuple[int, int]:
    fh.seek(8)
    length, kind = struct.unpack(">I4s", _exact(fh, 8))
    if kind != b"IHDR" or length < 8:
        raise _Unusable(UNREADABLE)
    return struct.unpack(">II", _exact(fh, 8))


_JPEG_SOF = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}


def _jpeg_size(fh: BinaryIO, file_size: int) -> tuple[int, int]:
    pos = 2
    while pos < file_size:  # every step moves forward: at most file_size steps
        fh.seek(pos)
        byte = fh.read(1)
        if not byte:
            break
        if byte != b"\xff":
            raise _Unusable(UNREADABLE)
        marker = fh.read(1)
        while marker == b"\xff":  # fill bytes
            marker = fh.read(1)
        if not marker:
            break
        code = marker[0]
        if code in (0x01, *range(0xD0, 0xD8)):  # no length field
            pos = fh.tell()
            continue
        if code in (0xD9, 0xDA):  # end of image, or the scan before any frame header
            break
        (length,) = struct.unpack(">H", _exact(fh, 2))
        if length < 2:
            raise _Unusable(UNREADABLE)
        if code in _JPEG_SOF:
            _, height, width = struct.unpack(">BHH", _exact(fh, 5))
            return width, height
        pos = fh.tell() + length - 2
    raise _Unusable(UNREADABLE)


def _bmp_size(fh: BinaryIO) -> tuple[int, int]:
    fh.seek(14)
    (header,) = struct.unpack("<I", _exact(fh, 4))
    if header == 12:
        width, height = struct.unpack("<HH", _exact(fh, 4))
    else:
        width, height = struct.unpack("<ii", _exact(fh, 8))
    return abs(width), abs(height)


def _tiff_size(fh: BinaryIO, head: bytes) -> tuple[int, int]:
    order = "<" if head[:2] == b"II" else ">"
    (version,) = struct.unpack(order + "H", head[2:4])
    big = version == 43
    fh.seek(4)
    if big:
        fh.seek(8)
        (offset,) = struct.unpack(order + "Q", _exact(fh, 8))
    else:
        (offset,) = struct.unpack(order + "I", _exact(fh, 4))
    fh.seek(offset)
    (count,) = struct.unpack(order + ("Q" if big else "H"), _exact(fh, 8 if big else 2))
    entry = 20 if big else 12
    if count > 4096:
        raise _Unusable(UNREADABLE)
    table = _exact(fh, entry * count)
    found: dict[int, int] = {}
    for k in range(count):
        raw = table[k * entry : (k + 1) * entry]
        tag, kind = struct.unpack(order + "HH", raw[:4])
        if tag not in (256, 257):
            continue
        value = raw[12:] if big else raw[8:]
        if kind == 3:  # SHORT
            (found[tag],) = struct.unpack(order + "H", value[:2])
        elif kind == 4:  # LONG
            (found[tag],) = struct.unpack(order + "I", value[:4])
        elif kind == 16 and big:  # LONG8
            (found[tag],) = struct.unpack(order + "Q", value[:8])
    if 256 not in found or 257 not in found:
        raise _Unusable(UNREADABLE)
    return found[256], found[257]


def _pnm_size(fh: BinaryIO) -> tuple[int, int]:
    fh.seek(0)
    head = fh.read(65536)
    if head[:2] == b"P7":  # PAM: WIDTH and HEIGHT lines
        fields: dict[bytes, int] = {}
        for line in head.split(b"\n")[1:]:
            parts = line.split()
            if len(parts) == 2 and parts[0] in (b"WIDTH", b"HEIGHT") and parts[1].isdigit():
                fields[parts[0]] = int(parts[1])
            if parts[:1] == [b"ENDHDR"]:
                break
        if len(fields) != 2:
            raise _Unusable(UNREADABLE)
        return fields[b"WIDTH"], fields[b"HEIGHT"]
    tokens: list[bytes] = []
    for line in head[2:].split(b"\n"):
        tokens += line.split(b"#", 1)[0].split()
        if len(tokens) >= 2:
            break
    if len(tokens) < 2 or not (tokens[0].isdigit() and tokens[1].isdigit()):
        raise _Unusable(UNREADABLE)
    return int(tokens[0]), int(tokens[1])


def _webp_size(fh: BinaryIO) -> tuple[int, int]:
    fh.seek(12)
    chunk = _exact(fh, 4)
    fh.seek(20)
    data = _exact(fh, 10)
    if chunk == b"VP8 ":
        if data[3:6] != b"\x9d\x01\x2a":
            raise _Unusable(UNREADABLE)
        width, height = struct.unpack("<HH", data[6:10])
        return width & 0x3FFF, height & 0x3FFF
    if chunk == b"VP8L":
        if data[0] != 0x2F:
            raise _Unusable(UNREADABLE)
        (bits,) = struct.unpack("<I", data[1:5])
        return (bits & 0x3FFF) + 1, ((bits >> 14) & 0x3FFF) + 1
    if chunk == b"VP8X":
        return int.from_bytes(data[4:7], "little") + 1, int.from_bytes(data[7:10], "little") + 1
    raise _Unusable(UNREADABLE)


def image_header_size(path: str | os.PathLike[str]) -> tuple[int, int]:
    """(width, height) in pixels from an image file's header, without decoding it.

    Raises
    ------
    ImageFileError
        Not one of :data:`IMAGE_FORMATS`, or a header cut short.
    """
    try:
        with open(path, "rb") as fh:
            return _header_size(fh, os.fstat(fh.fileno()).st_size)
    except _Unusable as err:
        raise ImageFileError(f"{path}: {err} (not a {IMAGE_FORMATS} file, or its header is damaged)") from None
    except OSError as err:
        raise ImageFileError(f"{path}: cannot be read ({err.strerror or err})") from err


def _header_size(fh: BinaryIO, file_size: int) -> tuple[int, int]:
    head = fh.read(16)
    try:
        if head.startswith(b"\x89PNG\r\n\x1a\n"):
            return _png_size(fh)
        if head.startswith(b"\xff\xd8"):
            return _jpeg_size(fh, file_size)
        if head.startswith(b"BM"):
            return _bmp_size(fh)
        if head[:4] in (b"II*\x00", b"MM\x00*", b"II+\x00", b"MM\x00+"):
            return _tiff_size(fh, head)
        if head[:1] == b"P" and head[1:2] in (b"1", b"2", b"3", b"4", b"5", b"6", b"7"):
            return _pnm_size(fh)
        if head[:4] == b"RIFF" and head[8:12] == b"WEBP":
            return _webp_size(fh)
    except struct.error:
        raise _Unusable(UNREADABLE) from None
    raise _Unusable(UNREADABLE)


def _megapixels(pixels: int) -> str:
    return f"{pixels / 1e6:.3g} megapixels"


def _read_checked(path: Path) -> bytes:
    """The bytes of an image file whose header passed the limits; raises :class:`_Unusable`."""
    try:
        with open(path, "rb") as fh:
            st = os.fstat(fh.fileno())
            if not stat.S_ISREG(st.st_mode):
                raise _Unusable(UNREADABLE)
            if st.st_size > MAX_IMAGE_FILE_BYTES:
                raise _Unusable(
                    f"a {st.st_size / 2**20:.0f} MB file, more than the {MAX_IMAGE_FILE_BYTES // 2**20} MB "
                    "handeye reads as an image",
                    beyond_limits=True,
                )
            width, height = _header_size(fh, st.st_size)
            if width <= 0 or height <= 0:
                raise _Unusable(UNREADABLE)
            if width * height > MAX_IMAGE_PIXELS:
                raise _Unusable(
                    f"{width}x{height} pixels ({_megapixels(width * height)}), more than the "
                    f"{_megapixels(MAX_IMAGE_PIXELS)} handeye decodes: not a calibration image",
                    beyond_limits=True,
                )
            fh.seek(0)
            data = fh.read(MAX_IMAGE_FILE_BYTES + 1)
    except OSError:
        raise _Unusable(UNREADABLE) from None
    if not data or len(data) > MAX_IMAGE_FILE_BYTES:
        raise _Unusable(UNREADABLE)
    return data


# -------------------------------------------------------- native messages while decoding


class _QuietNativeStderr:
    """While any thread decodes, file descriptor 2 goes to the null device.

    libpng and libjpeg (under OpenCV) print warnings such as "libpng error: IDAT: CRC
    error" or "Corrupt JPEG data: premature end of data segment" straight to file
    descriptor 2, past Python; the caller reports the image as unreadable instead. The
    redirection is counted, so threads decoding at once share it; ``HANDEYE_DEBUG=1``
    turns it off.
    """

    _lock = threading.Lock()
    _depth = 0
    _saved: int | None = None

    def __enter__(self) -> None:
        cls = type(self)
        with cls._lock:
            if cls._depth == 0 and _silence_wanted():
                try:
                    import sys

                    sys.stderr.flush()
                    saved = os.dup(2)
                except (OSError, ValueError, AttributeError):
                    saved = None
                if saved is not None:
                    sink = os.open(os.devnull, os.O_WRONLY)
                    os.dup2(sink, 2)
                    os.close(sink)
                cls._saved = saved
            cls._depth += 1

    def __exit__(self, *exc: object) -> None:
        cls = type(self)
        with cls._lock:
            cls._depth -= 1
            if cls._depth == 0 and cls._saved is not None:
                os.dup2(cls._saved, 2)
                os.close(cls._saved)
                cls._saved = None


def _silence_wanted() -> bool:
    return os.environ.get("HANDEYE_DEBUG", "").strip().lower() not in ("1", "true", "yes")


def _decode_gray(path: Path) -> NDArray[np.uint8]:
    data = _read_checked(path)
    buf = np.frombuffer(data, dtype=np.uint8)
    with _QuietNativeStderr():
        try:
            img = cv2.imdecode(buf, cv2.IMREAD_GRAYSCALE)
        except cv2.error:
            img = None
    if img is None or img.size == 0 or img.ndim != 2 or img.dtype != np.uint8:
        raise _Unusable(UNREADABLE)
    return np.asarray(img, dtype=np.uint8)


class BoardDetector:
    """Detects one board in grey images; build once, call for many images."""

    def __init__(self, board: Board) -> None:
        check_board_size(board)
        self.board = board
        self._points = board.corner_points()
        if isinstance(board, CharucoBoard):
            self._cv_board = cv_charuco_board(board)
            self._detector = cv2.aruco.CharucoDetector(self._cv_board)
            # A second pass that looks for the markers the first one missed near where the
            # board says they are: rosi_charuco's 2.png has 4 corners without it, 6+ with.
            # It costs ~7% more per image, so it only runs when the first pass missed corners.
            refine = cv2.aruco.CharucoParameters()
            refine.tryRefineMarkers = True
            self._refining_detector = cv2.aruco.CharucoDetector(self._cv_board, refine, cv2.aruco.DetectorParameters())
        elif isinstance(board, AprilGrid):
            params = cv2.aruco.DetectorParameters()
            params.markerBorderBits = board.border_bits
            params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
            self._tag_detector = cv2.aruco.ArucoDetector(aprilgrid_dictionary(), params)

    def detect(self, gray: NDArray[np.uint8], image: str) -> DetectionOutcome:
        """Find the board in a grey image; ``image`` names it in the outcome."""
        size = (int(gray.shape[1]), int(gray.shape[0]))
        if isinstance(self.board, CharucoBoard):
            corners, ids, marker_corners, _ = self._detector.detectBoard(gray)
            if ids is None or len(ids) < self.board.corner_count:
                again = self._refining_detector.detectBoard(gray)
                if again[1] is not None and (ids is None or len(again[1]) > len(ids)):
                    corners, ids, marker_corners, _ = again
            n_markers = 0 if marker_corners is None else len(marker_corners)
            if ids is None or len(ids) == 0:
                why = "no board markers found" if n_markers == 0 else f"{n_markers} markers but no ChArUco corners"
                return DetectionOutcome(image, None, why)
            ids = ids.reshape(-1).astype(np.int64)
            pts = corners.reshape(-1, 2).astype(float)
            if len(ids) < MIN_CORNERS_FOR_POSE:
                return DetectionOutcome(image, None, f"only {len(ids)} corners (need {MIN_CORNERS_FOR_POSE})")
            if self._cv_board.checkCharucoCornersCollinear(ids.reshape(-1, 1).astype(np.int32)):
                return DetectionOutcome(image, None, f"the {len(ids)} corners found lie on one line")
        elif isinstance(self.board, CircleGrid):
            ids, pts = self._detect_circles(gray, self.board)
            if ids is None:
                return DetectionOutcome(image, None, f"{self.board.pattern} circle grid not found")
        elif isinstance(self.board, AprilGrid):
            found = self._detect_aprilgrid(gray, self.board)
            if isinstance(found, str):
                return DetectionOutcome(image, None, found)
            ids, pts = found
        else:
            ids, pts = self._detect_chessboard(gray, self.board)
            if ids is None:
                return DetectionOutcome(image, None, "chessboard not found")
        order = np.argsort(ids)
        ids, pts = ids[order], pts[order]
        return DetectionOutcome(image, Detection(image, size, ids, pts, self._points[ids]))

    def _detect_aprilgrid(
        self, gray: NDArray[np.uint8], board: AprilGrid
    ) -> tuple[NDArray[np.int64], NDArray[np.float64]] | str:
        """Tag corners as ids ``4 t + k`` (k: bottom-left, bottom-right, top-right, top-left as printed).

        OpenCV gives each marker's corners top-left, top-right, bottom-right, bottom-left
        of the marker as printed: Kalibr's k is ``3 - opencv_index``. Ids beyond the grid
        and repeated ids (a tag of another board in view) are left out.
        """
        corners, tag_ids, _ = self._tag_detector.detectMarkers(gray)
        if tag_ids is None or len(tag_ids) == 0:
            return "no AprilTags found"
        tags = np.asarray(tag_ids).reshape(-1).astype(np.int64)
        quads = np.asarray(corners, dtype=float).reshape(-1, 4, 2)
        unique, counts = np.unique(tags, return_counts=True)
        keep = (tags < board.tag_count) & np.isin(tags, unique[counts == 1])
        if np.count_nonzero(keep) < MIN_TAGS_FOR_POSE:
            return (f"only {np.count_nonzero(keep)} AprilGrid tags (need {MIN_TAGS_FOR_POSE})" if keep.any()
                    else f"{len(tags)} AprilTags but none of this {board.tag_cols}x{board.tag_rows} grid")
        tags, quads = tags[keep], quads[keep]
        cells = 2 * board.border_bits + ARUCO_DATA_BITS_36H11
        quads = _refine_quads(gray, quads, cells, board.border_bits, board.tag_spacing)
        kalibr_k = np.array([3, 2, 1, 0])  # Kalibr corner k is OpenCV corner 3 - k
        ids = (4 * tags[:, None] + np.arange(4)[None]).reshape(-1)
        pts = quads[:, kalibr_k].reshape(-1, 2)
        return ids, pts

    def _circle_finder(self, gray: NDArray[np.uint8]) -> cv2.SimpleBlobDetector:
        params = cv2.SimpleBlobDetector_Params()
        params.minArea = MIN_CIRCLE_AREA_PX
        params.maxArea = max(MIN_CIRCLE_AREA_PX + 1.0, MAX_CIRCLE_AREA_FRACTION * gray.size)
        return cv2.SimpleBlobDetector_create(params)

    def _detect_circles(
        self, gray: NDArray[np.uint8], board: CircleGrid
    ) -> tuple[NDArray[np.int64] | None, NDArray[np.float64]]:
        """Circle centres by ``findCirclesGrid``, on the image and then on its inverse.

        Dark dots are tried first unless the board is ``white_on_black``; the other
        polarity is tried when the grid is not found. A symmetric grid's order is made
        right-handed (a mirror image cannot be a view of the board) with its first row
        running towards image +x where that is a matter of choice; the turns that remain
        are resolved by :mod:`handeye_cli.core.flips`.
        """
        pattern = (board.circles_x, board.circles_y)
        flags = cv2.CALIB_CB_SYMMETRIC_GRID if board.symmetric else cv2.CALIB_CB_ASYMMETRIC_GRID
        finder = self._circle_finder(gray)
        inverted = cv2.bitwise_not(gray)
        tries = (inverted, gray) if board.white_on_black else (gray, inverted)
        centres = None
        for searched in tries:
            for extra in (0, cv2.CALIB_CB_CLUSTERING):
                found, centres = cv2.findCirclesGrid(searched, pattern, flags=flags | extra, blobDetector=finder)
                if found:
                    break
            if found:
                break
        if not found or centres is None:
            return None, np.zeros((0, 2))
        pts = np.asarray(centres, dtype=float).reshape(board.circles_y, board.circles_x, 2)
        if board.symmetric:
            pts = _right_handed_grid(pts)
        return np.arange(board.corner_count, dtype=np.int64), pts.reshape(-1, 2).copy()

    @staticmethod
    def _refine_corners(gray: NDArray[np.uint8], corners: ArrayLike, pattern: tuple[int, int]) -> NDArray[np.float32]:
        """``cornerSubPix`` with a search window that stays inside a square."""
        start = np.ascontiguousarray(corners, dtype=np.float32)
        pts = start.reshape(-1, 2)
        spacing = float(np.median(np.linalg.norm(np.diff(pts.reshape(pattern[1], pattern[0], 2), axis=1), axis=2)))
        half = int(np.clip(0.4 * spacing, 2, 11))
        refined = cv2.cornerSubPix(
            gray, start, (half, half), (-1, -1), (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 100, 1e-4)
        )
        return np.asarray(refined, dtype=np.float32)

    @staticmethod
    def _detect_chessboard(
        gray: NDArray[np.uint8], board: Chessboard
    ) -> tuple[NDArray[np.int64] | None, NDArray[np.float64]]:
        """Chessboard corners: the classic detector refined by ``cornerSubPix``, else the SB one.

        On the real ViSP session the classic corners fit their board poses better than
        ``findChessboardCornersSB``'s (PnP RMS 0.42 against 0.48 px), and OpenCV's Park
        method on them lands 0.02 mm from the published result (0.66 mm with SB).
        """
        pattern = (board.inner_corners_x, board.inner_corners_y)
        found, corners = cv2.findChessboardCorners(
            gray, pattern, flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
        )
        if found:
            corners = BoardDetector._refine_corners(gray, corners, pattern)
        else:
            flags = cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY
            scale = 1.0
            searched = gray
            if gray.size > SB_MAX_PIXELS:  # SB's memory grows with the pixels: search a smaller copy
                scale = math.sqrt(SB_MAX_PIXELS / gray.size)
                searched = cv2.resize(gray, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
            found, corners = cv2.findChessboardCornersSB(searched, pattern, flags=flags)
            if not found:
                return None, np.zeros((0, 2))
            if scale != 1.0:  # back to full resolution (pixel centres at integers), refined there
                corners = BoardDetector._refine_corners(gray, (np.asarray(corners) + 0.5) / scale - 0.5, pattern)
        pts = corners.reshape(-1, 2).astype(float)
        # OpenCV may return the corners from either end (its choice depends on per-thread
        # state); take the order whose first row runs towards image +x, so the order only
        # flips when the camera rolls by more than 90 degrees (handeye_cli.core.flips decides those).
        d = pts[board.inner_corners_x - 1] - pts[0]
        if d[0] < 0 or (d[0] == 0 and d[1] < 0):
            pts = pts[::-1].copy()
        return np.arange(len(pts), dtype=np.int64), pts


def _refine_quads(
    gray: NDArray[np.uint8], quads: NDArray[np.float64], cells: int, border_bits: int, gap_ratio: float
) -> NDArray[np.float64]:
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
    ok = (
        np.all(np.isfinite(refined), axis=(1, 2))
        & np.all(np.linalg.norm(refined - quads, axis=2) < 1.5 + 0.5 * reach[:, None], axis=1)
        & np.all(contrast.min(axis=2) > 20.0, axis=1)
    )
    return np.where(ok[:, None, None], refined, quads)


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


def read_gray(path: str | os.PathLike[str]) -> NDArray[np.uint8] | None:
    """Read an image as 8-bit grey; None when it cannot be read.

    Raises
    ------
    ImageFileError
        The file is beyond :data:`MAX_IMAGE_PIXELS` or :data:`MAX_IMAGE_FILE_BYTES`
        (checked from its header, before decoding); the message names file and limit.
    """
    p = Path(path)
    if not p.is_file():
        return None
    try:
        return _decode_gray(p)
    except _Unusable as err:
        if err.beyond_limits:
            raise ImageFileError(f"{p}: {err}") from None
        return None


def _detect_file(detector: BoardDetector, path: str) -> DetectionOutcome:
    p = Path(path)
    name = p.name
    try:
        gray = _decode_gray(p)
    except _Unusable as err:
        return DetectionOutcome(name, None, str(err))
    try:
        return detector.detect(gray, name)
    except cv2.error as err:  # e.g. OpenCV out of memory: this image only
        lines = [ln.strip() for ln in str(err).splitlines() if ln.strip()]
        return DetectionOutcome(name, None, f"board detection failed ({lines[-1] if lines else 'OpenCV error'})")


def detect_images(
    paths: Sequence[str | os.PathLike[str]],
    board: Board,
    jobs: int | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> list[DetectionOutcome]:
    """Detect the board in every image, in parallel over ``jobs`` threads.

    OpenCV releases the GIL while it decodes images and detects markers, so threads
    run in parallel without the start-up cost (and the fork hazards) of processes.
    Each thread has its own detector.

    Parameters
    ----------
    paths : image files.
    board : the target.
    jobs : worker threads; None or 0 means all cores, 1 runs in this thread.
    progress : called as ``progress(done, total)`` after each image.

    Returns
    -------
    list of DetectionOutcome, in the order of ``paths``.
    """
    files = [str(p) for p in paths]
    n_jobs = jobs or os.cpu_count() or 1
    n_jobs = max(1, min(n_jobs, len(files)))
    if n_jobs == 1:
        detector = BoardDetector(board)
        outcomes: list[DetectionOutcome] = []
        for k, f in enumerate(files):
            outcomes.append(_detect_file(detector, f))
            if progress:
                progress(k + 1, len(files))
        return outcomes
    local = threading.local()

    def work(path: str) -> DetectionOutcome:
        if not hasattr(local, "detector"):
            local.detector = BoardDetector(board)
        return _detect_file(local.detector, path)

    results: list[DetectionOutcome | None] = [None] * len(files)
    # One image per thread: OpenCV's own worker threads would only compete with ours
    # (50 images 1280x960, 2 cores: 0.87 s with them, 0.83 s without).
    opencv_threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    pool = ThreadPoolExecutor(max_workers=n_jobs)
    try:
        futures = {pool.submit(work, f): k for k, f in enumerate(files)}
        for done, fut in enumerate(as_completed(futures), start=1):
            results[futures[fut]] = fut.result()
            if progress:
                progress(done, len(files))
    finally:
        # Not ``with``: on Ctrl-C (or an error) the images not started are dropped and this
        # thread does not wait for the running ones, so the interrupt is handled at once.
        pool.shutdown(wait=False, cancel_futures=True)
        cv2.setNumThreads(opencv_threads)
    return [r for r in results if r is not None]


def estimate_target2cam(detection: Detection, camera: CameraIntrinsics) -> tuple[NDArray[np.float64], float]:
    """Pose of the target in the camera frame from one detection.

    Uses IPPE for the planar target (both of its solutions are tried) refined by
    Levenberg-Marquardt on the reprojection error.

    Returns
    -------
    target2cam : (4, 4), metres.
    rms_px : RMS reprojection error of the detected corners under that pose, pixels.
    """
    obj = detection.object_points.astype(np.float64)
    img = detection.image_points.astype(np.float64)
    k, d = camera.camera_matrix, camera.dist_coeffs
    n, rvecs, tvecs, errs = cv2.solvePnPGeneric(obj, img, k, d, flags=cv2.SOLVEPNP_IPPE)
    if n == 0:
        raise ValueError(f"{detection.image}: no board pose found")
    best = int(np.argmin(np.asarray(errs).ravel()))
    rvec, tvec = cv2.solvePnPRefineLM(obj, img, k, d, rvecs[best].copy(), tvecs[best].copy())
    proj, _ = cv2.projectPoints(obj, rvec, tvec, k, d)
    rms = float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - img) ** 2, axis=1))))
    pose = transform_from_rotation_translation(rotation_from_rotvec(rvec.ravel()), tvec.ravel())
    return pose, rms


def project_points(
    object_points: NDArray[np.float64], target2cam: NDArray[np.float64], camera: CameraIntrinsics
) -> NDArray[np.float64]:
    """Pixel coordinates (K, 2) of target-frame points (K, 3) seen through ``target2cam``."""
    rvec, _ = cv2.Rodrigues(np.asarray(target2cam[:3, :3], dtype=np.float64))
    proj, _ = cv2.projectPoints(
        np.asarray(object_points, dtype=np.float64),
        rvec,
        target2cam[:3, 3].astype(np.float64),
        camera.camera_matrix,
        camera.dist_coeffs,
    )
    return proj.reshape(-1, 2)


def calibrate_intrinsics(
    detections: Sequence[Detection], image_size: tuple[int, int], flags: int = 0
) -> tuple[CameraIntrinsics, list[float]]:
    """Intrinsic calibration (OpenCV ``calibrateCamera``) from board detections.

    Returns
    -------
    camera : intrinsics with ``source="calibrated"`` and the overall RMS (pixels).
    per_image_rms_px : RMS reprojection error of each detection, pixels.
    """
    usable = [d for d in detections if len(d.corner_ids) >= MIN_CORNERS_FOR_POSE]
    if len(usable) < 3:
        raise ValueError(f"only {len(usable)} images with a board: at least 3 are needed to calibrate a camera")
    obj = [d.object_points.astype(np.float32) for d in usable]
    img = [d.image_points.astype(np.float32) for d in usable]
    rms, k, dist, rvecs, tvecs = cv2.calibrateCamera(obj, img, image_size, None, None, flags=flags)
    camera = CameraIntrinsics(k, dist.ravel(), image_size, "calibrated", float(rms))
    per_image = []
    for o, i, r, t in zip(obj, img, rvecs, tvecs):
        proj, _ = cv2.projectPoints(o, r, t, k, dist)
        per_image.append(float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - i) ** 2, axis=1)))))
    return camera, per_image
