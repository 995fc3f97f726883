"""Coverage of a capture session: how varied its poses and board views are, and what to do next.

The capture prints, after every sample, the spread of the poses so far
(:func:`pose_spread`, :func:`format_spread`) and a hint for the next pose
(:func:`next_pose_hint`): more rotation, a tilt about the camera axis the views lack,
a different rotation axis, roll, distance. The board view of each sample
(:class:`ViewGeometry`) comes from its pose in the camera frame (:func:`view_from_target2cam`),
estimated through :func:`hint_camera` when the intrinsics are unknown. Numbers here only
steer the operator; nothing in the solve depends on them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from handeye_cli.core.camera import CameraIntrinsics
from handeye_cli.core.geometry import rotation_angle, rotvec_from_rotation

Array = NDArray[np.float64]


@dataclass(frozen=True)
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
    return CameraIntrinsics(
        np.array([[float(width), 0.0, width / 2.0], [0.0, float(width), height / 2.0], [0.0, 0.0, 1.0]]),
        np.zeros(5), image_size,
    )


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
    return ViewGeometry(
        math.degrees(math.atan2(normal[1], normal[2])),
        math.degrees(math.atan2(normal[0], normal[2])),
        math.degrees(math.atan2(x_axis[1], x_axis[0])),
        float(np.linalg.norm(centre)),
    )


@dataclass(frozen=True)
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
        return PoseSpread(
            n, rotation_deg, translation_mm, axes,
            span([v.tilt_x_deg for v in known]), span([v.tilt_y_deg for v in known]),
            float(np.degrees(rolls.max() - rolls.min())), span(distances) / float(np.mean(distances)),
        )
    return PoseSpread(n, rotation_deg, translation_mm, axes)


def next_pose_hint(spread: PoseSpread) -> str:
    """A suggestion for the next pose, from what the samples so far lack."""
    if spread.samples == 0:
        return "put the board in view and hold still"
    if spread.samples == 1:
        return "move to a pose tilted 20-40 deg from this one"
    if spread.rotation_deg < 20.0:
        return f"more rotation needed (only {spread.rotation_deg:.0f} deg between poses so far): tilt 20-40 deg"
    if spread.tilt_x_range_deg is not None and spread.tilt_y_range_deg is not None:
        if spread.tilt_x_range_deg < 20.0 and spread.tilt_x_range_deg <= spread.tilt_y_range_deg:
            return "tilt about the camera's x axis (the board's top or bottom edge nearer)"
        if spread.tilt_y_range_deg < 20.0:
            return "tilt about the camera's y axis (the board's left or right edge nearer)"
    if spread.rotation_axes < 2:
        return "rotate about a different axis: the rotations so far share one axis"
    if spread.roll_range_deg is not None and spread.roll_range_deg < 30.0:
        return "rotate about the camera's optical axis"
    if spread.distance_ratio is not None and spread.distance_ratio < 0.15:
        return "vary the distance to the board"
    return "good spread: keep varying tilt, roll and distance"


def format_spread(spread: PoseSpread) -> str:
    """The spread as the status line gives it: ``spread 42 deg about 2 axes, 310 mm``."""
    if spread.samples < 2:
        return "spread: none yet"
    axes = "axis" if spread.rotation_axes == 1 else "axes"
    return (f"spread {spread.rotation_deg:.0f} deg about {spread.rotation_axes} {axes}, "
            f"{spread.translation_mm:.0f} mm")
