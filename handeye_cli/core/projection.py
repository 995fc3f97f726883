"""OpenCV's camera model in numpy: pinhole + radial, tangential, rational, thin-prism and tilt.

Matches ``cv2.projectPoints`` for distortion vectors of length 0, 4, 5, 8, 12 and 14
``(k1, k2, p1, p2[, k3[, k4, k5, k6[, s1, s2, s3, s4[, tau_x, tau_y]]]])``; written here
so that the refinement can project thousands of points for many parameter sets
without a call per image. Pixel coordinates follow OpenCV (centre of the top-left
pixel at (0, 0)).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]


def _full_distortion(dist: ArrayLike) -> Array:
    d = np.asarray(dist, dtype=float).ravel()
    if d.size not in (0, 4, 5, 8, 12, 14):
        raise ValueError(f"Expected distortion coefficients of length 0, 4, 5, 8, 12 or 14, got {d.size}")
    out = np.zeros(14)
    out[: d.size] = d
    return out


def _tilt_matrix(tau_x: float, tau_y: float) -> Array:
    """OpenCV's ``computeTiltProjectionMatrix`` (3x3) for a tilted sensor."""
    cx, sx = np.cos(tau_x), np.sin(tau_x)
    cy, sy = np.cos(tau_y), np.sin(tau_y)
    rot_x = np.array([[1, 0, 0], [0, cx, sx], [0, -sx, cx]])
    rot_y = np.array([[cy, 0, -sy], [0, 1, 0], [sy, 0, cy]])
    rot_xy = rot_y @ rot_x
    proj_z = np.array([[rot_xy[2, 2], 0, -rot_xy[0, 2]], [0, rot_xy[2, 2], -rot_xy[1, 2]], [0, 0, 1]])
    return proj_z @ rot_xy


def project_camera_points(points_cam: ArrayLike, camera_matrix: ArrayLike, dist: ArrayLike) -> Array:
    """Pixels (K, 2) of points (K, 3) given in the camera frame (metres, z forward).

    Parameters
    ----------
    points_cam : (K, 3) points in the ``cam`` frame.
    camera_matrix : (3, 3) ``[[fx, s, cx], [0, fy, cy], [0, 0, 1]]``.
    dist : OpenCV distortion coefficients (length 0, 4, 5, 8, 12 or 14).
    """
    p = np.asarray(points_cam, dtype=float)
    k = np.asarray(camera_matrix, dtype=float)
    d = _full_distortion(dist)
    z = p[:, 2]
    x = p[:, 0] / z
    y = p[:, 1] / z
    r2 = x * x + y * y
    r4 = r2 * r2
    r6 = r4 * r2
    radial = (1 + d[0] * r2 + d[1] * r4 + d[4] * r6) / (1 + d[5] * r2 + d[6] * r4 + d[7] * r6)
    xd = x * radial + 2 * d[2] * x * y + d[3] * (r2 + 2 * x * x) + d[8] * r2 + d[9] * r4
    yd = y * radial + d[2] * (r2 + 2 * y * y) + 2 * d[3] * x * y + d[10] * r2 + d[11] * r4
    if d[12] != 0.0 or d[13] != 0.0:
        tilt = _tilt_matrix(d[12], d[13])
        v = np.stack([xd, yd, np.ones_like(xd)])
        v = tilt @ v
        xd, yd = v[0] / v[2], v[1] / v[2]
    u = k[0, 0] * xd + k[0, 1] * yd + k[0, 2]
    w = k[1, 1] * yd + k[1, 2]
    return np.stack([u, w], axis=1)


def project_with_jacobian(points_cam: ArrayLike, camera_matrix: ArrayLike, dist: ArrayLike) -> tuple[Array, Array]:
    """Pixels (K, 2) of camera-frame points (K, 3) and d(pixel)/d(point), shape (K, 2, 3).

    Analytic for every model but the tilted sensor (tau_x, tau_y non-zero), where the
    derivative is taken by central differences.
    """
    p = np.asarray(points_cam, dtype=float)
    k = np.asarray(camera_matrix, dtype=float)
    d = _full_distortion(dist)
    if d[12] != 0.0 or d[13] != 0.0:
        uv = project_camera_points(p, k, dist)
        jac = np.zeros((len(p), 2, 3))
        h = 1e-6
        for a in range(3):
            step = np.zeros(3)
            step[a] = h
            jac[:, :, a] = (project_camera_points(p + step, k, dist) - project_camera_points(p - step, k, dist)) / (2 * h)
        return uv, jac
    z = p[:, 2]
    x, y = p[:, 0] / z, p[:, 1] / z
    r2 = x * x + y * y
    r4 = r2 * r2
    num = 1 + d[0] * r2 + d[1] * r4 + d[4] * r4 * r2
    den = 1 + d[5] * r2 + d[6] * r4 + d[7] * r4 * r2
    radial = num / den
    d_num = d[0] + 2 * d[1] * r2 + 3 * d[4] * r4
    d_den = d[5] + 2 * d[6] * r2 + 3 * d[7] * r4
    d_radial = (d_num * den - num * d_den) / (den * den)  # d radial / d r2
    p1, p2, s1, s2, s3, s4 = d[2], d[3], d[8], d[9], d[10], d[11]
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x) + s1 * r2 + s2 * r4
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y + s3 * r2 + s4 * r4
    dxd_dx = radial + 2 * x * x * d_radial + 2 * p1 * y + 6 * p2 * x + 2 * s1 * x + 4 * s2 * r2 * x
    dxd_dy = 2 * x * y * d_radial + 2 * p1 * x + 2 * p2 * y + 2 * s1 * y + 4 * s2 * r2 * y
    dyd_dx = 2 * x * y * d_radial + 2 * p1 * x + 2 * p2 * y + 2 * s3 * x + 4 * s4 * r2 * x
    dyd_dy = radial + 2 * y * y * d_radial + 6 * p1 * y + 2 * p2 * x + 2 * s3 * y + 4 * s4 * r2 * y
    uv = np.stack([k[0, 0] * xd + k[0, 1] * yd + k[0, 2], k[1, 1] * yd + k[1, 2]], axis=1)
    # d(x, y)/d(point): [[1/z, 0, -x/z], [0, 1/z, -y/z]]
    inv_z = 1.0 / z
    jac = np.zeros((len(p), 2, 3))
    du_dx = k[0, 0] * dxd_dx + k[0, 1] * dyd_dx
    du_dy = k[0, 0] * dxd_dy + k[0, 1] * dyd_dy
    dv_dx = k[1, 1] * dyd_dx
    dv_dy = k[1, 1] * dyd_dy
    jac[:, 0, 0] = du_dx * inv_z
    jac[:, 0, 1] = du_dy * inv_z
    jac[:, 0, 2] = -(du_dx * x + du_dy * y) * inv_z
    jac[:, 1, 0] = dv_dx * inv_z
    jac[:, 1, 1] = dv_dy * inv_z
    jac[:, 1, 2] = -(dv_dx * x + dv_dy * y) * inv_z
    return uv, jac
