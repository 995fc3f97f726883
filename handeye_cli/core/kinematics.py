"""Forward kinematics of a serial arm of revolute joints, and its Jacobians (numpy only).

Frames and poses
----------------
``base`` is the robot's base frame, ``flange`` its tool flange (UR: the TCP with a zero
TCP offset), ``tcp`` the tool centre point. ``flange2base(q_rad)`` is the pose of the
flange in the base frame for joint angles ``q_rad`` (radians, base joint first);
``tcp2base = flange2base @ tcp2flange``, where ``tcp2flange`` is the TCP offset (what
PolyScope calls the TCP, and the pose a ``robot.csv`` holds as ``gripper2base``).

Two descriptions of a chain
---------------------------
:class:`JointChain`, the general one, is what a URDF gives: for every joint the fixed
pose of its frame (at zero angle) in the frame of the joint before it (the first: in
the base frame), the unit axis it turns about in its own frame, and its zero offset;
then the fixed pose of the flange in the last joint's frame::

    flange2base(q) = J_1 Rot(axis_1, q_1 + offset_1) J_2 Rot(axis_2, q_2 + offset_2) ... F

:class:`DHParameters`, standard Denavit-Hartenberg as Universal Robots publishes it:
link ``i`` is ``Rz(theta_i + q_i) Tz(d_i) Tx(a_i) Rx(alpha_i)`` (joint ``i`` turns about
the z axis of frame ``i - 1``), frame 0 is the base and frame 6 the flange. It is a
chain with ``J_1 = I``, ``J_i = Tz(d_{i-1}) Tx(a_{i-1}) Rx(alpha_{i-1})``, z axes,
offsets ``theta`` and ``F = Tz(d_6) Tx(a_6) Rx(alpha_6)``; :meth:`DHParameters.chain`
builds it, so both go through one forward kinematics. A UR controller's calibration
adds its deltas to the nominal parameters (``theta`` is then ``delta_theta``).

Presets (:data:`PRESETS`): the nominal DH of the UR3, UR5, UR10 (CB3) and the UR3e,
UR5e, UR10e, UR16e (e-Series), from Universal Robots' table "DH Parameters for
calculations of kinematics and dynamics"
(https://www.universal-robots.com/articles/ur/application-installation/dh-parameters-for-calculations-of-kinematics-and-dynamics/);
the same values are in ros-industrial/universal_robot's
``ur_description/config/<model>/default_kinematics.yaml``. Every preset has
``theta = 0`` and ``alpha = (pi/2, 0, 0, pi/2, -pi/2, 0)``.

Jacobians
---------
The Jacobians are of the TCP pose (the flange when ``tcp2flange`` is the identity) as
a small motion in its own frame, the correction :mod:`handeye_cli.core.refine` applies
to a robot pose: ``tcp2base(p + dp) ~= tcp2base(p) @ [R(w) | v]`` with
``(v, w) = J @ dp``, rows ``(dx, dy, dz, drx, dry, drz)`` (metres, radians, TCP frame).
A parameter that turns the chain about a unit axis ``u`` through the origin of a frame
whose pose in the TCP frame is ``S^-1`` (``S`` the rest of the chain, from that frame
to the TCP) moves the TCP by ``w = R_S^T u``, ``v = R_S^T (u x p_S)``; one that slides
it along ``u`` moves it by ``v = R_S^T u``, ``w = 0``. Joint zero offsets turn about
the joint axes; the DH ``d_i`` slides along, and ``theta_i`` turns about, the z axis of
frame ``i - 1``; ``a_i`` slides along, and ``alpha_i`` turns about, the x axis of the
frame after ``Rz(theta_i + q_i) Tz(d_i)``.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping
from dataclasses import field, replace
from types import MappingProxyType

import numpy as np
from numpy.typing import ArrayLike, NDArray

from handeye_cli.core.geometry import check_transform, invert_transform, rotation_from_rotvec, rotvec_from_rotation
from handeye_cli.core.limits import MAX_TRANSLATION_M, ROTATION_TOLERANCE, check_cell_transform, safe_norm
from handeye_cli.core.records import record

Array = NDArray[np.float64]

#: Joints of the arms handeye models (a UR, and any 6-joint arm given by a URDF).
JOINT_COUNT = 6
#: The DH parameters in the order of :meth:`DHParameters.as_vector` and of the columns of
#: :meth:`RobotModel.dh_jacobian`: six of each, base joint first.
DH_PARAMETER_NAMES = ("theta_rad", "d_m", "a_m", "alpha_rad")
#: The largest DH length (``|d|``, ``|a|``), metres. A real arm's links are under 2 m, but
#: a UR controller's "linearised" calibration moves the common normals of its three
#: parallel axes (joints 2 to 4) far along them: ``d`` of about 100 m that cancel, e.g.
#: ``delta_d = [0, 11.2, -92.5, 81.3, 0, 0]``. 10 km leaves a factor 100 over those and
#: costs at most ~1e-12 m of rounding; the reach check (:func:`check_model`) does the rest.
MAX_DH_LENGTH_M = 1e4
#: The largest angle of a DH twist or offset, a URDF roll/pitch/yaw or a joint offset,
#: radians: two turns (beyond, degrees were read as radians, or the number is garbage).
MAX_MODEL_ANGLE_RAD = 4.0 * math.pi
#: The largest joint angle, radians: two turns. UR joints turn +-2 pi; a larger angle is
#: in degrees or garbage.
MAX_JOINT_ANGLE_RAD = 4.0 * math.pi


def _vector6(values: ArrayLike, name: str, bound: float, unit: str) -> Array:
    arr = np.array(values, dtype=float)
    if arr.shape != (JOINT_COUNT,):
        raise ValueError(f"{name} must be {JOINT_COUNT} numbers, got shape {arr.shape}")
    for k, v in enumerate(arr):
        if not (math.isfinite(v) and abs(v) <= bound):
            raise ValueError(f"{name}[{k}] is {v:.6g} {unit}, beyond +-{bound:g} {unit}")
    arr.setflags(write=False)
    return arr


@record(eq=False)
class DHParameters:
    """Standard Denavit-Hartenberg parameters of a 6-joint arm (link i: Rz(theta_i + q_i) Tz(d_i) Tx(a_i) Rx(alpha_i)).

    Attributes
    ----------
    d_m : (6,) link offsets along the z axis of frame i - 1, metres.
    a_m : (6,) link lengths along the x axis of frame i, metres (UR: negative for the arms).
    alpha_rad : (6,) link twists about the x axis of frame i, radians.
    theta_rad : (6,) joint zero offsets, radians (0 nominally; a UR calibration's ``delta_theta``).

    Raises
    ------
    ValueError
        A parameter that is not 6 finite numbers within :data:`MAX_DH_LENGTH_M` or
        :data:`MAX_MODEL_ANGLE_RAD`.
    """

    d_m: Array
    a_m: Array
    alpha_rad: Array
    theta_rad: Array = field(default_factory=lambda: np.zeros(JOINT_COUNT))

    def __post_init__(self) -> None:
        for name, bound, unit in (("d_m", MAX_DH_LENGTH_M, "m"), ("a_m", MAX_DH_LENGTH_M, "m"),
                                  ("alpha_rad", MAX_MODEL_ANGLE_RAD, "rad"), ("theta_rad", MAX_MODEL_ANGLE_RAD, "rad")):
            object.__setattr__(self, name, _vector6(getattr(self, name), f"DH {name}", bound, unit))

    def as_vector(self) -> Array:
        """The 24 parameters in the order of :data:`DH_PARAMETER_NAMES`: theta, d, a, alpha (6 each)."""
        return np.concatenate([self.theta_rad, self.d_m, self.a_m, self.alpha_rad])

    @classmethod
    def from_vector(cls, vector: ArrayLike) -> DHParameters:
        """Parameters from the 24 numbers of :meth:`as_vector`."""
        v = np.asarray(vector, dtype=float)
        if v.shape != (4 * JOINT_COUNT,):
            raise ValueError(f"a DH vector holds {4 * JOINT_COUNT} numbers (theta, d, a, alpha), got shape {v.shape}")
        theta, d, a, alpha = v.reshape(4, JOINT_COUNT)
        return cls(d_m=d, a_m=a, alpha_rad=alpha, theta_rad=theta)

    def with_deltas(self, *, delta_theta_rad: ArrayLike = (0.0,) * 6, delta_d_m: ArrayLike = (0.0,) * 6,
                    delta_a_m: ArrayLike = (0.0,) * 6, delta_alpha_rad: ArrayLike = (0.0,) * 6) -> DHParameters:
        """These parameters plus deltas (a UR controller's calibration: each (6,), radians and metres)."""
        return DHParameters(d_m=self.d_m + np.asarray(delta_d_m, dtype=float),
                            a_m=self.a_m + np.asarray(delta_a_m, dtype=float),
                            alpha_rad=self.alpha_rad + np.asarray(delta_alpha_rad, dtype=float),
                            theta_rad=self.theta_rad + np.asarray(delta_theta_rad, dtype=float))

    def chain(self) -> JointChain:
        """The same arm as a :class:`JointChain` (see the module docstring)."""
        links = _fixed_dh_parts(self.d_m, self.a_m, self.alpha_rad)
        joint2parent = np.concatenate([np.eye(4)[None], links[:-1]])
        axes = np.tile([0.0, 0.0, 1.0], (JOINT_COUNT, 1))
        return JointChain(joint2parent, axes, links[-1], self.theta_rad)


def _fixed_dh_parts(d_m: Array, a_m: Array, alpha_rad: Array) -> Array:
    """(k, 4, 4) ``Tz(d) Tx(a) Rx(alpha)`` of each link (the part of a link after its joint's rotation)."""
    ca, sa = np.cos(alpha_rad), np.sin(alpha_rad)
    out = np.zeros((len(d_m), 4, 4))
    out[:, 0, 0] = 1.0
    out[:, 1, 1], out[:, 1, 2] = ca, -sa
    out[:, 2, 1], out[:, 2, 2] = sa, ca
    out[:, 0, 3], out[:, 2, 3] = a_m, d_m
    out[:, 3, 3] = 1.0
    return out


def _rotations_z(angle_rad: Array) -> Array:
    """(N, 4, 4) ``Rz(angle)`` for (N,) angles."""
    c, s = np.cos(angle_rad), np.sin(angle_rad)
    out = np.zeros(angle_rad.shape + (4, 4))
    out[..., 0, 0], out[..., 0, 1] = c, -s
    out[..., 1, 0], out[..., 1, 1] = s, c
    out[..., 2, 2] = out[..., 3, 3] = 1.0
    return out


@record(eq=False)
class JointChain:
    """A serial chain of revolute joints: fixed joint origins and axes, as a URDF gives them.

    Attributes
    ----------
    joint2parent : (n, 4, 4) pose of each joint's frame at zero angle in the frame of the
        joint before it (after that joint's rotation); the first in the base frame. Metres.
    axes : (n, 3) unit axis of each joint in its own frame (normalised here).
    flange2last : (4, 4) pose of the flange in the last joint's frame (after its rotation).
    joint_offsets_rad : (n,) added to every joint angle (the angle the joint reports at
        the chain's zero), radians.
    joint_names : n names for messages (a URDF's joint names; default ``joint1`` ...).

    Raises
    ------
    ValueError
        Shapes that do not match, a transform that is not rigid, a zero or non-finite
        axis, an offset beyond :data:`MAX_MODEL_ANGLE_RAD`. A joint origin may lie up to
        :data:`MAX_DH_LENGTH_M` away (a linearised DH's); whoever reads a chain from a file
        checks its own bounds, and :func:`check_model` the reach of the whole arm.
    """

    joint2parent: Array
    axes: Array
    flange2last: Array
    joint_offsets_rad: Array = field(default_factory=lambda: np.zeros(JOINT_COUNT))
    joint_names: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        origins = np.array(self.joint2parent, dtype=float)
        n = len(origins)
        if origins.shape != (n, 4, 4) or n == 0:
            raise ValueError(f"joint2parent must be (n, 4, 4) joint origins, got shape {origins.shape}")
        for k, origin in enumerate(origins):
            _check_origin(origin, f"origin of joint {k + 1}")
        axes = np.array(self.axes, dtype=float)
        if axes.shape != (n, 3) or not np.all(np.isfinite(axes)):
            raise ValueError(f"axes must be ({n}, 3) finite numbers, got shape {axes.shape}")
        lengths = np.array([safe_norm(a) for a in axes])
        if np.any(lengths < 1e-9):
            raise ValueError(f"the axis of joint {int(np.argmin(lengths)) + 1} is zero: "
                             "a joint turns about a direction")
        axes = axes / lengths[:, None]
        offsets = np.array(self.joint_offsets_rad, dtype=float)
        if offsets.shape != (n,):
            raise ValueError(f"joint_offsets_rad must be {n} numbers, got shape {offsets.shape}")
        for k, v in enumerate(offsets):
            if not (math.isfinite(v) and abs(v) <= MAX_MODEL_ANGLE_RAD):
                raise ValueError(f"the zero offset of joint {k + 1} is {v:.6g} rad, "
                                 f"beyond +-{MAX_MODEL_ANGLE_RAD:g} rad")
        names = tuple(self.joint_names) or tuple(f"joint{k + 1}" for k in range(n))
        if len(names) != n:
            raise ValueError(f"{len(names)} joint names for {n} joints")
        flange = _check_origin(np.array(self.flange2last, dtype=float), "flange pose in the last joint's frame")
        for name, value in (("joint2parent", origins), ("axes", axes), ("flange2last", flange),
                            ("joint_offsets_rad", offsets)):
            value.setflags(write=False)
            object.__setattr__(self, name, value)
        object.__setattr__(self, "joint_names", names)

    @property
    def joint_count(self) -> int:
        """Number of joints."""
        return len(self.joint2parent)

    def joint_frames(self, q_rad: ArrayLike) -> tuple[Array, Array]:
        """Every joint's frame in the base frame, before and after its rotation.

        Parameters
        ----------
        q_rad : (n,) or (N, n) joint angles, radians.

        Returns
        -------
        before, after : (N, n, 4, 4) each: joint k's frame at zero angle (``J_1 R_1 ... J_k``)
            and turned (``... J_k R_k``), base frame; N = 1 for a single (n,) vector.
        """
        q = np.atleast_2d(np.asarray(q_rad, dtype=float))
        if q.ndim != 2 or q.shape[1] != self.joint_count:
            raise ValueError(f"expected {self.joint_count} joint angles (or rows of them), got shape {np.shape(q_rad)}")
        angles = q + self.joint_offsets_rad
        before = np.empty((len(q), self.joint_count, 4, 4))
        after = np.empty_like(before)
        current = np.broadcast_to(np.eye(4), (len(q), 4, 4))
        for k in range(self.joint_count):
            current = current @ self.joint2parent[k]
            before[:, k] = current
            turn = np.zeros((len(q), 4, 4))
            turn[:, :3, :3] = rotation_from_rotvec(angles[:, k, None] * self.axes[k])
            turn[:, 3, 3] = 1.0
            current = current @ turn
            after[:, k] = current
        return before, after

    def flange2base(self, q_rad: ArrayLike) -> Array:
        """(4, 4) or (N, 4, 4) pose of the flange in the base frame for (n,) or (N, n) joint angles (radians)."""
        _, after = self.joint_frames(q_rad)
        out = after[:, -1] @ self.flange2last
        return out if np.ndim(q_rad) == 2 else out[0]


def _check_origin(origin: Array, name: str) -> Array:
    """``origin`` after checking it is rigid and within :data:`MAX_DH_LENGTH_M` (a linearised DH's far origins)."""
    check_transform(origin, name, atol=ROTATION_TOLERANCE)
    length = safe_norm(origin[:3, 3])
    if length > MAX_DH_LENGTH_M:
        raise ValueError(f"the {name} is {length:.6g} m away, beyond {MAX_DH_LENGTH_M:g} m")
    return origin


def _turn_columns(suffix: Array, axis: Array) -> Array:
    """(N, 6) small motion of the TCP (its frame: v, w) per radian turned about ``axis`` (3,) through
    the origin of a frame whose rest of the chain to the TCP is ``suffix`` (N, 4, 4)."""
    rot_t = suffix[:, :3, :3].swapaxes(1, 2)
    w = rot_t @ axis
    v = np.einsum("nij,nj->ni", rot_t, np.cross(axis, suffix[:, :3, 3]))
    return np.concatenate([v, w], axis=1)


def _slide_columns(suffix: Array, axis: Array) -> Array:
    """(N, 6) small motion of the TCP (v, w = 0) per metre slid along ``axis`` of such a frame."""
    v = suffix[:, :3, :3].swapaxes(1, 2) @ axis
    return np.concatenate([v, np.zeros_like(v)], axis=1)


@record(eq=False)
class RobotModel:
    """A robot's kinematic model: its chain, its DH parameters when it has them, its TCP.

    Attributes
    ----------
    name : what it is, for messages and reports (``"ur5e (nominal DH)"``, ``"robot.urdf: base_link -> tool0"``).
    chain : the :class:`JointChain` the forward kinematics runs on.
    dh : the :class:`DHParameters` the chain was built from (presets and UR calibration
        files), None for a URDF; :meth:`dh_jacobian` needs them.
    tcp2flange : (4, 4) the TCP offset, pose of the TCP in the flange frame, metres;
        default the identity (the TCP is the flange).
    """

    name: str
    chain: JointChain
    dh: DHParameters | None = None
    tcp2flange: Array = field(default_factory=lambda: np.eye(4))

    def __post_init__(self) -> None:
        tcp = check_cell_transform(np.array(self.tcp2flange, dtype=float), "TCP offset tcp2flange")
        tcp.setflags(write=False)
        object.__setattr__(self, "tcp2flange", tcp)

    @classmethod
    def from_dh(cls, name: str, dh: DHParameters) -> RobotModel:
        """The model of an arm with standard DH parameters."""
        return cls(name, dh.chain(), dh)

    @property
    def joint_count(self) -> int:
        """Number of joints."""
        return self.chain.joint_count

    def flange2base(self, q_rad: ArrayLike) -> Array:
        """Pose of the flange in the base frame.

        Parameters
        ----------
        q_rad : (n,) or (N, n) joint angles, radians, base joint first.

        Returns
        -------
        (4, 4) or (N, 4, 4) flange2base, metres.
        """
        return self.chain.flange2base(q_rad)

    def tcp2base(self, q_rad: ArrayLike) -> Array:
        """(4, 4) or (N, 4, 4) pose of the TCP in the base frame, ``flange2base(q_rad) @ tcp2flange``."""
        return self.flange2base(q_rad) @ self.tcp2flange

    def with_tcp(self, tcp2flange: ArrayLike) -> RobotModel:
        """The same arm with the TCP offset ``tcp2flange`` (4, 4)."""
        return replace(self, tcp2flange=np.asarray(tcp2flange, dtype=float))

    def with_joint_offsets(self, delta_rad: ArrayLike) -> RobotModel:
        """The same arm with ``delta_rad`` (n,) added to every joint's zero offset (and to the DH theta)."""
        delta = np.asarray(delta_rad, dtype=float)
        chain = replace(self.chain, joint_offsets_rad=self.chain.joint_offsets_rad + delta)
        dh = None if self.dh is None else self.dh.with_deltas(delta_theta_rad=delta)
        return replace(self, chain=chain, dh=dh)

    def with_dh(self, dh: DHParameters, name: str | None = None) -> RobotModel:
        """The arm with other DH parameters (the TCP kept)."""
        return replace(self, name=self.name if name is None else name, chain=dh.chain(), dh=dh)

    def joint_offset_jacobian(self, q_rad: ArrayLike) -> Array:
        """Jacobian of the TCP pose with respect to the joint zero offsets (and the joint angles).

        Parameters
        ----------
        q_rad : (n,) or (N, n) joint angles, radians.

        Returns
        -------
        (6, n) or (N, 6, n): column k is the small motion ``(dx, dy, dz, drx, dry, drz)`` of
        the TCP in its own frame (metres, radians) per radian added to joint k's offset.
        """
        before, after = self.chain.joint_frames(q_rad)
        tcp2base = after[:, -1] @ self.chain.flange2last @ self.tcp2flange
        columns = [_turn_columns(invert_transform(before[:, k]) @ tcp2base, self.chain.axes[k])
                   for k in range(self.joint_count)]
        out = np.stack(columns, axis=-1)
        return out if np.ndim(q_rad) == 2 else out[0]

    def dh_jacobian(self, q_rad: ArrayLike) -> Array:
        """Jacobian of the TCP pose with respect to the 24 DH parameters.

        Parameters
        ----------
        q_rad : (6,) or (N, 6) joint angles, radians.

        Returns
        -------
        (6, 24) or (N, 6, 24): columns in the order of :meth:`DHParameters.as_vector`
        (theta 1-6, d 1-6, a 1-6, alpha 1-6), each the small motion ``(dx, dy, dz, drx,
        dry, drz)`` of the TCP in its own frame per radian or metre of that parameter.

        Raises
        ------
        ValueError
            The model has no DH parameters (it came from a URDF).
        """
        if self.dh is None:
            raise ValueError(f"{self.name} has no DH parameters (a URDF chain): only its joint offsets have a Jacobian")
        q = np.atleast_2d(np.asarray(q_rad, dtype=float))
        if q.ndim != 2 or q.shape[1] != JOINT_COUNT:
            raise ValueError(f"expected {JOINT_COUNT} joint angles (or rows of them), got shape {np.shape(q_rad)}")
        dh = self.dh
        fixed = _fixed_dh_parts(dh.d_m, dh.a_m, dh.alpha_rad)
        turns = _rotations_z(q + dh.theta_rad)  # (N, 6, 4, 4)
        # frame i - 1 of every link (before its joint's rotation) and the frame after Rz Tz
        before = np.empty((len(q), JOINT_COUNT, 4, 4))
        middle = np.empty_like(before)
        current = np.broadcast_to(np.eye(4), (len(q), 4, 4))
        z_shift = np.eye(4)
        for k in range(JOINT_COUNT):
            before[:, k] = current
            z_shift[2, 3] = dh.d_m[k]
            middle[:, k] = current @ turns[:, k] @ z_shift
            current = current @ turns[:, k] @ fixed[k]
        tcp2base = current @ self.tcp2flange
        z_axis, x_axis = np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0])
        out = np.empty((len(q), 6, 4 * JOINT_COUNT))
        for k in range(JOINT_COUNT):
            rest_before = invert_transform(before[:, k]) @ tcp2base
            rest_middle = invert_transform(middle[:, k]) @ tcp2base
            out[:, :, k] = _turn_columns(rest_before, z_axis)
            out[:, :, JOINT_COUNT + k] = _slide_columns(rest_before, z_axis)
            out[:, :, 2 * JOINT_COUNT + k] = _slide_columns(rest_middle, x_axis)
            out[:, :, 3 * JOINT_COUNT + k] = _turn_columns(rest_middle, x_axis)
        return out if np.ndim(q_rad) == 2 else out[0]


#: Joint configurations :func:`dh_identifiability` puts the arm in (seeded draw, radians):
#: generic ones, so a dependency found holds at every configuration, not by chance at one.
_IDENTIFIABILITY_CONFIGURATIONS = 24
#: A DH parameter is left out when the part of its Jacobian column that the unknowns and the
#: parameters kept before it cannot explain is below this fraction of the column (an exact
#: dependency leaves ~1e-15; a real but weak direction at these arms' sizes is above 1e-3).
DH_IDENTIFIABILITY_TOLERANCE = 1e-8


@record
class DHIdentifiability:
    """Which DH parameters hand-eye data can tell apart from the unknowns (:func:`dh_identifiability`).

    Indices are into the 24 of :meth:`DHParameters.as_vector` (theta, d, a, alpha; six each).

    Attributes
    ----------
    estimated : the parameters a correction estimates.
    world_side : left out, a fixed motion of the base frame (taken up by the world-side
        unknown: ``target2base`` eye-in-hand, ``cam2base`` eye-to-hand).
    hand_side : left out, a fixed motion of the TCP in its own frame (taken up by the
        hand-side unknown: ``cam2gripper``, ``target2gripper``).
    merged : left out parameter -> the estimated one whose Jacobian column is the same
        (a ``d`` along an axis parallel to the one before it: only their sum is seen).
    """

    estimated: tuple[int, ...]
    world_side: tuple[int, ...]
    hand_side: tuple[int, ...]
    merged: Mapping[int, int]


def dh_parameter_label(index: int) -> str:
    """``"theta_1"`` ... ``"alpha_6"``: the name of DH parameter ``index`` (of the 24), joints from 1."""
    return f"{DH_PARAMETER_NAMES[index // JOINT_COUNT].split('_')[0]}_{index % JOINT_COUNT + 1}"


def _unexplained(columns: Array, basis: Array) -> Array:
    """Fraction of each column of ``columns`` (R, k) outside the span of ``basis`` (R, m): (k,)."""
    if basis.shape[1] == 0:
        return np.ones(columns.shape[1])
    u, s, _ = np.linalg.svd(basis, full_matrices=False)
    u = u[:, s > s[0] * 1e-12]
    rest = columns - u @ (u.T @ columns)
    return np.linalg.norm(rest, axis=0) / np.maximum(np.linalg.norm(columns, axis=0), 1e-300)


#: :func:`dh_identifiability`'s answers by (the DH parameters' bytes, seed): a solve, its model
#: choice and a plan ask for the same model's several times (30-70 ms each).
_IDENTIFIABILITY: dict[tuple[bytes, int], DHIdentifiability] = {}


def dh_identifiability(model: RobotModel, *, seed: int = 0) -> DHIdentifiability:
    """Find numerically which of ``model``'s 24 DH parameters hand-eye data can estimate.

    In a hand-eye session both ends of the chain are unknown: the world side (a fixed
    pose in the base frame, ``target2base`` or ``cam2base``) and the hand side (a fixed
    pose in the TCP frame). A change of the world-side pose moves every TCP pose by the
    fixed base-frame motion ``xi``, in the TCP's own frame ``Ad(tcp2base(q)^-1) xi``; one of
    the hand side by a fixed TCP-frame motion. Stacked over generic joint angles, those
    twelve columns and :meth:`RobotModel.dh_jacobian`'s 24 show every dependency that holds
    at all configurations. The parameters are taken in order (theta, d, a, alpha; base joint
    first) and one is kept when its column is not (to :data:`DH_IDENTIFIABILITY_TOLERANCE`)
    a combination of the unknowns' and of those kept before it. Each left-out one is then
    classed: explained by the world side alone, by the hand side alone, or the same column
    as a kept one (a ``d`` along an axis parallel to an earlier one). For a 6R arm this is
    the known rule (link 1's theta and d, link 6's four, all but the first ``d`` of
    consecutive parallel axes: UR joints 2-4) without it being written in.

    Parameters
    ----------
    model : an arm with DH parameters (its TCP offset does not change the answer).
    seed : the draw of the joint configurations.

    Raises
    ------
    ValueError
        The model has no DH parameters, or a left-out parameter is none of the three kinds.
    """
    key = (model.dh.as_vector().tobytes(), seed) if model.dh is not None else None
    if key is not None and key in _IDENTIFIABILITY:
        return _IDENTIFIABILITY[key]
    q = np.random.default_rng(seed).uniform(-math.pi, math.pi, (_IDENTIFIABILITY_CONFIGURATIONS, model.joint_count))
    dh_columns = model.dh_jacobian(q).transpose(1, 0, 2).reshape(-1, 4 * JOINT_COUNT)  # rows: component, config
    tcp2base = model.tcp2base(q)
    base2tcp = invert_transform(tcp2base)
    adjoint = np.zeros((len(q), 6, 6))
    rot = base2tcp[:, :3, :3]
    adjoint[:, :3, :3] = adjoint[:, 3:, 3:] = rot
    skew = np.zeros((len(q), 3, 3))
    p = base2tcp[:, :3, 3]
    skew[:, 0, 1], skew[:, 0, 2], skew[:, 1, 2] = -p[:, 2], p[:, 1], -p[:, 0]
    skew = skew - skew.transpose(0, 2, 1)
    adjoint[:, :3, 3:] = skew @ rot
    world = adjoint.transpose(1, 0, 2).reshape(-1, 6)
    hand = np.tile(np.eye(6)[:, None, :], (1, len(q), 1)).reshape(-1, 6)
    estimated: list[int] = []
    world_side: list[int] = []
    hand_side: list[int] = []
    merged: dict[int, int] = {}
    tol = DH_IDENTIFIABILITY_TOLERANCE
    for k in range(4 * JOINT_COUNT):
        column = dh_columns[:, k:k + 1]
        if _unexplained(column, np.hstack([world, hand, dh_columns[:, estimated]]))[0] > tol:
            estimated.append(k)
        elif _unexplained(column, world)[0] <= tol:
            world_side.append(k)
        elif _unexplained(column, hand)[0] <= tol:
            hand_side.append(k)
        else:
            same = [j for j in estimated if _unexplained(column, dh_columns[:, j:j + 1])[0] <= tol]
            if not same:
                raise ValueError(f"{model.name}: DH parameter {dh_parameter_label(k)} is a combination of others "
                                 "and of the unknowns that is none of the kinds a correction can carry")
            merged[k] = same[0]
    found = DHIdentifiability(tuple(estimated), tuple(world_side), tuple(hand_side), MappingProxyType(merged))
    if key is not None and len(_IDENTIFIABILITY) < 64:  # a handful of models per process
        _IDENTIFIABILITY[key] = found
    return found


def dh_delta_in_model_frames(model: RobotModel, delta: DHParameters,
                             identifiability: DHIdentifiability) -> tuple[Array, Array, Array]:
    """What a DH correction converges to when the true arm is ``model``'s DH plus ``delta``.

    The left-out parameters (:func:`dh_identifiability`) ride on the unknowns: link 1's
    turn about and slide along the base z axis on the world side, link n's four on the
    hand side, and a merged ``d`` (along an axis parallel to the kept one's, through the
    twists of zero between them) adds to the kept ``d``. Then, exactly,
    ``true.tcp2base(q) = base_error @ corrected.tcp2base(q) @ tcp_error`` at every q, with
    ``corrected`` the model's DH plus the returned deltas (for twins: the truth a
    corrected answer is compared with, :func:`handeye_cli.pipeline.solve.transform_in_corrected_frames`).

    Parameters
    ----------
    model : the nominal model (with DH parameters; its TCP offset is used).
    delta : the true DH minus the nominal (:attr:`PerturbedArm.delta`).
    identifiability : :func:`dh_identifiability` of ``model``.

    Returns
    -------
    converged : (24,) the deltas the estimated parameters converge to (zero at the left-out ones).
    base_error : (4, 4) the fixed motion of the base frame (true base in the corrected model's), metres.
    tcp_error : (4, 4) the fixed motion of the TCP in its own frame, metres.

    Raises
    ------
    ValueError
        A left-out parameter that is not of link 1 (world side) or link n (hand side) or a ``d``.
    """
    assert model.dh is not None, "a DH correction needs a DH model"
    n = JOINT_COUNT
    names = [dh_parameter_label(k) for k in range(4 * n)]
    world_ok, hand_ok = {0, n}, {n - 1, 2 * n - 1, 3 * n - 1, 4 * n - 1}  # theta_1, d_1; link n's four
    for kind, indices, allowed in (("world-side", identifiability.world_side, world_ok),
                                   ("hand-side", identifiability.hand_side, hand_ok),
                                   ("merged", tuple(identifiability.merged), set(range(n, 2 * n)))):
        odd = [names[k] for k in indices if k not in allowed]
        if odd:
            raise ValueError(f"{model.name}: {kind} parameter(s) {', '.join(odd)} cannot be carried by the unknowns")
    d = delta.as_vector()
    converged = np.zeros(4 * n)
    converged[list(identifiability.estimated)] = d[list(identifiability.estimated)]
    for left, kept in identifiability.merged.items():
        converged[kept] += d[left]
    base_error = np.eye(4)
    if 0 in identifiability.world_side:
        base_error = _rotations_z(np.array([d[0]]))[0]
    if n in identifiability.world_side:
        base_error[2, 3] = d[n]
    dh = model.dh
    nominal_last = _fixed_dh_parts(dh.d_m[-1:], dh.a_m[-1:], dh.alpha_rad[-1:])[0]
    hand = {k: (d[k] if k in identifiability.hand_side else 0.0) for k in hand_ok}
    true_last = _fixed_dh_parts(dh.d_m[-1:] + hand[2 * n - 1], dh.a_m[-1:] + hand[3 * n - 1],
                                dh.alpha_rad[-1:] + hand[4 * n - 1])[0]
    flange_error = invert_transform(nominal_last) @ _rotations_z(np.array([hand[n - 1]]))[0] @ true_last
    tcp_error = invert_transform(model.tcp2flange) @ flange_error @ model.tcp2flange
    return converged, base_error, tcp_error


def check_joint_angles(q_rad: ArrayLike, joint_count: int = JOINT_COUNT, name: str = "joint angles") -> Array:
    """Return ``q_rad`` as an (N, joint_count) float array after checking every angle is finite and
    within :data:`MAX_JOINT_ANGLE_RAD`.

    Raises
    ------
    ValueError
        Not (joint_count,) or (N, joint_count) numbers, or an angle non-finite or beyond the bound;
        the message names the row (0-based) and the joint.
    """
    q = np.atleast_2d(np.asarray(q_rad, dtype=float))
    if q.ndim != 2 or q.shape[1] != joint_count:
        raise ValueError(f"{name} must be rows of {joint_count} numbers, got shape {np.shape(q_rad)}")
    bad = ~(np.abs(q) <= MAX_JOINT_ANGLE_RAD)
    if np.any(bad):
        row, joint = (int(v) for v in np.argwhere(bad)[0])
        raise ValueError(f"{name}: row {row}, joint {joint + 1} is {q[row, joint]:.6g} rad, beyond "
                         f"+-{MAX_JOINT_ANGLE_RAD:.4g} rad (two turns): degrees read as radians?")
    return q


#: Joint configurations :func:`check_model` puts the arm in: zero, and a few spread ones (radians).
_REACH_CHECK_Q = ((0.0,) * 6, (0.0, -1.57, 1.57, -1.57, -1.57, 0.0), (1.0, -2.0, 2.0, 1.0, 1.0, 1.0),
                  (-2.5, -0.5, -2.5, -2.0, 2.0, -3.0))


def check_model(model: RobotModel) -> RobotModel:
    """Return ``model`` after checking that its flange stays within a robot cell.

    At a few joint configurations the flange (and the TCP) must lie within
    :data:`~handeye_cli.core.limits.MAX_TRANSLATION_M` of the base: millimetres written as
    metres, or DH lengths that do not cancel, put it hundreds of metres away.

    Raises
    ------
    ValueError
        A configuration that puts the flange or the TCP beyond the bound.
    """
    q = np.zeros((len(_REACH_CHECK_Q), model.joint_count))
    q[:, :min(6, model.joint_count)] = np.array(_REACH_CHECK_Q)[:, :min(6, model.joint_count)]
    for frame, poses in (("flange", model.flange2base(q)), ("TCP", model.tcp2base(q))):
        for row, pose in zip(q, poses):
            reach = safe_norm(pose[:3, 3])
            if not reach <= MAX_TRANSLATION_M:
                angles = ", ".join(f"{v:g}" for v in row)
                raise ValueError(f"at joint angles ({angles}) rad the {frame} is {reach:.6g} m from the base, beyond "
                                 f"{MAX_TRANSLATION_M:g} m: lengths in millimetres written as metres?")
    return model


def _ur_preset(name: str, d_m: tuple[float, ...], a_m: tuple[float, ...]) -> RobotModel:
    alpha = (math.pi / 2, 0.0, 0.0, math.pi / 2, -math.pi / 2, 0.0)
    return RobotModel.from_dh(f"{name} (nominal DH)", DHParameters(d_m=np.array(d_m), a_m=np.array(a_m),
                                                                   alpha_rad=np.array(alpha)))


#: Universal Robots' nominal DH by lower-case name: (the arm's name, d_m, a_m); alpha is
#: the same for all (:func:`_ur_preset`).
_UR_NOMINAL_DH: dict[str, tuple[str, tuple[float, ...], tuple[float, ...]]] = {
    "ur3": ("UR3", (0.1519, 0.0, 0.0, 0.11235, 0.08535, 0.0819), (0.0, -0.24365, -0.21325, 0.0, 0.0, 0.0)),
    "ur5": ("UR5", (0.089159, 0.0, 0.0, 0.10915, 0.09465, 0.0823), (0.0, -0.425, -0.39225, 0.0, 0.0, 0.0)),
    "ur10": ("UR10", (0.1273, 0.0, 0.0, 0.163941, 0.1157, 0.0922), (0.0, -0.612, -0.5723, 0.0, 0.0, 0.0)),
    "ur3e": ("UR3e", (0.15185, 0.0, 0.0, 0.13105, 0.08535, 0.0921), (0.0, -0.24355, -0.2132, 0.0, 0.0, 0.0)),
    "ur5e": ("UR5e", (0.1625, 0.0, 0.0, 0.1333, 0.0997, 0.0996), (0.0, -0.425, -0.3922, 0.0, 0.0, 0.0)),
    "ur10e": ("UR10e", (0.1807, 0.0, 0.0, 0.17415, 0.11985, 0.11655), (0.0, -0.6127, -0.57155, 0.0, 0.0, 0.0)),
    "ur16e": ("UR16e", (0.1807, 0.0, 0.0, 0.17415, 0.11985, 0.11655), (0.0, -0.4784, -0.36, 0.0, 0.0, 0.0)),
}


class _Presets(Mapping[str, RobotModel]):
    """The built-in models by lower-case name, each built (and checked, :func:`check_model`)
    the first time it is asked for, then the same object on every later look-up.

    The names, their order, ``in`` and ``len`` need no model: importing this module runs no
    forward kinematics.
    """

    def __init__(self, nominal_dh: Mapping[str, tuple[str, tuple[float, ...], tuple[float, ...]]]) -> None:
        self._nominal_dh = nominal_dh
        self._built: dict[str, RobotModel] = {}

    def __getitem__(self, name: str) -> RobotModel:
        model = self._built.get(name)
        if model is None:
            arm, d_m, a_m = self._nominal_dh[name]  # KeyError for a name that is no preset
            model = self._built.setdefault(name, _ur_preset(arm, d_m, a_m))  # the first one built, if two threads race
        return model

    def __contains__(self, name: object) -> bool:
        return name in self._nominal_dh

    def __iter__(self) -> Iterator[str]:
        return iter(self._nominal_dh)

    def __len__(self) -> int:
        return len(self._nominal_dh)

    def __repr__(self) -> str:
        return f"PRESETS({', '.join(self._nominal_dh)})"


#: The built-in models by lower-case name: Universal Robots' nominal DH (see the module
#: docstring), a read-only mapping that builds a model when it is first looked up.
PRESETS: Mapping[str, RobotModel] = _Presets(_UR_NOMINAL_DH)

#: Joint zero offset errors :func:`perturbed_dh` draws, degrees (magnitude range): what an
#: uncalibrated UR's encoders are off by (issue 30: 0.05-0.1 degree).
JOINT_OFFSET_ERROR_DEG = (0.05, 0.1)
#: Link length errors :func:`perturbed_dh` draws for every ``d`` and ``a``, millimetres
#: (magnitude range): a machined arm's (issue 30: 0.2-0.5 mm).
LINK_ERROR_MM = (0.2, 0.5)


def perturbed_dh(nominal: DHParameters, rng: np.random.Generator, *,
                 joint_offset_deg: tuple[float, float] = JOINT_OFFSET_ERROR_DEG,
                 link_error_mm: tuple[float, float] = LINK_ERROR_MM) -> DHParameters:
    """A "true" arm: ``nominal`` plus a seeded random draw of realistic DH errors.

    Every joint's zero offset (``theta``) gets an error whose magnitude is uniform in
    ``joint_offset_deg`` and whose sign is random; every ``d`` and ``a`` one uniform in
    ``link_error_mm``, random sign. The twists (``alpha``) are kept.

    Parameters
    ----------
    nominal : the model the controller reports with (a preset's DH).
    rng : the random draw (``np.random.default_rng(seed)``: the same seed, the same arm).
    joint_offset_deg, link_error_mm : (low, high) magnitude ranges, degrees and millimetres.

    Returns
    -------
    DHParameters
        ``nominal.with_deltas(delta_theta_rad=..., delta_d_m=..., delta_a_m=...)``.
    """
    def draw(low_high: tuple[float, float], scale: float) -> Array:
        magnitude = rng.uniform(low_high[0], low_high[1], size=JOINT_COUNT)
        return scale * magnitude * rng.choice([-1.0, 1.0], size=JOINT_COUNT)

    theta = draw(joint_offset_deg, math.pi / 180.0)
    d = draw(link_error_mm, 1e-3)
    a = draw(link_error_mm, 1e-3)
    return nominal.with_deltas(delta_theta_rad=theta, delta_d_m=d, delta_a_m=a)


def inverse_kinematics(model: RobotModel, tcp2base: ArrayLike, q_near_rad: ArrayLike, *,
                       tolerance_m: float = 1e-11, tolerance_rad: float = 1e-11, max_iterations: int = 200,
                       max_step_rad: float = 0.2, damping: float = 1e-4) -> Array | None:
    """Joint angles that put ``model``'s TCP at ``tcp2base``, found from ``q_near_rad``.

    Damped least squares (Levenberg-Marquardt style) on :meth:`RobotModel.tcp2base` and
    :meth:`RobotModel.joint_offset_jacobian` (the Jacobian w.r.t. the joint angles): the
    error is the small motion ``(v, w)`` of the TCP in its own frame from where it is to
    ``tcp2base``; each step is ``dq = J^T (J J^T + damping^2 I)^-1 (v, w)``, scaled down to
    at most ``max_step_rad`` per joint. From a start near the answer it converges to the
    configuration of that start (shoulder, elbow and wrist on the same side), as a
    controller's ``get_inverse_kin(pose, qnear)`` does.

    Parameters
    ----------
    model : the arm (its TCP offset included).
    tcp2base : (4, 4) the TCP pose wanted, base frame, metres.
    q_near_rad : (n,) the start, radians.
    tolerance_m, tolerance_rad : the TCP must end within these of ``tcp2base``.
    max_iterations : iterations before giving up.

    Returns
    -------
    (n,) joint angles (radians, within :data:`MAX_JOINT_ANGLE_RAD`), or None when the
    iteration does not reach ``tcp2base`` (out of reach, or stuck at a singularity).
    """
    target = check_transform(tcp2base, "tcp2base")
    q = np.array(q_near_rad, dtype=float)
    if q.shape != (model.joint_count,):
        raise ValueError(f"expected {model.joint_count} joint angles to start from, got shape {q.shape}")
    for _ in range(max_iterations):
        relative = invert_transform(model.tcp2base(q)) @ target
        error = np.r_[relative[:3, 3], rotvec_from_rotation(relative[:3, :3])]
        if safe_norm(error[:3]) <= tolerance_m and safe_norm(error[3:]) <= tolerance_rad:
            return q if np.all(np.abs(q) <= MAX_JOINT_ANGLE_RAD) else None
        jacobian = model.joint_offset_jacobian(q)
        step = jacobian.T @ np.linalg.solve(jacobian @ jacobian.T + damping**2 * np.eye(6), error)
        largest = float(np.max(np.abs(step)))
        q = q + (step if largest <= max_step_rad else step * (max_step_rad / largest))
    return None


@record(eq=False)
class PerturbedArm:
    """An arm whose true kinematics differ from the nominal model its controller reports poses with.

    A digital twin of an uncalibrated robot (a ROS URDF without the factory calibration):
    the controller reports ``nominal.tcp2base(q)``, the arm is at ``true.tcp2base(q)``.

    Attributes
    ----------
    preset : the key of the nominal model in :data:`PRESETS` (``"ur5e"``).
    delta : the true DH minus the nominal (theta, d, a, alpha; radians and metres), a
        :class:`DHParameters` holding the differences.
    """

    preset: str
    delta: DHParameters

    def __post_init__(self) -> None:
        if self.preset not in PRESETS:
            raise ValueError(f"no preset {self.preset!r}: one of {', '.join(PRESETS)}")

    @classmethod
    def exact(cls, preset: str) -> PerturbedArm:
        """The arm that is its nominal model (all deltas zero)."""
        zero = np.zeros(JOINT_COUNT)
        return cls(preset, DHParameters(d_m=zero, a_m=zero, alpha_rad=zero, theta_rad=zero))

    @classmethod
    def drawn(cls, preset: str, rng: np.random.Generator, **ranges: tuple[float, float]) -> PerturbedArm:
        """An arm of :func:`perturbed_dh`'s draw around the preset (``ranges`` are its keywords)."""
        nominal_dh = PRESETS[preset].dh
        assert nominal_dh is not None  # every preset is a DH arm
        true_dh = perturbed_dh(nominal_dh, rng, **ranges)
        return cls(preset, DHParameters.from_vector(true_dh.as_vector() - nominal_dh.as_vector()))

    @property
    def nominal(self) -> RobotModel:
        """The model the controller reports poses with: the preset."""
        return PRESETS[self.preset]

    @property
    def true(self) -> RobotModel:
        """The arm as it is: the preset's DH plus :attr:`delta`."""
        nominal = self.nominal
        assert nominal.dh is not None
        dh = DHParameters.from_vector(nominal.dh.as_vector() + self.delta.as_vector())
        return nominal.with_dh(dh, name=f"{nominal.name.split()[0]} (true DH of a twin)")

    def true_tcp2base(self, q_rad: ArrayLike, reported_tcp2base: ArrayLike) -> Array:
        """Where the TCP really is when the controller reports ``reported_tcp2base`` at joint angles ``q_rad``.

        ``true.flange2base(q) @ nominal.flange2base(q)^-1 @ reported``: the controller's TCP
        offset, whatever it is, rides on the true flange.

        Parameters
        ----------
        q_rad : (6,) or (N, 6) joint angles, radians.
        reported_tcp2base : (4, 4) or (N, 4, 4) the TCP pose the controller reports, base frame.

        Returns
        -------
        (4, 4) or (N, 4, 4) the true tcp2base, metres.
        """
        error2base = self.true.flange2base(q_rad) @ invert_transform(self.nominal.flange2base(q_rad))
        return error2base @ np.asarray(reported_tcp2base, dtype=float)


__all__ = [
    "DH_IDENTIFIABILITY_TOLERANCE",
    "DH_PARAMETER_NAMES",
    "JOINT_COUNT",
    "JOINT_OFFSET_ERROR_DEG",
    "LINK_ERROR_MM",
    "MAX_DH_LENGTH_M",
    "MAX_JOINT_ANGLE_RAD",
    "MAX_MODEL_ANGLE_RAD",
    "PRESETS",
    "DHIdentifiability",
    "DHParameters",
    "JointChain",
    "PerturbedArm",
    "RobotModel",
    "check_joint_angles",
    "check_model",
    "dh_delta_in_model_frames",
    "dh_identifiability",
    "dh_parameter_label",
    "inverse_kinematics",
    "perturbed_dh",
]
