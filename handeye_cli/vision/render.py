"""Photo-like rendering of a planar calibration target seen by a distorted pinhole camera.

This is the ground-truth engine of ``handeye simulate`` and of most tests, so its
geometry is exact: a point of the target lands in the image exactly where
``cv2.projectPoints`` puts it.

Conventions
-----------
* Target frame: x to the right along texture columns, y down along texture rows,
  z into the target (right-handed); the printed face is the plane z = 0 and is seen
  from the side z < 0. This is the layout of ``cv2.aruco.CharucoBoard`` object
  points (``board.getChessboardCorners()``) and of ``board.generateImage`` with
  ``marginSize=0`` when the image has the board's aspect ratio (see
  :func:`charuco_texture`).
* Texture pixel ``(u, v)`` (column, row) covers the target rectangle
  ``x0 + [u, u + 1] * width_m / W``, ``y0 + [v, v + 1] * height_m / H`` where
  ``(x0, y0)`` is ``texture_origin_m``, the target-frame position of the texture's
  top-left *corner*.
* Image pixel ``(c, r)`` has its centre at image coordinate ``(c, r)`` (OpenCV). The
  grey level of a pixel is the mean radiance over its square ``[c - 1/2, c + 1/2] x
  [r - 1/2, r + 1/2]``, estimated with ``supersample**2`` samples.
* The camera is ``cv2.projectPoints`` with ``camera_matrix`` (no skew) and OpenCV
  distortion coefficients ``(k1, k2, p1, p2[, k3[, k4, k5, k6[, s1, s2, s3, s4[, tx,
  ty]]]])``.

Method
------
The undistorted normalised ray of every supersampled image position is computed once
per camera and cached: Newton's method on the exact OpenCV distortion model
(:func:`handeye_cli.core.projection.distort_with_jacobian`, the one implementation of
the lens model, shared with the refinement) on a grid every 4 pixels, Catmull-Rom
interpolation in between (checked against the forward model; error ~1e-5 px), Newton
again wherever that check fails. Each ray is intersected with the target plane through
the homography ``[r1 r2 t]``. The texture is read from an area-averaged pyramid (two
levels per octave, each aligned with level 0), blending the two levels about half an
octave coarser than the sample's footprint, each read as the box average of its texels
over the footprint (a footprint of one texel or less reads level 0 alone, so magnified
texels stay sharp squares). Samples are box-averaged to image pixels, composited over
a background, lit, blurred with a Gaussian point spread and given sensor noise. Every
filter is symmetric, so a point-symmetric feature such as a chessboard corner keeps
its location; edges found by area land on their projection with no bias (mean < 0.001
px, single edges within ~0.01-0.04 px, see tests/vision/test_render.py).

The ray map of a camera (~45 MB at 1280 x 960, supersample 2) and the pyramid of a
texture are cached, so the first view of a camera costs ~0.5 s more than the next
(~0.1-0.2 s each for 1280 x 960 on one core). Rendering from several threads is safe.

Rays of a lens model that is not invertible (radial distortion folding back at large
radii, e.g. ``k1 = -0.3`` alone beyond distorted radius 0.703) do not exist: those
pixels receive no light and stay black. Where the model has two rays for a pixel, the
one on the branch connected to the optical axis is used.
"""

from __future__ import annotations

import hashlib
import math
import threading
from collections import OrderedDict
from collections.abc import Callable
from functools import partial
from typing import Any, NamedTuple, TypeVar

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from handeye_cli.core.camera import DISTORTION_LENGTHS, CameraIntrinsics, distortion_lengths_text
from handeye_cli.core.geometry import check_transform
from handeye_cli.core.projection import distort, distort_with_jacobian, full_distortion, radial_factor
from handeye_cli.core.records import record

__all__ = ["charuco_texture", "distort_normalised", "render_view", "undistorted_ray_map"]

F32 = NDArray[np.float32]
F64 = NDArray[np.float64]
FArray = NDArray[np.floating[Any]]  # float32 or float64
_V = TypeVar("_V")

_COARSE_STEP_PX = 4  # image pixels between samples of the coarse ray grid
_COARSE_PAD = 2  # coarse samples beyond each image border (cubic interpolation support)
_CAMERA_CACHE: OrderedDict[tuple[Any, ...], _CameraRays] = OrderedDict()
_CAMERA_CACHE_SIZE = 3  # ~45 MB each at 1280 x 960, supersample 2
_CAMERA_LOCK = threading.Lock()
_PYRAMID_LOCK = threading.Lock()
_PYRAMID_CACHE: OrderedDict[tuple[Any, ...], list[F32]] = OrderedDict()
_PYRAMID_CACHE_SIZE = 8
# Texture pyramid: two levels per octave, and the level chosen half an octave above
# the footprint, so a sample's footprint is at most ~one texel of the level it reads
# and the box sampling of _box_coordinate preserves areas (edge positions to ~0.006 px
# measured, against ~0.03-0.07 px with plain power-of-two trilinear mip-mapping).
_LEVELS_PER_OCTAVE = 2
_LOD_BIAS = 0.5


# ------------------------------------------------------------------ validation


def _check_camera(camera: CameraIntrinsics) -> tuple[F64, F64, tuple[int, int]]:
    """The camera matrix, the distortion padded to 14 and the image size of a camera to render with.

    :class:`~handeye_cli.core.camera.CameraIntrinsics` has checked the shapes, finiteness
    and focal lengths; rendering also needs the image size and no skew.
    """
    if not isinstance(camera, CameraIntrinsics):
        raise TypeError(f"camera must be a CameraIntrinsics, got {type(camera).__name__}")
    k = camera.camera_matrix
    if not np.array_equal(k[1:, :], [[0.0, k[1, 1], k[1, 2]], [0.0, 0.0, 1.0]]) or k[0, 1] != 0.0:
        raise ValueError(f"camera_matrix must be [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] (no skew), got {k.tolist()}")
    size = np.asarray(camera.image_size if camera.image_size is not None else ())
    if size.shape != (2,) or not np.issubdtype(size.dtype, np.integer) or np.any(size < 1):
        raise ValueError(f"the camera's image_size must be two positive integers (width, height), got "
                         f"{camera.image_size!r}")
    return k, full_distortion(camera.dist_coeffs), (int(size[0]), int(size[1]))


def _check_dist_coeffs(dist_coeffs: ArrayLike | None) -> F64:
    """Return the distortion coefficients padded with zeros to length 14."""
    d = np.zeros(0) if dist_coeffs is None else np.asarray(dist_coeffs, dtype=float)
    if d.ndim > 2 or (d.ndim == 2 and 1 not in d.shape):
        raise ValueError(f"Expected dist_coeffs with shape (n,), (1, n) or (n, 1), got {d.shape}")
    d = d.ravel()
    if d.size not in DISTORTION_LENGTHS:
        raise ValueError(f"Expected dist_coeffs with {distortion_lengths_text()} elements, got {d.size}")
    if not np.all(np.isfinite(d)):
        raise ValueError("dist_coeffs contains NaN or infinite values")
    return full_distortion(d)


def _check_pair(value: Any, name: str, positive: bool) -> tuple[float, float]:
    arr = np.asarray(value, dtype=float)
    if arr.shape != (2,):
        raise ValueError(f"Expected {name} with shape (2,), got {arr.shape}")
    if not np.all(np.isfinite(arr)) or (positive and np.any(arr <= 0)):
        kind = "positive finite" if positive else "finite"
        raise ValueError(f"{name} must be {kind}, got {arr.tolist()}")
    return float(arr[0]), float(arr[1])


def _check_count(value: Any, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
    return int(value)


def _check_nonnegative(value: Any, name: str) -> float:
    v = float(value)
    if not math.isfinite(v) or v < 0:
        raise ValueError(f"{name} must be finite and >= 0, got {value!r}")
    return v


# ------------------------------------------------------------ distortion model


def distort_normalised(xy_undistorted: ArrayLike, dist_coeffs: ArrayLike | None) -> F64:
    """Apply OpenCV's lens distortion to undistorted normalised image coordinates.

    Parameters
    ----------
    xy_undistorted : array-like, shape (N, 2)
        ``(X / Z, Y / Z)`` of points in the camera frame.
    dist_coeffs : array-like, length 0, 4, 5, 8, 12 or 14 (``DISTORTION_LENGTHS``), or None
        OpenCV distortion coefficients.

    Returns
    -------
    xy_distorted : ndarray, shape (N, 2)
        Distorted normalised coordinates; pixel = ``(fx * x + cx, fy * y + cy)``, the
        same as ``cv2.projectPoints``.
    """
    pts = np.asarray(xy_undistorted, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise ValueError(f"Expected xy_undistorted with shape (N, 2), got {pts.shape}")
    d = _check_dist_coeffs(dist_coeffs)
    xd, yd = distort(pts[:, 0], pts[:, 1], d)
    return np.stack([xd, yd], axis=1)


def _newton_undistort(x: FArray, y: FArray, xd: FArray, yd: FArray, d: F64, iterations: int,
                      final_jacobian: bool = True) -> tuple[FArray, ...]:
    """Newton iterations solving ``distort(x, y) = (xd, yd)`` (normalised coordinates).

    Returns x, y, the residual norm ``|distort(x, y) - (xd, yd)|`` and, if
    ``final_jacobian``, the Jacobian (j00, j01, j10, j11) of the distortion at (x, y).
    """
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        for _ in range(iterations):
            fx_, fy_, j00, j01, j10, j11 = distort_with_jacobian(x, y, d)
            ex = fx_ - xd
            ey = fy_ - yd
            det = j00 * j11 - j01 * j10
            x = x - (j11 * ex - j01 * ey) / det
            y = y - (j00 * ey - j10 * ex) / det
        if not final_jacobian:
            fx_, fy_ = distort(x, y, d)
            return x, y, np.hypot(fx_ - xd, fy_ - yd)
        fx_, fy_, j00, j01, j10, j11 = distort_with_jacobian(x, y, d)
        residual = np.hypot(fx_ - xd, fy_ - yd)
    return x, y, residual, j00, j01, j10, j11


def _radial_monotonic(x: FArray, y: FArray, d: F64, samples: int = 32) -> NDArray[np.bool_]:
    """True where the radially distorted radius ``r * radial(r^2)`` increases from 0 to the point's radius.

    Rejects solutions on an outer branch of a radial model that folds back.
    """
    r = np.hypot(x, y)
    t = np.linspace(0.0, 1.0, samples + 1)[:, None]
    rr = t * r[None, :]
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        g = rr * radial_factor(rr * rr, d)
        ok = np.all(np.diff(g, axis=0) > 0.0, axis=0) | (r == 0.0)
    return ok & np.isfinite(r)


class _CameraRays:
    """Undistorted normalised rays of every supersampled pixel of one camera (cached)."""

    def __init__(self, k: F64, d: F64, image_size: tuple[int, int], supersample: int) -> None:
        width, height = image_size
        s = supersample
        g = _COARSE_STEP_PX * s  # coarse step in fine pixels
        pad = _COARSE_PAD
        self.step = g
        self.fine_shape = (height * s, width * s)
        self.supersample = s
        self.fx, self.fy, self.cx, self.cy = k[0, 0], k[1, 1], k[0, 2], k[1, 2]
        distorted = bool(np.any(d != 0.0))

        # Coarse grid: array index k <-> fine index f = (k - pad + 0.5) * g - 0.5.
        n_rows = -(-self.fine_shape[0] // g) + 2 * pad + 1
        n_cols = -(-self.fine_shape[1] // g) + 2 * pad + 1
        fine_r = (np.arange(n_rows) - pad + 0.5) * g - 0.5
        fine_c = (np.arange(n_cols) - pad + 0.5) * g - 0.5
        xd_c = ((fine_c + 0.5) / s - 0.5 - self.cx) / self.fx
        yd_c = ((fine_r + 0.5) / s - 0.5 - self.cy) / self.fy
        xd_grid, yd_grid = np.meshgrid(xd_c, yd_c)
        if distorted:
            x0, y0 = self._initial_guess(k, d, xd_grid, yd_grid)
            x, y, res, j00, j01, j10, j11 = _newton_undistort(x0, y0, xd_grid.ravel(), yd_grid.ravel(), d,
                                                              iterations=12)
            det = j00 * j11 - j01 * j10
            valid = np.isfinite(x) & np.isfinite(y) & (res < 1e-11) & (det > 0) & _radial_monotonic(x, y, d)
            x = np.where(valid, x, xd_grid.ravel())
            y = np.where(valid, y, yd_grid.ravel())
            det = np.where(valid, det, 1.0)
            # inverse Jacobian (undistortion), d(x, y) / d(xd, yd)
            i00 = np.where(valid, j11 / det, 1.0)
            i01 = np.where(valid, -j01 / det, 0.0)
            i10 = np.where(valid, -j10 / det, 0.0)
            i11 = np.where(valid, j00 / det, 1.0)
            shape = xd_grid.shape
            x, y, valid = x.reshape(shape), y.reshape(shape), valid.reshape(shape)
            i00, i01, i10, i11 = (a.reshape(shape) for a in (i00, i01, i10, i11))
        else:
            x, y = xd_grid, yd_grid
            valid = np.ones(xd_grid.shape, dtype=bool)
            i00 = i11 = np.ones(xd_grid.shape)
            i01 = i10 = np.zeros(xd_grid.shape)
        self.coarse_x, self.coarse_y, self.coarse_valid = x, y, valid
        # d(x, y) / d(fine pixel column, fine pixel row)
        sx, sy = 1.0 / (self.fx * s), 1.0 / (self.fy * s)
        self.coarse_jac = (i00 * sx, i01 * sy, i10 * sx, i11 * sy)
        # fine pixels per unit of undistorted normalised coordinate (isotropic mean)
        self.coarse_scale = (1.0 / np.sqrt(np.abs(i00 * i11 - i01 * i10) * sx * sy)).astype(np.float32)

        # Fine grid: Catmull-Rom interpolation of the exact coarse solution (error
        # ~1e-5 px for smooth lenses) and a float32 residual check; samples that fail
        # it (next to a fold of the model) are solved by Newton's method one by one.
        fr = (np.arange(self.fine_shape[0]) + 0.5) / s - 0.5
        fc = (np.arange(self.fine_shape[1]) + 0.5) / s - 0.5
        xd_f = ((fc - self.cx) / self.fx)[None, :]
        yd_f = ((fr - self.cy) / self.fy)[:, None]
        if distorted:
            self.fine_x = np.empty(self.fine_shape, np.float32)
            self.fine_y = np.empty(self.fine_shape, np.float32)
            valid_f = np.empty(self.fine_shape, bool)
            # all 4 x 4 coarse samples used by the cubic must be valid
            eroded = cv2.erode(valid.astype(np.uint8), np.ones((5, 5), np.uint8)).astype(np.float32)
            d32 = d.astype(np.float32)
            tol = np.float32(1e-3 / max(self.fx, self.fy))  # 1e-3 px
            block = 32 * g
            near_valid = valid.astype(np.float32)
            for b0 in range(0, self.fine_shape[0], block):
                b1 = min(b0 + block, self.fine_shape[0])
                region = (b0, b1, 0, self.fine_shape[1])
                x64 = _upsample_coarse(x, region, g, cubic=True)
                y64 = _upsample_coarse(y, region, g, cubic=True)
                xf, yf = x64.astype(np.float32), y64.astype(np.float32)
                ex, ey = distort(xf, yf, d32)
                ex -= xd_f.astype(np.float32)
                ey -= yd_f[b0:b1].astype(np.float32)
                ok = _upsample_coarse(eroded, region, g) > 0.999
                ok &= np.hypot(ex, ey) < tol
                # Next to a fold the interpolation is poor: solve those samples directly.
                retry = ~ok & (_upsample_coarse(near_valid, region, g) > 0.0)
                if retry.any():
                    rows, cols = np.nonzero(retry)
                    xs, ys, res, j00, j01, j10, j11 = _newton_undistort(x64[retry], y64[retry], xd_f[0, cols],
                                                                        yd_f[b0 + rows, 0], d, iterations=10)
                    good = (res < 1e-3 * float(tol)) & (j00 * j11 - j01 * j10 > 0)
                    good &= _radial_monotonic(xs, ys, d)
                    ok[rows[good], cols[good]] = True
                    xf[rows[good], cols[good]] = xs[good]
                    yf[rows[good], cols[good]] = ys[good]
                valid_f[b0:b1] = ok
                self.fine_x[b0:b1] = np.where(ok, xf, np.float32(0.0))
                self.fine_y[b0:b1] = np.where(ok, yf, np.float32(0.0))
            self.fine_valid: NDArray[np.bool_] | None = None if valid_f.all() else valid_f
        else:
            self.fine_x = np.broadcast_to(xd_f, self.fine_shape).astype(np.float32)
            self.fine_y = np.broadcast_to(yd_f, self.fine_shape).astype(np.float32)
            self.fine_valid = None

    @staticmethod
    def _initial_guess(k: F64, d: F64, xd: F64, yd: F64) -> tuple[F64, F64]:
        pts = np.stack([xd.ravel() * k[0, 0] + k[0, 2], yd.ravel() * k[1, 1] + k[1, 2]], axis=1)
        criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-12)
        src = pts.reshape(-1, 1, 2)
        if hasattr(cv2, "undistortPointsIter"):  # OpenCV 4.x
            und = cv2.undistortPointsIter(src, k, d, None, None, criteria)
        else:  # OpenCV 5.x merged it into undistortPoints
            und = cv2.undistortPoints(src, k, d, R=None, P=None, criteria=criteria)
        und = und.reshape(-1, 2)
        return und[:, 0].astype(float), und[:, 1].astype(float)


def _upsample_axis_cubic(a: F64, g: int, axis: int) -> F64:
    """Catmull-Rom upsampling by an integer factor ``g`` along ``axis``.

    Output index ``F`` sits at input coordinate ``(F + 1/2) / g - 1/2`` (the
    ``cv2.resize`` convention); samples beyond the ends are replicated. It
    reproduces quadratics exactly; ``cv2.resize(INTER_CUBIC)`` (a = -0.75) was
    measured off by 0.38 on a float64 linear ramp 0..150 upsampled 8x.
    """
    a = np.moveaxis(a, axis, 0)
    n = a.shape[0]
    pos = (np.arange(g) + 0.5) / g - 0.5
    base = np.floor(pos).astype(int)
    u = pos - base
    weights = np.stack([((-0.5 * u + 1.0) * u - 0.5) * u,
                        (1.5 * u - 2.5) * u * u + 1.0,
                        ((-1.5 * u + 2.0) * u + 0.5) * u,
                        (0.5 * u - 0.5) * u * u], axis=1)
    padded = np.concatenate([a[:1], a[:1], a, a[-1:], a[-1:]], axis=0)  # padded[i] = a[i - 2]
    out = np.empty((n, g) + a.shape[1:], dtype=a.dtype)
    for phase in range(g):
        first = 1 + base[phase]  # padded index of tap -1 for output block 0
        acc = weights[phase, 0] * padded[first : first + n]
        for tap in range(1, 4):
            acc += weights[phase, tap] * padded[first + tap : first + tap + n]
        out[:, phase] = acc
    return np.moveaxis(out.reshape((n * g,) + a.shape[1:]), 0, axis)


def _upsample_coarse(coarse: NDArray[Any], region: tuple[int, int, int, int], step: int,
                     cubic: bool = False) -> NDArray[Any]:
    """Interpolate a coarse-grid array at the fine pixels of ``region``.

    ``region`` is ``(row0, row1, col0, col1)`` in fine pixels (end exclusive); coarse
    array index ``k`` sits at fine index ``(k - pad + 1/2) * step - 1/2`` on both axes.
    Bilinear (``cv2.resize``) unless ``cubic`` (Catmull-Rom, float64).
    """
    g, pad = step, _COARSE_PAD
    r0, r1, c0, c1 = region
    k0r = max(r0 // g + pad - 2, 0)
    k1r = min((r1 - 1) // g + pad + 3, coarse.shape[0])
    k0c = max(c0 // g + pad - 2, 0)
    k1c = min((c1 - 1) // g + pad + 3, coarse.shape[1])
    crop = np.ascontiguousarray(coarse[k0r:k1r, k0c:k1c])
    if cubic:
        up = _upsample_axis_cubic(_upsample_axis_cubic(crop, g, 0), g, 1)
    else:
        up = cv2.resize(crop, ((k1c - k0c) * g, (k1r - k0r) * g), interpolation=cv2.INTER_LINEAR)
    off_r = (k0r - pad) * g
    off_c = (k0c - pad) * g
    return up[r0 - off_r : r1 - off_r, c0 - off_c : c1 - off_c]


def _cached(cache: OrderedDict[Any, _V], lock: threading.Lock, size: int, key: Any, build: Callable[[], _V]) -> _V:
    """``cache[key]``, built by ``build`` when missing; the least recently used entries beyond ``size`` dropped.

    Thread-safe: other threads wait for the first build.
    """
    with lock:
        value = cache.get(key)
        if value is None:
            value = build()
            cache[key] = value
            while len(cache) > size:
                cache.popitem(last=False)
        else:
            cache.move_to_end(key)
    return value


def _camera_rays(k: F64, d: F64, image_size: tuple[int, int], supersample: int) -> _CameraRays:
    """Cached rays of a camera (:func:`_cached`)."""
    key = (k.tobytes(), d.tobytes(), image_size, supersample)
    build = partial(_CameraRays, k, d, image_size, supersample)
    return _cached(_CAMERA_CACHE, _CAMERA_LOCK, _CAMERA_CACHE_SIZE, key, build)


def undistorted_ray_map(camera: CameraIntrinsics, supersample: int = 1) -> tuple[F32, F32, NDArray[np.bool_]]:
    """Undistorted normalised ray of every (supersampled) pixel, as used by :func:`render_view`.

    Parameters
    ----------
    camera : the camera matrix (no skew), distortion and image size (width, height), pixels.
    supersample : samples per pixel along each axis; sample ``(i, j)`` (column, row)
        sits at image coordinate ``((i + 1/2) / s - 1/2, (j + 1/2) / s - 1/2)``.

    Returns
    -------
    x, y : (height * s, width * s) float32
        ``(X / Z, Y / Z)`` in the camera frame of the ray seen by each sample: the
        point ``(x, y, 1)`` projects there with ``cv2.projectPoints``.
    valid : (height * s, width * s) bool
        False where the lens model has no ray for that sample.
    """
    k, d, size = _check_camera(camera)
    rays = _camera_rays(k, d, size, _check_count(supersample, "supersample"))
    valid = np.ones(rays.fine_shape, bool) if rays.fine_valid is None else rays.fine_valid.copy()
    return rays.fine_x.copy(), rays.fine_y.copy(), valid


# --------------------------------------------------------------------- texture


def _texture_pyramid(texture: NDArray[np.uint8]) -> list[F32]:
    """Area-averaged texture levels in [0, 1], ``_LEVELS_PER_OCTAVE`` per halving.

    Level L has ``W_L = round(W / 2**(L / n))`` columns and its texel i is the exact
    mean of level-0 texels over ``[i * W / W_L, (i + 1) * W / W_L)`` (``INTER_AREA``),
    so a target point maps to level coordinate ``(x - x0) * W_L / width_m - 1/2`` on
    every level and no level shifts the texture.
    """
    key = (texture.shape, hashlib.blake2b(np.ascontiguousarray(texture).tobytes(), digest_size=16).digest())
    return _cached(_PYRAMID_CACHE, _PYRAMID_LOCK, _PYRAMID_CACHE_SIZE, key, partial(_build_pyramid, texture))


def _build_pyramid(texture: NDArray[np.uint8]) -> list[F32]:
    base = texture.astype(np.float32) * np.float32(1.0 / 255.0)
    levels = [base]
    h0, w0 = base.shape
    h, w = h0, w0
    index = 0
    while h > 1 or w > 1:
        index += 1
        shrink = 2.0 ** (index / _LEVELS_PER_OCTAVE)
        h, w = max(1, round(h0 / shrink)), max(1, round(w0 / shrink))
        levels.append(cv2.resize(base, (w, h), interpolation=cv2.INTER_AREA))
    return levels


def charuco_texture(board: Any, pixels_per_square: int) -> tuple[NDArray[np.uint8], tuple[float, float]]:
    """Texture of a ChArUco board with an exact integer number of pixels per square.

    ``board.generateImage`` keeps the board's aspect ratio and pads with white when
    the requested size has another aspect; this asks for exactly
    ``(squares_x * pixels_per_square, squares_y * pixels_per_square)`` so the texture
    covers exactly the board and its top-left corner is the board origin: pass
    ``texture_origin_m=(0, 0)`` to :func:`render_view`. Square edges fall on texel
    boundaries; marker outlines do too when ``marker_length / square_length *
    pixels_per_square`` is an integer of the same parity as ``pixels_per_square``
    (e.g. 150 px squares with 22/30 markers: 110 px markers, 20 px margins).

    Parameters
    ----------
    board : cv2.aruco.CharucoBoard
    pixels_per_square : int >= 1

    Returns
    -------
    texture : (squares_y * pps, squares_x * pps) uint8
    texture_extent_m : (width_m, height_m) = (squares_x, squares_y) * square_length
    """
    pps = _check_count(pixels_per_square, "pixels_per_square")
    sx, sy = board.getChessboardSize()
    square = float(board.getSquareLength())
    img = board.generateImage((sx * pps, sy * pps), marginSize=0, borderBits=1)
    return np.ascontiguousarray(img, dtype=np.uint8), (sx * square, sy * square)


# ---------------------------------------------------------- background, light


def _background(rng: np.random.Generator, width: int, height: int) -> F32:
    """Cluttered reflectance image in [0, 1]: gradient, blotches and random shapes."""
    yy = np.linspace(-0.5, 0.5, height, dtype=np.float32)[:, None]
    xx = np.linspace(-0.5, 0.5, width, dtype=np.float32)[None, :]
    angle = rng.uniform(0, 2 * np.pi)
    a, b = np.sort(rng.uniform(0.15, 0.85, 2))
    ramp = np.cos(angle) * xx + np.sin(angle) * yy
    img = (a + (b - a) * (ramp + 0.75) / 1.5).astype(np.float32)
    blotch = rng.normal(0.0, 0.08, (6, 8)).astype(np.float32)
    img = img + cv2.resize(blotch, (width, height), interpolation=cv2.INTER_CUBIC)
    canvas = np.clip(img * 255.0, 0, 255).astype(np.uint8)
    scale = max(width, height)
    n_shapes = int(rng.integers(15, 35))
    for _ in range(n_shapes):
        grey = int(rng.integers(10, 246))
        kind = int(rng.integers(0, 4))
        cx, cy = rng.uniform(-0.1, 1.1) * width, rng.uniform(-0.1, 1.1) * height
        size = rng.uniform(0.02, 0.2) * scale
        if kind == 0:
            axes = (int(size), int(size * rng.uniform(0.3, 1.0)))
            cv2.ellipse(canvas, (int(cx), int(cy)), axes, rng.uniform(0, 180), 0, 360, grey, -1, cv2.LINE_AA)
        elif kind == 1:
            box = cv2.boxPoints(((cx, cy), (size, size * rng.uniform(0.2, 1.0)), rng.uniform(0, 180)))
            cv2.fillConvexPoly(canvas, np.round(box).astype(np.int32), grey, cv2.LINE_AA)
        elif kind == 2:
            n = int(rng.integers(3, 7))
            ang = np.sort(rng.uniform(0, 2 * np.pi, n))
            rad = size * rng.uniform(0.4, 1.0, n)
            pts = np.stack([cx + rad * np.cos(ang), cy + rad * np.sin(ang)], 1)
            cv2.fillPoly(canvas, [np.round(pts).astype(np.int32)], grey, cv2.LINE_AA)
        else:
            p2 = (int(cx + rng.normal(0, size * 2)), int(cy + rng.normal(0, size * 2)))
            cv2.line(canvas, (int(cx), int(cy)), p2, grey, int(rng.integers(1, 8)), cv2.LINE_AA)
    out = canvas.astype(np.float32) * np.float32(1.0 / 255.0)
    return cv2.GaussianBlur(out, (0, 0), 0.8)


def _lighting(rng: np.random.Generator, width: int, height: int) -> tuple[F32, float]:
    """Smooth illumination gain in (0, 1] (exposure, gradient, vignetting, spot) and ink level."""
    half_diag = 0.5 * math.hypot(width, height)
    xx = ((np.arange(width, dtype=np.float32) - 0.5 * (width - 1)) / half_diag)[None, :]
    yy = ((np.arange(height, dtype=np.float32) - 0.5 * (height - 1)) / half_diag)[:, None]
    angle = rng.uniform(0, 2 * np.pi)
    gradient = 1.0 + rng.uniform(0.0, 0.3) * (np.cos(angle) * xx + np.sin(angle) * yy)
    vignette = 1.0 - rng.uniform(0.0, 0.35) * (xx * xx + yy * yy)
    sx, sy = rng.uniform(-0.8, 0.8, 2)
    spot_sigma = rng.uniform(0.3, 0.8)
    spot = 1.0 + rng.uniform(0.0, 0.25) * np.exp(-((xx - sx) ** 2 + (yy - sy) ** 2) / (2 * spot_sigma**2))
    gain = (gradient * vignette * spot).astype(np.float32)
    gain *= np.float32(rng.uniform(0.7, 1.0) / float(gain.max()))
    ink = float(rng.uniform(0.03, 0.12))
    return gain, ink


# ---------------------------------------------------------------------- render


@record
class RenderStyle:
    """How :func:`render_view` makes an image beyond the geometry; checked when made.

    Attributes
    ----------
    texture_origin_m : (x0, y0) target-frame position of the texture's top-left corner (not
        pixel centre), metres.
    supersample : samples per pixel along each axis for anti-aliasing (box filter), >= 1.
    blur_sigma_px : standard deviation of the Gaussian optical blur, pixels (0: none).
    noise_sigma : standard deviation of the additive Gaussian sensor noise, grey levels.
    lighting : random smooth uneven illumination (exposure, gradient, vignetting, a soft
        spot) and a non-zero ink reflectance; if False, texture grey levels are reproduced
        as they are (0 stays 0, 255 stays 255 before noise).
    background : random clutter where the target is not; if False, a uniform ``background_grey``.
    margin_m : width of a white border around the texture (the printed sheet), metres.
    background_grey : grey level (0-255) of the plain background when ``background`` is False.

    Raises
    ------
    ValueError
        A value of the wrong shape or range.
    """

    texture_origin_m: tuple[float, float] = (0.0, 0.0)
    supersample: int = 2
    blur_sigma_px: float = 0.6
    noise_sigma: float = 2.0
    lighting: bool = True
    background: bool = True
    margin_m: float = 0.0
    background_grey: float = 128.0

    def __post_init__(self) -> None:
        _check_pair(self.texture_origin_m, "texture_origin_m", positive=False)
        _check_count(self.supersample, "supersample")
        for name in ("blur_sigma_px", "noise_sigma", "margin_m", "background_grey"):
            _check_nonnegative(getattr(self, name), name)
        if self.background_grey > 255:
            raise ValueError(f"background_grey must be a grey level in [0, 255], got {self.background_grey!r}")


def render_view(texture: np.ndarray, texture_extent_m: tuple[float, float], target2cam: np.ndarray,
                camera: CameraIntrinsics, rng: np.random.Generator,
                style: RenderStyle = RenderStyle()) -> NDArray[np.uint8]:
    """Render a grey camera image of a planar target.

    Parameters
    ----------
    texture : (H, W) uint8
        Grey image printed on the target, e.g. from :func:`charuco_texture`.
    texture_extent_m : (width_m, height_m)
        Size the texture covers on the target, metres; pixels per metre may differ
        between x and y.
    target2cam : (4, 4)
        Pose of the target in the camera frame (maps target points into the camera
        frame), metres.
    camera : CameraIntrinsics
        The camera matrix (no skew), the OpenCV distortion and the image size (width,
        height) of the output, pixels.
    rng : numpy.random.Generator
        Source of the background, lighting and noise (same seed, same image).
    style : RenderStyle
        Supersampling, blur, noise, lighting, background and the printed margin.

    Returns
    -------
    image : (height, width) uint8

    Raises
    ------
    ValueError
        If an argument has the wrong shape, type or range.
    """
    tex = np.asarray(texture)
    if tex.ndim != 2 or tex.dtype != np.uint8 or tex.size == 0:
        raise ValueError(f"Expected texture with shape (H, W) and dtype uint8, got shape {tex.shape} "
                         f"and dtype {tex.dtype}")
    width_m, height_m = _check_pair(texture_extent_m, "texture_extent_m", positive=True)
    pose = check_transform(target2cam, "target2cam")
    k, d, (width, height) = _check_camera(camera)
    if not isinstance(rng, np.random.Generator):
        raise TypeError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
    if not isinstance(style, RenderStyle):
        raise TypeError(f"style must be a RenderStyle, got {type(style).__name__}")
    origin_x, origin_y = (float(v) for v in style.texture_origin_m)
    s = int(style.supersample)
    blur, noise, margin = float(style.blur_sigma_px), float(style.noise_sigma), float(style.margin_m)

    rays = _camera_rays(k, d, (width, height), s)
    levels = _texture_pyramid(np.ascontiguousarray(tex))

    # Scene reflectance in [0, 1] at output resolution.
    if style.background:
        scene = _background(rng, width, height)
    else:
        scene = np.full((height, width), float(style.background_grey) / 255.0, np.float32)
    target = _sample_target(rays, levels, pose, (width_m, height_m), (origin_x, origin_y), margin)
    if target is not None:
        (r0, r1, c0, c1), albedo, coverage = target
        region = scene[r0:r1, c0:c1]
        scene[r0:r1, c0:c1] = albedo + (1.0 - coverage) * region
    if rays.fine_valid is not None:
        lit = rays.fine_valid.astype(np.float32)
        if s > 1:
            lit = cv2.resize(lit, (width, height), interpolation=cv2.INTER_AREA)
        scene *= lit

    if style.lighting:
        gain, ink = _lighting(rng, width, height)
        image = gain * (np.float32(ink) + np.float32(1.0 - ink) * scene) * np.float32(255.0)
    else:
        image = scene * np.float32(255.0)
    if blur > 0:
        image = cv2.GaussianBlur(image, (0, 0), blur, borderType=cv2.BORDER_REFLECT)
    if noise > 0:
        image += rng.standard_normal((height, width), dtype=np.float32) * np.float32(noise)
    return np.clip(np.rint(image), 0, 255).astype(np.uint8)


def _box_coordinate(u: F32, footprint0: F32, scale: float) -> F32:
    """Remap coordinate that turns bilinear sampling into a box filter of the texels.

    ``u`` is a texel coordinate of a level (centre convention, modified in place) and
    ``footprint0 * scale`` the sample's footprint ``f`` in that level's texels. Texel
    ``i`` is constant on ``[i - 1/2, i + 1/2]``; the mean of that piecewise-constant
    texture over ``[u - f/2, u + f/2]`` (``f <= 1``) ramps from texel ``i`` to
    ``i + 1`` over the width ``f`` centred on their boundary, and bilinear
    interpolation at the returned coordinate gives exactly that. For ``f >= 1`` it is
    ``u`` (plain bilinear; the footprint is then handled by the level choice).
    """
    footprint = footprint0 * np.float32(scale)
    if footprint.min() >= 1.0:
        return u
    np.minimum(footprint, np.float32(1.0), out=footprint)
    base = np.floor(u)
    u -= base
    u -= np.float32(0.5)
    u /= footprint
    u += np.float32(0.5)
    np.clip(u, 0.0, 1.0, out=u)
    u += base
    return u


def _sample_target(rays: _CameraRays, levels: list[F32], target2cam: F64, extent_m: tuple[float, float],
                   origin_m: tuple[float, float], margin_m: float) -> tuple[tuple[int, int, int, int], F32, F32] | None:
    """Texture reflectance times coverage and coverage of the target sheet.

    Returns ``((row0, row1, col0, col1), albedo, coverage)`` at output resolution
    for the image region that can contain the sheet, or None if it is not visible.
    """
    rot, t = target2cam[:3, :3], target2cam[:3, 3]
    normal_dot_t = float(rot[:, 2] @ t)
    # Camera centre on the printed side (z < 0 in the target frame) and off the plane.
    if normal_dot_t <= 1e-12 * max(1.0, float(np.linalg.norm(t))):
        return None
    # Ray (x, y, 1) hits the plane at target (X, Y) with hinv @ (x, y, 1) = (X, Y, 1) / depth.
    hinv = np.linalg.inv(np.column_stack([rot[:, 0], rot[:, 1], t]))
    width_m, height_m = extent_m
    x_min, y_min = origin_m[0] - margin_m, origin_m[1] - margin_m
    x_max = origin_m[0] + width_m + margin_m
    y_max = origin_m[1] + height_m + margin_m
    tex_h, tex_w = levels[0].shape

    # Coarse grid: footprint (mip level), edge scales and the region to render.
    cx_, cy_ = rays.coarse_x, rays.coarse_y
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        w = hinv[2, 0] * cx_ + hinv[2, 1] * cy_ + hinv[2, 2]
        front = rays.coarse_valid & (w > 0)
        big_x = (hinv[0, 0] * cx_ + hinv[0, 1] * cy_ + hinv[0, 2]) / w
        big_y = (hinv[1, 0] * cx_ + hinv[1, 1] * cy_ + hinv[1, 2]) / w
        # d(X, Y) / d(x, y) of the homography, then chain with d(x, y) / d(fine pixel)
        a00 = (hinv[0, 0] - big_x * hinv[2, 0]) / w
        a01 = (hinv[0, 1] - big_x * hinv[2, 1]) / w
        a10 = (hinv[1, 0] - big_y * hinv[2, 0]) / w
        a11 = (hinv[1, 1] - big_y * hinv[2, 1]) / w
        j00, j01, j10, j11 = rays.coarse_jac
        dx_dc = a00 * j00 + a01 * j10  # dX / d column
        dx_dr = a00 * j01 + a01 * j11  # dX / d row
        dy_dc = a10 * j00 + a11 * j10
        dy_dr = a10 * j01 + a11 * j11
        grad_x = np.hypot(dx_dc, dx_dr)  # metres of X per fine pixel
        grad_y = np.hypot(dy_dc, dy_dr)
        su, sv = tex_w / width_m, tex_h / height_m  # texels per metre
        rho = np.maximum(np.hypot(dx_dc * su, dy_dc * sv), np.hypot(dx_dr * su, dy_dr * sv))
        # extent of a fine pixel's footprint along the texture axes, level-0 texels
        foot_u = (np.abs(dx_dc) + np.abs(dx_dr)) * su
        foot_v = (np.abs(dy_dc) + np.abs(dy_dr)) * sv
        octaves = _LEVELS_PER_OCTAVE * np.log2(np.maximum(rho, 1e-30))
        # bias ramps in from 0 so a footprint of one texel or less reads level 0 only
        lam = np.minimum(2.0 * octaves, octaves + _LOD_BIAS)
    top = float(len(levels) - 1)
    ok = front & np.isfinite(big_x) & np.isfinite(big_y) & np.isfinite(lam)
    lam = np.where(ok, np.clip(lam, 0.0, top), top).astype(np.float32)
    huge = np.float32(1e30)
    grad_x = np.where(ok & (grad_x > 0), grad_x, huge).astype(np.float32)
    grad_y = np.where(ok & (grad_y > 0), grad_y, huge).astype(np.float32)
    foot_u = np.where(ok & np.isfinite(foot_u), foot_u, 1e6).astype(np.float32)
    foot_v = np.where(ok & np.isfinite(foot_v), foot_v, 1e6).astype(np.float32)

    reach = 3.0 * rays.step * np.maximum(grad_x, grad_y)  # metres in 3 coarse cells
    near = ok & (big_x > x_min - reach) & (big_x < x_max + reach)
    near &= (big_y > y_min - reach) & (big_y < y_max + reach)
    if not near.any():
        return None
    rows = np.nonzero(near.any(axis=1))[0]
    cols = np.nonzero(near.any(axis=0))[0]
    g, pad, s = rays.step, _COARSE_PAD, rays.supersample
    fine_h, fine_w = rays.fine_shape
    r0 = max(0, int((rows[0] - 1 - pad + 0.5) * g - 0.5))
    r1 = min(fine_h, math.ceil((rows[-1] + 1 - pad + 0.5) * g))
    c0 = max(0, int((cols[0] - 1 - pad + 0.5) * g - 0.5))
    c1 = min(fine_w, math.ceil((cols[-1] + 1 - pad + 0.5) * g))
    r0, c0 = (r0 // s) * s, (c0 // s) * s
    r1, c1 = min(fine_h, -(-r1 // s) * s), min(fine_w, -(-c1 // s) * s)
    if r1 <= r0 or c1 <= c0:
        return None

    # Coverage of the sheet (box anti-aliasing) uses the signed distance, in fine
    # pixels, to the images of its four edges. Each edge is exactly a line in
    # undistorted normalised coordinates, l . (x, y, 1) = 0 with l = hinv[row] -
    # c * hinv[2] (l . p has the sign of X - c in front of the camera); only the lens
    # is linearised (local scale), so this stays right near the horizon of the plane.
    edges = []
    for row, value, sign in ((0, x_min, 1.0), (0, x_max, -1.0), (1, y_min, 1.0), (1, y_max, -1.0)):
        line = sign * (hinv[row] - value * hinv[2])
        norm = float(np.hypot(line[0], line[1]))
        if norm <= 1e-12 * abs(line[2]):  # edge imaged at infinity: all on one side
            if line[2] < 0:
                return None
            continue
        edges.append((np.float32(line[0] / norm), np.float32(line[1] / norm), np.float32(line[2] / norm)))
    view = _ViewConstants(hinv=hinv.astype(np.float32), edges=edges,
                          origin=(np.float32(origin_m[0]), np.float32(origin_m[1])), extent=extent_m,
                          border=cv2.BORDER_REPLICATE if margin_m == 0 else cv2.BORDER_CONSTANT)
    coarse = (lam, foot_u, foot_v)
    out_h, out_w = (r1 - r0) // s, (c1 - c0) // s
    albedo = np.empty((out_h, out_w), np.float32)
    coverage = np.empty((out_h, out_w), np.float32)
    block = 32 * s  # rows of fine samples per pass: keeps the temporaries in cache
    for b0 in range(r0, r1, block):
        b1 = min(b0 + block, r1)
        a_blk, c_blk = _shade_block(rays, levels, view, coarse, (b0, b1, c0, c1))
        if s > 1:
            size = ((c1 - c0) // s, (b1 - b0) // s)
            a_blk = cv2.resize(a_blk, size, interpolation=cv2.INTER_AREA)
            c_blk = cv2.resize(c_blk, size, interpolation=cv2.INTER_AREA)
        albedo[(b0 - r0) // s : (b1 - r0) // s] = a_blk
        coverage[(b0 - r0) // s : (b1 - r0) // s] = c_blk
    return (r0 // s, r1 // s, c0 // s, c1 // s), albedo, coverage


class _ViewConstants(NamedTuple):
    hinv: F32  # (3, 3) undistorted normalised (x, y, 1) -> target (X, Y, 1) / depth
    edges: list[tuple[np.float32, np.float32, np.float32]]  # unit-normal edge lines, inside > 0
    origin: tuple[np.float32, np.float32]  # texture top-left corner, metres
    extent: tuple[float, float]  # texture size, metres
    border: int  # cv2 border mode outside the texture


def _shade_block(rays: _CameraRays, levels: list[F32], view: _ViewConstants, coarse: tuple[F32, F32, F32],
                 region: tuple[int, int, int, int]) -> tuple[F32, F32]:
    """Albedo times coverage, and coverage, of the fine samples in ``region``."""
    r0, r1, c0, c1 = region
    g = rays.step
    xr = rays.fine_x[r0:r1, c0:c1]
    yr = rays.fine_y[r0:r1, c0:c1]
    h = view.hinv
    w = h[2, 0] * xr + h[2, 1] * yr + h[2, 2]
    hit = w > 0
    if rays.fine_valid is not None:
        hit &= rays.fine_valid[r0:r1, c0:c1]

    dist = np.full(xr.shape, np.inf, np.float32)
    for a, b, c in view.edges:
        np.minimum(dist, a * xr + b * yr + c, out=dist)
    dist *= _upsample_coarse(rays.coarse_scale, region, g)
    dist += np.float32(0.5)
    coverage = np.clip(dist, 0.0, 1.0, out=dist)
    coverage[~hit] = 0.0
    covered = coverage > 0
    if not covered.any():
        return np.zeros_like(coverage), coverage

    # Target coordinates relative to the texture origin (anything finite where missed).
    inv_w = np.divide(np.float32(1.0), w, out=np.zeros_like(w), where=hit)
    ex = (h[0, 0] * xr + h[0, 1] * yr + h[0, 2]) * inv_w
    ex -= view.origin[0]
    ey = (h[1, 0] * xr + h[1, 1] * yr + h[1, 2]) * inv_w
    ey -= view.origin[1]

    # Texture: blend of the two pyramid levels around lam, each read as the box mean
    # of its texels over the footprint; white paper (or the edge texel) outside.
    lam, foot_u, foot_v = (_upsample_coarse(a, region, g) for a in coarse)
    lam_covered = lam[covered]
    lo = int(np.floor(lam_covered.min()))
    hi = min(int(np.ceil(lam_covered.max())), len(levels) - 1)
    tex_h, tex_w = levels[0].shape
    width_m, height_m = view.extent
    albedo = np.zeros_like(coverage)
    for level_index in range(lo, hi + 1):
        weight = np.abs(lam - np.float32(level_index))
        np.subtract(np.float32(1.0), weight, out=weight)
        np.maximum(weight, 0.0, out=weight)
        level = levels[level_index]
        lh, lw = level.shape
        map_u = _box_coordinate(ex * np.float32(lw / width_m) - np.float32(0.5), foot_u, lw / tex_w)
        map_v = _box_coordinate(ey * np.float32(lh / height_m) - np.float32(0.5), foot_v, lh / tex_h)
        sample = cv2.remap(level, map_u, map_v, cv2.INTER_LINEAR, borderMode=view.border, borderValue=1.0)
        sample *= weight
        albedo += sample
    albedo *= coverage
    return albedo, coverage
