"""OpenCV's camera model in numpy: pinhole + radial, tangential, rational, thin-prism and tilt.

Matches ``cv2.projectPoints`` for distortion vectors of length 0, 4, 5, 8, 12 and 14
(:data:`handeye_cli.core.camera.DISTORTION_LENGTHS`) ``(k1, k2, p1, p2[, k3[, k4, k5,
k6[, s1, s2, s3, s4[, tau_x, tau_y]]]])``; written here so that the refinement can
project thousands of points for many parameter sets without a call per image. Pixel
coordinates follow OpenCV (centre of the top-left pixel at (0, 0)).

This is the one implementation of the lens model: :func:`distort` and
:func:`distort_with_jacobian` map undistorted normalised coordinates ``(X / Z, Y / Z)``
to distorted ones (as ``cv2.projectPoints`` does), the projection functions
below add the pinhole, and ``handeye_cli.vision.render`` inverts them (Newton's method
with :func:`distort_with_jacobian`) to find the ray of every pixel. In OpenCV's
notation, with ``r2 = x^2 + y^2``::

    radial = (1 + k1 r2 + k2 r2^2 + k3 r2^3) / (1 + k4 r2 + k5 r2^2 + k6 r2^3)
    x' = x radial + 2 p1 x y + p2 (r2 + 2 x^2) + s1 r2 + s2 r2^2
    y' = y radial + p1 (r2 + 2 y^2) + 2 p2 x y + s3 r2 + s4 r2^2
    (x'', y'') = dehomogenise(tilt(tau_x, tau_y) @ (x', y', 1))

The polynomials are evaluated in Horner form. Float32 coordinates with float32
coefficients are distorted in float32 (the renderer checks its interpolated rays that
way), except that a tilted sensor's float64 matrix promotes the result to float64.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from handeye_cli.core.camera import DISTORTION_LENGTHS, distortion_lengths_text

__all__ = ["FULL_LENGTH", "distort", "distort_with_jacobian", "full_distortion", "pixels_of_distorted",
           "project_camera_points", "project_with_jacobian", "radial_factor", "tilt_matrix"]

Array = NDArray[np.float64]
FArray = NDArray[np.floating[Any]]  # float32 or float64

#: Length of a full distortion vector (k1 ... tau_y), as :func:`full_distortion` returns it.
FULL_LENGTH = max(DISTORTION_LENGTHS)


def full_distortion(dist: ArrayLike) -> Array:
    """OpenCV distortion coefficients padded with zeros to the full length 14.

    Parameters
    ----------
    dist : array-like, any shape with 0, 4, 5, 8, 12 or 14 elements
        ``(k1, k2, p1, p2[, k3[, k4, k5, k6[, s1, s2, s3, s4[, tau_x, tau_y]]]])``.

    Returns
    -------
    dist14 : (14,) float64

    Raises
    ------
    ValueError
        If the number of coefficients is not one of ``DISTORTION_LENGTHS``.
    """
    d = np.asarray(dist, dtype=float).ravel()
    if d.size not in DISTORTION_LENGTHS:
        raise ValueError(f"Expected distortion coefficients of length {distortion_lengths_text()}, got {d.size}")
    out = np.zeros(FULL_LENGTH)
    out[: d.size] = d
    return out


def tilt_matrix(tau_x: float, tau_y: float) -> Array:
    """OpenCV's tilted-sensor projection matrix (``computeTiltProjectionMatrix``).

    Parameters
    ----------
    tau_x, tau_y : float
        Sensor tilt angles about x and y, radians.

    Returns
    -------
    tilt : (3, 3) float64
        Maps homogeneous distorted coordinates ``(x', y', 1)`` to the tilted ones
        (dehomogenise afterwards).
    """
    cx, sx, cy, sy = math.cos(tau_x), math.sin(tau_x), math.cos(tau_y), math.sin(tau_y)
    rot_x = np.array([[1.0, 0.0, 0.0], [0.0, cx, sx], [0.0, -sx, cx]])
    rot_y = np.array([[cy, 0.0, -sy], [0.0, 1.0, 0.0], [sy, 0.0, cy]])
    rot_xy = rot_y @ rot_x
    proj_z = np.array([[rot_xy[2, 2], 0.0, -rot_xy[0, 2]], [0.0, rot_xy[2, 2], -rot_xy[1, 2]], [0.0, 0.0, 1.0]])
    return proj_z @ rot_xy


def _check_full(dist14: FArray) -> None:
    if np.shape(dist14) != (FULL_LENGTH,):
        raise ValueError(f"Expected dist14 with shape ({FULL_LENGTH},) (see full_distortion), got {np.shape(dist14)}")


def _radial(r2: FArray, d: FArray, derivative: bool) -> tuple[FArray, FArray | None]:
    """Radial factor of squared radius ``r2`` and, if ``derivative``, d(factor)/d(r2)."""
    k1, k2, k3, k4, k5, k6 = d[0], d[1], d[4], d[5], d[6], d[7]
    num = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    rational = bool(k4 or k5 or k6)
    if rational:
        den = 1.0 + r2 * (k4 + r2 * (k5 + r2 * k6))
        radial = num / den
    else:
        radial = num
    if not derivative:
        return radial, None
    dnum = k1 + r2 * (2.0 * k2 + 3.0 * k3 * r2)
    if rational:
        dden = k4 + r2 * (2.0 * k5 + 3.0 * k6 * r2)
        return radial, (dnum - radial * dden) / den
    return radial, dnum


def radial_factor(r2: FArray, dist14: FArray) -> FArray:
    """OpenCV's radial distortion factor ``(1 + k1 r2 + k2 r2^2 + k3 r2^3) / (1 + k4 r2 + ...)``.

    Parameters
    ----------
    r2 : array, any shape, float32 or float64
        Squared radius ``x^2 + y^2`` of undistorted normalised coordinates.
    dist14 : (14,)
        Distortion coefficients padded by :func:`full_distortion` (only k1 ... k6 are read).

    Returns
    -------
    radial : array, shape and dtype of ``r2``
    """
    _check_full(dist14)
    return _radial(r2, dist14, derivative=False)[0]


def _distort(x: FArray, y: FArray, d: FArray, jacobian: bool) -> tuple[FArray, ...]:
    _check_full(d)
    p1, p2, s1, s2, s3, s4, tau_x, tau_y = d[2], d[3], d[8], d[9], d[10], d[11], d[12], d[13]
    r2 = x * x + y * y
    radial, dradial = _radial(r2, d, jacobian)
    xy = x * y
    # the thin prism's terms only with a thin prism: without one they add zeros (and cost a third)
    prism = bool(s1 or s2 or s3 or s4)
    xd = x * radial + 2.0 * p1 * xy + p2 * (r2 + 2.0 * x * x)
    yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * xy
    if prism:
        xd = xd + s1 * r2 + s2 * r2 * r2
        yd = yd + s3 * r2 + s4 * r2 * r2
    if dradial is not None:
        two_dr = 2.0 * dradial
        j00 = radial + two_dr * x * x + 2.0 * p1 * y + 6.0 * p2 * x
        j01 = two_dr * xy + 2.0 * p1 * x + 2.0 * p2 * y
        j10 = j01.copy() if isinstance(j01, np.ndarray) else j01  # the same sums: copied, not computed again
        j11 = radial + two_dr * y * y + 6.0 * p1 * y + 2.0 * p2 * x
        if prism:
            prism_x = 2.0 * (s1 + 2.0 * s2 * r2)  # d(s1 r2 + s2 r2^2)/d r2, times 2
            prism_y = 2.0 * (s3 + 2.0 * s4 * r2)
            j00, j01, j10, j11 = j00 + prism_x * x, j01 + prism_x * y, j10 + prism_y * x, j11 + prism_y * y
    if tau_x or tau_y:
        m = tilt_matrix(tau_x, tau_y)
        v2 = m[2, 0] * xd + m[2, 1] * yd + m[2, 2]
        xt = (m[0, 0] * xd + m[0, 1] * yd + m[0, 2]) / v2
        yt = (m[1, 0] * xd + m[1, 1] * yd + m[1, 2]) / v2
        if dradial is not None:
            t00 = (m[0, 0] - xt * m[2, 0]) / v2
            t01 = (m[0, 1] - xt * m[2, 1]) / v2
            t10 = (m[1, 0] - yt * m[2, 0]) / v2
            t11 = (m[1, 1] - yt * m[2, 1]) / v2
            j00, j01, j10, j11 = (t00 * j00 + t01 * j10, t00 * j01 + t01 * j11, t10 * j00 + t11 * j10,
                                  t10 * j01 + t11 * j11)
        xd, yd = xt, yt
    if dradial is not None:
        return xd, yd, j00, j01, j10, j11
    return xd, yd


def distort(x: FArray, y: FArray, dist14: FArray) -> tuple[FArray, FArray]:
    """Distorted normalised coordinates of undistorted ones (OpenCV's lens model).

    Parameters
    ----------
    x, y : arrays of one shape (or broadcastable), float32 or float64
        Undistorted normalised coordinates ``(X / Z, Y / Z)`` of points in the ``cam`` frame.
    dist14 : (14,)
        Distortion coefficients padded by :func:`full_distortion`; float32 coefficients
        with float32 coordinates compute in float32 (float64 once tau_x or tau_y is set).

    Returns
    -------
    xd, yd : arrays, shape of ``x``
        Distorted normalised coordinates; pixel = ``(fx xd + s yd + cx, fy yd + cy)``.
    """
    xd, yd = _distort(x, y, dist14, jacobian=False)
    return xd, yd


def distort_with_jacobian(x: FArray, y: FArray,
                          dist14: FArray) -> tuple[FArray, FArray, FArray, FArray, FArray, FArray]:
    """:func:`distort` and its exact 2x2 Jacobian with respect to the normalised point.

    Parameters
    ----------
    x, y, dist14 : as for :func:`distort`.

    Returns
    -------
    xd, yd : arrays, shape of ``x``
        Distorted normalised coordinates.
    j00, j01, j10, j11 : arrays, shape of ``x``
        ``[[d xd / d x, d xd / d y], [d yd / d x, d yd / d y]]`` (analytic, tilt included).
    """
    xd, yd, j00, j01, j10, j11 = _distort(x, y, dist14, jacobian=True)
    return xd, yd, j00, j01, j10, j11


def project_camera_points(points_cam: ArrayLike, camera_matrix: ArrayLike, dist: ArrayLike) -> Array:
    """Pixels (K, 2) of points (K, 3) given in the camera frame (metres, z forward).

    Parameters
    ----------
    points_cam : (K, 3) points in the ``cam`` frame.
    camera_matrix : (3, 3) ``[[fx, s, cx], [0, fy, cy], [0, 0, 1]]``.
    dist : OpenCV distortion coefficients (length 0, 4, 5, 8, 12 or 14).
    """
    p = np.asarray(points_cam, dtype=float)
    d = full_distortion(dist)
    z = p[:, 2]
    xd, yd = distort(p[:, 0] / z, p[:, 1] / z, d)
    return np.stack(pixels_of_distorted(xd, yd, camera_matrix), axis=1)


def pixels_of_distorted(xd: FArray, yd: FArray, camera_matrix: ArrayLike) -> tuple[FArray, FArray]:
    """Pixel coordinates ``(u, v)`` of distorted normalised coordinates, the pinhole of OpenCV's model.

    Parameters
    ----------
    xd, yd : (K,) distorted normalised coordinates (:func:`distort`).
    camera_matrix : (3, 3) ``[[fx, s, cx], [0, fy, cy], [0, 0, 1]]``.

    Returns
    -------
    u, v : (K,) pixels, ``u = fx xd + s yd + cx``, ``v = fy yd + cy``.
    """
    k = np.asarray(camera_matrix, dtype=float)
    return k[0, 0] * xd + k[0, 1] * yd + k[0, 2], k[1, 1] * yd + k[1, 2]


def project_with_jacobian(points_cam: ArrayLike, camera_matrix: ArrayLike, dist: ArrayLike) -> tuple[Array, Array]:
    """Pixels of camera-frame points and d(pixel)/d(point), analytic for every model.

    Parameters
    ----------
    points_cam, camera_matrix, dist : as for :func:`project_camera_points`.

    Returns
    -------
    uv : (K, 2) pixels, as :func:`project_camera_points`.
    jac : (K, 2, 3) ``d(u, v) / d(X, Y, Z)``.
    """
    p = np.asarray(points_cam, dtype=float)
    k = np.asarray(camera_matrix, dtype=float)
    d = full_distortion(dist)
    z = p[:, 2]
    x, y = p[:, 0] / z, p[:, 1] / z
    xd, yd, j00, j01, j10, j11 = distort_with_jacobian(x, y, d)
    uv: Array = np.stack(pixels_of_distorted(xd, yd, k), axis=1)
    # d(x, y)/d(point): [[1/z, 0, -x/z], [0, 1/z, -y/z]]
    inv_z = 1.0 / z
    jac = np.zeros((len(p), 2, 3))
    du_dx = k[0, 0] * j00 + k[0, 1] * j10
    du_dy = k[0, 0] * j01 + k[0, 1] * j11
    dv_dx = k[1, 1] * j10
    dv_dy = k[1, 1] * j11
    jac[:, 0, 0] = du_dx * inv_z
    jac[:, 0, 1] = du_dy * inv_z
    jac[:, 0, 2] = -(du_dx * x + du_dy * y) * inv_z
    jac[:, 1, 0] = dv_dx * inv_z
    jac[:, 1, 1] = dv_dy * inv_z
    jac[:, 1, 2] = -(dv_dx * x + dv_dy * y) * inv_z
    return uv, jac
