"""Image reading, board detection in many images and board pose estimation.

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

import os
import stat
import struct
import threading
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import BinaryIO, TypeVar

import cv2
import numpy as np
from numpy.typing import NDArray

from handeye_cli.core.camera import CameraIntrinsics
from handeye_cli.core.errors import ImageFileError
from handeye_cli.core.geometry import rotation_from_rotvec, transform_from_rotation_translation
from handeye_cli.core.model import Detection, DetectionOutcome
from handeye_cli.core.threads import thread_map, worker_count
from handeye_cli.vision.targets.base import Target

T = TypeVar("T")

#: Largest image decoded, pixels. Beyond the largest machine-vision sensors (about 150
#: megapixels are rare; calibration cameras have 1 to 25). ChArUco detection of a
#: 108-megapixel image peaks at 570 MB per thread (OpenCV 5.1).
MAX_IMAGE_PIXELS = 100_000_000
#: Largest image file read, bytes (100 megapixels of 8-bit RGB, uncompressed, is 300 MB).
MAX_IMAGE_FILE_BYTES = 512 * 1024 * 1024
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
            # the size it has (a size hint of the limit would allocate 512 MB per image)
            data = fh.read(st.st_size + 1)
            if len(data) > st.st_size:  # it grew since: read on, up to the limit
                data += fh.read(MAX_IMAGE_FILE_BYTES + 1 - len(data))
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
    """Detects one board in grey images; build once, call for many images (one per thread).

    The board's own finder (:meth:`handeye_cli.vision.targets.base.Target.detector`) finds
    its points; this gives them in id order with their target-frame points.
    """

    def __init__(self, board: Target) -> None:
        board.check_counts()
        self.board = board
        self._points = board.corner_points()
        self._find = board.detector()

    def detect(self, gray: NDArray[np.uint8], image: str) -> DetectionOutcome:
        """Find the board in a grey image; ``image`` names it in the outcome."""
        size = (int(gray.shape[1]), int(gray.shape[0]))
        found = self._find(gray)
        if isinstance(found, str):
            return DetectionOutcome(image, None, found)
        ids, pts = found
        order = np.argsort(ids)
        ids, pts = ids[order], pts[order]
        return DetectionOutcome(image, Detection(image, size, ids, pts, self._points[ids]))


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
    board: Target,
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
    return [outcome for outcome, _ in detect_images_then(paths, board, None, jobs, progress)]


def detect_images_then(
    paths: Sequence[str | os.PathLike[str]],
    board: Target,
    then: Callable[[Detection], T] | None,
    jobs: int | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> list[tuple[DetectionOutcome, T | None]]:
    """:func:`detect_images`, and ``then(detection)`` of each detection in the same worker thread.

    ``then`` (e.g. the board pose fit, which needs the camera) runs while the other threads
    still detect, instead of in a pass of its own after the last image.

    Returns
    -------
    per image of ``paths``, in their order: its outcome and ``then`` of its detection
    (None where the board was not detected, or without ``then``).
    """
    files = [str(p) for p in paths]
    n_jobs = worker_count(jobs, len(files))

    def finish(outcome: DetectionOutcome) -> tuple[DetectionOutcome, T | None]:
        if then is None or outcome.detection is None:
            return outcome, None
        return outcome, then(outcome.detection)

    if n_jobs == 1:
        detector = BoardDetector(board)
        outcomes: list[tuple[DetectionOutcome, T | None]] = []
        for k, f in enumerate(files):
            outcomes.append(finish(_detect_file(detector, f)))
            if progress:
                progress(k + 1, len(files))
        return outcomes
    local = threading.local()

    def work(path: str) -> tuple[DetectionOutcome, T | None]:
        if not hasattr(local, "detector"):
            local.detector = BoardDetector(board)
        return finish(_detect_file(local.detector, path))

    # One image per thread: OpenCV's own worker threads would only compete with ours
    # (50 images 1280x960, 2 cores: 0.87 s with them, 0.83 s without).
    opencv_threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        # On Ctrl-C (or an error) the images not started are dropped and this thread does not
        # wait for the running ones, so the interrupt is handled at once.
        return thread_map(work, files, n_jobs, None if progress is None else lambda done: progress(done, len(files)))
    finally:
        cv2.setNumThreads(opencv_threads)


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
