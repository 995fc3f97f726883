"""Coverage of a capture session: how varied its poses and board views are, and what to do next.

The capture prints, after every sample, the spread of the poses so far
(:func:`pose_spread`, :func:`format_spread`) and a hint for the next pose
(:func:`next_pose_hint`): more rotation, a tilt about the camera axis the views lack,
a different rotation axis, roll, distance; :func:`spread_targets` sets the spread against
what the hint asks for, and :func:`board_fill` tells how much of an image the board spans
(both for the live view of ``handeye capture --view``). The board view of each sample
(:class:`ViewGeometry`) comes from its pose in the camera frame (:func:`view_from_target2cam`),
estimated through :func:`hint_camera` when the intrinsics are unknown. Numbers here only
steer the operator; nothing in the solve depends on them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from handeye_cli.core.camera import CameraIntrinsics
from handeye_cli.core.geometry import rotation_angle, rotvec_from_rotation
from handeye_cli.core.records import record

Array = NDArray[np.float64]


@record
class ViewGeometry:
    """How the board is seen in one image, from an approximate pinhole camera.

    Attributes
    ----------
    tilt_x_deg : tilt of the board normal about the camera's x axis, degrees.
    tilt_y_deg : tilt of the board normal about the camera's y axis, degrees.
    roll_deg : angle of the board's x axis in the image plane, degrees.
    distance_m : distance from the camera to the detected corners' centre, metres.
    """

    tilt_x_deg: float
    tilt_y_deg: float
    roll_deg: float
    distance_m: float


def hint_camera(image_size: tuple[int, int]) -> CameraIntrinsics:
    """The pinhole camera assumed for hints when the intrinsics are unknown.

    Focal length = image width, principal point at the image centre, no distortion:
    the board angles it gives are good to a few degrees, which is enough to tell which
    way to tilt next.

    Parameters
    ----------
    image_size : (width, height) in pixels.
    """
    width, height = image_size
    k = np.array([[float(width), 0.0, width / 2.0], [0.0, float(width), height / 2.0], [0.0, 0.0, 1.0]])
    return CameraIntrinsics(k, np.zeros(5), image_size)


def view_from_target2cam(target2cam: Array, points_target: Array) -> ViewGeometry:
    """How the board is seen from its pose in the camera frame, for hints only.

    Parameters
    ----------
    target2cam : (4, 4) pose of the board in the camera frame, metres.
    points_target : (K, 3) the detected corners in the board frame, metres; their
        centre gives :attr:`ViewGeometry.distance_m`.
    """
    normal = target2cam[:3, 2]  # board z (into the board), camera frame
    x_axis = target2cam[:3, 0]
    centre = target2cam[:3, :3] @ np.asarray(points_target).mean(axis=0) + target2cam[:3, 3]
    return ViewGeometry(math.degrees(math.atan2(normal[1], normal[2])), math.degrees(math.atan2(normal[0], normal[2])),
                        math.degrees(math.atan2(x_axis[1], x_axis[0])), float(np.linalg.norm(centre)))


@record
class PoseSpread:
    """How varied the samples are.

    Attributes
    ----------
    samples : number of samples.
    rotation_deg : largest rotation between the gripper orientations of two samples, degrees.
    translation_mm : largest distance between the TCP positions of two samples, mm.
    rotation_axes : independent rotation axes exercised (0-3): the principal
        directions of the samples' rotations relative to the first one with an RMS of
        at least 5 degrees.
    tilt_x_range_deg, tilt_y_range_deg, roll_range_deg : ranges of the board view
        angles (see :class:`ViewGeometry`), None without views.
    distance_ratio : (max - min) / mean of the camera-to-board distances, None without views.
    """

    samples: int
    rotation_deg: float
    translation_mm: float
    rotation_axes: int
    tilt_x_range_deg: float | None = None
    tilt_y_range_deg: float | None = None
    roll_range_deg: float | None = None
    distance_ratio: float | None = None


def pose_spread(gripper2base: Array, views: Sequence[ViewGeometry | None] = ()) -> PoseSpread:
    """Spread of sample poses.

    Parameters
    ----------
    gripper2base : (N, 4, 4) TCP poses in the base frame, metres.
    views : the board views of the samples where known (None elsewhere).
    """
    poses = np.asarray(gripper2base, dtype=float).reshape(-1, 4, 4)
    n = len(poses)
    if n < 2:
        rotation_deg = translation_mm = 0.0
        axes = 0
    else:
        rotations = poses[:, :3, :3]
        relative = np.einsum("ji,njk->nik", rotations[0], rotations)  # R_0^T R_i
        pairwise = np.einsum("aji,bjk->abik", rotations, rotations)  # R_a^T R_b
        rotation_deg = float(np.degrees(np.max(rotation_angle(pairwise))))
        positions = poses[:, :3, 3]
        translation_mm = float(np.max(np.linalg.norm(positions[:, None] - positions[None], axis=-1)) * 1000.0)
        rotvecs = np.array([rotvec_from_rotation(r) for r in relative[1:]])
        rms = np.linalg.svd(rotvecs, compute_uv=False) / math.sqrt(len(rotvecs))
        axes = int(np.sum(rms > math.radians(5.0)))
    known = [v for v in views if v is not None]
    if len(known) >= 2:
        def span(values: list[float]) -> float:
            return float(max(values) - min(values))

        distances = [v.distance_m for v in known]
        rolls = np.unwrap(np.radians([v.roll_deg for v in known]))
        return PoseSpread(n, rotation_deg, translation_mm, axes, span([v.tilt_x_deg for v in known]),
                          span([v.tilt_y_deg for v in known]), float(np.degrees(rolls.max() - rolls.min())),
                          span(distances) / float(np.mean(distances)))
    return PoseSpread(n, rotation_deg, translation_mm, axes)


#: What :func:`next_pose_hint` asks of a session before it moves on to the next need
#: (:func:`spread_targets` lists the spread against them).
TARGET_ROTATION_DEG = 20.0
TARGET_TILT_RANGE_DEG = 20.0
TARGET_ROTATION_AXES = 2
TARGET_ROLL_RANGE_DEG = 30.0
TARGET_DISTANCE_RATIO = 0.15


def next_pose_hint(spread: PoseSpread) -> str:
    """A suggestion for the next pose, from what the samples so far lack."""
    if spread.samples == 0:
        return "put the board in view and hold still"
    if spread.samples == 1:
        return "move to a pose tilted 20-40 deg from this one"
    if spread.rotation_deg < TARGET_ROTATION_DEG:
        return f"more rotation needed (only {spread.rotation_deg:.0f} deg between poses so far): tilt 20-40 deg"
    if spread.tilt_x_range_deg is not None and spread.tilt_y_range_deg is not None:
        if spread.tilt_x_range_deg < TARGET_TILT_RANGE_DEG and spread.tilt_x_range_deg <= spread.tilt_y_range_deg:
            return "tilt about the camera's x axis (the board's top or bottom edge nearer)"
        if spread.tilt_y_range_deg < TARGET_TILT_RANGE_DEG:
            return "tilt about the camera's y axis (the board's left or right edge nearer)"
    if spread.rotation_axes < TARGET_ROTATION_AXES:
        return "rotate about a different axis: the rotations so far share one axis"
    if spread.roll_range_deg is not None and spread.roll_range_deg < TARGET_ROLL_RANGE_DEG:
        return "rotate about the camera's optical axis"
    if spread.distance_ratio is not None and spread.distance_ratio < TARGET_DISTANCE_RATIO:
        return "vary the distance to the board"
    return "good spread: keep varying tilt, roll and distance"


@record
class SpreadTarget:
    """One figure of a :class:`PoseSpread` against what :func:`next_pose_hint` asks of it.

    Attributes
    ----------
    name : what is measured, for people (``"rotation between poses"``).
    value : the session's figure, None while unknown (no board views yet).
    target : the figure :func:`next_pose_hint` asks for.
    unit : ``"deg"``, ``"axes"`` or ``""`` (a ratio).
    """

    name: str
    value: float | None
    target: float
    unit: str

    @property
    def met(self) -> bool:
        return self.value is not None and self.value >= self.target


def spread_targets(spread: PoseSpread) -> list[SpreadTarget]:
    """The spread so far against the targets of :func:`next_pose_hint`, in the order it checks them."""
    return [
        SpreadTarget("rotation between poses", spread.rotation_deg if spread.samples >= 2 else None,
                     TARGET_ROTATION_DEG, "deg"),
        SpreadTarget("board tilt about camera x", spread.tilt_x_range_deg, TARGET_TILT_RANGE_DEG, "deg"),
        SpreadTarget("board tilt about camera y", spread.tilt_y_range_deg, TARGET_TILT_RANGE_DEG, "deg"),
        SpreadTarget("rotation axes", float(spread.rotation_axes) if spread.samples >= 2 else None,
                     float(TARGET_ROTATION_AXES), "axes"),
        SpreadTarget("roll about the optical axis", spread.roll_range_deg, TARGET_ROLL_RANGE_DEG, "deg"),
        SpreadTarget("distance range / mean", spread.distance_ratio, TARGET_DISTANCE_RATIO, ""),
    ]


def board_fill(image_points: Array, image_size: tuple[int, int]) -> float:
    """Fraction of the image the detected corners span: their convex hull's area over the image's.

    Parameters
    ----------
    image_points : (K, 2) detected corners, pixels.
    image_size : (width, height) of the image, pixels.

    Returns
    -------
    float in [0, 1]; 0 for fewer than 3 corners or corners on one line.
    """
    points = np.unique(np.asarray(image_points, dtype=float).reshape(-1, 2), axis=0)  # sorted by x, then y
    if len(points) < 3:
        return 0.0

    def half(ordered: Array) -> list[Array]:  # Andrew's monotone chain
        chain: list[Array] = []
        for p in ordered:
            while len(chain) >= 2 and _cross(chain[-2], chain[-1], p) <= 0:
                chain.pop()
            chain.append(p)
        return chain[:-1]

    hull = np.array(half(points) + half(points[::-1]))
    x, y = hull[:, 0], hull[:, 1]
    area = 0.5 * abs(float(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1))))
    width, height = image_size
    return min(area / float(width * height), 1.0)


def _cross(o: Array, a: Array, b: Array) -> float:
    return float((a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]))


def format_spread(spread: PoseSpread) -> str:
    """The spread as the status line gives it: ``spread 42 deg about 2 axes, 310 mm``."""
    if spread.samples < 2:
        return "spread: none yet"
    axes = "axis" if spread.rotation_axes == 1 else "axes"
    return f"spread {spread.rotation_deg:.0f} deg about {spread.rotation_axes} {axes}, {spread.translation_mm:.0f} mm"
