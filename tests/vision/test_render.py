"""Tests of handeye_cli.vision.render: geometry exactness, detection accuracy, validation.

Two kinds of accuracy checks:

* Renderer-only: an integer-aligned view reproduces the texture texel for texel, and
  edge positions measured by area (exact for any symmetric blur) match the projection
  to ~1e-3 px. These isolate the renderer from any detector.
* End to end: ChArUco corners detected by OpenCV match ``cv2.projectPoints`` of the
  true corners. ``cv2.cornerSubPix`` has a sub-pixel-phase dependent error of up to
  about +-0.05 px at blur 0.6 (measured on an exact area-integrated chessboard: a
  corner at phase 0.3 px is found 0.05 px towards the pixel edge); it is zero on
  average over phases, so the bias bound is checked over many corners at varied poses.
"""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from handeye_cli.core.camera import CameraIntrinsics
from handeye_cli.core.geometry import rotation_from_rpy, transform_difference
from handeye_cli.vision.render import RenderStyle, charuco_texture, distort_normalised, render_view, undistorted_ray_map

#: renders and detects many full-size views: part of the slow suite (pytest --full)
pytestmark = pytest.mark.slow

IMAGE_SIZE = (1280, 960)
K = np.array([[1000.0, 0.0, 640.3], [0.0, 1000.0, 479.6], [0.0, 0.0, 1.0]])
DIST_MILD = np.array([-0.05, 0.01, 0.0005, -0.0003, 0.0])
DIST_BARREL = np.array([-0.3, 0.1, 0.0, 0.0, 0.0])  # strong, still invertible everywhere
CLEAN = {"noise_sigma": 0.0, "lighting": False, "background": False}


@pytest.fixture(scope="module")
def board() -> cv2.aruco.CharucoBoard:
    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_5X5_100)
    return cv2.aruco.CharucoBoard((8, 6), 0.03, 0.022, dictionary)


@pytest.fixture(scope="module")
def board_texture(board):
    # 150 px per 30 mm square: 22 mm markers are exactly 110 px with 20 px margins.
    return charuco_texture(board, 150)


def _pose(extent, rpy_deg, distance, shift=(0.0, 0.0)):
    """target2cam with the board centre at (shift, distance) in the camera frame."""
    rot = rotation_from_rpy(np.radians(rpy_deg))
    centre = np.array([extent[0] / 2, extent[1] / 2, 0.0])
    out = np.eye(4)
    out[:3, :3] = rot
    out[:3, 3] = np.array([shift[0], shift[1], distance]) - rot @ centre
    return out


def _detection_errors(board, image, target2cam, dist):
    """(N, 2) detected minus projected ChArUco corners, or an empty array."""
    corners, ids, _, _ = cv2.aruco.CharucoDetector(board).detectBoard(image)
    if ids is None or len(ids) == 0:
        return np.zeros((0, 2)), None, None
    obj, img = board.matchImagePoints(corners, ids)
    rvec = cv2.Rodrigues(target2cam[:3, :3])[0]
    proj, _ = cv2.projectPoints(obj, rvec, target2cam[:3, 3], K, dist)
    return img.reshape(-1, 2) - proj.reshape(-1, 2), obj, img


# ------------------------------------------------------------ camera model


@pytest.mark.parametrize("n_coeffs", [4, 5, 8, 12, 14])
def test_distort_normalised_matches_project_points(n_coeffs):
    rng = np.random.default_rng(n_coeffs)
    dist = rng.normal(0.0, 0.05, n_coeffs)
    xy = rng.uniform(-0.8, 0.8, (500, 2))
    expected, _ = cv2.projectPoints(np.c_[xy, np.ones(500)], np.zeros(3), np.zeros(3), K, dist)
    got = distort_normalised(xy, dist) * [K[0, 0], K[1, 1]] + [K[0, 2], K[1, 2]]
    np.testing.assert_allclose(got, expected.reshape(-1, 2), atol=1e-9)


@pytest.mark.parametrize(
    "dist",
    [
        DIST_MILD,
        DIST_BARREL,
        np.array([0.1, -0.05, 0.001, 0.002, 0.01, 0.05, -0.02, 0.01, 0.001, -0.001, 0.002, 5e-4, 0.01, -0.02]),
    ],
    ids=["mild", "barrel", "full14"],
)
def test_ray_map_inverts_project_points(dist):
    size = (320, 240)
    k = np.array([[250.0, 0.0, 160.2], [0.0, 255.0, 119.7], [0.0, 0.0, 1.0]])
    x, y, valid = undistorted_ray_map(CameraIntrinsics(k, dist, size), supersample=2)
    assert x.shape == y.shape == valid.shape == (480, 640)
    assert valid.all()
    rows, cols = np.mgrid[0:480:3, 0:640:3]
    rays = np.c_[x[rows, cols].ravel(), y[rows, cols].ravel(), np.ones(rows.size)].astype(float)
    proj, _ = cv2.projectPoints(rays, np.zeros(3), np.zeros(3), k, dist)
    want = np.c_[(cols.ravel() + 0.5) / 2 - 0.5, (rows.ravel() + 0.5) / 2 - 0.5]
    # float32 storage of the rays (~1e-5 px) and, at this short focal length, the
    # interpolation between grid points every 4 px (~2e-4 px; it scales as 1/f^2)
    assert np.abs(proj.reshape(-1, 2) - want).max() < 5e-4


def test_ray_map_rejects_pixels_beyond_the_fold():
    # k1 = -0.3 alone: r_d = r (1 - 0.3 r^2) peaks at r_d = 0.7027; no ray exists beyond.
    dist = np.array([-0.3, 0.0, 0.0, 0.0])
    k = np.array([[200.0, 0.0, 160.0], [0.0, 200.0, 120.0], [0.0, 0.0, 1.0]])
    x, y, valid = undistorted_ray_map(CameraIntrinsics(k, dist, (320, 240)))
    cols, rows = np.meshgrid(np.arange(320), np.arange(240))
    r_d = np.hypot((cols - 160.0) / 200.0, (rows - 120.0) / 200.0)
    r_fold = (1 / np.sqrt(0.9)) * (1 - 0.3 / 0.9)
    assert not valid[r_d > r_fold].any()
    assert valid[r_d < 0.9 * r_fold].all()
    proj, _ = cv2.projectPoints(
        np.c_[x[valid], y[valid], np.ones(valid.sum())].astype(float), np.zeros(3), np.zeros(3), k, dist
    )
    assert np.abs(proj.reshape(-1, 2) - np.c_[cols[valid], rows[valid]]).max() < 2e-3
    # those pixels receive no light (pixels straddling the fold are partly lit)
    beyond = r_d > r_fold + 0.75 / 200.0
    image = render_view(np.full((4, 4), 255, np.uint8), (1.0, 1.0), np.eye(4), CameraIntrinsics(k, dist, (320, 240)),
                        np.random.default_rng(0), RenderStyle(blur_sigma_px=0.0, **CLEAN))
    assert (image[beyond] == 0).all() and beyond.sum() > 10000
    assert (image[r_d < 0.9 * r_fold] > 0).all()


# ------------------------------------------------------- renderer geometry


def test_charuco_texture_layout_matches_board_object_points(board):
    texture, extent = charuco_texture(board, 20)
    assert texture.shape == (6 * 20, 8 * 20) and texture.dtype == np.uint8
    assert extent == pytest.approx((0.24, 0.18))
    assert texture[:20, :20].max() == 0  # square (0, 0) is black
    # Around every chessboard corner the 4 texels alternate black/white.
    for x_m, y_m, _ in board.getChessboardCorners():
        u, v = round(x_m / extent[0] * 160), round(y_m / extent[1] * 120)
        tl, tr = texture[v - 1, u - 1], texture[v - 1, u]
        bl, br = texture[v, u - 1], texture[v, u]
        assert tl == br and tr == bl and tl != tr


def test_integer_aligned_view_reproduces_texture():
    # Texel (u, v) of size 1 mm centred on X = x0 + (u + 1/2) mm must land on pixel
    # (u + 100, v + 50) when fx * 1 mm / Z = 1 px: checks every half-pixel convention.
    rng = np.random.default_rng(0)
    texture = rng.integers(0, 256, (40, 60), dtype=np.uint8)
    origin = (-0.013, 0.004)
    f, z = 500.0, 0.5
    k = np.array([[f, 0.0, 300.25], [0.0, f, 200.75], [0.0, 0.0, 1.0]])
    target2cam = np.eye(4)
    target2cam[:3, 3] = [
        (100 - 300.25) * z / f - origin[0] - 0.0005,
        (50 - 200.75) * z / f - origin[1] - 0.0005,
        z,
    ]
    image = render_view(texture, (0.060, 0.040), target2cam, CameraIntrinsics(k, np.zeros(0), (400, 300)), rng,
                        RenderStyle(texture_origin_m=origin, supersample=1, blur_sigma_px=0.0, **CLEAN))
    patch = image[50:90, 100:160].astype(int)
    assert np.abs(patch - texture.astype(int)).max() <= 1
    assert (image[50:90, 99] == 128).all() and (image[50:90, 160] == 128).all()


def _chessboard(squares_x, squares_y, texels_x, texels_y):
    cols = (np.arange(squares_x * texels_x) // texels_x)[None, :]
    rows = (np.arange(squares_y * texels_y) // texels_y)[:, None]
    return (((cols + rows) % 2) * 255).astype(np.uint8)


# (roll, pitch, yaw) deg, distance m, texels per square (x, y): square sizes 14-45 px,
# texture magnified to minified by 5x, anisotropic texels, oblique views
EDGE_VIEWS = [
    ((0, 0, 0), 0.45, (150, 90)),
    ((0, 0, 0), 0.9, (30, 17)),
    ((0, 0, 0), 0.6, (7, 11)),
    ((0, 0, 0), 1.4, (60, 60)),
    ((0, 35, 0), 0.6, (150, 90)),
    ((30, 0, 0), 0.7, (150, 90)),
    ((20, -25, 0), 0.5, (30, 17)),
    ((-40, 10, 0), 0.8, (60, 60)),
]


def _edge_errors(image, k, target2cam, origin, sq):
    """Edge positions found by area along image rows/columns minus their projection.

    Across a straight edge between uniform black (0) and white (1) the profile along
    any line is antisymmetric about the crossing for any symmetric blur, so
    ``sum(profile)`` over a window locates the crossing without a model of the blur.
    """

    def to_px(x_m, y_m):
        p = target2cam[:3, :3] @ [x_m, y_m, 0.0] + target2cam[:3, 3]
        return k[0, 0] * p[0] / p[2] + k[0, 2], k[1, 1] * p[1] / p[2] + k[1, 2]

    m = 4  # window half-width, px: blur 0.6 + pixel box + texel ramp fit well inside
    errors = []
    for i in range(1, 8):  # edges x = i squares, crossed by the row through mid-square
        for j in range(6):
            xa, ya = to_px(origin[0] + i * sq, origin[1] + j * sq)
            xb, yb = to_px(origin[0] + i * sq, origin[1] + (j + 1) * sq)
            r = round((ya + yb) / 2)
            x_e = xa + (r - ya) * (xb - xa) / (yb - ya)
            c = round(x_e)
            total = image[r, c - m : c + m + 1].sum()
            white_right = (i + j) % 2 == 1
            errors.append((c + m + 0.5 - total if white_right else c - m - 0.5 + total) - x_e)
    for j in range(1, 6):  # edges y = j squares, crossed by columns
        for i in range(8):
            xa, ya = to_px(origin[0] + i * sq, origin[1] + j * sq)
            xb, yb = to_px(origin[0] + (i + 1) * sq, origin[1] + j * sq)
            c = round((xa + xb) / 2)
            y_e = ya + (c - xa) * (yb - ya) / (xb - xa)
            r = round(y_e)
            total = image[r - m : r + m + 1, c].sum()
            white_below = (i + j) % 2 == 1
            errors.append((r + m + 0.5 - total if white_below else r - m - 0.5 + total) - y_e)
    return np.array(errors)


@pytest.mark.parametrize("supersample", [1, 2, 3])
def test_edge_positions_match_projection(supersample):
    """Renderer-only geometry check, independent of any detector (no lens distortion,
    so target lines stay straight). Also covers fx != fy and the texture origin."""
    rng = np.random.default_rng(10 + supersample)
    sq = 0.02
    origin = (-0.08, -0.06)
    errors = []
    for rpy, distance, (texels_x, texels_y) in EDGE_VIEWS:
        texture = _chessboard(8, 6, texels_x, texels_y)
        k = np.array([[1000.0, 0.0, 320.0 + rng.uniform()], [0.0, 1030.0, 240.0 + rng.uniform()], [0, 0, 1.0]])
        target2cam = np.eye(4)
        target2cam[:3, :3] = rotation_from_rpy(np.radians(rpy))
        target2cam[:3, 3] = [rng.uniform(-0.01, 0.01), rng.uniform(-0.01, 0.01), distance]
        image = render_view(texture, (8 * sq, 6 * sq), target2cam, CameraIntrinsics(k, np.zeros(0), (640, 480)), rng,
                            RenderStyle(texture_origin_m=origin, supersample=supersample, **CLEAN))
        errors.append(_edge_errors(image.astype(float) / 255.0, k, target2cam, origin, sq))
    errors = np.concatenate(errors)
    print(f"edges s={supersample}: n={len(errors)} mean={errors.mean():+.4f} max={np.abs(errors).max():.4f} px")
    # Measured: |mean| <= 0.0002 px; max 0.038 (s=1), 0.013 (s=2), 0.009 (s=3), from
    # uint8 rounding, sampling of the blurred ramp and, in oblique views, the change
    # of scale across the window. A half-texel or half-sample slip would be >= 0.1 px.
    assert abs(errors.mean()) < 0.003, errors.mean()
    assert np.abs(errors).max() < 0.06 / supersample**0.5, np.abs(errors).max()


def test_texel_aspect_does_not_change_the_image(board, board_texture):
    texture, extent = board_texture
    stretched = np.repeat(texture, 2, axis=1)  # twice the texels per metre along x
    target2cam = _pose(extent, (20, -25, 10), 0.7)
    a = render_view(texture, extent, target2cam, CameraIntrinsics(K, DIST_MILD, IMAGE_SIZE), np.random.default_rng(3))
    b = render_view(stretched, extent, target2cam, CameraIntrinsics(K, DIST_MILD, IMAGE_SIZE), np.random.default_rng(3))
    # Same scene; only the texture filtering differs (isotropic pyramid levels are
    # chosen by the finer axis, so the stretched texture is a little blurrier in y).
    diff = np.abs(a.astype(int) - b.astype(int))
    assert diff.mean() < 0.5, diff.mean()
    errors, _, _ = _detection_errors(board, b, target2cam, DIST_MILD)
    assert len(errors) >= 30
    assert np.sqrt((errors**2).sum(axis=1).mean()) < 0.2


def test_margin_is_white_paper():
    texture = np.zeros((30, 40), np.uint8)
    k = np.array([[500.0, 0.0, 200.0], [0.0, 500.0, 150.0], [0.0, 0.0, 1.0]])
    target2cam = np.eye(4)
    target2cam[:3, 3] = [-0.0205, -0.0155, 0.5]  # 1 px per mm, texture edges at x.5 px
    kwargs = dict(supersample=2, blur_sigma_px=0.0, **CLEAN)
    with_margin = render_view(texture, (0.04, 0.03), target2cam, CameraIntrinsics(k, np.zeros(0), (400, 300)),
                              np.random.default_rng(0), RenderStyle(margin_m=0.005, **kwargs))
    without = render_view(texture, (0.04, 0.03), target2cam, CameraIntrinsics(k, np.zeros(0), (400, 300)),
                          np.random.default_rng(0), RenderStyle(**kwargs))
    # texture spans columns 180..219, rows 135..164; the margin 5 px around it
    assert (with_margin[140:160, 200] == 0).all() and (without[140:160, 200] == 0).all()
    # (the pixel next to the texture blends paper and the last texel: bilinear texture)
    assert (with_margin[131:134, 190:210] == 255).all() and (with_margin[150, 221:225] == 255).all()
    assert (without[131:134, 190:210] == 128).all() and (without[150, 220:225] == 128).all()
    assert (with_margin[128, 190:210] == 128).all()  # beyond the margin


# ------------------------------------------------------- ChArUco detection


def _check_charuco_accuracy(board, board_texture, dist, views):
    texture, extent = board_texture
    rng = np.random.default_rng(42)
    errors, subpix = [], []
    for rpy, distance, shift in views:
        # random sub-pixel offsets so cornerSubPix's phase error averages out
        shift = np.add(shift, rng.uniform(-0.003, 0.003, 2))
        target2cam = _pose(extent, rpy, distance, shift)
        image = render_view(texture, extent, target2cam, CameraIntrinsics(K, dist, IMAGE_SIZE), rng,
                            RenderStyle(noise_sigma=2.0, blur_sigma_px=0.6))
        e, _, _ = _detection_errors(board, image, target2cam, dist)
        assert len(e) >= 15, f"only {len(e)} corners detected at {rpy}, {distance} m"
        errors.append(e)
        # cornerSubPix started at the truth, with a window clear of the markers: a
        # check of the image itself, free of the detector's window choices
        truth, _ = cv2.projectPoints(
            board.getChessboardCorners(), cv2.Rodrigues(target2cam[:3, :3])[0], target2cam[:3, 3], K, dist
        )
        refined = cv2.cornerSubPix(
            image, truth.astype(np.float32), (3, 3), (-1, -1),
            (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_COUNT, 100, 1e-4),
        )
        subpix.append(refined.reshape(-1, 2) - truth.reshape(-1, 2))
    errors = np.concatenate(errors)
    subpix = np.concatenate(subpix)
    bias = np.linalg.norm(errors.mean(axis=0))
    rms = np.sqrt((errors**2).sum(axis=1).mean())
    subpix_bias = np.linalg.norm(subpix.mean(axis=0))
    subpix_rms = np.sqrt((subpix**2).sum(axis=1).mean())
    print(f"detector: n={len(errors)} bias={bias:.4f} rms={rms:.4f}; "
          f"subpix from truth: n={len(subpix)} bias={subpix_bias:.4f} rms={subpix_rms:.4f}")
    return bias, rms, len(errors), subpix_bias, subpix_rms


# (roll, pitch, yaw) deg, distance m (30 mm squares: 20-60 px at f = 1000), centre shift m
VIEWS = [
    ((0, 0, 0), 0.5, (0.0, 0.0)),
    ((30, 0, 10), 0.8, (0.05, 0.02)),
    ((0, 45, 0), 0.7, (-0.05, 0.0)),
    ((-40, 20, -5), 1.0, (0.1, 0.1)),
    ((10, -35, 30), 1.3, (-0.2, -0.15)),
    ((25, 25, 90), 0.6, (0.0, -0.05)),
    ((-20, -40, 170), 0.9, (0.15, -0.1)),
    ((45, 0, -60), 1.1, (-0.1, 0.12)),
]


def test_charuco_corners_unbiased_mild_lens(board, board_texture):
    bias, rms, n, subpix_bias, subpix_rms = _check_charuco_accuracy(board, board_texture, DIST_MILD, VIEWS)
    # measured: detector bias 0.007 px, RMS 0.061 px (278 corners); cornerSubPix from
    # the truth bias 0.009 px, RMS 0.056 px
    assert n >= 200
    assert bias < 0.05, bias
    assert rms < 0.2, rms
    assert subpix_bias < 0.02, subpix_bias
    assert subpix_rms < 0.1, subpix_rms


def test_charuco_corners_unbiased_strong_barrel(board, board_texture):
    views = [(rpy, d, (1.6 * sx, 1.6 * sy)) for rpy, d, (sx, sy) in VIEWS[1:]]  # off-centre
    bias, rms, n, subpix_bias, subpix_rms = _check_charuco_accuracy(board, board_texture, DIST_BARREL, views)
    # measured: detector bias 0.004 px, RMS 0.060 px (243 corners); from the truth
    # bias 0.003 px, RMS 0.054 px
    assert n >= 170
    assert bias < 0.05, bias
    assert rms < 0.2, rms
    assert subpix_bias < 0.02, subpix_bias
    assert subpix_rms < 0.1, subpix_rms


@pytest.mark.parametrize("dist", [DIST_MILD, DIST_BARREL], ids=["mild", "barrel"])
def test_solve_pnp_recovers_pose(board, board_texture, dist):
    texture, extent = board_texture
    rng = np.random.default_rng(7)
    for rpy, distance in [((20, -30, 5), 0.6), ((0, 45, 0), 0.8), ((-35, 10, 60), 1.2)]:
        target2cam = _pose(extent, rpy, distance, (0.05, -0.03))
        image = render_view(texture, extent, target2cam, CameraIntrinsics(K, dist, IMAGE_SIZE), rng)
        errors, obj, img = _detection_errors(board, image, target2cam, dist)
        assert len(errors) >= 25
        ok, rvec, tvec = cv2.solvePnP(obj, img, K, dist, flags=cv2.SOLVEPNP_ITERATIVE)
        assert ok
        estimate = np.eye(4)
        estimate[:3, :3] = cv2.Rodrigues(rvec)[0]
        estimate[:3, 3] = tvec.ravel()
        dt, dr = transform_difference(target2cam, estimate)
        print(f"solvePnP {rpy} {distance} m: {dt * 1e3:.3f} mm, {np.degrees(dr):.4f} deg")
        # Corner errors of 0.06-0.12 px RMS, partly fixed by the pose (cornerSubPix's
        # phase error), gave at most 0.08 % of the distance and 0.12 deg over 8 seeds;
        # the bounds are ~2.5x that.
        assert dt < 2e-3 * distance, dt
        assert np.degrees(dr) < 0.3, np.degrees(dr)


def test_board_behind_camera_or_seen_from_back_is_not_rendered(board, board_texture):
    texture, extent = board_texture
    seen = _pose(extent, (0, 0, 0), 0.6)
    back = _pose(extent, (0, 180, 0), 0.6)  # printed face points away from the camera
    behind = _pose(extent, (0, 0, 0), -0.6)  # behind, printed face away from the camera
    behind_facing = _pose(extent, (0, 180, 0), -0.6)  # behind, face towards the camera
    absent = _pose(extent, (0, 0, 0), 0.6, (50.0, 0.0))  # far outside the view
    images = {
        name: render_view(texture, extent, pose, CameraIntrinsics(K, DIST_MILD, IMAGE_SIZE), np.random.default_rng(9))
        for name, pose in [
            ("seen", seen), ("back", back), ("behind", behind), ("behind_facing", behind_facing),
            ("absent", absent),
        ]
    }
    assert len(_detection_errors(board, images["seen"], seen, DIST_MILD)[0]) == 35
    for name in ("back", "behind", "behind_facing"):
        _corners, ids, _markers, marker_ids = cv2.aruco.CharucoDetector(board).detectBoard(images[name])
        assert ids is None or len(ids) == 0, name
        assert marker_ids is None or len(marker_ids) == 0, name
        # same rng seed: nothing but the background was drawn
        np.testing.assert_array_equal(images[name], images["absent"])


def test_plane_reaching_behind_the_camera_shows_only_its_front_part():
    # A 20 m floor 0.3 m below the camera, from 10 m behind it to 10 m ahead, camera
    # rolled 30 deg so the horizon crosses the image diagonally. Rays above the
    # horizon meet the plane behind the camera (on the texture): they must not see it.
    floor2cam = np.eye(4)
    floor2cam[:3, :3] = [[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]]  # z down
    floor2cam[:3, 3] = [-10.0, 0.3, 10.0]
    roll = np.eye(4)
    roll[:3, :3] = rotation_from_rpy([0.0, 0.0, np.radians(30.0)])
    target2cam = roll @ floor2cam
    texture = _chessboard(40, 40, 4, 4)
    k = np.array([[300.0, 0.0, 160.0], [0.0, 300.0, 120.0], [0.0, 0.0, 1.0]])
    camera = CameraIntrinsics(k, DIST_MILD, (320, 240))
    image = render_view(texture, (20.0, 20.0), target2cam, camera, np.random.default_rng(4),
                        RenderStyle(blur_sigma_px=0.0))
    flipped = target2cam @ np.diag([1.0, -1.0, -1.0, 1.0])  # printed face up: not drawn
    empty = render_view(texture, (20.0, 20.0), flipped, camera, np.random.default_rng(4),
                        RenderStyle(blur_sigma_px=0.0))
    x, y, _valid = undistorted_ray_map(camera)
    hinv = np.linalg.inv(target2cam[:3][:, [0, 1, 3]])
    w = hinv[2, 0] * x + hinv[2, 1] * y + hinv[2, 2]  # > 0: the ray meets the plane ahead
    changed = image != empty
    # |w| > 0.05: more than ~1.5 px from the horizon (w changes by ~0.03 per pixel)
    assert changed[w > 0.05].mean() > 0.5  # the floor is drawn ahead of the camera
    assert not changed[w < -0.05].any()  # and nowhere else
    assert (w < -0.05).mean() > 0.3


# ------------------------------------------------------------ output, inputs


def test_output_shape_dtype_and_determinism(board_texture):
    texture, extent = board_texture
    target2cam = _pose(extent, (10, 20, 0), 0.7)
    size = (641, 479)
    k = np.array([[600.0, 0.0, 320.0], [0.0, 600.0, 239.0], [0.0, 0.0, 1.0]])
    a = render_view(texture, extent, target2cam, CameraIntrinsics(k, DIST_MILD, size), np.random.default_rng(1))
    b = render_view(texture, extent, target2cam, CameraIntrinsics(k, DIST_MILD, size), np.random.default_rng(1))
    c = render_view(texture, extent, target2cam, CameraIntrinsics(k, DIST_MILD, size), np.random.default_rng(2))
    assert a.shape == (479, 641) and a.dtype == np.uint8
    np.testing.assert_array_equal(a, b)
    assert np.abs(a.astype(int) - c.astype(int)).mean() > 1.0
    plain = render_view(texture, extent, target2cam, CameraIntrinsics(k, DIST_MILD, size), np.random.default_rng(1),
                        RenderStyle(noise_sigma=0.0, lighting=False, background=False, blur_sigma_px=0.0))
    assert plain[0, 0] == 128 and plain.min() == 0 and plain.max() == 255


def test_concurrent_renders_match_sequential(board_texture):
    # handeye simulate renders in threads; the per-camera ray cache is built once.
    from concurrent.futures import ThreadPoolExecutor

    texture, extent = board_texture
    k = np.array([[610.0, 0.0, 321.0], [0.0, 611.0, 239.0], [0.0, 0.0, 1.0]])  # used nowhere else
    poses = [_pose(extent, (10 * i, -5 * i, 20 * i), 0.6 + 0.1 * i) for i in range(4)]

    def render(i):
        return render_view(texture, extent, poses[i], CameraIntrinsics(k, DIST_BARREL, (640, 480)),
                           np.random.default_rng(i))

    with ThreadPoolExecutor(4) as pool:
        threaded = list(pool.map(render, range(4)))
    for i, image in enumerate(threaded):
        np.testing.assert_array_equal(image, render(i))


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"texture": np.zeros((10, 10, 3), np.uint8)}, r"Expected texture with shape \(H, W\).*got shape \(10, 10, 3"),
        ({"texture": np.zeros((10, 10), np.float32)}, r"dtype uint8, got .*float32"),
        ({"texture_extent_m": (0.1, 0.1, 0.1)}, r"Expected texture_extent_m with shape \(2,\), got \(3,\)"),
        ({"texture_extent_m": (0.1, -0.1)}, r"texture_extent_m must be positive"),
        ({"target2cam": np.eye(4)[:3]}, r"Expected target2cam with shape \(4, 4\), got \(3, 4\)"),
        ({"camera_matrix": np.eye(3)[:2]}, r"Expected camera_matrix with shape \(3, 3\), got \(2, 3\)"),
        ({"camera_matrix": np.array([[500.0, 1.0, 50], [0, 500, 50], [0, 0, 1]])}, r"skew"),
        ({"dist_coeffs": np.zeros(6)}, r"Expected distortion_coefficients of length 4, 5, 8, 12 or 14, got 6"),
        ({"dist_coeffs": np.zeros((2, 5))}, r"Expected distortion_coefficients of length .*got 10"),
        ({"image_size": (100, 100, 3)}, r"image_size must be two positive integers .*got \(100, 100, 3\)"),
        ({"image_size": (100, 0)}, r"image_size must be two positive integers"),
        ({"texture_origin_m": (0.0,)}, r"Expected texture_origin_m with shape \(2,\), got \(1,\)"),
        ({"supersample": 0}, r"supersample must be an integer >= 1, got 0"),
        ({"noise_sigma": -1.0}, r"noise_sigma must be finite and >= 0, got -1.0"),
    ],
)
def test_invalid_inputs_raise_value_error(change, message):
    kwargs = {
        "texture": np.zeros((10, 10), np.uint8),
        "texture_extent_m": (0.1, 0.1),
        "target2cam": np.eye(4),
        "camera_matrix": np.array([[500.0, 0.0, 50.0], [0.0, 500.0, 50.0], [0.0, 0.0, 1.0]]),
        "dist_coeffs": np.zeros(5),
        "image_size": (100, 100),
        "rng": np.random.default_rng(0),
    }
    kwargs.update(change)
    style = {name: kwargs.pop(name) for name in ("texture_origin_m", "supersample", "noise_sigma") if name in kwargs}
    with pytest.raises(ValueError, match=message):
        camera = CameraIntrinsics(kwargs.pop("camera_matrix"), kwargs.pop("dist_coeffs"), kwargs.pop("image_size"))
        render_view(**kwargs, camera=camera, style=RenderStyle(**style))


def test_rng_must_be_a_generator():
    with pytest.raises(TypeError, match="numpy.random.Generator"):
        render_view(np.zeros((4, 4), np.uint8), (0.1, 0.1), np.eye(4), CameraIntrinsics(np.eye(3), np.zeros(0), (8, 8)),
                    0)
