"""Rigid transforms, rotations, quaternions and dual quaternions (numpy only).

Conventions (see docs/conventions.md):

* A transform is a 4x4 homogeneous matrix named ``<src>2<dst>``: ``gripper2base``
  maps points given in the gripper frame into the base frame,
  ``p_base = gripper2base @ p_gripper``. Inner names match when chaining:
  ``cam2base = gripper2base @ cam2gripper``.
* Units are SI: metres and radians.
* Quaternions are Hamilton, scalar first: ``(w, x, y, z)`` (scipy's ``Rotation`` and
  ROS use ``(x, y, z, w)``). The conversions here are plain numpy: they are batched,
  cross-checked against scipy in the tests, and keep scipy's 0.35 s import off the
  command line's start-up.
* A unit dual quaternion is an array of shape (8,):
  ``(qw, qx, qy, qz, dw, dx, dy, dz)`` with real part ``q`` (the rotation) and dual
  part ``q' = 1/2 t q`` (Daniilidis 1999, section 2), ``t = (0, tx, ty, tz)``.
* Roll-pitch-yaw is the fixed-axis (extrinsic) x-y-z sequence used by ROS and URDF:
  ``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]


def check_transform(a2b: ArrayLike, name: str = "transform", atol: float = 1e-6) -> Array:
    """Return ``a2b`` as a float (4, 4) array after checking it is a rigid transform.

    ``atol`` is the orthonormality tolerance of the rotation block (:func:`check_rotation`).

    Raises
    ------
    ValueError
        If the shape is not (4, 4), a value is not finite, the last row is not
        (0, 0, 0, 1) or the rotation block is not orthonormal with determinant +1.
    """
    arr = np.asarray(a2b, dtype=float)
    if arr.shape != (4, 4):
        raise ValueError(f"Expected {name} with shape (4, 4), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} contains NaN or infinite values")
    if not np.allclose(arr[3], [0.0, 0.0, 0.0, 1.0], atol=1e-9):
        raise ValueError(f"{name}: last row must be [0, 0, 0, 1], got {arr[3].tolist()}")
    check_rotation(arr[:3, :3], name=f"{name} rotation", atol=atol)
    return arr


def check_rotation(rotation: ArrayLike, name: str = "rotation", atol: float = 1e-6) -> Array:
    """Return ``rotation`` as a (3, 3) array after checking it is in SO(3).

    Entries beyond 1 (or NaN) are refused before ``R @ R.T`` is formed, which could overflow.
    """
    arr = np.asarray(rotation, dtype=float)
    if arr.shape != (3, 3):
        raise ValueError(f"Expected {name} with shape (3, 3), got {arr.shape}")
    largest = float(np.abs(arr).max())
    if not largest <= 1.0 + atol:
        raise ValueError(f"{name} is not a rotation matrix (an entry of magnitude {largest:.6g}, beyond 1)")
    err = np.abs(arr @ arr.T - np.eye(3)).max()
    if err > atol or np.linalg.det(arr) < 0:
        raise ValueError(f"{name} is not a rotation matrix (orthonormality error {err:.2e}, "
                         f"determinant {np.linalg.det(arr):.6f})")
    return arr


def _check_vector(v: ArrayLike, size: int, name: str) -> Array:
    arr = np.asarray(v, dtype=float)
    if arr.shape != (size,):
        raise ValueError(f"Expected {name} with shape ({size},), got {arr.shape}")
    return arr


def transform_from_rotation_translation(rotation: ArrayLike, translation: ArrayLike) -> Array:
    """4x4 transform from a (3, 3) rotation matrix and a (3,) translation (metres)."""
    out = np.eye(4)
    out[:3, :3] = np.asarray(rotation, dtype=float)
    out[:3, 3] = _check_vector(translation, 3, "translation")
    return out


def stack_transforms(rotations: ArrayLike, translations_m: ArrayLike) -> Array:
    """Transforms (..., 4, 4) from rotation matrices (..., 3, 3) and translations (..., 3), metres."""
    rot = np.asarray(rotations, dtype=float)
    out = np.zeros(rot.shape[:-2] + (4, 4))
    out[..., :3, :3] = rot
    out[..., :3, 3] = translations_m
    out[..., 3, 3] = 1.0
    return out


def invert_transform(a2b: ArrayLike) -> Array:
    """Return ``b2a`` for a rigid ``a2b`` (exact inverse using R^T)."""
    arr = np.asarray(a2b, dtype=float)
    rot_t = arr[..., :3, :3].swapaxes(-1, -2)
    return stack_transforms(rot_t, -np.einsum("...ij,...j->...i", rot_t, arr[..., :3, 3]))


def skew(v: ArrayLike) -> Array:
    """Cross-product matrices ``[v]x`` of vectors (3,) or (..., 3): ``skew(v) @ w == cross(v, w)``."""
    v = np.asarray(v, dtype=float)
    out = np.zeros(v.shape[:-1] + (9,))
    out[..., _SKEW_ENTRIES] = v[..., _SKEW_COMPONENTS] * _SKEW_SIGNS  # one scatter of the six entries
    return out.reshape(v.shape[:-1] + (3, 3))


#: ``skew``'s six non-zero entries (flat row-major indices), the components of v they hold and their signs.
_SKEW_ENTRIES = np.array([1, 2, 3, 5, 6, 7])
_SKEW_COMPONENTS = np.array([2, 1, 2, 0, 1, 0])
_SKEW_SIGNS = np.array([-1.0, 1.0, 1.0, -1.0, -1.0, 1.0])


def rotation_from_rotvec(rotvec: ArrayLike) -> Array:
    """(3, 3) rotation matrix (or (N, 3, 3)) from a rotation vector (axis * angle, radians).

    Rodrigues' formula ``R = I + a [v]x + b [v]x^2`` with ``a = sin(t)/t``,
    ``b = (1 - cos t)/t^2``, both by their Taylor series near t = 0.
    """
    v = np.asarray(rotvec, dtype=float)
    if v.shape[-1] != 3:
        raise ValueError(f"Expected rotation vector with shape (3,) or (N, 3), got {v.shape}")
    t = np.sqrt(np.add.reduce(v * v, axis=-1))[..., None, None]  # np.linalg.norm's own sum
    small = t < 1e-4
    t2 = t * t
    # each branch only where some angle takes it (both through np.where otherwise: the same numbers)
    if small.all():
        a = 1.0 - t2 / 6.0 + t2 * t2 / 120.0
        b = 0.5 - t2 / 24.0 + t2 * t2 / 720.0
    elif not small.any():
        a = np.sin(t) / t
        b = (1.0 - np.cos(t)) / (t * t)
    else:
        safe = np.where(small, 1.0, t)
        a = np.where(small, 1.0 - t2 / 6.0 + t2 * t2 / 120.0, np.sin(safe) / safe)
        b = np.where(small, 0.5 - t2 / 24.0 + t2 * t2 / 720.0, (1.0 - np.cos(safe)) / (safe * safe))
    k = skew(v)
    out = a * k + b * (k @ k)
    out[..., _DIAGONAL, _DIAGONAL] += 1.0  # + I (a k has zeros there: the same sums as I + a k + b k^2)
    return out


#: Shepperd's candidates as indices into the ten numbers of :func:`quaternion_wxyz_from_rotation`:
#: row i (largest diagonal entry i, or 3: the trace) lists where its (w, x, y, z) come from.
_SHEPPERD_PIECES = np.array([[0, 6, 3, 4], [1, 3, 7, 5], [2, 4, 5, 8], [9, 0, 1, 2]])


#: The diagonal of (..., 3, 3) matrices, for ``m[..., _DIAGONAL, _DIAGONAL]``.
_DIAGONAL = np.arange(3)


def quaternion_wxyz_from_rotation(rotation: ArrayLike) -> Array:
    """Unit quaternion ``(w, x, y, z)`` with ``w >= 0`` of a rotation matrix ((3, 3) or (N, 3, 3)).

    Shepperd's method: the quaternion is built from the largest of the trace and the
    diagonal entries, which keeps it accurate for every rotation.
    """
    r = np.asarray(rotation, dtype=float)
    if r.shape[-2:] != (3, 3):
        raise ValueError(f"Expected rotation with shape (3, 3) or (N, 3, 3), got {r.shape}")
    m = r.reshape(-1, 9)
    m00, m01, m02, m10, m11, m12, m20, m21, m22 = m.T
    tr = m00 + m11 + m22
    choice = np.argmax(np.stack([m00, m11, m22, tr], axis=1), axis=1)
    # every candidate's four components from ten numbers, then each row's pick (no loop)
    pieces = np.stack([m21 - m12, m02 - m20, m10 - m01, m01 + m10, m02 + m20, m12 + m21,
                       1.0 - tr + 2.0 * m00, 1.0 - tr + 2.0 * m11, 1.0 - tr + 2.0 * m22, 1.0 + tr], axis=1)
    q = np.take_along_axis(pieces, _SHEPPERD_PIECES[choice], axis=1)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q *= np.where(q[:, :1] < 0, -1.0, 1.0)
    return q.reshape(r.shape[:-2] + (4,))


def rotvec_from_rotation(rotation: ArrayLike) -> Array:
    """Rotation vector (axis * angle, radians, angle in [0, pi]) of a rotation matrix ((3, 3) or (N, 3, 3))."""
    q = quaternion_wxyz_from_rotation(rotation)
    w, v = q[..., 0], q[..., 1:]
    s = np.linalg.norm(v, axis=-1)
    angle = 2.0 * np.arctan2(s, w)
    small = angle < 1e-3
    safe_s = np.where(small, 1.0, s)
    # angle / sin(angle / 2), by its Taylor series near 0
    scale = np.where(small, 2.0 + angle**2 / 12.0 + 7.0 * angle**4 / 2880.0, angle / safe_s)
    return v * scale[..., None]


def rotation_from_quaternion_wxyz(q_wxyz: ArrayLike) -> Array:
    """Rotation matrix of a quaternion ``(w, x, y, z)`` ((4,) or (N, 4)); it is normalised first."""
    q = np.asarray(q_wxyz, dtype=float)
    if q.shape[-1] != 4:
        raise ValueError(f"Expected quaternion with shape (4,), got {q.shape}")
    norm = np.linalg.norm(q, axis=-1, keepdims=True)
    if np.any(norm < 1e-12) or not np.all(np.isfinite(q)):
        raise ValueError("quaternion has zero or non-finite norm")
    w, x, y, z = _components(q / norm)
    xx, yy, zz, xy, xz, yz, wx, wy, wz = x * x, y * y, z * z, x * y, x * z, y * z, x * w, y * w, z * w
    return _assemble([1 - 2 * (yy + zz), 2 * (xy - wz), 2 * (xz + wy),
                      2 * (xy + wz), 1 - 2 * (xx + zz), 2 * (yz - wx),
                      2 * (xz - wy), 2 * (yz + wx), 1 - 2 * (xx + yy)], (3, 3))


def _components(a: Array) -> list[Any]:
    """The components of vectors (..., k) along the last axis: (...) arrays, or floats for one vector.

    One vector's arithmetic in Python floats is the same IEEE arithmetic as numpy's (``+ - * /``),
    without a numpy call per operation.
    """
    return a.tolist() if a.ndim == 1 else [a[..., i] for i in range(a.shape[-1])]


def _assemble(entries: list[Any], tail: tuple[int, ...]) -> Array:
    """Entries from :func:`_components`' arithmetic, all floats or all (...) arrays, as one (..., *tail) array."""
    if isinstance(entries[0], float):
        return np.array(entries).reshape(tail)
    return np.stack(entries, axis=-1).reshape(entries[0].shape + tail)


def rpy_from_rotation(rotation: ArrayLike) -> Array:
    """Fixed-axis roll, pitch, yaw (radians): ``R = Rz(yaw) Ry(pitch) Rx(roll)``, pitch in [-pi/2, pi/2].

    At pitch = +-90 degrees (gimbal lock) roll and yaw are not separable: yaw is set
    to 0 and roll carries the whole rotation about the vertical.
    """
    r = np.asarray(rotation, dtype=float)
    pitch = np.arcsin(np.clip(-r[..., 2, 0], -1.0, 1.0))
    cos_p = np.hypot(r[..., 0, 0], r[..., 1, 0])
    locked = cos_p < 1e-9
    roll = np.where(locked, np.arctan2(-np.sign(r[..., 2, 0]) * r[..., 0, 1], r[..., 1, 1]),
                    np.arctan2(r[..., 2, 1], r[..., 2, 2]))
    yaw = np.where(locked, 0.0, np.arctan2(r[..., 1, 0], r[..., 0, 0]))
    return np.stack([roll, pitch, yaw], axis=-1)


def rotation_from_rpy(rpy: ArrayLike) -> Array:
    """Rotation matrix ((3, 3) or (N, 3, 3)) from fixed-axis roll, pitch, yaw (radians), ROS/URDF convention."""
    a = np.asarray(rpy, dtype=float)
    cr, sr = np.cos(a[..., 0]), np.sin(a[..., 0])
    cp, sp = np.cos(a[..., 1]), np.sin(a[..., 1])
    cy, sy = np.cos(a[..., 2]), np.sin(a[..., 2])
    out = np.empty(a.shape[:-1] + (3, 3))
    out[..., 0, 0] = cy * cp
    out[..., 0, 1] = cy * sp * sr - sy * cr
    out[..., 0, 2] = cy * sp * cr + sy * sr
    out[..., 1, 0] = sy * cp
    out[..., 1, 1] = sy * sp * sr + cy * cr
    out[..., 1, 2] = sy * sp * cr - cy * sr
    out[..., 2, 0] = -sp
    out[..., 2, 1] = cp * sr
    out[..., 2, 2] = cp * cr
    return out


def transform_from_pose_rotvec(pose: ArrayLike) -> Array:
    """(4, 4) or (N, 4, 4) transforms of UR poses (6,) or (N, 6) ``(x, y, z, rx, ry, rz)``: metres, rotation vector."""
    p = np.asarray(pose, dtype=float)
    if p.shape[-1] != 6:
        raise ValueError(f"Expected pose with shape (6,) or (N, 6), got {p.shape}")
    return stack_transforms(rotation_from_rotvec(p[..., 3:]), p[..., :3])


def pose_rotvec_from_transform(a2b: ArrayLike) -> Array:
    """UR-style pose ``(x, y, z, rx, ry, rz)`` (metres, rotation vector) of a 4x4 transform."""
    arr = np.asarray(a2b, dtype=float)
    rv = rotvec_from_rotation(arr[..., :3, :3])
    return np.concatenate([arr[..., :3, 3], rv], axis=-1)


def rotation_angle(rotation: ArrayLike) -> Array | float:
    """Rotation angle in radians, in [0, pi], of one or more rotation matrices."""
    r = np.asarray(rotation, dtype=float)
    cos = (np.trace(r, axis1=-2, axis2=-1) - 1.0) / 2.0
    sin = np.linalg.norm(
        np.stack([r[..., 2, 1] - r[..., 1, 2], r[..., 0, 2] - r[..., 2, 0], r[..., 1, 0] - r[..., 0, 1]], -1), axis=-1
    ) / 2.0
    return np.arctan2(sin, np.clip(cos, -1.0, 1.0))


def transform_difference(a2b: ArrayLike, c2b: ArrayLike) -> tuple[float, float]:
    """Distance between two transforms: (translation distance in metres, angle in radians)."""
    x = np.asarray(a2b, dtype=float)
    y = np.asarray(c2b, dtype=float)
    dt = float(np.linalg.norm(x[:3, 3] - y[:3, 3]))
    dr = float(rotation_angle(x[:3, :3].T @ y[:3, :3]))
    return dt, dr


def quaternions_equal(q1_wxyz: ArrayLike, q2_wxyz: ArrayLike, atol: float = 1e-9) -> bool:
    """True when two quaternions represent the same rotation (q and -q are equal)."""
    a = np.asarray(q1_wxyz, dtype=float)
    b = np.asarray(q2_wxyz, dtype=float)
    return bool(np.allclose(a, b, atol=atol) or np.allclose(a, -b, atol=atol))


def mean_transform(a2b: ArrayLike, weights: ArrayLike | None = None) -> Array:
    """Mean of N transforms (N, 4, 4): chordal L2 mean rotation, arithmetic mean translation.

    Sets of them (..., N, 4, 4) give their means (..., 4, 4), one batched SVD for all.
    ``weights`` (..., N), e.g. a mask of the members of each set, weigh each transform
    (a set's weights must not all be zero).
    """
    arr = np.asarray(a2b, dtype=float)
    if weights is None:
        rot_sum, translation = arr[..., :3, :3].sum(axis=-3), arr[..., :3, 3].mean(axis=-2)
    else:
        w = np.asarray(weights, dtype=float)
        rot_sum = np.einsum("...n,...nij->...ij", w, arr[..., :3, :3])
        translation = np.einsum("...n,...ni->...i", w, arr[..., :3, 3]) / w.sum(axis=-1)[..., None]
    u, _, vt = np.linalg.svd(rot_sum)
    flip = np.ones(u.shape[:-1])  # diag(1, 1, det) of the nearest rotation, as (..., 3)
    flip[..., 2] = np.sign(np.linalg.det(u @ vt))
    rot = (u * flip[..., None, :]) @ vt
    if arr.ndim == 3:
        return transform_from_rotation_translation(rot, translation)
    return stack_transforms(rot, translation)


def quaternion_multiply(p_wxyz: ArrayLike, q_wxyz: ArrayLike) -> Array:
    """Hamilton product ``p q`` of quaternions ``(w, x, y, z)`` (broadcasts over leading axes)."""
    p = np.asarray(p_wxyz, dtype=float)
    q = np.asarray(q_wxyz, dtype=float)
    if p.shape[-1:] != (4,) or q.shape[-1:] != (4,):
        raise ValueError(f"Expected quaternions with shape (..., 4), got {p.shape} and {q.shape}")
    pw, px, py, pz = _components(p)
    qw, qx, qy, qz = _components(q)
    # w = pw qw - pv . qv, v = pw qv + qw pv + pv x qv (the cross product's terms as np.cross orders them)
    return _assemble([pw * qw - (px * qx + py * qy + pz * qz),
                      pw * qx + qw * px + (py * qz - pz * qy),
                      pw * qy + qw * py + (pz * qx - px * qz),
                      pw * qz + qw * pz + (px * qy - py * qx)], (4,))


def quaternion_conjugate(q_wxyz: ArrayLike) -> Array:
    """Conjugate ``(w, -x, -y, -z)`` of a quaternion ``(w, x, y, z)``."""
    q = np.array(q_wxyz, dtype=float)
    q[..., 1:] *= -1.0
    return q


def dual_quaternion_from_transform(a2b: ArrayLike) -> Array:
    """Unit dual quaternion of a rigid transform.

    Parameters
    ----------
    a2b : array-like, shape (4, 4) or (N, 4, 4)

    Returns
    -------
    dq : ndarray, shape (8,) or (N, 8)
        ``(qw, qx, qy, qz, dw, dx, dy, dz)``: real part ``q`` = rotation quaternion
        with ``qw >= 0``, dual part ``q' = 1/2 (0, t) q`` (paper eq. 12).
    """
    arr = np.asarray(a2b, dtype=float)
    q = quaternion_wxyz_from_rotation(arr[..., :3, :3])
    t = np.concatenate([np.zeros(arr.shape[:-2] + (1,)), arr[..., :3, 3]], axis=-1)
    d = 0.5 * quaternion_multiply(t, q)
    return np.concatenate([q, d], axis=-1)


def transform_from_dual_quaternion(dq: ArrayLike) -> Array:
    """Rigid transform (4, 4) of a unit dual quaternion ``(qw, qx, qy, qz, dw, dx, dy, dz)``.

    The translation is recovered as ``t = 2 q' conj(q)`` (paper, section 2).
    """
    arr = np.asarray(dq, dtype=float)
    if arr.shape[-1] != 8:
        raise ValueError(f"Expected dual quaternion with shape (8,), got {arr.shape}")
    q, d = arr[..., :4], arr[..., 4:]
    t = 2.0 * quaternion_multiply(d, quaternion_conjugate(q))
    return stack_transforms(rotation_from_quaternion_wxyz(q), t[..., 1:])


def screw_parameters(a2b: ArrayLike) -> tuple[float, float]:
    """Rotation angle (radians) and pitch (translation along the screw axis, metres).

    These two numbers are invariant under a change of frame (screw congruence,
    paper eq. 15), so a camera motion and its robot motion must share them.
    """
    arr = np.asarray(a2b, dtype=float)
    rv = rotvec_from_rotation(arr[:3, :3])
    angle = float(np.linalg.norm(rv))
    if angle < 1e-12:
        return 0.0, float(np.linalg.norm(arr[:3, 3]))
    return angle, float(arr[:3, 3] @ (rv / angle))
