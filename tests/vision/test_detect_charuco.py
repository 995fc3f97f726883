"""CharucoFinder: markers searched on a reduced image, corners refined at full resolution, and
the fall back to the full image when the reduced search misses markers (rendered images)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from handeye_cli.core.camera import CameraIntrinsics
from handeye_cli.core.geometry import rotation_from_rpy
from handeye_cli.vision.render import RenderStyle, charuco_texture, render_view
from handeye_cli.vision.targets import CharucoBoard, DictionarySpec
from handeye_cli.vision.targets.charuco import CharucoFinder, cv_charuco_board

BOARD = CharucoBoard(10, 7, 0.030, 0.022, DictionarySpec(name="DICT_5X5_100"))
SIZE = (1280, 960)
K = np.array([[1100.0, 0.0, 640.0], [0.0, 1100.0, 480.0], [0.0, 0.0, 1.0]])
CAMERA = CameraIntrinsics(K, np.zeros(5), SIZE)


def _view(distance_m: float, rpy_deg: tuple[float, float, float], seed: int) -> tuple[np.ndarray, np.ndarray]:
    """A rendered 1280x960 image of the board centred at ``distance_m`` and the truth (54, 2) of its corners."""
    texture, extent = charuco_texture(cv_charuco_board(BOARD), 60)
    target2cam = np.eye(4)
    target2cam[:3, :3] = rotation_from_rpy(np.radians(rpy_deg))
    centre = np.array([extent[0] / 2, extent[1] / 2, 0.0])
    target2cam[:3, 3] = np.array([0.01, -0.005, distance_m]) - target2cam[:3, :3] @ centre
    image = render_view(texture, extent, target2cam, CAMERA, np.random.default_rng(seed), RenderStyle())
    corners_cam = BOARD.corner_points() @ target2cam[:3, :3].T + target2cam[:3, 3]
    truth, _ = cv2.projectPoints(corners_cam, np.zeros(3), np.zeros(3), K, np.zeros(5))
    return image, truth.reshape(-1, 2)


@pytest.mark.parametrize("rpy_deg, seed", [((-10.0, 8.0, 30.0), 1), ((12.0, 0.0, 45.0), 2)])
def test_reduced_search_finds_the_full_image_corners(rpy_deg, seed):
    image, truth = _view(0.55, rpy_deg, seed)  # the board ~600 px wide
    finder = CharucoFinder(BOARD)
    assert finder.quick_markers(image) is not None  # the markers came from the 640x480 search
    ids, corners = finder(image)
    full_ids, full_corners = CharucoFinder(BOARD, reduced_search=False)(image)
    assert ids.tolist() == full_ids.tolist() == list(range(BOARD.corner_count))
    # the same refinement from two starting points: the same corners to a hundredth of a pixel
    assert np.abs(corners - full_corners).max() < 0.01
    # render noise (blur 0.6 px, noise 2 grey levels): OpenCV's own corners are off by up to
    # ~0.25 px on such images, the refined ones stay within a tenth of a pixel
    assert np.abs(corners - truth[ids]).max() < 0.1


def test_a_small_board_falls_back_to_the_full_image():
    image, truth = _view(2.0, (10.0, -10.0, 0.0), 3)  # the board ~130 px wide, markers ~10 px
    finder = CharucoFinder(BOARD)
    assert finder.quick_markers(image) is None  # too small for the 640x480 search
    found = finder(image)
    assert not isinstance(found, str), found
    ids, corners = found
    assert len(ids) >= 40  # found on the full image
    full_ids, full_corners = CharucoFinder(BOARD, reduced_search=False)(image)
    assert ids.tolist() == full_ids.tolist()
    assert np.array_equal(corners, full_corners)
    # corners this small keep OpenCV's refinement (windows under 4 px): within a pixel of the truth
    assert np.abs(corners - truth[ids]).max() < 1.0


VIEWS = [((-10.0, 8.0, 30.0), 0.55), ((12.0, 0.0, 45.0), 0.6), ((20.0, -15.0, 10.0), 0.7),
         ((-25.0, 10.0, -20.0), 0.5), ((5.0, 25.0, 60.0), 0.65), ((0.0, 0.0, 0.0), 0.6)]


def test_the_board_finder_finds_opencvs_corners_closer_to_the_truth_at_both_sizes():
    """The default finder on 1280x960 images (the quick search on the image halved) and on
    640x480 ones (the quick search on the image itself), then the margin refinement: the
    corners OpenCV's full search finds; at 1280x960 closer to the truth (six views, when
    written: 0.039 against 0.052 px RMS), at 640x480 as close (0.0522 against 0.0519)."""
    squared: dict[str, list[float]] = {"1280": [], "640": []}
    squared_cv: dict[str, list[float]] = {"1280": [], "640": []}
    opencv = cv2.aruco.CharucoDetector(cv_charuco_board(BOARD))
    quick = 0
    for seed, (rpy_deg, distance_m) in enumerate(VIEWS):
        image, truth = _view(distance_m, rpy_deg, seed + 10)
        small = cv2.resize(image, (640, 480), interpolation=cv2.INTER_AREA)
        # pixel centres: full-size pixel c is reduced pixel (c + 0.5) / 2 - 0.5
        for size, img, true_px in (("1280", image, truth), ("640", small, (truth + 0.5) / 2.0 - 0.5)):
            found = BOARD.detector()(img)
            assert not isinstance(found, str), found
            ids, corners = found
            corners_cv, ids_cv, _, _ = opencv.detectBoard(img)
            assert ids.tolist() == ids_cv.ravel().tolist()
            squared[size] += list(np.sum((corners - true_px[ids]) ** 2, axis=1))
            squared_cv[size] += list(np.sum((corners_cv.reshape(-1, 2) - true_px[ids]) ** 2, axis=1))
        # the quick search (one threshold, markers it missed recovered from its rejected candidates)
        # finds what it must on most views; the others fall back to OpenCV's search
        quick += CharucoFinder(BOARD).quick_markers(small) is not None
    assert quick >= 4, quick
    rms = {size: float(np.sqrt(np.mean(squared[size]))) for size in squared}
    rms_cv = {size: float(np.sqrt(np.mean(squared_cv[size]))) for size in squared}
    assert rms["1280"] < 0.85 * rms_cv["1280"], (rms, rms_cv)
    # at 640x480 the white margins are ~4 px, the refinement's smallest window: no closer, no farther
    assert rms["640"] < 1.05 * rms_cv["640"], (rms, rms_cv)


def test_the_quick_search_passes_over_contours_shorter_than_a_readable_marker():
    """Specks (7x7 px black squares, contours of 24 px: over OpenCV's default minimum of
    0.03 x 640 = 19 px) scattered on the flat parts of a 640x480 image are no candidates of the quick
    search: a 5x5 marker of one pixel a cell (7 cells with its border) is 28 px around. The
    board's markers are found as by OpenCV's default search."""
    image, _ = _view(0.6, (5.0, -8.0, 15.0), 21)
    small = cv2.resize(image, (640, 480), interpolation=cv2.INTER_AREA)
    rng = np.random.default_rng(4)
    for x, y in rng.integers((5, 5), (625, 465), size=(400, 2)):
        patch = small[y - 4:y + 11, x - 4:x + 11]
        if int(patch.max()) - int(patch.min()) < 25:  # on flat ground only, clear of the board's ink
            small[y:y + 7, x:x + 7] = patch.min() // 3
    finder = CharucoFinder(BOARD)
    search = finder._marker_search(640, quick=True)
    corners, ids, rejected = search.detectMarkers(small)
    perimeters = [cv2.arcLength(np.asarray(c, dtype=np.float32).reshape(-1, 1, 2), True) for c in rejected]
    assert min(perimeters, default=28.0) >= 27.0, sorted(perimeters)[:5]
    default = cv2.aruco.ArucoDetector(cv_charuco_board(BOARD).getDictionary(), cv2.aruco.DetectorParameters())
    _, default_ids, default_rejected = default.detectMarkers(small)
    assert sorted(ids.ravel().tolist()) == sorted(default_ids.ravel().tolist())
    # the specks were there to be picked: OpenCV's default takes them in as candidates
    default_perimeters = [cv2.arcLength(np.asarray(c, dtype=np.float32).reshape(-1, 1, 2), True)
                          for c in default_rejected]
    assert sum(p < 27.0 for p in default_perimeters) >= 100
    found = finder(small)
    full = CharucoFinder(BOARD, reduced_search=False)(small)
    assert not isinstance(found, str) and not isinstance(full, str)
    assert found[0].tolist() == full[0].tolist()


def test_detecting_a_charuco_board_does_not_load_numpy_ma():
    """numpy.ma costs ~15-20 ms to import, once, holding the GIL in a detection thread while the
    others wait; nothing a ChArUco detection does needs it (np.unique loads it)."""
    code = (
        "import sys, cv2, numpy as np\n"
        "from tests.vision.test_detect_charuco import BOARD, _view\n"
        "image, _ = _view(0.55, (-10.0, 8.0, 30.0), 1)\n"
        "assert 'numpy.ma' not in sys.modules, 'loaded before the detection'\n"
        "from handeye_cli.vision.detect import BoardDetector\n"
        "outcome = BoardDetector(BOARD).detect(image, 'view.png')\n"
        "assert outcome.detection is not None, outcome\n"
        "print('numpy.ma' in sys.modules)\n"
    )
    root = Path(__file__).resolve().parents[2]
    out = subprocess.run([sys.executable, "-c", code], cwd=root, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False"
