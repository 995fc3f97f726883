"""Forward and inverse kinematics of a Universal Robots UR5e, standard library only.

Used by the RTDE emulator's controlled arm (``controller.py``), so like the emulator it
runs with any Python >= 3.10 and needs no numpy.

Conventions
-----------
Standard Denavit-Hartenberg parameters, as Universal Robots publishes them: the
transform from frame ``i-1`` to frame ``i`` is ``Rz(q_i) Tz(d_i) Tx(a_i) Rx(alpha_i)``;
joint ``i`` turns about the z axis of frame ``i-1``. Frame 0 is the robot ``base``,
frame 6 the tool flange. Poses are UR style ``[x, y, z, rx, ry, rz]``: position in
metres and a rotation vector (axis times angle, radians), here always the pose of the
TCP in the base frame (``tcp2base``). A TCP offset is the pose of the TCP in the flange
frame (``tcp2flange``, what PolyScope calls the TCP), so
``tcp2base = flange2base(q) @ tcp2flange``. Rotation vectors returned here have their
angle in [0, pi].

Transforms are 3x4 matrices stored as tuples of three row tuples
``((r00, r01, r02, x), (r10, r11, r12, y), (r20, r21, r22, z))``; the implied last
row is (0, 0, 0, 1).

Inverse kinematics
------------------
:func:`inverse_kinematics` is analytic (Hawkins, "Analytic inverse kinematics for the
Universal Robots UR-5/UR-10 arms", 2013): up to 8 solutions (shoulder left/right,
wrist up/down, elbow up/down), each polished by Newton steps to the requested
tolerance (1e-10 m / 1e-10 rad by default) and mapped into the joint range
|q_i| <= 2 pi by adding multiples of 2 pi, choosing the representative closest to
``qnear``; the solution closest to ``qnear`` (Euclidean in joint space) wins, as the
controller's ``get_inverse_kin`` does. At the wrist singularity (sin q5 = 0) q6 is
free and taken from ``qnear``. :func:`track_inverse_kinematics` is the numerical
Newton / damped-least-squares iteration from a seed, for following a path in small
steps. Both return None when there is no solution (out of reach, outside the joint
range, or no convergence).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

Matrix34 = tuple[tuple[float, float, float, float], tuple[float, float, float, float],
                 tuple[float, float, float, float]]
Pose = tuple[float, float, float, float, float, float]

JOINT_LIMIT = 2.0 * math.pi  # |q_i| <= 2 pi on every UR joint
DEFAULT_POSITION_ERROR = 1e-10  # metres
DEFAULT_ORIENTATION_ERROR = 1e-10  # radians


@dataclass(frozen=True)
class DHParameters:
    """Standard Denavit-Hartenberg parameters of a 6-joint arm.

    Attributes
    ----------
    d, a : tuple of 6 floats
        Link offsets and lengths, metres.
    alpha : tuple of 6 floats
        Link twists, radians.
    """

    d: tuple[float, ...]
    a: tuple[float, ...]
    alpha: tuple[float, ...]


UR5E = DHParameters(
    d=(0.1625, 0.0, 0.0, 0.1333, 0.0997, 0.0996),
    a=(0.0, -0.425, -0.3922, 0.0, 0.0, 0.0),
    alpha=(math.pi / 2, 0.0, 0.0, math.pi / 2, -math.pi / 2, 0.0),
)

IDENTITY: Matrix34 = ((1.0, 0.0, 0.0, 0.0), (0.0, 1.0, 0.0, 0.0), (0.0, 0.0, 1.0, 0.0))


# --------------------------------------------------------------------------------------
# Rotations and transforms
# --------------------------------------------------------------------------------------


def matrix_from_rotvec(rotvec: Sequence[float]) -> tuple[tuple[float, float, float], ...]:
    """Rotation matrix (3 row tuples) of a rotation vector (radians), by Rodrigues' formula."""
    rx, ry, rz = (float(v) for v in rotvec)
    angle = math.sqrt(rx * rx + ry * ry + rz * rz)
    if angle < 1e-12:  # first order: I + [r]x
        return ((1.0, -rz, ry), (rz, 1.0, -rx), (-ry, rx, 1.0))
    x, y, z = rx / angle, ry / angle, rz / angle
    c, s = math.cos(angle), math.sin(angle)
    t = 1.0 - c
    return (
        (c + x * x * t, x * y * t - z * s, x * z * t + y * s),
        (y * x * t + z * s, c + y * y * t, y * z * t - x * s),
        (z * x * t - y * s, z * y * t + x * s, c + z * z * t),
    )


def quaternion_from_matrix(rotation: Sequence[Sequence[float]]) -> tuple[float, float, float, float]:
    """Unit quaternion (w, x, y, z) with w >= 0 of a rotation matrix (Shepperd's method)."""
    (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = (tuple(row[:3]) for row in rotation)
    trace = m00 + m11 + m22
    if trace >= max(m00, m11, m22):
        s = 2.0 * math.sqrt(max(1.0 + trace, 0.0))
        w, x, y, z = 0.25 * s, (m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s
    elif m00 >= m11 and m00 >= m22:
        s = 2.0 * math.sqrt(max(1.0 + m00 - m11 - m22, 0.0))
        w, x, y, z = (m21 - m12) / s, 0.25 * s, (m01 + m10) / s, (m02 + m20) / s
    elif m11 >= m22:
        s = 2.0 * math.sqrt(max(1.0 + m11 - m00 - m22, 0.0))
        w, x, y, z = (m02 - m20) / s, (m01 + m10) / s, 0.25 * s, (m12 + m21) / s
    else:
        s = 2.0 * math.sqrt(max(1.0 + m22 - m00 - m11, 0.0))
        w, x, y, z = (m10 - m01) / s, (m02 + m20) / s, (m12 + m21) / s, 0.25 * s
    norm = math.sqrt(w * w + x * x + y * y + z * z)
    if w < 0.0:
        norm = -norm
    return (w / norm, x / norm, y / norm, z / norm)


def rotvec_from_quaternion(quaternion: Sequence[float]) -> tuple[float, float, float]:
    """Rotation vector (radians, angle in [0, pi]) of a unit quaternion (w, x, y, z)."""
    w, x, y, z = (float(v) for v in quaternion)
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    sin_half = math.sqrt(x * x + y * y + z * z)
    if sin_half < 1e-12:
        return (2.0 * x, 2.0 * y, 2.0 * z)
    scale = 2.0 * math.atan2(sin_half, w) / sin_half
    return (x * scale, y * scale, z * scale)


def rotvec_from_matrix(rotation: Sequence[Sequence[float]]) -> tuple[float, float, float]:
    """Rotation vector (radians, angle in [0, pi]) of a rotation matrix."""
    return rotvec_from_quaternion(quaternion_from_matrix(rotation))


def matrix_from_pose(pose: Sequence[float]) -> Matrix34:
    """3x4 transform of a UR pose [x, y, z, rx, ry, rz] (metres, rotation vector in radians)."""
    if len(pose) != 6:
        raise ValueError(f"Expected a pose of 6 numbers [x, y, z, rx, ry, rz], got {len(pose)}")
    r = matrix_from_rotvec(pose[3:])
    return ((r[0][0], r[0][1], r[0][2], float(pose[0])),
            (r[1][0], r[1][1], r[1][2], float(pose[1])),
            (r[2][0], r[2][1], r[2][2], float(pose[2])))


def pose_from_matrix(transform: Matrix34) -> Pose:
    """UR pose [x, y, z, rx, ry, rz] of a 3x4 transform; rotation angle in [0, pi]."""
    rx, ry, rz = rotvec_from_matrix(transform)
    return (transform[0][3], transform[1][3], transform[2][3], rx, ry, rz)


def compose(a: Matrix34, b: Matrix34) -> Matrix34:
    """Product a @ b of two 3x4 rigid transforms."""
    a0, a1, a2 = a
    rows = []
    for row in (a0, a1, a2):
        r0, r1, r2, t = row
        rows.append((
            r0 * b[0][0] + r1 * b[1][0] + r2 * b[2][0],
            r0 * b[0][1] + r1 * b[1][1] + r2 * b[2][1],
            r0 * b[0][2] + r1 * b[1][2] + r2 * b[2][2],
            r0 * b[0][3] + r1 * b[1][3] + r2 * b[2][3] + t,
        ))
    return (rows[0], rows[1], rows[2])


def invert(transform: Matrix34) -> Matrix34:
    """Inverse of a 3x4 rigid transform."""
    (r00, r01, r02, x), (r10, r11, r12, y), (r20, r21, r22, z) = transform
    return (
        (r00, r10, r20, -(r00 * x + r10 * y + r20 * z)),
        (r01, r11, r21, -(r01 * x + r11 * y + r21 * z)),
        (r02, r12, r22, -(r02 * x + r12 * y + r22 * z)),
    )


def rotation_error(target: Matrix34, current: Matrix34) -> tuple[float, float, float]:
    """Rotation vector (base frame) of ``target_R @ current_R^T``: the rotation still to go."""
    rows = []
    for i in range(3):
        rows.append(tuple(sum(target[i][k] * current[j][k] for k in range(3)) for j in range(3)))
    return rotvec_from_matrix(rows)


# --------------------------------------------------------------------------------------
# Forward kinematics
# --------------------------------------------------------------------------------------


def dh_transform(theta: float, d: float, a: float, alpha: float) -> Matrix34:
    """Transform from frame i-1 to frame i: Rz(theta) Tz(d) Tx(a) Rx(alpha)."""
    ct, st = math.cos(theta), math.sin(theta)
    ca, sa = math.cos(alpha), math.sin(alpha)
    return ((ct, -st * ca, st * sa, a * ct),
            (st, ct * ca, -ct * sa, a * st),
            (0.0, sa, ca, d))


def joint_frames(q: Sequence[float], dh: DHParameters = UR5E) -> list[Matrix34]:
    """Frames 1..6 in the base frame for joint angles ``q`` (radians); the last is the flange."""
    frames = []
    current = IDENTITY
    for i in range(6):
        current = compose(current, dh_transform(q[i], dh.d[i], dh.a[i], dh.alpha[i]))
        frames.append(current)
    return frames


def flange2base_matrix(q: Sequence[float], dh: DHParameters = UR5E) -> Matrix34:
    """3x4 pose of the tool flange in the base frame."""
    return joint_frames(q, dh)[-1]


def tcp2base_matrix(q: Sequence[float], tcp_offset: Sequence[float] | None = None,
                    dh: DHParameters = UR5E) -> Matrix34:
    """3x4 pose of the TCP in the base frame; ``tcp_offset`` is tcp2flange (UR pose)."""
    flange = flange2base_matrix(q, dh)
    if tcp_offset is None or not any(tcp_offset):
        return flange
    return compose(flange, matrix_from_pose(tcp_offset))


def forward_kinematics(q: Sequence[float], tcp_offset: Sequence[float] | None = None,
                       dh: DHParameters = UR5E) -> Pose:
    """TCP pose in the base frame.

    Parameters
    ----------
    q : sequence of 6 floats
        Joint angles, radians.
    tcp_offset : sequence of 6 floats, optional
        TCP in the flange frame (tcp2flange), UR pose; default: the flange itself.

    Returns
    -------
    tuple of 6 floats
        tcp2base [x, y, z, rx, ry, rz]: metres and a rotation vector with angle in [0, pi].
    """
    if len(q) != 6:
        raise ValueError(f"Expected 6 joint angles, got {len(q)}")
    return pose_from_matrix(tcp2base_matrix(q, tcp_offset, dh))


def jacobian(q: Sequence[float], tcp_offset: Sequence[float] | None = None,
             dh: DHParameters = UR5E) -> list[list[float]]:
    """Geometric Jacobian of the TCP: (6, 6) rows (vx, vy, vz, wx, wy, wz) in the base frame.

    Column i maps the speed of joint i (rad/s) to the TCP's linear velocity (m/s) and
    angular velocity (rad/s), both in the base frame.
    """
    frames = joint_frames(q, dh)
    tcp = frames[-1] if tcp_offset is None or not any(tcp_offset) else \
        compose(frames[-1], matrix_from_pose(tcp_offset))
    px, py, pz = tcp[0][3], tcp[1][3], tcp[2][3]
    columns = []
    for i in range(6):
        if i == 0:
            ax, ay, az, ox, oy, oz = 0.0, 0.0, 1.0, 0.0, 0.0, 0.0
        else:
            f = frames[i - 1]
            ax, ay, az, ox, oy, oz = f[0][2], f[1][2], f[2][2], f[0][3], f[1][3], f[2][3]
        dx, dy, dz = px - ox, py - oy, pz - oz
        columns.append((ay * dz - az * dy, az * dx - ax * dz, ax * dy - ay * dx, ax, ay, az))
    return [[columns[j][i] for j in range(6)] for i in range(6)]


def joint_to_tcp_speed(q: Sequence[float], qd: Sequence[float],
                       tcp_offset: Sequence[float] | None = None,
                       dh: DHParameters = UR5E) -> tuple[float, ...]:
    """TCP speed (vx, vy, vz in m/s, wx, wy, wz in rad/s, base frame) for joint speeds ``qd``."""
    rows = jacobian(q, tcp_offset, dh)
    return tuple(sum(row[j] * qd[j] for j in range(6)) for row in rows)


# --------------------------------------------------------------------------------------
# Linear algebra (6x6, pure Python)
# --------------------------------------------------------------------------------------


def solve_linear(matrix: Sequence[Sequence[float]], rhs: Sequence[float]) -> list[float] | None:
    """Solve ``matrix @ x = rhs`` by Gaussian elimination with partial pivoting; None if singular."""
    n = len(rhs)
    rows = [list(matrix[i]) + [rhs[i]] for i in range(n)]
    scale = max((abs(v) for row in matrix for v in row), default=0.0)
    if scale == 0.0:
        return None
    for col in range(n):
        pivot = max(range(col, n), key=lambda r: abs(rows[r][col]))
        if abs(rows[pivot][col]) <= 1e-14 * scale:
            return None
        rows[col], rows[pivot] = rows[pivot], rows[col]
        p = rows[col]
        inv = 1.0 / p[col]
        for r in range(col + 1, n):
            factor = rows[r][col] * inv
            if factor != 0.0:
                row = rows[r]
                for c in range(col, n + 1):
                    row[c] -= factor * p[c]
    x = [0.0] * n
    for i in range(n - 1, -1, -1):
        x[i] = (rows[i][n] - sum(rows[i][j] * x[j] for j in range(i + 1, n))) / rows[i][i]
    return x


def damped_least_squares(jac: Sequence[Sequence[float]], error: Sequence[float],
                         damping: float) -> list[float] | None:
    """Joint step ``J^T (J J^T + damping^2 I)^-1 error`` (plain ``J^-1 error`` for damping 0)."""
    if damping == 0.0:
        return solve_linear(jac, error)
    n = len(error)
    jjt = [[sum(jac[i][k] * jac[j][k] for k in range(n)) + (damping * damping if i == j else 0.0)
            for j in range(n)] for i in range(n)]
    y = solve_linear(jjt, error)
    if y is None:
        return None
    return [sum(jac[k][i] * y[k] for k in range(n)) for i in range(n)]


# --------------------------------------------------------------------------------------
# Inverse kinematics
# --------------------------------------------------------------------------------------


def _pose_error(target: Matrix34, q: Sequence[float], tcp_offset: Sequence[float] | None,
                dh: DHParameters) -> tuple[list[float], float, float]:
    current = tcp2base_matrix(q, tcp_offset, dh)
    dp = [target[i][3] - current[i][3] for i in range(3)]
    dr = list(rotation_error(target, current))
    return (dp + dr, math.sqrt(sum(v * v for v in dp)), math.sqrt(sum(v * v for v in dr)))


def _within_limits(q: Sequence[float]) -> bool:
    return all(abs(v) <= JOINT_LIMIT for v in q)


def track_inverse_kinematics(tcp2base: Sequence[float] | Matrix34, seed: Sequence[float],
                             tcp_offset: Sequence[float] | None = None,
                             max_position_error: float = DEFAULT_POSITION_ERROR,
                             max_orientation_error: float = DEFAULT_ORIENTATION_ERROR,
                             max_iterations: int = 60, dh: DHParameters = UR5E,
                             ) -> tuple[float, ...] | None:
    """Joint angles reaching ``tcp2base`` by Newton / Levenberg-Marquardt steps from ``seed``.

    Converges to the solution the seed lies in the basin of, which for a seed close to
    the answer (path tracking) is the nearby one.

    Parameters
    ----------
    tcp2base : sequence of 6 floats or 3x4 transform
        Target TCP pose in the base frame.
    seed : sequence of 6 floats
        Start of the iteration, radians.
    tcp_offset : sequence of 6 floats, optional
        tcp2flange, UR pose.
    max_position_error, max_orientation_error : float
        Tolerances, metres and radians.

    Returns
    -------
    tuple of 6 floats or None
        Joint angles, or None without convergence or outside |q_i| <= 2 pi.
    """
    target = tcp2base if isinstance(tcp2base[0], tuple) else matrix_from_pose(tcp2base)  # type: ignore[arg-type]
    q = [float(v) for v in seed]
    error, position_error, orientation_error = _pose_error(target, q, tcp_offset, dh)
    cost = position_error ** 2 + orientation_error ** 2
    damping = 0.0
    for _ in range(max_iterations):
        if position_error <= max_position_error and orientation_error <= max_orientation_error:
            return tuple(q) if _within_limits(q) else None
        step = damped_least_squares(jacobian(q, tcp_offset, dh), error, damping)
        if step is not None:
            length = math.sqrt(sum(v * v for v in step))
            if length > 0.5:  # never jump more than 0.5 rad at once
                step = [v * 0.5 / length for v in step]
            trial = [a + b for a, b in zip(q, step)]
            trial_error, trial_pos, trial_rot = _pose_error(target, trial, tcp_offset, dh)
            trial_cost = trial_pos ** 2 + trial_rot ** 2
            if trial_cost < cost:
                q, error, position_error, orientation_error = trial, trial_error, trial_pos, trial_rot
                cost = trial_cost
                damping = 0.0 if damping < 1e-6 else damping * 0.1
                continue
        damping = max(damping * 10.0, 1e-4)
        if damping > 1e3:
            return None
    if position_error <= max_position_error and orientation_error <= max_orientation_error:
        return tuple(q) if _within_limits(q) else None
    return None


def _wrap_near(angle: float, near: float) -> float | None:
    """``angle + k 2 pi`` closest to ``near`` with |result| <= 2 pi (None if none fits)."""
    best = None
    for k in (-2, -1, 0, 1, 2):
        candidate = angle + 2.0 * math.pi * k
        if abs(candidate) <= JOINT_LIMIT + 1e-12 and (best is None or abs(candidate - near) < abs(best - near)):
            best = candidate
    if best is not None:
        best = max(-JOINT_LIMIT, min(JOINT_LIMIT, best))
    return best


def _analytic_candidates(flange: Matrix34, qnear: Sequence[float], dh: DHParameters) -> list[list[float]]:
    """Up to 8 analytic solutions for a flange pose (each angle in (-pi, pi])."""
    d1, d4, d5, d6 = dh.d[0], dh.d[3], dh.d[4], dh.d[5]
    a2, a3 = dh.a[1], dh.a[2]
    (r00, r01, r02, px), (r10, r11, r12, py), (r20, r21, r22, pz) = flange
    # wrist centre (origin of frame 5): back along the flange z axis by d6
    p05x, p05y = px - d6 * r02, py - d6 * r12
    radius = math.hypot(p05x, p05y)
    if radius < abs(d4) - 1e-9:
        return []
    phi = math.acos(max(-1.0, min(1.0, d4 / radius))) if radius > 0 else 0.0
    psi = math.atan2(p05y, p05x)
    solutions = []
    for q1 in (psi + phi + math.pi / 2, psi - phi + math.pi / 2):
        s1, c1 = math.sin(q1), math.cos(q1)
        # cos q5 = z6 . (s1, -c1, 0) and |sin q5| from the x6, y6 axes: atan2 of the two
        # stays accurate near the wrist singularity, where acos(cos q5) would not
        cos5 = r02 * s1 - r12 * c1
        cos6_s5, sin6_s5 = r00 * s1 - r10 * c1, -r01 * s1 + r11 * c1
        base5 = math.atan2(math.hypot(cos6_s5, sin6_s5), cos5)
        for q5 in (base5, -base5):
            s5 = math.sin(q5)
            if abs(s5) < 1e-12:
                q6 = qnear[5]  # wrist singularity: only q4 + q6 matters, q6 is free
            else:
                q6 = math.atan2(sin6_s5 / s5, cos6_s5 / s5)
            t01 = dh_transform(q1, d1, dh.a[0], dh.alpha[0])
            t45 = dh_transform(q5, d5, dh.a[4], dh.alpha[4])
            t56 = dh_transform(q6, d6, dh.a[5], dh.alpha[5])
            t14 = compose(compose(invert(t01), flange), invert(compose(t45, t56)))
            # joints 2-4 are parallel to z1: origin 4 in frame 1 is
            # (a2 e^{i q2} + a3 e^{i (q2 + q3)}, d4) in the x-y plane of frame 1
            x14, y14 = t14[0][3], t14[1][3]
            reach = math.hypot(x14, y14)
            cos3 = (reach * reach - a2 * a2 - a3 * a3) / (2.0 * a2 * a3)
            if abs(cos3) > 1.0 + 1e-9 or reach < 1e-12:
                continue
            base3 = math.acos(max(-1.0, min(1.0, cos3)))
            for q3 in (base3, -base3):
                q2 = math.atan2(y14, x14) - math.atan2(a3 * math.sin(q3), a2 + a3 * math.cos(q3))
                t12 = dh_transform(q2, dh.d[1], a2, dh.alpha[1])
                t23 = dh_transform(q3, dh.d[2], a3, dh.alpha[2])
                t34 = compose(invert(compose(t12, t23)), t14)
                q4 = math.atan2(t34[1][0], t34[0][0])
                solutions.append([q1, q2, q3, q4, q5, q6])
    return solutions


def inverse_kinematics_solutions(tcp2base: Sequence[float], qnear: Sequence[float],
                                 tcp_offset: Sequence[float] | None = None,
                                 max_position_error: float = DEFAULT_POSITION_ERROR,
                                 max_orientation_error: float = DEFAULT_ORIENTATION_ERROR,
                                 dh: DHParameters = UR5E) -> list[tuple[float, ...]]:
    """Every joint solution for a TCP pose, sorted by distance to ``qnear``.

    Each analytic solution is mapped into |q_i| <= 2 pi (the representative closest
    to ``qnear``) and polished by Newton steps to the tolerances.

    Returns
    -------
    list of tuples of 6 floats
        Joint angles (radians), closest to ``qnear`` first; empty if out of reach.
    """
    if len(tcp2base) != 6 or len(qnear) != 6:
        raise ValueError(f"Expected a pose of 6 and qnear of 6 numbers, got {len(tcp2base)} and {len(qnear)}")
    target = matrix_from_pose(tcp2base)
    flange = target if tcp_offset is None or not any(tcp_offset) else \
        compose(target, invert(matrix_from_pose(tcp_offset)))
    found: list[tuple[float, ...]] = []
    for candidate in _analytic_candidates(flange, qnear, dh):
        wrapped = [_wrap_near(v, n) for v, n in zip(candidate, qnear)]
        if any(v is None for v in wrapped):
            continue
        polished = track_inverse_kinematics(target, wrapped, tcp_offset, max_position_error,  # type: ignore[arg-type]
                                            max_orientation_error, max_iterations=20, dh=dh)
        if polished is None:
            continue
        if all(max(abs(a - b) for a, b in zip(polished, other)) > 1e-6 for other in found):
            found.append(polished)
    found.sort(key=lambda q: sum((a - b) ** 2 for a, b in zip(q, qnear)))
    return found


def inverse_kinematics(tcp2base: Sequence[float], qnear: Sequence[float],
                       tcp_offset: Sequence[float] | None = None,
                       max_position_error: float = DEFAULT_POSITION_ERROR,
                       max_orientation_error: float = DEFAULT_ORIENTATION_ERROR,
                       dh: DHParameters = UR5E) -> tuple[float, ...] | None:
    """Joint angles closest to ``qnear`` that put the TCP at ``tcp2base``.

    Parameters
    ----------
    tcp2base : sequence of 6 floats
        Target TCP pose in the base frame [x, y, z, rx, ry, rz] (metres, rotation vector).
    qnear : sequence of 6 floats
        Joint angles (radians) the solution should be close to.
    tcp_offset : sequence of 6 floats, optional
        tcp2flange, UR pose; default: the flange.
    max_position_error, max_orientation_error : float
        Tolerances of the solution, metres and radians.

    Returns
    -------
    tuple of 6 floats or None
        Joint angles within |q_i| <= 2 pi, or None if the pose is out of reach.
    """
    solutions = inverse_kinematics_solutions(tcp2base, qnear, tcp_offset, max_position_error,
                                             max_orientation_error, dh)
    return solutions[0] if solutions else None
